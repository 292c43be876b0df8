//! Every radar's θ = (Δx, Δy, ψ, Δt) from a dataset's calibration runs with `roadfuse-calib`
//! (paper, "Temporal and Spatial Calibration", [`roadfuse_calib::estimate_radars`]): one
//! estimate per radar the dataset declares, each with its error against the simulator's truth
//! when the dataset carries `truth/calibration.toml`, and the calibration file's text.

use std::path::Path;

use roadfuse_calib::estimate::{EstimateOptions, RadarEstimate, calibration_set, estimate_radars};

use crate::error::Context as _;
use crate::{Hooks, Progress, Result};

pub use roadfuse_calib::estimate::in_units;

/// Estimates θ of every radar of a dataset, reporting [`Progress::Calibration`]; the stop hook
/// ends the search with the best so far (`result.interrupted`) and starts no further radar.
/// `seed` overrides the differential evolution's.
pub fn estimate(
    dataset: &Path,
    seed: Option<u64>,
    hooks: &Hooks<'_>,
) -> Result<Vec<RadarEstimate>> {
    let mut opts = EstimateOptions::default();
    if let Some(s) = seed {
        opts.calibration.de.seed = s;
    }
    let progress = hooks.progress;
    estimate_radars(
        dataset,
        &opts,
        &|_, p| progress(Progress::Calibration(p)),
        hooks.stop,
    )
    .context_with(|| format!("calibrating the radars of {}", dataset.display()))
}

/// The calibration file's text for the estimates (every radar's θ).
pub fn calibration_toml(estimates: &[RadarEstimate], dataset: &Path) -> String {
    let how: Vec<String> = estimates
        .iter()
        .map(|r| {
            format!(
                "{}: {}, J = {:.4}, {} pairs",
                r.radar.name,
                if r.result.interrupted {
                    "interrupted: best so far"
                } else {
                    "DE + Powell"
                },
                r.result.objective,
                r.result.evaluation.residuals.pairs
            )
        })
        .collect();
    calibration_set(estimates).to_toml(&format!(
        "roadfuse calibrate on {} ({})",
        dataset.display(),
        how.join("; ")
    ))
}
