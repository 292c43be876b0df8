//! A dataset run as sensor frames: what `radar-driver` and `cv-bridge` publish and what the
//! experiments and the calibration read (paper, "Data Preprocessing"). This module owns finding
//! a run ([`find_run`]), reading its CSV files strictly, and turning them into
//! [`SensorFrame`]s with the conversions of [`crate::convert`]: any declared radar's with its
//! calibration θ ([`radar_frames_of`]; [`radar_frames`] for the primary radar), the CV LiDAR's with the confidence filter, optional decimation (the
//! refresh-rate ablation) and optional occlusion injection (the occlusion experiment)
//! ([`cv_frames`], [`CvOptions`], [`Occlusion`], [`occlude`]). Each frame carries its arrival
//! time ([`SensorFrame::arrival_ns`]) from the run's optional arrivals file of that sensor
//! ([`crate::arrivals`]); without one a frame arrives at its stamp.
//!
//! Errors are [`RecordingError`]s naming the dataset file, the run or the CSV line concerned.

use std::path::Path;

use crate::arrivals::{ArrivalCheck, ArrivalError, arrivals_path, frame_times, read_arrivals};
use crate::convert::{
    ConversionStats, CvConverter, DEFAULT_MIN_CONFIDENCE, RadarConverter, SensorFrame, decimate,
    reference_at, reference_track,
};
use crate::csvio::{CsvError, Mode, read_records};
use crate::manifest::{Manifest, ManifestError, Run};
use crate::records::{CvPose, LidarDetection, RadarObject, TargetFix};
use crate::transform::{RadarCalibration, TransformError};

/// Why a run could not be turned into sensor frames.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The dataset has no run of that name.
    #[error("no run {0:?} in the dataset")]
    NoRun(String),
    /// The dataset's manifest could not be read (names the file).
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// A run's CSV file could not be read (names the file and line).
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// The run's CV GNSS/INS poses cannot be interpolated (empty, unsorted or non-finite).
    #[error("run {run}: CV GNSS: {source}")]
    CvPoses {
        /// Run name.
        run: String,
        /// What is wrong with the poses.
        source: TransformError,
    },
    /// A sensor's arrivals file is unreadable or invalid (names the file, and every problem with
    /// its line and field).
    #[error(transparent)]
    Arrivals(#[from] ArrivalError),
}

/// Finds a run by name.
pub fn find_run<'a>(manifest: &'a Manifest, name: &str) -> Result<&'a Run, RecordingError> {
    manifest
        .runs
        .iter()
        .find(|r| r.name == name)
        .ok_or_else(|| RecordingError::NoRun(name.to_owned()))
}

/// The radar driver's frames of one run for the primary radar (the one named `radar`, else the
/// first declared; see [`Manifest::primary_radar`]): WGS84 → ENU, θ applied, one frame per scan,
/// with its arrival time (see [`radar_frames_of`]). A run without a recording of it gives no
/// frames.
pub fn radar_frames(
    dataset: &Path,
    run_name: &str,
    theta: RadarCalibration,
    sensor_id: u16,
) -> Result<(Vec<SensorFrame>, ConversionStats), RecordingError> {
    let manifest = Manifest::load(dataset)?;
    let radar = manifest.primary_radar();
    frames_of(
        dataset,
        &manifest,
        run_name,
        &radar.name,
        theta,
        sensor_id,
        false,
    )
}

/// The radar driver's frames of one run for the radar called `radar_name` in the dataset's
/// manifest: WGS84 → ENU, θ applied, one frame per scan. A run without a recording of that
/// radar gives no frames; a radar the dataset does not have is an error naming the ones it has.
///
/// Arrivals come from `<run>/<radar name>_arrivals.csv` when the run has it (keyed by the
/// scan's `t_radar_ns`); a scan whose stamp after θ falls after its recorded arrival (an
/// estimated clock offset can put it there) is delivered at its stamp, which keeps the
/// arrivals in order. Without the file every scan arrives at its stamp.
pub fn radar_frames_of(
    dataset: &Path,
    run_name: &str,
    radar_name: &str,
    theta: RadarCalibration,
    sensor_id: u16,
) -> Result<(Vec<SensorFrame>, ConversionStats), RecordingError> {
    radar_frames_with(dataset, run_name, radar_name, theta, sensor_id, false)
}

/// [`radar_frames_of`]; with `to_centre`, every detection is moved from the point the dataset
/// declares the radar reports (`reports`, `face_offset_m`) to the box centre
/// ([`RadarConverter::to_centre`]; a sensor's `to_centre` in sensors.toml).
pub fn radar_frames_with(
    dataset: &Path,
    run_name: &str,
    radar_name: &str,
    theta: RadarCalibration,
    sensor_id: u16,
    to_centre: bool,
) -> Result<(Vec<SensorFrame>, ConversionStats), RecordingError> {
    let manifest = Manifest::load(dataset)?;
    frames_of(
        dataset, &manifest, run_name, radar_name, theta, sensor_id, to_centre,
    )
}

