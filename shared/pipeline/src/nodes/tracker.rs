//! The `tracker` process: subscribes to the detections service of every sensor the method uses, runs the
//! deterministic fixed-step scheduler and `Tracker::step`, publishes a `TrackFrame` per step on
//! `roadfuse/<site>/tracks`, writes the confirmed tracks to a CSV track log, and on exit prints
//! the latency table and writes `.hgrm` files and HdrHistogram V2 logs.
//!
//! Input boundary options (until they move to a configuration file): `--max-future-ms`
//! (default 2000: how far a frame's stamp may be ahead of its sensor's newest accepted stamp)
//! and `--site-radius-m` (default 2000: detections farther from the radar are dropped). Both
//! must be finite and > 0. Every `--health-interval-s` (default 5; 0: off) the node logs one
//! health line (`tracing` info, warnings as warn) and replaces `status_<run>.json` in `--out`;
//! a last snapshot is written at exit. The track log is flushed every `--flush-interval-ms`
//! (default 1000) in whole lines, into a [`RotatingFile`]: rotated by size (`--log-max-mb`,
//! default 256) or age (`--log-max-age-s`, default off), `--log-keep` (default 8) old files kept.
//! The latency V2 logs get one interval per health period.
//!
//! Under systemd (`Type=notify`) the process says READY=1 once its services are open, sends
//! WATCHDOG=1 from its loop (so a stuck loop is restarted by `WatchdogSec=`), and STOPPING=1.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use crate::fusion_loop::{
    Input, NodeOptions, TRACK_LOG_HEADER, TrackerReport, run_tracker, track_log_path,
};
use crate::health::{Status, status_path, write_status};
use crate::process::{MeasureArgs, ProcessArgs};
use crate::track_log::{MAX_FLUSH_INTERVAL_MS, RotatingFile, RotationSettings};
use anyhow::{Context, Result, bail};
use roadfuse_fusion::config::Method;
use roadfuse_runtime::boundary::{BoundaryConfig, DropReason};
use roadfuse_runtime::clock::MonotonicClock;
use roadfuse_runtime::scheduler::{Mode, SchedulerConfig};
use roadfuse_runtime::sdnotify::Notifier;
use roadfuse_runtime::transport::{WaitMode, Wake};

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Method preset: lidar, radar, sekf, aekf.
    #[arg(long, default_value = "aekf")]
    pub method: String,
    /// Tune in methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Output folder (track log, latency files).
    #[arg(long)]
    pub out: PathBuf,
    /// Name of the run (names the output files).
    #[arg(long, default_value = "live")]
    pub run: String,
    /// Real-time mode at this multiple of real time (default: replay mode).
    #[arg(long)]
    pub realtime: Option<f64>,
    /// Real-time mode: how long after its wall time a step may wait for late sensors, ms.
    #[arg(long, default_value_t = 50.0)]
    pub slack_ms: f64,
    /// Real-time mode: late frames whose window closed at most this long ago are folded in by
    /// re-running the steps from there, ms (0: dropped); default: tracker.toml `[live]`.
    #[arg(long, value_parser = clap::value_parser!(u64).range(0..=60_000))]
    pub horizon_ms: Option<u64>,
    /// Real-time mode: fire a step as soon as its first frame arrives (needs a horizon);
    /// default: tracker.toml `[live]`.
    #[arg(long)]
    pub eager: Option<bool>,
    /// Wall-time silence after which a sensor is absent (steps fire without it until it sends
    /// again), ms; a sensor's `liveness_timeout_ms` in sensors.toml overrides it.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub sensor_timeout_ms: u64,
    /// Scheduler step, ms.
    #[arg(long, default_value_t = 100.0)]
    pub step_ms: f64,
    /// Input boundary: how far a frame's stamp may be ahead of its sensor's newest accepted
    /// stamp (or, for a sensor's first frame, of any sensor's), ms.
    #[arg(long, default_value_t = 2000.0)]
    pub max_future_ms: f64,
    /// Input boundary: detections farther than this from the radar (the origin) are dropped, m.
    #[arg(long, default_value_t = 2000.0)]
    pub site_radius_m: f64,
    /// Period of the health line and the status file, s (0: off).
    #[arg(long, default_value_t = 5.0)]
    pub health_interval_s: f64,
    /// The track log is flushed at least this often, ms.
    #[arg(long, default_value_t = 1000.0)]
    pub flush_interval_ms: f64,
    /// The track log is rotated when it exceeds this size, MiB (0: never by size).
    #[arg(long, default_value_t = 256)]
    pub log_max_mb: u64,
    /// The track log is rotated when it is this old, s (0: never by age).
    #[arg(long, default_value_t = 0.0)]
    pub log_max_age_s: f64,
    /// Rotated track-log files kept (`tracks_<run>.csv.1` … `.N`); older ones are removed.
    #[arg(long, default_value_t = 8)]
    pub log_keep: usize,
    /// What the latency histograms record and keep.
    #[command(flatten)]
    pub measure: MeasureArgs,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// The input boundary and node timing options, checked: every problem is listed at once.
