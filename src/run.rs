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
        }
    }
}

/// Runs `roadfuse run`.
pub fn run(config_dir: &Path, args: &RunArgs) -> Result<()> {
    let set = crate::load(config_dir)?;
    let opts = RunOptions {
        method: args.method.clone(),
        tune: args.tune.clone(),
        realtime: args.realtime,
        lidar_delay_ms: args.lidar_delay_ms,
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
            println!("default scenario: {} ({how})", dir.display());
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
    println!(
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
    println!(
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
        println!(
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
        println!(
            "\n{run_name}: {} steps, {} confirmed tracks, {:.1} s wall; {}",
            get("steps"),
            get("confirmed_tracks"),
            r.wall_s,
            sensors.join("; ")
        );
        let lat = out.join(format!("latency_{run_name}"));
        print!(
            "{}",
            std::fs::read_to_string(lat.join("table.txt")).unwrap_or_default()
        );
        println!(
            "  outputs: {}, {}/ (.hgrm, .hlog), logs in {}",
            roadfuse_pipeline::fusion_loop::track_log_path(out, &run_name).display(),
            lat.display(),
            logs.display()
        );
        if r.interrupted {
            return Err(crate::Interrupted(format!("by a signal after {run_name}")).into());
        }
    }
    Ok(())
}
