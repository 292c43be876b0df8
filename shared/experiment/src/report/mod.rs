//! Every experiment of the paper's Results on one dataset, written to a folder as `report.md`
//! (every table, beside the paper's values where the paper has one), one JSON file per table,
//! and figures (each a PNG with the same figure as SVG next to it):
//!
//! - `calibration`: θ estimated from the calibration runs (used for everything after it);
//! - `tune`: the grid search of every method on the calibration runs, at the full LiDAR rate
//!   and at 1 Hz (skipped without [`Section::Tune`]: the configuration's tunes are used);
//! - `eval`: the overall and by-segment tables, error clouds with 1, 2 and 5 m circles
//!   (`fig:error_cloud_methods_grid`), a bird's-eye view of one segment;
//! - `ablate`: the refresh-rate table with RMSE against LiDAR rate, the motion-conditioned
//!   table and the occlusion table.
//!
//! Every table of the target has its pooled RMSE beside the segment-averaged one; the tune, eval
//! and rate tables end with the whole-scene metrics (`—` when the dataset has no ground truth).

mod figures;
pub use figures::birdseye_of;
mod markdown;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use roadfuse_data::manifest::{Manifest, Split};
use roadfuse_fusion::config::Method;
use roadfuse_plot::ErrorCloud;
use roadfuse_runtime::config_set::ConfigSet;
use serde::Serialize;

use crate::ablate::{self, RATES_HZ, RateRow};
use crate::calibrate::{calibration_toml, estimate};
use crate::dataset::require_scored;
use crate::error::Context as _;
use crate::eval::{MethodResult, run_methods, summarize};
use crate::tune::{Grid, TuneResult, grid_search, method_table};
use crate::{
    DatasetOptions, Experiment, ExperimentError, Hooks, Progress, Result, Variant,
    find_calibration, read_calibration_set,
};
use markdown::fmt;
use roadfuse_calib::estimate::RadarEstimate;

/// A part of the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Section {
    /// Estimate θ (else the given calibration or the dataset's calibration file).
    Calibrate,
    /// Grid-search every method at full rate and at 1 Hz (else the given tunes).
    Tune,
    /// Overall and by-segment tables, error clouds, bird's-eye view.
    Eval,
    /// The refresh-rate and motion-conditioned tables, RMSE against rate.
    Rate,
    /// The occlusion table.
    Occlusion,
}

/// What to report on and where.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// The configuration folder, loaded after the calibration stage (`None`: the compiled-in
    /// configuration).
    pub config_dir: Option<PathBuf>,
    /// The dataset, θ and the evaluator settings.
    pub data: DatasetOptions,
    /// Output folder (created).
    pub out: PathBuf,
    /// Sections to run.
    pub sections: Vec<Section>,
    /// Without [`Section::Tune`]: the full-rate and the sparse tune of the configuration.
    pub tunes: Vec<String>,
}

/// What [`write`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ReportOutcome {
    /// `report.md`.
    pub path: PathBuf,
    /// Wall time of the whole report, s.
    pub total_s: f64,
}

/// Wall time of each stage.
#[derive(Debug, Default, Serialize)]
struct Timing {
    stages: Vec<(String, f64)>,
    total_s: f64,
}

fn write_json(out: &Path, name: &str, value: &impl Serialize) -> Result<()> {
    let p = out.join(format!("{name}.json"));
    std::fs::write(&p, serde_json::to_string_pretty(value)?)
        .context_with(|| format!("writing {}", p.display()))
}

