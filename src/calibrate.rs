//! `roadfuse calibrate`: estimates the radar's θ = (Δx, Δy, ψ, Δt) from the calibration runs
//! with `roadfuse-calib` (paper, "Temporal and Spatial Calibration") and writes it to the
//! calibration file the radar driver reads. When the dataset carries the simulator's
//! `truth/calibration.toml`, the error against it is printed too.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::{Context, Result};
use roadfuse_calib::{
    CalibrationOptions, CalibrationResult, LoadOptions, Progress, calibrate, load_calibration_data,
};
use roadfuse_data::transform::{CalibrationFile, RadarCalibration};
use serde::Serialize;

use crate::experiment::{progress_bar, read_calibration, stop_flag};

/// Options of `roadfuse calibrate`.
#[derive(clap::Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// Dataset folder (its calibration split is used).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Where to write θ (default: `<dataset>/calibration.toml`, which `roadfuse run`, `eval`
    /// and the radar driver pick up).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the differential evolution.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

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

/// Estimates θ for a dataset with a progress bar; Ctrl-C ends the search with the best so far.
pub fn run_calibration(dataset: &Path, seed: Option<u64>) -> Result<CalibrationReport> {
    let start = std::time::Instant::now();
    let data = load_calibration_data(dataset, &LoadOptions::default())
        .with_context(|| format!("loading the calibration runs of {}", dataset.display()))?;
    let mut opts = CalibrationOptions::default();
    if let Some(s) = seed {
        opts.de.seed = s;
    }
    let bar = progress_bar("calibrate", opts.de.generations as u64);
    let stop = stop_flag();
    let result = calibrate(
        &data,
        &opts,
        &|p| match p {
            Progress::De(g) => {
                bar.set_position(g.generation as u64);
                bar.set_message(format!("DE J={:.3}", g.best_f));
            }
            Progress::Powell(it) => bar.set_message(format!("Powell J={:.3}", it.best_f)),
        },
        &|| stop.load(Ordering::Relaxed),
    )?;
    bar.finish_and_clear();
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

/// `dx +1.800 m, dy -1.200 m, yaw +1.500°, dt +250.0 ms`.
fn theta_text(t: &RadarCalibration) -> String {
    let [dx, dy, yaw, dt] = in_units(t);
    format!("dx {dx:+.3} m, dy {dy:+.3} m, yaw {yaw:+.3}°, dt {dt:+.1} ms")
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

/// Prints θ, the residuals and the error against the truth.
pub fn print_report(r: &CalibrationReport) {
    println!(
        "θ: {} ({:?} won; J {:.4}, identity J {:.4}; {} evaluations, {:.1} s{})",
        theta_text(&r.result.theta),
        r.result.winner,
        r.result.objective,
        r.identity_objective,
        r.result.evaluations,
        r.wall_s,
        if r.result.interrupted {
            ", interrupted"
        } else {
            ""
        }
    );
    let s = r.result.evaluation.residuals;
    println!(
        "residuals: {} pairs, RMSE {:.3} m, RMSE90 {:.3} m, median {:.3} m, P90 {:.3} m",
        s.pairs, s.rmse_m, s.rmse_trimmed_m, s.median_m, s.p90_m
    );
    if let (Some(tr), Some(e)) = (r.truth, r.error) {
        println!(
            "truth: {}; error {:.3} m, {:.3} m, {:.3}°, {:.1} ms",
            theta_text(&tr),
            e[0],
            e[1],
            e[2],
            e[3]
        );
    }
}

/// Runs `roadfuse calibrate`.
pub fn run(args: &CalibrateArgs) -> Result<()> {
    let r = run_calibration(&args.dataset, args.seed)?;
    if r.result.interrupted {
        print_report(&r);
        anyhow::bail!("interrupted: the best θ so far is printed above and was not written");
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.dataset.join("calibration.toml"));
    std::fs::write(&out, calibration_toml(&r, &args.dataset))
        .with_context(|| format!("writing {}", out.display()))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        print_report(&r);
        println!("wrote {}", out.display());
    }
    Ok(())
}
