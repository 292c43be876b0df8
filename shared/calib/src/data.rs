//! The calibration data: the calibration-split runs' raw radar scans and ENU LiDAR frames,
//! read once and indexed for the objective (paper, Methods, "Temporal and Spatial Calibration":
//! "the five calibration runs", approach and depart segments).
//!
//! This module owns loading ([`load_calibration_data`], through the drivers' own recording
//! functions in `roadfuse_data::recording`, so the calibration sees exactly what the deployed
//! drivers publish) of one radar of the dataset ([`LoadOptions::radar`]) with its declared
//! reference point and pole ([`RadarInfo`]), and everything that does not depend on θ: radar
//! scans sorted by radar time,
//! their objects sorted by object id and linked to the same object in the next scan, each
//! object's face-offset direction, and the LiDAR frames of each segment (only frames inside a
//! segment, only non-empty ones).
//!
//! Radar frames must come from the radar driver with θ = identity, i.e. positions in the
//! radar's own (uncalibrated) ENU frame and stamps on the radar clock.

use std::path::Path;

use rayon::prelude::*;
use roadfuse_data::convert::{DEFAULT_MIN_CONFIDENCE, SensorFrame};
use roadfuse_data::manifest::{Manifest, RadarDecl, ReferencePoint, Segment, SegmentKind, Split};
use roadfuse_data::recording::{CvOptions, RecordingError, cv_frames, radar_frames_of};
use roadfuse_data::transform::RadarCalibration;
use serde::Serialize;

use crate::error::CalibError;

/// Marks "no link" in [`RadarPoint::next`].
pub(crate) const NO_LINK: u32 = u32::MAX;

/// One radar object of one scan, in the radar's own frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RadarPoint {
    /// East, m (uncalibrated).
    pub x_m: f64,
    /// North, m (uncalibrated).
    pub y_m: f64,
    /// Reported velocity east, m/s (0 when the radar reports none).
    pub vx_mps: f64,
    /// Reported velocity north, m/s.
    pub vy_mps: f64,
    /// Unit direction from the reported point (the vehicle's face toward the radar) to the
    /// vehicle centre: along the reported heading, pointing away from the radar's pole; radial
    /// from the pole when no heading is reported.
    pub face_dir: [f64; 2],
    /// Index (into the run's points) of the same object in the next scan, or [`NO_LINK`].
    pub next: u32,
    /// Whether the previous scan has the same object (linked to this one).
    pub has_prev: bool,
}

/// One radar scan: its radar-clock time and its objects `points[start..end]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Scan {
    /// Scan time on the radar clock, ns.
    pub t_ns: i64,
    /// First point.
    pub start: usize,
    /// One past the last point.
    pub end: usize,
}

/// One LiDAR frame of a segment: common-base time and its detections `points[start..end]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct LidarFrame {
    /// Frame time, ns (common time base).
    pub t_ns: i64,
    /// First detection.
    pub start: usize,
    /// One past the last detection.
    pub end: usize,
    /// Bounding box of the detections, `[min east, min north, max east, max north]`, m.
    pub bbox_m: [f64; 4],
}

/// One segment's LiDAR frames.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SegmentData {
    /// Approach or depart.
    pub kind: SegmentKind,
    /// Segment start, ns (inclusive).
    pub start_ns: i64,
    /// Segment end, ns (exclusive).
    pub end_ns: i64,
    /// Non-empty LiDAR frames inside the segment, in time order.
    pub frames: Vec<LidarFrame>,
    /// Their detections, ENU `(east_m, north_m)`.
    pub points: Vec<[f64; 2]>,
}

/// One run, indexed.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RunData {
    /// Run name.
    pub name: String,
    /// Radar scans, strictly increasing in time.
    pub scans: Vec<Scan>,
    /// Radar objects of all scans.
    pub points: Vec<RadarPoint>,
    /// Segments with at least one LiDAR frame, in time order.
    pub segments: Vec<SegmentData>,
}

/// One run's frames as the drivers produce them, for [`CalibrationData::from_frames`].
#[derive(Debug, Clone, PartialEq)]
pub struct RunFrames {
    /// Run name (used in reports and errors).
    pub name: String,
    /// Radar frames from the radar driver with θ = identity: uncalibrated ENU positions, stamps
    /// on the radar clock.
    pub radar: Vec<SensorFrame>,
    /// LiDAR frames from the CV bridge: ENU, common time base, confidence-filtered.
    pub lidar: Vec<SensorFrame>,
    /// The run's segments; only LiDAR frames inside one count.
    pub segments: Vec<Segment>,
}

