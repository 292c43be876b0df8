//! The paper's robustness experiments (Results,
//! "Robustness and Sensitivity Analysis") on the evaluation split.
//!
//! - **rate** (`tab:lidar_refresh_rate_ablation`): LiDAR made available at 10, 5, 3, 2, 1 and
//!   0.5 Hz; each fusion-relevant method (LiDAR, SEKF, AEKF) with the full-rate and the 1 Hz
//!   tune; RMSE with its change against the best method×tune at that rate, MAE, match rate;
//!   beside them the pooled RMSE and the whole-scene metrics (when the dataset has ground truth).
//! - **occlusion** (`tab:lidar_occlusion_ablation`): LiDAR detections within 2.5 m of the target
//!   reference removed for 3, 5, 7 and 10 s windows starting at 25, 50 and 75 % of every
//!   segment; metrics over the window's samples only, averaged over windows, with the change
//!   against the same windows without occlusion (the sticky matcher runs over the whole segment
//!   in both, so the window starts from the state the track really had).
//! - **motion** (`tab:motion_bin_rmse_fulltune`): pooled RMSE per motion bin per LiDAR rate with
//!   the full-rate tune.

use roadfuse_data::manifest::Split;
use roadfuse_data::recording::Occlusion;
use roadfuse_eval::{Match, Metrics, SceneMetrics};
use roadfuse_fusion::config::Method;
use serde::Serialize;

use crate::eval::{run_methods, summarize};
use crate::{Experiment, Hooks, Job, Result, SegmentResult, Variant};

/// The paper's LiDAR rates, Hz (10 Hz is the full rate).
pub const RATES_HZ: [f64; 6] = [10.0, 5.0, 3.0, 2.0, 1.0, 0.5];
/// The paper's occlusion durations, s.
pub const OCCLUSION_S: [f64; 4] = [3.0, 5.0, 7.0, 10.0];
/// Occlusion window starts as fractions of the segment.
pub const OCCLUSION_STARTS: [f64; 3] = [0.25, 0.5, 0.75];
/// Occlusion radius around the target reference, m.
pub const OCCLUSION_RADIUS_M: f64 = 2.5;

/// One row of the rate table.
#[derive(Debug, Clone, Serialize)]
pub struct RateRow {
    /// LiDAR rate, Hz.
    pub rate_hz: f64,
    /// Method.
    pub method: String,
    /// Tune.
    pub tune: String,
    /// Segment-averaged RMSE, m.
    pub rmse_m: f64,
    /// Standard deviation of the per-segment RMSE behind `rmse_m`, m (the rate plot's error
    /// bars).
    pub rmse_sd_m: f64,
    /// Relative RMSE change against the best row at this rate, %.
    pub delta_pct: f64,
    /// Segment-averaged MAE, m.
    pub mae_m: f64,
    /// Segment-averaged match rate.
    pub match_rate: f64,
    /// Pooled metrics per motion bin (stationary, slow, moving).
    pub bins: [Metrics; 3],
    /// RMSE pooled over every sample, m.
    pub rmse_pooled_m: f64,
    /// Whole-scene metrics (`None`: no ground truth).
    pub scene: Option<SceneMetrics>,
}

/// The rate experiment over `tunes` (each row one rate × method × tune).
pub fn rate(
    exp: &Experiment,
    methods: &[Method],
    tunes: &[&str],
    rates: &[f64],
    hooks: &Hooks<'_>,
) -> Result<Vec<RateRow>> {
    let runs = exp.scored_runs(Split::Evaluation)?;
    let mut rows = Vec::new();
    for &hz in rates {
        let variant = Variant {
            rate_hz: (hz < 10.0).then_some(hz),
            ..Variant::default()
        };
        let first = rows.len();
        for tune in tunes {
            let per = run_methods(exp, methods, tune, &runs, &variant, hooks)?;
            for (m, segs) in methods.iter().zip(&per) {
                let r = summarize(*m, tune, segs);
                rows.push(RateRow {
                    rate_hz: hz,
                    method: m.name().to_owned(),
                    tune: (*tune).to_owned(),
                    rmse_m: r.overall.rmse_mean_m,
                    rmse_sd_m: r.overall.rmse_std_m,
                    delta_pct: f64::NAN,
                    mae_m: r.overall.mae_mean_m,
                    match_rate: r.overall.match_rate_mean,
                    bins: r.overall.pooled_bins,
                    rmse_pooled_m: r.overall.pooled.rmse_m,
                    scene: r.scene,
                });
            }
        }
        let best = rows[first..]
            .iter()
            .map(|r| r.rmse_m)
            .filter(|v| v.is_finite())
            .fold(f64::INFINITY, f64::min);
        for r in &mut rows[first..] {
            r.delta_pct = 100.0 * (r.rmse_m / best - 1.0);
        }
    }
    Ok(rows)
}