/// Runs the sections of `opts` and writes the report; each stage's wall time goes to the
/// progress hook as [`Progress::Stage`].
pub fn write(opts: &ReportOptions, hooks: &Hooks<'_>) -> Result<ReportOutcome> {
    let t_all = Instant::now();
    let mut timing = Timing::default();
    let mut stage = |name: &str, t: Instant| {
        let s = t.elapsed().as_secs_f64();
        (hooks.progress)(Progress::Stage { name, wall_s: s });
        timing.stages.push((name.to_owned(), s));
    };
    let out = &opts.out;
    let dataset = &opts.data.dataset;
    std::fs::create_dir_all(out).context_with(|| format!("creating {}", out.display()))?;
    let mut md = String::new();
    let _ = writeln!(md, "# roadfuse report: {}\n", dataset.display());
    let provenance = roadfuse_runtime::provenance::Provenance::now();
    let manifest_path = dataset.join(roadfuse_data::manifest::MANIFEST_FILE);
    let manifest_hash = std::fs::read(&manifest_path)
        .map(|b| format!("{:016x}", roadfuse_data::fnv1a64(&b)))
        .context_with(|| format!("reading {}", manifest_path.display()))?;
    let _ = writeln!(
        md,
        "## Provenance\n\n{}- dataset: `{}` (dataset.toml FNV-1a 64 {manifest_hash}; {})\n- configuration: `{}`\n\nThe θ, the evaluator settings and every method's parameters used are in `provenance.json`.\n",
        provenance.markdown(),
        dataset.display(),
        roadfuse_data::sim::generated_with(dataset).map_or(
            "recorded, not simulated".into(),
            |g| format!(
                "roadfuse sim, seed {}, {} runs of which {} calibration",
                g.seed, g.runs, g.calibration_runs
            )
        ),
        opts.config_dir
            .as_deref()
            .map_or("compiled-in".into(), |d| d.display().to_string()),
    );

    // 1. Calibration.
    let t = Instant::now();
    let [full, sparse] = opts.tunes.as_slice() else {
        return Err(ExperimentError::Invalid(format!(
            "--tunes: expected the full-rate and the sparse tune (e.g. full,1hz), got {:?}",
            opts.tunes
        )));
    };
    let (mut full, mut sparse) = (full.clone(), sparse.clone());
    let has = |s: Section| opts.sections.contains(&s);
    // Refuse a dataset without the runs the sections score before any work starts.
    let manifest =
        Manifest::load(dataset).context_with(|| format!("loading {}", dataset.display()))?;
    if [Section::Eval, Section::Rate, Section::Occlusion]
        .iter()
        .any(|s| has(*s))
    {
        require_scored(dataset, &manifest, Split::Evaluation)?;
    }
    if has(Section::Tune) || has(Section::Calibrate) {
        require_scored(dataset, &manifest, Split::Calibration)?;
    }
    let given = find_calibration(dataset, opts.data.calibration.as_deref());
    let (theta_path, cal): (Option<PathBuf>, Option<Vec<RadarEstimate>>) = match given {
        Some(p) if opts.data.calibration.is_some() || !has(Section::Calibrate) => (Some(p), None),
        None if !has(Section::Calibrate) => (None, None),
        _ => {
            let r = estimate(dataset, None, hooks)?;
            let p = out.join("calibration.toml");
            std::fs::write(&p, calibration_toml(&r, dataset))
                .context_with(|| format!("writing {}", p.display()))?;
            write_json(out, "calibration", &r)?;
            (Some(p), Some(r))
        }
    };
    stage("calibration", t);
    markdown::section_calibration(&mut md, theta_path.as_deref(), cal.as_deref());

    let loaded = ConfigSet::load(opts.config_dir.as_deref())?;
    let theta = match &theta_path {
        Some(p) => read_calibration_set(p)?,
        None => Default::default(),
    };
    let mut exp = Experiment::load(
        dataset,
        loaded,
        &[Split::Calibration, Split::Evaluation],
        (theta, theta_path.clone()),
    )?;
    exp.eval = opts.data.scoring.config()?;
    exp.scene = opts.data.scoring.scene_config()?;
    exp.scene_seen_within_ns = opts.data.scoring.scene_seen_within_ns()?;

    // 2. Tuning.
    let t = Instant::now();
    if has(Section::Tune) {
        let results = tune_all(&mut exp, out, hooks)?;
        markdown::section_tune(&mut md, &results, exp.scene_seen_within_ns);
        full = "report".to_owned();
        sparse = "report_1hz".to_owned();
    }
    stage("tune", t);

    // 3. Overall and by segment, error clouds, bird's-eye view.
    let t = Instant::now();
    if has(Section::Eval) {
        eval_section(&exp, &full, out, &mut md, hooks)?;
    }
    stage("eval", t);

    // 4. Ablations.
    let t = Instant::now();
    let fusion = [Method::Lidar, Method::Sekf, Method::Aekf];
    if has(Section::Rate) {
        let rate_rows = ablate::rate(&exp, &fusion, &[&full, &sparse], &RATES_HZ, hooks)?;
        write_json(out, "ablate_rate", &rate_rows)?;
        markdown::section_rate(&mut md, &rate_rows, exp.scene_seen_within_ns);
        figures::rate_plot(&rate_rows, out)?;
        let motion: Vec<RateRow> = rate_rows
            .iter()
            .filter(|r| r.tune == full)
            .cloned()
            .collect();
        write_json(out, "ablate_motion", &motion)?;
        markdown::section_motion(&mut md, &motion, &fusion);
    }
    stage("ablate rate + motion", t);
    let t = Instant::now();
    if has(Section::Occlusion) {
        let occ = ablate::occlusion(&exp, &fusion, &full, &ablate::OCCLUSION_S, hooks)?;
        write_json(out, "ablate_occlusion", &occ)?;
        markdown::section_occlusion(&mut md, &occ);
    }
    stage("ablate occlusion", t);

    timing.total_s = t_all.elapsed().as_secs_f64();
    let _ = writeln!(md, "## Wall time\n\n| stage | s |\n|---|---|");
    for (s, v) in &timing.stages {
        let _ = writeln!(md, "| {s} | {v:.1} |");
    }
    let _ = writeln!(md, "| **total** | **{:.1}** |", timing.total_s);
    write_json(out, "timing", &timing)?;
    // The record of report.md's block (taken at the start) with what the run used: θ, the
    // scoring, every configuration document as parsed (the tunes written above included).
    let mut recorded = crate::provenance::of(&exp)?;
    recorded.build = provenance;
    write_json(
        out,
        "provenance",
        &serde_json::json!({
            "provenance": recorded,
            "tunes_used": { "full_rate": full, "sparse": sparse },
        }),
    )?;
    let p = out.join("report.md");
    std::fs::write(&p, md).context_with(|| format!("writing {}", p.display()))?;
    Ok(ReportOutcome {
        path: p,
        total_s: timing.total_s,
    })
}

