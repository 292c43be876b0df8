//! `roadfuse report`: every experiment of the paper's Results on one dataset, written to a
//! folder as `report.md` (every table, beside the paper's values where the paper has one),
//! one JSON file per table, and PNG figures:
//!
//! - `calibration`: θ estimated from the calibration runs (used for everything after it);
//! - `tune`: the grid search of every method on the calibration runs, at the full LiDAR rate
//!   and at 1 Hz (skipped with `--no-tune`: the configuration's tunes are used);
//! - `eval`: the overall and by-segment tables, error clouds with 1, 2 and 5 m circles
//!   (`fig:error_cloud_methods_grid`), a bird's-eye view of one segment;
//! - `ablate`: the refresh-rate table with RMSE against LiDAR rate, the motion-conditioned
//!   table and the occlusion table.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use roadfuse_data::manifest::{SegmentKind, Split};
use roadfuse_fusion::config::{Method, SensorKind};
use roadfuse_plot::{BirdsEye, ErrorCloud, LineChart, Series};
use serde::Serialize;

use crate::ablate::{self, OcclusionRow, RATES_HZ, RateRow};
use crate::calibrate::{CalibrationReport, calibration_toml, in_units, run_calibration};
use crate::eval::{MethodResult, run_methods, summarize};
use crate::experiment::{Experiment, Job, Variant, stop_flag};
use crate::load;
use crate::tune::{Grid, TuneResult, grid_search, method_table};

/// Options of `roadfuse report`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// The dataset, θ and the evaluator settings.
    #[command(flatten)]
    pub data: crate::experiment::DatasetArgs,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Sections to run, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "calibrate,tune,eval,rate,occlusion"
    )]
    pub sections: Vec<Section>,
    /// Without the `tune` section: the full-rate and the 1 Hz tune from methods.toml.
    #[arg(long, value_delimiter = ',', default_value = "full,1hz")]
    pub tunes: Vec<String>,
}

/// A part of the report.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Section {
    /// Estimate θ (else `--calibration` or the dataset's calibration file).
    Calibrate,
    /// Grid-search every method at full rate and at 1 Hz (else `--tunes`).
    Tune,
    /// Overall and by-segment tables, error clouds, bird's-eye view.
    Eval,
    /// The refresh-rate and motion-conditioned tables, RMSE against rate.
    Rate,
    /// The occlusion table.
    Occlusion,
}

/// The paper's overall table (`tab:main_results`): RMSE, std, MAE, match rate.
const PAPER_OVERALL: [(&str, f64, f64, f64, f64); 4] = [
    ("lidar", 0.84, 0.30, 0.74, 0.983),
    ("radar", 3.27, 0.65, 3.12, 0.215),
    ("sekf", 0.84, 0.29, 0.74, 0.982),
    ("aekf", 0.81, 0.29, 0.73, 0.984),
];

/// One row of the paper's by-segment table: method, segment, RMSE, std, MAE, match rate.
type PaperSegmentRow = (&'static str, &'static str, f64, f64, f64, f64);

/// The paper's by-segment table (`tab:segment_results`).
const PAPER_SEGMENT: [PaperSegmentRow; 8] = [
    ("lidar", "approach", 0.90, 0.36, 0.82, 0.969),
    ("lidar", "depart", 0.78, 0.23, 0.67, 0.995),
    ("radar", "approach", 2.93, 0.57, 2.76, 0.379),
    ("radar", "depart", 3.61, 0.56, 3.48, 0.067),
    ("sekf", "approach", 0.92, 0.37, 0.82, 0.969),
    ("sekf", "depart", 0.78, 0.19, 0.66, 0.994),
    ("aekf", "approach", 0.90, 0.36, 0.82, 0.969),
    ("aekf", "depart", 0.73, 0.20, 0.65, 0.997),
];

/// Wall time of each stage.
#[derive(Debug, Default, Serialize)]
struct Timing {
    stages: Vec<(String, f64)>,
    total_s: f64,
}

