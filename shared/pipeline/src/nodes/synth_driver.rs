//! The `synth-driver` process: a synthetic sensor for the benchmarks. It publishes frames of a
//! controllable number of moving targets ([`crate::synth`]) on the sensor's detections service,
//! exactly as a real driver does (in-place frames, back-pressure, end-of-stream), paced in real
//! time or as fast as the tracker takes them ("flood"), and writes its counters on exit.

use std::path::PathBuf;

use crate::process::{IpcArgs, PaceArgs, RtArgs, find_sensor, serve_frames};
use crate::synth::{SynthOptions, SynthSource};
use anyhow::{Context, Result, bail};
use roadfuse_fusion::config::SensorKind;

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Sensor name in sensors.toml (its id and kind are used; radar-kind sensors report motion).
    #[arg(long)]
    pub sensor: String,
    /// Folder with sensors.toml and runtime.toml.
    #[arg(long, default_value = "config", env = "ROADFUSE_CONFIG_DIR")]
    pub config_dir: PathBuf,
    /// Moving targets in every frame (1..=128).
    #[arg(long, default_value_t = 32)]
    pub targets: usize,
    /// Frame rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// Sample time to cover, s (frames = duration × rate).
    #[arg(long, default_value_t = 10.0)]
    pub duration_s: f64,
    /// Position noise σ, m (default: the sensor's sigma_m in sensors.toml).
    #[arg(long)]
    pub sigma_m: Option<f64>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write `frames`, `detections` and `interrupted` here on exit (`key = value` lines).
    #[arg(long)]
    pub counters: Option<PathBuf>,
    /// Pacing options (`--realtime 1` paces frames by their stamps; default: flood).
    #[command(flatten)]
    pub pace: PaceArgs,
    /// iceoryx2 options.
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Real-time options.
    #[command(flatten)]
    pub rt: RtArgs,
}

/// Runs the process with `args` until its frames are published or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    args.rt.apply(&args.config_dir, "synth-driver")?;
    let sensor = find_sensor(&args.config_dir, &args.sensor)?;
    if !(args.duration_s.is_finite() && args.duration_s > 0.0) {
        bail!("--duration-s {}: must be > 0", args.duration_s);
    }
    let opts = SynthOptions {
        targets: args.targets,
        rate_hz: args.rate_hz,
        frames: (args.duration_s * args.rate_hz).round().max(1.0) as usize,
        sigma_m: args.sigma_m.unwrap_or(sensor.sigma_m),
        reports_motion: sensor.kind == SensorKind::Radar,
        seed: args.seed,
    };
    let problems = opts.problems();
    if !problems.is_empty() {
        bail!("synth-driver {}: {}", sensor.name, problems.join("; "));
    }
    tracing::info!(sensor = %sensor.name, id = sensor.id, ?opts, realtime = ?args.pace.realtime, "synth-driver configuration");
    let mut src = SynthSource::new(opts);
    let stats = serve_frames(
        &args.ipc,
        &args.config_dir,
        "synth-driver",
        &sensor,
        &mut src,
        &args.pace.publish_options(),
    )?;
    if let Some(path) = &args.counters {
        std::fs::write(
            path,
            format!(
                "frames = {}\ndetections = {}\ninterrupted = {}\n",
                stats.frames, stats.detections, stats.interrupted
            ),
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
