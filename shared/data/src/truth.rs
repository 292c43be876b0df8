//! The optional ground truth of the scene (`docs/dataset-format.md`, "Ground truth"): every
//! vehicle's position over time, `truth/<run>/vehicles.csv`, and which vehicles each sensor had
//! in its coverage at each of its frames, `truth/<run>/<sensor>_opportunities.csv`. Only the
//! whole-scene evaluator reads it; trackers and calibration never do. The simulator writes both
//! files; any dataset with ground truth (annotated recordings, another simulator) can.
//!
//! This module owns reading the files (by column name: the columns it needs must be there, any
//! other column is ignored; every problem is listed at once, each naming its file and line) and
//! two questions asked at a step time t:
//! - where a vehicle is: its row at t, or the linear interpolation between its rows on either
//!   side of t when they are at most [`MAX_GAP_NS`] apart (never across a longer gap, never
//!   extrapolated);
//! - whether it counts: it has an opportunity row of any sensor in (t − window, t] (the window
//!   is the step), occluded or not, since a hidden vehicle in range is one a tracker should
//!   still hold. A run without opportunity files counts every vehicle.

use std::collections::BTreeMap;
use std::path::Path;

/// The truth folder of a dataset.
pub const TRUTH_DIR: &str = "truth";
/// Every vehicle's position over time, in `truth/<run>/`.
pub const VEHICLES_FILE: &str = "vehicles.csv";
/// Suffix of a sensor's coverage file: `truth/<run>/<sensor><OPPORTUNITIES_SUFFIX>`.
pub const OPPORTUNITIES_SUFFIX: &str = "_opportunities.csv";
/// Largest gap between two rows of one vehicle that its position is interpolated across, ns.
pub const MAX_GAP_NS: i64 = 200_000_000;
/// Most problems listed one by one in a [`TruthError::Invalid`]; the rest are counted.
pub const MAX_LISTED_PROBLEMS: usize = 50;

/// Why the ground truth of a run could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TruthError {
    /// A file or folder exists but could not be read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// File concerned.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A file breaks the rules; every problem is listed, each naming its line and field.
    #[error("{path}: invalid ground truth ({} problem(s)):\n  {}", problems.len(), problems.join("\n  "))]
    Invalid {
        /// File concerned.
        path: String,
        /// Every problem, e.g. ``"line 7: field `east_m`: must be finite, got NaN"``.
        problems: Vec<String>,
    },
}

/// One position of a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthSample {
    /// Time on the common time base, ns.
    pub t_ns: i64,
    /// Centre east in the site ENU frame, m.
    pub east_m: f64,
    /// Centre north, m.
    pub north_m: f64,
}

/// One vehicle's ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthVehicle {
    /// Vehicle id.
    pub id: u64,
    /// Its role (0 background, 1 the target, 2 the CV; 0 when the file has no `role` column).
    pub role: u8,
    /// Its positions in time order (distinct times).
    pub samples: Vec<TruthSample>,
}

impl TruthVehicle {
    /// Its position at `t_ns`: the row at that time, or interpolated linearly between the rows
    /// around it when they are at most [`MAX_GAP_NS`] apart; `None` outside its rows or across a
    /// longer gap.
    pub fn position_at(&self, t_ns: i64) -> Option<(f64, f64)> {
        let s = &self.samples;
        let i = s.partition_point(|p| p.t_ns < t_ns);
        let b = s.get(i)?;
        if b.t_ns == t_ns {
            return Some((b.east_m, b.north_m));
        }
        let a = s.get(i.checked_sub(1)?)?;
        if b.t_ns - a.t_ns > MAX_GAP_NS {
            return None;
        }
        let w = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
        Some((
            a.east_m + w * (b.east_m - a.east_m),
            a.north_m + w * (b.north_m - a.north_m),
        ))
    }
}

