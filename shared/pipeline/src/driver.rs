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
//! back-pressure paces it); real time paces frames by their stamps on the wall clock with a
//! speed factor. The last frame carries end-of-stream. [`linger`] keeps an exiting driver's
//! samples alive until its readers are done.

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
/// manifest or CSV failure a dataset error.
impl From<RecordingError> for PipelineError {
    fn from(e: RecordingError) -> Self {
        match e {
            RecordingError::Manifest(m) => Self::Dataset(m),
            RecordingError::Csv(c) => Self::Dataset(ManifestError::from(c)),
            e @ (RecordingError::NoRun(_) | RecordingError::CvPoses { .. }) => {
                Self::Input(e.to_string())
            }
        }
    }
}

/// How a driver publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PublishOptions {
    /// `None`: replay as fast as the tracker takes frames. `Some(speed)`: pace by stamps on the
    /// wall clock, `speed` × real time.
    pub realtime_speed: Option<f64>,
    /// How long to wait for the tracker to subscribe before giving up, ms.
    pub subscriber_timeout_ms: u64,
    /// Extra wall delay added to every frame in real time, ns (fault injection in tests).
    pub extra_delay_ns: i64,
    /// Real time: the shared pacing anchor `(monotonic ns, sample ns)`: a frame stamped `s` is
    /// due at `mono + (s − sample)/speed`. All drivers of a run get the same anchor so that their
    /// streams stay aligned on sample time; `None` anchors at this driver's first frame.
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
}

/// A recording replays frame by frame: each call takes the first frame off the slice.
impl<'a> FrameSource for &'a [SensorFrame] {
    fn next(&mut self, out: &mut [Detection]) -> Next {
        let frames: &'a [SensorFrame] = self;
        let Some((first, rest)) = frames.split_first() else {
            return Next::End;
        };
        *self = rest;
        let d = &first.detections;
        let n = d.len().min(out.len());
        out[..n].copy_from_slice(&d[..n]);
        Next::Frame {
            stamp_ns: first.stamp_ns,
            count: n,
        }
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
/// still sent: a replay that was stopped is over). In real time the first frame anchors the
/// pacing (unless [`PublishOptions::anchor`] is set). [`Next::Idle`] is asked again (after
/// checking `stop`); this loop sends no heartbeats, it is the replay loop of the shipped
/// drivers (a live driver uses the SDK's loop, which does).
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
        let (stamp_ns, count) = match src.next(&mut stage) {
            Next::Frame { stamp_ns, count } => (stamp_ns, count.min(MAX_DETECTIONS)),
            Next::Idle => {
                std::thread::yield_now();
                continue;
            }
            Next::End => break,
        };
        let (m0, s0) = *anchor.get_or_insert_with(|| (monotonic_ns(), stamp_ns));
        if let Some(speed) = opts.realtime_speed {
            let due = m0 + ((stamp_ns - s0) as f64 / speed) as i64 + opts.extra_delay_ns;
            sleep_until(due);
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
