//! `roadfuse ablate rate|occlusion|motion`: the paper's robustness experiments (Results,
//! "Robustness and Sensitivity Analysis") on the evaluation split, printed as text or JSON (the
//! engine is [`roadfuse_experiment::ablate`]); the rate table ends with the pooled RMSE and the
//! whole-scene metrics, the occlusion table with the RMSE pooled over its windows.

use std::path::Path;

use anyhow::Result;
use roadfuse_data::manifest::Split;
use roadfuse_experiment::ablate::{OCCLUSION_S, OcclusionRow, RATES_HZ, RateRow, occlusion, rate};
use roadfuse_experiment::{Experiment, Hooks, parse_methods};
use roadfuse_fusion::config::Method;

use crate::experiment::{SCENE_HEADER, scene_cells, scene_legend, with_hooks};

/// Which ablation.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Which {
    /// LiDAR refresh rate.
    Rate,
    /// Targeted LiDAR occlusion windows.
    Occlusion,
    /// RMSE per motion bin per LiDAR rate.
    Motion,
}

/// Options of `roadfuse ablate`.
#[derive(clap::Args, Debug, Clone)]
pub struct AblateArgs {
    /// The experiment.
    #[arg(value_enum)]
    pub which: Which,
    /// The dataset, θ and the evaluator settings.
    #[command(flatten)]
    pub data: crate::experiment::DatasetArgs,
    /// Methods, comma-separated.
    #[arg(long, default_value = "lidar,sekf,aekf", value_delimiter = ',', value_parser = crate::experiment::method_parser())]
    pub methods: Vec<String>,
    /// The full-rate tune.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// The sparse-rate tune (rate ablation only).
    #[arg(long, default_value = "1hz")]
    pub sparse_tune: String,
    /// LiDAR rates, Hz (rate and motion; 10 is the full rate).
    #[arg(long, value_delimiter = ',', default_values_t = RATES_HZ)]
    pub rates: Vec<f64>,
    /// Occlusion durations, s.
    #[arg(long, value_delimiter = ',', default_values_t = OCCLUSION_S)]
    pub durations: Vec<f64>,
    /// Print the table as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Prints the rate table: the target's segment-averaged RMSE (with its change against the best
/// at the rate), MAE, match rate and pooled RMSE, then the whole-scene metrics.
fn print_rate(rows: &[RateRow], legend: &str) {
    println!("({legend})");
    println!(
        "{:>6} {:<6} {:<6} {:>17} {:>8} {:>7} {:>11}{SCENE_HEADER}",
        "rate", "method", "tune", "RMSE [m] (Δ)", "MAE [m]", "match", "pooled [m]"
    );
    for r in rows {
        println!(
            "{:>4} Hz {:<6} {:<6} {:>6.2} ({:>+6.1}%) {:>8.2} {:>7.3} {:>11.2} {}",
            r.rate_hz,
            r.method,
            r.tune,
            r.rmse_m,
            r.delta_pct,
            r.mae_m,
            r.match_rate,
            r.rmse_pooled_m,
            scene_cells(r.scene.as_ref())
        );
    }
}

/// Prints the occlusion table (window-averaged figures, then the RMSE pooled over the windows).
fn print_occlusion(rows: &[OcclusionRow]) {
    println!(
        "{:>5} {:<6} {:>4} {:>15} {:>15} {:>17} {:>17}",
        "occl", "method", "win", "RMSE [m] (Δ)", "MAE [m] (Δ)", "match (Δ)", "pooled [m] (Δ)"
    );
    for r in rows {
        println!(
            "{:>4}s {:<6} {:>4} {:>5.2} ({:>+5.2}) {:>5.2} ({:>+5.2}) {:>6.3} ({:>+6.3}) {:>9.2} ({:>+5.2})",
            r.duration_s,
            r.method,
            r.windows,
            r.rmse_m,
            r.rmse_delta_m,
            r.mae_m,
            r.mae_delta_m,
            r.match_rate,
            r.match_delta,
            r.rmse_pooled_m,
            r.rmse_pooled_delta_m
        );
    }
}

/// Prints the motion-conditioned table (rows: rate × bin; columns: methods).
fn print_motion(rows: &[RateRow], methods: &[Method]) {
    print!("{:>6} {:<10}", "rate", "bin");
    for m in methods {
        print!(" {:>7}", m.name());
    }
    println!();
    let mut rates: Vec<f64> = rows.iter().map(|r| r.rate_hz).collect();
    rates.dedup();
    for hz in rates {
        for (b, name) in ["stationary", "slow", "moving"].iter().enumerate() {
            print!("{hz:>4} Hz {name:<10}");
            for m in methods {
                let v = rows
                    .iter()
                    .find(|r| r.rate_hz == hz && r.method == m.name())
                    .map_or(f64::NAN, |r| r.bins[b].rmse_m);
                print!(" {v:>7.2}");
            }
            println!();
        }
    }
}

/// Runs `roadfuse ablate`.
pub fn ablate(config_dir: &Path, args: &AblateArgs) -> Result<()> {
    let methods = parse_methods(&args.methods)?;
    if let Some(r) = args
        .rates
        .iter()
        .find(|r| !(r.is_finite() && **r > 0.0 && **r <= 10.0))
    {
        anyhow::bail!("--rates: every rate must be in (0, 10] Hz, got {r}");
    }
    if let Some(d) = args
        .durations
        .iter()
        .find(|d| !(d.is_finite() && **d > 0.0))
    {
        anyhow::bail!("--durations: every duration must be > 0 s, got {d}");
    }
    let exp = args.data.open(config_dir, &[Split::Evaluation])?;
    with_hooks(|hooks| print(&exp, args, &methods, hooks))
}

/// Runs the experiment and prints its table.
fn print(exp: &Experiment, args: &AblateArgs, methods: &[Method], hooks: &Hooks<'_>) -> Result<()> {
    match args.which {
        Which::Rate => {
            let tunes = [args.tune.as_str(), &args.sparse_tune];
            let rows = rate(exp, methods, &tunes, &args.rates, hooks)?;
            let legend = scene_legend(exp);
            show(exp, args.json, rows.as_slice(), |r| print_rate(r, &legend))
        }
        Which::Motion => {
            let rows = rate(exp, methods, &[&args.tune], &args.rates, hooks)?;
            show(exp, args.json, rows.as_slice(), |r| {
                print_motion(r, methods)
            })
        }
        Which::Occlusion => {
            let rows = occlusion(exp, methods, &args.tune, &args.durations, hooks)?;
            show(exp, args.json, rows.as_slice(), print_occlusion)
        }
    }
}

/// Prints `rows` as JSON (with `exp`'s provenance), or as text with `text`.
fn show<T: serde::Serialize + ?Sized>(
    exp: &Experiment,
    json: bool,
    rows: &T,
    text: impl FnOnce(&T),
) -> Result<()> {
    if json {
        crate::experiment::print_json(&roadfuse_experiment::provenance::of(exp)?, &rows)?;
    } else {
        text(rows);
    }
    Ok(())
}
