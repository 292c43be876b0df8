//! `roadfuse export`: a recording turned into one run of a dataset in the documented format
//! (`docs/dataset-format.md`), so that the dataset tools (`roadfuse dataset check`, `eval`,
//! `replay`, `calibrate`) read what a unit recorded. This module owns the mapping from recorded
//! frames back to the sensors' native files; the format itself is `roadfuse-data`'s.
//!
//! # What is written
//!
//! Into a new (or empty) folder `out`, one run named `run` (default: the recording's file
//! stem), split `evaluation`:
//!
//! - `dataset.toml`: the site from the recording's metadata (`site.*`, or the `origin` option,
//!   which takes precedence; boresight 0 when unknown), one `[[radar]]` per radar, reporting
//!   `centre` (the recorded positions are what the radar driver published and are taken at
//!   face value), the run with its segments: the recorded run's (`run.segments`), else one
//!   `approach` segment spanning the reference, else the detections. Written last, so an
//!   export that fails leaves no manifest.
//! - `calibration.toml`: the identity θ for every radar: the recorded detections were already
//!   calibrated and on the common time base (none when there is no radar).
//! - `<run>/<radar>.csv` for every recorded sensor except the LiDAR: each detection in WGS84
//!   (the latitude and longitude whose ENU position at the origin's height is the recorded
//!   one, to well under a micrometre), speed and compass heading, object id, `t_radar_ns` = the
//!   frame's stamp (identity clock).
//! - `<run>/lidar.csv` for the LiDAR sensor (`lidar`, or the `lidar` option): each detection
//!   in the CV body frame of a **stationary CV at the site origin facing east** (compass 90°,
//!   so the body x axis is east and y north), i.e. the recorded ENU position less the pose's;
//!   `yaw_rad` from the recorded heading where there is one (else 0); box length and width 0
//!   (not recorded); the recorded confidence.
//! - `<run>/cv_gnss.csv`: that pose at 50 Hz (on the 20 ms grid) wherever the recording has
//!   frames or reference samples (gaps of more than 1 s are not filled), so the cv-bridge's
//!   conversion gives back the recorded site-frame positions.
//! - `<run>/target_gnss.csv`: the `/reference` points in WGS84 with their ENU velocity (0 when
//!   not recorded). **Without a reference** the file has only its header (which the format
//!   accepts: a file with no rows): the run replays, but there is nothing to score against; the
//!   summary says so.
//! - `<run>/<sensor>_arrivals.csv` for every exported sensor: the recorded arrival times
//!   (CLOCK_MONOTONIC of the recorder) moved onto the common time base by one offset for the
//!   whole recording, chosen so that the first exported frame (in recording order) arrives at
//!   its stamp plus its recorded delay (its arrival less its `publish_mono_ns`, at least 0):
//!   the recorder saw every other frame arrive that much later relative to it. An arrival that
//!   would fall before its frame's stamp (a replay run faster than real time, for one) is the
//!   stamp, and a sensor's arrivals never go backwards in frame order (the format's FIFO rule).
//!
//! # What cannot be carried over
//!
//! The format keys a sensor's frames by their time and has no row for an empty frame, so:
//! heartbeats and frames without detections are not exported; frames of one sensor with the
//! same stamp become one frame (arriving with the later); a radar detection's covariance and
//! confidence and a LiDAR detection's object id and covariance have no column; a radar
//! detection without speed and heading is written with speed 0 and heading 0 (north). The
//! summary's notes count each of these. LiDAR detections below the cv-bridge's confidence
//! threshold (0.2) are written as recorded; the bridge drops them on reading, as it would have
//! live.
//!
//! Every error names the file concerned; a recording that cannot be read gives the
//! [`crate::Reader`]'s error, before anything is written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use roadfuse_data::arrivals::{ArrivalError, FrameArrival, arrivals_path, write_arrivals};
use roadfuse_data::convert::DEFAULT_MIN_CONFIDENCE;
use roadfuse_data::csvio::{CsvError, write_records};
use roadfuse_data::geodesy::{EnuFrame, Geodetic, compass_deg_to_enu_rad, enu_rad_to_compass_deg};
use roadfuse_data::manifest::{
    FORMAT, MANIFEST_FILE, Manifest, RadarDecl, Reports, Run, Segment, SegmentKind, Site, Split,
    TimeBase, is_usable_name,
};
use roadfuse_data::records::{CvPose, LidarDetection, RadarObject, TargetFix};
use roadfuse_data::transform::{CalibrationSet, Pose2, RadarCalibration, enu_to_body};
use roadfuse_wire::{Detection, FLAG_HEARTBEAT};

