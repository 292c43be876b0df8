//! `roadfuse`: the command-line tool that validates configuration and runs the fusion core.
//!
//! The default job (`roadfuse` with no arguments, i.e. `cargo run --release`) is `roadfuse run`
//! on the bundled default scenario (generated on first use): the tracker and the drivers run as
//! separate processes over iceoryx2, and it prints the track count, the latency table and where
//! the outputs are. The process bodies are subcommands of this same binary (`tracker`,
//! `radar-driver`, `cv-bridge`), so `cargo run` builds everything the pipeline needs.

mod ablate;
mod bench;
mod calibrate;
mod eval;
mod experiment;
mod replay;
mod report;
mod run;
mod serve;
mod soak;
mod status;
mod tune;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use roadfuse_data::sim::{SimConfig, SimOptions, Summary, generate};
use roadfuse_fusion::config::Method;
use roadfuse_fusion::synthetic::{Scene, SceneConfig, Truth};
use roadfuse_fusion::{SensorBatch, Track, Tracker};

#[derive(Parser, Debug)]
#[command(
    name = "roadfuse",
    version,
    about = "Roadside radar + connected-vehicle LiDAR tracking"
)]
struct Cli {
    /// Folder holding sensors.toml, tracker.toml and methods.toml.
    #[arg(
        long,
        global = true,
        default_value = "config",
        env = "ROADFUSE_CONFIG_DIR"
    )]
    config_dir: PathBuf,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Replay dataset runs through the tracker and driver processes over iceoryx2 (the default
    /// job).
    Run(run::RunArgs),
    /// The live deployment, supervised: the tracker and one live driver per sensor, restarted
    /// with back-off when they die, until SIGTERM/Ctrl-C.
    Serve(serve::ServeArgs),
    /// `serve`'s deployment with faults injected on a schedule; a row of RSS, latency,
    /// restarts and counters per interval, and a JSON summary.
    Soak(soak::SoakArgs),
    /// Replay a dataset through the tracker in-process with every method and score it.
    Replay(replay::ReplayArgs),
    /// The paper's overall and by-segment tables on a dataset (sticky evaluator).
    Eval(eval::EvalArgs),
    /// Estimate the radar calibration θ from the calibration runs; writes calibration.toml.
    Calibrate(calibrate::CalibrateArgs),
    /// The paper's robustness experiments: LiDAR rate, occlusion windows, motion bins.
    Ablate(ablate::AblateArgs),
    /// Every experiment of the paper on a dataset: report.md, JSON tables and PNG figures.
    Report(report::ReportArgs),
    /// Grid-search one method's parameters on the calibration split; writes a methods table.
    Tune(tune::TuneArgs),
    /// The tracker process (normally started by `roadfuse run`).
    Tracker(roadfuse_pipeline::nodes::tracker::Args),
    /// The radar driver process (normally started by `roadfuse run`).
    RadarDriver(roadfuse_pipeline::nodes::radar_driver::Args),
    /// The CV bridge process (normally started by `roadfuse run`).
    CvBridge(roadfuse_pipeline::nodes::cv_bridge::Args),
    /// Run every method on a seeded synthetic lane scene (a load generator, no dataset).
    Demo(DemoArgs),
    /// Check the configuration files and list every problem at once.
    Validate,
    /// Print the live status of running processes (their status_<run>.json snapshots); exit 1
    /// if one is stale, has warnings or an absent sensor, 2 if one cannot be read.
    Status(status::StatusArgs),
    /// Simulate the paper's intersection and write a dataset (docs/dataset-format.md).
    Sim(SimArgs),
    /// Latency benchmarks: the pipeline end to end, the transports side by side, step scaling.
    Bench(bench::BenchArgs),
    /// The far side of `roadfuse bench transport` (started by it).
    #[command(hide = true)]
    BenchPeer(bench::transport::PeerArgs),
    /// A synthetic sensor-driver process (started by `roadfuse bench pipeline`).
    #[command(hide = true)]
    SynthDriver(roadfuse_pipeline::nodes::synth_driver::Args),
    /// A subscriber on the tracks service that measures latency (started by `roadfuse bench
    /// pipeline`).
    #[command(hide = true)]
    Probe(roadfuse_pipeline::nodes::probe::Args),
}

