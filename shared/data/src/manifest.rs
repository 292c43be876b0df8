//! `dataset.toml`, the manifest of a dataset folder (format in `docs/dataset-format.md`), and
//! loading one run's CSV files.
//!
//! This module owns the manifest's schema and its validation (site origin and radar boresight,
//! time base, the site's radars with where each reports a vehicle, runs with their
//! calibration/evaluation split, file paths and time segments), and the resolution of each run's
//! file paths against the dataset folder. The CSV rules themselves belong to [`crate::csvio`].

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::csvio::{self, CsvError, Mode, ReadReport};
use crate::records::{CvPose, LidarDetection, RadarObject, Record, TargetFix};

/// The value of the manifest's `format` key this crate reads and writes.
pub const FORMAT: &str = "roadfuse-dataset/1";

/// File name of the manifest inside a dataset folder.
pub const MANIFEST_FILE: &str = "dataset.toml";

/// The contents of `dataset.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Format identifier; must be [`FORMAT`].
    pub format: String,
    /// Where the radar is and where it points.
    pub site: Site,
    /// What the time columns mean.
    pub time: TimeBase,
    /// The site's radars (`[[radar]]` tables), in order; empty = one radar named
    /// [`DEFAULT_RADAR`] that reports box centres (see [`Manifest::radar_decls`]).
    #[serde(rename = "radar", default, skip_serializing_if = "Vec::is_empty")]
    pub radars: Vec<RadarDecl>,
    /// The recorded runs (`[[run]]` tables), in order.
    #[serde(rename = "run", default)]
    pub runs: Vec<Run>,
}

/// The site: local ENU origin and the radar's orientation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Site {
    /// Site name, free text.
    pub name: String,
    /// WGS84 latitude of the local ENU origin, degrees, in [-90, 90].
    pub origin_lat_deg: f64,
    /// WGS84 longitude of the local ENU origin, degrees, in [-180, 180].
    pub origin_lon_deg: f64,
    /// Ellipsoidal height of the local ENU origin, m.
    pub origin_alt_m: f64,
    /// Compass direction the radar faces, degrees (0 = north, clockwise), in [0, 360).
    pub boresight_deg: f64,
}

/// Name of the one radar of a manifest that declares none, and of the radar the one-radar
/// functions (`radar_frames`, the legacy `[radar]` calibration table) mean.
pub const DEFAULT_RADAR: &str = "radar";

/// Where a radar reports a vehicle (the `reports` key of a `[[radar]]` declaration).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reports {
    /// The vehicle's box centre (what the LiDAR detector reports).
    Centre,
    /// The vehicle face toward the radar; the centre lies `face_offset_m` further along the
    /// reported heading, away from the radar.
    NearFace,
}

/// A radar's reference point with its geometry: how far the reported point lies from the box
/// centre the LiDAR reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "reports")]
pub enum ReferencePoint {
    /// The radar reports box centres.
    Centre,
    /// The radar reports the near face; the centre is `offset_m` further along the reported
    /// heading, away from the radar.
    NearFace {
        /// Distance from the reported point to the centre, m.
        offset_m: f64,
    },
}

impl ReferencePoint {
    /// Distance from the reported point to the box centre, m (0 for [`ReferencePoint::Centre`]).
    pub fn offset_m(&self) -> f64 {
        match self {
            Self::Centre => 0.0,
            Self::NearFace { offset_m } => *offset_m,
        }
    }
}

/// One radar of the site (`[[radar]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadarDecl {
    /// Radar name, unique, made of `[A-Za-z0-9_-]` (it names the radar's file in each run and
    /// its θ in `calibration.toml`).
    pub name: String,
    /// Where the radar reports a vehicle.
    pub reports: Reports,
    /// `near_face` only (required there): distance from the reported point to the box centre
    /// along the reported heading, m, ≥ 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub face_offset_m: Option<f64>,
    /// Where the radar stands, east of the site origin, m; absent = 0 (the origin).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub east_m: Option<f64>,
    /// Where the radar stands, north of the site origin, m; absent = 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub north_m: Option<f64>,
    /// Compass direction the radar faces, degrees, in [0, 360); absent = `site.boresight_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub boresight_deg: Option<f64>,
}

impl RadarDecl {
    /// The radar a manifest without declarations has: [`DEFAULT_RADAR`] at the origin,
    /// reporting box centres (a radar is taken at face value unless declared otherwise).
    pub fn implicit() -> Self {
        Self {
            name: DEFAULT_RADAR.to_owned(),
            reports: Reports::Centre,
            face_offset_m: None,
            east_m: None,
            north_m: None,
            boresight_deg: None,
        }
    }

    /// The reference point with its offset (a `near_face` radar without `face_offset_m`, which
    /// validation refuses, counts as offset 0).
    pub fn reference(&self) -> ReferencePoint {
        match self.reports {
            Reports::Centre => ReferencePoint::Centre,
            Reports::NearFace => ReferencePoint::NearFace {
                offset_m: self.face_offset_m.unwrap_or(0.0),
            },
        }
    }

    /// Where the radar stands in the site ENU frame, `[east_m, north_m]`.
    pub fn position_m(&self) -> [f64; 2] {
        [self.east_m.unwrap_or(0.0), self.north_m.unwrap_or(0.0)]
    }
}

