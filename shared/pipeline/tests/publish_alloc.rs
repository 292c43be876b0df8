//! The drivers' publish loop allocates nothing in steady state over the in-process channel, and
//! over iceoryx2 nothing beyond what iceoryx2 0.10 itself allocates per loaned sample (one small
//! reference-counted state per `loan_uninit`, measured on a raw iceoryx2 publisher in the same
//! test), wake-up notifications included; the reader's event-mode wait allocates nothing. Counted by a global allocator armed on the publishing thread only.

use std::path::Path;

use roadfuse_data::convert::SensorFrame;
use roadfuse_pipeline::driver::{PublishOptions, publish};
use roadfuse_runtime::transport::{
    DetectionSource, Ipc, Wake, channel_pair, ipc_config, remove_prefix_files,
};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in as counted};
use roadfuse_wire::Detection;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

fn frames(n: usize, sensor_id: u16) -> Vec<SensorFrame> {
    (0..n)
        .map(|k| SensorFrame {
            sensor_id,
            stamp_ns: k as i64 * 100_000_000,
            arrival_ns: k as i64 * 100_000_000,
            detections: (0..20).map(|i| Detection::at(i as f64, k as f64)).collect(),
        })
        .collect()
}

/// Allocations of 5 counted passes of 41 loans and sends on a raw iceoryx2 publisher of
/// `site`'s detections service under `cfg` (after one uncounted pass): the reference the
/// roadfuse publish loops are held to.
fn raw_iceoryx2_allocations(cfg: &iceoryx2::prelude::Config, site: &str) -> u64 {
    let raw_node = iceoryx2::prelude::NodeBuilder::new()
        .config(cfg)
        .create::<iceoryx2::prelude::ipc::Service>()
        .expect("raw node");
    let factory =
        roadfuse_wire::services::open_detections(&raw_node, site, "raw").expect("service");
    let raw_pub = factory.publisher_builder().create().expect("raw publisher");
    let raw_sub = factory
        .subscriber_builder()
        .create()
        .expect("raw subscriber");
    let raw_pass = || {
        for i in 0..41u64 {
            let mut s = raw_pub.loan_uninit().expect("loan");
            roadfuse_wire::DetectionFrame::init_in_place(s.payload_mut(), 1, i, 0);
            // SAFETY: init_in_place initialised the payload.
            unsafe { s.assume_init() }.send().expect("send");
        }
    };
    let raw_drain = || while raw_sub.receive().expect("receive").is_some() {};
    raw_pass();
    raw_drain();
    let mut raw_total = 0;
    for _ in 0..5 {
        raw_total += counted(raw_pass).0;
        raw_drain();
    }
    raw_total
}

/// Frames of channel capacity for the channel tests: more than the frames any of them
/// publishes, so the publishing thread never waits for the consumer. A wait would go through
/// crossbeam's blocking path, which allocates lazily the first times a side blocks (its thread
/// context and waker lists) — at a moment set by the scheduler of a loaded machine, not by our
/// loop. The back-pressure path of the production transport is counted by the iceoryx2 tests
/// below.
const NEVER_FULL: usize = 4200;

#[test]
fn the_counter_counts() {
    let (n, v) = counted(|| vec![0u8; 32]);
    assert!(n >= 1);
    drop(v);
}

/// Reads frames off `rx` on a thread until two end-of-stream frames (the warm-up pass and the
/// counted pass) came; returns (frames, detections).
fn count_two_streams(
    mut rx: impl DetectionSource + Send + 'static,
) -> std::thread::JoinHandle<(usize, usize)> {
    std::thread::spawn(move || {
        let (mut n, mut eos, mut detections) = (0, 0, 0);
        while eos < 2 {
            if rx
                .try_recv(&mut |f| {
                    n += 1;
                    detections += f.detections().len();
                    eos += usize::from(f.is_end_of_stream());
                })
                .expect("receive")
            {
                continue;
            }
            std::thread::yield_now();
        }
        (n, detections)
    })
}

