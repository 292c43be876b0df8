//! The calibration objective (paper, Methods, "Temporal and Spatial Calibration"): residuals
//! `e_k(θ) = ‖p_cal_r,k(θ) − p_ℓ,k‖` (eq. calibration_residual), the per-segment objective
//! `J_s(θ) = RMSE₉₀(e_s) + 0.10·median(e_s) + 0.05·P₉₀(e_s) + J_short(s) + J_prior(θ)`
//! (eq. segment_calibration_objective) and the joint objective, segments averaged per run and
//! runs averaged (eq. calibration_objective).
//!
//! This module owns the residual statistics and the objective's evaluation. Statistics:
//! `RMSE₉₀` is the RMSE of the smallest `n − ⌊0.1 n⌋` residuals; the median and P₉₀ interpolate
//! linearly between order statistics. A segment without any associated pair scores every
//! statistic as the gate (the largest residual an associated pair can have) plus the full
//! shortage penalty, so the objective stays finite and bounded.

use roadfuse_data::manifest::SegmentKind;
use roadfuse_data::transform::RadarCalibration;
use serde::Serialize;

use crate::assign::{AssocScratch, associate};
use crate::data::{CalibrationData, SegmentData};
use crate::options::CalibrationOptions;
use crate::temporal::{Placement, radar_at};

/// Residual statistics of a set of pairs, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ResidualStats {
    /// Pairs.
    pub pairs: usize,
    /// RMSE of all residuals.
    pub rmse_m: f64,
    /// RMSE after removing the largest `trim_fraction` of the residuals (RMSE₉₀).
    pub rmse_trimmed_m: f64,
    /// Median.
    pub median_m: f64,
    /// 90th percentile.
    pub p90_m: f64,
}

/// Linear-interpolation percentile `q ∈ [0, 1]` of sorted, non-empty `v`.
fn percentile_sorted(v: &[f64], q: f64) -> f64 {
    let pos = q.clamp(0.0, 1.0) * (v.len().saturating_sub(1)) as f64;
    let lo = pos.floor() as usize;
    let hi = (lo + 1).min(v.len().saturating_sub(1));
    match (v.get(lo), v.get(hi)) {
        (Some(a), Some(b)) => a + (pos - lo as f64) * (b - a),
        _ => f64::NAN,
    }
}

/// Statistics of `residuals` (sorted in place); `None` when empty.
pub fn residual_stats(residuals: &mut [f64], trim_fraction: f64) -> Option<ResidualStats> {
    let n = residuals.len();
    if n == 0 {
        return None;
    }
    residuals.sort_unstable_by(f64::total_cmp);
    let trimmed = (trim_fraction.clamp(0.0, 1.0) * n as f64).floor() as usize;
    let keep = (n - trimmed.min(n)).max(1);
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
    Some(ResidualStats {
        pairs: n,
        rmse_m: rms(residuals),
        rmse_trimmed_m: rms(&residuals[..keep]),
        median_m: percentile_sorted(residuals, 0.5),
        p90_m: percentile_sorted(residuals, 0.9),
    })
}

/// One segment's terms at θ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentEvaluation {
    /// Approach or depart.
    pub kind: SegmentKind,
    /// Segment start, ns.
    pub start_ns: i64,
    /// Segment end, ns.
    pub end_ns: i64,
    /// LiDAR frames used (after `frame_stride`).
    pub frames: usize,
    /// The most pairs those frames could give at θ (see [`ShortPenalty`](crate::ShortPenalty)).
    pub capacity: usize,
    /// Residual statistics (`pairs` = associated pairs; statistics are the gate when none).
    pub residuals: ResidualStats,
    /// `J_short(s)`.
    pub short: f64,
    /// `J_s(θ)`, the prior included.
    pub objective: f64,
}

/// One run's segments and its objective (their mean).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunEvaluation {
    /// Run name.
    pub name: String,
    /// `(1/|S_m|) Σ_s J_s(θ)`.
    pub objective: f64,
    /// Its segments.
    pub segments: Vec<SegmentEvaluation>,
}

/// The joint objective at θ with all its parts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// θ evaluated.
    pub theta: RadarCalibration,
    /// `J_joint(θ)` (eq. calibration_objective).
    pub objective: f64,
    /// `J_prior(θ)` (included in every `J_s`).
    pub prior: f64,
    /// Residual statistics over every pair of every run.
    pub residuals: ResidualStats,
    /// Per run.
    pub runs: Vec<RunEvaluation>,
}

