//! The sending side of the datagram format: a recording's frames as datagrams to a UDP
//! address (what `roadfuse stream` does), so that the live path (`udp-ingest` → tracker) runs
//! end to end on one machine.
//!
//! The frames are the ones the file drivers publish ([`recording_frames`]: the radar's with
//! the calibration θ, the LiDAR's with the default CV options), one datagram each, numbered from
//! 0, then an end-of-stream datagram. In the site ENU frame they are bit for bit the file
//! driver's detections; in WGS84 they are the same points through the site's tangent frame
//! (to well under a millimetre, not bit for bit).
//!
//! Pacing: with a speed factor, by the frames' stamps on the monotonic clock (from a shared
//! anchor, like the drivers, or from the first frame). Without, as fast as is safe on loopback:
//! a fixed gap between datagrams ([`StreamOptions::gap_ns`], default 200 µs) so that a burst
//! never outruns the receiver's socket buffer, which `udp-ingest` raises to hold a whole
//! recording at the tracker's replay pace (see `docs/datagram-format.md`).

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::time::Duration;

use roadfuse_data::convert::SensorFrame;
use roadfuse_data::geodesy::{EnuFrame, Geodetic};
use roadfuse_data::recording::{CvOptions, RecordingError, cv_frames, radar_frames};
use roadfuse_data::transform::RadarCalibration;
use roadfuse_fusion::config::SensorSpec;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_wire::datagram::{
    self, DG_FLAG_END_OF_STREAM, DatagramError, DatagramHeader, FrameKind, MAX_DATAGRAM_LEN,
};
use roadfuse_wire::{Detection, MAX_DETECTIONS};

use super::convert::enu_to_wgs84;

/// The default gap between two datagrams when not paced by stamps, ns.
pub const DEFAULT_GAP_NS: i64 = 200_000;

/// How [`stream`] sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamOptions {
    /// The frame of the datagrams: [`FrameKind::Enu`] or [`FrameKind::Wgs84`].
    pub frame: FrameKind,
    /// The site origin (required for WGS84).
    pub origin: Option<Geodetic>,
    /// `Some(speed)`: pace by stamps at `speed` × real time; `None`: [`Self::gap_ns`] apart.
    pub realtime_speed: Option<f64>,
    /// Real time: the pacing anchor `(monotonic ns, sample ns)`, as the drivers'
    /// `--anchor-mono-ns`/`--anchor-stamp-ns`; `None` anchors at the first frame.
    pub anchor: Option<(i64, i64)>,
    /// Not paced by stamps: the gap between two datagrams, ns.
    pub gap_ns: i64,
}

impl Default for StreamOptions {
    fn default() -> Self {
        Self {
            frame: FrameKind::Enu,
            origin: None,
            realtime_speed: None,
            anchor: None,
            gap_ns: DEFAULT_GAP_NS,
        }
    }
}

/// What [`stream`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Datagrams sent, the end-of-stream one included.
    pub datagrams: u64,
    /// Detections sent.
    pub detections: u64,
    /// Sends the socket refused (counted, not retried: UDP is best effort).
    pub send_errors: u64,
    /// Stopped by `stop()` before the end (the end-of-stream datagram is still sent).
    pub interrupted: bool,
}

/// Why a stream could not be sent.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// Options that cannot work (a frame this sender cannot write, WGS84 without an origin).
    #[error("stream options: {0}")]
    Options(String),
    /// The recording could not be read.
    #[error(transparent)]
    Recording(#[from] RecordingError),
    /// A frame could not be encoded (names the field).
    #[error("frame {index}: {source}")]
    Encode {
        /// The frame index.
        index: usize,
        /// The codec's error.
        source: DatagramError,
    },
}