/// What one loaded run holds.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RunSummary {
    /// Run name.
    pub name: String,
    /// Segments with LiDAR frames.
    pub segments: usize,
    /// Radar scans.
    pub radar_scans: usize,
    /// Radar objects.
    pub radar_objects: usize,
    /// LiDAR frames inside segments.
    pub lidar_frames: usize,
    /// LiDAR detections inside segments.
    pub lidar_detections: usize,
}

/// The radar calibrated: its name in the dataset, where it reports a vehicle and where it
/// stands (from its `[[radar]]` declaration).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RadarInfo {
    /// Radar name.
    pub name: String,
    /// Its declared reference point.
    pub reference: ReferencePoint,
    /// Its pole in the site ENU frame, `[east_m, north_m]` (the face direction points away
    /// from it).
    pub position_m: [f64; 2],
}

impl Default for RadarInfo {
    /// The radar of a dataset without declarations: `radar`, at the origin, reporting centres.
    fn default() -> Self {
        Self::from(&RadarDecl::implicit())
    }
}

impl From<&RadarDecl> for RadarInfo {
    fn from(d: &RadarDecl) -> Self {
        Self {
            name: d.name.clone(),
            reference: d.reference(),
            position_m: d.position_m(),
        }
    }
}

/// The calibration runs of one radar, read and indexed once; the input of
/// [`calibrate`](crate::calibrate) and [`objective`](crate::objective()).
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationData {
    pub(crate) runs: Vec<RunData>,
    skipped: Vec<String>,
    radar: RadarInfo,
}

/// How [`load_calibration_data`] reads a dataset.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadOptions {
    /// LiDAR detections below this confidence are dropped (paper: 0.2).
    pub min_confidence: f64,
    /// CV poses further apart than this are not interpolated across, ns.
    pub max_pose_gap_ns: i64,
    /// Runs to use by name; empty = every run of the calibration split.
    pub runs: Vec<String>,
    /// The radar to calibrate, by its name in the dataset; `None` = the primary radar (the
    /// one named `radar`, else the first declared).
    pub radar: Option<String>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        let cv = CvOptions::default();
        Self {
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            max_pose_gap_ns: cv.max_pose_gap_ns,
            runs: Vec::new(),
            radar: None,
        }
    }
}