fn write_json(out: &Path, name: &str, value: &impl Serialize) -> Result<()> {
    let p = out.join(format!("{name}.json"));
    std::fs::write(&p, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("writing {}", p.display()))
}

fn fmt(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

/// Runs `roadfuse report`.
pub fn report(config_dir: &Path, args: &ReportArgs) -> Result<()> {
    let t_all = Instant::now();
    let mut timing = Timing::default();
    let mut stage = |name: &str, t: Instant| {
        let s = t.elapsed().as_secs_f64();
        eprintln!("{name}: {s:.1} s");
        timing.stages.push((name.to_owned(), s));
    };
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut md = String::new();
    let _ = writeln!(md, "# roadfuse report: {}\n", args.data.dataset.display());

    // 1. Calibration.
    let t = Instant::now();
    if args.tunes.len() != 2 {
        anyhow::bail!(
            "--tunes: expected the full-rate and the sparse tune (e.g. full,1hz), got {:?}",
            args.tunes
        );
    }
    let has = |s: Section| args.sections.contains(&s);
    let given =
        crate::experiment::find_calibration(&args.data.dataset, args.data.calibration.as_deref());
    let (theta_path, cal): (Option<PathBuf>, Option<CalibrationReport>) = match given {
        Some(p) if args.data.calibration.is_some() || !has(Section::Calibrate) => (Some(p), None),
        None if !has(Section::Calibrate) => (None, None),
        _ => {
            let r = run_calibration(&args.data.dataset, None)?;
            let p = out.join("calibration.toml");
            std::fs::write(&p, calibration_toml(&r, &args.data.dataset))
                .with_context(|| format!("writing {}", p.display()))?;
            write_json(out, "calibration", &r)?;
            (Some(p), Some(r))
        }
    };
    stage("calibration", t);
    section_calibration(&mut md, theta_path.as_deref(), cal.as_ref());

    let loaded = load(config_dir)?;
    let theta = match &theta_path {
        Some(p) => crate::experiment::read_calibration(p)?,
        None => Default::default(),
    };
    let mut exp = Experiment::load(
        &args.data.dataset,
        loaded,
        &[Split::Calibration, Split::Evaluation],
        (theta, theta_path.clone()),
    )?;
    exp.eval = args.data.scoring.config()?;

    // 2. Tuning.
    let t = Instant::now();
    let (full, sparse) = match has(Section::Tune) {
        false => (args.tunes[0].clone(), args.tunes[1].clone()),
        true => {
            let grid = Grid::default();
            let mut results: Vec<(String, TuneResult)> = Vec::new();
            let mut tables = String::new();
            for (tune, rate) in [("report", None), ("report_1hz", Some(1.0))] {
                for m in Method::ALL {
                    if rate.is_some() && m == Method::Radar {
                        continue;
                    }
                    let r = grid_search(&exp, m, &grid, rate)?;
                    tables.push_str(&method_table(&r, tune, &args.data.dataset)?);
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
                .context("writing methods.tuned.toml")?;
            write_json(out, "tune", &results)?;
            section_tune(&mut md, &results);
            ("report".to_owned(), "report_1hz".to_owned())
        }
    };
    stage("tune", t);

    // 3. Overall and by segment, error clouds, bird's-eye view.
    let t = Instant::now();
    let stop = stop_flag();
    let runs = exp.runs_of(Split::Evaluation);
    if has(Section::Eval) {
        let per = run_methods(&exp, &Method::ALL, &full, &runs, &Variant::default(), stop)?;
        let results: Vec<MethodResult> = Method::ALL
            .iter()
            .zip(&per)
            .map(|(m, s)| summarize(*m, &full, s))
            .collect();
        write_json(out, "eval", &results)?;
        section_eval(&mut md, &results, &full);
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
            "![Pooled error clouds](error_clouds.png)\n\n*Pooled localisation error (track − reference) per method; dashed circles at 1, 2 and 5 m (the paper's `fig:error_cloud_methods_grid`).*\n"
        );
        if let Some(&run) = runs.first() {
            birdseye(&exp, run, &full, out)?;
            let _ = writeln!(
                md,
                "![Bird's-eye view](birdseye.png)\n\n*Run {}, depart segment, 30 s around its middle, AEKF: the target reference, and the radar and LiDAR detections and confirmed tracks within 12 m of it.*\n",
                exp.runs[run].name
            );
        }
    }
    stage("eval", t);

    // 4. Ablations.
    let t = Instant::now();
    let fusion = [Method::Lidar, Method::Sekf, Method::Aekf];
    if has(Section::Rate) {
        let rate_rows = ablate::rate(&exp, &fusion, &[&full, &sparse], &RATES_HZ)?;
        write_json(out, "ablate_rate", &rate_rows)?;
        section_rate(&mut md, &rate_rows);
        rate_plot(&rate_rows, out)?;
        let motion: Vec<RateRow> = rate_rows
            .iter()
            .filter(|r| r.tune == full)
            .cloned()
            .collect();
        write_json(out, "ablate_motion", &motion)?;
        section_motion(&mut md, &motion, &fusion);
    }
    stage("ablate rate + motion", t);
    let t = Instant::now();
    if has(Section::Occlusion) {
        let occ = ablate::occlusion(&exp, &fusion, &full, &ablate::OCCLUSION_S)?;
        write_json(out, "ablate_occlusion", &occ)?;
        section_occlusion(&mut md, &occ);
    }
    stage("ablate occlusion", t);

    timing.total_s = t_all.elapsed().as_secs_f64();
    let _ = writeln!(md, "## Wall time\n\n| stage | s |\n|---|---|");
    for (s, v) in &timing.stages {
        let _ = writeln!(md, "| {s} | {v:.1} |");
    }
    let _ = writeln!(md, "| **total** | **{:.1}** |", timing.total_s);
    write_json(out, "timing", &timing)?;
    let p = out.join("report.md");
    std::fs::write(&p, md).with_context(|| format!("writing {}", p.display()))?;
    println!(
        "wrote {} ({:.1} s); figures and JSON beside it",
        p.display(),
        timing.total_s
    );
    Ok(())
}

fn section_calibration(md: &mut String, path: Option<&Path>, r: Option<&CalibrationReport>) {
    let _ = writeln!(md, "## Radar calibration θ\n");
    let (Some(path), Some(r)) = (path, r) else {
        let _ = match path {
            Some(p) => writeln!(md, "Given: `{}`.\n", p.display()),
            None => writeln!(md, "None: the radar is used uncalibrated (identity θ).\n"),
        };
        return;
    };
    let _ = writeln!(
        md,
        "Estimated from the calibration runs (DE + Powell, {:?} won, J = {:.4}, identity J = {:.4}, {} evaluations, {:.1} s); written to `{}`.\n",
        r.result.winner,
        r.result.objective,
        r.identity_objective,
        r.result.evaluations,
        r.wall_s,
        path.display()
    );
    let _ = writeln!(
        md,
        "| | Δx [m] | Δy [m] | ψ [°] | Δt [ms] |\n|---|---|---|---|---|"
    );
    let row = |md: &mut String, label: &str, [dx, dy, yaw, dt]: [f64; 4], signed: bool| {
        let _ = if signed {
            writeln!(
                md,
                "| {label} | {dx:+.3} | {dy:+.3} | {yaw:+.3} | {dt:+.1} |"
            )
        } else {
            writeln!(md, "| {label} | {dx:.3} | {dy:.3} | {yaw:.3} | {dt:.1} |")
        };
    };
    row(md, "estimate", in_units(&r.result.theta), true);
    if let (Some(tr), Some(e)) = (r.truth, r.error) {
        row(md, "truth", in_units(&tr), true);
        row(md, "error", e, false);
    }
    let s = r.result.evaluation.residuals;
    let _ = writeln!(
        md,
        "\nResiduals at θ: {} radar–LiDAR pairs, RMSE {:.3} m, RMSE₉₀ {:.3} m, median {:.3} m, P90 {:.3} m.\n",
        s.pairs, s.rmse_m, s.rmse_trimmed_m, s.median_m, s.p90_m
    );
}

fn opt(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v}"))
}

fn section_tune(md: &mut String, results: &[(String, TuneResult)]) {
    let _ = writeln!(
        md,
        "## Tuned parameters (grid search on the calibration runs)\n\nThe paper's `tab:final_tuned_parameters` and `tab:final_tuned_1hz_parameters`, selected here by `roadfuse tune` (lowest segment-averaged RMSE among the grid points within 0.01 of the best match rate). Written to `methods.tuned.toml`.\n"
    );
    let _ = writeln!(
        md,
        "| tune | method | γ | σ_a [m/s²] | σ_ψ̇ [rad/s] | σ_r [m] | σ_l [m] | RMSE [m] | match | grid points |\n|---|---|---|---|---|---|---|---|---|---|"
    );
    for (tune, r) in results {
        if let Some(b) = r.scored.first() {
            let p = &b.params;
            let _ = writeln!(
                md,
                "| {tune} | {} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} |",
                r.method,
                p.gate,
                p.sigma_a_mps2,
                p.sigma_yaw_rate_radps,
                opt(p.sigma_radar_m),
                opt(p.sigma_lidar_m),
                b.rmse_m,
                b.match_rate,
                r.scored.len()
            );
        }
    }
    let _ = writeln!(md);
}

fn section_eval(md: &mut String, results: &[MethodResult], tune: &str) {
    let _ = writeln!(
        md,
        "## Overall (`tab:main_results`)\n\nEvaluation runs, tune `{tune}`, averaged over segments (std over segments); sticky matching, gate 5 m. Paper values in brackets.\n"
    );
    let _ = writeln!(
        md,
        "| method | segments | RMSE [m] (std) | MAE [m] | match rate | drop rate |\n|---|---|---|---|---|---|"
    );
    for r in results {
        let o = &r.overall;
        let paper = PAPER_OVERALL.iter().find(|p| p.0 == r.method);
        let b = |v: Option<String>| v.map_or(String::new(), |s| format!(" [{s}]"));
        let _ = writeln!(
            md,
            "| {} | {} | {} ({}){} | {}{} | {}{} | {} |",
            r.method,
            o.segments,
            fmt(o.rmse_mean_m, 2),
            fmt(o.rmse_std_m, 2),
            b(paper.map(|p| format!("{:.2} ({:.2})", p.1, p.2))),
            fmt(o.mae_mean_m, 2),
            b(paper.map(|p| format!("{:.2}", p.3))),
            fmt(o.match_rate_mean, 3),
            b(paper.map(|p| format!("{:.3}", p.4))),
            fmt(o.drop_rate_mean, 3)
        );
    }
    let _ = writeln!(
        md,
        "\n## By segment (`tab:segment_results`)\n\nPaper values in brackets.\n\n| method | segment | segments | RMSE [m] (std) | MAE [m] | match rate |\n|---|---|---|---|---|---|"
    );
    for r in results {
        for (kind, a) in &r.by_segment {
            let paper = PAPER_SEGMENT
                .iter()
                .find(|p| p.0 == r.method && p.1 == kind);
            let b = |f: &dyn Fn(&PaperSegmentRow) -> String| {
                paper.map_or(String::new(), |p| format!(" [{}]", f(p)))
            };
            let _ = writeln!(
                md,
                "| {} | {kind} | {} | {} ({}){} | {}{} | {}{} |",
                r.method,
                a.segments,
                fmt(a.rmse_mean_m, 2),
                fmt(a.rmse_std_m, 2),
                b(&|p| format!("{:.2} ({:.2})", p.2, p.3)),
                fmt(a.mae_mean_m, 2),
                b(&|p| format!("{:.2}", p.4)),
                fmt(a.match_rate_mean, 3),
                b(&|p| format!("{:.3}", p.5))
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Motion bins (`tab:motion_bin_sample_counts`)\n\n| bin | samples | share |\n|---|---|---|"
    );
    if let Some(r) = results.first() {
        let bins = &r.overall.pooled_bins;
        let total: usize = bins.iter().map(|b| b.samples).sum();
        for (name, b) in ["stationary", "slow", "moving"].iter().zip(bins) {
            let _ = writeln!(
                md,
                "| {name} | {} | {:.1} % |",
                b.samples,
                100.0 * b.samples as f64 / total.max(1) as f64
            );
        }
    }
    let _ = writeln!(md);
}

fn section_rate(md: &mut String, rows: &[RateRow]) {
    let _ = writeln!(
        md,
        "## LiDAR refresh rate (`tab:lidar_refresh_rate_ablation`)\n\nΔ: relative RMSE change against the best method × tune at the same rate.\n\n| rate | method | tune | RMSE [m] (Δ) | MAE [m] | match |\n|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} Hz | {} | {} | {} ({:+.1} %) | {} | {} |",
            r.rate_hz,
            r.method,
            r.tune,
            fmt(r.rmse_m, 2),
            r.delta_pct,
            fmt(r.mae_m, 2),
            fmt(r.match_rate, 3)
        );
    }
    let _ = writeln!(
        md,
        "\n![RMSE against LiDAR rate](rmse_vs_rate.png)\n\n*Segment-averaged RMSE against the LiDAR refresh rate, per method and tune.*\n"
    );
}

fn section_motion(md: &mut String, rows: &[RateRow], methods: &[Method]) {
    let _ = write!(
        md,
        "## Motion-conditioned RMSE (`tab:motion_bin_rmse_fulltune`)\n\nPooled RMSE [m] per motion bin, full-rate tune.\n\n| rate | bin |"
    );
    for m in methods {
        let _ = write!(md, " {} |", m.name());
    }
    let _ = write!(md, "\n|---|---|");
    for _ in methods {
        let _ = write!(md, "---|");
    }
    let _ = writeln!(md);
    for &hz in &RATES_HZ {
        for (b, name) in ["stationary", "slow", "moving"].iter().enumerate() {
            let _ = write!(md, "| {hz} Hz | {name} |");
            for m in methods {
                let v = rows
                    .iter()
                    .find(|r| r.rate_hz == hz && r.method == m.name())
                    .map_or(f64::NAN, |r| r.bins[b].rmse_m);
                let _ = write!(md, " {} |", fmt(v, 2));
            }
            let _ = writeln!(md);
        }
    }
    let _ = writeln!(md);
}

fn section_occlusion(md: &mut String, rows: &[OcclusionRow]) {
    let _ = writeln!(
        md,
        "## LiDAR occlusion (`tab:lidar_occlusion_ablation`)\n\nTarget-specific LiDAR detections within 2.5 m of the reference removed; windows start at 25, 50 and 75 % of every segment; metrics inside the windows only, averaged over windows; in brackets the change against the same windows without occlusion.\n\n| occlusion | method | windows | RMSE [m] (Δ) | MAE [m] (Δ) | match rate (Δ) |\n|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} s | {} | {} | {} ({:+.2}) | {} ({:+.2}) | {} ({:+.3}) |",
            r.duration_s,
            r.method,
            r.windows,
            fmt(r.rmse_m, 2),
            r.rmse_delta_m,
            fmt(r.mae_m, 2),
            r.mae_delta_m,
            fmt(r.match_rate, 3),
            r.match_delta
        );
    }
    let _ = writeln!(md);
}

fn rate_plot(rows: &[RateRow], out: &Path) -> Result<()> {
    let mut series: Vec<Series> = Vec::new();
    for r in rows {
        let name = format!("{} ({} tune)", r.method, r.tune);
        match series.iter_mut().find(|s| s.name == name) {
            Some(s) => s.points.push((r.rate_hz, r.rmse_m)),
            None => series.push(Series {
                name,
                points: vec![(r.rate_hz, r.rmse_m)],
            }),
        }
    }
    roadfuse_plot::line_chart(
        out.join("rmse_vs_rate.png"),
        &LineChart {
            title: "RMSE against LiDAR refresh rate".into(),
            x_label: "LiDAR rate [Hz]".into(),
            y_label: "segment-averaged RMSE [m]".into(),
            log_x: true,
            log_y: false,
            series,
        },
    )?;
    Ok(())
}

/// The bird's-eye view of run `run`'s depart segment with AEKF.
fn birdseye(exp: &Experiment, run: usize, tune: &str, out: &Path) -> Result<()> {
    let data = &exp.runs[run];
    let Some(seg) = data
        .segments
        .iter()
        .find(|s| s.kind == SegmentKind::Depart)
        .or(data.segments.first())
        .copied()
    else {
        return Ok(());
    };
    let job = Job {
        run,
        cfg: exp.config(Method::Aekf, tune)?,
        variant: Variant::default(),
    };
    let o = exp.run_job(&job, true)?;
    // The 30 s in the middle of the segment, and only what lies within 12 m of the reference at
    // its time: the target's neighbourhood stays legible.
    let mid = seg.start_ns + (seg.end_ns - seg.start_ns) / 2;
    let (t0, t1) = (
        (mid - 15_000_000_000).max(seg.start_ns),
        (mid + 15_000_000_000).min(seg.end_ns),
    );
    let inside = |t: i64| (t0..=t1).contains(&t);
    const NEAR_M: f64 = 12.0;
    let near_ref = |t: i64, x: f64, y: f64| {
        roadfuse_data::replay::reference_at(&data.reference, t, 100_000_000)
            .is_some_and(|(rx, ry)| (x - rx).hypot(y - ry) < NEAR_M)
    };
    let reference: Vec<(f64, f64)> = data
        .reference
        .iter()
        .filter(|r| inside(r.0))
        .map(|r| (r.1, r.2))
        .collect();
    let near = |frames: &[roadfuse_data::replay::SensorFrame]| -> Vec<(f64, f64)> {
        frames
            .iter()
            .filter(|f| inside(f.stamp_ns))
            .flat_map(|f| {
                f.detections
                    .iter()
                    .filter(|d| near_ref(f.stamp_ns, d.x_m, d.y_m))
                    .map(|d| (d.x_m, d.y_m))
            })
            .collect()
    };
    let radar_name = exp.sensor_name(SensorKind::Radar);
    let lidar_name = exp.sensor_name(SensorKind::Lidar);
    // Per track: its points near the reference, as one line per stretch of consecutive steps
    // (the plot gives one id one colour), so no segment is drawn across a gap.
    let step_ns = roadfuse_runtime::scheduler::SchedulerConfig::default().step_ns;
    let mut tracks: Vec<(u64, Vec<(f64, f64)>)> = Vec::new();
    let mut open: std::collections::BTreeMap<u64, (i64, usize)> = Default::default();
    if let Some(tr) = &o.tracks {
        for (&t, pts) in tr.range(t0..=t1) {
            for p in pts.iter().filter(|p| near_ref(t, p.x_m, p.y_m)) {
                let line = match open.get(&p.id) {
                    Some(&(last, k)) if t - last <= step_ns => k,
                    _ => {
                        tracks.push((p.id, Vec::new()));
                        tracks.len() - 1
                    }
                };
                open.insert(p.id, (t, line));
                tracks[line].1.push((p.x_m, p.y_m));
            }
        }
    }
    roadfuse_plot::birdseye(
        out.join("birdseye.png"),
        &BirdsEye {
            title: format!(
                "{} {} segment, 30 s around its middle, AEKF ({tune} tune)",
                data.name,
                crate::experiment::kind_name(seg.kind)
            ),
            reference,
            detections: vec![
                (radar_name, near(&data.radar)),
                (lidar_name, near(&data.lidar)),
            ],
            tracks,
        },
    )?;
    Ok(())
}
