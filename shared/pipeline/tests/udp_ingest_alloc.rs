//! The UDP ingest's receive loop allocates nothing per datagram in steady state: 1,000 queued
//! datagrams (good ones, a few malformed, a sequence gap) received from a loopback socket,
//! checked, converted and published over the in-process channel, and its heartbeats, counted
//! by a global allocator armed on the receiving thread only, after one uncounted warm-up pass.

use std::net::UdpSocket;

use roadfuse_pipeline::udp::ingest::{Ingest, IngestConfig, ServeEnd, serve};
use roadfuse_pipeline::udp::set_receive_buffer;
use roadfuse_runtime::transport::{DetectionSource, channel_pair};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in as counted};
use roadfuse_wire::Detection;
use roadfuse_wire::datagram::{
    DG_FLAG_END_OF_STREAM, DatagramHeader, FrameKind, MAX_DATAGRAM_LEN, PlatformPose, encode,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const SENSOR: u16 = 2;
const DATAGRAMS: u64 = 1_000;

/// Sends one stream of body-frame datagrams (5 detections each, every 100th malformed, one
/// sequence number skipped) and its end-of-stream to `to`; returns (good frames, bad ones).
fn send_stream(to: std::net::SocketAddr) -> (u64, u64) {
    let tx = UdpSocket::bind("127.0.0.1:0").expect("bind");
    let mut buf = vec![0u8; MAX_DATAGRAM_LEN];
    let (mut good, mut bad) = (0, 0);
    for seq in 0..DATAGRAMS {
        if seq == 500 {
            continue; // a lost datagram
        }
        let h = DatagramHeader::new(SENSOR, seq, seq as i64 * 100_000_000, FrameKind::Body)
            .with_pose(PlatformPose::Enu {
                east_m: seq as f64,
                north_m: 2.0,
                yaw_rad: 0.3,
            });
        let dets: Vec<Detection> = (0..5)
            .map(|i| {
                Detection::at(10.0 + i as f64, 1.0)
                    .with_motion(5.0, 0.1)
                    .with_covariance(0.4, 0.05, 0.2)
            })
            .collect();
        let mut n = encode(&h, &dets, &mut buf).expect("encode");
        if seq % 100 == 7 {
            n -= 3; // truncated: refused
            bad += 1;
        } else {
            good += 1;
        }
        tx.send_to(&buf[..n], to).expect("send");
    }
    let eos = DatagramHeader::new(SENSOR, DATAGRAMS, 0, FrameKind::Body)
        .with_flags(DG_FLAG_END_OF_STREAM)
        .with_pose(PlatformPose::Enu {
            east_m: 0.0,
            north_m: 0.0,
            yaw_rad: 0.0,
        });
    let n = encode(&eos, &[], &mut buf).expect("encode");
    tx.send_to(&buf[..n], to).expect("send");
    (good + 1, bad)
}

#[test]
fn the_receive_loop_allocates_nothing_per_datagram() {
    let rx = UdpSocket::bind("127.0.0.1:0").expect("bind");
    // The whole stream waits in the socket buffer: the loop is measured, not the sender.
    let granted = set_receive_buffer(&rx, 8 * 1024 * 1024).expect("SO_RCVBUF");
    assert!(granted > 1024 * 1024, "granted {granted}");
    let to = rx.local_addr().expect("addr");
    let (mut sink, mut reader) = channel_pair("lidar", 4 * DATAGRAMS as usize);
    let mut ingest = Ingest::new(IngestConfig {
        sensor_id: SENSOR,
        sensor_name: "lidar".into(),
        frame: FrameKind::Body,
        origin: None,
        heartbeat_after_ns: 100_000_000,
        log_interval_ns: 10_000_000_000,
        once: true,
        allow_from: Vec::new(),
    });
    let mut drain = || {
        let (mut n, mut detections) = (0u64, 0u64);
        while reader
            .try_recv(&mut |f| {
                n += 1;
                detections += f.detections().len() as u64;
            })
            .expect("receive")
        {}
        (n, detections)
    };

    // Warm-up: one whole stream, uncounted.
    let (good, bad) = send_stream(to);
    let end = serve(&rx, &mut ingest, &mut sink, &|| false).expect("serve");
    assert_eq!(end, ServeEnd::EndOfStream);
    assert_eq!(drain(), (good, (good - 1) * 5));

    // The counted stream: received, checked, converted, published.
    let (good, bad2) = send_stream(to);
    assert_eq!(bad, bad2);
    let (allocs, end) = counted(|| serve(&rx, &mut ingest, &mut sink, &|| false).expect("serve"));
    assert_eq!(end, ServeEnd::EndOfStream);
    assert_eq!(
        allocs, 0,
        "{allocs} allocations receiving {DATAGRAMS} datagrams"
    );
    assert_eq!(drain(), (good, (good - 1) * 5));
    let s = *ingest.stats();
    assert_eq!(s.dropped_for("length"), 2 * bad, "the truncated ones");
    // Per stream: the skipped one and the 10 truncated ones (unreadable, so their sequence is
    // unknown) never arrived readable.
    assert_eq!((s.lost, s.gaps), (22, 22));

    // Heartbeats of a silent sender allocate nothing either.
    let h = DatagramHeader::new(SENSOR, 0, 5, FrameKind::Body).with_pose(PlatformPose::Enu {
        east_m: 0.0,
        north_m: 0.0,
        yaw_rad: 0.0,
    });
    let mut buf = vec![0u8; MAX_DATAGRAM_LEN];
    let n = encode(&h, &[], &mut buf).expect("encode");
    ingest
        .on_datagram(&buf[..n], None, 0, &mut sink)
        .expect("publish");
    let (allocs, sent) = counted(|| {
        (1..=100)
            .filter(|k| {
                ingest
                    .on_idle(k * 100_000_000, &mut sink)
                    .expect("heartbeat")
            })
            .count()
    });
    assert_eq!(sent, 100);
    assert_eq!(allocs, 0, "{allocs} allocations for 100 heartbeats");
    assert_eq!(drain(), (101, 0));
}
