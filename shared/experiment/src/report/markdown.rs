//! The text of `report.md`: one Markdown section per experiment, each table beside the
//! paper's values where the paper has one, with the pooled RMSE and the whole-scene metrics
//! (MOTA, MOTP, IDF1, GOSPA, ID switches; `—` without ground truth) in the columns at the right.

use std::fmt::Write as _;
use std::path::Path;

use roadfuse_fusion::config::Method;

use crate::ablate::{OcclusionRow, RATES_HZ, RateRow};
use crate::calibrate::in_units;
use crate::eval::MethodResult;
use crate::tune::TuneResult;
use roadfuse_calib::estimate::RadarEstimate;
use roadfuse_eval::SceneMetrics;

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

pub(super) fn fmt(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

pub(super) fn section_calibration(
    md: &mut String,
    path: Option<&Path>,
    estimates: Option<&[RadarEstimate]>,
) {
    let _ = writeln!(md, "## Radar calibration θ\n");
    let (Some(path), Some(estimates)) = (path, estimates) else {
        let _ = match path {
            Some(p) => writeln!(md, "Given: `{}`.\n", p.display()),
            None => writeln!(md, "None: the radars are used uncalibrated (identity θ).\n"),
        };
        return;
    };
    let _ = writeln!(
        md,
        "Estimated from the calibration runs for each radar of the dataset (DE + Powell); written to `{}`.\n",
        path.display()
    );
    for r in estimates {
        let _ = writeln!(
            md,
            "### Radar `{}` (reports {}, face offset {:.2} m)\n\n{:?} won, J = {:.4}, identity J = {:.4}, {} evaluations, {:.1} s.\n",
            r.radar.name,
            if r.face_offset_m > 0.0 {
                "the near face"
            } else {
                "box centres"
            },
            r.face_offset_m,
            r.result.winner,
            r.result.objective,
            r.identity_objective,
            r.result.evaluations,
            r.wall_s,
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
}

/// The header cells of the whole-scene columns ([`scene_cells`]).
const SCENE_COLUMNS: &str = " MOTA | MOTP [m] | IDF1 | GOSPA [m] | ID switches |";
/// The separator cells of [`SCENE_COLUMNS`].
const SCENE_RULE: &str = "---|---|---|---|---|";

/// The whole-scene cells of a row (after its `|`): MOTA, MOTP, IDF1, mean GOSPA, ID switches.
fn scene_cells(s: Option<&SceneMetrics>) -> String {
    match s {
        Some(s) => format!(
            " {} | {} | {} | {} | {} |",
            fmt(s.mota, 3),
            fmt(s.motp_m, 2),
            fmt(s.idf1, 3),
            fmt(s.gospa_mean_m, 2),
            s.counts.id_switches
        ),
        None => " — | — | — | — | — |".to_owned(),
    }
}

/// What the whole-scene columns score, for a section's text.
fn scene_note(seen_within_ns: Option<i64>) -> String {
    let counted = match seen_within_ns {
        None => "every vehicle some sensor had in its coverage during the step".to_owned(),
        Some(ns) => format!(
            "every vehicle some sensor had in its coverage during the step and detected in the last {} s (`--scene-seen-within-s`)",
            ns as f64 / 1e9
        ),
    };
    format!(
        "Scene columns: every confirmed track against {counted} (ground truth `truth/<run>/`), on the same steps as the target: CLEAR-MOT MOTA, MOTP and ID switches, IDF1, mean GOSPA (α = 2, p = 2); `—` when the dataset has no ground truth."
    )
}

fn opt(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v}"))
}

pub(super) fn section_tune(
    md: &mut String,
    results: &[(String, TuneResult)],
    seen_within_ns: Option<i64>,
) {
    let scene_note = scene_note(seen_within_ns);
    let _ = writeln!(
        md,
        "## Tuned parameters (grid search on the calibration runs)\n\nThe paper's `tab:final_tuned_parameters` and `tab:final_tuned_1hz_parameters`, selected here by `roadfuse tune` (lowest segment-averaged RMSE among the grid points within 0.01 of the best match rate). Written to `methods.tuned.toml`.\n"
    );
    let _ = writeln!(
        md,
        "{scene_note}\n\n| tune | method | γ | σ_a [m/s²] | σ_ψ̇ as yaw accel. [rad/s²] | σ_r [m] | σ_l [m] | RMSE [m] | match | grid points | pooled RMSE [m] |{SCENE_COLUMNS}\n|---|---|---|---|---|---|---|---|---|---|---|{SCENE_RULE}"
    );
    for (tune, r) in results {
        if let Some(b) = r.scored.first() {
            let p = &b.params;
            let _ = writeln!(
                md,
                "| {tune} | {} | {} | {} | {} | {} | {} | {:.3} | {:.3} | {} | {} |{}",
                r.method,
                p.gate,
                p.sigma_a_mps2,
                p.sigma_yaw_rate_radps,
                opt(p.sigma_radar_m),
                opt(p.sigma_lidar_m),
                b.rmse_m,
                b.match_rate,
                r.scored.len(),
                fmt(b.rmse_pooled_m, 3),
                scene_cells(b.scene.as_ref())
            );
        }
    }
    let _ = writeln!(md);
}

pub(super) fn section_eval(
    md: &mut String,
    results: &[MethodResult],
    tune: &str,
    seen_within_ns: Option<i64>,
) {
    let scene_note = scene_note(seen_within_ns);
    let _ = writeln!(
        md,
        "## Overall (`tab:main_results`)\n\nEvaluation runs, tune `{tune}`, averaged over segments (std over segments); sticky matching, gate 5 m. Paper values in brackets. Pooled RMSE: over every matched sample of every segment.\n\n{scene_note}\n"
    );
    let _ = writeln!(
        md,
        "| method | segments | RMSE [m] (std) | MAE [m] | match rate | drop rate | pooled RMSE [m] |{SCENE_COLUMNS}\n|---|---|---|---|---|---|---|{SCENE_RULE}"
    );
    for r in results {
        let o = &r.overall;
        let paper = PAPER_OVERALL.iter().find(|p| p.0 == r.method);
        let b = |v: Option<String>| v.map_or(String::new(), |s| format!(" [{s}]"));
        let _ = writeln!(
            md,
            "| {} | {} | {} ({}){} | {}{} | {}{} | {} | {} |{}",
            r.method,
            o.segments,
            fmt(o.rmse_mean_m, 2),
            fmt(o.rmse_std_m, 2),
            b(paper.map(|p| format!("{:.2} ({:.2})", p.1, p.2))),
            fmt(o.mae_mean_m, 2),
            b(paper.map(|p| format!("{:.2}", p.3))),
            fmt(o.match_rate_mean, 3),
            b(paper.map(|p| format!("{:.3}", p.4))),
            fmt(o.drop_rate_mean, 3),
            fmt(o.pooled.rmse_m, 2),
            scene_cells(r.scene.as_ref())
        );
    }
    let _ = writeln!(
        md,
        "\n## By segment (`tab:segment_results`)\n\nPaper values in brackets.\n\n| method | segment | segments | RMSE [m] (std) | MAE [m] | match rate | pooled RMSE [m] |{SCENE_COLUMNS}\n|---|---|---|---|---|---|---|{SCENE_RULE}"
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
                "| {} | {kind} | {} | {} ({}){} | {}{} | {}{} | {} |{}",
                r.method,
                a.segments,
                fmt(a.rmse_mean_m, 2),
                fmt(a.rmse_std_m, 2),
                b(&|p| format!("{:.2} ({:.2})", p.2, p.3)),
                fmt(a.mae_mean_m, 2),
                b(&|p| format!("{:.2}", p.4)),
                fmt(a.match_rate_mean, 3),
                b(&|p| format!("{:.3}", p.5)),
                fmt(a.pooled.rmse_m, 2),
                scene_cells(r.scene_by_segment.get(kind).copied().flatten().as_ref())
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

pub(super) fn section_rate(md: &mut String, rows: &[RateRow], seen_within_ns: Option<i64>) {
    let scene_note = scene_note(seen_within_ns);
    let _ = writeln!(
        md,
        "## LiDAR refresh rate (`tab:lidar_refresh_rate_ablation`)\n\nΔ: relative RMSE change against the best method × tune at the same rate.\n\n{scene_note}\n\n| rate | method | tune | RMSE [m] (Δ) | MAE [m] | match | pooled RMSE [m] |{SCENE_COLUMNS}\n|---|---|---|---|---|---|---|{SCENE_RULE}"
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} Hz | {} | {} | {} ({:+.1} %) | {} | {} | {} |{}",
            r.rate_hz,
            r.method,
            r.tune,
            fmt(r.rmse_m, 2),
            r.delta_pct,
            fmt(r.mae_m, 2),
            fmt(r.match_rate, 3),
            fmt(r.rmse_pooled_m, 2),
            scene_cells(r.scene.as_ref())
        );
    }
    let _ = writeln!(
        md,
        "\n![RMSE against LiDAR rate](rmse_vs_rate.png)\n\n*Segment-averaged RMSE against the LiDAR refresh rate, per method and tune; bars ±1 standard deviation of the per-segment RMSE.* (SVG: [rmse_vs_rate.svg](rmse_vs_rate.svg))\n"
    );
}

pub(super) fn section_motion(md: &mut String, rows: &[RateRow], methods: &[Method]) {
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

pub(super) fn section_occlusion(md: &mut String, rows: &[OcclusionRow]) {
    let _ = writeln!(
        md,
        "## LiDAR occlusion (`tab:lidar_occlusion_ablation`)\n\nTarget-specific LiDAR detections within 2.5 m of the reference removed; windows start at 25, 50 and 75 % of every segment; metrics inside the windows only, averaged over windows; in brackets the change against the same windows without occlusion. Pooled RMSE: over every window's samples together. The occlusion is of the target only: the scene is not scored here.\n\n| occlusion | method | windows | RMSE [m] (Δ) | MAE [m] (Δ) | match rate (Δ) | pooled RMSE [m] (Δ) |\n|---|---|---|---|---|---|---|"
    );
    for r in rows {
        let _ = writeln!(
            md,
            "| {} s | {} | {} | {} ({:+.2}) | {} ({:+.2}) | {} ({:+.3}) | {} ({:+.2}) |",
            r.duration_s,
            r.method,
            r.windows,
            fmt(r.rmse_m, 2),
            r.rmse_delta_m,
            fmt(r.mae_m, 2),
            r.mae_delta_m,
            fmt(r.match_rate, 3),
            r.match_delta,
            fmt(r.rmse_pooled_m, 2),
            r.rmse_pooled_delta_m
        );
    }
    let _ = writeln!(md);
}

#[cfg(test)]
mod tests {
    use super::scene_note;

    #[test]
    fn the_scene_note_names_the_counting_rule() {
        let every = scene_note(None);
        assert!(
            every.contains("in its coverage during the step (ground truth"),
            "{every}"
        );
        let seen = scene_note(Some(2_500_000_000));
        assert!(
            seen.contains("detected in the last 2.5 s (`--scene-seen-within-s`)"),
            "{seen}"
        );
    }
}