#[test]
fn channel_publish_loop_allocates_nothing() {
    let data = frames(2000, 2);
    let (mut tx, mut rx) = channel_pair("lidar", NEVER_FULL);
    let consumer = std::thread::spawn(move || {
        let mut n = 0;
        let mut eos = 0;
        while eos < 2 {
            if rx
                .try_recv(&mut |f| {
                    n += 1;
                    eos += usize::from(f.is_end_of_stream());
                })
                .expect("receive")
            {
                continue;
            }
            std::thread::yield_now();
        }
        n
    });
    let opts = PublishOptions::default();
    // Warm-up pass, then the counted pass.
    publish(2, &data, &mut tx, &opts, &|| false).expect("warm-up");
    let (allocs, stats) =
        counted(|| publish(2, &data, &mut tx, &opts, &|| false).expect("publish"));
    assert_eq!(stats.frames, 2001);
    assert_eq!(allocs, 0, "{allocs} allocations publishing 2,000 frames");
    assert_eq!(consumer.join().expect("consumer"), 2 * 2001);
}

/// A pacing clock that never waits: it jumps to each due time and counts the waits.
struct JumpClock {
    now_ns: i64,
    waits: u64,
    last_due_ns: i64,
}

impl roadfuse_pipeline::driver::PaceClock for JumpClock {
    fn now_ns(&mut self) -> i64 {
        self.now_ns
    }
    fn sleep_until(&mut self, t_ns: i64) {
        self.waits += 1;
        self.last_due_ns = t_ns;
        self.now_ns = self.now_ns.max(t_ns);
    }
}

/// Real time with delivery delays: each frame paced by its arrival (here 150 ms after its
/// stamp, FIFO), on a clock that jumps instead of sleeping; nothing is allocated either.
#[test]
fn real_time_publish_by_arrival_allocates_nothing() {
    use roadfuse_pipeline::driver::publish_paced;
    let mut data = frames(2000, 2);
    for f in &mut data {
        f.arrival_ns = f.stamp_ns + 150_000_000;
    }
    let (mut tx, rx) = channel_pair("lidar", NEVER_FULL);
    let consumer = count_two_streams(rx);
    let opts = PublishOptions {
        realtime_speed: Some(1.0),
        anchor: Some((0, 0)),
        ..PublishOptions::default()
    };
    let mut clock = JumpClock {
        now_ns: 0,
        waits: 0,
        last_due_ns: 0,
    };
    let mut warm = data.as_slice();
    publish_paced(2, &mut warm, &mut tx, &opts, &|| false, &mut clock).expect("warm-up");
    let mut src = data.as_slice();
    let (allocs, stats) = counted(|| {
        publish_paced(2, &mut src, &mut tx, &opts, &|| false, &mut clock).expect("publish")
    });
    assert_eq!(stats.frames, 2001);
    assert_eq!(
        allocs, 0,
        "{allocs} allocations publishing 2,000 paced frames"
    );
    assert_eq!(clock.waits, 2 * 2000, "one wait per frame");
    // The last frame, stamped 199.9 s, arrives 150 ms later.
    assert_eq!(clock.last_due_ns, 199_900_000_000 + 150_000_000);
    assert_eq!(
        consumer.join().expect("consumer"),
        (2 * 2001, 2 * 2000 * 20)
    );
}

#[test]
fn synthetic_driver_loop_allocates_nothing() {
    use roadfuse_pipeline::driver::publish_from;
    use roadfuse_pipeline::synth::{SynthOptions, SynthSource};
    let opts = SynthOptions {
        targets: 128,
        rate_hz: 10.0,
        frames: 2000,
        sigma_m: 0.5,
        reports_motion: true,
        seed: 1,
    };
    let (mut tx, rx) = channel_pair("radar", NEVER_FULL);
    let consumer = count_two_streams(rx);
    let publish = PublishOptions::default();
    let mut warm = SynthSource::new(opts);
    publish_from(1, &mut warm, &mut tx, &publish, &|| false).expect("warm-up");
    // A fresh source: its buffers are allocated in `new`, outside the counted loop.
    let mut src = SynthSource::new(opts);
    let (allocs, stats) =
        counted(|| publish_from(1, &mut src, &mut tx, &publish, &|| false).expect("publish"));
    assert_eq!((stats.frames, stats.detections), (2001, 2000 * 128));
    assert_eq!(
        allocs, 0,
        "{allocs} allocations generating and publishing 2,000 frames of 128 targets"
    );
    assert_eq!(
        consumer.join().expect("consumer"),
        (2 * 2001, 2 * 2000 * 128)
    );
}