use crate::error::RecordError;
use crate::info::{RecordingInfo, ReferencePoint};
use crate::reader::{Recorded, read_recording, recording_info};

/// The LiDAR sensor's name when the options name none.
pub const DEFAULT_LIDAR: &str = "lidar";

/// Period of the exported CV poses, ns (50 Hz).
pub const CV_POSE_PERIOD_NS: i64 = 20_000_000;

/// Frames or reference samples further apart than this are not bridged by CV poses, ns.
pub const CV_POSE_MAX_BRIDGE_NS: i64 = 1_000_000_000;

/// Compass heading of the exported CV pose: east, so that the body frame is the ENU frame.
pub const CV_HEADING_DEG: f64 = 90.0;

/// File name of the calibration θ in a dataset folder.
pub const CALIBRATION_FILE: &str = "calibration.toml";

/// What to export.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportOptions {
    /// The recording's first file (`F.mcap`; its rotation files are read too).
    pub recording: PathBuf,
    /// The dataset folder to write: must not exist, or be empty.
    pub out: PathBuf,
    /// The run's name (default: the recording's file stem).
    pub run: Option<String>,
    /// The sensor that is the CV LiDAR (default [`DEFAULT_LIDAR`], which need not be in the
    /// recording; a sensor named here must be).
    pub lidar: Option<String>,
    /// The site origin (WGS84 latitude and longitude, degrees; ellipsoidal height, m), taking
    /// precedence over the recording's: required when the recording has none.
    pub origin: Option<Geodetic>,
}

/// Why a recording could not be exported. Every variant names the file concerned.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// The recording could not be read (the reader's error, naming the file; boxed, it is
    /// large).
    #[error(transparent)]
    Recording(Box<RecordError>),
    /// The recording has no site origin and none was given.
    #[error(
        "{}: the recording has no site origin (its metadata has no site.origin_*), so its \
         site-frame positions cannot be put in WGS84: give the origin (--origin LAT,LON[,ALT])",
        path.display()
    )]
    NoSite {
        /// The recording.
        path: PathBuf,
    },
    /// The recording, the options or the folder do not allow an export.
    #[error("{}: {message}", path.display())]
    Refused {
        /// The file or folder concerned.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// A CSV file could not be written (names the file).
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// An arrivals file could not be written (names the file).
    #[error(transparent)]
    Arrivals(#[from] ArrivalError),
    /// A file or folder could not be created or written.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
}

impl From<RecordError> for ExportError {
    fn from(e: RecordError) -> Self {
        Self::Recording(Box::new(e))
    }
}

/// What one exported sensor holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SensorExport {
    /// The sensor's recorded name (a radar's name in the dataset).
    pub sensor: String,
    /// Its file, relative to the dataset folder.
    pub file: String,
    /// Frames written (each a distinct time of the file, with an arrival row).
    pub frames: usize,
    /// Rows (detections) written.
    pub rows: usize,
}

/// What an export wrote, and what it could not carry over.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    /// The dataset folder.
    pub out: PathBuf,
    /// The run's name.
    pub run: String,
    /// The radars, in manifest order.
    pub radars: Vec<SensorExport>,
    /// The LiDAR (`None` when the recording has no LiDAR sensor; `lidar.csv` has only its
    /// header then).
    pub lidar: Option<SensorExport>,
    /// CV pose rows written.
    pub cv_poses: usize,
    /// Reference samples written to `target_gnss.csv` (0: no reference in the recording).
    pub reference_points: usize,
    /// The run's segments, and where they came from.
    pub segments: Vec<Segment>,
    /// Where the segments came from: `recording`, `reference` or `detections`.
    pub segments_from: &'static str,
    /// Whether the site origin came from the options rather than the recording.
    pub origin_given: bool,
    /// The offset added to the recorded arrival times to put them on the common time base, ns.
    pub arrival_offset_ns: i64,
    /// What could not be carried over or was changed on the way, one line each.
    pub notes: Vec<String>,
}