/// The grid search of every method at full rate (tune `report`) and at 1 Hz (`report_1hz`,
/// radar-only left out), the winners added to the configuration, written to
/// `methods.tuned.toml` and `tune.json`.
fn tune_all(
    exp: &mut Experiment,
    out: &Path,
    hooks: &Hooks<'_>,
) -> Result<Vec<(String, TuneResult)>> {
    let grid = Grid::default();
    let mut results: Vec<(String, TuneResult)> = Vec::new();
    let mut tables = String::new();
    for (tune, rate) in [("report", None), ("report_1hz", Some(1.0))] {
        for m in Method::ALL {
            if rate.is_some() && m == Method::Radar {
                continue;
            }
            let r = grid_search(exp, m, &grid, rate, hooks)?;
            tables.push_str(&method_table(&r, tune, &exp.dataset)?);
            tables.push('\n');
            if let Some(best) = r.scored.first() {
                exp.loaded
                    .methods
                    .tune
                    .entry(tune.to_owned())
                    .or_default()
                    .insert(m.name().to_owned(), best.params.clone());
            }
            results.push((tune.to_owned(), r));
        }
    }
    std::fs::write(out.join("methods.tuned.toml"), &tables)
        .context_with(|| "writing methods.tuned.toml".into())?;
    write_json(out, "tune", &results)?;
    Ok(results)
}

/// The eval section: tables, `eval.json`, the error clouds and the bird's-eye view.
fn eval_section(
    exp: &Experiment,
    full: &str,
    out: &Path,
    md: &mut String,
    hooks: &Hooks<'_>,
) -> Result<()> {
    let runs = exp.scored_runs(Split::Evaluation)?;
    let per = run_methods(exp, &Method::ALL, full, &runs, &Variant::default(), hooks)?;
    let results: Vec<MethodResult> = Method::ALL
        .iter()
        .zip(&per)
        .map(|(m, s)| summarize(*m, full, s))
        .collect();
    write_json(out, "eval", &results)?;
    markdown::section_eval(md, &results, full, exp.scene_seen_within_ns);
    let clouds: Vec<ErrorCloud> = Method::ALL
        .iter()
        .zip(&per)
        .zip(&results)
        .map(|((m, segs), r)| ErrorCloud {
            title: format!(
                "{} — RMSE {} m, n = {}",
                m.name(),
                fmt(r.overall.pooled.rmse_m, 2),
                r.overall.pooled.matched
            ),
            points_m: segs
                .iter()
                .flat_map(|s| s.matches.iter().filter_map(|x| x.track.map(|t| (t.1, t.2))))
                .collect(),
        })
        .collect();
    roadfuse_plot::error_clouds(out.join("error_clouds.png"), &clouds)?;
    let _ = writeln!(
        md,
        "![Pooled error clouds](error_clouds.png)\n\n*Pooled localisation error (track − reference) per method; dashed circles at 1, 2 and 5 m (the paper's `fig:error_cloud_methods_grid`).* (SVG: [error_clouds.svg](error_clouds.svg))\n"
    );
    if let Some(&run) = runs.first() {
        figures::birdseye(exp, run, full, out, hooks)?;
        let _ = writeln!(
            md,
            "![Bird's-eye view](birdseye.png)\n\n*Run {}, depart segment, 30 s around its middle, AEKF: the target reference (black), the track matched to it (red), and the radar and LiDAR detections and other confirmed tracks within 12 m of it.* (SVG: [birdseye.svg](birdseye.svg))\n",
            exp.runs[run].name
        );
    }
    Ok(())
}