/// A run's ground truth.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneTruth {
    /// Every vehicle, by id.
    pub vehicles: Vec<TruthVehicle>,
    /// Per vehicle (same order): the sorted, distinct frame times at which some sensor had it in
    /// its coverage; `None` when the run has no opportunity file (every vehicle counts).
    pub coverage: Option<Vec<Vec<i64>>>,
    /// The opportunity files read, relative to the dataset folder.
    pub opportunity_files: Vec<String>,
    /// Per vehicle (same order): the sorted, distinct frame times at which some sensor detected
    /// it (opportunity rows with `detected` = 1); `None` when no opportunity file has a
    /// `detected` column.
    pub detections: Option<Vec<Vec<i64>>>,
}

/// Whether vehicle `index` has a time in `(t_ns − window_ns, t_ns]` in `per_vehicle` (sorted
/// times per vehicle); always without the information (`None`).
fn any_in_window(
    per_vehicle: Option<&[Vec<i64>]>,
    index: usize,
    t_ns: i64,
    window_ns: i64,
) -> bool {
    let Some(per_vehicle) = per_vehicle else {
        return true;
    };
    let Some(times) = per_vehicle.get(index) else {
        return false;
    };
    let i = times.partition_point(|&t| t <= t_ns - window_ns);
    times.get(i).is_some_and(|&t| t <= t_ns)
}

/// One row of `vehicles.csv`, as read: (time, vehicle, role, east, north) and its line.
type VehicleRow = (i64, u64, u8, f64, f64);

impl SceneTruth {
    /// The run's ground truth from the dataset folder: `None` when it has no
    /// `truth/<run>/vehicles.csv` (the dataset has no scene truth: no scene metrics).
    pub fn load(dataset: &Path, run: &str) -> Result<Option<Self>, TruthError> {
        let dir = dataset.join(TRUTH_DIR).join(run);
        let path = dir.join(VEHICLES_FILE);
        let Some(text) = read_optional(&path)? else {
            return Ok(None);
        };
        let rows = parse_vehicles(&text, &path.display().to_string())?;
        let mut names = Vec::new();
        let entries = std::fs::read_dir(&dir).map_err(|e| TruthError::Io {
            path: dir.display().to_string(),
            message: e.to_string(),
        })?;
        for entry in entries {
            let entry = entry.map_err(|e| TruthError::Io {
                path: dir.display().to_string(),
                message: e.to_string(),
            })?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.ends_with(OPPORTUNITIES_SUFFIX) && name.len() > OPPORTUNITIES_SUFFIX.len() {
                names.push(name);
            }
        }
        names.sort();
        let mut opportunities = Vec::new();
        let mut detected = Vec::new();
        let mut with_detected = false;
        let mut files = Vec::new();
        for name in &names {
            let p = dir.join(name);
            let text = read_optional(&p)?.unwrap_or_default();
            let rows = parse_opportunities(&text, &p.display().to_string())?;
            with_detected |= rows.iter().any(|r| r.2.is_some());
            opportunities.extend(rows.iter().map(|&(t, id, _)| (t, id)));
            detected.extend(
                rows.iter()
                    .filter(|r| r.2 == Some(true))
                    .map(|&(t, id, _)| (t, id)),
            );
            files.push(format!("{TRUTH_DIR}/{run}/{name}"));
        }
        let mut truth = Self::from_rows(
            &rows,
            (!names.is_empty()).then_some(opportunities.as_slice()),
        )
        .map_err(|problems| TruthError::Invalid {
            path: path.display().to_string(),
            problems,
        })?;
        truth.opportunity_files = files;
        if with_detected {
            truth.detections = Some(truth.times_per_vehicle(&detected));
        }
        Ok(Some(truth))
    }

