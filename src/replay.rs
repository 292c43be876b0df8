//! `roadfuse replay`: a dataset's evaluation runs through the drivers' conversions and the
//! tracker in-process, for every method, scored against the target vehicle's reference (the
//! engine is [`roadfuse_experiment::replay`]). With no `--dataset` it uses the bundled default
//! scenario, generated on first use into the cache folder.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Result;
use roadfuse_experiment::replay::{GATE_M, Replay, default_scenario};

use crate::experiment::with_hooks;
use crate::{load, print_sim_summary};

/// Options of `roadfuse replay`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ReplayArgs {
    /// Dataset folder (default: the bundled default scenario).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Only this run (default: every evaluation run).
    #[arg(long)]
    pub run: Option<String>,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Radar calibration θ (TOML with a `[radar]` table: dx_m, dy_m, yaw_rad, dt_ns). Default:
    /// `<dataset>/calibration.toml`, else the simulator's `truth/calibration.toml`.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Print the table as JSON on stdout (the progress lines go to stderr).
    #[arg(long)]
    pub json: bool,
}

/// Runs the replay job.
pub fn replay(config_dir: &Path, args: &ReplayArgs) -> Result<()> {
    // Ctrl-C/SIGTERM ends the replay between two steps.
    crate::experiment::stop_flag();
    let loaded = load(config_dir)?;
    let dataset = match &args.dataset {
        Some(d) => d.clone(),
        None => {
            let threads = std::thread::available_parallelism().map_or(1, usize::from);
            let start = Instant::now();
            let (dir, generated) = default_scenario(threads)?;
            match generated {
                Some(_) if args.json => eprintln!("default scenario generated (first use)"),
                Some(summary) => {
                    println!("default scenario generated (first use):");
                    print_sim_summary(&dir, &summary, start.elapsed().as_secs_f64());
                }
                None if args.json => eprintln!("default scenario: {} (cached)", dir.display()),
                None => println!("default scenario: {} (cached)", dir.display()),
            }
            dir
        }
    };
    let replay = Replay::prepare(
        &loaded,
        &dataset,
        args.run.as_deref(),
        args.calibration.as_deref(),
    )?;
    let heading = format!(
        "replaying {} run(s) of {} in-process; radar calibration: {}",
        replay.runs(),
        dataset.display(),
        replay.calibration_origin
    );
    if args.json {
        eprintln!("{heading}");
    } else {
        println!("\n{heading}");
    }
    let rows = with_hooks(|hooks| replay.run(&loaded, &args.tune, hooks))?;
    if args.json {
        let doc = serde_json::json!({
            "dataset": dataset,
            "runs": replay.runs(),
            "tune": args.tune,
            "calibration": replay.calibration_origin.to_string(),
            "gate_m": GATE_M,
            "methods": rows,
        });
        return crate::experiment::print_json(&replay.provenance(&loaded)?, &doc);
    }
    println!(
        "\n{:<6} {:>4} {:>14} {:>8} {:>7} {:>9} {:>10} {:>10}",
        "method", "segs", "RMSE [m] (std)", "MAE [m]", "match", "max conf", "step p50", "step p99"
    );
    for r in rows {
        println!(
            "{:<6} {:>4} {:>7.2} ({:>4.2}) {:>8.2} {:>7.3} {:>9} {:>7.1} µs {:>7.1} µs",
            r.method.name(),
            r.segments,
            r.rmse_mean_m,
            r.rmse_std_m,
            r.mae_mean_m,
            r.match_rate_mean,
            r.confirmed_max,
            r.step_p50_us,
            r.step_p99_us
        );
    }
    println!(
        "\nRMSE, MAE and match rate: averaged over segments; each step inside a segment, the nearest"
    );
    println!(
        "confirmed track within {GATE_M} m of the interpolated target reference (not the paper's sticky"
    );
    println!(
        "evaluator, which comes with `roadfuse eval`). Step times are wall clock of Tracker::step."
    );
    Ok(())
}