fn boundary_options(args: &Args) -> Result<(BoundaryConfig, i64, i64)> {
    let mut problems = Vec::new();
    let positive = |name: &str, v: f64, problems: &mut Vec<String>| {
        if !v.is_finite() || v <= 0.0 {
            problems.push(format!("{name} must be finite and > 0, got {v}"));
        }
    };
    positive("--max-future-ms", args.max_future_ms, &mut problems);
    positive("--site-radius-m", args.site_radius_m, &mut problems);
    positive("--flush-interval-ms", args.flush_interval_ms, &mut problems);
    if args.flush_interval_ms > MAX_FLUSH_INTERVAL_MS as f64 {
        problems.push(format!(
            "--flush-interval-ms must be at most {MAX_FLUSH_INTERVAL_MS} (what a SIGKILL may lose), got {}",
            args.flush_interval_ms
        ));
    }
    if !args.health_interval_s.is_finite() || args.health_interval_s < 0.0 {
        problems.push(format!(
            "--health-interval-s must be finite and >= 0, got {}",
            args.health_interval_s
        ));
    }
    if !problems.is_empty() {
        bail!("tracker options: {}", problems.join("; "));
    }
    let boundary = BoundaryConfig {
        max_future_ns: (args.max_future_ms * 1e6).max(1.0) as i64,
        site_radius_m: args.site_radius_m,
        ..BoundaryConfig::default()
    };
    boundary.validate()?;
    Ok((
        boundary,
        (args.flush_interval_ms * 1e6).max(1.0) as i64,
        (args.health_interval_s * 1e9) as i64,
    ))
}

/// The track log's rotation settings from the command line, checked (every problem at once).
fn rotation_settings(args: &Args) -> Result<RotationSettings> {
    let s = RotationSettings {
        max_bytes: args.log_max_mb.saturating_mul(1024 * 1024),
        max_age_s: args.log_max_age_s,
        keep: args.log_keep,
        ..RotationSettings::default()
    };
    let problems = s.problems("");
    if !problems.is_empty() {
        bail!(
            "track log options (--log-max-mb, --log-max-age-s, --log-keep): {}",
            problems.join("; ")
        );
    }
    Ok(s)
}

/// Logs a health snapshot and replaces the status file (a failure is a warning).
fn report_health(status: &Status, path: &Path) {
    tracing::info!("{status}");
    for w in &status.warnings {
        tracing::warn!("{w}");
    }
    if let Err(e) = write_status(path, status) {
        tracing::warn!("status file not written: {e}");
    }
}