/// Description of the time base, free text for the reader of the dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimeBase {
    /// What the `t_ns` columns are measured on, e.g. `"cv_gnss"` (the CV GNSS time).
    pub base: String,
    /// What the radar's `t_radar_ns` column is measured on and how it relates to the base.
    pub radar_clock: String,
}

/// Which part of the study a run belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Used to estimate the radar clock offset and orientation.
    Calibration,
    /// Used to evaluate the trackers.
    Evaluation,
}

/// What the target vehicle does during a segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentKind {
    /// Driving towards the intersection.
    Approach,
    /// Driving away from the intersection.
    Depart,
}

/// A time interval of a run, `[start_ns, end_ns)` on the common time base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// What the target does in this interval.
    pub kind: SegmentKind,
    /// First instant of the segment, ns on the common time base (inclusive).
    pub start_ns: i64,
    /// End of the segment, ns on the common time base (exclusive); greater than `start_ns`.
    pub end_ns: i64,
}

/// One recorded run (`[[run]]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run {
    /// Run name, unique, made of `[A-Za-z0-9_-]` (it names the run's folder).
    pub name: String,
    /// Calibration or evaluation.
    pub split: Split,
    /// File of the first declared radar (the only one of a manifest without `[[radar]]`),
    /// relative to the dataset folder; absent = `<name>/<radar name>.csv`; `""` = this run has
    /// no recording of that radar.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radar: Option<String>,
    /// Files of the other declared radars (`[run.radars]`: radar name = file relative to the
    /// dataset folder, `""` = not recorded); a radar not listed is at `<name>/<radar name>.csv`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub radars: BTreeMap<String, String>,
    /// LiDAR file, relative to the dataset folder; absent = `<name>/lidar.csv`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lidar: Option<String>,
    /// CV GNSS/INS file, relative to the dataset folder; absent = `<name>/cv_gnss.csv`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cv_gnss: Option<String>,
    /// Target GNSS file, relative to the dataset folder; absent = `<name>/target_gnss.csv`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_gnss: Option<String>,
    /// The run's time segments (`[[run.segment]]`), not overlapping.
    #[serde(rename = "segment", default)]
    pub segments: Vec<Segment>,
}

impl Run {
    /// The file of the `radar` key relative to the dataset folder, with the default of a radar
    /// named [`DEFAULT_RADAR`] (`<name>/radar.csv`), or `None` when the manifest says
    /// `radar = ""`. It is [`Manifest::radar_path`] of the first radar whenever that radar is
    /// named `radar` (always so in a manifest without declarations); for any other radar use
    /// [`Manifest::radar_path`].
    pub fn radar_path(&self) -> Option<String> {
        match self.radar.as_deref() {
            Some("") => None,
            Some(path) => Some(path.to_owned()),
            None => Some(self.default_path::<RadarObject>()),
        }
    }

    /// The LiDAR file relative to the dataset folder.
    pub fn lidar_path(&self) -> String {
        self.path_or_default::<LidarDetection>(&self.lidar)
    }

    /// The CV GNSS/INS file relative to the dataset folder.
    pub fn cv_gnss_path(&self) -> String {
        self.path_or_default::<CvPose>(&self.cv_gnss)
    }

    /// The target GNSS file relative to the dataset folder.
    pub fn target_gnss_path(&self) -> String {
        self.path_or_default::<TargetFix>(&self.target_gnss)
    }

    fn path_or_default<R: Record>(&self, path: &Option<String>) -> String {
        path.clone().unwrap_or_else(|| self.default_path::<R>())
    }

    fn default_path<R: Record>(&self) -> String {
        format!("{}/{}", self.name, R::FILE)
    }
}

/// Why a manifest or a run could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// The manifest file could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// File concerned.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The manifest is not valid TOML or does not fit the schema (unknown key, wrong type,
    /// missing key).
    #[error("{path}: {message}")]
    Parse {
        /// File concerned.
        path: String,
        /// The TOML parser's message, with line and column.
        message: String,
    },
    /// The manifest parses but breaks the rules; every problem is listed.
    #[error("{path}: invalid dataset manifest:\n  {}", problems.join("\n  "))]
    Invalid {
        /// File concerned.
        path: String,
        /// Every problem, each `"key: message"`, e.g.
        /// `"run[3].segment[1].end_ns: must be > start_ns (…)"`.
        problems: Vec<String>,
    },
    /// A run's CSV file could not be read.
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// The dataset has no radar of that name.
    #[error("no radar {name:?} in the dataset (its radars: {})", declared.join(", "))]
    NoRadar {
        /// The radar asked for.
        name: String,
        /// The radars the dataset has.
        declared: Vec<String>,
    },
}

