//! The paper's grid-based fine-tuning (Methods, "Evaluation Procedure": "grid-based
//! fine-tuning on a separately reserved calibration dataset") of (γ, σ_a, σ_ψ̇, σ_r, σ_l) for one
//! method, on the calibration split only, parallel over the cores, writing a method table in the
//! format of `config/methods.toml`.
//!
//! Selection: the paper does not state its criterion. A configuration that loses the target is
//! not a better localiser even when the samples it keeps are accurate, so the winner is the
//! lowest segment-averaged RMSE among the configurations whose mean match rate is within
//! `match_tolerance` of the best match rate of the grid. The pooled RMSE and the whole-scene
//! metrics of every grid point are reported beside it (they do not take part in the choice).

use std::path::Path;

use roadfuse_data::manifest::Split;
use roadfuse_eval::SceneMetrics;
use roadfuse_fusion::config::{Method, MethodParams, MethodsFile};
use serde::{Deserialize, Serialize};

use crate::error::Context as _;
use crate::eval::summarize;
use crate::{Experiment, ExperimentError, Hooks, Job, Result, Variant};

/// The values tried per parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Grid {
    /// Association gate γ on d².
    pub gate: Vec<f64>,
    /// Process noise σ_a, m/s².
    pub sigma_a_mps2: Vec<f64>,
    /// Yaw-rate noise σ_ψ̇, rad/s.
    pub sigma_yaw_rate_radps: Vec<f64>,
    /// Radar position noise σ_r, m.
    pub sigma_radar_m: Vec<f64>,
    /// LiDAR position noise σ_l, m.
    pub sigma_lidar_m: Vec<f64>,
    /// Configurations whose match rate is within this of the best are eligible.
    pub match_tolerance: f64,
}

impl Default for Grid {
    fn default() -> Self {
        // Brackets around the paper's tables (tab:final_tuned_parameters and
        // tab:final_tuned_1hz_parameters).
        Self {
            gate: vec![16.0, 28.0, 44.0],
            sigma_a_mps2: vec![2.5, 4.5, 8.0],
            sigma_yaw_rate_radps: vec![0.25, 0.45, 0.8],
            sigma_radar_m: vec![1.5, 4.0, 9.0],
            sigma_lidar_m: vec![0.5, 0.8, 1.2],
            match_tolerance: 0.01,
        }
    }
}

impl Grid {
    /// Reads and checks a grid file (TOML with any of the parameters as arrays).
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).context_with(|| format!("reading {}", path.display()))?;
        let g: Grid = toml::from_str(&text).context_with(|| format!("{}", path.display()))?;
        g.validate(&path.display().to_string())?;
        Ok(g)
    }

    /// Every problem at once.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let mut p = Vec::new();
        for (k, v) in [
            ("gate", &self.gate),
            ("sigma_a_mps2", &self.sigma_a_mps2),
            ("sigma_yaw_rate_radps", &self.sigma_yaw_rate_radps),
            ("sigma_radar_m", &self.sigma_radar_m),
            ("sigma_lidar_m", &self.sigma_lidar_m),
        ] {
            if v.is_empty() {
                p.push(format!("{origin}: {k}: needs at least one value"));
            }
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                p.push(format!("{origin}: {k}: values must be > 0, got {x}"));
            }
        }
        if !(0.0..=1.0).contains(&self.match_tolerance) {
            p.push(format!(
                "{origin}: match_tolerance: must be in [0, 1], got {}",
                self.match_tolerance
            ));
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(ExperimentError::Invalid(p.join("\n")))
        }
    }

    /// Every parameter combination the method uses (σ of a sensor it does not use is omitted).
    pub fn points(&self, method: Method) -> Vec<MethodParams> {
        let radar: Vec<Option<f64>> = if method.uses("radar") {
            self.sigma_radar_m.iter().map(|v| Some(*v)).collect()
        } else {
            vec![None]
        };
        let lidar: Vec<Option<f64>> = if method.uses("lidar") {
            self.sigma_lidar_m.iter().map(|v| Some(*v)).collect()
        } else {
            vec![None]
        };
        let mut out = Vec::new();
        for &gate in &self.gate {
            for &sigma_a_mps2 in &self.sigma_a_mps2 {
                for &sigma_yaw_rate_radps in &self.sigma_yaw_rate_radps {
                    for &sigma_radar_m in &radar {
                        for &sigma_lidar_m in &lidar {
                            out.push(MethodParams {
                                gate,
                                sigma_a_mps2,
                                sigma_yaw_rate_radps,
                                sigma_radar_m,
                                sigma_lidar_m,
                                source: None,
                                motion: Default::default(),
                                estimator: Default::default(),
                                sigma_m: Default::default(),
                                groups: None,
                            });
                        }
                    }
                }
            }
        }
        out
    }
}