/// A streaming source that is idle between its frames (as a live sensor seeing nothing is) and
/// ends after `frames` frames: the streaming loop asks again after an idle answer, copies each
/// frame from its stack buffer into the slot, and allocates nothing doing so.
struct Intermittent {
    frames: u64,
    calls: u64,
    sent: u64,
}

impl roadfuse_pipeline::driver::FrameSource for Intermittent {
    fn next(&mut self, out: &mut [Detection]) -> roadfuse_pipeline::driver::Next {
        use roadfuse_pipeline::driver::Next;
        self.calls += 1;
        if self.sent == self.frames {
            return Next::End;
        }
        if !self.calls.is_multiple_of(3) {
            return Next::Idle;
        }
        let n = (self.sent % 7) as usize;
        for (i, d) in out[..n].iter_mut().enumerate() {
            *d = Detection::at(i as f64, self.sent as f64);
        }
        self.sent += 1;
        Next::Frame {
            stamp_ns: self.sent as i64 * 100_000_000,
            count: n,
        }
    }
}

#[test]
fn streaming_source_with_idle_answers_allocates_nothing() {
    use roadfuse_pipeline::driver::publish_from;
    let (mut tx, rx) = channel_pair("other", NEVER_FULL);
    let consumer = count_two_streams(rx);
    let opts = PublishOptions::default();
    let source = || Intermittent {
        frames: 1400,
        calls: 0,
        sent: 0,
    };
    publish_from(3, &mut source(), &mut tx, &opts, &|| false).expect("warm-up");
    let mut src = source();
    let (allocs, stats) =
        counted(|| publish_from(3, &mut src, &mut tx, &opts, &|| false).expect("publish"));
    // 1,400 frames of 0..=6 detections (200 of each count: 200 × 21), the end-of-stream.
    assert_eq!((stats.frames, stats.detections), (1401, 200 * 21));
    assert_eq!(
        src.calls,
        3 * 1400 + 1,
        "two idle answers before each frame, then the end"
    );
    assert_eq!(
        allocs, 0,
        "{allocs} allocations publishing a streaming source"
    );
    assert_eq!(consumer.join().expect("consumer"), (2 * 1401, 2 * 200 * 21));
}

#[test]
fn iceoryx2_publish_loop_allocates_nothing() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml");
    let prefix = format!("rfpa_{}_", std::process::id());
    let cfg = ipc_config(&shipped, Some(&prefix), None).expect("config");
    let rx_node = Ipc::new(&cfg, "alloc-rx", "pa").expect("node");
    let wake = rx_node.detection_wake().expect("wake listener");
    let mut sub = rx_node.detection_subscriber("radar").expect("subscriber");
    let tx_node = Ipc::new(&cfg, "alloc-tx", "pa").expect("node");
    let mut publ = tx_node.detection_publisher("radar").expect("publisher");
    let data = frames(40, 1);
    let opts = PublishOptions::default();
    let mut received = 0;
    let (mut wake_allocs, mut notifications) = (0, 0);
    // The tracker's event-mode wait: take the pending notifications, then read.
    let mut drain = |sub: &mut dyn DetectionSource| {
        let (n, got) = counted(|| wake.wait(std::time::Duration::ZERO).expect("wait"));
        wake_allocs += n;
        notifications += got;
        while sub.try_recv(&mut |_| received += 1).expect("receive") {}
    };
    // One thread: each pass publishes fewer frames than the subscriber queue holds, then drains.
    publish(1, &data, &mut publ, &opts, &|| false).expect("warm-up");
    drain(&mut sub);
    let mut total = 0;
    for _ in 0..5 {
        let (allocs, stats) =
            counted(|| publish(1, &data, &mut publ, &opts, &|| false).expect("publish"));
        total += allocs;
        assert_eq!(stats.frames, 41);
        drain(&mut sub);
    }
    assert_eq!(received, 6 * 41);
    assert_eq!(
        notifications,
        6 * 41,
        "one wake-up notification per frame sent"
    );
    assert_eq!(
        wake_allocs, 0,
        "waiting on the wake event allocates nothing"
    );

    // The same number of loans and sends on a raw iceoryx2 publisher, after the same warm-up.
    let raw_total = raw_iceoryx2_allocations(&cfg, "pa");
    drop((sub, publ, wake, rx_node, tx_node));
    remove_prefix_files(&prefix);
    assert!(
        raw_total > 0,
        "iceoryx2 0.10 allocates per loan; if this changes, tighten the test to 0"
    );
    assert_eq!(
        total, raw_total,
        "roadfuse's publish loop adds no allocation to iceoryx2's own ({total} vs raw {raw_total} for 205 frames)"
    );
}

