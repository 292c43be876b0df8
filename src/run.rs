//! `roadfuse run`: replays dataset runs through the real pipeline ([`roadfuse_launcher::run`]:
//! the tracker and the drivers as child processes over iceoryx2, checked before anything is
//! spawned, a failed child ending the run). This file finds the dataset (the bundled default
//! scenario unless `--dataset`) and the calibration file, forwards Ctrl-C/SIGTERM as the stop,
//! and prints each run's counters, latency table and outputs.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, anyhow};
use roadfuse_data::sim::ensure_default_scenario;
use roadfuse_launcher::run::{self as deploy, RunBatch, RunOptions};

/// Options of `roadfuse run`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Dataset folder (default: the bundled default scenario).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Only this run.
    #[arg(long, conflicts_with = "all")]
    pub run: Option<String>,
    /// Every run of the dataset, calibration split included (default: the evaluation runs).
    #[arg(long)]
    pub all: bool,
    /// Method preset.
    #[arg(long, default_value = "aekf", value_parser = crate::experiment::method_parser())]
    pub method: String,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Real-time mode: drivers publish each frame at its arrival time (its stamp when the
    /// dataset records none), the tracker schedules steps as tracker.toml `[live]` says (its
    /// first frame or its deadline; late frames folded in within the horizon); `--realtime`
    /// alone is 1× real time, `--realtime=4` four times faster.
    #[arg(long, num_args = 0..=1, default_missing_value = "1.0")]
    pub realtime: Option<f64>,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else the simulator's
    /// `truth/calibration.toml`, else none).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Output folder: track logs, latency files, process logs.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// The iceoryx2 configuration file (default: `<config-dir>/iceoryx2.toml`).
    #[arg(long)]
    pub iceoryx2_config: Option<PathBuf>,
    /// Fault injection: extra delay of every LiDAR frame in real time, ms.
    #[arg(long, default_value_t = 0.0, hide = true)]
    pub lidar_delay_ms: f64,
    /// Record each run to `<DIR>/<run>.mcap` (every detection frame, track frame and health
    /// snapshot; `roadfuse replay --mcap` replays it). Existing recordings are never overwritten.
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Serve the Foxglove live view of each run on this port of 127.0.0.1 (0: any free port;
    /// the port is written to `<out>/view_port_<run>.txt`), with the dataset's reference.
    #[arg(long, value_name = "PORT")]
    pub view: Option<u16>,
    /// Print one JSON document on stdout at the end (every run's counters, wall time and
    /// outputs, and the accuracy); the progress lines go to stderr.
    #[arg(long)]
    pub json: bool,
}

impl RunArgs {
    /// The default job: the default scenario's evaluation runs, AEKF, replay, into `out/`.
    pub fn default_job() -> Self {
        Self {
            dataset: None,
            run: None,
            all: false,
            method: "aekf".into(),
            tune: "full".into(),
            realtime: None,
            calibration: None,
            out: PathBuf::from("out"),
            iceoryx2_config: None,
            lidar_delay_ms: 0.0,
            record: None,
            view: None,
            json: false,
        }
    }
}

/// Runs `roadfuse run`.
pub fn run(config_dir: &Path, args: &RunArgs) -> Result<()> {
    // With --json, stdout holds only the document: the human lines go to stderr.
    macro_rules! say {
        ($($t:tt)*) => {
            if args.json {
                eprintln!($($t)*)
            } else {
                println!($($t)*)
            }
        };
    }
    let mut results = Vec::new();
    let set = crate::load(config_dir)?;
    let opts = RunOptions {
        method: args.method.clone(),
        tune: args.tune.clone(),
        realtime: args.realtime,
        lidar_delay_ms: args.lidar_delay_ms,
        record: args.record.clone(),
        view: args.view,
        iceoryx2_config: args
            .iceoryx2_config
            .clone()
            .unwrap_or_else(|| config_dir.join("iceoryx2.toml")),
    };
    let checked = deploy::check(&set, &opts).map_err(|e| anyhow!("roadfuse run: {e}"))?;
    let dataset = match &args.dataset {
        Some(d) => d.clone(),
        None => {
            let cache = roadfuse_experiment::replay::cache_dir();
            let (dir, generated) = ensure_default_scenario(&cache, 2).with_context(|| {
                format!("preparing the default scenario in {}", cache.display())
            })?;
            let how = if generated.is_some() {
                "generated now"
            } else {
                "cached"
            };
            say!("default scenario: {} ({how})", dir.display());
            dir
        }
    };
    let runs = deploy::select_runs(&dataset, args.run.as_deref(), args.all)?;
    let theta = match roadfuse_experiment::find_calibration(&dataset, args.calibration.as_deref()) {
        Some(t) => {
            let value = roadfuse_experiment::read_calibration(&t).context("--calibration")?;
            Some((t, value))
        }
        None => None,
    };
    let theta_path = theta.as_ref().map(|(p, _)| p.clone());
    let exe = std::env::current_exe().context("locating the roadfuse binary")?;
    let paths = (exe, config_dir.to_path_buf());
    let replay = RunBatch::plan(checked, opts, dataset, runs, theta, &args.out, paths)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the signal handler")?;
    }
    say!(
        "roadfuse run: {} run(s) of {}, method {}, tune {}, {}",
        replay.runs.len(),
        replay.dataset.display(),
        replay.checked.method,
        args.tune,
        match args.realtime {
            Some(s) => format!("real time ×{s}"),
            None => "replay (as fast as the tracker takes frames)".into(),
        }
    );
    say!(
        "  radar calibration: {}",
        match &theta_path {
            None => "none (radar positions and clock uncorrected)".into(),
            Some(p) if p.parent().is_some_and(|d| d.ends_with("truth")) => format!(
                "{} (the simulator's true θ; `roadfuse calibrate` writes the dataset's own)",
                p.display()
            ),
            Some(p) => p.display().to_string(),
        }
    );
    let (out, logs) = (&replay.out, &replay.logs);
    for i in 0..replay.runs.len() {
        let scope = replay.prepare(i, "rf")?;
        let run_name = scope.name.clone();
        say!(
            "  {run_name}: iceoryx2 prefix {}, root {}",
            scope.prefix,
            scope.root.display()
        );
        let r = replay.execute(scope, &|| stop.load(Ordering::SeqCst), &mut || {
            eprintln!("roadfuse run: stopping (signal received); the tracker flushes its outputs")
        })?;
        if !r.left.is_empty() {
            eprintln!(
                "roadfuse run: warning: {} iceoryx2 file(s) were left by {run_name} and removed",
                r.left.len()
            );
        }
        let get = |k: &str| r.counters.get(k).map_or("?", String::as_str);
        let sensors: Vec<String> = replay
            .checked
            .cfg
            .sensors
            .iter()
            .filter(|s| s.enabled)
            .map(|s| {
                let n = &s.name;
                format!(
                    "{n} {} received / {} accepted / {} late",
                    get(&format!("received.{n}")),
                    get(&format!("accepted.{n}")),
                    get(&format!("late.{n}"))
                )
            })
            .collect();
        say!(
            "\n{run_name}: {} steps, {} confirmed tracks, {:.1} s wall; {}",
            get("steps"),
            get("confirmed_tracks"),
            r.wall_s,
            sensors.join("; ")
        );
        let lat = out.join(format!("latency_{run_name}"));
        say!(
            "{}",
            std::fs::read_to_string(lat.join("table.txt"))
                .unwrap_or_default()
                .trim_end()
        );
        let track_log = roadfuse_pipeline::fusion_loop::track_log_path(out, &run_name);
        say!(
            "  outputs: {}, {}/ (.hgrm, .hlog), logs in {}",
            track_log.display(),
            lat.display(),
            logs.display()
        );
        if let Some((path, c)) = &r.recording {
            let get = |k: &str| c.get(k).map_or("?", String::as_str);
            let missed: u64 = c
                .iter()
                .filter(|(k, _)| k.starts_with("recorder.missed."))
                .filter_map(|(_, v)| v.parse::<u64>().ok())
                .sum();
            say!(
                "  recording: {} ({} file(s)), {} track frames, {missed} detection frames missed, {} dropped",
                path.display(),
                get("files"),
                get("recorder.tracks"),
                get("recorder.queue_full")
            );
        }
        results.push(serde_json::json!({
            "run": run_name,
            "recording": r.recording.as_ref().map(|(p, c)| serde_json::json!({"path": p, "counters": c})),
            "counters": r.counters,
            "wall_s": r.wall_s,
            "interrupted": r.interrupted,
            "track_log": track_log,
            "latency_dir": lat,
        }));
        if r.interrupted {
            return Err(crate::Interrupted(format!("by a signal after {run_name}")).into());
        }
    }
    if args.realtime.is_none() {
        say!(
            "  (replay: the drivers publish as fast as the tracker takes frames, so transport and \
             track_published include the time a frame waits in the queue; `roadfuse bench pipeline` \
             measures delivery latency)"
        );
    }
    // θ as every radar's set, read once for the accuracy and the provenance.
    let theta_set = match &theta_path {
        Some(p) => roadfuse_experiment::read_calibration_set(p).map(|t| (t, Some(p.clone()))),
        None => Ok((Default::default(), None)),
    };
    let mut accuracy_json = None;
    let scored = theta_set
        .as_ref()
        .map_err(|e| anyhow!("{e:#}"))
        .and_then(|theta| {
            accuracy(
                &set,
                &replay.dataset,
                theta,
                &replay.runs,
                out,
                replay.checked.method,
                &args.tune,
            )
        });
    match scored {
        Ok(Some((line, summary))) => {
            say!("{line}");
            accuracy_json = Some(summary);
        }
        Ok(None) => {}
        Err(e) => say!("accuracy: not scored ({e:#})"),
    }
    if args.json {
        let doc = serde_json::json!({
            "dataset": replay.dataset,
            "method": args.method,
            "tune": args.tune,
            "realtime": args.realtime,
            "runs": results,
            "accuracy": accuracy_json,
        });
        let provenance =
            roadfuse_experiment::provenance::of_parts(&replay.dataset, &set, &theta_set?, None)?;
        crate::experiment::print_json(&provenance, &doc)?;
    }
    Ok(())
}

