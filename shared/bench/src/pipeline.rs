//! The pipeline benchmark (`roadfuse bench pipeline`): the real processes end to end. It writes a configuration for N
//! synthetic sensors (alternately radar- and LiDAR-kind), starts the tracker, a probe on the
//! tracks service and one `synth-driver` per sensor, each a separate process over iceoryx2 with a
//! prefix and root folder of its own, and reports, from the histograms the processes wrote:
//!
//! - count, p50, p90, p99, p99.9, p99.99 and max of the transport per sensor (frame received by
//!   the tracker − published by the driver), the scheduler wait (step fired − newest contributing
//!   frame received), the update loop (`Tracker::step`), the tracks-service transport and the end
//!   to end (track frame received by the probe − newest contributing detection frame published),
//!   beside the sum of its parts' p99;
//! - the CPU time of every process (from `wait4`'s resource usage), and the loss and late
//!   counters of drivers, scheduler and probe;
//! - the real-time options every process ran with (`runtime.toml`, `--wait`), and with
//!   `--wait poll,event` the two runs side by side.
//!
//! Every percentile is computed from the histograms the processes recorded (read back from their
//! V2 logs), never from a summary, so the figures equal a direct computation over the recorded
//! samples (checked by the root `bench_pipeline` test with `--keep-samples`). [`run`] returns
//! the [`Report`] (also written as `pipeline.json`); [`render`] is its text.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use hdrhistogram::Histogram;
use roadfuse_launcher::children::{GRACE, child, cleanup, cleanup_hook, read_counters};
use roadfuse_launcher::synthetic::{Traffic, driver_args, sensor_names, write_config};
use roadfuse_launcher::{ChildSpec, EventKind, RestartPolicy, Supervisor, last_lines};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::latency::{Summary, read_v2_log_total};
use roadfuse_runtime::transport::WaitMode;
use serde::Serialize;

/// Options of the pipeline benchmark (the defaults are `roadfuse bench pipeline`'s); the
/// messages of a bad option name its command-line flag.
#[derive(Debug, Clone)]
pub struct Options {
    /// Synthetic sensors (alternately radar- and LiDAR-kind), 1..=8.
    pub sensors: usize,
    /// Frame rate of every sensor and the tracker's step rate, Hz.
    pub rate: f64,
    /// Moving targets per sensor frame (1..=128).
    pub targets: usize,
    /// Sample time to measure, s (after the warm-up).
    pub duration: f64,
    /// Sample time before the measurement, s (published and tracked, not recorded).
    pub warmup: f64,
    /// `realtime` (paced drivers, deadline scheduler) or `flood` (as fast as the tracker takes
    /// frames).
    pub mode: String,
    /// Wait modes to run one after the other (poll, event); empty: what runtime.toml says.
    pub wait: Vec<String>,
    /// Method preset.
    pub method: String,
    /// Parameter tune from methods.toml.
    pub tune: String,
    /// Real time: how long after its deadline a step waits for a late sensor, ms.
    pub slack_ms: f64,
    /// Tracker schedulers to run one after the other (`deadline`: late frames dropped, steps at
    /// their deadline; `fold`: steps at their first frame, late frames within `horizon_ms`
    /// folded in); empty: both in real time, `deadline` in flood mode.
    pub schedulers: Vec<String>,
    /// The `fold` scheduler's late-frame horizon, ms.
    pub horizon_ms: u64,
    /// Stamp every sensor at the period boundary (the old benchmark); by default sensor `i` of
    /// `n` is stamped `i/n` of a period later, as unsynchronised sensors are.
    pub in_phase: bool,
    /// Mean delivery delay of the LiDAR-kind sensors' frames (a V2X link, jitter a quarter of
    /// it, FIFO), ms; 0: on time.
    pub v2x_delay_ms: f64,
    /// Observer sets to run one after the other, each `none`, `record`, `view` or
    /// `record+view` (the recorder and the Foxglove viewer beside the pipeline, to measure what
    /// they cost it); empty: `none`.
    pub observers: Vec<String>,
    /// Output folder.
    pub out: PathBuf,
    /// Keep every raw sample (`.samples` files beside the histograms).
    pub keep_samples: bool,
    /// The iceoryx2 configuration file.
    pub iceoryx2_config: PathBuf,
    /// The binary whose `tracker`, `probe` and `synth-driver` subcommands are the processes.
    pub exe: PathBuf,
}

