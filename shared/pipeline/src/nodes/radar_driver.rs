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
use roadfuse_data::recording::radar_frames_with;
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

/// The dataset radar a driver of `sensor` replays: `recording` (`--recording`) when given, else
/// the radar named like the sensor, else (a dataset without declarations only) its one radar.
/// The name is not checked here: reading its frames fails naming the dataset's radars.
pub fn radar_name(sensor: &str, recording: Option<&str>, manifest: &Manifest) -> String {
    if let Some(name) = recording {
        return name.to_owned();
    }
    if manifest.radars.is_empty() && manifest.radar_decl(sensor).is_none() {
        return manifest.primary_radar().name;
    }
    sensor.to_owned()
}

/// The dataset radar the `radar-driver` of `sensor` replays when started as `sensors.toml`
/// declares it: the `--recording NAME` of its `[sensor.driver] args`, else [`radar_name`]'s
/// choice.
pub fn radar_of(sensor: &roadfuse_fusion::config::SensorSpec, manifest: &Manifest) -> String {
    let driver = sensor.driver();
    let recording = driver.as_ref().and_then(|d| d.arg_value("--recording"));
    radar_name(&sensor.name, recording, manifest)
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
    let radar = radar_name(&args.sensor, args.radar.as_deref(), &manifest);
    let theta = match &args.calibration {
        Some(p) => read_theta(p, &radar)?,
        None => {
            tracing::warn!("no --calibration: radar positions and clock are used uncorrected");
            RadarCalibration::default()
        }
    };
    tracing::info!(dataset = %dataset.display(), run = %args.recording.run, sensor = %sensor.name, id = sensor.id, %radar, ?theta, realtime = ?args.pace.realtime, "radar-driver configuration");
    let (frames, stats) = radar_frames_with(
        dataset,
        &args.recording.run,
        &radar,
        theta,
        sensor.id,
        sensor.to_centre,
    )?;
    tracing::info!(frames = frames.len(), ?stats, "converted");
    let opts = args.pace.publish_options();
    started.serve_frames(sensor, &mut frames.as_slice(), &opts)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE_RADAR: &str = r#"
format = "roadfuse-dataset/1"
[site]
name = "s"
origin_lat_deg = 60.0
origin_lon_deg = 24.0
origin_alt_m = 0.0
boresight_deg = 270.0
[time]
base = "b"
radar_clock = "r"
[[run]]
name = "run01"
split = "evaluation"
[[run.segment]]
kind = "depart"
start_ns = 0
end_ns = 10
"#;

    fn two_radars() -> Manifest {
        let text = ONE_RADAR.replacen(
            "[[run]]",
            "[[radar]]\nname = \"radar\"\nreports = \"centre\"\n\
             [[radar]]\nname = \"radar2\"\nreports = \"centre\"\n[[run]]",
            1,
        );
        Manifest::from_toml(&text, "d.toml").expect("valid")
    }

    #[test]
    fn the_radar_replayed_is_named_like_the_sensor_or_the_override() {
        let m = two_radars();
        assert_eq!(radar_name("radar2", None, &m), "radar2");
        assert_eq!(radar_name("radar", None, &m), "radar");
        assert_eq!(radar_name("radar", Some("radar2"), &m), "radar2");
        // A declared dataset does not guess: an unknown sensor name is looked up as it is.
        assert_eq!(radar_name("umrr", None, &m), "umrr");
        // A dataset without declarations has one radar, which any sensor name replays.
        let old = Manifest::from_toml(ONE_RADAR, "d.toml").expect("valid");
        assert_eq!(radar_name("umrr", None, &old), "radar");
        assert_eq!(radar_name("radar", None, &old), "radar");
    }

    #[test]
    fn theta_is_the_one_of_the_radar_replayed() {
        let dir =
            std::env::temp_dir().join(format!("roadfuse-radar-driver-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let theta = |dx_m| RadarCalibration {
            dx_m,
            ..RadarCalibration::default()
        };
        let mut set = CalibrationSet::new();
        set.insert("radar", theta(1.0));
        set.insert("radar2", theta(2.0));
        let both = dir.join("both.toml");
        std::fs::write(&both, set.to_toml("test")).expect("write");
        assert_eq!(read_theta(&both, "radar2").expect("radar2"), theta(2.0));
        assert_eq!(read_theta(&both, "radar").expect("radar"), theta(1.0));
        let err = read_theta(&both, "radar3")
            .expect_err("no radar3")
            .to_string();
        assert!(
            err.contains("radar3") && err.contains("radar, radar2"),
            "{err}"
        );
        // An old one-radar file is the θ of `radar`.
        let old = dir.join("old.toml");
        std::fs::write(
            &old,
            "[radar]\ndx_m = 3.0\ndy_m = 0.0\nyaw_rad = 0.0\ndt_ns = 0\n",
        )
        .expect("write");
        assert_eq!(read_theta(&old, "radar").expect("radar"), theta(3.0));
        assert!(read_theta(&old, "radar2").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