/// What the runs achieved: their track logs scored against the dataset's target reference
/// with the paper's sticky evaluator (and against the scene's ground truth where the dataset
/// has one), the same scoring as `roadfuse eval`, as a line and as JSON; `None` when no run
/// has a segment.
fn accuracy(
    set: &roadfuse_runtime::config_set::ConfigSet,
    dataset: &Path,
    theta: &(roadfuse_data::transform::CalibrationSet, Option<PathBuf>),
    runs: &[String],
    out: &Path,
    method: roadfuse_fusion::config::Method,
    tune: &str,
) -> Result<Option<(String, serde_json::Value)>> {
    use roadfuse_data::manifest::Split;
    let exp = roadfuse_experiment::Experiment::load(
        dataset,
        set.clone(),
        &[Split::Calibration, Split::Evaluation],
        theta.clone(),
    )?;
    let step_ns = roadfuse_runtime::scheduler::SchedulerConfig::default().step_ns;
    let mut segments = Vec::new();
    let mut figure = None;
    for name in runs {
        let Some(i) = exp.runs.iter().position(|r| &r.name == name) else {
            continue;
        };
        let path = roadfuse_pipeline::fusion_loop::track_log_path(out, name);
        let log = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
        let scored = exp.score_log(i, &log, step_ns, figure.is_none(), &|| false)?;
        segments.extend(scored.segments);
        if let Some(tracks) = &scored.tracks {
            let png = out.join(format!("birdseye_{name}.png"));
            let what = format!("{} ({tune} tune), from the track log", method.name());
            if roadfuse_experiment::report::birdseye_of(&exp, i, tracks, &what, &png)? {
                figure = Some(png);
            }
        }
    }
    if segments.is_empty() {
        return Ok(None);
    }
    let r = roadfuse_experiment::eval::summarize(method, tune, &segments);
    let o = &r.overall;
    let mut line = format!(
        "accuracy against the dataset's reference ({} segments; sticky evaluator, gate {} m): \
         target RMSE {:.3} m averaged over segments, {:.3} m pooled; match rate {:.3}",
        o.segments, exp.eval.gate_m, o.rmse_mean_m, o.pooled.rmse_m, o.match_rate_mean
    );
    if let Some(scene) = &r.scene {
        line.push_str(&format!(
            "; scene over every covered vehicle: MOTA {:.3}, IDF1 {:.3}, {} ID switches",
            scene.mota, scene.idf1, scene.counts.id_switches
        ));
    }
    if let Some(png) = &figure {
        line.push_str(&format!("\n  bird's-eye view: {}", png.display()));
    }
    let summary = serde_json::json!({
        "segments": o.segments,
        "rmse_mean_m": o.rmse_mean_m,
        "rmse_pooled_m": o.pooled.rmse_m,
        "match_rate_mean": o.match_rate_mean,
        "scene": r.scene,
        "birdseye": figure,
    });
    Ok(Some((line, summary)))
}