/// One latency metric of a run.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Metric name.
    pub metric: String,
    /// Which process recorded it.
    pub recorded_by: String,
    /// Count, percentiles (hdrhistogram `value_at_quantile`: the highest value equivalent to the
    /// value of rank ⌈q·count⌉), max and mean, ns.
    #[serde(flatten)]
    pub summary: Summary,
    /// The V2 log the figures come from.
    pub hlog: PathBuf,
    /// The raw samples (with `--keep-samples`).
    pub samples: Option<PathBuf>,
}

/// A process of a run.
#[derive(Debug, Clone, Serialize)]
pub struct ProcessRow {
    /// Process name.
    pub name: String,
    /// Real-time options it ran with.
    pub realtime: String,
    /// User CPU time, s.
    pub user_s: f64,
    /// System CPU time, s.
    pub sys_s: f64,
    /// (user + sys) / the run's wall time.
    pub cpu_share: f64,
}

/// Which observers run beside the pipeline in a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Observers {
    /// The recorder (`roadfuse record`).
    pub record: bool,
    /// The Foxglove viewer (`roadfuse view`).
    pub view: bool,
}

impl Observers {
    fn parse(s: &str) -> Option<Self> {
        let mut o = Self::default();
        if s == "none" {
            return Some(o);
        }
        for part in s.split('+') {
            match part {
                "record" if !o.record => o.record = true,
                "view" if !o.view => o.view = true,
                _ => return None,
            }
        }
        Some(o)
    }

    /// Its name (`none`, `record`, `view`, `record+view`).
    pub fn name(self) -> &'static str {
        match (self.record, self.view) {
            (false, false) => "none",
            (true, false) => "record",
            (false, true) => "view",
            (true, true) => "record+view",
        }
    }
}

/// One run of the benchmark (one wait mode and tracker scheduler).
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// The wait mode forced on every process, or without --wait the tracker's from
    /// runtime.toml (`event-from-runtime`).
    pub wait: String,
    /// The tracker's scheduler (`deadline` or `fold`).
    pub scheduler: String,
    /// The observers beside the pipeline (`none`, `record`, `view`, `record+view`).
    pub observers: String,
    /// `<wait>-<scheduler>`: names the run's folder and plot.
    pub label: String,
    /// The run's iceoryx2 prefix (its files are removed afterwards).
    pub iceoryx2_prefix: String,
    /// Wall time from the first process started to the last one exited, s.
    pub wall_s: f64,
    /// The latency metrics.
    pub rows: Vec<Row>,
    /// The processes.
    pub processes: Vec<ProcessRow>,
    /// Loss and late counters (`driver.<sensor>.frames`, `tracker.late.<sensor>`, …).
    pub counters: BTreeMap<String, u64>,
    /// p99 of the slowest sensor's transport + scheduler wait + update loop + tracks transport.
    pub sum_of_parts_p99_ns: u64,
    /// p99 of the end-to-end latency at the probe.
    pub end_to_end_p99_ns: u64,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Sensors.
    pub sensors: usize,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Targets per frame.
    pub targets: usize,
    /// Sample time measured, s.
    pub duration_s: f64,
    /// Warm-up before it, s.
    pub warmup_s: f64,
    /// realtime or flood.
    pub mode: String,
    /// Method preset and tune.
    pub method: String,
    /// Sensor phases: `spread` (sensor i of n stamped i/n of a period late) or `aligned`.
    pub phases: String,
    /// Mean V2X delay of the LiDAR-kind sensors, ms.
    pub v2x_delay_ms: f64,
    /// The fold scheduler's horizon, ms.
    pub horizon_ms: u64,
    /// Runs, one per wait mode and scheduler.
    pub runs: Vec<RunReport>,
}