    /// The truth of `rows` (time, vehicle, role, east, north; any order) and the coverage of
    /// `opportunities` (time, vehicle; `None`: no coverage information, every vehicle counts).
    /// Opportunities of a vehicle without rows are ignored (it cannot be placed). Two rows of
    /// one vehicle at the same time, or with different roles, are an error (every one listed).
    pub fn from_rows(
        rows: &[VehicleRow],
        opportunities: Option<&[(i64, u64)]>,
    ) -> Result<Self, Vec<String>> {
        let mut by_id: BTreeMap<u64, TruthVehicle> = BTreeMap::new();
        let mut problems = Vec::new();
        for &(t_ns, id, role, east_m, north_m) in rows {
            let v = by_id.entry(id).or_insert_with(|| TruthVehicle {
                id,
                role,
                samples: Vec::new(),
            });
            if v.role != role && problems.len() < MAX_LISTED_PROBLEMS {
                problems.push(format!(
                    "vehicle {id}: role {role} at t_ns {t_ns}, {} before",
                    v.role
                ));
            }
            v.samples.push(TruthSample {
                t_ns,
                east_m,
                north_m,
            });
        }
        for v in by_id.values_mut() {
            v.samples.sort_by_key(|s| s.t_ns);
            for w in v.samples.windows(2) {
                if w[0].t_ns == w[1].t_ns && problems.len() < MAX_LISTED_PROBLEMS {
                    problems.push(format!("vehicle {}: two rows at t_ns {}", v.id, w[0].t_ns));
                }
            }
        }
        if !problems.is_empty() {
            return Err(problems);
        }
        let vehicles: Vec<TruthVehicle> = by_id.into_values().collect();
        let mut truth = Self {
            vehicles,
            coverage: None,
            opportunity_files: Vec::new(),
            detections: None,
        };
        truth.coverage = opportunities.map(|opp| truth.times_per_vehicle(opp));
        Ok(truth)
    }

    /// The sorted, distinct times of `rows` (time, vehicle) per vehicle, in vehicle order;
    /// rows of a vehicle without truth rows are ignored.
    fn times_per_vehicle(&self, rows: &[(i64, u64)]) -> Vec<Vec<i64>> {
        let mut per = vec![Vec::new(); self.vehicles.len()];
        for &(t, id) in rows {
            if let Ok(i) = self.vehicles.binary_search_by_key(&id, |v| v.id) {
                per[i].push(t);
            }
        }
        for c in &mut per {
            c.sort_unstable();
            c.dedup();
        }
        per
    }

    /// Whether some sensor detected vehicle `index` in `(t_ns − within_ns, t_ns]`: the
    /// "trackable" rule of [`Self::objects_at`]. Without detection information, always.
    pub fn seen(&self, index: usize, t_ns: i64, within_ns: i64) -> bool {
        any_in_window(self.detections.as_deref(), index, t_ns, within_ns)
    }

    /// Whether vehicle `index` counts at `t_ns`: an opportunity in `(t_ns − window_ns, t_ns]`
    /// (always, without coverage information).
    pub fn covered(&self, index: usize, t_ns: i64, window_ns: i64) -> bool {
        any_in_window(self.coverage.as_deref(), index, t_ns, window_ns)
    }

    /// Every vehicle that counts at `t_ns` and can be placed there, as (id, east, north), into
    /// `out`, and every other vehicle that can be placed there into `ignored` (both cleared
    /// first, in id order). With `seen_within_ns`, a covered vehicle counts only when some
    /// sensor also detected it within that time (the nuScenes-style "trackable" filter: a
    /// vehicle no sensor has reported for that long is not one a tracker can be blamed for
    /// missing). The scorer neither asks for the `ignored` vehicles nor blames a track that
    /// follows one (a "don't care" object, as KITTI and MOTChallenge score them).
    pub fn objects_at(
        &self,
        t_ns: i64,
        window_ns: i64,
        seen_within_ns: Option<i64>,
        out: &mut Vec<(u64, f64, f64)>,
        ignored: &mut Vec<(u64, f64, f64)>,
    ) {
        out.clear();
        ignored.clear();
        for (i, v) in self.vehicles.iter().enumerate() {
            let Some((e, n)) = v.position_at(t_ns) else {
                continue;
            };
            let counts = self.covered(i, t_ns, window_ns)
                && seen_within_ns.is_none_or(|w| self.seen(i, t_ns, w));
            if counts { &mut *out } else { &mut *ignored }.push((v.id, e, n));
        }
    }

    /// The vehicles of one role (e.g. 1, the target).
    pub fn with_role(&self, role: u8) -> impl Iterator<Item = &TruthVehicle> {
        self.vehicles.iter().filter(move |v| v.role == role)
    }
}

/// The file's bytes, `None` when it does not exist.
fn read_optional(path: &Path) -> Result<Option<Vec<u8>>, TruthError> {
    match std::fs::read(path) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(TruthError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        }),
    }
}

