//! The fusion loop of the tracker process, over any transport: receive detection frames from
//! every sensor of the method, run the deterministic scheduler and `Tracker::step`, publish a
//! `TrackFrame` per step, write the confirmed tracks to the CSV track log, and record latency
//! histograms (DESIGN §5, §8).
//!
//! Latency metrics, all CLOCK_MONOTONIC ns, recorded into preallocated histograms:
//! - `transport_<sensor>`: frame received − frame published, per sensor;
//! - `scheduler_wait`: step fired − newest contributing frame received;
//! - `update_loop`: the duration of `Tracker::step`;
//! - `track_published`: track frame published − newest contributing frame published (the
//!   probe of `bench pipeline` measures `end_to_end`, to the track frame received).
//!
//! Back-pressure: a sensor's subscriber is only read while the scheduler has room for it, so a
//! sensor running ahead waits in its transport queue (and then its driver blocks) instead of
//! frames being dropped.
//!
//! Robustness (issue 11):
//! - every frame passes the input boundary ([`roadfuse_runtime::boundary::InputGuard`]) before
//!   the scheduler; bad frames and detections are dropped and counted, with rate-limited
//!   warnings. Input never ends the node: an unknown or wrong sensor id, random bytes, a
//!   [`roadfuse_fusion::StepError`] are counted and logged. Only real faults (configuration,
//!   the track log's I/O, the transport) return an error;
//! - one loop iteration fires at most [`MAX_STEPS_PER_ITERATION`] steps, checks `stop()`
//!   between them and goes back to receiving; a long run of empty steps is skipped in O(1)
//!   while the tracker holds no track (the track log is the same as if they had fired);
//! - in real-time mode a step due only by its deadline fires only after the inputs were read
//!   down to what had arrived when the iteration began, so a stalled node (SIGSTOP) reads its
//!   queued frames before it closes their windows;
//! - a clock resync whose new time base is behind the steps already fired restarts the step
//!   grid and the tracker (its tracks are dropped; counted in [`TrackerReport::tracker_resets`]);
//! - the track log is written in whole lines and flushed every
//!   [`NodeOptions::flush_interval_ns`] and whenever the node is idle;
//! - [`NodeOptions::tick`] is called once per iteration (a watchdog hook), and
//!   [`NodeOptions::on_health`] receives a [`Status`] snapshot every
//!   [`NodeOptions::health_interval_ns`] and once at exit.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use roadfuse_data::track_record::TrackRecord;
use roadfuse_fusion::{TrackerConfig, TrackerStats};
use roadfuse_runtime::boundary::{
    BoundaryConfig, DropReason, InputGuard, SensorBoundaryStats, Verdict,
};
use roadfuse_runtime::clock::Clock;
use roadfuse_runtime::engine::{Engine, EngineError, EngineStats};
use roadfuse_runtime::latency::{LatencySet, Metric};
use roadfuse_runtime::scheduler::{
    Mode, Offer, Presence, Scheduler, SchedulerConfig, SchedulerStats,
};
use roadfuse_runtime::transport::{DetectionSource, MAX_WAIT, TrackSink, Wake, idle};
use roadfuse_wire::{DetectionFrame, FLAG_END_OF_STREAM, MAX_TRACKS};

use crate::PipelineError;
use crate::health::{STATUS_VERSION, SensorState, SensorStatus, Status};

/// Logs each input whose presence changed since `logged` (once per transition): absent (silent
/// past its liveness timeout: steps fire without it), back (fused again), ended (debug).
fn log_presence(scheduler: &Scheduler, inputs: &[Input], logged: &mut [Presence]) {
    for (i, input) in inputs.iter().enumerate() {
        let Some(view) = scheduler.sensor_view(i) else {
            continue;
        };
        let (was, now) = (logged[i], view.presence);
        if was == now {
            continue;
        }
        logged[i] = now;
        let restarts = scheduler.stats().sensors[i].restarts;
        match (was, now) {
            (_, Presence::Absent) => tracing::warn!(
                sensor = %input.name,
                watermark_ns = ?view.watermark_ns,
                "sensor {} is absent: silent past its liveness timeout; steps fire without it until it sends again",
                input.name
            ),
            (Presence::Absent | Presence::Ended, Presence::Live) => tracing::info!(
                sensor = %input.name,
                restarts,
                "sensor {} is back: its frames are fused again",
                input.name
            ),
            // Normal at the end of every replay: not worth a line per sensor per run.
            (_, Presence::Ended) => {
                tracing::debug!(sensor = %input.name, "sensor {} ended its stream", input.name)
            }
            _ => {}
        }
    }
}

