//! Calibrating every radar of a dataset (what `roadfuse calibrate` runs): for each radar the
//! dataset declares (or those asked for), its calibration runs are loaded with its declared
//! reference point and pole ([`crate::data`]), θ is estimated with [`calibrate`] (paper,
//! Methods, "Temporal and Spatial Calibration", eq. calibration_optimization) against the same
//! reference (the CV LiDAR), and compared with the simulator's truth when the dataset carries
//! `truth/calibration.toml`. [`calibration_set`] turns the estimates into the `calibration.toml`
//! the radar driver reads, a θ per radar.

use std::path::Path;
use std::time::Instant;

use roadfuse_data::manifest::Manifest;
use roadfuse_data::transform::{CalibrationSet, RadarCalibration};
use serde::Serialize;

use crate::data::{LoadOptions, RadarInfo, load_calibration_data};
use crate::options::CalibrationOptions;
use crate::{CalibError, CalibrationResult, Progress, calibrate, objective};

/// What [`estimate_radars`] is told.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EstimateOptions {
    /// How each radar's runs are read (its `radar` is ignored: every radar is loaded in turn).
    pub load: LoadOptions,
    /// The estimation's options, the same for every radar (its `radar_face_offset_m`, when
    /// set, overrides every radar's declared reference point).
    pub calibration: CalibrationOptions,
    /// The radars to calibrate, by name; empty = every radar the dataset declares, in order.
    pub radars: Vec<String>,
}

/// One radar's estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RadarEstimate {
    /// The radar: name, declared reference point and pole.
    pub radar: RadarInfo,
    /// The face-to-centre offset used, m (the declaration's, or the override).
    pub face_offset_m: f64,
    /// The estimate and its diagnostics.
    pub result: CalibrationResult,
    /// The objective at the identity θ (no calibration), for comparison.
    pub identity_objective: f64,
    /// The true θ, when the dataset's `truth/calibration.toml` has one for this radar.
    pub truth: Option<RadarCalibration>,
    /// |estimate − truth| per component: m, m, degrees, ms.
    pub error: Option<[f64; 4]>,
    /// Runs left out, each `run: reason`.
    pub skipped: Vec<String>,
    /// Wall time of this radar's loading and estimation, s.
    pub wall_s: f64,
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

/// The simulator's truth of the dataset at `dataset`, when it has one.
pub fn read_truth(dataset: &Path) -> Result<Option<CalibrationSet>, CalibError> {
    let path = dataset.join("truth").join("calibration.toml");
    if !path.is_file() {
        return Ok(None);
    }
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|e| CalibError::Truth {
        path: origin.clone(),
        message: e.to_string(),
    })?;
    CalibrationSet::from_toml(&text, &origin)
        .map(Some)
        .map_err(|message| CalibError::Truth {
            path: origin,
            message,
        })
}

/// Estimates θ of every radar asked for (`opts.radars`, default all declared), one after the
/// other. `progress(radar, p)` reports each radar's optimiser progress; `stop()` ends the
/// search of the radar being estimated with its best so far (`result.interrupted`), and no
/// later radar is started: the estimates returned then end with the interrupted one. An
/// unknown radar name is an error naming the dataset's radars.
pub fn estimate_radars(
    dataset: &Path,
    opts: &EstimateOptions,
    progress: &dyn Fn(&str, Progress),
    stop: &dyn Fn() -> bool,
) -> Result<Vec<RadarEstimate>, CalibError> {
    let path = dataset.display().to_string();
    let manifest = Manifest::load(dataset).map_err(|e| CalibError::Manifest {
        path: path.clone(),
        message: e.to_string(),
    })?;
    let declared: Vec<String> = manifest.radar_decls().into_iter().map(|r| r.name).collect();
    let names = if opts.radars.is_empty() {
        declared.clone()
    } else {
        opts.radars.clone()
    };
    let unknown: Vec<&String> = names.iter().filter(|n| !declared.contains(n)).collect();
    if !unknown.is_empty() {
        return Err(CalibError::Manifest {
            path,
            message: format!(
                "no radar {} (its radars: {})",
                unknown
                    .iter()
                    .map(|n| format!("{n:?}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                declared.join(", ")
            ),
        });
    }
    opts.calibration.validate().map_err(CalibError::Options)?;
    let truth = read_truth(dataset)?;
    let mut out = Vec::new();
    for name in &names {
        let start = Instant::now();
        let load = LoadOptions {
            radar: Some(name.clone()),
            ..opts.load.clone()
        };
        let data = load_calibration_data(dataset, &load)?;
        let result = calibrate(&data, &opts.calibration, &|p| progress(name, p), stop)?;
        let identity_objective = objective(&data, &opts.calibration, &RadarCalibration::default());
        let truth = truth.as_ref().and_then(|t| t.theta_of(name));
        let error = truth.map(|t| {
            let (e, t) = (in_units(&result.theta), in_units(&t));
            [0, 1, 2, 3].map(|k| (e[k] - t[k]).abs())
        });
        let interrupted = result.interrupted;
        out.push(RadarEstimate {
            radar: data.radar().clone(),
            face_offset_m: opts.calibration.face_offset_m(&data),
            result,
            identity_objective,
            truth,
            error,
            skipped: data.skipped().to_vec(),
            wall_s: start.elapsed().as_secs_f64(),
        });
        if interrupted {
            break;
        }
    }
    Ok(out)
}

/// The calibration file of the estimates: every radar's θ.
pub fn calibration_set(estimates: &[RadarEstimate]) -> CalibrationSet {
    estimates
        .iter()
        .map(|e| (e.radar.name.clone(), e.result.theta))
        .collect()
}
