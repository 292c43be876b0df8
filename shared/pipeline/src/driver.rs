//! The sensor drivers' publish loops, over any [`DetectionSink`]: how `radar-driver`,
//! `cv-bridge` and the synthetic driver publish (paper, "Data Preprocessing"), and the frame
//! sources they publish from.
//!
//! [`FrameSource`] is a streaming source: asked for its next frame it writes the detections
//! into the caller's buffer and returns [`Next::Frame`] with the stamp, [`Next::Idle`] when
//! there is nothing now (a live sensor that sees nothing), or [`Next::End`]. It fits a recording
//! converted up front (`roadfuse_data::recording`, a `&[SensorFrame]`), a generator
//! ([`crate::synth::SynthSource`]) and an unbounded live source alike; the driver SDK
//! (`roadfuse-sdk`) runs live sources, with heartbeats, on the same trait.
//!
//! [`publish`] / [`publish_from`] is the replay loop of the shipped drivers; it allocates
//! nothing per frame. Replay publishes as fast as the tracker takes frames (the transport's
//! back-pressure paces it), in the source's (stamp) order, whatever the arrival times. Real time
//! paces each frame by its arrival on the wall clock with a speed factor: a source that knows
//! when a frame reached the roadside unit ([`FrameSource::next_with_arrival`]; a recording whose
//! dataset has arrival times, `docs/dataset-format.md`) has the frame published at
//! `wall(arrival)`, any other at `wall(stamp)`; the frame's stamp is never changed. A sensor's
//! arrivals never go backwards (its link is FIFO), so each driver still publishes in stamp order;
//! across drivers sharing an anchor, the order is the arrival order. The pacing clock is a
//! [`PaceClock`] ([`MonotonicClock`] in the drivers, a fake one in tests, [`publish_paced`]).
//! The last frame carries end-of-stream. [`linger`] keeps an exiting driver's samples alive
//! until its readers are done.

use std::time::Duration;

use roadfuse_data::convert::SensorFrame;
use roadfuse_data::manifest::ManifestError;
use roadfuse_data::recording::RecordingError;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{DetectionSink, TransportError};
use roadfuse_wire::{Detection, FLAG_END_OF_STREAM, MAX_DETECTIONS};

use crate::PipelineError;

/// A recording error as a pipeline error, with the same message as when the recording
/// functions returned pipeline errors: a missing run or unusable CV poses are bad input, a
/// manifest or CSV failure a dataset error; an invalid arrivals file is bad input too.
impl From<RecordingError> for PipelineError {
    fn from(e: RecordingError) -> Self {
        match e {
            RecordingError::Manifest(m) => Self::Dataset(m),
            RecordingError::Csv(c) => Self::Dataset(ManifestError::from(c)),
            e @ (RecordingError::NoRun(_)
            | RecordingError::CvPoses { .. }
            | RecordingError::Arrivals(_)) => Self::Input(e.to_string()),
        }
    }
}

/// How a driver publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PublishOptions {
    /// `None`: replay as fast as the tracker takes frames. `Some(speed)`: pace by arrival times
    /// (stamps when the source has none) on the wall clock, `speed` × real time.
    pub realtime_speed: Option<f64>,
    /// How long to wait for the tracker to subscribe before giving up, ms.
    pub subscriber_timeout_ms: u64,
    /// Extra wall delay added to every frame in real time, ns (fault injection in tests).
    pub extra_delay_ns: i64,
    /// Real time: the shared pacing anchor `(monotonic ns, sample ns)`: a frame arriving at `a`
    /// (on the common time base; its stamp when it has no arrival) is due at
    /// `mono + (a − sample)/speed` ([`due_ns`]). All drivers of a run get the same anchor so that
    /// their streams stay aligned on sample time; `None` anchors this driver's first frame's
    /// stamp at the moment it is read (so a delayed first frame still waits its delay).
    pub anchor: Option<(i64, i64)>,
}