/// A column of a truth file: its name and whether it must be present.
struct Column {
    name: &'static str,
    required: bool,
}

/// Reads the rows of CSV `text`: the header must hold every required column of `columns` once
/// (any other column is ignored); `row(fields, line, problems)` parses one data row whose
/// `fields[c]` is column `c`'s text (`None` for an absent optional column).
fn parse_csv<T>(
    text: &[u8],
    origin: &str,
    columns: &[Column],
    mut row: impl FnMut(&[Option<&str>], u64, &mut Vec<String>) -> Option<T>,
) -> Result<Vec<T>, TruthError> {
    let invalid = |problems: Vec<String>| TruthError::Invalid {
        path: origin.to_owned(),
        problems,
    };
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(text);
    let mut records = reader.records();
    let header = match records.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(invalid(vec![format!("line 1: {e}")])),
        None => {
            return Err(invalid(vec![
                "line 1: empty file, expected a header".to_owned(),
            ]));
        }
    };
    let mut problems = Vec::new();
    let mut index: Vec<Option<usize>> = vec![None; columns.len()];
    for (i, name) in header.iter().enumerate() {
        let name = if i == 0 {
            name.trim_start_matches('\u{feff}')
        } else {
            name
        };
        if let Some(c) = columns.iter().position(|c| c.name == name) {
            if index[c].is_some() {
                problems.push(format!("line 1: column `{name}` appears twice"));
            }
            index[c] = Some(i);
        }
    }
    for (c, col) in columns.iter().enumerate() {
        if col.required && index[c].is_none() {
            problems.push(format!("line 1: missing column `{}`", col.name));
        }
    }
    if !problems.is_empty() {
        return Err(invalid(problems));
    }
    let width = header.len();
    let mut out = Vec::new();
    let mut extra = 0usize;
    let mut bad = Vec::new();
    for record in records {
        bad.clear();
        match record {
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line());
                bad.push(format!("line {line}: {e}"));
            }
            Ok(r) => {
                let line = r.position().map_or(0, |p| p.line());
                if r.len() == 1 && r.get(0).is_some_and(str::is_empty) {
                    continue;
                }
                if r.len() != width {
                    bad.push(format!(
                        "line {line}: {} field(s), expected {width}",
                        r.len()
                    ));
                } else {
                    let fields: Vec<Option<&str>> =
                        index.iter().map(|i| i.and_then(|i| r.get(i))).collect();
                    if let Some(v) = row(&fields, line, &mut bad) {
                        out.push(v);
                    }
                }
            }
        }
        if bad.is_empty() {
            continue;
        }
        if problems.len() < MAX_LISTED_PROBLEMS {
            problems.append(&mut bad);
        } else {
            extra += 1;
        }
    }
    if extra > 0 {
        problems.push(format!("… and {extra} more row(s) with problems"));
    }
    if problems.is_empty() {
        Ok(out)
    } else {
        Err(invalid(problems))
    }
}

/// Parses field `text` of column `name` on `line` as a `T`, or records why not.
fn field<T: std::str::FromStr>(
    text: Option<&str>,
    name: &str,
    what: &str,
    line: u64,
    problems: &mut Vec<String>,
) -> Option<T> {
    let text = text.unwrap_or_default();
    match text.parse::<T>() {
        Ok(v) => Some(v),
        Err(_) => {
            problems.push(format!(
                "line {line}: field `{name}`: {text:?} is not {what}"
            ));
            None
        }
    }
}

/// A finite float field.
fn finite(text: Option<&str>, name: &str, line: u64, problems: &mut Vec<String>) -> Option<f64> {
    let v = field::<f64>(text, name, "a number", line, problems)?;
    if v.is_finite() {
        Some(v)
    } else {
        problems.push(format!(
            "line {line}: field `{name}`: must be finite, got {v}"
        ));
        None
    }
}