/// One row of the occlusion table.
#[derive(Debug, Clone, Serialize)]
pub struct OcclusionRow {
    /// Occlusion duration, s.
    pub duration_s: f64,
    /// Method.
    pub method: String,
    /// Windows averaged (segments × start positions that fit).
    pub windows: usize,
    /// Mean RMSE inside the windows, m.
    pub rmse_m: f64,
    /// Change against the same windows without occlusion, m.
    pub rmse_delta_m: f64,
    /// Mean MAE inside the windows, m.
    pub mae_m: f64,
    /// Change of the MAE, m.
    pub mae_delta_m: f64,
    /// Mean match rate inside the windows.
    pub match_rate: f64,
    /// Change of the match rate (absolute).
    pub match_delta: f64,
    /// RMSE pooled over every window's samples, m.
    pub rmse_pooled_m: f64,
    /// Change of the pooled RMSE against the same windows without occlusion, m.
    pub rmse_pooled_delta_m: f64,
}

/// The windows of one duration at one start fraction, one per segment that fits it.
fn windows(exp: &Experiment, run: usize, duration_s: f64, start: f64) -> Vec<Occlusion> {
    let d_ns = (duration_s * 1e9) as i64;
    exp.runs[run]
        .segments
        .iter()
        .filter_map(|s| {
            let len = s.end_ns - s.start_ns;
            let t0 = s.start_ns + (start * len as f64) as i64;
            (t0 + d_ns <= s.end_ns).then_some(Occlusion {
                start_ns: t0,
                end_ns: t0 + d_ns,
                radius_m: OCCLUSION_RADIUS_M,
            })
        })
        .collect()
}

/// The samples of run `run`'s segments in `segs` inside each window of `w` (one window per
/// segment; windows without a segment are left out).
fn window_samples(segs: &[SegmentResult], run: &str, w: &[Occlusion]) -> Vec<Vec<Match>> {
    w.iter()
        .filter_map(|o| {
            let seg = segs.iter().find(|s| {
                s.run == run && s.segment.start_ns <= o.start_ns && o.end_ns <= s.segment.end_ns
            })?;
            Some(
                seg.matches
                    .iter()
                    .filter(|m| (o.start_ns..=o.end_ns).contains(&m.t_ns))
                    .copied()
                    .collect(),
            )
        })
        .collect()
}

fn mean(xs: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = xs.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// The occlusion experiment.
pub fn occlusion(
    exp: &Experiment,
    methods: &[Method],
    tune: &str,
    durations_s: &[f64],
    hooks: &Hooks<'_>,
) -> Result<Vec<OcclusionRow>> {
    let runs = exp.scored_runs(Split::Evaluation)?;
    // The same jobs without occlusion: one per run and method.
    let base = run_methods(exp, methods, tune, &runs, &Variant::default(), hooks)?;
    let mut rows = Vec::new();
    for &dur in durations_s {
        // (method, occluded, baseline) samples of every window of this duration.
        let mut occluded: Vec<Vec<Vec<Match>>> = vec![Vec::new(); methods.len()];
        let mut baseline: Vec<Vec<Vec<Match>>> = vec![Vec::new(); methods.len()];
        for &start in &OCCLUSION_STARTS {
            let mut jobs = Vec::new();
            let mut job_windows = Vec::new();
            for m in methods {
                let cfg = exp.config(*m, tune)?;
                for &run in &runs {
                    let w = windows(exp, run, dur, start);
                    jobs.push(Job {
                        run,
                        cfg: cfg.clone(),
                        variant: Variant {
                            occlusions: w.clone(),
                            ..Variant::default()
                        },
                    });
                    job_windows.push(w);
                }
            }
            let what = format!("occlusion {dur}s@{:.0}%", start * 100.0);
            let out = exp.run_jobs(&what, &jobs, hooks)?;
            for (k, o) in out.iter().enumerate() {
                let mi = k / runs.len();
                let w = &job_windows[k];
                let name = &exp.runs[runs[k % runs.len()]].name;
                occluded[mi].extend(window_samples(&o.segments, name, w));
                baseline[mi].extend(window_samples(&base[mi], name, w));
            }
        }
        for (mi, m) in methods.iter().enumerate() {
            let per_window = |w: &[Vec<Match>]| -> Vec<Metrics> {
                w.iter().map(|s| Metrics::of(s, None)).collect()
            };
            let pooled = |w: &[Vec<Match>]| Metrics::of(&w.concat(), None).rmse_m;
            let (o, b) = (&per_window(&occluded[mi]), &per_window(&baseline[mi]));
            let pooled_o = pooled(&occluded[mi]);
            let rmse = mean(o.iter().map(|x| x.rmse_m));
            let mae = mean(o.iter().map(|x| x.mae_m));
            let rate = mean(o.iter().map(|x| x.match_rate));
            rows.push(OcclusionRow {
                duration_s: dur,
                method: m.name().to_owned(),
                windows: o.len(),
                rmse_m: rmse,
                rmse_delta_m: rmse - mean(b.iter().map(|x| x.rmse_m)),
                mae_m: mae,
                mae_delta_m: mae - mean(b.iter().map(|x| x.mae_m)),
                match_rate: rate,
                match_delta: rate - mean(b.iter().map(|x| x.match_rate)),
                rmse_pooled_m: pooled_o,
                rmse_pooled_delta_m: pooled_o - pooled(&baseline[mi]),
            });
        }
    }
    Ok(rows)
}