/// Most steps one loop iteration fires before it receives again and looks at `stop()`.
pub const MAX_STEPS_PER_ITERATION: usize = 32;

/// The smallest future bound in replay mode, ns (one hour): a recording may hold gaps of that
/// length in one sensor's stream (a vehicle out of range), which replay cannot tell from a
/// clock fault by the wall clock.
pub const REPLAY_MIN_FUTURE_NS: i64 = 3_600_000_000_000;

/// Most frames read from one input per loop iteration.
const RECV_BURST: usize = 16;

/// A wall gap between two loop iterations longer than this is reported as a stall, ns.
const STALL_NS: i64 = 1_000_000_000;

/// Rate limit of the step-error and sensor-id warnings, ns.
const WARN_INTERVAL_NS: i64 = 10_000_000_000;

/// One sensor input of the tracker node.
pub struct Input {
    /// Sensor id (as in the frame headers and the tracker configuration).
    pub sensor_id: u16,
    /// Sensor name (for metric names and messages).
    pub name: String,
    /// Where its frames come from.
    pub source: Box<dyn DetectionSource>,
}

/// What the node did.
#[derive(Debug)]
pub struct TrackerReport {
    /// Scheduler counters (steps, per-sensor accepted/late/overflow/restarts).
    pub scheduler: SchedulerStats,
    /// Tracker counters (of the last tracker, after a reset).
    pub tracker: TrackerStats,
    /// Rollback counters (late frames folded in by re-running steps).
    pub engine: EngineStats,
    /// Frames received per sensor, in input order.
    pub received: Vec<(String, u64)>,
    /// Input-boundary counters per sensor, in input order.
    pub boundary: Vec<SensorBoundaryStats>,
    /// Steps the tracker refused (counted, never fatal).
    pub step_errors: u64,
    /// Times the tracker was restarted because the time base went back for good.
    pub tracker_resets: u64,
    /// Track-log rows written.
    pub track_rows: u64,
    /// Distinct confirmed track ids seen.
    pub confirmed_tracks: u64,
    /// The latency histograms.
    pub latency: LatencySet,
    /// Whether a termination request ended the run early.
    pub interrupted: bool,
    /// From the first frame received to the last step published, ns (0 without input).
    pub active_ns: i64,
    /// Track frames published (every step fired, re-runs included; a refused step publishes
    /// none).
    pub track_frames: u64,
    /// Per sensor, in input order: replay only, whether its publisher left without its
    /// end-of-stream frame (a driver that died, or whose end of stream a stuck tracker was not
    /// given): the sensor was then ended, so that the run finishes instead of waiting forever.
    pub publisher_gone: Vec<(String, bool)>,
}

/// How the node waits, what it keeps, and its hooks.
#[derive(Clone, Copy)]
pub struct NodeOptions<'a> {
    /// Event-mode wait; `None`: busy-poll.
    pub wake: Option<&'a dyn Wake>,
    /// Keep up to this many raw samples per latency metric (0: none).
    pub keep_samples: usize,
    /// Record latency only for frames and steps stamped at or after this sample time, ns (a
    /// benchmark's warm-up is left out); `i64::MIN` records everything.
    pub record_from_ns: i64,
    /// The input boundary's settings.
    pub boundary: BoundaryConfig,
    /// The track log is flushed at least this often while steps fire, ns (default 1 s), and
    /// whenever the node is idle.
    pub flush_interval_ns: i64,
    /// Called once per loop iteration with CLOCK_MONOTONIC now, ns (a watchdog hook).
    pub tick: Option<&'a dyn Fn(i64)>,
    /// Period of the health snapshot, ns (default 5 s; 0: off).
    pub health_interval_ns: i64,
    /// Receives each health snapshot, and a final one at exit.
    pub on_health: Option<&'a dyn Fn(&Status)>,
    /// Run name written into the health snapshot.
    pub run: &'a str,
    /// Whether the node writes [`TRACK_LOG_HEADER`] first (false when the writer adds it itself,
    /// as [`crate::track_log::RotatingFile`] does at the top of every file).
    pub log_header: bool,
    /// Write each latency metric's V2 log (`<dir>/<metric>.hlog`) with one interval per health
    /// period, flushed at each period, instead of one interval per run at the end.
    pub latency_interval_dir: Option<&'a std::path::Path>,
}