/// One associated radar–LiDAR pair at θ (for diagnostics and plots).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pair {
    /// Index of the run in [`CalibrationData::summary`].
    pub run: usize,
    /// Index of the segment within the run.
    pub segment: usize,
    /// LiDAR frame time, ns (common time base).
    pub t_ns: i64,
    /// Calibrated radar position `(east_m, north_m)`.
    pub radar_m: [f64; 2],
    /// LiDAR position `(east_m, north_m)`.
    pub lidar_m: [f64; 2],
    /// Residual `e_k`, m.
    pub residual_m: f64,
}

/// Every associated pair at θ, in run, segment and time order (the same association as
/// [`objective`]).
pub fn pairs(
    data: &CalibrationData,
    opts: &CalibrationOptions,
    theta: &RadarCalibration,
) -> Vec<Pair> {
    let pl = placement(data, opts, theta);
    let mut sc = Scratch::default();
    let mut out = Vec::new();
    for (ri, run) in data.runs.iter().enumerate() {
        for (si, seg) in run.segments.iter().enumerate() {
            for f in seg.frames.iter().step_by(opts.frame_stride.max(1)) {
                sc.radar.clear();
                radar_at(run, f.t_ns, &pl, &mut sc.radar);
                let lidar = seg.points.get(f.start..f.end).unwrap_or(&[]);
                let radar = &sc.radar;
                associate(radar, lidar, opts.gate_m, &mut sc.assoc, &mut |r, c, d| {
                    out.push(Pair {
                        run: ri,
                        segment: si,
                        t_ns: f.t_ns,
                        radar_m: radar[r],
                        lidar_m: lidar[c],
                        residual_m: d,
                    });
                });
            }
        }
    }
    out
}

/// Per-evaluation buffers.
#[derive(Default)]
struct Scratch {
    radar: Vec<[f64; 2]>,
    residuals: Vec<f64>,
    assoc: AssocScratch,
}

/// `J_s(θ)` without the prior, and its parts.
fn segment_terms(
    data_run: &crate::data::RunData,
    seg: &SegmentData,
    opts: &CalibrationOptions,
    pl: &Placement,
    sc: &mut Scratch,
    pooled: Option<&mut Vec<f64>>,
) -> SegmentEvaluation {
    sc.residuals.clear();
    let stride = opts.frame_stride.max(1);
    let mut frames = 0;
    let mut capacity = 0;
    let g = opts.gate_m;
    for f in seg.frames.iter().step_by(stride) {
        frames += 1;
        sc.radar.clear();
        radar_at(data_run, f.t_ns, pl, &mut sc.radar);
        let lidar = seg.points.get(f.start..f.end).unwrap_or(&[]);
        let [x0, y0, x1, y1] = f.bbox_m;
        let near = sc
            .radar
            .iter()
            .filter(|p| p[0] >= x0 - g && p[0] <= x1 + g && p[1] >= y0 - g && p[1] <= y1 + g)
            .count();
        capacity += near.min(lidar.len());
        let residuals = &mut sc.residuals;
        associate(
            &sc.radar,
            lidar,
            opts.gate_m,
            &mut sc.assoc,
            &mut |_, _, d| residuals.push(d),
        );
    }
    if let Some(p) = pooled {
        p.extend_from_slice(&sc.residuals);
    }
    let w = &opts.residuals;
    let n = sc.residuals.len();
    let stats = residual_stats(&mut sc.residuals, w.trim_fraction).unwrap_or(ResidualStats {
        pairs: 0,
        rmse_m: opts.gate_m,
        rmse_trimmed_m: opts.gate_m,
        median_m: opts.gate_m,
        p90_m: opts.gate_m,
    });
    let s = &opts.short;
    let cap = capacity as f64;
    let n_min = cap.min((s.min_pairs as f64).max(s.min_fraction * cap));
    let shortage = if n_min > 0.0 {
        (1.0 - n as f64 / n_min).max(0.0)
    } else {
        0.0
    };
    let short = s.weight_m * shortage * shortage;
    let objective = stats.rmse_trimmed_m
        + w.median_weight * stats.median_m
        + w.p90_weight * stats.p90_m
        + short;
    SegmentEvaluation {
        kind: seg.kind,
        start_ns: seg.start_ns,
        end_ns: seg.end_ns,
        frames,
        capacity,
        residuals: stats,
        short,
        objective,
    }
}

