//! The `radar-driver` process: replays one run's recording of one roadside radar (WGS84, radar
//! clock) as `DetectionFrame`s on `roadfuse/<site>/sensors/<sensor>/detections`: WGS84 →
//! radar-centric ENU, calibration θ applied (position, heading and clock offset), one frame per
//! scan, built in place in the loaned shared-memory slot.
//!
//! Which radar: the dataset radar named like `--sensor` (or `--recording NAME`), so that a
//! `[[sensor]] name = "radar2"` block drives the dataset's `radar2`; its θ is the one of the same
//! name in `--calibration`. A dataset that declares no radar has one, `radar`, which any sensor
//! name replays (as before several radars).

use std::path::PathBuf;

use crate::process::{PaceArgs, ProcessArgs, RecordingArgs};
use anyhow::{Context, Result};
use roadfuse_data::manifest::Manifest;
use roadfuse_data::recording::radar_frames_of;
use roadfuse_data::transform::{CalibrationSet, RadarCalibration};

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The dataset run to publish.
    #[command(flatten)]
    pub recording: RecordingArgs,
    /// Sensor name in sensors.toml.
    #[arg(long, default_value = "radar")]
    pub sensor: String,
    /// The dataset radar to replay (its `[[radar]]` name); default: the radar named like
    /// `--sensor`.
    #[arg(long = "recording", value_name = "NAME")]
    pub radar: Option<String>,
    /// Radar calibration θ (calibration.toml, the θ of the radar replayed); default: identity.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Pacing options.
    #[command(flatten)]
    pub pace: PaceArgs,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// The dataset radar `args` replays: `--recording`, else the radar named like the sensor, else
/// (a dataset without declarations only) its one radar.
pub fn radar_name(args: &Args, manifest: &Manifest) -> String {
    if let Some(name) = &args.radar {
        return name.clone();
    }
    if manifest.radars.is_empty() && manifest.radar_decl(&args.sensor).is_none() {
        return manifest.primary_radar().name;
    }
    args.sensor.clone()
}

/// θ of radar `name` in the calibration file at `path`.
pub fn read_theta(path: &std::path::Path, name: &str) -> Result<RadarCalibration> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let origin = path.display().to_string();
    let set = CalibrationSet::from_toml(&text, &origin).map_err(anyhow::Error::msg)?;
    set.theta_of(name).with_context(|| {
        format!(
            "{origin}: no θ for radar {name:?} (the file has: {})",
            set.names().collect::<Vec<_>>().join(", ")
        )
    })
}

/// Runs the process with `args` until its stream ends or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    let started = args.process.start("radar-driver")?;
    let sensor = &started.sensor(&args.sensor)?;
    let dataset = &args.recording.dataset;
    let manifest = Manifest::load(dataset)?;
    let radar = radar_name(args, &manifest);
    let theta = match &args.calibration {
        Some(p) => read_theta(p, &radar)?,
        None => {
            tracing::warn!("no --calibration: radar positions and clock are used uncorrected");
            RadarCalibration::default()
        }
    };
    tracing::info!(dataset = %dataset.display(), run = %args.recording.run, sensor = %sensor.name, id = sensor.id, %radar, ?theta, realtime = ?args.pace.realtime, "radar-driver configuration");
    let (frames, stats) = radar_frames_of(dataset, &args.recording.run, &radar, theta, sensor.id)?;
    tracing::info!(frames = frames.len(), ?stats, "converted");
    let opts = args.pace.publish_options();
    started.serve_frames(sensor, &mut frames.as_slice(), &opts)?;
    Ok(())
}
