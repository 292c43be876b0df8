//! The radar's θ = (Δx, Δy, ψ, Δt) from a dataset's calibration runs with `roadfuse-calib`
//! (paper, "Temporal and Spatial Calibration"), the error against the simulator's truth when
//! the dataset carries `truth/calibration.toml`, and the calibration file's text.

use std::path::Path;

use roadfuse_calib::{
    CalibrationOptions, CalibrationResult, LoadOptions, calibrate, load_calibration_data,
};
use roadfuse_data::transform::{CalibrationFile, RadarCalibration};
use serde::Serialize;

use crate::error::Context as _;
use crate::{Hooks, Progress, Result, read_calibration};

/// The outcome, with the error against a known truth.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationReport {
    /// The estimate and its diagnostics.
    pub result: CalibrationResult,
    /// The true θ, when the dataset has one.
    pub truth: Option<RadarCalibration>,
    /// |estimate − truth| per component: m, m, degrees, ms.
    pub error: Option<[f64; 4]>,
    /// The objective at the identity θ (no calibration), for comparison.
    pub identity_objective: f64,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Estimates θ for a dataset, reporting [`Progress::Calibration`]; the stop hook ends the
/// search with the best so far (`result.interrupted`). `seed` overrides the differential
/// evolution's.
pub fn estimate(dataset: &Path, seed: Option<u64>, hooks: &Hooks<'_>) -> Result<CalibrationReport> {
    let start = std::time::Instant::now();
    let data = load_calibration_data(dataset, &LoadOptions::default())
        .context_with(|| format!("loading the calibration runs of {}", dataset.display()))?;
    let mut opts = CalibrationOptions::default();
    if let Some(s) = seed {
        opts.de.seed = s;
    }
    let progress = hooks.progress;
    let result = calibrate(
        &data,
        &opts,
        &|p| progress(Progress::Calibration(p)),
        hooks.stop,
    )?;
    let truth_path = dataset.join("truth").join("calibration.toml");
    let truth = if truth_path.is_file() {
        Some(read_calibration(&truth_path)?)
    } else {
        None
    };
    let error = truth.map(|t| {
        let (e, t) = (in_units(&result.theta), in_units(&t));
        [0, 1, 2, 3].map(|k| (e[k] - t[k]).abs())
    });
    let identity_objective = roadfuse_calib::objective(&data, &opts, &RadarCalibration::default());
    Ok(CalibrationReport {
        result,
        truth,
        error,
        identity_objective,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// θ in the units it is shown in: Δx m, Δy m, ψ degrees, Δt ms.
pub fn in_units(t: &RadarCalibration) -> [f64; 4] {
    [
        t.dx_m,
        t.dy_m,
        t.yaw_rad.to_degrees(),
        t.dt_ns as f64 * 1e-6,
    ]
}

/// The calibration file's text for θ.
pub fn calibration_toml(r: &CalibrationReport, dataset: &Path) -> String {
    CalibrationFile {
        radar: r.result.theta,
    }
    .to_toml(&format!(
        "roadfuse calibrate on {} ({}; J = {:.4}, {} pairs)",
        dataset.display(),
        if r.result.interrupted {
            "interrupted: best so far"
        } else {
            "DE + Powell"
        },
        r.result.objective,
        r.result.evaluation.residuals.pairs
    ))
}
