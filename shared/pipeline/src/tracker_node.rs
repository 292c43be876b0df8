//! The tracker node, over any transport: receive detection frames from every sensor of the
//! method, run the deterministic scheduler and `Tracker::step`, publish a `TrackFrame` per step,
//! write the confirmed tracks to the CSV track log, and record latency histograms (DESIGN §5,
//! §8).
//!
//! Latency metrics, all CLOCK_MONOTONIC ns, recorded into preallocated histograms:
//! - `transport_<sensor>`: frame received − frame published, per sensor;
//! - `scheduler_wait`: step fired − newest contributing frame received;
//! - `update_loop`: the duration of `Tracker::step`;
//! - `end_to_end`: track frame published − newest contributing frame published.
//!
//! Back-pressure: a sensor's subscriber is only read while the scheduler has room for it, so a
//! sensor running ahead waits in its transport queue (and then its driver blocks) instead of
//! frames being dropped.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use roadfuse_fusion::{Tracker, TrackerConfig, TrackerStats};
use roadfuse_runtime::clock::Clock;
use roadfuse_runtime::latency::LatencySet;
use roadfuse_runtime::scheduler::{Mode, Offer, Scheduler, SchedulerConfig, SchedulerStats};
use roadfuse_runtime::transport::{DetectionSource, MAX_WAIT, TrackSink, Wake, idle};
use roadfuse_wire::{MAX_TRACKS, TrackStatus};

use crate::PipelineError;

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
    /// Scheduler counters (steps, per-sensor accepted/late/overflow).
    pub scheduler: SchedulerStats,
    /// Tracker counters.
    pub tracker: TrackerStats,
    /// Frames received per sensor, in input order.
    pub received: Vec<(String, u64)>,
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
}

/// How the node waits and what it keeps.
#[derive(Clone, Copy)]
pub struct NodeOptions<'a> {
    /// Event-mode wait; `None`: busy-poll.
    pub wake: Option<&'a dyn Wake>,
    /// Keep up to this many raw samples per latency metric (0: none).
    pub keep_samples: usize,
    /// Record latency only for frames and steps stamped at or after this sample time, ns (a
    /// benchmark's warm-up is left out); `i64::MIN` records everything.
    pub record_from_ns: i64,
}

impl Default for NodeOptions<'_> {
    fn default() -> Self {
        Self {
            wake: None,
            keep_samples: 0,
            record_from_ns: i64::MIN,
        }
    }
}

/// Header of the CSV track log.
pub const TRACK_LOG_HEADER: &str = "step,stamp_ns,id,x_m,y_m,v_mps,yaw_rad,yaw_rate_radps,status,hits,misses,p_xx_m2,p_xy_m2,p_yy_m2";

/// The track log file of a run inside `out`.
pub fn track_log_path(out: &Path, run: &str) -> PathBuf {
    out.join(format!("tracks_{run}.csv"))
}

