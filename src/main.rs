//! `roadfuse`: the command-line tool that validates configuration and runs the fusion core.
//!
//! Until the process pipeline exists, the default job (`roadfuse` with no arguments, i.e.
//! `cargo run --release`) runs the fusion core in-process on the seeded synthetic scene, with
//! every method of the shipped configuration, and prints what it found.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use roadfuse_fusion::config::{self, Method, MethodsFile, SensorsFile, TrackerFile};
use roadfuse_fusion::synthetic::{Scene, SceneConfig, Truth};
use roadfuse_fusion::{SensorBatch, Track, Tracker, TrackerConfig};

#[derive(Parser, Debug)]
#[command(
    name = "roadfuse",
    version,
    about = "Roadside radar + connected-vehicle LiDAR tracking"
)]
struct Cli {
    /// Folder holding sensors.toml, tracker.toml and methods.toml.
    #[arg(long, global = true, default_value = "config")]
    config_dir: PathBuf,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run every method on the seeded synthetic scene (the default job).
    Demo(DemoArgs),
    /// Check the configuration files and list every problem at once.
    Validate,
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

/// The three configuration documents as loaded from a folder.
struct Loaded {
    sensors: SensorsFile,
    tracker: TrackerFile,
    methods: MethodsFile,
    methods_origin: String,
}

fn read(dir: &Path, name: &str) -> Result<(String, String)> {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("reading configuration file {}", path.display()))?;
    Ok((text, path.display().to_string()))
}

/// Loads and validates all three files, reporting the problems of every file together.
fn load(dir: &Path) -> Result<Loaded> {
    let (s_text, s_origin) = read(dir, "sensors.toml")?;
    let (t_text, t_origin) = read(dir, "tracker.toml")?;
    let (m_text, m_origin) = read(dir, "methods.toml")?;
    let sensors = SensorsFile::from_toml(&s_text, &s_origin);
    let tracker = TrackerFile::from_toml(&t_text, &t_origin);
    let methods = MethodsFile::from_toml(&m_text, &m_origin);
    match (sensors, tracker, methods) {
        (Ok(sensors), Ok(tracker), Ok(methods)) => Ok(Loaded {
            sensors,
            tracker,
            methods,
            methods_origin: m_origin,
        }),
        (s, t, m) => {
            let mut all = Vec::new();
            for e in [s.err(), t.err(), m.err()].into_iter().flatten() {
                all.extend(e.0);
            }
            Err(config::ConfigErrors(all).into())
        }
    }
}

impl Loaded {
    fn resolve(&self, method: Method, tune: &str) -> Result<TrackerConfig> {
        Ok(config::resolve(
            &self.sensors,
            &self.tracker,
            &self.methods,
            &self.methods_origin,
            method,
            tune,
        )?)
    }
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match cli.command {
        None => demo(&cli.config_dir, &DemoArgs::default()),
        Some(Command::Demo(args)) => demo(&cli.config_dir, &args),
        Some(Command::Validate) => validate(&cli.config_dir),
    }
}

fn validate(dir: &Path) -> Result<()> {
    let loaded = load(dir)?;
    let mut resolved = 0;
    let mut problems = Vec::new();
    for tune in loaded.methods.tune.keys() {
        for method in Method::ALL {
            if !loaded.methods.tune[tune].contains_key(method.name()) {
                continue;
            }
            match loaded.resolve(method, tune) {
                Ok(_) => resolved += 1,
                Err(e) => problems.push(format!("{tune}.{method}: {e:#}")),
            }
        }
    }
    if !problems.is_empty() {
        bail!("{}", problems.join("\n"));
    }
    println!(
        "{}: {} sensors, {} method tables resolve; configuration is valid",
        dir.display(),
        loaded.sensors.sensor.len(),
        resolved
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
        "  the fusion core runs in-process with {}; the process pipeline is not built yet\n",
        dir.join("methods.toml").display()
    );
    println!(
        "{:<6} {:<5} {:>9} {:>7} {:>8} {:>10} {:>8} {:>11}",
        "method", "tune", "confirmed", "births", "deleted", "RMSE [m]", "matched", "step [µs]"
    );
    let mut last_tracks = Vec::new();
    for method in Method::ALL {
        if !loaded
            .methods
            .tune
            .get(&args.tune)
            .is_some_and(|t| t.contains_key(method.name()))
        {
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