impl Manifest {
    /// Parses and validates manifest text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ManifestError> {
        let manifest: Self = toml::from_str(text).map_err(|e| ManifestError::Parse {
            path: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        manifest.validate(origin)?;
        Ok(manifest)
    }

    /// Checks the rules the schema cannot express and reports every broken one at once:
    /// `format` is [`FORMAT`]; the site origin is finite with latitude in [-90, 90] and longitude
    /// in [-180, 180]; `boresight_deg` is in [0, 360); there is at least one run; run names are
    /// unique and made of `[A-Za-z0-9_-]`; radar names are unique and made of `[A-Za-z0-9_-]`,
    /// a `near_face` radar has a finite `face_offset_m` ≥ 0 and a `centre` radar none, radar
    /// positions are finite and boresights in [0, 360); file paths are relative and only radar
    /// files may be empty; `[run.radars]` names only declared radars other than the first (whose
    /// file is `radar`); each run has at least one segment, each segment has
    /// `start_ns < end_ns`, and the segments of a run do not overlap.
    pub fn validate(&self, origin: &str) -> Result<(), ManifestError> {
        let mut problems = Vec::new();
        if self.format != FORMAT {
            problems.push(format!("format: must be {FORMAT:?}, got {:?}", self.format));
        }
        let site = &self.site;
        check_range(
            &mut problems,
            "site.origin_lat_deg",
            site.origin_lat_deg,
            -90.0,
            90.0,
            "[-90, 90]",
        );
        check_range(
            &mut problems,
            "site.origin_lon_deg",
            site.origin_lon_deg,
            -180.0,
            180.0,
            "[-180, 180]",
        );
        if !site.origin_alt_m.is_finite() {
            problems.push(format!(
                "site.origin_alt_m: must be finite, got {}",
                site.origin_alt_m
            ));
        }
        if !(site.boresight_deg.is_finite() && (0.0..360.0).contains(&site.boresight_deg)) {
            problems.push(format!(
                "site.boresight_deg: must be in [0, 360), got {}",
                site.boresight_deg
            ));
        }
        for (i, radar) in self.radars.iter().enumerate() {
            validate_radar(&mut problems, i, radar, &self.radars[..i]);
        }
        if self.runs.is_empty() {
            problems.push("run: at least one [[run]] is required".to_owned());
        }
        let radars = self.radar_decls();
        for (r, run) in self.runs.iter().enumerate() {
            validate_run(&mut problems, r, run, &self.runs[..r]);
            validate_run_radars(&mut problems, r, run, &radars);
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ManifestError::Invalid {
                path: origin.to_owned(),
                problems,
            })
        }
    }

    /// The manifest as TOML text; [`Manifest::from_toml`] of it gives back an equal manifest.
    pub fn to_toml(&self) -> String {
        // Every field of the schema is a string, number, enum, table or array of tables, so
        // serialisation cannot fail; should it ever, the text is a TOML comment naming the error,
        // which `from_toml` rejects for lacking the required keys.
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise the manifest: {e}\n"))
    }

    /// The site's radars: the `[[radar]]` declarations, or the one implicit radar
    /// ([`RadarDecl::implicit`]) when there are none.
    pub fn radar_decls(&self) -> Vec<RadarDecl> {
        if self.radars.is_empty() {
            vec![RadarDecl::implicit()]
        } else {
            self.radars.clone()
        }
    }

    /// The radar called `name`, if the site has one.
    pub fn radar_decl(&self, name: &str) -> Option<RadarDecl> {
        self.radar_decls().into_iter().find(|r| r.name == name)
    }

    /// The radar called `name`, or [`ManifestError::NoRadar`] naming the site's radars.
    pub fn require_radar(&self, name: &str) -> Result<RadarDecl, ManifestError> {
        self.radar_decl(name).ok_or_else(|| ManifestError::NoRadar {
            name: name.to_owned(),
            declared: self.radar_decls().into_iter().map(|r| r.name).collect(),
        })
    }

    /// The radar the one-radar functions mean: the one named [`DEFAULT_RADAR`] if there is one,
    /// else the first declared.
    pub fn primary_radar(&self) -> RadarDecl {
        let all = self.radar_decls();
        all.iter()
            .find(|r| r.name == DEFAULT_RADAR)
            .or_else(|| all.first())
            .cloned()
            .unwrap_or_else(RadarDecl::implicit)
    }

    /// The file of radar `name` in `run`, relative to the dataset folder: the first radar's is
    /// the run's `radar` key, the others' their `[run.radars]` entry, by default
    /// `<run>/<radar name>.csv`. `None` when the run has no recording of it (`""`) or the site
    /// has no radar of that name.
    pub fn radar_path(&self, run: &Run, name: &str) -> Option<String> {
        let all = self.radar_decls();
        let index = all.iter().position(|r| r.name == name)?;
        let given = if index == 0 {
            run.radar.as_deref()
        } else {
            run.radars.get(name).map(String::as_str)
        };
        match given {
            Some("") => None,
            Some(path) => Some(path.to_owned()),
            None => Some(format!("{}/{name}.csv", run.name)),
        }
    }

    /// Reads and validates `dir/dataset.toml`.
    pub fn load(dir: &Path) -> Result<Self, ManifestError> {
        let path = dir.join(MANIFEST_FILE);
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(&path).map_err(|e| ManifestError::Io {
            path: origin.clone(),
            message: e.to_string(),
        })?;
        Self::from_toml(&text, &origin)
    }
}

/// Pushes a problem unless `value` is finite and in `[min, max]`.
fn check_range(problems: &mut Vec<String>, key: &str, value: f64, min: f64, max: f64, range: &str) {
    if !(value.is_finite() && (min..=max).contains(&value)) {
        problems.push(format!("{key}: must be finite and in {range}, got {value}"));
    }
}