/// Runs the node until every input has ended (end-of-stream or absent) and every step fired,
/// or until `stop()` returns true. The track log is written to `log` (buffered; flushed at the end).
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
    let mut scheduler =
        Scheduler::new(sched_cfg, &ids).map_err(|e| PipelineError::Config(e.to_string()))?;
    let mut tracker = Tracker::new(cfg).map_err(|e| PipelineError::Config(e.to_string()))?;
    let mut names: Vec<String> = inputs
        .iter()
        .map(|i| format!("transport_{}", i.name))
        .collect();
    names.extend(["scheduler_wait", "update_loop", "end_to_end"].map(String::from));
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut latency = LatencySet::new(&name_refs);
    if opts.keep_samples > 0 {
        latency.keep_samples(opts.keep_samples);
    }
    let n_inputs = inputs.len();
    let (wait_m, update_m, e2e_m) = (n_inputs, n_inputs + 1, n_inputs + 2);
    let mut received = vec![0u64; n_inputs];
    let mut track_rows = 0u64;
    // Bitset of confirmed ids seen (ids are small consecutive integers from 1); it grows only
    // when a new id exceeds its size, i.e. rarely.
    let mut seen = vec![0u64; 64];
    let mut confirmed_ids = 0u64;
    writeln!(log, "{TRACK_LOG_HEADER}").map_err(PipelineError::io("track log"))?;
    let mut interrupted = false;
    let (mut first_recv_ns, mut last_publish_ns) = (None::<i64>, 0i64);
    let mut last_progress_ns = clock.now_ns();
    let mut stall_reported = false;
    loop {
        if stop() {
            interrupted = true;
            break;
        }
        let mut progressed = false;
        // Receive: a bounded burst per input, only while the scheduler has room for it.
        for (i, input) in inputs.iter_mut().enumerate() {
            let mut burst = 0;
            while burst < 16 && scheduler.can_accept(i) {
                let mut offered = None;
                let got = input
                    .source
                    .try_recv(&mut |frame| {
                        let recv = clock.now_ns();
                        first_recv_ns.get_or_insert(recv);
                        if frame.header.stamp_ns >= opts.record_from_ns {
                            latency
                                .metric_mut(i)
                                .record(recv - frame.header.publish_mono_ns);
                        }
                        offered = Some(scheduler.offer(frame, recv));
                    })
                    .map_err(PipelineError::Transport)?;
                if !got {
                    break;
                }
                received[i] += 1;
                burst += 1;
                progressed = true;
                if let Some(Offer::UnknownSensor) = offered {
                    return Err(PipelineError::Input(format!(
                        "input {} delivered a frame of a sensor that is not configured",
                        input.name
                    )));
                }
            }
        }
        // Fire every step that is due.
        while let Some(step) = scheduler.poll(clock.now_ns()) {
            progressed = true;
            let fired = clock.now_ns();
            let result = scheduler.with_batches(|batches, metas| {
                let newest_recv = metas.iter().map(|m| m.recv_mono_ns).max();
                let newest_pub = metas.iter().map(|m| m.publish_mono_ns).max();
                let t0 = clock.now_ns();
                let tracks = tracker.step(step.t_k_ns, batches)?;
                let t1 = clock.now_ns();
                let mut publish_mono = 0;
                sink.send(&mut |frame| {
                    frame.header.step = step.k;
                    frame.header.stamp_ns = step.t_k_ns;
                    frame.header.newest_input_mono_ns = newest_pub.unwrap_or(0);
                    for t in tracks.iter().take(MAX_TRACKS) {
                        let _ = frame.push(t.to_wire());
                    }
                    if tracks.len() > MAX_TRACKS {
                        frame.header.truncated = 1;
                    }
                    publish_mono = clock.now_ns();
                })
                .map_err(PipelineError::Transport)?;
                for t in tracks {
                    let (x, p) = (&t.estimate.x, &t.estimate.p);
                    writeln!(
                        log,
                        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                        step.k,
                        step.t_k_ns,
                        t.id,
                        x[0],
                        x[1],
                        x[2],
                        x[3],
                        x[4],
                        if t.status == TrackStatus::Confirmed {
                            "confirmed"
                        } else {
                            "tentative"
                        },
                        t.hits,
                        t.misses,
                        p[(0, 0)],
                        p[(0, 1)],
                        p[(1, 1)]
                    )
                    .map_err(PipelineError::io("track log"))?;
                    track_rows += 1;
                    let (word, bit) = ((t.id / 64) as usize, t.id % 64);
                    if word >= seen.len() {
                        seen.resize(word * 2 + 1, 0);
                    }
                    if seen[word] & (1 << bit) == 0 {
                        seen[word] |= 1 << bit;
                        confirmed_ids += 1;
                    }
                }
                Ok::<_, PipelineError>((newest_recv, newest_pub, t1 - t0, publish_mono))
            });
            let (newest_recv, newest_pub, update_ns, publish_mono) = result?;
            last_publish_ns = publish_mono;
            if step.t_k_ns >= opts.record_from_ns {
                if let Some(r) = newest_recv {
                    latency.metric_mut(wait_m).record(fired - r);
                }
                latency.metric_mut(update_m).record(update_ns);
                if let Some(p) = newest_pub {
                    latency.metric_mut(e2e_m).record(publish_mono - p);
                }
            }
            scheduler.finish_step();
        }
        if scheduler.is_done() {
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
                .map(|(i, inp)| (inp.name.as_str(), scheduler.can_accept(i)))
                .collect();
            tracing::warn!(?room, stats = ?scheduler.stats(), received = ?received, "no progress for 2 s: waiting for sensor input");
            stall_reported = true;
        }
        if !progressed {
            let timeout = match scheduler.next_deadline_mono_ns() {
                Some(d) if realtime => {
                    Duration::from_nanos((d - clock.now_ns()).max(0) as u64).min(MAX_WAIT)
                }
                _ => MAX_WAIT,
            };
            idle(opts.wake, timeout).map_err(PipelineError::Transport)?;
        }
    }
    log.flush().map_err(PipelineError::io("track log"))?;
    Ok(TrackerReport {
        scheduler: scheduler.stats().clone(),
        tracker: tracker.stats(),
        received: inputs
            .iter()
            .map(|i| i.name.clone())
            .zip(received)
            .collect(),
        track_rows,
        confirmed_tracks: confirmed_ids,
        latency,
        interrupted,
        active_ns: first_recv_ns.map_or(0, |f| (last_publish_ns - f).max(0)),
    })
}