/// The (wait mode, scheduler, observers) runs to do, or every problem of the options at once.
pub fn check(args: &Options) -> Result<Vec<(Option<WaitMode>, Scheduler, Observers)>> {
    let mut problems = Traffic {
        sensors: Some(args.sensors),
        targets: args.targets,
        rate: args.rate,
        method: &args.method,
        slack_ms: args.slack_ms,
    }
    .problems();
    if !(args.duration.is_finite() && args.duration > 0.0 && args.duration <= 86_400.0) {
        problems.push(format!(
            "--duration {}: must be in (0, 86400] s",
            args.duration
        ));
    }
    if !(args.warmup.is_finite() && args.warmup >= 0.0 && args.warmup <= 3600.0) {
        problems.push(format!("--warmup {}: must be in [0, 3600] s", args.warmup));
    }
    let mut waits = Vec::new();
    for w in &args.wait {
        match WaitMode::parse(w) {
            Some(m) if !waits.contains(&Some(m)) => waits.push(Some(m)),
            Some(_) => problems.push(format!("--wait: {w} is listed twice")),
            None => problems.push(format!(
                "--wait {w:?}: expected {} (or both, comma-separated)",
                WaitMode::NAMES
            )),
        }
    }
    if waits.is_empty() {
        waits.push(None);
    }
    let mut schedulers = Vec::new();
    for name in &args.schedulers {
        match Scheduler::parse(name) {
            Some(s) if schedulers.contains(&s) => {
                problems.push(format!("--scheduler: {name} is listed twice"));
            }
            Some(Scheduler::Fold) if args.mode == "flood" => problems.push(
                "--scheduler fold: a real-time scheduler (flood mode replays, waiting for every frame)"
                    .into(),
            ),
            Some(s) => schedulers.push(s),
            None => problems.push(format!(
                "--scheduler {name:?}: expected deadline or fold (or both, comma-separated)"
            )),
        }
    }
    if schedulers.is_empty() {
        schedulers.push(Scheduler::Deadline);
        if args.mode != "flood" {
            schedulers.push(Scheduler::Fold);
        }
    }
    if !(1..=6_400).contains(&args.horizon_ms) {
        problems.push(format!(
            "--horizon-ms {}: must be in 1..=6400 (at most 64 steps)",
            args.horizon_ms
        ));
    } else if schedulers.contains(&Scheduler::Fold) && (args.horizon_ms as f64) < 1000.0 / args.rate
    {
        problems.push(format!(
            "--horizon-ms {}: the fold scheduler needs at least one step ({} ms)",
            args.horizon_ms,
            1000.0 / args.rate
        ));
    }
    if !(args.v2x_delay_ms.is_finite() && (0.0..=5000.0).contains(&args.v2x_delay_ms)) {
        problems.push(format!(
            "--v2x-delay-ms {}: must be in [0, 5000]",
            args.v2x_delay_ms
        ));
    }
    let mut observers = Vec::new();
    for name in &args.observers {
        match Observers::parse(name) {
            Some(o) if observers.contains(&o) => {
                problems.push(format!("--observers: {name} is listed twice"));
            }
            Some(o) => observers.push(o),
            None => problems.push(format!(
                "--observers {name:?}: expected none, record, view or record+view (several comma-separated)"
            )),
        }
    }
    if observers.is_empty() {
        observers.push(Observers::default());
    }
    if problems.is_empty() {
        Ok(waits
            .iter()
            .flat_map(|w| {
                let observers = &observers;
                schedulers
                    .iter()
                    .flat_map(move |s| observers.iter().map(move |o| (*w, *s, *o)))
            })
            .collect())
    } else {
        bail!("{}", problems.join("\n"))
    }
}

/// The tracker's scheduler in a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheduler {
    /// Steps at their deadline (or watermark), late frames dropped: the tracker without a
    /// horizon.
    Deadline,
    /// Steps at their first frame, late frames folded in by re-running (eager firing with a
    /// horizon).
    Fold,
}

impl Scheduler {
    fn parse(s: &str) -> Option<Self> {
        match s {
            "deadline" => Some(Self::Deadline),
            "fold" => Some(Self::Fold),
            _ => None,
        }
    }

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Deadline => "deadline",
            Self::Fold => "fold",
        }
    }
}