/// One grid point's score on the calibration split.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    /// The parameters.
    pub params: MethodParams,
    /// Segment-averaged RMSE, m.
    pub rmse_m: f64,
    /// Segment-averaged MAE, m.
    pub mae_m: f64,
    /// Segment-averaged match rate.
    pub match_rate: f64,
    /// RMSE pooled over every sample, m.
    pub rmse_pooled_m: f64,
    /// Whole-scene metrics (`None`: no ground truth).
    pub scene: Option<SceneMetrics>,
}

/// The outcome of a grid search.
#[derive(Debug, Clone, Serialize)]
pub struct TuneResult {
    /// The method.
    pub method: String,
    /// LiDAR rate tuned for.
    pub lidar_rate_hz: Option<f64>,
    /// Runs used.
    pub runs: usize,
    /// Every grid point, best first.
    pub scored: Vec<Scored>,
    /// Index of the winner in `scored` (always 0).
    pub best: usize,
}

/// Scores every grid point on the calibration runs of `exp`.
pub fn grid_search(
    exp: &Experiment,
    method: Method,
    grid: &Grid,
    lidar_rate_hz: Option<f64>,
    hooks: &Hooks<'_>,
) -> Result<TuneResult> {
    let runs = exp.runs_of(Split::Calibration);
    if runs.is_empty() {
        return Err(ExperimentError::Invalid(format!(
            "{} has no calibration runs to tune on",
            exp.dataset.display()
        )));
    }
    let points = grid.points(method);
    let mut methods = exp.loaded.methods.clone();
    let mut jobs = Vec::with_capacity(points.len() * runs.len());
    let variant = Variant {
        rate_hz: lidar_rate_hz,
        ..Variant::default()
    };
    for (k, p) in points.iter().enumerate() {
        // Each grid point as a one-method tune, resolved like the shipped tables.
        let name = format!("grid{k}");
        methods
            .tune
            .entry(name.clone())
            .or_default()
            .insert(method.name().to_owned(), p.clone());
        let cfg = roadfuse_fusion::config::resolve(
            &exp.loaded.sensors,
            &exp.loaded.tracker,
            &methods,
            "tune grid",
            method,
            &name,
        )?;
        for &run in &runs {
            jobs.push(Job {
                run,
                cfg: cfg.clone(),
                variant: variant.clone(),
            });
        }
    }
    let out = exp.run_jobs(&format!("tune {method}"), &jobs, hooks)?;
    let mut scored: Vec<Scored> = points
        .iter()
        .zip(out.chunks(runs.len()))
        .map(|(p, chunk)| {
            let segs: Vec<_> = chunk.iter().flat_map(|o| o.segments.clone()).collect();
            let r = summarize(method, "grid", &segs);
            Scored {
                params: p.clone(),
                rmse_m: r.overall.rmse_mean_m,
                mae_m: r.overall.mae_mean_m,
                match_rate: r.overall.match_rate_mean,
                rmse_pooled_m: r.overall.pooled.rmse_m,
                scene: r.scene,
            }
        })
        .collect();
    let best_match = scored
        .iter()
        .map(|s| s.match_rate)
        .filter(|m| m.is_finite())
        .fold(0.0, f64::max);
    let eligible =
        |s: &Scored| s.rmse_m.is_finite() && s.match_rate >= best_match - grid.match_tolerance;
    scored.sort_by(|a, b| {
        eligible(b)
            .cmp(&eligible(a))
            .then(a.rmse_m.total_cmp(&b.rmse_m))
    });
    Ok(TuneResult {
        method: method.name().to_owned(),
        lidar_rate_hz,
        runs: runs.len(),
        scored,
        best: 0,
    })
}

/// The `[tune.<name>.<method>]` table of a result.
pub fn method_table(result: &TuneResult, name: &str, dataset: &Path) -> Result<String> {
    let Some(best) = result.scored.get(result.best) else {
        return Err(ExperimentError::Invalid("the grid was empty".into()));
    };
    let mut p = best.params.clone();
    p.source = Some(format!(
        "roadfuse tune on {} (calibration split, {} runs{}): RMSE {:.3} m, match {:.3}, best of {}",
        dataset.display(),
        result.runs,
        result
            .lidar_rate_hz
            .map_or(String::new(), |hz| format!(", LiDAR at {hz} Hz")),
        best.rmse_m,
        best.match_rate,
        result.scored.len()
    ));
    let mut file = MethodsFile::default();
    file.tune
        .entry(name.to_owned())
        .or_default()
        .insert(result.method.clone(), p);
    let body = toml::to_string(&file).context_with(|| "serialising the method table".into())?;
    // Round-trip through the real parser: what we write must load.
    MethodsFile::from_toml(&body, "the written table")
        .map_err(|e| ExperimentError::Invalid(e.to_string()))?;
    Ok(body)
}