/// The back-pressure handler path (issue 11, defect 4): a second subscriber that stopped
/// reading is given up on once (during the warm-up: one send timeout, one dead-node cleanup,
/// one warning); afterwards every frame is dropped for it by the handler, counted, and the
/// publish loop still allocates nothing beyond iceoryx2's own per-loan allocation.
#[test]
fn iceoryx2_publish_loop_past_a_stuck_reader_allocates_nothing_more() {
    use roadfuse_runtime::transport::{DetectionSink, SendPolicy};
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml");
    let prefix = format!("rfps_{}_", std::process::id());
    let cfg = ipc_config(&shipped, Some(&prefix), None).expect("config");
    let rx_node = Ipc::new(&cfg, "stuck-rx", "ps").expect("node");
    let mut sub = rx_node.detection_subscriber("radar").expect("subscriber");
    let mut stuck = rx_node
        .detection_subscriber("radar")
        .expect("stuck subscriber");
    let tx_node = Ipc::new(&cfg, "stuck-tx", "ps").expect("node");
    let mut publ = tx_node
        .detection_publisher_with("radar", SendPolicy::from_ms(20))
        .expect("publisher");
    // The stuck reader receives once (which connects it), then never again.
    assert!(!stuck.try_recv(&mut |_| {}).expect("receive"));
    let data = frames(40, 1);
    let opts = PublishOptions::default();
    let mut received = 0;
    let mut drain = |sub: &mut dyn DetectionSource| {
        while sub.try_recv(&mut |_| received += 1).expect("receive") {}
    };
    // Warm-up: 3 × 41 frames overflow the stuck reader's 64-frame queue once.
    for _ in 0..3 {
        publish(1, &data, &mut publ, &opts, &|| false).expect("warm-up");
        drain(&mut sub);
    }
    assert_eq!((publ.given_up(), publ.stuck_readers()), (1, 1));
    let undelivered_before = publ.undelivered();
    assert_eq!(undelivered_before, 3 * 41 - 64);
    let mut total = 0;
    for _ in 0..5 {
        let (allocs, stats) =
            counted(|| publish(1, &data, &mut publ, &opts, &|| false).expect("publish"));
        total += allocs;
        assert_eq!(
            (stats.frames, stats.undelivered, stats.given_up),
            (41, 41, 0)
        );
        drain(&mut sub);
    }
    assert_eq!(received, 8 * 41, "the reading subscriber got every frame");
    assert_eq!(publ.undelivered() - undelivered_before, 5 * 41);

    // The same number of loans and sends on a raw iceoryx2 publisher (no stuck reader).
    let raw_total = raw_iceoryx2_allocations(&cfg, "ps");
    drop((sub, stuck, publ, rx_node, tx_node));
    remove_prefix_files(&prefix);
    assert_eq!(
        total, raw_total,
        "the handler path adds no allocation to iceoryx2's own ({total} vs raw {raw_total} for 205 frames)"
    );
}