#[derive(clap::Args, Debug, Clone)]
struct SimArgs {
    /// Output folder (created; existing run files are overwritten).
    #[arg(long)]
    out: PathBuf,
    /// Number of runs.
    #[arg(long, default_value_t = 15)]
    runs: usize,
    /// Of which the first N form the calibration split.
    #[arg(long, default_value_t = 5)]
    calibration_runs: usize,
    /// Seed; the same seed gives byte-identical files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator parameters overriding the defaults (TOML; see truth/sim.toml of any dataset).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Worker threads (default: available cores).
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(clap::Args, Debug, Clone)]
struct DemoArgs {
    /// Number of synthetic targets.
    #[arg(long, default_value_t = 16)]
    targets: usize,
    /// Steps of 100 ms to run.
    #[arg(long, default_value_t = 600)]
    steps: usize,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    tune: String,
}

impl Default for DemoArgs {
    fn default() -> Self {
        Self {
            targets: 16,
            steps: 600,
            seed: 1,
            tune: "full".into(),
        }
    }
}

/// The configuration set of a folder (every command and process loads it the same way).
pub use roadfuse_runtime::config_set::ConfigSet as Loaded;

/// Loads and validates every configuration file of `dir`, reporting the problems of all of
/// them together.
fn load(dir: &Path) -> Result<Loaded> {
    Ok(Loaded::load(Some(dir))?)
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match &cli.command {
        Some(Command::Tracker(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::tracker::run(a);
        }
        Some(Command::RadarDriver(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::radar_driver::run(a);
        }
        Some(Command::CvBridge(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::cv_bridge::run(a);
        }
        Some(Command::SynthDriver(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::synth_driver::run(a);
        }
        Some(Command::Probe(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::probe::run(a);
        }
        _ => {}
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    if matches!(
        cli.command,
        Some(
            Command::Eval(_)
                | Command::Ablate(_)
                | Command::Tune(_)
                | Command::Calibrate(_)
                | Command::Report(_)
        )
    ) {
        // Experiments stop cleanly on Ctrl-C: install the handler before any work starts.
        experiment::stop_flag();
    }
    match cli.command {
        None => run::run(&cli.config_dir, &run::RunArgs::default_job()),
        Some(Command::Run(args)) => run::run(&cli.config_dir, &args),
        Some(Command::Serve(args)) => serve::serve(&cli.config_dir, &args),
        Some(Command::Soak(args)) => soak::soak(&cli.config_dir, &args),
        Some(Command::Replay(args)) => replay::replay(&cli.config_dir, &args),
        Some(Command::Eval(args)) => eval::eval(&cli.config_dir, &args),
        Some(Command::Calibrate(args)) => calibrate::run(&args),
        Some(Command::Ablate(args)) => ablate::ablate(&cli.config_dir, &args),
        Some(Command::Report(args)) => report::report(&cli.config_dir, &args),
        Some(Command::Tune(args)) => tune::tune(&cli.config_dir, &args),
        // Handled before logging was set up.
        Some(
            Command::Tracker(_)
            | Command::RadarDriver(_)
            | Command::CvBridge(_)
            | Command::SynthDriver(_)
            | Command::Probe(_),
        ) => Ok(()),
        Some(Command::Demo(args)) => demo(&cli.config_dir, &args),
        Some(Command::Validate) => validate(&cli.config_dir),
        Some(Command::Status(args)) => status::status(&args),
        Some(Command::Sim(args)) => sim(&args),
        Some(Command::Bench(args)) => bench::bench(&cli.config_dir, &args),
        Some(Command::BenchPeer(args)) => bench::transport::peer(&args),
    }
}

fn sim(args: &SimArgs) -> Result<()> {
    let cfg = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading simulator configuration {}", path.display()))?;
            SimConfig::from_toml(&text, &path.display().to_string()).map_err(anyhow::Error::msg)?
        }
        None => SimConfig::default(),
    };
    if args.calibration_runs > args.runs {
        bail!(
            "--calibration-runs {} exceeds --runs {}",
            args.calibration_runs,
            args.runs
        );
    }
    let opts = SimOptions {
        runs: args.runs,
        calibration_runs: args.calibration_runs,
        seed: args.seed,
    };
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    let start = Instant::now();
    let bar = indicatif::ProgressBar::new(args.runs as u64).with_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} runs, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix("simulating");
    let summary = generate(&cfg, &args.out, &opts, threads, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .with_context(|| format!("simulating into {}", args.out.display()))?;
    bar.finish_and_clear();
    print_sim_summary(&args.out, &summary, start.elapsed().as_secs_f64());
    Ok(())
}

fn print_sim_summary(out: &Path, s: &Summary, wall_s: f64) {
    let bins = s.motion_bins;
    let total = bins.iter().sum::<u64>().max(1) as f64;
    println!("dataset written to {} in {wall_s:.1} s", out.display());
    println!(
        "  runs {}, segments {}, simulated {:.0} s, vehicles {}",
        s.runs, s.segments, s.simulated_s, s.vehicles
    );
    println!(
        "  radar: {} scans, {} objects ({:.1} per scan)",
        s.radar_scans,
        s.radar_objects,
        s.radar_objects as f64 / s.radar_scans.max(1) as f64
    );
    println!(
        "  LiDAR: {} frames, {} detections ({:.1} per frame), {} below confidence 0.2",
        s.lidar_frames,
        s.lidar_detections,
        s.lidar_detections as f64 / s.lidar_frames.max(1) as f64,
        s.lidar_below_0_2
    );
    println!(
        "  GNSS: CV {} samples, target {} samples",
        s.cv_gnss, s.target_gnss
    );
    println!(
        "  target samples in segments by motion bin: stationary {} ({:.1} %), slow {} ({:.1} %), moving {} ({:.1} %)",
        bins[0],
        100.0 * bins[0] as f64 / total,
        bins[1],
        100.0 * bins[1] as f64 / total,
        bins[2],
        100.0 * bins[2] as f64 / total
    );
}

fn validate(dir: &Path) -> Result<()> {
    let loaded = load(dir)?;
    let mut resolved = 0;
    let mut problems = Vec::new();
    for (tune, method, r) in loaded.resolve_all() {
        match r {
            Ok(_) => resolved += 1,
            Err(e) => problems.push(format!("{tune}.{method}: {e:#}")),
        }
    }
    if !problems.is_empty() {
        bail!("{}", problems.join("\n"));
    }
    println!(
        "{}: {} sensors, {} method tables resolve, runtime.toml has {} process blocks; configuration is valid",
        dir.display(),
        loaded.sensors.sensor.len(),
        resolved,
        loaded.runtime_blocks()
    );
    Ok(())
}

/// Position error statistics against the synthetic truth.
#[derive(Default)]
struct Score {
    sq_sum: f64,
    matched: usize,
    samples: usize,
}

/// For each target, the nearest confirmed track within `gate_m`, after both are at the same
/// time. This is a demo score, not the paper's sticky evaluator.
fn score(score: &mut Score, truth: &[Truth], tracks: &[Track], gate_m: f64) {
    for t in truth {
        score.samples += 1;
        let best = tracks
            .iter()
            .map(|k| (k.estimate.x[0] - t.x_m).hypot(k.estimate.x[1] - t.y_m))
            .fold(f64::INFINITY, f64::min);
        if best <= gate_m {
            score.matched += 1;
            score.sq_sum += best * best;
        }
    }
}

fn demo(dir: &Path, args: &DemoArgs) -> Result<()> {
    let loaded = load(dir)?;
    let scene_cfg = SceneConfig::paper_like(args.targets, args.seed);
    println!(
        "roadfuse demo: synthetic scene, {} targets, {} steps at 10 Hz, seed {}",
        args.targets, args.steps, args.seed
    );
    println!(
        "  radar σ {} m, detection {:.0} %, {} clutter/frame; LiDAR σ {} m, detection {:.0} %",
        scene_cfg.radar.sigma_m,
        scene_cfg.radar.detection_prob * 100.0,
        scene_cfg.radar.clutter_per_frame,
        scene_cfg.lidar.sigma_m,
        scene_cfg.lidar.detection_prob * 100.0
    );
    println!(
        "  the fusion core runs in-process with {} (a load generator: `roadfuse run` is the process pipeline)\n",
        dir.join("methods.toml").display()
    );
    println!(
        "{:<6} {:<5} {:>9} {:>7} {:>8} {:>10} {:>8} {:>11}",
        "method", "tune", "confirmed", "births", "deleted", "RMSE [m]", "matched", "step [µs]"
    );
    let mut last_tracks = Vec::new();
    for method in Method::ALL {
        if !loaded.has_table(method, &args.tune) {
            println!(
                "{:<6} {:<5} (no parameters in this tune)",
                method.name(),
                args.tune
            );
            continue;
        }
        let cfg = loaded.resolve(method, &args.tune)?;
        tracing::debug!(?cfg, "resolved tracker configuration");
        let mut tracker = Tracker::new(cfg)?;
        let mut scene = Scene::new(scene_cfg);
        let (mut radar, mut lidar) = (Vec::new(), Vec::new());
        let mut s = Score::default();
        let mut step_s = 0.0;
        for k in 0..args.steps {
            let truth = scene.truth().to_vec();
            let stamp = scene.observe_and_advance(&mut radar, &mut lidar);
            let batches = [
                SensorBatch {
                    sensor_id: scene_cfg.radar.sensor_id,
                    stamp_ns: stamp,
                    detections: &radar,
                },
                SensorBatch {
                    sensor_id: scene_cfg.lidar.sensor_id,
                    stamp_ns: stamp,
                    detections: &lidar,
                },
            ];
            let start = Instant::now();
            let tracks = tracker.step(stamp, &batches)?;
            step_s += start.elapsed().as_secs_f64();
            if k >= 20 {
                score(&mut s, &truth, tracks, 5.0);
            }
        }
        let st = tracker.stats();
        let rmse = if s.matched > 0 {
            (s.sq_sum / s.matched as f64).sqrt()
        } else {
            f64::NAN
        };
        println!(
            "{:<6} {:<5} {:>9} {:>7} {:>8} {:>10.3} {:>7.1}% {:>11.1}",
            method.name(),
            args.tune,
            tracker.confirmed().len(),
            st.births,
            st.deletions,
            rmse,
            100.0 * s.matched as f64 / s.samples.max(1) as f64,
            1e6 * step_s / args.steps.max(1) as f64,
        );
        if method == Method::Sekf {
            last_tracks = tracker.confirmed().to_vec();
        }
    }
    println!("\nRMSE and matched: each target against its nearest confirmed track within 5 m,");
    println!(
        "steps 20 and later (a demo score; the paper's evaluator comes with `roadfuse eval`)."
    );
    if !last_tracks.is_empty() {
        println!("\nSEKF confirmed tracks after the last step (first 10):");
        println!(
            "{:>5} {:>10} {:>10} {:>7} {:>8} {:>7} {:>7} {:>5} {:>6}",
            "id", "x [m]", "y [m]", "v [m/s]", "ψ [rad]", "σx [m]", "σy [m]", "hits", "misses"
        );
        for t in last_tracks.iter().take(10) {
            let (x, p) = (&t.estimate.x, &t.estimate.p);
            println!(
                "{:>5} {:>10.2} {:>10.2} {:>7.2} {:>8.3} {:>7.2} {:>7.2} {:>5} {:>6}",
                t.id,
                x[0],
                x[1],
                x[2],
                x[3],
                p[(0, 0)].sqrt(),
                p[(1, 1)].sqrt(),
                t.hits,
                t.misses
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap's own consistency checks (unique argument names, valid defaults) on every
    /// subcommand; a release build skips them at run time.
    #[test]
    fn the_command_line_is_consistent() {
        super::Cli::command().debug_assert();
    }
}