/// Writes the counters the orchestrator and the tests read back: `key = value` lines.
fn write_counters(path: &Path, r: &TrackerReport) -> Result<()> {
    let mut s = String::new();
    s.push_str(&format!("steps = {}\n", r.scheduler.steps));
    s.push_str(&format!(
        "deadline_steps = {}\n",
        r.scheduler.deadline_steps
    ));
    s.push_str(&format!("track_rows = {}\n", r.track_rows));
    s.push_str(&format!("track_frames = {}\n", r.track_frames));
    s.push_str(&format!("confirmed_tracks = {}\n", r.confirmed_tracks));
    s.push_str(&format!("interrupted = {}\n", r.interrupted));
    s.push_str(&format!("active_ns = {}\n", r.active_ns));
    for (name, n) in &r.received {
        s.push_str(&format!("received.{name} = {n}\n"));
    }
    for (name, gone) in &r.publisher_gone {
        s.push_str(&format!("publisher_gone.{name} = {}\n", u8::from(*gone)));
    }
    for (c, (name, _)) in r.scheduler.sensors.iter().zip(&r.received) {
        s.push_str(&format!("accepted.{name} = {}\n", c.accepted));
        s.push_str(&format!("late.{name} = {}\n", c.late));
        s.push_str(&format!("folded.{name} = {}\n", c.folded));
        s.push_str(&format!("overflow.{name} = {}\n", c.overflow));
        s.push_str(&format!("restarts.{name} = {}\n", c.restarts));
        s.push_str(&format!("heartbeats.{name} = {}\n", c.heartbeats));
    }
    for (b, (name, _)) in r.boundary.iter().zip(&r.received) {
        for reason in DropReason::ALL {
            s.push_str(&format!(
                "invalid.{name}.{} = {}\n",
                reason.name(),
                b.count(reason)
            ));
        }
        s.push_str(&format!("clock_resyncs.{name} = {}\n", b.clock_resyncs));
    }
    s.push_str(&format!("step_errors = {}\n", r.step_errors));
    s.push_str(&format!("tracker_resets = {}\n", r.tracker_resets));
    s.push_str(&format!("skipped_steps = {}\n", r.scheduler.skipped_steps));
    s.push_str(&format!("arrival_steps = {}\n", r.scheduler.arrival_steps));
    s.push_str(&format!("rollbacks = {}\n", r.engine.rollbacks));
    s.push_str(&format!("rerun_steps = {}\n", r.engine.rerun_steps));
    s.push_str(&format!(
        "deepest_rollback_steps = {}\n",
        r.engine.deepest_rollback_steps
    ));
    s.push_str(&format!("kept_evicted = {}\n", r.scheduler.kept_evicted));
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// The scheduling options of a tracker: the node's and `roadfuse replay --mcap`'s (the same
/// configuration gives the same steps).
#[derive(Debug, Clone, Copy)]
pub struct Timing {
    /// Real-time mode at this multiple of real time (`None`: replay mode).
    pub realtime: Option<f64>,
    /// Real time: how long after its wall time a step may wait for late sensors, ms.
    pub slack_ms: f64,
    /// Real time: the late-frame horizon, ms (`None`: tracker.toml `[live]`).
    pub horizon_ms: Option<u64>,
    /// Real time: eager firing (`None`: tracker.toml `[live]`).
    pub eager: Option<bool>,
    /// Silence after which a sensor is absent, ms (a sensor's own timeout overrides it).
    pub sensor_timeout_ms: u64,
    /// The step, ms.
    pub step_ms: f64,
}

impl Timing {
    /// The tracker process's options.
    pub fn of(args: &Args) -> Self {
        Self {
            realtime: args.realtime,
            slack_ms: args.slack_ms,
            horizon_ms: args.horizon_ms,
            eager: args.eager,
            sensor_timeout_ms: args.sensor_timeout_ms,
            step_ms: args.step_ms,
        }
    }
}

/// The scheduler configuration of a tracker fusing `cfg`'s enabled sensors with `timing`: each
/// sensor's liveness timeout from its `[[sensor]]` block, the late-frame horizon and eager
/// firing from tracker.toml `[live]` unless given (real time only; a replay waits).
pub fn scheduler_config(
    config: &roadfuse_runtime::config_set::ConfigSet,
    cfg: &roadfuse_fusion::TrackerConfig,
    timing: &Timing,
) -> Result<SchedulerConfig> {
    let mut problems = Vec::new();
    if let Some(speed) = timing.realtime
        && !(speed.is_finite() && speed > 0.0)
    {
        problems.push(format!("--realtime must be finite and > 0, got {speed}"));
    }
    if !(timing.slack_ms.is_finite() && timing.slack_ms >= 0.0) {
        problems.push(format!(
            "--slack-ms must be finite and >= 0, got {}",
            timing.slack_ms
        ));
    }
    if !(timing.step_ms.is_finite() && timing.step_ms >= 1.0 && timing.step_ms <= 10_000.0) {
        problems.push(format!(
            "--step-ms must be in [1, 10000], got {}",
            timing.step_ms
        ));
    }
    if !problems.is_empty() {
        bail!("tracker timing options: {}", problems.join("; "));
    }
    let mode = match timing.realtime {
        Some(speed) => Mode::RealTime {
            speed,
            slack_ns: (timing.slack_ms * 1e6) as i64,
        },
        None => Mode::Replay,
    };
    // Each sensor's own liveness timeout, from its [[sensor]] block.
    let mut sensor_timeouts_ns = Vec::new();
    for s in cfg.sensors.iter().filter(|s| s.enabled) {
        if let Some(ms) = config.sensor(&s.name)?.liveness_timeout_ms {
            sensor_timeouts_ns.push((s.id, ms as i64 * 1_000_000));
        }
    }
    // The late-frame horizon and eager firing apply to real time only (a replay waits).
    let live = config.tracker.live;
    let (horizon_ns, eager) = match mode {
        Mode::RealTime { .. } => (
            timing.horizon_ms.unwrap_or(live.horizon_ms) as i64 * 1_000_000,
            timing.eager.unwrap_or(live.eager),
        ),
        Mode::Replay => (0, false),
    };
    Ok(SchedulerConfig {
        step_ns: (timing.step_ms * 1e6) as i64,
        mode,
        horizon_ns,
        eager,
        sensor_timeout_ns: timing.sensor_timeout_ms as i64 * 1_000_000,
        sensor_timeouts_ns,
        max_batches_per_step: cfg.limits.max_batches_per_step,
        ..SchedulerConfig::default()
    })
}

/// Runs the process with `args` until its stream ends or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    let (boundary, flush_interval_ns, health_interval_ns) = boundary_options(args)?;
    let rotation = rotation_settings(args)?;
    let notifier = RefCell::new(Notifier::from_env().context("systemd notification socket")?);
    let started = args.process.start("tracker")?;
    let rt = &started.rt;
    let Some(method) = Method::parse(&args.method) else {
        bail!(
            "--method {:?}: expected one of {}",
            args.method,
            Method::NAMES
        );
    };
    let cfg = started.config.resolve(method, &args.tune)?;
    let sched = scheduler_config(&started.config, &cfg, &Timing::of(args))?;
    tracing::info!(?cfg, ?sched, "tracker configuration");
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let node = started.node("tracker")?;
    // The listener exists before the subscribers, so no first frame's notification is missed.
    let wake = match rt.wait {
        WaitMode::Event => Some(node.detection_wake()?),
        WaitMode::Poll => None,
    };
    let mut inputs = Vec::new();
    for s in cfg.sensors.iter().filter(|s| s.enabled) {
        inputs.push(Input {
            sensor_id: s.id,
            name: s.name.clone(),
            source: Box::new(node.detection_subscriber(&s.name)?),
        });
    }
    let mut tracks = node.track_publisher()?;
    let log_path = track_log_path(&args.out, &args.run);
    let mut log = RotatingFile::create(&log_path, TRACK_LOG_HEADER, rotation)
        .with_context(|| format!("creating the track log {}", log_path.display()))?;
    let lat_dir = args.out.join(format!("latency_{}", args.run));
    let start_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let started = std::time::Instant::now();
    let stop = || node.termination_requested();
    let status_file = status_path(&args.out, &args.run);
    let on_health = |status: &Status| {
        report_health(status, &status_file);
        let _ = notifier.borrow_mut().status(&status.to_string());
    };
    let tick = |now_mono_ns: i64| {
        notifier.borrow_mut().tick(now_mono_ns);
    };
    if let Err(e) = notifier.borrow_mut().ready() {
        tracing::warn!("systemd readiness not sent: {e}");
    }
    let report = run_tracker(
        cfg,
        sched,
        inputs,
        &mut tracks,
        &mut log,
        &MonotonicClock,
        &stop,
        &NodeOptions {
            wake: wake.as_ref().map(|w| w as &dyn Wake),
            keep_samples: args.measure.keep_samples,
            record_from_ns: args.measure.record_from(),
            boundary,
            flush_interval_ns,
            health_interval_ns,
            on_health: Some(&on_health),
            tick: Some(&tick),
            run: &args.run,
            log_header: false,
            latency_interval_dir: Some(&lat_dir),
        },
    );
    let _ = notifier.borrow_mut().stopping();
    let report = report?;
    std::fs::create_dir_all(&lat_dir).with_context(|| format!("creating {}", lat_dir.display()))?;
    report
        .latency
        .write_files(&lat_dir, start_unix_s, started.elapsed().as_secs_f64())
        .with_context(|| format!("writing latency files to {}", lat_dir.display()))?;
    let table = report.latency.table();
    std::fs::write(lat_dir.join("table.txt"), &table).context("writing the latency table")?;
    write_counters(
        &args.out.join(format!("counters_{}.txt", args.run)),
        &report,
    )?;
    println!(
        "tracker: {} steps, {} confirmed tracks, {} track-log rows{}",
        report.scheduler.steps,
        report.confirmed_tracks,
        report.track_rows,
        if report.interrupted {
            " (interrupted)"
        } else {
            ""
        }
    );
    print!("{table}");
    tracing::info!(tracker = ?report.tracker, scheduler = ?report.scheduler, "tracker done");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn boundary_options_default_and_every_bad_value_is_listed() {
        let ok = Cli::parse_from(["tracker", "--out", "o"]).args;
        let (b, flush_ns, health_ns) = boundary_options(&ok).expect("defaults are valid");
        assert_eq!(b.max_future_ns, 2_000_000_000);
        assert_eq!(b.site_radius_m, 2_000.0);
        assert_eq!((flush_ns, health_ns), (1_000_000_000, 5_000_000_000));
        let bad = Cli::parse_from([
            "tracker",
            "--out",
            "o",
            "--max-future-ms=-5",
            "--site-radius-m",
            "inf",
            "--flush-interval-ms",
            "0",
        ])
        .args;
        let e = boundary_options(&bad).expect_err("refused").to_string();
        for name in ["--max-future-ms", "--site-radius-m", "--flush-interval-ms"] {
            assert!(e.contains(name), "{e}");
        }
        // The flush interval bounds what a SIGKILL loses: at most 60 s.
        let slow = Cli::parse_from(["tracker", "--out", "o", "--flush-interval-ms", "60001"]).args;
        let e = boundary_options(&slow).expect_err("refused").to_string();
        assert!(
            e.contains("--flush-interval-ms must be at most 60000"),
            "{e}"
        );
        let edge = Cli::parse_from(["tracker", "--out", "o", "--flush-interval-ms", "60000"]).args;
        assert!(boundary_options(&edge).is_ok());
    }
}