/// Whether `name` can name a run or a radar: non-empty and made of `[A-Za-z0-9_-]` (it names a
/// folder or a file).
pub fn is_usable_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// The problems of radar declaration number `i`; `earlier` are the ones before it.
fn validate_radar(problems: &mut Vec<String>, i: usize, radar: &RadarDecl, earlier: &[RadarDecl]) {
    if !is_usable_name(&radar.name) {
        problems.push(format!(
            "radar[{i}].name: must be non-empty and use only [A-Za-z0-9_-] (it names a file), \
             got {:?}",
            radar.name
        ));
    }
    if let Some(first) = earlier.iter().position(|other| other.name == radar.name) {
        problems.push(format!(
            "radar[{i}].name: duplicate of radar[{first}].name {:?}",
            radar.name
        ));
    }
    match (radar.reports, radar.face_offset_m) {
        (Reports::NearFace, None) => problems.push(format!(
            "radar[{i}].face_offset_m: required when reports = \"near_face\" (distance from the \
             reported point to the box centre, m)"
        )),
        (Reports::NearFace, Some(v)) if !(v.is_finite() && v >= 0.0) => problems.push(format!(
            "radar[{i}].face_offset_m: must be finite and ≥ 0, got {v}"
        )),
        (Reports::Centre, Some(_)) => problems.push(format!(
            "radar[{i}].face_offset_m: only for reports = \"near_face\" (a centre-reporting \
             radar has no offset)"
        )),
        _ => {}
    }
    for (key, v) in [("east_m", radar.east_m), ("north_m", radar.north_m)] {
        if let Some(v) = v
            && !v.is_finite()
        {
            problems.push(format!("radar[{i}].{key}: must be finite, got {v}"));
        }
    }
    if let Some(b) = radar.boresight_deg
        && !(b.is_finite() && (0.0..360.0).contains(&b))
    {
        problems.push(format!(
            "radar[{i}].boresight_deg: must be in [0, 360), got {b}"
        ));
    }
}

/// The problems of run `r`'s `[run.radars]` table against the site's radars.
fn validate_run_radars(problems: &mut Vec<String>, r: usize, run: &Run, radars: &[RadarDecl]) {
    for (name, path) in &run.radars {
        match radars.iter().position(|d| &d.name == name) {
            None => {
                let declared: Vec<&str> = radars.iter().map(|d| d.name.as_str()).collect();
                problems.push(format!(
                    "run[{r}].radars.{name}: no radar {name:?} is declared (declared: {})",
                    declared.join(", ")
                ));
            }
            Some(0) => problems.push(format!(
                "run[{r}].radars.{name}: {name:?} is the first radar; its file is `run[{r}].radar`"
            )),
            Some(_) if is_absolute(path) => problems.push(format!(
                "run[{r}].radars.{name}: must be relative to the dataset folder, got {path:?}"
            )),
            Some(_) => {}
        }
    }
}

/// The problems of run number `r`; `earlier` are the runs before it (for duplicate names).
fn validate_run(problems: &mut Vec<String>, r: usize, run: &Run, earlier: &[Run]) {
    if !is_usable_name(&run.name) {
        problems.push(format!(
            "run[{r}].name: must be non-empty and use only [A-Za-z0-9_-] (it names a folder), \
             got {:?}",
            run.name
        ));
    }
    if let Some(first) = earlier.iter().position(|other| other.name == run.name) {
        problems.push(format!(
            "run[{r}].name: duplicate of run[{first}].name {:?}",
            run.name
        ));
    }
    let files = [
        ("radar", &run.radar, true),
        ("lidar", &run.lidar, false),
        ("cv_gnss", &run.cv_gnss, false),
        ("target_gnss", &run.target_gnss, false),
    ];
    for (key, path, may_be_empty) in files {
        match path.as_deref() {
            Some("") if !may_be_empty => problems.push(format!(
                "run[{r}].{key}: must not be empty (only radar files may be \"\": \"not recorded\")"
            )),
            Some(p) if is_absolute(p) => problems.push(format!(
                "run[{r}].{key}: must be relative to the dataset folder, got {p:?}"
            )),
            _ => {}
        }
    }
    if run.segments.is_empty() {
        problems.push(format!(
            "run[{r}].segment: at least one [[run.segment]] is required"
        ));
    }
    for (s, seg) in run.segments.iter().enumerate() {
        if seg.start_ns >= seg.end_ns {
            problems.push(format!(
                "run[{r}].segment[{s}].end_ns: must be > start_ns ({} <= {})",
                seg.end_ns, seg.start_ns
            ));
            continue;
        }
        let overlapping = run.segments[..s].iter().position(|other| {
            other.start_ns < other.end_ns
                && other.start_ns < seg.end_ns
                && seg.start_ns < other.end_ns
        });
        if let Some(o) = overlapping {
            let other = &run.segments[o];
            problems.push(format!(
                "run[{r}].segment[{s}]: overlaps run[{r}].segment[{o}] ([{}, {}) and [{}, {}))",
                seg.start_ns, seg.end_ns, other.start_ns, other.end_ns
            ));
        }
    }
}

/// Absolute on any platform: a leading `/` or `\`, or a drive letter.
fn is_absolute(path: &str) -> bool {
    let bytes = path.as_bytes();
    path.starts_with('/')
        || path.starts_with('\\')
        || (bytes.len() >= 2 && bytes[0].is_ascii_alphabetic() && bytes[1] == b':')
        || Path::new(path).is_absolute()
}