impl Default for NodeOptions<'_> {
    fn default() -> Self {
        Self {
            wake: None,
            keep_samples: 0,
            record_from_ns: i64::MIN,
            boundary: BoundaryConfig::default(),
            flush_interval_ns: 1_000_000_000,
            tick: None,
            health_interval_ns: 5_000_000_000,
            on_health: None,
            run: "",
            log_header: true,
            latency_interval_dir: None,
        }
    }
}

/// Header of the CSV track log (defined with its record in `roadfuse_data::track_record`).
pub use roadfuse_data::track_record::TRACK_LOG_HEADER;

/// The track log file of a run inside `out`.
pub fn track_log_path(out: &Path, run: &str) -> PathBuf {
    out.join(format!("tracks_{run}.csv"))
}

/// The counters of one health interval (what changed since the last snapshot).
struct HealthState {
    start_ns: i64,
    last_ns: i64,
    steps_at_last: u64,
    accepted_at_last: Vec<u64>,
    late_at_last: Vec<u64>,
    invalid_at_last: Vec<u64>,
    presence_at_last: Vec<Presence>,
    stall_max_ns: i64,
    step_errors_at_last: u64,
    update: Metric,
    confirmed_last_step: u64,
}

/// The track log's writer: the final output of every step, in whole lines, and the counts of
/// what was written. An I/O error is kept and returned by the loop at its next check.
struct LogOut<'w> {
    log: &'w mut dyn Write,
    /// One step's lines, written to the log in one call so the log only ever holds whole
    /// lines.
    lines: String,
    rows: u64,
    /// Bitset of confirmed ids seen (ids are small consecutive integers from 1); it grows only
    /// when a new id exceeds its size, i.e. rarely.
    seen: Vec<u64>,
    confirmed_ids: u64,
    error: Option<std::io::Error>,
}

impl LogOut<'_> {
    /// Writes every output the engine has made final (the last revision of each step, so the
    /// log is what a replay of the same frames writes). Returns whether anything was written.
    fn write_finals(&mut self, engine: &mut Engine) -> bool {
        let mut wrote = false;
        while let Some(f) = engine.next_final() {
            if self.error.is_some() {
                continue;
            }
            self.lines.clear();
            for t in f.tracks {
                // Writing into a String cannot fail.
                let _ = TrackRecord::of_track(f.k, f.t_k_ns, t).write_line(&mut self.lines);
                self.rows += 1;
                let (word, bit) = ((t.id / 64) as usize, t.id % 64);
                if word >= self.seen.len() {
                    self.seen.resize(word * 2 + 1, 0);
                }
                if self.seen[word] & (1 << bit) == 0 {
                    self.seen[word] |= 1 << bit;
                    self.confirmed_ids += 1;
                }
            }
            if let Err(e) = self.log.write_all(self.lines.as_bytes()) {
                self.error = Some(e);
            }
            wrote = true;
        }
        wrote
    }

    /// The first write error, if there was one.
    fn check(&mut self) -> Result<(), PipelineError> {
        match self.error.take() {
            Some(e) => Err(PipelineError::io("track log")(e)),
            None => Ok(()),
        }
    }
}

/// Mutable state shared by the receive callback and the step loop.
struct Node<'c> {
    engine: Engine,
    guard: InputGuard,
    out: LogOut<'c>,
    latency: LatencySet,
    clock: &'c dyn Clock,
    record_from_ns: i64,
    names: Vec<String>,
    received: Vec<u64>,
    step_errors: u64,
    tracker_resets: u64,
    last_step_warn_ns: Option<i64>,
    /// Replay: sensors ended because their publisher left without an end-of-stream frame.
    publisher_gone: Vec<bool>,
    /// The end-of-stream frame offered for such a sensor (allocated once, here).
    eos_scratch: Box<DetectionFrame>,
    first_recv_ns: Option<i64>,
}

