//! A live run simulated offline (issue 14): the tracker node ([`run_tracker`], the same code
//! as the `tracker` process) in real-time mode on a simulated clock, each sensor frame
//! delivered at its arrival time ([`SensorFrame::arrival_ns`]). What a roadside unit would
//! have computed live — late frames dropped or folded in, steps fired by deadline or eagerly —
//! computed deterministically and as fast as the CPU allows, so the experiments can score it.
//!
//! The clock is the common (sample) time base itself: the node's "monotonic now" is a sample
//! time, and a frame is readable once the clock has reached its arrival. The first input moves
//! the clock forward by [`TICK_NS`] every time the node polls it, so steps fire by deadline at
//! most one tick late; nothing depends on the wall clock or on thread timing.

use std::collections::VecDeque;
use std::io::Write;
use std::sync::Arc;

use roadfuse_data::convert::SensorFrame;
use roadfuse_fusion::TrackerConfig;
use roadfuse_runtime::clock::{Clock, SimClock};
use roadfuse_runtime::scheduler::SchedulerConfig;
use roadfuse_runtime::transport::{DetectionSource, TrackSink, TransportError};
use roadfuse_wire::{DetectionFrame, FLAG_END_OF_STREAM, MAX_DETECTIONS, TrackFrame};

use crate::fusion_loop::{Input, NodeOptions, TrackerReport, run_tracker};
use crate::{PipelineError, SensorStream};

/// How far the simulated clock moves per poll of the first input, ns (1 ms).
pub const TICK_NS: i64 = 1_000_000;

/// One sensor's frames, each readable from its arrival time on, then its end of stream (with
/// the last frame). The frame is published (`publish_mono_ns`) at its arrival.
struct ArrivalSource {
    frames: VecDeque<SensorFrame>,
    sensor_id: u16,
    sequence: u64,
    last_stamp_ns: i64,
    last_arrival_ns: i64,
    ended: bool,
    clock: Arc<SimClock>,
    /// Whether this input moves the clock.
    ticks: bool,
    scratch: Box<DetectionFrame>,
}

impl DetectionSource for ArrivalSource {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        if self.ticks {
            self.clock.advance(TICK_NS);
        }
        let now = self.clock.now_ns();
        if let Some(f) = self.frames.front() {
            if f.arrival_ns > now {
                return Ok(false);
            }
            self.scratch
                .reset(self.sensor_id, self.sequence, f.stamp_ns);
            for d in f.detections.iter().take(MAX_DETECTIONS) {
                // The frame holds MAX_DETECTIONS: `take` keeps the push within it.
                let _ = self.scratch.push(*d);
            }
            self.scratch.header.publish_mono_ns = f.arrival_ns;
            self.last_stamp_ns = f.stamp_ns;
            self.last_arrival_ns = f.arrival_ns;
            self.frames.pop_front();
            self.sequence += 1;
            read(&self.scratch);
            return Ok(true);
        }
        if self.ended || self.last_arrival_ns > now {
            return Ok(false);
        }
        self.scratch
            .reset(self.sensor_id, self.sequence, self.last_stamp_ns);
        self.scratch.header.flags = FLAG_END_OF_STREAM;
        self.scratch.header.publish_mono_ns = now;
        self.ended = true;
        read(&self.scratch);
        Ok(true)
    }

    fn is_disconnected(&self) -> bool {
        false
    }
}

/// The live track frames of a simulated run: built (so the node's end-to-end latency is
/// measured on the simulated clock) and dropped.
struct Discard(Box<TrackFrame>);

impl TrackSink for Discard {
    fn send(&mut self, build: &mut dyn FnMut(&mut TrackFrame)) -> Result<(), TransportError> {
        self.0.header.count = 0;
        self.0.header.truncated = 0;
        build(&mut self.0);
        Ok(())
    }
}

/// Runs the tracker node on `streams` as a live run would have: real-time mode (`sched.mode`
/// must be [`roadfuse_runtime::scheduler::Mode::RealTime`]), every frame delivered at its
/// arrival time on a simulated clock. Writes the track log to `log` and returns the node's
/// report; `stop()` ends the run early ([`TrackerReport::interrupted`]).
pub fn run_simulated_live(
    cfg: TrackerConfig,
    sched: SchedulerConfig,
    streams: Vec<SensorStream>,
    log: &mut dyn Write,
    stop: &dyn Fn() -> bool,
) -> Result<TrackerReport, PipelineError> {
    if !matches!(
        sched.mode,
        roadfuse_runtime::scheduler::Mode::RealTime { .. }
    ) {
        return Err(PipelineError::Config(
            "a simulated live run needs the real-time scheduler mode".into(),
        ));
    }
    // The clock starts one tick before the first arrival.
    let first = streams
        .iter()
        .filter_map(|s| s.frames.first().map(|f| f.arrival_ns))
        .min()
        .unwrap_or(0);
    let clock = Arc::new(SimClock::new(first.saturating_sub(TICK_NS)));
    let inputs = streams
        .into_iter()
        .enumerate()
        .map(|(i, s)| Input {
            sensor_id: s.sensor_id,
            name: s.name,
            source: Box::new(ArrivalSource {
                frames: s.frames.into(),
                sensor_id: s.sensor_id,
                sequence: 0,
                last_stamp_ns: first,
                last_arrival_ns: i64::MIN,
                ended: false,
                clock: Arc::clone(&clock),
                ticks: i == 0,
                scratch: DetectionFrame::boxed(s.sensor_id, 0, 0),
            }),
        })
        .collect();
    let mut sink = Discard(TrackFrame::boxed(0, 0));
    let clock_ref: &dyn Clock = clock.as_ref();
    run_tracker(
        cfg,
        sched,
        inputs,
        &mut sink,
        log,
        clock_ref,
        stop,
        &NodeOptions {
            health_interval_ns: 0,
            ..NodeOptions::default()
        },
    )
}