fn frames_of(
    dataset: &Path,
    manifest: &Manifest,
    run_name: &str,
    radar_name: &str,
    theta: RadarCalibration,
    sensor_id: u16,
    to_centre: bool,
) -> Result<(Vec<SensorFrame>, ConversionStats), RecordingError> {
    let run = find_run(manifest, run_name)?;
    let decl = manifest.require_radar(radar_name)?;
    let mut stats = ConversionStats::default();
    let frames = match manifest.radar_path(run, radar_name) {
        Some(path) => {
            let (objects, _) = read_records::<RadarObject>(&dataset.join(&path), Mode::Strict)?;
            let mut converter = RadarConverter::new(&manifest.site, theta, sensor_id);
            if to_centre {
                converter = converter.to_centre(decl.reference(), decl.position_m());
            }
            let mut frames = converter.frames(&objects, &mut stats);
            let keys = frame_times(objects.iter().map(|o| o.t_radar_ns));
            let check = ArrivalCheck {
                frames: &keys,
                sensor_file: &path,
                same_clock: false,
            };
            let file = dataset.join(arrivals_path(&run.name, radar_name));
            if let Some(arrivals) = read_arrivals(&file, &check)? {
                set_arrivals(&mut frames, &arrivals);
            }
            frames
        }
        None => Vec::new(),
    };
    Ok((frames, stats))
}

/// Occlusion injection for the paper's occlusion experiment: LiDAR detections within
/// `radius_m` of the target reference are removed during `[start_ns, end_ns]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occlusion {
    /// Window start, ns (common time base).
    pub start_ns: i64,
    /// Window end, ns.
    pub end_ns: i64,
    /// Radius around the target reference, m (paper: 2.5 m).
    pub radius_m: f64,
}

/// Options of the CV bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct CvOptions {
    /// Detections below this confidence are dropped (paper: 0.2).
    pub min_confidence: f64,
    /// Publish LiDAR at this rate instead of every frame (the refresh-rate ablation).
    pub rate_hz: Option<f64>,
    /// Occlusion windows to inject.
    pub occlusions: Vec<Occlusion>,
    /// CV poses further apart than this are not interpolated across, ns.
    pub max_pose_gap_ns: i64,
}

impl Default for CvOptions {
    fn default() -> Self {
        Self {
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            rate_hz: None,
            occlusions: Vec::new(),
            max_pose_gap_ns: 100_000_000,
        }
    }
}

/// Removes the detections within each window's radius of the target reference (`(t_ns, east_m,
/// north_m)`, see [`reference_track`]) from the frames stamped inside the window.
pub fn occlude(
    frames: &mut [SensorFrame],
    occlusions: &[Occlusion],
    reference: &[(i64, f64, f64)],
) {
    for f in frames {
        let Some(o) = occlusions
            .iter()
            .find(|o| (o.start_ns..=o.end_ns).contains(&f.stamp_ns))
        else {
            continue;
        };
        let Some((re, rn)) = reference_at(reference, f.stamp_ns, 100_000_000) else {
            continue;
        };
        f.detections
            .retain(|d| (d.x_m - re).hypot(d.y_m - rn) > o.radius_m);
    }
}

/// The CV bridge's frames of one run: confidence filter, pose interpolation, body → ENU, one
/// frame per LiDAR frame with its arrival time (from `<run>/lidar_arrivals.csv` when the run has
/// it, else its stamp), optionally decimated and with occlusions injected.
pub fn cv_frames(
    dataset: &Path,
    run_name: &str,
    opts: &CvOptions,
    sensor_id: u16,
) -> Result<(Vec<SensorFrame>, ConversionStats), RecordingError> {
    let manifest = Manifest::load(dataset)?;
    let run = find_run(&manifest, run_name)?;
    let read = |path: String| dataset.join(path);
    let (lidar, _) = read_records::<LidarDetection>(&read(run.lidar_path()), Mode::Strict)?;
    let (cv_gnss, _) = read_records::<CvPose>(&read(run.cv_gnss_path()), Mode::Strict)?;
    let mut stats = ConversionStats::default();
    if cv_gnss.is_empty() {
        return Ok((Vec::new(), stats));
    }
    let cv = CvConverter::new(
        &manifest.site,
        &cv_gnss,
        opts.min_confidence,
        opts.max_pose_gap_ns,
        sensor_id,
    )
    .map_err(|source| RecordingError::CvPoses {
        run: run_name.to_owned(),
        source,
    })?;
    let mut frames = cv.frames(&lidar, &mut stats);
    let keys = frame_times(lidar.iter().map(|d| d.t_ns));
    let lidar_file = run.lidar_path();
    let check = ArrivalCheck {
        frames: &keys,
        sensor_file: &lidar_file,
        same_clock: true,
    };
    if let Some(arrivals) = read_arrivals(&read(arrivals_path(&run.name, "lidar")), &check)? {
        set_arrivals(&mut frames, &arrivals);
    }
    if let Some(hz) = opts.rate_hz {
        frames = decimate(frames, hz, 100_000_000);
    }
    if !opts.occlusions.is_empty() {
        // The target reference is read only for this experiment option.
        let (target, _) = read_records::<TargetFix>(&read(run.target_gnss_path()), Mode::Strict)?;
        occlude(
            &mut frames,
            &opts.occlusions,
            &reference_track(&manifest.site, &target),
        );
    }
    Ok((frames, stats))
}

/// Sets each frame's arrival from `arrivals` (one per frame, same order: the converters make
/// one frame per distinct time of the file), never before its stamp.
fn set_arrivals(frames: &mut [SensorFrame], arrivals: &[i64]) {
    for (f, a) in frames.iter_mut().zip(arrivals) {
        f.arrival_ns = (*a).max(f.stamp_ns);
    }
}