impl Node<'_> {
    /// Checks one received frame at the boundary and offers it to the scheduler.
    /// Replay: sensor `i`'s publisher has left and nothing of it is left to read, but its
    /// end-of-stream frame never came. A replay waits for every sensor's end of stream, so the
    /// sensor is ended here (at its newest stamp), reported and logged: the run finishes with
    /// what arrived, and says why, instead of waiting for the sensor timeout.
    fn end_departed_sensor(&mut self, i: usize, sensor_id: u16) {
        let Some(view) = self.engine.scheduler().sensor_view(i) else {
            return;
        };
        if view.presence == Presence::Ended {
            return;
        }
        self.eos_scratch
            .reset(sensor_id, 0, view.watermark_ns.unwrap_or(0));
        self.eos_scratch.header.flags = FLAG_END_OF_STREAM;
        let offered = self.engine.offer(&self.eos_scratch, self.clock.now_ns());
        self.publisher_gone[i] = true;
        tracing::warn!(
            sensor = %self.names[i],
            ?offered,
            "the sensor's publisher left without its end-of-stream frame: ending the sensor"
        );
    }

    fn receive(&mut self, i: usize, frame: &DetectionFrame) {
        let recv = self.clock.now_ns();
        self.first_recv_ns.get_or_insert(recv);
        let verdict = self.guard.check(i, frame, recv);
        match verdict {
            Verdict::Drop(reason) => self.warn_drop(i, reason, recv),
            Verdict::Accept {
                invalid,
                out_of_site,
                implausible,
                resynced,
                ..
            } => {
                if invalid > 0 {
                    self.warn_drop(i, DropReason::DetectionInvalid, recv);
                }
                if out_of_site > 0 {
                    self.warn_drop(i, DropReason::OutOfSite, recv);
                }
                if implausible > 0 {
                    self.warn_drop(i, DropReason::Implausible, recv);
                }
                if frame.header.stamp_ns >= self.record_from_ns {
                    self.latency
                        .metric_mut(i)
                        .record(recv - frame.header.publish_mono_ns);
                }
                let keep = |j: usize, _: &roadfuse_wire::Detection| verdict.keep(j);
                if resynced {
                    tracing::warn!(
                        sensor = %self.names[i],
                        stamp_ns = frame.header.stamp_ns,
                        "clock resync: the sensor's time base jumped for good; accepting the new one"
                    );
                    if self
                        .engine
                        .scheduler()
                        .closed_ns()
                        .is_some_and(|t| frame.header.stamp_ns <= t)
                    {
                        // The new time base is behind the steps already fired: restart the grid
                        // and the tracker, whose tracks live on the old time base. What was
                        // computed on the old one is final and logged first.
                        tracing::warn!(
                            sensor = %self.names[i],
                            "time base went back: restarting the step grid and the tracker (tracks dropped)"
                        );
                        self.engine.finish();
                        self.out.write_finals(&mut self.engine);
                        if let Err(e) = self.engine.rebase() {
                            tracing::error!("tracker restart refused: {e}");
                        }
                        self.tracker_resets += 1;
                    }
                }
                let offer = self.engine.offer_with(frame, recv, keep);
                if offer == Offer::UnknownSensor {
                    // Cannot happen after the boundary's identity check; counted all the same.
                    self.warn_drop(i, DropReason::SensorId, recv);
                }
            }
        }
    }

    fn warn_drop(&mut self, i: usize, reason: DropReason, now: i64) {
        if let Some(w) = self.guard.should_log(i, reason, now) {
            tracing::warn!(
                sensor = %self.names[i],
                reason = reason.name(),
                field = w.fault.field,
                value = w.fault.value,
                suppressed = w.suppressed,
                "input boundary: {} dropped",
                if reason.is_frame_level() {
                    "frame"
                } else {
                    "detection"
                }
            );
        }
    }
}