impl Default for PublishOptions {
    fn default() -> Self {
        Self {
            realtime_speed: None,
            subscriber_timeout_ms: 20_000,
            extra_delay_ns: 0,
            anchor: None,
        }
    }
}

/// What a driver did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PublishStats {
    /// Frames published, the end-of-stream frame included.
    pub frames: u64,
    /// Detections published.
    pub detections: u64,
    /// Whether the loop was stopped by a termination request before the end.
    pub interrupted: bool,
    /// Frames not delivered to a reader that stayed full beyond the send timeout, one per
    /// frame and reader ([`DetectionSink::undelivered`]).
    pub undelivered: u64,
    /// Stuck-reader episodes: how many times a reader was given up on.
    pub given_up: u64,
    /// Frames that reached no reader at all.
    pub reached_none: u64,
}

/// Shortest interval between two "reader stuck" warnings of one publish loop, ns.
const STUCK_WARN_INTERVAL_NS: i64 = 10_000_000_000;

/// A publish loop's view of the transport's delivery counters (undelivered, given up,
/// reached none) since the loop started, and the rate limit of its stuck-reader warning. Every
/// publish loop ([`publish_from`], [`crate::synth::publish_live`], the SDK's) notes it after
/// every send.
pub struct Delivery {
    base: (u64, u64, u64),
    last_warn_ns: i64,
}

impl Delivery {
    /// Starts counting from `sink`'s counters now.
    pub fn new(sink: &dyn DetectionSink) -> Self {
        Self {
            base: (sink.undelivered(), sink.given_up(), sink.reached_none()),
            last_warn_ns: i64::MIN,
        }
    }

    /// The counters since the start, into `stats`; warns (at most every 10 s) when a reader
    /// was newly given up on.
    pub fn note(&mut self, sensor_id: u16, sink: &dyn DetectionSink, stats: &mut PublishStats) {
        let base = self.base;
        let given_up = sink.given_up() - base.1;
        if given_up > stats.given_up {
            let now = monotonic_ns();
            if now.saturating_sub(self.last_warn_ns) >= STUCK_WARN_INTERVAL_NS {
                self.last_warn_ns = now;
                tracing::warn!(
                    sensor_id,
                    episodes = given_up,
                    undelivered = sink.undelivered() - base.0,
                    stuck_now = sink.stuck_readers(),
                    "a reader of sensor {sensor_id}'s detections stopped reading: its frames are dropped (counted) until it reads again; the other readers get every frame"
                );
            }
        }
        stats.undelivered = sink.undelivered() - base.0;
        stats.given_up = given_up;
        stats.reached_none = sink.reached_none() - base.2;
    }
}

/// Sends the end-of-stream marker (no detections) as frame `sequence`, stamped `stamp_ns`.
pub fn send_end_of_stream(
    sink: &mut dyn DetectionSink,
    sensor_id: u16,
    sequence: u64,
    stamp_ns: i64,
) -> Result<(), TransportError> {
    sink.send(&mut |frame| {
        frame.header.sensor_id = sensor_id;
        frame.header.sequence = sequence;
        frame.header.stamp_ns = stamp_ns;
        frame.header.flags = FLAG_END_OF_STREAM;
    })
}

/// The clock real-time pacing reads and waits on.
pub trait PaceClock {
    /// Now, ns (CLOCK_MONOTONIC for [`MonotonicClock`]).
    fn now_ns(&mut self) -> i64;
    /// Returns once the clock reads `t_ns` or later.
    fn sleep_until(&mut self, t_ns: i64);
}

/// The drivers' pacing clock: CLOCK_MONOTONIC, a coarse sleep then a short spin.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl PaceClock for MonotonicClock {
    fn now_ns(&mut self) -> i64 {
        monotonic_ns()
    }
    fn sleep_until(&mut self, t_ns: i64) {
        sleep_until(t_ns);
    }
}