/// Runs the benchmark, one run per wait mode; writes the configuration used, every run's
/// outputs and `pipeline.json` into [`Options::out`]. `stop` is asked while the processes run
/// (they are then terminated); `progress` hears of each run's start.
pub fn run(
    config_dir: &Path,
    args: &Options,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(&str),
) -> Result<Report> {
    let waits = check(args)?;
    let cfg_dir = args.out.join("config");
    write_config(
        &cfg_dir,
        config_dir,
        args.sensors,
        "roadfuse bench pipeline",
        &["tracker.toml", "methods.toml", "runtime.toml"],
    )?;
    // The same options the processes will read from the copy.
    let set = ConfigSet::load(Some(&cfg_dir))?;
    let mut runs = Vec::new();
    for (k, (wait, sched, observers)) in waits.iter().enumerate() {
        // Without --wait, the tracker's mode as runtime.toml resolves it, said so.
        let wait_name = wait.map_or_else(
            || {
                let from_file = set
                    .runtime
                    .as_ref()
                    .map(|r| r.resolve("tracker").wait)
                    .unwrap_or_default();
                format!("{}-from-runtime", from_file.name())
            },
            |w| w.name().to_owned(),
        );
        let mut label = format!("{wait_name}-{}", sched.name());
        if *observers != Observers::default() {
            label = format!("{label}-{}", observers.name().replace('+', "-"));
        }
        progress(&label);
        let mut run = run_once(
            &cfg_dir,
            args,
            (*wait, *sched, *observers),
            &label,
            k,
            &set,
            stop,
        )?;
        run.wait = wait_name;
        runs.push(run);
    }
    let report = Report {
        sensors: args.sensors,
        rate_hz: args.rate,
        targets: args.targets,
        duration_s: args.duration,
        warmup_s: args.warmup,
        mode: args.mode.clone(),
        method: format!("{} ({})", args.method, args.tune),
        phases: if args.in_phase { "aligned" } else { "spread" }.to_owned(),
        v2x_delay_ms: args.v2x_delay_ms,
        horizon_ms: args.horizon_ms,
        runs,
    };
    let json = crate::json_with_provenance(&report).context("serialising the report")?;
    std::fs::write(args.out.join("pipeline.json"), &json).context("writing pipeline.json")?;
    Ok(report)
}