/// One run's data in the sensors' native frames.
#[derive(Debug, Clone, PartialEq)]
pub struct RunData {
    /// Objects of the `radar` key's file ([`Run::radar_path`]: the first radar's whenever it is
    /// named `radar`, as in every manifest without declarations), or `None` when the run has
    /// none (`radar = ""`). Any radar by name: [`Manifest::load_radar`].
    pub radar: Option<Vec<RadarObject>>,
    /// LiDAR detections on the CV.
    pub lidar: Vec<LidarDetection>,
    /// CV GNSS/INS poses.
    pub cv_gnss: Vec<CvPose>,
    /// Target-vehicle GNSS fixes (the evaluation reference).
    pub target_gnss: Vec<TargetFix>,
    /// For each file read, its path relative to the dataset folder and what the reader skipped.
    pub reports: Vec<(String, ReadReport)>,
}

impl Manifest {
    /// Reads the recording of radar `name` in `run` from the dataset folder `dir`, with the
    /// reader's report: `None` when the run has no recording of it; an error when the site has
    /// no radar of that name or the file cannot be read.
    pub fn load_radar(
        &self,
        dir: &Path,
        run: &Run,
        name: &str,
        mode: Mode,
    ) -> Result<Option<(Vec<RadarObject>, ReadReport)>, ManifestError> {
        self.require_radar(name)?;
        match self.radar_path(run, name) {
            Some(path) => Ok(Some(csvio::read_records::<RadarObject>(
                &dir.join(path),
                mode,
            )?)),
            None => Ok(None),
        }
    }
}

/// Reads the CSV files of `run` from the dataset folder `dir` (the radar file of the `radar`
/// key; see [`RunData::radar`]).
pub fn load_run(dir: &Path, run: &Run, mode: Mode) -> Result<RunData, ManifestError> {
    let mut reports = Vec::new();
    let radar = match run.radar_path() {
        Some(path) => Some(read_one::<RadarObject>(dir, path, mode, &mut reports)?),
        None => None,
    };
    let lidar = read_one::<LidarDetection>(dir, run.lidar_path(), mode, &mut reports)?;
    let cv_gnss = read_one::<CvPose>(dir, run.cv_gnss_path(), mode, &mut reports)?;
    let target_gnss = read_one::<TargetFix>(dir, run.target_gnss_path(), mode, &mut reports)?;
    Ok(RunData {
        radar,
        lidar,
        cv_gnss,
        target_gnss,
        reports,
    })
}

