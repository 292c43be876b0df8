//! `roadfuse eval`: the paper's "overall" and "by segment" tables (Results, tables
//! `tab:main_results` and `tab:segment_results`) on a dataset, every run of the split through
//! the in-process pipeline for each method (see [`crate::experiment`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use roadfuse_data::manifest::SegmentKind;
use roadfuse_eval::{Aggregate, aggregate, segment_metrics};
use roadfuse_fusion::config::Method;
use serde::Serialize;

use crate::experiment::{
    Experiment, Job, JobOutput, SegmentResult, Variant, kind_name, parse_methods, parse_split,
    stop_flag,
};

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

/// One method's results.
#[derive(Debug, Clone, Serialize)]
pub struct MethodResult {
    /// Method name.
    pub method: String,
    /// Tune name.
    pub tune: String,
    /// Averaged over all segments.
    pub overall: Aggregate,
    /// Averaged over the approach and over the depart segments.
    pub by_segment: BTreeMap<String, Aggregate>,
}

/// Aggregates one method's segments into the overall and by-segment figures.
pub fn summarize(method: Method, tune: &str, segs: &[SegmentResult]) -> MethodResult {
    let metrics = |filter: &dyn Fn(SegmentKind) -> bool| {
        let these: Vec<_> = segs
            .iter()
            .filter(|s| filter(s.kind))
            .map(|s| (segment_metrics(&s.label, &s.matches), s.matches.as_slice()))
            .collect();
        aggregate(&these)
    };
    let mut by_segment = BTreeMap::new();
    for kind in [SegmentKind::Approach, SegmentKind::Depart] {
        by_segment.insert(kind_name(kind).to_owned(), metrics(&|k| k == kind));
    }
    MethodResult {
        method: method.name().to_owned(),
        tune: tune.to_owned(),
        overall: metrics(&|_| true),
        by_segment,
    }
}

/// Runs every method over `runs` and returns each method's segments (method order kept).
pub fn run_methods(
    exp: &Experiment,
    methods: &[Method],
    tune: &str,
    runs: &[usize],
    variant: &Variant,
    stop: &AtomicBool,
) -> Result<Vec<Vec<SegmentResult>>> {
    let mut jobs = Vec::new();
    for m in methods {
        let cfg = exp.config(*m, tune)?;
        for &run in runs {
            jobs.push(Job {
                run,
                cfg: cfg.clone(),
                variant: variant.clone(),
            });
        }
    }
    let out = exp.run_jobs("eval", &jobs, stop)?;
    let mut per_method = vec![Vec::new(); methods.len()];
    for (k, o) in out.into_iter().enumerate() {
        let JobOutput { segments, .. } = o;
        per_method[k / runs.len()].extend(segments);
    }
    Ok(per_method)
}

/// Prints the overall and by-segment tables.
pub fn print_tables(results: &[MethodResult], gate_m: f64) {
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
    let stop = stop_flag();
    let per_method = run_methods(&exp, &methods, &args.tune, &runs, &Variant::default(), stop)?;
    let results: Vec<MethodResult> = methods
        .iter()
        .zip(&per_method)
        .map(|(m, segs)| summarize(*m, &args.tune, segs))
        .collect();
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
