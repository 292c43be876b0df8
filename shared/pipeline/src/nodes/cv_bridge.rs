//! The `cv-bridge` process: replays one run's CV LiDAR detections as `DetectionFrame`s on
//! `roadfuse/<site>/sensors/<sensor>/detections`: detections below the confidence threshold are
//! dropped (paper: 0.2), the CV GNSS/INS pose is interpolated at the LiDAR time and the
//! detections are transformed from the body frame to the radar-centric ENU frame; one frame per
//! LiDAR frame. Experiment options: a reduced LiDAR rate and occlusion injection.

use crate::process::{PaceArgs, ProcessArgs, RecordingArgs};
use anyhow::{Context, Result, bail};
use roadfuse_data::recording::{CvOptions, Occlusion, cv_frames};

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The dataset run to publish.
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// Sensor name in sensors.toml.
    #[arg(long, default_value = "lidar")]
    pub sensor: String,
    /// Confidence threshold.
    #[arg(long, default_value_t = 0.2)]
    pub min_confidence: f64,
    /// Publish LiDAR at this rate, Hz (refresh-rate ablation).
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Remove detections within `--occlusion-radius-m` of the target reference during
    /// START_NS..END_NS (repeatable), e.g. `--occlusion 12000000000..15000000000`.
    #[arg(long)]
    pub occlusion: Vec<String>,
    /// Radius of the injected occlusions, m.
    #[arg(long, default_value_t = 2.5)]
    pub occlusion_radius_m: f64,
    /// Pacing options.
    #[command(flatten)]
    pub pace: PaceArgs,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

fn parse_window(s: &str, radius_m: f64) -> Result<Occlusion> {
    let Some((a, b)) = s.split_once("..") else {
        bail!("--occlusion {s:?}: expected START_NS..END_NS");
    };
    let start_ns: i64 = a
        .trim()
        .parse()
        .with_context(|| format!("--occlusion {s:?}: start"))?;
    let end_ns: i64 = b
        .trim()
        .parse()
        .with_context(|| format!("--occlusion {s:?}: end"))?;
    if end_ns <= start_ns {
        bail!("--occlusion {s:?}: end must be after start");
    }
    Ok(Occlusion {
        start_ns,
        end_ns,
        radius_m,
    })
}

/// Runs the process with `args` until its stream ends or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    let started = args.process.start("cv-bridge")?;
    let sensor = &started.sensor(&args.sensor)?;
    if let Some(hz) = args.rate_hz
        && !(hz.is_finite() && hz > 0.0 && hz <= 10.0)
    {
        bail!("--rate-hz {hz}: must be in (0, 10]");
    }
    let opts = CvOptions {
        min_confidence: args.min_confidence,
        rate_hz: args.rate_hz,
        occlusions: args
            .occlusion
            .iter()
            .map(|s| parse_window(s, args.occlusion_radius_m))
            .collect::<Result<_>>()?,
        ..CvOptions::default()
    };
    tracing::info!(dataset = %args.recording.dataset.display(), run = %args.recording.run, sensor = %sensor.name, id = sensor.id, ?opts, realtime = ?args.pace.realtime, "cv-bridge configuration");
    let (frames, stats) = cv_frames(
        &args.recording.dataset,
        &args.recording.run,
        &opts,
        sensor.id,
    )?;
    tracing::info!(frames = frames.len(), ?stats, "converted");
    let publish_opts = args.pace.publish_options();
    started.serve_frames(sensor, &mut frames.as_slice(), &publish_opts)?;
    Ok(())
}