/// The rows of a `vehicles.csv` (columns `t_ns`, `vehicle_id`, `east_m`, `north_m`, optional
/// `role`; others ignored).
pub fn parse_vehicles(text: &[u8], origin: &str) -> Result<Vec<VehicleRow>, TruthError> {
    const COLUMNS: [Column; 5] = [
        Column {
            name: "t_ns",
            required: true,
        },
        Column {
            name: "vehicle_id",
            required: true,
        },
        Column {
            name: "role",
            required: false,
        },
        Column {
            name: "east_m",
            required: true,
        },
        Column {
            name: "north_m",
            required: true,
        },
    ];
    parse_csv(text, origin, &COLUMNS, |f, line, p| {
        let t = field::<i64>(f[0], "t_ns", "an integer (ns)", line, p);
        let id = field::<u64>(f[1], "vehicle_id", "a vehicle id (integer ≥ 0)", line, p);
        let role = match f[2] {
            Some(text) => field::<u8>(Some(text), "role", "a role (0..=255)", line, p),
            None => Some(0),
        };
        let e = finite(f[3], "east_m", line, p);
        let n = finite(f[4], "north_m", line, p);
        Some((t?, id?, role?, e?, n?))
    })
}

/// The rows of a `<sensor>_opportunities.csv`: (time, vehicle, detected) from the columns
/// `t_ns`, `vehicle_id` and the optional `detected` (0 or 1; `None` without the column); others
/// ignored.
pub fn parse_opportunities(
    text: &[u8],
    origin: &str,
) -> Result<Vec<(i64, u64, Option<bool>)>, TruthError> {
    const COLUMNS: [Column; 3] = [
        Column {
            name: "t_ns",
            required: true,
        },
        Column {
            name: "vehicle_id",
            required: true,
        },
        Column {
            name: "detected",
            required: false,
        },
    ];
    parse_csv(text, origin, &COLUMNS, |f, line, p| {
        let t = field::<i64>(f[0], "t_ns", "an integer (ns)", line, p);
        let id = field::<u64>(f[1], "vehicle_id", "a vehicle id (integer ≥ 0)", line, p);
        let detected = match f[2] {
            Some(text) => match field::<u8>(Some(text), "detected", "0 or 1", line, p) {
                Some(0) => Some(Some(false)),
                Some(1) => Some(Some(true)),
                Some(other) => {
                    p.push(format!(
                        "line {line}: field `detected`: {other} is not 0 or 1"
                    ));
                    None
                }
                None => None,
            },
            None => Some(None),
        };
        Some((t?, id?, detected?))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problems(e: TruthError) -> Vec<String> {
        match e {
            TruthError::Invalid { problems, .. } => problems,
            other => panic!("expected Invalid, got {other:?}"),
        }
    }

    #[test]
    fn vehicles_are_read_by_column_name_with_extra_columns_ignored() {
        let text = b"north_m,t_ns,speed_mps,vehicle_id,east_m,role\n\
                     2.5,100,9.0,7,1.5,1\n\
                     3.5,200,9.0,7,2.5,1\n";
        let rows = parse_vehicles(text, "v.csv").expect("reads");
        assert_eq!(rows, vec![(100, 7, 1, 1.5, 2.5), (200, 7, 1, 2.5, 3.5)]);
        // Without a role column every role is 0.
        let rows =
            parse_vehicles(b"t_ns,vehicle_id,east_m,north_m\n5,1,0,0\n", "v.csv").expect("reads");
        assert_eq!(rows, vec![(5, 1, 0, 0.0, 0.0)]);
    }

    #[test]
    fn every_bad_row_is_named_by_file_line_and_field() {
        let text = b"t_ns,vehicle_id,east_m,north_m\n\
                     100,1,NaN,0\n\
                     200,x,1,inf\n\
                     300,1,1\n\
                     400,2,1,1\n";
        let e = parse_vehicles(text, "truth/run01/vehicles.csv").expect_err("bad rows");
        assert!(
            e.to_string().starts_with("truth/run01/vehicles.csv:"),
            "{e}"
        );
        let p = problems(e);
        assert_eq!(
            p,
            vec![
                "line 2: field `east_m`: must be finite, got NaN",
                "line 3: field `vehicle_id`: \"x\" is not a vehicle id (integer ≥ 0)",
                "line 3: field `north_m`: must be finite, got inf",
                "line 4: 3 field(s), expected 4",
            ]
        );
        let e = parse_vehicles(b"t_ns,east_m,t_ns\n", "v.csv").expect_err("bad header");
        assert_eq!(
            problems(e),
            vec![
                "line 1: column `t_ns` appears twice",
                "line 1: missing column `vehicle_id`",
                "line 1: missing column `north_m`",
            ]
        );
        assert!(parse_opportunities(b"", "o.csv").is_err());
        let e = parse_opportunities(b"t_ns,vehicle_id,range_m\n1,-3,2\n", "o.csv").expect_err("id");
        assert!(problems(e)[0].starts_with("line 2: field `vehicle_id`"));
    }

    fn truth(opportunities: Option<Vec<(i64, u64)>>) -> SceneTruth {
        // Vehicle 1: rows at 0, 100 ms, 200 ms, then a 300 ms gap to 500 ms. Vehicle 2: one row
        // at 100 ms. Rows out of order on purpose.
        let rows = [
            (200_000_000, 1, 0, 2.0, 0.0),
            (0, 1, 0, 0.0, 0.0),
            (100_000_000, 1, 0, 1.0, 10.0),
            (500_000_000, 1, 0, 5.0, 0.0),
            (100_000_000, 2, 1, 7.0, 7.0),
        ];
        SceneTruth::from_rows(&rows, opportunities.as_deref()).expect("valid rows")
    }

    #[test]
    fn positions_at_rows_between_them_and_not_across_long_gaps() {
        let t = truth(None);
        let v = &t.vehicles[0];
        assert_eq!(v.position_at(100_000_000), Some((1.0, 10.0)));
        // A quarter of the way from 100 ms to 200 ms.
        let (e, n) = v.position_at(125_000_000).expect("interpolated");
        assert!((e - 1.25).abs() < 1e-12 && (n - 7.5).abs() < 1e-12);
        assert_eq!(v.position_at(300_000_000), None, "300 ms gap");
        assert_eq!(v.position_at(-1), None);
        assert_eq!(v.position_at(500_000_001), None);
        assert_eq!(t.with_role(1).map(|v| v.id).collect::<Vec<_>>(), [2]);
    }

    #[test]
    fn a_vehicle_counts_with_an_opportunity_in_the_window_or_without_coverage_files() {
        let step = 100_000_000;
        let (mut out, mut ignored) = (Vec::new(), Vec::new());
        // No opportunity files: both vehicles wherever they can be placed.
        truth(None).objects_at(100_000_000, step, None, &mut out, &mut ignored);
        assert_eq!(out, vec![(1, 1.0, 10.0), (2, 7.0, 7.0)]);
        assert!(ignored.is_empty());
        // Vehicle 1 seen at 150 ms (of some sensor), vehicle 2 never; 99 is an unknown vehicle.
        let t = truth(Some(vec![(150_000_000, 1), (150_000_000, 99)]));
        t.objects_at(200_000_000, step, None, &mut out, &mut ignored);
        assert_eq!(out, vec![(1, 2.0, 0.0)], "150 ms is in (100, 200]");
        assert!(
            ignored.is_empty(),
            "vehicle 2 has no row at 200 ms: {ignored:?}"
        );
        t.objects_at(250_000_000, step, None, &mut out, &mut ignored);
        assert!(out.is_empty(), "150 ms is not in (150, 250]: {out:?}");
        t.objects_at(100_000_000, step, None, &mut out, &mut ignored);
        assert!(out.is_empty(), "150 ms is after 100 ms");
        assert_eq!(
            ignored,
            vec![(1, 1.0, 10.0), (2, 7.0, 7.0)],
            "present but uncovered: don't care"
        );
        assert!(t.covered(0, 150_000_000, step) && !t.covered(1, 150_000_000, step));
    }

    #[test]
    fn the_seen_rule_keeps_a_covered_vehicle_only_while_a_sensor_detected_it_recently() {
        let step = 100_000_000;
        let (mut out, mut ignored) = (Vec::new(), Vec::new());
        // Both vehicles covered at 100 ms; vehicle 1 detected at 60 ms only, vehicle 2 never.
        let mut t = truth(Some(vec![(100_000_000, 1), (100_000_000, 2)]));
        let both = vec![(1, 1.0, 10.0), (2, 7.0, 7.0)];
        t.objects_at(100_000_000, step, Some(50_000_000), &mut out, &mut ignored);
        assert_eq!(out, both, "no detection information: every covered vehicle");
        t.detections = Some(t.times_per_vehicle(&[(60_000_000, 1)]));
        t.objects_at(100_000_000, step, Some(50_000_000), &mut out, &mut ignored);
        assert_eq!(out, vec![(1, 1.0, 10.0)], "60 ms is in (50, 100]");
        assert_eq!(ignored, vec![(2, 7.0, 7.0)], "covered, never seen");
        t.objects_at(100_000_000, step, Some(40_000_000), &mut out, &mut ignored);
        assert!(out.is_empty(), "60 ms is not in (60, 100]: {out:?}");
        assert_eq!(ignored, both);
        t.objects_at(100_000_000, step, None, &mut out, &mut ignored);
        assert_eq!(out, both, "without the rule, seen or not");
    }

    #[test]
    fn the_detected_column_is_optional_and_checked() {
        let rows = parse_opportunities(b"t_ns,vehicle_id,detected\n1,2,1\n3,4,0\n", "o.csv")
            .expect("valid");
        assert_eq!(rows, vec![(1, 2, Some(true)), (3, 4, Some(false))]);
        let rows = parse_opportunities(b"vehicle_id,t_ns\n2,1\n", "o.csv").expect("valid");
        assert_eq!(rows, vec![(1, 2, None)]);
        let e = parse_opportunities(b"t_ns,vehicle_id,detected\n1,2,1\n3,4,7\n", "o.csv")
            .expect_err("7");
        let p = problems(e);
        assert!(
            p.iter()
                .any(|m| m.contains("line 3") && m.contains("detected")),
            "{p:?}"
        );
    }

    #[test]
    fn duplicated_times_and_changing_roles_are_refused() {
        let rows = [
            (0, 1, 0, 0.0, 0.0),
            (0, 1, 0, 1.0, 0.0),
            (5, 1, 2, 1.0, 0.0),
        ];
        let p = SceneTruth::from_rows(&rows, None).expect_err("bad rows");
        assert_eq!(
            p,
            vec![
                "vehicle 1: role 2 at t_ns 5, 0 before",
                "vehicle 1: two rows at t_ns 0"
            ]
        );
    }

    #[test]
    fn a_run_without_truth_has_none_and_a_run_with_it_reads_every_sensor() {
        let dir = std::env::temp_dir().join(format!("roadfuse-truth-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(SceneTruth::load(&dir, "run01"), Ok(None));
        let run = dir.join(TRUTH_DIR).join("run01");
        std::fs::create_dir_all(&run).expect("mkdir");
        std::fs::write(
            run.join(VEHICLES_FILE),
            "t_ns,vehicle_id,role,east_m,north_m\n0,1,0,0,0\n0,2,0,5,5\n",
        )
        .expect("write");
        std::fs::write(
            run.join("radar_opportunities.csv"),
            "t_ns,vehicle_id\n0,1\n",
        )
        .expect("write");
        std::fs::write(
            run.join("lidar_opportunities.csv"),
            "t_ns,vehicle_id\n0,2\n",
        )
        .expect("write");
        std::fs::write(run.join("radar_labels.csv"), "t_ns,vehicle_id\n0,3\n").expect("write");
        let t = SceneTruth::load(&dir, "run01")
            .expect("reads")
            .expect("has truth");
        assert_eq!(
            t.opportunity_files,
            [
                "truth/run01/lidar_opportunities.csv",
                "truth/run01/radar_opportunities.csv"
            ]
        );
        let (mut out, mut ignored) = (Vec::new(), Vec::new());
        t.objects_at(0, 100, None, &mut out, &mut ignored);
        assert_eq!(out.len(), 2, "each covered by one sensor: {out:?}");
        std::fs::write(
            run.join("lidar_opportunities.csv"),
            "t_ns,vehicle_id\n0,inf\n",
        )
        .expect("write");
        let e = SceneTruth::load(&dir, "run01").expect_err("bad file");
        assert!(e.to_string().contains("lidar_opportunities.csv"), "{e}");
        assert!(e.to_string().contains("line 2"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