/// One recorded frame of a sensor, as exported.
#[derive(Debug, Clone)]
struct Frame {
    /// Position of the frame in the recording (file order).
    order: u64,
    stamp_ns: i64,
    arrival_ns: i64,
    publish_mono_ns: i64,
    detections: Vec<Detection>,
}

/// Everything a recording holds that an export uses.
#[derive(Debug, Default)]
struct Contents {
    /// Sensor name → (sensor id, frames in recording order).
    sensors: BTreeMap<String, (u16, Vec<Frame>)>,
    reference: Vec<ReferencePoint>,
    heartbeats: u64,
    empty: BTreeMap<String, u64>,
}

/// Reads every message of the recording (the reader's first error stops it).
fn read_contents(recording: &Path) -> Result<Contents, RecordError> {
    let mut c = Contents::default();
    for (order, item) in read_recording(recording).enumerate() {
        match item? {
            Recorded::Detection {
                sensor,
                arrival_ns,
                frame,
            } => {
                let entry = c
                    .sensors
                    .entry(sensor.clone())
                    .or_insert_with(|| (frame.header.sensor_id, Vec::new()));
                if frame.header.flags & FLAG_HEARTBEAT != 0 {
                    c.heartbeats += 1;
                    continue;
                }
                if frame.detections().is_empty() {
                    *c.empty.entry(sensor).or_default() += 1;
                    continue;
                }
                entry.1.push(Frame {
                    order: order as u64,
                    stamp_ns: frame.header.stamp_ns,
                    arrival_ns,
                    publish_mono_ns: frame.header.publish_mono_ns,
                    detections: frame.detections().to_vec(),
                });
            }
            Recorded::Reference { point, .. } => c.reference.push(point),
            Recorded::Track { .. } | Recorded::Health { .. } => {}
        }
    }
    Ok(c)
}

/// Sorts a sensor's frames by stamp (stably, so recording order breaks ties) and merges frames
/// with the same stamp; returns how many were merged away.
fn by_stamp(frames: &mut Vec<Frame>) -> usize {
    frames.sort_by_key(|f| f.stamp_ns);
    let before = frames.len();
    let mut out: Vec<Frame> = Vec::with_capacity(before);
    for f in frames.drain(..) {
        match out.last_mut() {
            Some(last) if last.stamp_ns == f.stamp_ns => {
                last.detections.extend(f.detections);
                last.arrival_ns = last.arrival_ns.max(f.arrival_ns);
                last.order = last.order.min(f.order);
            }
            _ => out.push(f),
        }
    }
    *frames = out;
    before - frames.len()
}