/// Runs the node until every input has ended (end-of-stream or absent) and every step fired,
/// or until `stop()` returns true. The track log is written to `log` in whole lines, flushed
/// every [`NodeOptions::flush_interval_ns`], when idle and at the end.
///
/// With nothing to read and no step due, the node busy-polls (yielding the core) when
/// `opts.wake` is `None`, and otherwise blocks on it until a publisher notifies, the next
/// real-time deadline, or 2 ms (the stop flag's latency).
#[allow(clippy::too_many_arguments)]
pub fn run_tracker(
    cfg: TrackerConfig,
    sched_cfg: SchedulerConfig,
    mut inputs: Vec<Input>,
    sink: &mut dyn TrackSink,
    log: &mut dyn Write,
    clock: &dyn Clock,
    stop: &dyn Fn() -> bool,
    opts: &NodeOptions<'_>,
) -> Result<TrackerReport, PipelineError> {
    let ids: Vec<u16> = inputs.iter().map(|i| i.sensor_id).collect();
    let realtime = matches!(sched_cfg.mode, Mode::RealTime { .. });
    let mode = sched_cfg.mode;
    if opts.flush_interval_ns <= 0 || opts.health_interval_ns < 0 {
        return Err(PipelineError::Config(format!(
            "node options: flush_interval_ns must be > 0 (got {}), health_interval_ns >= 0 (got {})",
            opts.flush_interval_ns, opts.health_interval_ns
        )));
    }
    let ids_for_engine = ids.clone();
    // Real time: the future bound follows the wall clock (a sensor back after a silence is not
    // refused). Replay: frames come as fast as they are read, so the bound is per sensor, fixed,
    // and at least `REPLAY_MIN_FUTURE_NS`, so that a recording's own gaps pass; the cross-sensor
    // first-frame check would depend on the arrival interleaving and is off.
    let boundary = match mode {
        Mode::RealTime { speed, .. } => BoundaryConfig {
            pace: Some(speed),
            ..opts.boundary
        },
        Mode::Replay => BoundaryConfig {
            pace: None,
            first_frame_vs_others: false,
            max_future_ns: opts.boundary.max_future_ns.max(REPLAY_MIN_FUTURE_NS),
            ..opts.boundary
        },
    };
    let guard =
        InputGuard::new(boundary, &ids).map_err(|e| PipelineError::Config(e.to_string()))?;
    let engine = Engine::new(cfg, sched_cfg, &ids_for_engine).map_err(|e| match e {
        EngineError::Scheduler(e) => PipelineError::Config(e.to_string()),
        EngineError::Tracker(e) => PipelineError::Config(e),
    })?;
    let mut names: Vec<String> = inputs
        .iter()
        .map(|i| format!("transport_{}", i.name))
        .collect();
    names.extend(
        [
            "scheduler_wait",
            "update_loop",
            "track_published",
            "rerun_step",
            "rollback",
        ]
        .map(String::from),
    );
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut latency = LatencySet::new(&name_refs);
    if opts.keep_samples > 0 {
        latency.keep_samples(opts.keep_samples);
    }
    let n_inputs = inputs.len();
    let (wait_m, update_m, e2e_m, rerun_m, rollback_m) = (
        n_inputs,
        n_inputs + 1,
        n_inputs + 2,
        n_inputs + 3,
        n_inputs + 4,
    );
    let mut node = Node {
        engine,
        guard,
        out: LogOut {
            log,
            lines: String::with_capacity(256 * 1024),
            rows: 0,
            seen: vec![0u64; 64],
            confirmed_ids: 0,
            error: None,
        },
        latency,
        clock,
        record_from_ns: opts.record_from_ns,
        names: inputs.iter().map(|i| i.name.clone()).collect(),
        received: vec![0u64; n_inputs],
        publisher_gone: vec![false; n_inputs],
        eos_scratch: DetectionFrame::boxed(0, 0, 0),
        step_errors: 0,
        tracker_resets: 0,
        last_step_warn_ns: None,
        first_recv_ns: None,
    };
    if opts.log_header {
        writeln!(node.out.log, "{TRACK_LOG_HEADER}").map_err(PipelineError::io("track log"))?;
    }
    // Time spent in the re-run in progress, ns (recorded as one rollback when it ends).
    let mut rollback_ns = 0i64;
    if let Some(dir) = opts.latency_interval_dir {
        node.latency
            .start_interval_logs(dir, unix_now_s())
            .map_err(PipelineError::io("latency interval logs"))?;
    }
    let mut interrupted = false;
    let mut last_publish_ns = 0i64;
    let mut track_frames = 0u64;
    let start_ns = clock.now_ns();
    let mut last_progress_ns = start_ns;
    let mut stall_reported = false;
    let mut last_flush_ns = start_ns;
    let mut unflushed = true;
    let mut last_iter_ns = start_ns;
    let mut health = HealthState {
        start_ns,
        last_ns: start_ns,
        steps_at_last: 0,
        accepted_at_last: vec![0; n_inputs],
        late_at_last: vec![0; n_inputs],
        invalid_at_last: vec![0; n_inputs],
        presence_at_last: vec![Presence::Waiting; n_inputs],
        stall_max_ns: 0,
        step_errors_at_last: 0,
        update: {
            let mut m = Metric::new("update_loop_interval");
            m.start_intervals();
            m
        },
        confirmed_last_step: 0,
    };
    // Each input's presence as last logged: a sensor going absent or coming back is logged once
    // per transition (the health line repeats it per interval).
    let mut presence_logged = vec![Presence::Waiting; n_inputs];
    loop {
        if stop() {
            interrupted = true;
            break;
        }
        // Everything that arrived before `now` is read before a step closes by deadline at it.
        let now = clock.now_ns();
        if let Some(tick) = opts.tick {
            tick(now);
        }
        let gap = now - last_iter_ns;
        if gap > STALL_NS {
            tracing::warn!(
                gap_s = gap as f64 * 1e-9,
                "tracker loop stalled (no iteration for {:.1} s)",
                gap as f64 * 1e-9
            );
            health.stall_max_ns = health.stall_max_ns.max(gap);
        }
        last_iter_ns = now;
        let mut progressed = false;
        // Receive: a bounded burst per input, only while the scheduler has room for it.
        let mut drained = true;
        for (i, input) in inputs.iter_mut().enumerate() {
            let mut burst = 0;
            loop {
                if !node.engine.can_accept(i) {
                    // Full: nothing more can be read before a step frees a slot.
                    break;
                }
                if burst == RECV_BURST {
                    drained = false;
                    break;
                }
                let got = input
                    .source
                    .try_recv(&mut |frame| node.receive(i, frame))
                    .map_err(PipelineError::Transport)?;
                if !got {
                    if !realtime && node.received[i] > 0 && input.source.is_disconnected() {
                        node.end_departed_sensor(i, input.sensor_id);
                    }
                    break;
                }
                node.received[i] += 1;
                burst += 1;
                progressed = true;
            }
        }
        // Fire the steps that are due, a bounded number per iteration.
        if node.engine.tracker().all_tracks().is_empty()
            && node
                .engine
                .skip_idle_steps(now, drained, MAX_STEPS_PER_ITERATION as u64)
                > 0
        {
            progressed = true;
            // The steps before the gap are final now.
            node.out.write_finals(&mut node.engine);
            node.out.check()?;
        }
        let mut fired = 0;
        while fired < MAX_STEPS_PER_ITERATION {
            if fired > 0 && stop() {
                break;
            }
            let t0 = clock.now_ns();
            let Some(step) = node.engine.step(now, drained) else {
                break;
            };
            let t1 = clock.now_ns();
            fired += 1;
            progressed = true;
            let rerun = step.trigger.is_none();
            if rerun {
                rollback_ns += t1 - t0;
                if step.t_k_ns >= opts.record_from_ns {
                    node.latency.metric_mut(rerun_m).record(t1 - t0);
                }
                if !node.engine.is_rerunning() {
                    if step.t_k_ns >= opts.record_from_ns {
                        node.latency.metric_mut(rollback_m).record(rollback_ns);
                    }
                    rollback_ns = 0;
                }
            }
            if let Some(e) = &step.error {
                node.step_errors += 1;
                if node
                    .last_step_warn_ns
                    .is_none_or(|t| t0 - t >= WARN_INTERVAL_NS)
                {
                    node.last_step_warn_ns = Some(t0);
                    tracing::warn!(
                        step = step.k,
                        errors = node.step_errors,
                        "tracker refused a step: {e}"
                    );
                }
            } else {
                let tracks = node.engine.tracks();
                let mut publish_mono = 0;
                sink.send(&mut |frame| {
                    frame.header.step = step.k;
                    frame.header.stamp_ns = step.t_k_ns;
                    frame.header.revision = step.revision;
                    frame.header.newest_input_mono_ns = step.newest_publish_mono_ns.unwrap_or(0);
                    for t in tracks.iter().take(MAX_TRACKS) {
                        let _ = frame.push(t.to_wire());
                    }
                    if tracks.len() > MAX_TRACKS {
                        frame.header.truncated = 1;
                    }
                    publish_mono = clock.now_ns();
                })
                .map_err(PipelineError::Transport)?;
                last_publish_ns = publish_mono;
                track_frames += 1;
                health.update.record(t1 - t0);
                health.confirmed_last_step = tracks.len() as u64;
                if step.t_k_ns >= opts.record_from_ns {
                    if let Some(r) = step.newest_recv_mono_ns {
                        node.latency.metric_mut(wait_m).record(t0 - r);
                    }
                    if !rerun {
                        node.latency.metric_mut(update_m).record(t1 - t0);
                    }
                    if let Some(p) = step.newest_publish_mono_ns {
                        node.latency.metric_mut(e2e_m).record(publish_mono - p);
                    }
                }
            }
            // Every final output goes to the log before the next step may need its slot.
            if node.out.write_finals(&mut node.engine) {
                unflushed = true;
            }
            node.out.check()?;
        }
        if unflushed && clock.now_ns() - last_flush_ns >= opts.flush_interval_ns {
            node.out
                .log
                .flush()
                .map_err(PipelineError::io("track log"))?;
            last_flush_ns = clock.now_ns();
            unflushed = false;
        }
        if opts.health_interval_ns > 0 && now - health.last_ns >= opts.health_interval_ns {
            let status = snapshot(&node, &inputs, &mut health, now, opts);
            if let Some(f) = opts.on_health {
                f(&status);
            }
            if opts.latency_interval_dir.is_some()
                && let Err(e) = node.latency.close_interval(unix_now_s())
            {
                tracing::warn!("latency interval logs: {e}");
            }
        }
        log_presence(node.engine.scheduler(), &inputs, &mut presence_logged);
        if node.engine.is_done() {
            break;
        }
        if progressed {
            last_progress_ns = clock.now_ns();
            stall_reported = false;
        } else if !stall_reported && clock.now_ns() - last_progress_ns > 2_000_000_000 {
            // Say clearly what the node is waiting for.
            let room: Vec<(&str, bool)> = inputs
                .iter()
                .enumerate()
                .map(|(i, inp)| (inp.name.as_str(), node.engine.can_accept(i)))
                .collect();
            tracing::warn!(?room, stats = ?node.engine.scheduler().stats(), received = ?node.received, "no progress for 2 s: waiting for sensor input");
            stall_reported = true;
        }
        if !progressed {
            if unflushed {
                node.out
                    .log
                    .flush()
                    .map_err(PipelineError::io("track log"))?;
                last_flush_ns = clock.now_ns();
                unflushed = false;
            }
            let timeout = match node.engine.scheduler().next_deadline_mono_ns() {
                Some(d) if realtime => {
                    Duration::from_nanos((d - clock.now_ns()).max(0) as u64).min(MAX_WAIT)
                }
                _ => MAX_WAIT,
            };
            idle(opts.wake, timeout).map_err(PipelineError::Transport)?;
        }
    }
    // What is left inside the horizon is final now: no later frame will change it.
    node.engine.finish();
    node.out.write_finals(&mut node.engine);
    node.out.check()?;
    node.out
        .log
        .flush()
        .map_err(PipelineError::io("track log"))?;
    if opts.latency_interval_dir.is_some()
        && let Err(e) = node.latency.finish_interval_logs(unix_now_s())
    {
        tracing::warn!("latency interval logs: {e}");
    }
    if let Some(f) = opts.on_health {
        let now = clock.now_ns();
        f(&snapshot(&node, &inputs, &mut health, now, opts));
    }
    Ok(TrackerReport {
        scheduler: node.engine.scheduler().stats().clone(),
        tracker: node.engine.tracker().stats(),
        engine: node.engine.stats(),
        received: inputs
            .iter()
            .map(|i| i.name.clone())
            .zip(node.received.iter().copied())
            .collect(),
        boundary: node.guard.all_stats().to_vec(),
        step_errors: node.step_errors,
        tracker_resets: node.tracker_resets,
        track_rows: node.out.rows,
        confirmed_tracks: node.out.confirmed_ids,
        latency: node.latency,
        interrupted,
        track_frames,
        active_ns: node
            .first_recv_ns
            .map_or(0, |f| (last_publish_ns - f).max(0)),
        publisher_gone: inputs
            .iter()
            .map(|i| i.name.clone())
            .zip(node.publisher_gone.iter().copied())
            .collect(),
    })
}

