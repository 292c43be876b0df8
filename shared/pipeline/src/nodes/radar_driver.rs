//! The `radar-driver` process: replays one run's roadside-radar objects (WGS84, radar clock) as
//! `DetectionFrame`s on `roadfuse/<site>/sensors/<sensor>/detections`: WGS84 → radar-centric
//! ENU, calibration θ applied (position, heading and clock offset), one frame per scan, built in
//! place in the loaned shared-memory slot.

use std::path::PathBuf;

use crate::process::{PaceArgs, ProcessArgs, RecordingArgs};
use anyhow::{Context, Result};
use roadfuse_data::recording::radar_frames;
use roadfuse_data::transform::{CalibrationFile, RadarCalibration};

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The dataset run to publish.
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// Sensor name in sensors.toml.
    #[arg(long, default_value = "radar")]
    pub sensor: String,
    /// Radar calibration θ (calibration.toml format); default: identity.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Pacing options.
    #[command(flatten)]
    pub pace: PaceArgs,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// Runs the process with `args` until its stream ends or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    let started = args.process.start("radar-driver")?;
    let sensor = &started.sensor(&args.sensor)?;
    let theta = match &args.calibration {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            CalibrationFile::from_toml(&text, &p.display().to_string())
                .map_err(anyhow::Error::msg)?
                .radar
        }
        None => {
            tracing::warn!("no --calibration: radar positions and clock are used uncorrected");
            RadarCalibration::default()
        }
    };
    tracing::info!(dataset = %args.recording.dataset.display(), run = %args.recording.run, sensor = %sensor.name, id = sensor.id, ?theta, realtime = ?args.pace.realtime, "radar-driver configuration");
    let (frames, stats) = radar_frames(
        &args.recording.dataset,
        &args.recording.run,
        theta,
        sensor.id,
    )?;
    tracing::info!(frames = frames.len(), ?stats, "converted");
    let opts = args.pace.publish_options();
    started.serve_frames(sensor, &mut frames.as_slice(), &opts)?;
    Ok(())
}