/// Reads `dir/path` and appends its report.
fn read_one<R: Record>(
    dir: &Path,
    path: String,
    mode: Mode,
    reports: &mut Vec<(String, ReadReport)>,
) -> Result<Vec<R>, ManifestError> {
    let (rows, report) = csvio::read_records::<R>(&dir.join(&path), mode)?;
    reports.push((path, report));
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
format = "roadfuse-dataset/1"

[site]
name = "Hervanta intersection"
origin_lat_deg = 61.449_123_456_789
origin_lon_deg = 23.856_987_654_321
origin_alt_m = 152.25
boresight_deg = 247.5

[time]
base = "cv_gnss"
radar_clock = "radar: own clock, t_radar_ns; offset found by calibration"

[[run]]
name = "calib-01"
split = "calibration"

[[run.segment]]
kind = "approach"
start_ns = 1000
end_ns = 2000

[[run.segment]]
kind = "depart"
start_ns = 2000
end_ns = 3000

[[run]]
name = "eval_02"
split = "evaluation"
radar = ""
lidar = "shared/lidar-02.csv"

[[run.segment]]
kind = "depart"
start_ns = -50
end_ns = 50
"#;

    fn example() -> Manifest {
        Manifest::from_toml(EXAMPLE, "dataset.toml").expect("example is valid")
    }

    fn problem_keys(err: ManifestError) -> Vec<String> {
        match err {
            ManifestError::Invalid { problems, .. } => problems
                .iter()
                .map(|p| p.split(": ").next().unwrap_or_default().to_owned())
                .collect(),
            other => panic!("expected Invalid, got {other}"),
        }
    }

    #[test]
    fn example_parses_with_expected_values() {
        let m = example();
        assert_eq!(m.format, FORMAT);
        assert_eq!(m.site.origin_lat_deg, 61.449_123_456_789);
        assert_eq!(m.site.boresight_deg, 247.5);
        assert_eq!(m.runs.len(), 2);
        assert_eq!(m.runs[0].split, Split::Calibration);
        assert_eq!(
            m.runs[0].segments,
            vec![
                Segment {
                    kind: SegmentKind::Approach,
                    start_ns: 1000,
                    end_ns: 2000
                },
                Segment {
                    kind: SegmentKind::Depart,
                    start_ns: 2000,
                    end_ns: 3000
                },
            ]
        );
        assert_eq!(m.runs[1].radar.as_deref(), Some(""));
    }

    #[test]
    fn toml_round_trip_is_equal() {
        let mut m = example();
        // Awkward floats must survive too.
        m.site.origin_lon_deg = -0.0;
        m.site.origin_alt_m = 0.1 + 0.2;
        m.runs[0].target_gnss = Some("elsewhere/target.csv".to_owned());
        let text = m.to_toml();
        let back = Manifest::from_toml(&text, "round-trip").expect("re-parses");
        assert_eq!(back, m);
        assert_eq!(back.site.origin_lon_deg.to_bits(), (-0.0f64).to_bits());
        // Absent paths stay absent instead of becoming defaults.
        assert_eq!(back.runs[0].radar, None);
    }

    #[test]
    fn default_paths() {
        let m = example();
        let calib = &m.runs[0];
        assert_eq!(calib.radar_path().as_deref(), Some("calib-01/radar.csv"));
        assert_eq!(calib.lidar_path(), "calib-01/lidar.csv");
        assert_eq!(calib.cv_gnss_path(), "calib-01/cv_gnss.csv");
        assert_eq!(calib.target_gnss_path(), "calib-01/target_gnss.csv");
        let eval = &m.runs[1];
        assert_eq!(eval.radar_path(), None);
        assert_eq!(eval.lidar_path(), "shared/lidar-02.csv");
        assert_eq!(eval.cv_gnss_path(), "eval_02/cv_gnss.csv");
    }

    #[test]
    fn every_problem_listed_at_once() {
        let mut m = example();
        m.format = "roadfuse-dataset/0".to_owned();
        m.site.origin_lat_deg = 90.5;
        m.site.origin_lon_deg = f64::NAN;
        m.site.origin_alt_m = f64::INFINITY;
        m.site.boresight_deg = 360.0;
        m.runs[0].segments[1].start_ns = 1500; // overlaps segment 0
        m.runs[0].lidar = Some(String::new());
        m.runs[0].cv_gnss = Some("/abs/cv.csv".to_owned());
        m.runs[1].name = "calib-01".to_owned(); // duplicate
        m.runs[1].segments[0].end_ns = -50; // empty interval
        let mut bad_name = m.runs[0].clone();
        bad_name.name = "a/b".to_owned();
        bad_name.segments.clear();
        m.runs.push(bad_name);
        let keys = problem_keys(m.validate("dataset.toml").expect_err("invalid"));
        assert_eq!(
            keys,
            vec![
                "format",
                "site.origin_lat_deg",
                "site.origin_lon_deg",
                "site.origin_alt_m",
                "site.boresight_deg",
                "run[0].lidar",
                "run[0].cv_gnss",
                "run[0].segment[1]",
                "run[1].name",
                "run[1].segment[0].end_ns",
                "run[2].name",
                "run[2].lidar",
                "run[2].cv_gnss",
                "run[2].segment",
            ]
        );
    }

    #[test]
    fn problem_messages_are_specific() {
        let mut m = example();
        m.runs[0].segments[0].end_ns = 900;
        let err = m.validate("d.toml").expect_err("invalid");
        match &err {
            ManifestError::Invalid { path, problems } => {
                assert_eq!(path, "d.toml");
                assert_eq!(
                    problems,
                    &vec!["run[0].segment[0].end_ns: must be > start_ns (900 <= 1000)".to_owned()]
                );
            }
            other => panic!("{other}"),
        }
        assert_eq!(
            err.to_string(),
            "d.toml: invalid dataset manifest:\n  run[0].segment[0].end_ns: must be > start_ns \
             (900 <= 1000)"
        );
    }

    #[test]
    fn no_runs_is_a_problem() {
        let text = EXAMPLE.split("[[run]]").next().unwrap_or_default();
        let err = Manifest::from_toml(text, "d.toml").expect_err("no runs");
        assert_eq!(problem_keys(err), vec!["run"]);
    }

    #[test]
    fn unknown_key_refused_naming_it() {
        for (anchor, replacement, name) in [
            ("[time]", "colour = \"red\"\n[time]", "colour"),
            (
                "split = \"evaluation\"",
                "split = \"evaluation\"\nlidr = \"x.csv\"",
                "lidr",
            ),
            (
                "kind = \"approach\"",
                "kind = \"approach\"\nstart_s = 1",
                "start_s",
            ),
            (
                "name = \"Hervanta intersection\"",
                "name = \"H\"\nheight_m = 3.0",
                "height_m",
            ),
            ("format =", "version = 1\nformat =", "version"),
        ] {
            let text = EXAMPLE.replacen(anchor, replacement, 1);
            let err = Manifest::from_toml(&text, "d.toml").expect_err("unknown key");
            match &err {
                ManifestError::Parse { path, message } => {
                    assert_eq!(path, "d.toml");
                    assert!(
                        message.contains(&format!("unknown field `{name}`")),
                        "{message}"
                    );
                }
                other => panic!("expected Parse, got {other}"),
            }
        }
    }

    #[test]
    fn bad_enum_and_syntax_are_parse_errors() {
        let text = EXAMPLE.replacen("\"calibration\"", "\"training\"", 1);
        assert!(matches!(
            Manifest::from_toml(&text, "d.toml"),
            Err(ManifestError::Parse { .. })
        ));
        assert!(matches!(
            Manifest::from_toml("format = ", "d.toml"),
            Err(ManifestError::Parse { .. })
        ));
    }

    /// The example with two radars declared and per-run files for the second.
    fn two_radar_text() -> String {
        let decls = r#"
[[radar]]
name = "west"
reports = "near_face"
face_offset_m = 2.3

[[radar]]
name = "east-2"
reports = "centre"
east_m = -120.0
north_m = 15.0
boresight_deg = 90.0

[[run]]"#;
        EXAMPLE.replacen("\n[[run]]", decls, 1).replacen(
            "lidar = \"shared/lidar-02.csv\"",
            "lidar = \"shared/lidar-02.csv\"\n\n[run.radars]\neast-2 = \"shared/e2.csv\"",
            1,
        )
    }

    #[test]
    fn a_manifest_without_radars_has_one_centre_radar_named_radar() {
        let m = example();
        assert!(m.radars.is_empty());
        let all = m.radar_decls();
        assert_eq!(all, vec![RadarDecl::implicit()]);
        assert_eq!(all[0].name, "radar");
        // Taken at face value: no hidden near-face shift.
        assert_eq!(all[0].reference(), ReferencePoint::Centre);
        assert_eq!(all[0].reference().offset_m(), 0.0);
        assert_eq!(m.primary_radar(), RadarDecl::implicit());
        let calib = &m.runs[0];
        assert_eq!(
            m.radar_path(calib, "radar").as_deref(),
            Some("calib-01/radar.csv")
        );
        assert_eq!(m.radar_path(&m.runs[1], "radar"), None, "radar = \"\"");
        assert_eq!(m.radar_path(calib, "radar2"), None, "no such radar");
        assert!(matches!(
            m.require_radar("radar2"),
            Err(ManifestError::NoRadar { name, declared }) if name == "radar2" && declared == ["radar"]
        ));
        // The legacy path agrees with the manifest's for the radar named `radar`.
        assert_eq!(calib.radar_path(), m.radar_path(calib, "radar"));
    }

    #[test]
    fn declared_radars_parse_with_their_files() {
        let m = Manifest::from_toml(&two_radar_text(), "d.toml").expect("valid");
        let names: Vec<String> = m.radar_decls().into_iter().map(|r| r.name).collect();
        assert_eq!(names, vec!["west", "east-2"]);
        let west = m.require_radar("west").expect("west");
        assert_eq!(west.reference(), ReferencePoint::NearFace { offset_m: 2.3 });
        assert_eq!(west.position_m(), [0.0, 0.0]);
        let east = m.require_radar("east-2").expect("east");
        assert_eq!(east.reference(), ReferencePoint::Centre);
        assert_eq!(east.position_m(), [-120.0, 15.0]);
        assert_eq!(east.boresight_deg, Some(90.0));
        // No radar named `radar`: the first declared is the primary.
        assert_eq!(m.primary_radar().name, "west");
        // The first radar's file is the run's `radar` key, by default `<run>/<name>.csv`; the
        // others' their `[run.radars]` entry, by default `<run>/<name>.csv`.
        let (calib, eval) = (&m.runs[0], &m.runs[1]);
        assert_eq!(
            m.radar_path(calib, "west").as_deref(),
            Some("calib-01/west.csv")
        );
        assert_eq!(
            m.radar_path(calib, "east-2").as_deref(),
            Some("calib-01/east-2.csv")
        );
        assert_eq!(m.radar_path(eval, "west"), None, "radar = \"\"");
        assert_eq!(
            m.radar_path(eval, "east-2").as_deref(),
            Some("shared/e2.csv")
        );
        // Round trip.
        let back = Manifest::from_toml(&m.to_toml(), "round-trip").expect("re-parses");
        assert_eq!(back, m);
    }

    #[test]
    fn every_radar_problem_listed_at_once() {
        let mut m = Manifest::from_toml(&two_radar_text(), "d.toml").expect("valid");
        m.radars[0].face_offset_m = None; // near_face needs it
        m.radars[1].face_offset_m = Some(1.0); // centre must not have one
        m.radars[1].east_m = Some(f64::NAN);
        m.radars[1].boresight_deg = Some(360.0);
        let mut dup = m.radars[0].clone();
        dup.face_offset_m = Some(-1.0);
        m.radars.push(dup); // duplicate name, negative offset
        let mut bad = m.radars[1].clone();
        bad.name = "a b".to_owned();
        bad.face_offset_m = None;
        bad.east_m = None;
        bad.boresight_deg = None;
        m.radars.push(bad);
        m.runs[0]
            .radars
            .insert("nope".to_owned(), "x.csv".to_owned()); // unknown radar
        m.runs[0]
            .radars
            .insert("west".to_owned(), "w.csv".to_owned()); // the first radar
        m.runs[1]
            .radars
            .insert("east-2".to_owned(), "/abs/e.csv".to_owned()); // absolute
        let keys = problem_keys(m.validate("d.toml").expect_err("invalid"));
        assert_eq!(
            keys,
            vec![
                "radar[0].face_offset_m",
                "radar[1].face_offset_m",
                "radar[1].east_m",
                "radar[1].boresight_deg",
                "radar[2].name",
                "radar[2].face_offset_m",
                "radar[3].name",
                "run[0].radars.nope",
                "run[0].radars.west",
                "run[1].radars.east-2",
            ]
        );
        let err = m.validate("d.toml").expect_err("invalid").to_string();
        assert!(
            err.contains(
                "run[0].radars.nope: no radar \"nope\" is declared (declared: west, east-2"
            ),
            "{err}"
        );
        assert!(
            err.contains("radar[2].name: duplicate of radar[0].name \"west\""),
            "{err}"
        );
    }

    #[test]
    fn radar_keys_are_strict() {
        // An unknown key in a declaration, a bad `reports`, a missing one.
        let text = two_radar_text();
        let err = Manifest::from_toml(
            &text.replacen(
                "reports = \"centre\"",
                "reports = \"centre\"\nheight_m = 6",
                1,
            ),
            "d.toml",
        )
        .expect_err("unknown key");
        assert!(
            err.to_string().contains("unknown field `height_m`"),
            "{err}"
        );
        let err = Manifest::from_toml(&text.replacen("\"centre\"", "\"rear\"", 1), "d.toml")
            .expect_err("bad reports");
        assert!(matches!(err, ManifestError::Parse { .. }), "{err}");
        let err = Manifest::from_toml(&text.replacen("reports = \"centre\"\n", "", 1), "d.toml")
            .expect_err("missing reports");
        assert!(err.to_string().contains("reports"), "{err}");
        // Without declarations, `[run.radars]` can only name the implicit radar, which is the
        // first: its file is `radar`.
        let text = EXAMPLE.replacen(
            "lidar = \"shared/lidar-02.csv\"",
            "lidar = \"shared/lidar-02.csv\"\n\n[run.radars]\nradar = \"r.csv\"\nradar2 = \"r2.csv\"",
            1,
        );
        let keys = problem_keys(Manifest::from_toml(&text, "d.toml").expect_err("invalid"));
        assert_eq!(keys, vec!["run[1].radars.radar", "run[1].radars.radar2"]);
    }

    #[test]
    fn load_and_load_run() {
        let dir =
            std::env::temp_dir().join(format!("roadfuse-manifest-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(matches!(
            Manifest::load(&dir),
            Err(ManifestError::Io { .. })
        ));
        std::fs::create_dir_all(&dir).expect("mkdir");
        std::fs::write(dir.join(MANIFEST_FILE), EXAMPLE).expect("write manifest");
        let m = Manifest::load(&dir).expect("loads");

        let pose = CvPose {
            t_ns: 1000,
            lat_deg: 61.4,
            lon_deg: 23.8,
            alt_m: 150.0,
            heading_deg: 90.0,
            speed_mps: 8.0,
        };
        let fix = TargetFix {
            t_ns: 1000,
            lat_deg: 61.5,
            lon_deg: 23.9,
            alt_m: 151.0,
            vel_east_mps: 1.0,
            vel_north_mps: -2.0,
        };
        let det = LidarDetection {
            t_ns: 1000,
            x_m: 10.0,
            y_m: -1.5,
            yaw_rad: 0.25,
            length_m: 4.5,
            width_m: 1.8,
            confidence: 0.9,
        };
        let obj = RadarObject {
            t_radar_ns: 5,
            object_id: 7,
            lat_deg: 61.5,
            lon_deg: 23.9,
            speed_mps: 8.0,
            heading_deg: 180.0,
        };
        let calib = &m.runs[0];
        let p = |rel: String| dir.join(rel);
        let radar_path = calib.radar_path().expect("has radar");
        csvio::write_records(&p(radar_path), &[obj]).expect("radar");
        csvio::write_records(&p(calib.lidar_path()), &[det]).expect("lidar");
        csvio::write_records(&p(calib.cv_gnss_path()), &[pose]).expect("cv");
        csvio::write_records(&p(calib.target_gnss_path()), &[fix]).expect("target");

        let data = load_run(&dir, calib, Mode::Strict).expect("loads run");
        assert_eq!(data.radar, Some(vec![obj]));
        assert_eq!(data.lidar, vec![det]);
        assert_eq!(data.cv_gnss, vec![pose]);
        assert_eq!(data.target_gnss, vec![fix]);
        let files: Vec<&str> = data.reports.iter().map(|(f, _)| f.as_str()).collect();
        assert_eq!(
            files,
            vec![
                "calib-01/radar.csv",
                "calib-01/lidar.csv",
                "calib-01/cv_gnss.csv",
                "calib-01/target_gnss.csv"
            ]
        );

        // Run 2 has no radar; its lidar file lives elsewhere and is missing at first.
        let eval = &m.runs[1];
        assert!(matches!(
            load_run(&dir, eval, Mode::Lenient),
            Err(ManifestError::Csv(CsvError::Io { .. }))
        ));
        csvio::write_records(&p(eval.lidar_path()), &[det]).expect("lidar");
        csvio::write_records(&p(eval.cv_gnss_path()), &[pose]).expect("cv");
        csvio::write_records(&p(eval.target_gnss_path()), &[fix]).expect("target");
        let data = load_run(&dir, eval, Mode::Lenient).expect("loads run");
        assert_eq!(data.radar, None);
        assert_eq!(data.reports.len(), 3);

        // Any radar by name.
        let (rows, _) = m
            .load_radar(&dir, calib, "radar", Mode::Strict)
            .expect("reads")
            .expect("recorded");
        assert_eq!(rows, vec![obj]);
        assert!(matches!(
            m.load_radar(&dir, eval, "radar", Mode::Strict),
            Ok(None)
        ));
        assert!(matches!(
            m.load_radar(&dir, calib, "radar2", Mode::Strict),
            Err(ManifestError::NoRadar { .. })
        ));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