/// When a frame that arrives at `pace_ns` (sample time; its stamp when it has no arrival) is
/// due on the pacing clock, for the anchor `(clock ns, sample ns)`, `speed` × real time and the
/// fault-injection delay.
pub fn due_ns(anchor: (i64, i64), pace_ns: i64, speed: f64, extra_delay_ns: i64) -> i64 {
    let (m0, s0) = anchor;
    m0 + ((pace_ns - s0) as f64 / speed) as i64 + extra_delay_ns
}

/// Sleeps until monotonic time `t_ns` (coarse sleep, then a short spin).
fn sleep_until(t_ns: i64) {
    loop {
        let now = monotonic_ns();
        let left = t_ns - now;
        if left <= 0 {
            return;
        }
        if left > 200_000 {
            std::thread::sleep(Duration::from_nanos((left - 100_000) as u64));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// What a [`FrameSource`] produced when asked for its next frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// A frame: its sample time on the common time base, ns, and how many detections were
    /// written to the front of the caller's buffer.
    Frame {
        /// Sample time of the frame, ns (a source's stamps never go backwards).
        stamp_ns: i64,
        /// Detections written, at most the buffer's length.
        count: usize,
    },
    /// Nothing now: a live sensor that sees nothing, or whose next scan is not there yet. The
    /// caller asks again (a live loop may first send a heartbeat, an empty frame that says the
    /// sensor is alive). A source returning `Idle` should first wait a little for its input
    /// (a socket read timeout, say, of a few milliseconds to a few tens), so that the caller
    /// does not spin and still checks its stop flag often.
    Idle,
    /// The source has ended: no frame follows (a recording's last frame was read, a bounded
    /// generator is through).
    End,
}

/// What a driver publishes, frame by frame, without allocating: a recording converted up front
/// ([`SensorFrame`] slices), a generator ([`crate::synth::SynthSource`]), or an unbounded live
/// source (a sensor's socket, which returns [`Next::Idle`] while it sees nothing and never
/// [`Next::End`]).
///
/// The caller owns the detection buffer (a frame's worth, [`MAX_DETECTIONS`]); the source
/// writes a frame's detections to its front and says how many.
pub trait FrameSource {
    /// The next frame, written into `out`, or why there is none.
    fn next(&mut self, out: &mut [Detection]) -> Next;

    /// [`FrameSource::next`] with, for a frame, when it reached the roadside unit on the common
    /// time base, ns, if the source knows (a recording with arrival times); real-time
    /// publishing paces the frame by it instead of its stamp. A source's arrivals never go
    /// backwards and are never before the frame's stamp. The default knows none: every frame
    /// arrives at its stamp.
    fn next_with_arrival(&mut self, out: &mut [Detection]) -> (Next, Option<i64>) {
        (self.next(out), None)
    }
}

/// A recording replays frame by frame: each call takes the first frame off the slice, with its
/// arrival time ([`SensorFrame::arrival_ns`]).
impl<'a> FrameSource for &'a [SensorFrame] {
    fn next(&mut self, out: &mut [Detection]) -> Next {
        self.next_with_arrival(out).0
    }

    fn next_with_arrival(&mut self, out: &mut [Detection]) -> (Next, Option<i64>) {
        let frames: &'a [SensorFrame] = self;
        let Some((first, rest)) = frames.split_first() else {
            return (Next::End, None);
        };
        *self = rest;
        let d = &first.detections;
        let n = d.len().min(out.len());
        out[..n].copy_from_slice(&d[..n]);
        let next = Next::Frame {
            stamp_ns: first.stamp_ns,
            count: n,
        };
        (next, Some(first.arrival_ns))
    }
}

/// Publishes `frames` (already in time order) and a final end-of-stream frame: [`publish_from`]
/// over a recording.
pub fn publish(
    sensor_id: u16,
    frames: &[SensorFrame],
    sink: &mut dyn DetectionSink,
    opts: &PublishOptions,
    stop: &dyn Fn() -> bool,
) -> Result<PublishStats, TransportError> {
    let mut src = frames;
    publish_from(sensor_id, &mut src, sink, opts, stop)
}

/// Publishes every frame of `src` until it ends, then a final end-of-stream frame. Waits for a
/// subscriber first. `stop()` returning true ends the loop early (the end-of-stream frame is
/// still sent: a replay that was stopped is over). In real time each frame is published when
/// it is due by its arrival time (its stamp when the source gives none, [`due_ns`]); the first
/// frame's stamp anchors the pacing unless [`PublishOptions::anchor`] is set. [`Next::Idle`] is
/// asked again (after checking `stop`); this loop sends no heartbeats, it is the replay loop of
/// the shipped drivers (a live driver uses the SDK's loop, which does).
///
/// The source writes each frame into a frame's worth of detections on this function's stack,
/// which are copied into the transport's slot; nothing is allocated per frame.
pub fn publish_from(
    sensor_id: u16,
    src: &mut dyn FrameSource,
    sink: &mut dyn DetectionSink,
    opts: &PublishOptions,
    stop: &dyn Fn() -> bool,
) -> Result<PublishStats, TransportError> {
    publish_paced(sensor_id, src, sink, opts, stop, &mut MonotonicClock)
}

/// [`publish_from`] paced on `clock` (the drivers use [`MonotonicClock`]; a test's fake clock
/// sees every due time without waiting).
pub fn publish_paced(
    sensor_id: u16,
    src: &mut dyn FrameSource,
    sink: &mut dyn DetectionSink,
    opts: &PublishOptions,
    stop: &dyn Fn() -> bool,
    clock: &mut dyn PaceClock,
) -> Result<PublishStats, TransportError> {
    if !sink.wait_for_subscriber(opts.subscriber_timeout_ms, stop) {
        return Err(TransportError::Disconnected {
            channel: format!(
                "sensor {sensor_id}: no subscriber within {} ms",
                opts.subscriber_timeout_ms
            ),
        });
    }
    let mut stats = PublishStats::default();
    let mut stage = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
    let mut anchor = opts.anchor;
    let mut last_stamp = 0;
    let mut seq = 0u64;
    let mut delivery = Delivery::new(sink);
    loop {
        if stop() {
            stats.interrupted = true;
            break;
        }
        let (next, arrival_ns) = src.next_with_arrival(&mut stage);
        let (stamp_ns, count) = match next {
            Next::Frame { stamp_ns, count } => (stamp_ns, count.min(MAX_DETECTIONS)),
            Next::Idle => {
                std::thread::yield_now();
                continue;
            }
            Next::End => break,
        };
        let start = *anchor.get_or_insert_with(|| (clock.now_ns(), stamp_ns));
        if let Some(speed) = opts.realtime_speed {
            let pace_ns = arrival_ns.unwrap_or(stamp_ns);
            clock.sleep_until(due_ns(start, pace_ns, speed, opts.extra_delay_ns));
        }
        sink.send(&mut |frame| {
            frame.header.sensor_id = sensor_id;
            frame.header.sequence = seq;
            frame.header.stamp_ns = stamp_ns;
            frame.detections[..count].copy_from_slice(&stage[..count]);
            frame.header.count = count as u32;
        })?;
        seq += 1;
        stats.frames += 1;
        stats.detections += count as u64;
        last_stamp = stamp_ns;
        delivery.note(sensor_id, sink, &mut stats);
    }
    send_end_of_stream(sink, sensor_id, stats.frames, last_stamp)?;
    stats.frames += 1;
    delivery.note(sensor_id, sink, &mut stats);
    Ok(stats)
}

/// Waits until every subscriber that still reads has gone (the tracker finished with the
/// stream) or `timeout_ms` passed, so that an exiting driver never takes undelivered samples
/// with it; readers the publisher gave up on (stuck) are not waited for.
pub fn linger(sink: &dyn DetectionSink, timeout_ms: u64, stop: &dyn Fn() -> bool) {
    let deadline = monotonic_ns() + timeout_ms as i64 * 1_000_000;
    while sink.subscribers() > sink.stuck_readers() && monotonic_ns() < deadline && !stop() {
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_runtime::transport::{DetectionSource, channel_pair};

    /// A pacing clock that never waits: it jumps to each due time and remembers it.
    struct FakeClock {
        now_ns: i64,
        due: Vec<i64>,
    }

    impl PaceClock for FakeClock {
        fn now_ns(&mut self) -> i64 {
            self.now_ns
        }
        fn sleep_until(&mut self, t_ns: i64) {
            self.due.push(t_ns);
            self.now_ns = self.now_ns.max(t_ns);
        }
    }

    const MS: i64 = 1_000_000;

    /// Frames of `sensor_id` stamped `stamps_ms` arriving at `arrivals_ms`, one detection each
    /// (its x the frame's index, to see the frames come out unchanged).
    fn recording(sensor_id: u16, stamps_ms: &[i64], arrivals_ms: &[i64]) -> Vec<SensorFrame> {
        stamps_ms
            .iter()
            .zip(arrivals_ms)
            .enumerate()
            .map(|(k, (s, a))| SensorFrame {
                arrival_ns: a * MS,
                ..SensorFrame::new(sensor_id, s * MS, vec![Detection::at(k as f64, 0.0)])
            })
            .collect()
    }

    /// Publishes `frames` in real time on a fake clock; returns the due times and the frames
    /// the reader got (sensor, stamp, first detection's x), the end-of-stream frame left out.
    fn publish_on_fake_clock(
        frames: &[SensorFrame],
        opts: &PublishOptions,
    ) -> (Vec<i64>, Vec<(u16, i64, f64)>) {
        let (mut tx, mut rx) = channel_pair("paced", 64);
        let mut clock = FakeClock {
            now_ns: 5_000 * MS,
            due: Vec::new(),
        };
        let mut src = frames;
        let stats = publish_paced(2, &mut src, &mut tx, opts, &|| false, &mut clock)
            .unwrap_or_else(|e| panic!("publish: {e}"));
        assert_eq!(stats.frames, frames.len() as u64 + 1);
        let mut got = Vec::new();
        while rx
            .try_recv(&mut |f| {
                if !f.is_end_of_stream() {
                    let x = f.detections().first().map_or(f64::NAN, |d| d.x_m);
                    got.push((f.header.sensor_id, f.header.stamp_ns, x));
                }
            })
            .unwrap_or_else(|e| panic!("receive: {e}"))
        {}
        (clock.due, got)
    }

    #[test]
    fn real_time_publishes_each_frame_at_its_arrival_with_its_stamp_unchanged() {
        // V2X: stamps every 100 ms, delays 250, 120, 300, 60 ms; the link is FIFO, so the
        // second frame waits for the first (arrival max(220, 250) = 250).
        let stamps = [0, 100, 200, 300];
        let arrivals = [250, 250, 500, 500];
        let frames = recording(2, &stamps, &arrivals);
        let opts = PublishOptions {
            realtime_speed: Some(2.0),
            anchor: Some((1_000 * MS, 0)),
            ..PublishOptions::default()
        };
        let (due, got) = publish_on_fake_clock(&frames, &opts);
        // Due at 1000 ms + arrival / 2 (two times real time).
        assert_eq!(due, vec![1_125 * MS, 1_125 * MS, 1_250 * MS, 1_250 * MS]);
        let want: Vec<(u16, i64, f64)> = stamps
            .iter()
            .enumerate()
            .map(|(k, s)| (2, s * MS, k as f64))
            .collect();
        assert_eq!(got, want, "stamp order, stamps and detections unchanged");
    }

    #[test]
    fn two_sensors_on_one_anchor_come_out_in_arrival_order_not_stamp_order() {
        // The radar scans at 40 ms + k·100 ms and arrives 30 ms later; the LiDAR frames at
        // k·100 ms arrive 180–260 ms later.
        let radar = recording(1, &[40, 140, 240, 340], &[70, 170, 270, 370]);
        let lidar = recording(2, &[0, 100, 200, 300], &[260, 280, 380, 480]);
        let opts = PublishOptions {
            realtime_speed: Some(1.0),
            anchor: Some((0, 0)),
            ..PublishOptions::default()
        };
        let (due_radar, _) = publish_on_fake_clock(&radar, &opts);
        let (due_lidar, _) = publish_on_fake_clock(&lidar, &opts);
        let mut published: Vec<(i64, u16, i64)> = Vec::new();
        for (frames, due) in [(&radar, &due_radar), (&lidar, &due_lidar)] {
            for (f, d) in frames.iter().zip(due) {
                published.push((*d, f.sensor_id, f.stamp_ns / MS));
            }
        }
        published.sort();
        let order: Vec<(u16, i64)> = published.iter().map(|p| (p.1, p.2)).collect();
        // By arrival: 70 r40, 170 r140, 260 l0, 270 r240, 280 l100, 370 r340, 380 l200, 480 l300.
        assert_eq!(
            order,
            vec![
                (1, 40),
                (1, 140),
                (2, 0),
                (1, 240),
                (2, 100),
                (1, 340),
                (2, 200),
                (2, 300)
            ]
        );
        let mut by_stamp = order.clone();
        by_stamp.sort_by_key(|(_, s)| *s);
        assert_ne!(order, by_stamp, "arrival order differs from stamp order");
    }

    #[test]
    fn without_arrivals_frames_are_paced_by_their_stamps_and_replay_is_not_paced() {
        // A source that knows no arrival times (the trait's default).
        struct Stamps(std::vec::IntoIter<i64>);
        impl FrameSource for Stamps {
            fn next(&mut self, _: &mut [Detection]) -> Next {
                match self.0.next() {
                    Some(stamp_ns) => Next::Frame { stamp_ns, count: 0 },
                    None => Next::End,
                }
            }
        }
        let (mut tx, _rx) = channel_pair("paced", 64);
        let mut clock = FakeClock {
            now_ns: 7 * MS,
            due: Vec::new(),
        };
        let opts = PublishOptions {
            realtime_speed: Some(4.0),
            extra_delay_ns: 3 * MS,
            ..PublishOptions::default()
        };
        let mut src = Stamps(vec![100 * MS, 180 * MS, 500 * MS].into_iter());
        publish_paced(1, &mut src, &mut tx, &opts, &|| false, &mut clock)
            .unwrap_or_else(|e| panic!("publish: {e}"));
        // Anchored at the first frame (7 ms, 100 ms): 7 + (s − 100)/4 + 3 ms.
        assert_eq!(clock.due, vec![10 * MS, 30 * MS, 110 * MS]);

        // Replay: no pacing, whatever the arrivals.
        let frames = recording(2, &[0, 100], &[900, 950]);
        let (due, got) = publish_on_fake_clock(&frames, &PublishOptions::default());
        assert!(due.is_empty(), "{due:?}");
        assert_eq!(got.len(), 2);
    }

    #[test]
    fn a_delayed_first_frame_waits_its_delay_from_its_own_anchor() {
        let frames = recording(2, &[1_000, 1_100], &[1_200, 1_250]);
        let opts = PublishOptions {
            realtime_speed: Some(1.0),
            ..PublishOptions::default()
        };
        let (due, _) = publish_on_fake_clock(&frames, &opts);
        // Anchor (5000 ms on the clock, stamp 1000 ms): due at 5000 + arrival − 1000.
        assert_eq!(due, vec![5_200 * MS, 5_250 * MS]);
    }
}
