//! `roadfuse eval`: the paper's "overall" and "by segment" tables (Results, tables
//! `tab:main_results` and `tab:segment_results`) on a dataset, printed as text or JSON (the
//! engine is [`roadfuse_experiment::eval`]).

use std::path::Path;

use anyhow::Result;
use roadfuse_experiment::eval::{MethodResult, evaluate};
use roadfuse_experiment::{parse_methods, parse_split};

use crate::experiment::with_hooks;

/// Options of `roadfuse eval`.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// The dataset, θ and the evaluator settings.
    #[command(flatten)]
    pub data: crate::experiment::DatasetArgs,
    /// Split to evaluate.
    #[arg(long, default_value = "evaluation", value_parser = ["evaluation", "calibration"])]
    pub split: String,
    /// Methods, comma-separated.
    #[arg(long, default_value = "lidar,radar,sekf,aekf", value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Parameter tune from methods.toml (`full`, `1hz`, or one written by `roadfuse tune`).
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Print the tables as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Prints the overall and by-segment tables.
fn print_tables(results: &[MethodResult], gate_m: f64) {
    println!("\nOverall (averaged over segments; gate {gate_m} m, sticky matching)");
    println!(
        "{:<6} {:>5} {:>16} {:>8} {:>8} {:>8}",
        "method", "segs", "RMSE [m] (std)", "MAE [m]", "match", "drop"
    );
    for r in results {
        let o = &r.overall;
        println!(
            "{:<6} {:>5} {:>9.2} ({:>4.2}) {:>8.2} {:>8.3} {:>8.3}",
            r.method,
            o.segments,
            o.rmse_mean_m,
            o.rmse_std_m,
            o.mae_mean_m,
            o.match_rate_mean,
            o.drop_rate_mean
        );
    }
    println!("\nBy segment");
    println!(
        "{:<6} {:<9} {:>5} {:>16} {:>8} {:>8}",
        "method", "segment", "segs", "RMSE [m] (std)", "MAE [m]", "match"
    );
    for r in results {
        for (kind, a) in &r.by_segment {
            println!(
                "{:<6} {:<9} {:>5} {:>9.2} ({:>4.2}) {:>8.2} {:>8.3}",
                r.method,
                kind,
                a.segments,
                a.rmse_mean_m,
                a.rmse_std_m,
                a.mae_mean_m,
                a.match_rate_mean
            );
        }
    }
}

/// Runs `roadfuse eval`.
pub fn eval(config_dir: &Path, args: &EvalArgs) -> Result<()> {
    let split = parse_split(&args.split)?;
    let methods = parse_methods(&args.methods)?;
    let exp = args.data.open(config_dir, &[split])?;
    let runs = exp.runs_of(split);
    let results = with_hooks(|hooks| evaluate(&exp, split, &methods, &args.tune, hooks))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
        return Ok(());
    }
    println!(
        "{} {} runs of {}, tune {}, radar calibration {}",
        runs.len(),
        args.split,
        args.data.dataset.display(),
        args.tune,
        exp.theta
            .1
            .as_ref()
            .map_or("none".into(), |p| p.display().to_string())
    );
    print_tables(&results, exp.eval.gate_m);
    Ok(())
}