/// Reads the calibration runs of the dataset at `dataset` for one radar (`opts.radar`): the
/// runs of the calibration split (or the runs named in `opts.runs`), each through the radar
/// driver's conversion with θ = identity and the CV bridge's conversion. Runs without a
/// recording of that radar, without segments or without LiDAR frames inside their segments are
/// left out (see [`CalibrationData::skipped`]); an error if none is left, or if the dataset has
/// no radar of that name.
pub fn load_calibration_data(
    dataset: &Path,
    opts: &LoadOptions,
) -> Result<CalibrationData, CalibError> {
    let path = dataset.display().to_string();
    let manifest = Manifest::load(dataset).map_err(|e| CalibError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let decl = match &opts.radar {
        None => manifest.primary_radar(),
        Some(name) => manifest
            .radar_decl(name)
            .ok_or_else(|| CalibError::Manifest {
                path: path.clone(),
                message: format!(
                    "no radar {name:?} (its radars: {})",
                    manifest
                        .radar_decls()
                        .iter()
                        .map(|r| r.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            })?,
    };
    for name in &opts.runs {
        if !manifest.runs.iter().any(|r| &r.name == name) {
            return Err(CalibError::Manifest {
                path,
                message: format!("no run {name:?}"),
            });
        }
    }
    let chosen: Vec<_> = manifest
        .runs
        .iter()
        .filter(|r| {
            if opts.runs.is_empty() {
                r.split == Split::Calibration
            } else {
                opts.runs.contains(&r.name)
            }
        })
        .collect();
    let cv_opts = CvOptions {
        min_confidence: opts.min_confidence,
        max_pose_gap_ns: opts.max_pose_gap_ns,
        ..CvOptions::default()
    };
    let loaded: Vec<Result<Result<RunFrames, String>, CalibError>> = chosen
        .par_iter()
        .map(|run| {
            if manifest.radar_path(run, &decl.name).is_none() {
                return Ok(Err(format!(
                    "{}: no recording of radar {:?}",
                    run.name, decl.name
                )));
            }
            let err = |e: RecordingError| CalibError::Run {
                run: run.name.clone(),
                message: e.to_string(),
            };
            let (radar, _) = radar_frames_of(
                dataset,
                &run.name,
                &decl.name,
                RadarCalibration::default(),
                0,
            )
            .map_err(err)?;
            let (lidar, _) = cv_frames(dataset, &run.name, &cv_opts, 1).map_err(err)?;
            Ok(Ok(RunFrames {
                name: run.name.clone(),
                radar,
                lidar,
                segments: run.segments.clone(),
            }))
        })
        .collect();
    let mut runs = Vec::new();
    let mut skipped = Vec::new();
    for r in loaded {
        match r? {
            Ok(frames) => runs.push(frames),
            Err(reason) => skipped.push(reason),
        }
    }
    let mut data =
        CalibrationData::from_frames_of(runs, RadarInfo::from(&decl)).map_err(|e| match e {
            CalibError::NoUsableRuns { reasons, .. } => CalibError::NoUsableRuns {
                path: path.clone(),
                reasons: skipped.iter().cloned().chain(reasons).collect(),
            },
            other => other,
        })?;
    skipped.append(&mut data.skipped);
    data.skipped = skipped;
    Ok(data)
}

impl CalibrationData {
    /// Indexes runs already in memory (e.g. from the drivers' functions, or built by hand in a
    /// test) of a radar at the origin reporting box centres ([`RadarInfo::default`]); see
    /// [`from_frames_of`](Self::from_frames_of).
    pub fn from_frames(runs: Vec<RunFrames>) -> Result<Self, CalibError> {
        Self::from_frames_of(runs, RadarInfo::default())
    }

    /// Indexes runs already in memory of the radar `radar`. Radar frames may come in any order
    /// (they are sorted; equal stamps are merged); LiDAR frames outside every segment, empty
    /// ones and non-finite detections are dropped. Runs left with no radar scan or no LiDAR
    /// frame inside a segment are skipped; an error if none is left, or if a segment ends
    /// before it starts.
    pub fn from_frames_of(runs: Vec<RunFrames>, radar: RadarInfo) -> Result<Self, CalibError> {
        let mut out = Vec::new();
        let mut skipped = Vec::new();
        for run in runs {
            match index_run(run, radar.position_m)? {
                Ok(r) => out.push(r),
                Err(reason) => skipped.push(reason),
            }
        }
        if out.is_empty() {
            return Err(CalibError::NoUsableRuns {
                path: "<memory>".to_owned(),
                reasons: skipped,
            });
        }
        Ok(Self {
            runs: out,
            skipped,
            radar,
        })
    }

    /// The radar the data is of.
    pub fn radar(&self) -> &RadarInfo {
        &self.radar
    }

    /// What each usable run holds.
    pub fn summary(&self) -> Vec<RunSummary> {
        self.runs
            .iter()
            .map(|r| RunSummary {
                name: r.name.clone(),
                segments: r.segments.len(),
                radar_scans: r.scans.len(),
                radar_objects: r.points.len(),
                lidar_frames: r.segments.iter().map(|s| s.frames.len()).sum(),
                lidar_detections: r.segments.iter().map(|s| s.points.len()).sum(),
            })
            .collect()
    }

    /// Runs that were left out, each as `run: reason`.
    pub fn skipped(&self) -> &[String] {
        &self.skipped
    }
}

/// Direction from a radar point to the vehicle centre (see [`RadarPoint::face_dir`]); `pole`
/// is where the radar stands.
fn face_dir(x_m: f64, y_m: f64, heading_rad: Option<f64>, pole: [f64; 2]) -> [f64; 2] {
    let (x_m, y_m) = (x_m - pole[0], y_m - pole[1]);
    let r = x_m.hypot(y_m);
    match heading_rad {
        Some(h) => {
            let (s, c) = h.sin_cos();
            if c * x_m + s * y_m < 0.0 {
                [-c, -s]
            } else {
                [c, s]
            }
        }
        None if r > 0.0 => [x_m / r, y_m / r],
        None => [0.0, 0.0],
    }
}

/// Indexes one run; `Ok(Err(reason))` when it is unusable.
fn index_run(run: RunFrames, pole: [f64; 2]) -> Result<Result<RunData, String>, CalibError> {
    for s in &run.segments {
        if s.start_ns >= s.end_ns {
            return Err(CalibError::Run {
                run: run.name,
                message: format!(
                    "segment {:?} ends ({} ns) before it starts ({} ns)",
                    s.kind, s.end_ns, s.start_ns
                ),
            });
        }
    }
    // Radar: sort scans by time, merge equal stamps, objects by id.
    let mut radar = run.radar;
    radar.sort_by_key(|f| f.stamp_ns);
    let mut scans: Vec<Scan> = Vec::new();
    let mut points: Vec<(u32, RadarPoint)> = Vec::new();
    for f in &radar {
        if scans.last().is_none_or(|s| s.t_ns != f.stamp_ns) {
            scans.push(Scan {
                t_ns: f.stamp_ns,
                start: points.len(),
                end: points.len(),
            });
        }
        for d in &f.detections {
            if !(d.x_m.is_finite() && d.y_m.is_finite()) {
                continue;
            }
            let motion = d.motion().filter(|(v, h)| v.is_finite() && h.is_finite());
            let (vx, vy) = motion.map_or((0.0, 0.0), |(v, h)| (v * h.cos(), v * h.sin()));
            points.push((
                d.object_id,
                RadarPoint {
                    x_m: d.x_m,
                    y_m: d.y_m,
                    vx_mps: vx,
                    vy_mps: vy,
                    face_dir: face_dir(d.x_m, d.y_m, motion.map(|m| m.1), pole),
                    next: NO_LINK,
                    has_prev: false,
                },
            ));
        }
        if let Some(s) = scans.last_mut() {
            s.end = points.len();
        }
    }
    scans.retain(|s| s.end > s.start);
    if scans.is_empty() {
        return Ok(Err(format!("{}: no radar object", run.name)));
    }
    if points.len() >= NO_LINK as usize {
        return Err(CalibError::Run {
            run: run.name,
            message: format!("too many radar objects ({})", points.len()),
        });
    }
    for s in &scans {
        points[s.start..s.end].sort_by_key(|p| p.0);
    }
    // Link each object to the same object id in the next scan, when the id is non-zero and
    // unique in both scans.
    let unique = |pts: &[(u32, RadarPoint)], i: usize| {
        let id = pts[i].0;
        id != 0 && (i == 0 || pts[i - 1].0 != id) && pts.get(i + 1).is_none_or(|p| p.0 != id)
    };
    for w in scans.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (mut i, mut j) = (a.start, b.start);
        while i < a.end && j < b.end {
            let (ia, jb) = (points[i].0, points[j].0);
            if ia < jb {
                i += 1;
            } else if ia > jb {
                j += 1;
            } else {
                let ok = unique(&points[a.start..a.end], i - a.start)
                    && unique(&points[b.start..b.end], j - b.start);
                if ok {
                    points[i].1.next = j as u32;
                    points[j].1.has_prev = true;
                }
                i += 1;
                j += 1;
            }
        }
    }
    let points: Vec<RadarPoint> = points.into_iter().map(|p| p.1).collect();
    // LiDAR: frames inside each segment.
    let mut segs: Vec<Segment> = run.segments.clone();
    segs.sort_by_key(|s| s.start_ns);
    let mut segments: Vec<SegmentData> = segs
        .iter()
        .map(|s| SegmentData {
            kind: s.kind,
            start_ns: s.start_ns,
            end_ns: s.end_ns,
            frames: Vec::new(),
            points: Vec::new(),
        })
        .collect();
    let mut lidar = run.lidar;
    lidar.sort_by_key(|f| f.stamp_ns);
    for f in &lidar {
        let Some(seg) = segments
            .iter_mut()
            .find(|s| (s.start_ns..s.end_ns).contains(&f.stamp_ns))
        else {
            continue;
        };
        let start = seg.points.len();
        seg.points.extend(
            f.detections
                .iter()
                .filter(|d| d.x_m.is_finite() && d.y_m.is_finite())
                .map(|d| [d.x_m, d.y_m]),
        );
        if seg.points.len() > start {
            let mut bbox_m = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in &seg.points[start..] {
                bbox_m = [
                    bbox_m[0].min(p[0]),
                    bbox_m[1].min(p[1]),
                    bbox_m[2].max(p[0]),
                    bbox_m[3].max(p[1]),
                ];
            }
            seg.frames.push(LidarFrame {
                t_ns: f.stamp_ns,
                start,
                end: seg.points.len(),
                bbox_m,
            });
        }
    }
    segments.retain(|s| !s.frames.is_empty());
    if segments.is_empty() {
        return Ok(Err(format!(
            "{}: no LiDAR detection inside a segment",
            run.name
        )));
    }
    Ok(Ok(RunData {
        name: run.name,
        scans,
        points,
        segments,
    }))
}
