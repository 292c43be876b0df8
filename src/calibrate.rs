//! `roadfuse calibrate`: estimates θ = (Δx, Δy, ψ, Δt) of every radar the dataset declares (or
//! those named with `--radar`) from the calibration runs (the engine is
//! [`roadfuse_calib::estimate_radars`]), each against the CV LiDAR with the reference point the
//! dataset declares for it (`--face-offset-m` overrides), and writes them all to the calibration
//! file the radar driver reads; prints each θ, its residuals and, when the dataset carries the
//! simulator's truth, the error against it. Ctrl-C ends the search with the best θ so far (not
//! written).

use std::path::PathBuf;

use anyhow::{Context, Result};
use roadfuse_calib::estimate::in_units;
use roadfuse_calib::{EstimateOptions, RadarEstimate, calibration_set, estimate_radars};
use roadfuse_data::manifest::ReferencePoint;
use roadfuse_data::transform::RadarCalibration;
use roadfuse_experiment::Progress;
use serde::Serialize;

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
    /// Calibrate only this radar (its `[[radar]]` name; repeatable); default: every radar of
    /// the dataset.
    #[arg(long = "radar", value_name = "NAME")]
    pub radars: Vec<String>,
    /// Distance from the radar's reported point to the vehicle centre, m, overriding every
    /// radar's declared reference point (0 = compare the raw points).
    #[arg(long)]
    pub face_offset_m: Option<f64>,
    /// Seed of the differential evolution.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the result as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What `--json` prints.
#[derive(Serialize)]
struct Report<'a> {
    /// One estimate per radar, in the dataset's order.
    radars: &'a [RadarEstimate],
}

/// `dx +1.800 m, dy -1.200 m, yaw +1.500°, dt +250.0 ms`.
fn theta_text(t: &RadarCalibration) -> String {
    let [dx, dy, yaw, dt] = in_units(t);
    format!("dx {dx:+.3} m, dy {dy:+.3} m, yaw {yaw:+.3}°, dt {dt:+.1} ms")
}

/// Prints one radar's θ, its residuals and the error against the truth.
fn print_estimate(r: &RadarEstimate) {
    let reference = match r.radar.reference {
        ReferencePoint::Centre => "centre".to_owned(),
        ReferencePoint::NearFace { offset_m } => format!("near face {offset_m:.2} m"),
    };
    println!(
        "radar {} (reports {reference}; shift used {:.2} m):",
        r.radar.name, r.face_offset_m
    );
    println!(
        "  θ: {} ({:?} won; J {:.4}, identity J {:.4}; {} evaluations, {:.1} s{})",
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
        "  residuals: {} pairs, RMSE {:.3} m, RMSE90 {:.3} m, median {:.3} m, P90 {:.3} m",
        s.pairs, s.rmse_m, s.rmse_trimmed_m, s.median_m, s.p90_m
    );
    if let (Some(tr), Some(e)) = (r.truth, r.error) {
        println!(
            "  truth: {}; error {:.3} m, {:.3} m, {:.3}°, {:.1} ms",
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
    let mut opts = EstimateOptions {
        radars: args.radars.clone(),
        ..EstimateOptions::default()
    };
    opts.calibration.radar_face_offset_m = args.face_offset_m;
    if let Some(s) = args.seed {
        opts.calibration.de.seed = s;
    }
    let estimates = with_hooks(|hooks| {
        estimate_radars(
            &args.dataset,
            &opts,
            &|_, p| (hooks.progress)(Progress::Calibration(p)),
            hooks.stop,
        )
    })
    .with_context(|| format!("calibrating the radars of {}", args.dataset.display()))?;
    if estimates.last().is_some_and(|e| e.result.interrupted) {
        estimates.iter().for_each(print_estimate);
        return Err(crate::Interrupted(
            "the best θ so far is printed above and nothing was written".into(),
        )
        .into());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.dataset.join("calibration.toml"));
    let summary: Vec<String> = estimates
        .iter()
        .map(|e| {
            format!(
                "{} J = {:.4}, {} pairs",
                e.radar.name, e.result.objective, e.result.evaluation.residuals.pairs
            )
        })
        .collect();
    let text = calibration_set(&estimates).to_toml(&format!(
        "roadfuse calibrate on {} (DE + Powell; {})",
        args.dataset.display(),
        summary.join("; ")
    ));
    std::fs::write(&out, text).with_context(|| format!("writing {}", out.display()))?;
    if args.json {
        let doc = serde_json::json!({
            "provenance": {
                "build": roadfuse_runtime::provenance::Provenance::now(),
                "dataset": roadfuse_experiment::provenance::DatasetProvenance::of(&args.dataset)?,
                "radars": opts.radars,
                "options": opts.calibration,
            },
            "results": Report { radars: &estimates },
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        estimates.iter().for_each(print_estimate);
        println!("wrote {}", out.display());
    }
    Ok(())
}