/// An observer on the sensor's tap (the recorder, the viewer; here one that never reads, so its
/// overflowing queue replaces frames) costs the publish loop one more loan and send per frame
/// and nothing else: iceoryx2's own per-loan allocation twice per frame, no more.
#[test]
fn iceoryx2_publish_loop_with_an_observer_on_the_tap_allocates_nothing_more() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml");
    let prefix = format!("rfpt_{}_", std::process::id());
    let cfg = ipc_config(&shipped, Some(&prefix), None).expect("config");
    let rx_node = Ipc::new(&cfg, "tap-rx", "pt").expect("node");
    let mut sub = rx_node.detection_subscriber("radar").expect("subscriber");
    let mut observer = rx_node
        .detection_tap_subscriber("radar")
        .expect("tap subscriber");
    let tx_node = Ipc::new(&cfg, "tap-tx", "pt").expect("node");
    let mut publ = tx_node.detection_publisher("radar").expect("publisher");
    assert!(!observer.try_recv(&mut |_| {}).expect("receive"));
    let data = frames(40, 1);
    let opts = PublishOptions::default();
    let mut received = 0;
    let mut drain = |sub: &mut dyn DetectionSource| {
        while sub.try_recv(&mut |_| received += 1).expect("receive") {}
    };
    // Warm-up past the tap's queue (256 frames), so that it overflows from then on.
    for _ in 0..8 {
        publish(1, &data, &mut publ, &opts, &|| false).expect("warm-up");
        drain(&mut sub);
    }
    let tapped_before = publ.tapped();
    let mut total = 0;
    for _ in 0..5 {
        let (allocs, stats) =
            counted(|| publish(1, &data, &mut publ, &opts, &|| false).expect("publish"));
        total += allocs;
        assert_eq!((stats.frames, stats.undelivered), (41, 0));
        drain(&mut sub);
    }
    assert_eq!(received, 13 * 41, "the tracker side got every frame");
    assert_eq!(
        publ.tapped() - tapped_before,
        5 * 41,
        "every frame was tapped"
    );
    assert_eq!(publ.tap_failed(), 0);
    let raw_total = raw_iceoryx2_allocations(&cfg, "pt");
    drop((sub, observer, publ, rx_node, tx_node));
    remove_prefix_files(&prefix);
    assert_eq!(
        total,
        2 * raw_total,
        "the tap adds one iceoryx2 loan per frame and nothing of roadfuse's ({total} vs 2 × raw {raw_total} for 205 frames)"
    );
}

/// The live driver's loop (`synth-driver --live`: paced on the deployment's clock, publishing
/// until stopped) allocates nothing per frame either: 500 live frames of 64 targets, counted after
/// a warm-up run, at 1000× real time so that the test takes well under a second of pacing.
#[test]
fn live_publish_loop_allocates_nothing() {
    use roadfuse_pipeline::synth::{
        LiveClock, LiveOptions, LiveSource, SynthOptions, publish_live,
    };
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let synth = SynthOptions {
        targets: 64,
        rate_hz: 10.0,
        frames: 0,
        sigma_m: 0.5,
        reports_motion: true,
        seed: 3,
    };
    let clock = LiveClock::now(1000.0);
    let src = LiveSource::new(synth, clock.anchor_stamp_ns);
    let (mut tx, mut rx) = channel_pair("radar", NEVER_FULL);
    let received = Arc::new(AtomicUsize::new(0));
    let eos = Arc::new(AtomicUsize::new(0));
    let consumer = {
        let (received, eos) = (Arc::clone(&received), Arc::clone(&eos));
        std::thread::spawn(move || {
            while eos.load(Ordering::Relaxed) < 2 {
                let got = rx
                    .try_recv(&mut |f| {
                        if f.is_end_of_stream() {
                            eos.fetch_add(1, Ordering::Relaxed);
                        } else {
                            received.fetch_add(1, Ordering::Relaxed);
                        }
                    })
                    .expect("receive");
                if !got {
                    std::thread::yield_now();
                }
            }
        })
    };
    let opts = LiveOptions {
        clock,
        stamp_offset_ns: 0,
        hostile_frames: 0,
        first_frame: None,
    };
    let warm_until = 100;
    let warm = publish_live(1, &src, &opts, &mut tx, &|| {
        received.load(Ordering::Relaxed) >= warm_until
    })
    .expect("warm-up");
    // The counted run stops once the consumer has every warm-up frame and 600 of its own.
    let until = warm.frames as usize + 600;
    let (allocs, stats) = counted(|| {
        publish_live(1, &src, &opts, &mut tx, &|| {
            received.load(Ordering::Relaxed) >= until
        })
        .expect("publish")
    });
    assert!(
        stats.frames >= 500,
        "{} live frames published",
        stats.frames
    );
    assert_eq!(
        allocs, 0,
        "{allocs} allocations publishing {} live frames",
        stats.frames
    );
    consumer.join().expect("consumer");
}