/// Wall time, Unix seconds (the V2 logs' time base; never used for sample time).
fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Builds the health snapshot of the interval ending at `now` and starts the next interval.
fn snapshot(
    node: &Node<'_>,
    inputs: &[Input],
    h: &mut HealthState,
    now: i64,
    opts: &NodeOptions<'_>,
) -> Status {
    let interval_s = (now - h.last_ns).max(1) as f64 * 1e-9;
    h.update.close_interval();
    let (p99, max) = match h.update.last_interval() {
        Some(iv) if !iv.is_empty() => (
            Some(iv.value_at_quantile(0.99) as f64 * 1e-3),
            Some(iv.max() as f64 * 1e-3),
        ),
        _ => (None, None),
    };
    let stats = node.engine.scheduler().stats();
    let mut warnings = Vec::new();
    let mut sensors = Vec::with_capacity(inputs.len());
    for (i, input) in inputs.iter().enumerate() {
        let c = &stats.sensors[i];
        let b = node.guard.stats(i).cloned().unwrap_or_default();
        let view = node.engine.scheduler().sensor_view(i);
        let presence = view.map_or(Presence::Waiting, |v| v.presence);
        let state = match presence {
            Presence::Waiting => SensorState::Waiting,
            Presence::Live => SensorState::Live,
            Presence::Absent => SensorState::Absent,
            Presence::Ended => SensorState::Ended,
        };
        let invalid: Vec<(String, u64)> = DropReason::ALL
            .iter()
            .filter(|r| b.count(**r) > 0)
            .map(|r| (r.name().to_owned(), b.count(*r)))
            .collect();
        let invalid_total: u64 = b.dropped.iter().sum();
        if presence == Presence::Absent && h.presence_at_last[i] != Presence::Absent {
            warnings.push(format!("sensor {} went absent", input.name));
        }
        if c.late > h.late_at_last[i] {
            warnings.push(format!(
                "sensor {}: {} late frames in the interval",
                input.name,
                c.late - h.late_at_last[i]
            ));
        }
        if invalid_total > h.invalid_at_last[i] {
            warnings.push(format!(
                "sensor {}: {} frames or detections dropped at the input boundary in the interval",
                input.name,
                invalid_total - h.invalid_at_last[i]
            ));
        }
        let accepted_interval = c.accepted.saturating_sub(h.accepted_at_last[i]);
        sensors.push(SensorStatus {
            name: input.name.clone(),
            id: input.sensor_id,
            state,
            rate_hz: accepted_interval as f64 / interval_s,
            received: node.received[i],
            accepted: c.accepted,
            late: c.late,
            folded: c.folded,
            overflow: c.overflow,
            invalid,
            restarts: c.restarts,
            newest_stamp_ns: node
                .guard
                .last_stamp_ns(i)
                .or(view.and_then(|v| v.watermark_ns)),
            silent_s: view
                .and_then(|v| v.last_heard_mono_ns)
                .map(|t| (now - t).max(0) as f64 * 1e-9),
        });
        h.accepted_at_last[i] = c.accepted;
        h.late_at_last[i] = c.late;
        h.invalid_at_last[i] = invalid_total;
        h.presence_at_last[i] = presence;
    }
    if h.stall_max_ns > 0 {
        warnings.push(format!(
            "the tracker loop stalled for {:.1} s",
            h.stall_max_ns as f64 * 1e-9
        ));
    }
    if node.step_errors > h.step_errors_at_last {
        warnings.push(format!(
            "{} steps refused by the tracker in the interval",
            node.step_errors - h.step_errors_at_last
        ));
    }
    let status = Status {
        version: STATUS_VERSION,
        process: "tracker".into(),
        run: opts.run.to_owned(),
        pid: std::process::id(),
        unix_time_s: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
        uptime_s: (now - h.start_ns).max(0) as f64 * 1e-9,
        interval_s: if opts.health_interval_ns > 0 {
            opts.health_interval_ns as f64 * 1e-9
        } else {
            interval_s
        },
        steps: stats.steps,
        steps_interval: stats.steps - h.steps_at_last,
        confirmed_tracks: h.confirmed_last_step,
        update_p99_us: p99,
        update_max_us: max,
        sensors,
        warnings,
    };
    h.steps_at_last = stats.steps;
    h.step_errors_at_last = node.step_errors;
    h.stall_max_ns = 0;
    h.last_ns = now;
    status
}