/// The frames the file driver of `sensor` publishes for `run` of `dataset`: the radar's with
/// `theta`, the CV LiDAR's with the default CV options. Which recording is the sensor's driver's
/// (`radar-driver`, `cv-bridge`), else, for a sensor fed over UDP, its noise group's (`radar`,
/// `lidar`).
pub fn recording_frames(
    dataset: &Path,
    run: &str,
    sensor: &SensorSpec,
    theta: RadarCalibration,
) -> Result<Vec<SensorFrame>, StreamError> {
    let driver = sensor.driver().map(|d| d.command);
    match (driver.as_deref(), sensor.group.as_str()) {
        (Some("radar-driver"), _) | (_, "radar") => {
            Ok(radar_frames(dataset, run, theta, sensor.id)?.0)
        }
        (Some("cv-bridge"), _) | (_, "lidar") => {
            Ok(cv_frames(dataset, run, &CvOptions::default(), sensor.id)?.0)
        }
        _ => Err(StreamError::Options(format!(
            "sensor {:?} (group {:?}): no recording of the dataset is its (its driver is not radar-driver or cv-bridge and its group is not radar or lidar)",
            sensor.name, sensor.group
        ))),
    }
}

/// Sleeps until monotonic time `t_ns`.
fn sleep_until(t_ns: i64) {
    let left = t_ns - monotonic_ns();
    if left > 0 {
        std::thread::sleep(Duration::from_nanos(left as u64));
    }
}

