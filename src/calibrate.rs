//! `roadfuse calibrate`: estimates the radar's θ = (Δx, Δy, ψ, Δt) from the calibration runs
//! (the engine is [`roadfuse_experiment::calibrate`]) and writes it to the calibration file the
//! radar driver reads; prints θ, its residuals and, when the dataset carries the simulator's
//! truth, the error against it. Ctrl-C ends the search with the best θ so far (not written).

use std::path::PathBuf;

use anyhow::{Context, Result};
use roadfuse_data::transform::RadarCalibration;
use roadfuse_experiment::calibrate::{CalibrationReport, calibration_toml, estimate, in_units};

use crate::experiment::with_hooks;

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

/// `dx +1.800 m, dy -1.200 m, yaw +1.500°, dt +250.0 ms`.
fn theta_text(t: &RadarCalibration) -> String {
    let [dx, dy, yaw, dt] = in_units(t);
    format!("dx {dx:+.3} m, dy {dy:+.3} m, yaw {yaw:+.3}°, dt {dt:+.1} ms")
}

/// Prints θ, the residuals and the error against the truth.
fn print_report(r: &CalibrationReport) {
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
    let r = with_hooks(|hooks| estimate(&args.dataset, args.seed, hooks))?;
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