#[allow(clippy::too_many_arguments)]
fn run_once(
    cfg_dir: &Path,
    args: &Options,
    (wait, sched, observers): (Option<WaitMode>, Scheduler, Observers),
    label: &str,
    k: usize,
    set: &ConfigSet,
    stop: &dyn Fn() -> bool,
) -> Result<RunReport> {
    let exe = args.exe.as_path();
    let out = args.out.join(format!("run_{label}"));
    let _ = std::fs::remove_dir_all(&out);
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let prefix = format!("rfbp{}r{k}_", std::process::id());
    let root = std::env::temp_dir().join(format!("roadfuse-bench-{}-{k}", std::process::id()));
    let s = |p: &Path| p.display().to_string();
    let mut common = vec![
        "--iceoryx2-config".to_owned(),
        s(&args.iceoryx2_config),
        "--iceoryx2-prefix".into(),
        prefix.clone(),
        "--iceoryx2-root".into(),
        s(&root),
        "--site".into(),
        "bench".into(),
        "--config-dir".into(),
        s(cfg_dir),
    ];
    if let Some(w) = wait {
        common.extend(["--wait".to_owned(), w.name().to_owned()]);
    }
    let keep = if args.keep_samples {
        // Every step and frame of the run, with room to spare.
        (((args.warmup + args.duration) * args.rate) as usize + 1000).to_string()
    } else {
        "0".to_owned()
    };
    let realtime = args.mode == "realtime";
    let step_ms = 1000.0 / args.rate;
    // Frames are stamped from one period on; the first measured one is the first at or after
    // the warm-up.
    let record_from_ns = ((args.warmup * 1e9) as i64).to_string();
    let ipc =
        roadfuse_runtime::transport::ipc_config(&args.iceoryx2_config, Some(&prefix), Some(&root))?;
    let mut sup = Supervisor::new();
    sup.set_drop_grace(GRACE);
    let mut names_rt: Vec<(String, String)> = Vec::new();
    let resolved = |role: &str| {
        let mut r = set.realtime(role);
        if let Some(w) = wait {
            r.wait = w;
        }
        r.to_string()
    };
    let started = Instant::now();
    let mut observer_ids = Vec::new();
    let result = (|| -> Result<Vec<(String, f64, f64)>> {
        let mut spawn = |spec: ChildSpec| {
            sup.spawn(
                spec.policy(RestartPolicy::never())
                    .on_exit(cleanup_hook(ipc.clone())),
            )
        };
        // Observers first (they never slow what they watch: they read the taps).
        if observers.record {
            let mut r_args = vec![
                "record".to_owned(),
                "--out".into(),
                s(&out.join("recording.mcap")),
                "--until-tracker-exits".into(),
                "--counters".into(),
                s(&out.join("record_counters.txt")),
            ];
            r_args.extend(common.iter().cloned());
            observer_ids.push(spawn(child(exe, "record", &r_args, &logs))?);
            names_rt.push(("record".into(), resolved("record")));
        }
        if observers.view {
            let mut v_args = vec![
                "view".to_owned(),
                "--port".into(),
                "0".into(),
                "--port-file".into(),
                s(&out.join("view_port.txt")),
            ];
            v_args.extend(common.iter().cloned());
            observer_ids.push(spawn(child(exe, "view", &v_args, &logs))?);
            names_rt.push(("view".into(), resolved("view")));
        }
        let mut t_args = vec![
            "tracker".to_owned(),
            "--method".into(),
            args.method.clone(),
            "--tune".into(),
            args.tune.clone(),
            "--out".into(),
            s(&out),
            "--run".into(),
            "bench".into(),
            "--step-ms".into(),
            step_ms.to_string(),
            "--keep-samples".into(),
            keep.clone(),
            "--record-from-ns".into(),
            record_from_ns.clone(),
        ];
        if realtime {
            t_args.extend([
                "--realtime".to_owned(),
                "1".into(),
                "--slack-ms".into(),
                args.slack_ms.to_string(),
            ]);
            let (horizon_ms, eager) = match sched {
                Scheduler::Deadline => (0, false),
                Scheduler::Fold => (args.horizon_ms, true),
            };
            t_args.extend([
                "--horizon-ms".to_owned(),
                horizon_ms.to_string(),
                "--eager".into(),
                eager.to_string(),
            ]);
        }
        t_args.extend(common.iter().cloned());
        spawn(child(exe, "tracker", &t_args, &logs))?;
        names_rt.push(("tracker".into(), resolved("tracker")));
        let mut p_args = vec![
            "probe".to_owned(),
            "--out".into(),
            s(&out.join("probe")),
            "--keep-samples".into(),
            keep.clone(),
            "--record-from-ns".into(),
            record_from_ns.clone(),
        ];
        p_args.extend(common.iter().cloned());
        spawn(child(exe, "probe", &p_args, &logs))?;
        names_rt.push(("probe".into(), resolved("probe")));
        // The probe subscribes before the first track frame; the drivers wait for the tracker.
        std::thread::sleep(Duration::from_millis(300));
        // Real time: every driver gets the same anchor, far enough ahead for all to be ready.
        let anchor = monotonic_ns() + 1_500_000_000;
        for (i, (name, _)) in sensor_names(args.sensors).iter().enumerate() {
            let counters = out.join(format!("driver_{name}.txt"));
            let mut d_args = driver_args(name, i, args.targets, args.rate, &counters);
            d_args.extend([
                "--duration-s".to_owned(),
                (args.warmup + args.duration).to_string(),
            ]);
            if !args.in_phase {
                // Sensor i of n samples i/n of a period after the boundary.
                let phase_ms = step_ms * i as f64 / args.sensors as f64;
                d_args.extend(["--phase-ms".to_owned(), phase_ms.to_string()]);
            }
            if args.v2x_delay_ms > 0.0 && name.starts_with("lidar") {
                d_args.extend([
                    "--delay-ms".to_owned(),
                    args.v2x_delay_ms.to_string(),
                    "--jitter-ms".into(),
                    (args.v2x_delay_ms / 4.0).to_string(),
                ]);
            }
            if realtime {
                d_args.extend([
                    "--realtime".to_owned(),
                    "1".into(),
                    "--anchor-mono-ns".into(),
                    anchor.to_string(),
                    "--anchor-stamp-ns".into(),
                    "0".into(),
                ]);
            }
            d_args.extend(common.iter().cloned());
            let pname = format!("synth-driver-{name}");
            spawn(child(exe, &pname, &d_args, &logs))?;
            names_rt.push((pname, resolved("synth-driver")));
        }
        // Wait for every process, reaping each with its resource usage.
        let budget = Duration::from_secs_f64(if realtime {
            args.duration + 60.0
        } else {
            (args.warmup + args.duration).max(60.0) * 10.0
        });
        let names: Vec<String> = names_rt.iter().map(|(n, _)| n.clone()).collect();
        let mut cpu: Vec<Option<(f64, f64)>> = vec![None; names.len()];
        let mut observers_told = false;
        while cpu.iter().any(Option::is_none) {
            // Once the pipeline has finished, the observers are asked to stop (the recorder
            // also ends by itself when the tracker has gone).
            let pipeline_done = cpu
                .iter()
                .enumerate()
                .all(|(i, c)| c.is_some() || observer_ids.iter().any(|id| id.0 == i));
            if pipeline_done && !observers_told {
                observers_told = true;
                for id in &observer_ids {
                    sup.signal(*id, libc::SIGTERM);
                }
            }
            ensure!(!stop(), "stopped; logs in {}", logs.display());
            if started.elapsed() > budget {
                bail!(
                    "the run did not finish within {:.0} s; logs in {}",
                    budget.as_secs_f64(),
                    logs.display()
                );
            }
            for ev in sup.poll() {
                if let EventKind::Exited(x) = ev.kind {
                    if !x.status.success() {
                        let log = logs.join(format!("{}.log", ev.name));
                        bail!(
                            "{} failed with {}; its log ({}):\n{}",
                            ev.name,
                            x.status,
                            log.display(),
                            last_lines(&log, 20)
                        );
                    }
                    if let Some(c) = cpu.get_mut(ev.child.0) {
                        *c = Some((x.user_s, x.sys_s));
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        Ok(names
            .into_iter()
            .zip(cpu)
            .map(|(name, c)| {
                let (u, s) = c.unwrap_or_default();
                (name, u, s)
            })
            .collect())
    })();
    let wall_s = started.elapsed().as_secs_f64();
    // Nothing runs after a success; after a failure the rest are stopped.
    sup.terminate_all(GRACE);
    let left = cleanup(&prefix, &root, &args.iceoryx2_config);
    if !left.is_empty() {
        tracing::warn!(?left, "iceoryx2 files were left behind and removed");
    }
    let cpu = result?;
    let mut run = collect(&out, args, label, wall_s, &cpu, &names_rt)?;
    run.scheduler = sched.name().to_owned();
    run.observers = observers.name().to_owned();
    run.iceoryx2_prefix = prefix;
    Ok(run)
}

/// Reads the histograms and counters a run's processes wrote.
fn collect(
    out: &Path,
    args: &Options,
    label: &str,
    wall_s: f64,
    cpu: &[(String, f64, f64)],
    names_rt: &[(String, String)],
) -> Result<RunReport> {
    // Each metric's histogram, read once: for its row and for the plot.
    let mut histograms = Vec::new();
    let mut rows = Vec::new();
    let mut read = |path: PathBuf, metric: &str, by: &str| -> Result<()> {
        // The tracker writes one interval per health period: the run is their sum.
        let (_, h) =
            read_v2_log_total(&path).with_context(|| format!("reading {}", path.display()))?;
        let samples = path.with_extension("samples");
        rows.push(Row {
            metric: metric.to_owned(),
            recorded_by: by.to_owned(),
            summary: Summary::of(&h),
            hlog: path,
            samples: samples.is_file().then_some(samples),
        });
        histograms.push(h);
        Ok(())
    };
    let lat = out.join("latency_bench");
    for (name, _) in sensor_names(args.sensors) {
        let m = format!("transport_{name}");
        read(lat.join(format!("{m}.hlog")), &m, "tracker")?;
    }
    for m in [
        "scheduler_wait",
        "update_loop",
        "rerun_step",
        "rollback",
        "track_published",
    ] {
        read(lat.join(format!("{m}.hlog")), m, "tracker")?;
    }
    let probe = out.join("probe");
    read(
        probe.join("tracks_transport.hlog"),
        "tracks_transport",
        "probe",
    )?;
    read(probe.join("end_to_end.hlog"), "end_to_end", "probe")?;
    let p99 = |name: &str| {
        rows.iter()
            .find(|r| r.metric == name)
            .map_or(0, |r| r.summary.p99_ns)
    };
    let slowest_transport = rows
        .iter()
        .filter(|r| r.metric.starts_with("transport_"))
        .map(|r| r.summary.p99_ns)
        .max()
        .unwrap_or(0);
    let sum_of_parts_p99_ns =
        slowest_transport + p99("scheduler_wait") + p99("update_loop") + p99("tracks_transport");
    let end_to_end_p99_ns = p99("end_to_end");

    let mut counters = BTreeMap::new();
    let num = |m: &BTreeMap<String, String>, k: &str| m.get(k).and_then(|v| v.parse::<u64>().ok());
    for (name, _) in sensor_names(args.sensors) {
        let c = read_counters(&out.join(format!("driver_{name}.txt")))?;
        counters.insert(
            format!("driver.{name}.frames"),
            num(&c, "frames").unwrap_or(0),
        );
    }
    let t = read_counters(&out.join("counters_bench.txt"))?;
    for (k, v) in &t {
        if let Ok(v) = v.parse::<u64>() {
            counters.insert(format!("tracker.{k}"), v);
        }
    }
    let p = read_counters(&probe.join("probe_counters.txt"))?;
    for (k, v) in &p {
        if let Ok(v) = v.parse::<u64>() {
            counters.insert(format!("probe.{k}"), v);
        }
    }
    let processes = cpu
        .iter()
        .map(|(name, user_s, sys_s)| ProcessRow {
            name: name.clone(),
            realtime: names_rt
                .iter()
                .find(|(n, _)| n == name)
                .map_or_else(String::new, |(_, r)| r.clone()),
            user_s: *user_s,
            sys_s: *sys_s,
            cpu_share: (user_s + sys_s) / wall_s.max(1e-9),
        })
        .collect();
    if let Ok(r) = read_counters(&out.join("record_counters.txt")) {
        for (k, v) in &r {
            if let Ok(v) = v.parse::<u64>() {
                counters.insert(format!("record.{k}"), v);
            }
        }
    }
    let run = RunReport {
        wait: label.to_owned(),
        scheduler: String::new(),
        observers: String::new(),
        label: label.to_owned(),
        iceoryx2_prefix: String::new(),
        wall_s,
        rows,
        processes,
        counters,
        sum_of_parts_p99_ns,
        end_to_end_p99_ns,
    };
    plot(out, &run, &histograms)?;
    Ok(run)
}

/// The HdrHistogram-style percentile plot of a run (`histograms` in the order of its rows).
fn plot(out: &Path, run: &RunReport, histograms: &[Histogram<u64>]) -> Result<()> {
    let series = run
        .rows
        .iter()
        .zip(histograms)
        .map(|(r, h)| (r.metric.clone(), crate::resolved_percentiles(h)))
        .collect();
    let chart = roadfuse_plot::PercentileChart {
        title: format!("roadfuse bench pipeline, {}", run.label),
        y_label: "latency (µs)".into(),
        series,
    };
    let path = out.join(format!("percentiles_{}.png", run.label));
    roadfuse_plot::percentile_plot(&path, &chart)
        .with_context(|| format!("writing {}", path.display()))
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

/// The tables printed for a report.
pub fn render(report: &Report, out: &Path) -> String {
    let mut s = format!(
        "roadfuse bench pipeline: {} sensors × {} targets at {} Hz, {} s measured after {} s warm-up, {} mode, {}\nsensor phases {}, LiDAR V2X delay {} ms, fold horizon {} ms\n",
        report.sensors,
        report.targets,
        report.rate_hz,
        report.duration_s,
        report.warmup_s,
        report.mode,
        report.method,
        report.phases,
        report.v2x_delay_ms,
        report.horizon_ms
    );
    for run in &report.runs {
        s.push_str(&format!(
            "\n== wait {}, scheduler {}, observers {} (wall {:.1} s) ==\n",
            run.wait, run.scheduler, run.observers, run.wall_s
        ));
        s.push_str(&format!(
            "{:<20} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
            "metric [µs]", "count", "p50", "p90", "p99", "p99.9", "p99.99", "max"
        ));
        for r in &run.rows {
            s.push_str(&format!(
                "{:<20} {:>8} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}\n",
                r.metric,
                r.summary.count,
                us(r.summary.p50_ns),
                us(r.summary.p90_ns),
                us(r.summary.p99_ns),
                us(r.summary.p999_ns),
                us(r.summary.p9999_ns),
                us(r.summary.max_ns)
            ));
        }
        s.push_str(&format!(
            "end-to-end p99 {:.1} µs; sum of the parts' p99 (slowest sensor transport + scheduler wait + update loop + tracks transport) {:.1} µs\n",
            us(run.end_to_end_p99_ns),
            us(run.sum_of_parts_p99_ns)
        ));
        s.push_str(&format!(
            "{:<26} {:>8} {:>8} {:>7}  real-time options\n",
            "process", "user s", "sys s", "CPU %"
        ));
        for p in &run.processes {
            s.push_str(&format!(
                "{:<26} {:>8.2} {:>8.2} {:>7.1}  {}\n",
                p.name,
                p.user_s,
                p.sys_s,
                100.0 * p.cpu_share,
                p.realtime
            ));
        }
        let c = &run.counters;
        let get = |k: &str| c.get(k).copied().unwrap_or(0);
        let mut line = String::from("counters:");
        for (k, v) in c {
            if k.starts_with("driver.") {
                line.push_str(&format!(" {k} {v},"));
            }
        }
        for (k, v) in c {
            if let Some(rest) = k.strip_prefix("tracker.")
                && (rest.starts_with("received.")
                    || rest.starts_with("late.")
                    || rest.starts_with("folded.")
                    || rest.starts_with("overflow."))
            {
                line.push_str(&format!(" {rest} {v},"));
            }
        }
        line.push_str(&format!(
            " steps {}, deadline steps {}, rollbacks {}, re-run steps {}, deepest rollback {} steps, probe frames {}, probe missed steps {}\n",
            get("tracker.steps"),
            get("tracker.deadline_steps"),
            get("tracker.rollbacks"),
            get("tracker.rerun_steps"),
            get("tracker.deepest_rollback_steps"),
            get("probe.frames"),
            get("probe.missed_steps")
        ));
        s.push_str(&line);
        if c.keys().any(|k| k.starts_with("record.")) {
            let missed: u64 = c
                .iter()
                .filter(|(k, _)| k.starts_with("record.recorder.missed."))
                .map(|(_, v)| v)
                .sum();
            s.push_str(&format!(
                "recorder: {} track frames, {missed} detection frames missed, {} dropped (writer behind)\n",
                get("record.recorder.tracks"),
                get("record.recorder.queue_full")
            ));
        }
        if report.mode == "flood" {
            let active_s = get("tracker.active_ns") as f64 * 1e-9;
            s.push_str(&format!(
                "throughput: {} steps in {:.3} s (first frame received to last step published) = {:.0} steps/s, {:.1}× real time\n",
                get("tracker.steps"),
                active_s,
                get("tracker.steps") as f64 / active_s.max(1e-9),
                get("tracker.steps") as f64 / report.rate_hz / active_s.max(1e-9)
            ));
        }
    }
    if report.runs.len() > 1 {
        s.push_str("\n== p99 [µs] side by side ==\n");
        s.push_str(&format!("{:<20}", "metric"));
        for run in &report.runs {
            s.push_str(&format!(" {:>14}", run.label));
        }
        s.push('\n');
        for (i, r) in report.runs[0].rows.iter().enumerate() {
            s.push_str(&format!("{:<20}", r.metric));
            for run in &report.runs {
                s.push_str(&format!(
                    " {:>14.1}",
                    run.rows.get(i).map_or(f64::NAN, |r| us(r.summary.p99_ns))
                ));
            }
            s.push('\n');
        }
        s.push_str(&format!("{:<20}", "CPU s (all)"));
        for run in &report.runs {
            let total: f64 = run.processes.iter().map(|p| p.user_s + p.sys_s).sum();
            s.push_str(&format!(" {total:>14.2}"));
        }
        s.push('\n');
    }
    s.push_str(&format!(
        "written: {}/pipeline.json, run_<wait>-<scheduler>/percentiles_<wait>-<scheduler>.png, .hgrm/.hlog under run_<wait>-<scheduler>/\n",
        out.display()
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensors_alternate_kinds_and_the_file_resolves() {
        let text = roadfuse_launcher::synthetic::sensors_toml(3, "roadfuse bench pipeline");
        let f = roadfuse_fusion::config::SensorsFile::from_toml(&text, "bench").expect("valid");
        let names: Vec<(&str, u16)> = f.sensor.iter().map(|s| (s.name.as_str(), s.id)).collect();
        assert_eq!(names, [("radar0", 1), ("lidar1", 2), ("radar2", 3)]);
        assert_eq!(f.sensor[1].group, "lidar");
    }

    #[test]
    fn summaries_follow_the_nearest_rank_definition() {
        // 1..=1000 ns: the q-quantile is the value of rank ⌈q·1000⌉, i.e. q·1000 itself; values
        // below 2048 are exact at 3 significant digits.
        let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000, 3).expect("bounds");
        for v in 1..=1000u64 {
            h.record(v).expect("in range");
        }
        let r = Summary::of(&h);
        assert_eq!(
            (
                r.count, r.p50_ns, r.p90_ns, r.p99_ns, r.p999_ns, r.p9999_ns, r.max_ns
            ),
            (1000, 500, 900, 990, 999, 1000, 1000)
        );
    }
}