/// Sends `frames` of sensor `sensor_id` to `to` as datagrams numbered from 0, then an
/// end-of-stream datagram (sequence `frames.len()`, the last stamp). `stop()` ends early.
pub fn stream(
    sensor_id: u16,
    frames: &[SensorFrame],
    socket: &UdpSocket,
    to: SocketAddr,
    opts: &StreamOptions,
    stop: &dyn Fn() -> bool,
) -> Result<StreamStats, StreamError> {
    let site = match (opts.frame, opts.origin) {
        (FrameKind::Enu, _) => None,
        (FrameKind::Wgs84, Some(o)) => Some(EnuFrame::new(o)),
        (FrameKind::Wgs84, None) => {
            return Err(StreamError::Options(
                "--frame wgs84 needs the site origin".into(),
            ));
        }
        (FrameKind::Body, _) => {
            return Err(StreamError::Options(
                "--frame body: a recording's frames are site ENU; a body-frame sender carries its platform's pose (see docs/datagram-format.md)".into(),
            ));
        }
    };
    let mut bytes = vec![0u8; MAX_DATAGRAM_LEN];
    let mut records = vec![Detection::at(0.0, 0.0); MAX_DETECTIONS];
    let mut stats = StreamStats::default();
    let anchor = opts
        .anchor
        .or_else(|| frames.first().map(|f| (monotonic_ns(), f.stamp_ns)));
    let mut last_error_log_ns = i64::MIN;
    let mut send = |b: &[u8], stats: &mut StreamStats| match socket.send_to(b, to) {
        Ok(_) => {}
        Err(e) => {
            stats.send_errors += 1;
            let now = monotonic_ns();
            if now.saturating_sub(last_error_log_ns) >= 10_000_000_000 {
                last_error_log_ns = now;
                tracing::warn!(errors = stats.send_errors, "stream: sending to {to}: {e}");
            }
        }
    };
    let mut last_stamp = frames.first().map_or(0, |f| f.stamp_ns);
    for (i, f) in frames.iter().enumerate() {
        if stop() {
            stats.interrupted = true;
            break;
        }
        match (opts.realtime_speed, anchor) {
            (Some(speed), Some((m0, s0))) => {
                sleep_until(m0 + ((f.stamp_ns - s0) as f64 / speed) as i64);
            }
            _ if i > 0 && opts.gap_ns > 0 => {
                std::thread::sleep(Duration::from_nanos(opts.gap_ns as u64));
            }
            _ => {}
        }
        let n = f.detections.len().min(MAX_DETECTIONS);
        for (r, d) in records.iter_mut().zip(&f.detections[..n]) {
            *r = match &site {
                Some(s) => enu_to_wgs84(s, d),
                None => *d,
            };
        }
        let h = DatagramHeader::new(sensor_id, i as u64, f.stamp_ns, opts.frame);
        let len = datagram::encode(&h, &records[..n], &mut bytes)
            .map_err(|source| StreamError::Encode { index: i, source })?;
        send(&bytes[..len], &mut stats);
        stats.datagrams += 1;
        stats.detections += n as u64;
        last_stamp = f.stamp_ns;
    }
    let h = DatagramHeader::new(sensor_id, stats.datagrams, last_stamp, opts.frame)
        .with_flags(DG_FLAG_END_OF_STREAM);
    let len = datagram::encode(&h, &[], &mut bytes).map_err(|source| StreamError::Encode {
        index: frames.len(),
        source,
    })?;
    send(&bytes[..len], &mut stats);
    stats.datagrams += 1;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::udp::ingest::{Ingest, IngestConfig, ServeEnd, serve};
    use roadfuse_runtime::transport::{DetectionSource, channel_pair};

    fn frames() -> Vec<SensorFrame> {
        (0..30)
            .map(|k| SensorFrame {
                sensor_id: 2,
                stamp_ns: 1_000 + k * 100_000_000,
                arrival_ns: 1_000 + k * 100_000_000,
                detections: (0..(k as usize % 4))
                    .map(|i| {
                        Detection::at(10.0 + i as f64, -5.0 + k as f64 * 0.1)
                            .with_motion(3.0, 0.2 * i as f64)
                            .with_object_id(i as u32)
                    })
                    .collect(),
            })
            .collect()
    }

    /// Streams `frames()` in `frame` through a loopback socket into an ingest and returns what
    /// the ingest published.
    fn through_loopback(frame: FrameKind, origin: Option<Geodetic>) -> Vec<SensorFrame> {
        let rx_sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let to = rx_sock.local_addr().expect("addr");
        let src = frames();
        let sender = std::thread::spawn(move || {
            let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
            let opts = StreamOptions {
                frame,
                origin,
                ..StreamOptions::default()
            };
            stream(2, &src, &s, to, &opts, &|| false).expect("stream")
        });
        let (mut tx, mut rx) = channel_pair("lidar", 256);
        let mut ing = Ingest::new(IngestConfig {
            sensor_id: 2,
            sensor_name: "lidar".into(),
            frame,
            origin,
            heartbeat_after_ns: 0,
            log_interval_ns: 1_000_000_000,
            once: true,
            allow_from: Vec::new(),
        });
        assert_eq!(
            serve(&rx_sock, &mut ing, &mut tx, &|| false).expect("serve"),
            ServeEnd::EndOfStream
        );
        let stats = sender.join().expect("sender");
        assert_eq!(stats.datagrams, 31);
        assert_eq!(ing.stats().lost, 0);
        let mut out = Vec::new();
        while rx
            .try_recv(&mut |f| {
                out.push(SensorFrame {
                    sensor_id: f.header.sensor_id,
                    stamp_ns: f.header.stamp_ns,
                    arrival_ns: f.header.stamp_ns,
                    detections: f.detections().to_vec(),
                })
            })
            .expect("recv")
        {}
        assert_eq!(out.len(), 31);
        out
    }

    #[test]
    fn enu_stream_reaches_the_ingest_bit_for_bit() {
        let got = through_loopback(FrameKind::Enu, None);
        let want = frames();
        assert_eq!(&got[..30], &want[..]);
        assert!(got[30].detections.is_empty());
        assert_eq!(got[30].stamp_ns, want[29].stamp_ns);
    }

    #[test]
    fn wgs84_stream_reaches_the_ingest_within_a_millimetre() {
        let origin = Geodetic {
            lat_deg: 42.3,
            lon_deg: -83.7,
            alt_m: 260.0,
        };
        let got = through_loopback(FrameKind::Wgs84, Some(origin));
        for (g, w) in got.iter().zip(frames()) {
            assert_eq!(g.stamp_ns, w.stamp_ns);
            assert_eq!(g.detections.len(), w.detections.len());
            for (a, b) in g.detections.iter().zip(&w.detections) {
                assert!((a.x_m - b.x_m).abs() < 1e-3 && (a.y_m - b.y_m).abs() < 1e-3);
                assert!((a.heading_rad - b.heading_rad).abs() < 1e-9);
                assert_eq!(a.object_id, b.object_id);
            }
        }
    }

    #[test]
    fn options_that_cannot_work_are_refused() {
        let s = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let to = s.local_addr().expect("addr");
        for frame in [FrameKind::Wgs84, FrameKind::Body] {
            let opts = StreamOptions {
                frame,
                ..StreamOptions::default()
            };
            assert!(matches!(
                stream(2, &frames(), &s, to, &opts, &|| false),
                Err(StreamError::Options(_))
            ));
        }
    }
}