/// `a + b` in i128, clamped to the i64 range.
fn add_clamped(a: i64, b: i128) -> i64 {
    let sum = i128::from(a) + b;
    sum.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

/// The arrivals of a sensor's frames (sorted by stamp) on the common time base: the recorded
/// arrival plus `offset`, never before the stamp, never before the previous frame's arrival.
/// Returns the rows and how many arrivals were raised to their stamp.
fn arrivals(frames: &[Frame], offset_ns: i128) -> (Vec<FrameArrival>, usize) {
    let mut raised = 0;
    let mut previous = i64::MIN;
    let rows = frames
        .iter()
        .map(|f| {
            let mapped = add_clamped(f.arrival_ns, offset_ns);
            if mapped < f.stamp_ns {
                raised += 1;
            }
            let arrival_ns = mapped.max(f.stamp_ns).max(previous);
            previous = arrival_ns;
            FrameArrival {
                frame_t_ns: f.stamp_ns,
                arrival_ns,
            }
        })
        .collect();
    (rows, raised)
}

/// The latitude and longitude whose ENU position at the origin's height (what the radar
/// driver computes, `RadarConverter`) is `(east_m, north_m)`: the tangent-plane point, then a
/// few fixed-point corrections for the Earth's curvature (each shrinks the error by ~1e-5).
fn geodetic_at_origin_height(frame: &EnuFrame, east_m: f64, north_m: f64) -> Geodetic {
    let alt_m = frame.origin().alt_m;
    let at = |e: f64, n: f64| Geodetic {
        alt_m,
        ..frame.from_enu([e, n, 0.0])
    };
    let (mut e, mut n) = (east_m, north_m);
    let mut g = at(e, n);
    for _ in 0..4 {
        let back = frame.to_enu(g);
        let (de, dn) = (east_m - back[0], north_m - back[1]);
        if !(de.abs() > 1e-10 || dn.abs() > 1e-10) {
            break;
        }
        e += de;
        n += dn;
        g = at(e, n);
    }
    g
}

/// `angle` wrapped to (−π, π].
fn wrap(angle_rad: f64) -> f64 {
    angle_rad.sin().atan2(angle_rad.cos())
}

/// The 50 Hz pose times covering `times` (sorted): the 20 ms grid points from just before to
/// just after each group of times no more than [`CV_POSE_MAX_BRIDGE_NS`] apart.
fn pose_times(times: &[i64]) -> Vec<i64> {
    let mut out: Vec<i64> = Vec::new();
    let mut i = 0;
    while i < times.len() {
        let start = times[i];
        let mut end = start;
        i += 1;
        while i < times.len()
            && i128::from(times[i]) - i128::from(end) <= CV_POSE_MAX_BRIDGE_NS.into()
        {
            end = times[i];
            i += 1;
        }
        let first = start
            .div_euclid(CV_POSE_PERIOD_NS)
            .saturating_mul(CV_POSE_PERIOD_NS);
        let mut t = first;
        loop {
            if out.last().is_none_or(|&last| t > last) {
                out.push(t);
            }
            if t >= end {
                break;
            }
            match t.checked_add(CV_POSE_PERIOD_NS) {
                Some(next) => t = next,
                None => break,
            }
        }
    }
    out
}

fn refused(path: &Path, message: impl Into<String>) -> ExportError {
    ExportError::Refused {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The run's name: the option, else the recording's file stem; it must be usable.
fn run_name(opts: &ExportOptions) -> Result<String, ExportError> {
    let name = match &opts.run {
        Some(n) => n.clone(),
        None => opts
            .recording
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
    };
    if is_usable_name(&name) {
        Ok(name)
    } else {
        Err(refused(
            &opts.recording,
            format!(
                "{name:?} cannot name a run (1 or more of A-Z a-z 0-9 _ -): give the run's name"
            ),
        ))
    }
}

/// The site of the dataset: the given origin, else the recording's.
fn site(opts: &ExportOptions, info: &RecordingInfo) -> Result<Site, ExportError> {
    let recorded = info.site.as_ref();
    let name = recorded
        .and_then(|s| s.name.clone())
        .unwrap_or_else(|| format!("exported from {}", opts.recording.display()));
    let boresight_deg = recorded.and_then(|s| s.boresight_deg).unwrap_or(0.0);
    let origin = match (opts.origin, recorded) {
        (Some(g), _) => g,
        (None, Some(s)) => Geodetic {
            lat_deg: s.origin_lat_deg,
            lon_deg: s.origin_lon_deg,
            alt_m: s.origin_alt_m,
        },
        (None, None) => {
            return Err(ExportError::NoSite {
                path: opts.recording.clone(),
            });
        }
    };
    Ok(Site {
        name,
        origin_lat_deg: origin.lat_deg,
        origin_lon_deg: origin.lon_deg,
        origin_alt_m: origin.alt_m,
        boresight_deg,
    })
}

/// The output folder: created, or an existing empty folder.
fn prepare_out(out: &Path) -> Result<(), ExportError> {
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(refused(
                    out,
                    "exists and is not empty: export writes a new dataset folder",
                ));
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(out).map_err(|source| ExportError::Io {
                path: out.to_path_buf(),
                what: "creating the dataset folder",
                source,
            })
        }
        Err(source) => Err(ExportError::Io {
            path: out.to_path_buf(),
            what: "opening the dataset folder",
            source,
        }),
    }
}

fn write_text(path: &Path, text: &str) -> Result<(), ExportError> {
    std::fs::write(path, text).map_err(|source| ExportError::Io {
        path: path.to_path_buf(),
        what: "writing",
        source,
    })
}

/// Exports the recording `opts.recording` to a dataset in `opts.out` (see the module doc).
pub fn export(opts: &ExportOptions) -> Result<ExportSummary, ExportError> {
    let info = recording_info(&opts.recording)?;
    let mut contents = read_contents(&opts.recording)?;
    let site = site(opts, &info)?;
    let run = run_name(opts)?;
    let lidar_name = opts.lidar.as_deref().unwrap_or(DEFAULT_LIDAR);
    let recorded: Vec<String> = contents.sensors.keys().cloned().collect();
    if opts.lidar.is_some() && !contents.sensors.contains_key(lidar_name) {
        return Err(refused(
            &opts.recording,
            format!(
                "no sensor {lidar_name:?} to export as the LiDAR (the recording's sensors: {})",
                if recorded.is_empty() {
                    "none".to_owned()
                } else {
                    recorded.join(", ")
                }
            ),
        ));
    }
    let mut notes = Vec::new();
    let mut lidar = contents.sensors.remove(lidar_name).map(|(_, f)| f);
    // The radars, in sensor-id order (the first is the manifest's first radar).
    let mut radars: Vec<(String, u16, Vec<Frame>)> = std::mem::take(&mut contents.sensors)
        .into_iter()
        .map(|(name, (id, frames))| (name, id, frames))
        .collect();
    radars.sort_by_key(|r| r.1);
    // Every file of the run folder must have its own name.
    let mut files: BTreeMap<String, String> = BTreeMap::new();
    for (owner, file) in [
        ("the LiDAR", "lidar.csv".to_owned()),
        ("the LiDAR's arrivals", "lidar_arrivals.csv".to_owned()),
        ("the CV poses", "cv_gnss.csv".to_owned()),
        ("the reference", "target_gnss.csv".to_owned()),
    ]
    .into_iter()
    .chain(radars.iter().flat_map(|(name, _, _)| {
        [
            (name.as_str(), format!("{name}.csv")),
            (name.as_str(), format!("{name}_arrivals.csv")),
        ]
    })) {
        if let Some(other) = files.insert(file.clone(), owner.to_owned()) {
            return Err(refused(
                &opts.recording,
                format!(
                    "radar sensor {owner:?} would be written to {run}/{file}, which is {other}'s \
                     file: export it under another name, or name it as the LiDAR"
                ),
            ));
        }
    }
    if lidar.is_none() && !recorded.is_empty() {
        notes.push(format!(
            "no sensor named {lidar_name:?}: every recorded sensor is exported as a radar and \
             lidar.csv has only its header"
        ));
    }

    // Sort and merge; the first exported frame in recording order anchors the arrivals.
    let mut merged = 0;
    for (_, _, frames) in &mut radars {
        merged += by_stamp(frames);
    }
    if let Some(frames) = lidar.as_mut() {
        merged += by_stamp(frames);
    }
    if merged > 0 {
        notes.push(format!(
            "{merged} frame(s) shared a stamp with another of the same sensor and were merged \
             into it (the format keys a sensor's frames by time)"
        ));
    }
    if contents.heartbeats > 0 {
        notes.push(format!(
            "{} heartbeat frame(s) not exported (no observation)",
            contents.heartbeats
        ));
    }
    let empty: u64 = contents.empty.values().sum();
    if empty > 0 {
        notes.push(format!(
            "{empty} frame(s) without detections not exported (the format has no row for an \
             empty frame)"
        ));
    }
    let all_frames = || {
        radars
            .iter()
            .flat_map(|(_, _, f)| f.iter())
            .chain(lidar.iter().flatten())
    };
    let first = all_frames().min_by_key(|f| f.order);
    let offset_ns: i128 = match first {
        Some(f) => {
            let delay = (i128::from(f.arrival_ns) - i128::from(f.publish_mono_ns)).max(0);
            i128::from(f.stamp_ns) + delay - i128::from(f.arrival_ns)
        }
        None => 0,
    };
    let arrival_offset_ns = offset_ns.clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64;

    // The reference, in sample order.
    contents.reference.sort_by_key(|p| p.stamp_ns);
    let reference = contents.reference;

    // Segments.
    let mut stamps: Vec<i64> = all_frames().map(|f| f.stamp_ns).collect();
    stamps.sort_unstable();
    let span = |times: &[i64]| -> Option<Segment> {
        let (first, last) = (*times.first()?, *times.last()?);
        Some(Segment {
            kind: SegmentKind::Approach,
            start_ns: first,
            end_ns: last.checked_add(1)?,
        })
    };
    let reference_times: Vec<i64> = reference.iter().map(|p| p.stamp_ns).collect();
    let (segments, segments_from) = if !info.segments.is_empty() {
        (info.segments.clone(), "recording")
    } else if let Some(s) = span(&reference_times) {
        (vec![s], "reference")
    } else if let Some(s) = span(&stamps) {
        (vec![s], "detections")
    } else {
        return Err(refused(
            &opts.recording,
            "nothing to export: no detection and no reference point",
        ));
    };
    if reference.is_empty() {
        notes.push(format!(
            "no /reference in the recording: {run}/target_gnss.csv has only its header, so the \
             run replays but cannot be scored (a dataset needs the target's reference for eval \
             and calibrate)"
        ));
    }

    let manifest = Manifest {
        format: FORMAT.to_owned(),
        site: site.clone(),
        time: TimeBase {
            base: format!(
                "recording: t_ns is the recorded frames' stamp_ns (the recorded deployment's \
                 common time base), exported from {}",
                opts.recording.display()
            ),
            radar_clock: "radars: on the common time base (t_radar_ns = stamp_ns; the recorded \
                          detections were already calibrated, so calibration.toml is the \
                          identity)"
                .to_owned(),
        },
        radars: radars
            .iter()
            .map(|(name, _, _)| RadarDecl {
                name: name.clone(),
                reports: Reports::Centre,
                face_offset_m: None,
                east_m: None,
                north_m: None,
                boresight_deg: None,
            })
            .collect(),
        runs: vec![Run {
            name: run.clone(),
            split: Split::Evaluation,
            // No radar: the implicit first radar has no recording in this run.
            radar: radars.is_empty().then(String::new),
            radars: BTreeMap::new(),
            lidar: None,
            cv_gnss: None,
            target_gnss: None,
            segments: segments.clone(),
        }],
    };
    let manifest_path = opts.out.join(MANIFEST_FILE);
    manifest
        .validate(&manifest_path.display().to_string())
        .map_err(|e| refused(&manifest_path, e.to_string()))?;

    // Rows, all built before anything is written.
    let frame = EnuFrame::new(Geodetic {
        lat_deg: site.origin_lat_deg,
        lon_deg: site.origin_lon_deg,
        alt_m: site.origin_alt_m,
    });
    let mut no_motion = 0u64;
    let mut dropped_columns = 0u64;
    let radar_rows: Vec<Vec<RadarObject>> = radars
        .iter()
        .map(|(_, _, frames)| {
            let mut rows = Vec::new();
            for f in frames {
                for d in &f.detections {
                    let g = geodetic_at_origin_height(&frame, d.x_m, d.y_m);
                    let (speed_mps, heading_deg) = match d.motion() {
                        Some((s, h)) => (s, enu_rad_to_compass_deg(h)),
                        None => {
                            no_motion += 1;
                            (0.0, 0.0)
                        }
                    };
                    if d.covariance().is_some() || d.confidence != 1.0 {
                        dropped_columns += 1;
                    }
                    rows.push(RadarObject {
                        t_radar_ns: f.stamp_ns,
                        object_id: d.object_id,
                        lat_deg: g.lat_deg,
                        lon_deg: g.lon_deg,
                        speed_mps,
                        heading_deg,
                    });
                }
            }
            rows
        })
        .collect();
    if no_motion > 0 {
        notes.push(format!(
            "{no_motion} radar detection(s) without speed and heading written with speed 0 and \
             heading 0 (the format has no missing value)"
        ));
    }
    let cv_east_north = frame.to_enu(frame.origin());
    let cv_pose = Pose2 {
        t_ns: 0,
        east_m: cv_east_north[0],
        north_m: cv_east_north[1],
        yaw_rad: compass_deg_to_enu_rad(CV_HEADING_DEG),
    };
    let mut low_confidence = 0u64;
    let lidar_rows: Vec<LidarDetection> = lidar
        .iter()
        .flatten()
        .flat_map(|f| f.detections.iter().map(move |d| (f.stamp_ns, d)))
        .map(|(t_ns, d)| {
            let (x_m, y_m) = enu_to_body(&cv_pose, d.x_m, d.y_m);
            let confidence = f64::from(d.confidence);
            if confidence < DEFAULT_MIN_CONFIDENCE {
                low_confidence += 1;
            }
            if d.covariance().is_some() || d.object_id != 0 {
                dropped_columns += 1;
            }
            LidarDetection {
                t_ns,
                x_m,
                y_m,
                yaw_rad: if d.heading_rad.is_finite() {
                    wrap(d.heading_rad - cv_pose.yaw_rad)
                } else {
                    0.0
                },
                length_m: 0.0,
                width_m: 0.0,
                confidence,
            }
        })
        .collect();
    if low_confidence > 0 {
        notes.push(format!(
            "{low_confidence} LiDAR detection(s) below the cv-bridge's confidence threshold \
             ({DEFAULT_MIN_CONFIDENCE}) are in lidar.csv as recorded; the bridge drops them on \
             reading"
        ));
    }
    if dropped_columns > 0 {
        notes.push(format!(
            "{dropped_columns} detection(s) carried a covariance, a radar confidence or a LiDAR \
             object id, which the format has no column for"
        ));
    }
    let mut covered: Vec<i64> = stamps.clone();
    covered.extend(&reference_times);
    covered.sort_unstable();
    let cv_rows: Vec<CvPose> = pose_times(&covered)
        .into_iter()
        .map(|t_ns| CvPose {
            t_ns,
            lat_deg: site.origin_lat_deg,
            lon_deg: site.origin_lon_deg,
            alt_m: site.origin_alt_m,
            heading_deg: CV_HEADING_DEG,
            speed_mps: 0.0,
        })
        .collect();
    let target_rows: Vec<TargetFix> = reference
        .iter()
        .map(|p| {
            let up_m = if p.up_m.is_nan() { 0.0 } else { p.up_m };
            let g = frame.from_enu([p.x_m, p.y_m, up_m]);
            let (vel_east_mps, vel_north_mps) = p.velocity_mps().unwrap_or((0.0, 0.0));
            TargetFix {
                t_ns: p.stamp_ns,
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                alt_m: g.alt_m,
                vel_east_mps,
                vel_north_mps,
            }
        })
        .collect();
    let mut raised = 0;
    let mut frames_total = 0;
    let radar_arrivals: Vec<Vec<FrameArrival>> = radars
        .iter()
        .map(|(_, _, frames)| {
            let (rows, r) = arrivals(frames, offset_ns);
            raised += r;
            frames_total += rows.len();
            rows
        })
        .collect();
    let lidar_arrivals = lidar.as_ref().map(|frames| {
        let (rows, r) = arrivals(frames, offset_ns);
        raised += r;
        frames_total += rows.len();
        rows
    });
    if raised > 0 {
        notes.push(format!(
            "{raised} of {frames_total} frame(s) reached the recorder earlier, relative to the \
             first, than their stamps say (a replay faster than real time, or sensor clocks \
             apart): they arrive at their stamps"
        ));
    }

    // Write: the run's files, calibration.toml, and dataset.toml last.
    prepare_out(&opts.out)?;
    let file_of = |name: &str| format!("{run}/{name}.csv");
    let mut radar_summaries = Vec::new();
    for (((name, _, frames), rows), arrivals) in radars.iter().zip(&radar_rows).zip(&radar_arrivals)
    {
        let file = file_of(name);
        write_records(&opts.out.join(&file), rows)?;
        write_arrivals(&opts.out.join(arrivals_path(&run, name)), arrivals)?;
        radar_summaries.push(SensorExport {
            sensor: name.clone(),
            file,
            frames: frames.len(),
            rows: rows.len(),
        });
    }
    let lidar_file = file_of("lidar");
    write_records(&opts.out.join(&lidar_file), &lidar_rows)?;
    let lidar_summary = match (&lidar, &lidar_arrivals) {
        (Some(frames), Some(arrivals)) => {
            write_arrivals(&opts.out.join(arrivals_path(&run, "lidar")), arrivals)?;
            Some(SensorExport {
                sensor: lidar_name.to_owned(),
                file: lidar_file,
                frames: frames.len(),
                rows: lidar_rows.len(),
            })
        }
        _ => None,
    };
    write_records(&opts.out.join(file_of("cv_gnss")), &cv_rows)?;
    write_records(&opts.out.join(file_of("target_gnss")), &target_rows)?;
    if !radars.is_empty() {
        let identity: CalibrationSet = radars
            .iter()
            .map(|(name, _, _)| (name.clone(), RadarCalibration::default()))
            .collect();
        write_text(
            &opts.out.join(CALIBRATION_FILE),
            &identity.to_toml(
                "Identity θ: the recorded detections were calibrated by the radar drivers \
                 before they were recorded (roadfuse export).",
            ),
        )?;
    }
    write_text(
        &manifest_path,
        &format!(
            "# Exported by roadfuse export from {}.\n{}",
            opts.recording.display(),
            manifest.to_toml()
        ),
    )?;
    Ok(ExportSummary {
        out: opts.out.clone(),
        run,
        radars: radar_summaries,
        lidar: lidar_summary,
        cv_poses: cv_rows.len(),
        reference_points: target_rows.len(),
        segments,
        segments_from,
        origin_given: opts.origin.is_some(),
        arrival_offset_ns,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_at_the_origin_height_invert_the_radar_conversion() {
        let frame = EnuFrame::new(Geodetic {
            lat_deg: 61.449,
            lon_deg: 23.857,
            alt_m: 152.3,
        });
        for (e, n) in [(0.0, 0.0), (150.0, -80.0), (-9_000.0, 12_000.0)] {
            let g = geodetic_at_origin_height(&frame, e, n);
            assert_eq!(g.alt_m, 152.3);
            let back = frame.to_enu(g);
            assert!(
                (back[0] - e).abs() < 1e-6 && (back[1] - n).abs() < 1e-6,
                "{back:?}"
            );
        }
    }

    #[test]
    fn pose_times_cover_each_group_on_the_grid_and_skip_long_gaps() {
        let t = pose_times(&[25_000_000, 61_000_000, 5_000_000_000]);
        assert_eq!(
            t,
            [
                20_000_000,
                40_000_000,
                60_000_000,
                80_000_000,
                5_000_000_000
            ]
        );
        assert!(pose_times(&[]).is_empty());
        let t = pose_times(&[-30_000_000, -30_000_000]);
        assert_eq!(t, [-40_000_000, -20_000_000]);
        // Near the end of time the grid stops instead of overflowing.
        assert!(!pose_times(&[i64::MAX - 5]).is_empty());
    }

    #[test]
    fn arrivals_are_offset_raised_to_the_stamp_and_fifo() {
        let frame = |stamp_ns, arrival_ns| Frame {
            order: 0,
            stamp_ns,
            arrival_ns,
            publish_mono_ns: 0,
            detections: Vec::new(),
        };
        let frames = [
            frame(100, 10),
            frame(200, 50),
            frame(300, 40),
            frame(400, 500),
        ];
        let (rows, raised) = arrivals(&frames, 100);
        let got: Vec<i64> = rows.iter().map(|r| r.arrival_ns).collect();
        // 110; 150 → 200 (stamp); 140 → 300 (stamp); 600.
        assert_eq!(got, [110, 200, 300, 600]);
        assert_eq!(raised, 2);
        let (rows, _) = arrivals(&[frame(100, 900), frame(200, 10)], 0);
        assert_eq!(rows[1].arrival_ns, 900, "never before the previous");
    }
}
