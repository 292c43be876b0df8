//! `roadfuse dataset check`: reads a whole dataset folder the way the experiments will and
//! reports every problem at once (the manifest, each run's recordings row by row, the ground
//! truth where there is one), with a summary of what the dataset holds. The experiments read
//! strictly and stop at the first bad row; this reads leniently so that one pass lists them all.

use std::path::Path;

use serde::Serialize;

use crate::csvio::{self, Mode, ReadReport};
use crate::manifest::{Manifest, ManifestError, SegmentKind, Split};
use crate::records::{CvPose, LidarDetection, RadarObject, Record, TargetFix};
use crate::truth::SceneTruth;

/// One recording file of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileCheck {
    /// What it holds: `radar <name>`, `lidar`, `cv_gnss` or `target_gnss`.
    pub role: String,
    /// Its path relative to the dataset folder.
    pub path: String,
    /// Data rows accepted.
    pub rows: u64,
    /// Data rows rejected (the experiments would stop at the first).
    pub bad_rows: u64,
    /// The file's problems: why it cannot be read, or its first rejected rows (`path:line:
    /// field: what`).
    pub problems: Vec<String>,
}

/// One run of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunCheck {
    /// The run's name.
    pub name: String,
    /// Its split.
    pub split: Split,
    /// Its approach and depart segments.
    pub segments: [usize; 2],
    /// Their total length, s.
    pub segment_s: f64,
    /// Its recording files.
    pub files: Vec<FileCheck>,
    /// Whether it has scene ground truth (`truth/<run>/vehicles.csv`).
    pub truth: bool,
    /// Problems of the run beyond its files (its ground truth).
    pub problems: Vec<String>,
}

/// What a dataset holds and everything wrong with it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetCheck {
    /// The site's name.
    pub site: String,
    /// The site's radars, in order.
    pub radars: Vec<String>,
    /// Every run, in manifest order.
    pub runs: Vec<RunCheck>,
}

impl DatasetCheck {
    /// Every problem, each naming its run and file, in manifest order.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        for r in &self.runs {
            for f in &r.files {
                out.extend(f.problems.iter().map(|p| format!("run {}: {p}", r.name)));
                let listed = f.problems.len() as u64;
                if f.bad_rows > listed {
                    out.push(format!(
                        "run {}: {}: {} more bad rows",
                        r.name,
                        f.path,
                        f.bad_rows - listed
                    ));
                }
            }
            out.extend(r.problems.iter().map(|p| format!("run {}: {p}", r.name)));
        }
        if !self.runs.iter().any(|r| r.split == Split::Evaluation) {
            out.push("no run is in the evaluation split: eval, ablate and report need one".into());
        }
        out
    }

    /// Runs of `split`.
    pub fn runs_of(&self, split: Split) -> usize {
        self.runs.iter().filter(|r| r.split == split).count()
    }
}

/// Checks the dataset folder `dir`: an error only when its manifest cannot be read or is
/// invalid (the manifest's own validation lists every problem); everything else is in the
/// returned check.
pub fn check(dir: &Path) -> Result<DatasetCheck, ManifestError> {
    let manifest = Manifest::load(dir)?;
    let radars: Vec<String> = manifest
        .radar_decls()
        .iter()
        .map(|r| r.name.clone())
        .collect();
    let runs = manifest
        .runs
        .iter()
        .map(|run| {
            let mut files = Vec::new();
            for name in &radars {
                if let Some(path) = manifest.radar_path(run, name) {
                    let role = match radars.len() {
                        1 => "radar".to_owned(),
                        _ => format!("radar {name}"),
                    };
                    files.push(file::<RadarObject>(dir, role, path));
                }
            }
            files.push(file::<LidarDetection>(
                dir,
                "lidar".into(),
                run.lidar_path(),
            ));
            files.push(file::<CvPose>(dir, "cv_gnss".into(), run.cv_gnss_path()));
            files.push(file::<TargetFix>(
                dir,
                "target_gnss".into(),
                run.target_gnss_path(),
            ));
            let (truth, problems) = match SceneTruth::load(dir, &run.name) {
                Ok(t) => (t.is_some(), Vec::new()),
                Err(e) => (false, vec![format!("ground truth: {e}")]),
            };
            let count = |k: SegmentKind| run.segments.iter().filter(|s| s.kind == k).count();
            RunCheck {
                name: run.name.clone(),
                split: run.split,
                segments: [count(SegmentKind::Approach), count(SegmentKind::Depart)],
                segment_s: run
                    .segments
                    .iter()
                    .map(|s| (s.end_ns - s.start_ns) as f64 * 1e-9)
                    .sum(),
                files,
                truth,
                problems,
            }
        })
        .collect();
    Ok(DatasetCheck {
        site: manifest.site.name.clone(),
        radars,
        runs,
    })
}

/// Reads one file leniently and lists its problems.
fn file<R: Record>(dir: &Path, role: String, path: String) -> FileCheck {
    match csvio::read_records::<R>(&dir.join(&path), Mode::Lenient) {
        Ok((_, report)) => from_report(role, path, &report),
        Err(e) => FileCheck {
            role,
            path,
            rows: 0,
            bad_rows: 0,
            problems: vec![e.to_string()],
        },
    }
}

fn from_report(role: String, path: String, report: &ReadReport) -> FileCheck {
    FileCheck {
        role,
        path,
        rows: report.rows_read,
        bad_rows: report.rows_skipped,
        problems: report
            .first_errors
            .iter()
            .map(ToString::to_string)
            .collect(),
    }
}