fn placement(
    data: &CalibrationData,
    opts: &CalibrationOptions,
    theta: &RadarCalibration,
) -> Placement {
    let (sin, cos) = theta.yaw_rad.sin_cos();
    Placement {
        dt_ns: theta.dt_ns,
        cos,
        sin,
        dx_m: theta.dx_m,
        dy_m: theta.dy_m,
        face_offset_m: opts.face_offset_m(data),
        window_ns: opts.window_ns,
        max_scan_gap_ns: opts.max_scan_gap_ns,
        mode: opts.temporal,
    }
}

/// `J_joint(θ)` (eq. calibration_objective): what the optimisers minimise. Options are used as
/// given (call [`CalibrationOptions::validate`] first); a zero `frame_stride` counts as 1.
pub fn objective(
    data: &CalibrationData,
    opts: &CalibrationOptions,
    theta: &RadarCalibration,
) -> f64 {
    let pl = placement(data, opts, theta);
    let prior = opts.prior.value(theta);
    let mut sc = Scratch::default();
    let mut total = 0.0;
    for run in &data.runs {
        let sum: f64 = run
            .segments
            .iter()
            .map(|seg| segment_terms(run, seg, opts, &pl, &mut sc, None).objective)
            .sum();
        total += sum / run.segments.len().max(1) as f64;
    }
    total / data.runs.len().max(1) as f64 + prior
}

/// The joint objective at θ with every segment's terms and the pooled residual statistics.
/// `evaluate(..).objective` equals [`objective`].
pub fn evaluate(
    data: &CalibrationData,
    opts: &CalibrationOptions,
    theta: &RadarCalibration,
) -> Evaluation {
    let pl = placement(data, opts, theta);
    let prior = opts.prior.value(theta);
    let mut sc = Scratch::default();
    let mut pooled = Vec::new();
    let mut runs = Vec::new();
    let mut total = 0.0;
    for run in &data.runs {
        let mut segments = Vec::new();
        for seg in &run.segments {
            let mut s = segment_terms(run, seg, opts, &pl, &mut sc, Some(&mut pooled));
            s.objective += prior;
            segments.push(s);
        }
        let objective =
            segments.iter().map(|s| s.objective).sum::<f64>() / segments.len().max(1) as f64;
        total += objective - prior;
        runs.push(RunEvaluation {
            name: run.name.clone(),
            objective,
            segments,
        });
    }
    Evaluation {
        theta: *theta,
        objective: total / data.runs.len().max(1) as f64 + prior,
        prior,
        residuals: residual_stats(&mut pooled, opts.residuals.trim_fraction).unwrap_or_default(),
        runs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn statistics_of_known_residuals() {
        // 1..=10: the largest 10 % is the single 10.
        let mut v: Vec<f64> = (1..=10).rev().map(f64::from).collect();
        let Some(s) = residual_stats(&mut v, 0.1) else {
            panic!("no stats")
        };
        let want_trim = ((1..=9).map(|k| f64::from(k * k)).sum::<f64>() / 9.0).sqrt();
        assert!((s.rmse_trimmed_m - want_trim).abs() < 1e-12);
        let want_all = ((1..=10).map(|k| f64::from(k * k)).sum::<f64>() / 10.0).sqrt();
        assert!((s.rmse_m - want_all).abs() < 1e-12);
        assert!((s.median_m - 5.5).abs() < 1e-12);
        assert!((s.p90_m - 9.1).abs() < 1e-12);
        assert_eq!(s.pairs, 10);
        // Fewer than 10 residuals trim nothing; one residual is its own everything.
        let mut few = vec![3.0, 1.0, 2.0];
        let Some(f) = residual_stats(&mut few, 0.1) else {
            panic!("no stats")
        };
        assert!((f.rmse_trimmed_m - f.rmse_m).abs() < 1e-12);
        let mut one = vec![2.5];
        assert_eq!(residual_stats(&mut one, 0.1).map(|s| s.p90_m), Some(2.5));
        assert_eq!(residual_stats(&mut [], 0.1), None);
    }
}
