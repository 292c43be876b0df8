//! `roadfuse eval`: the paper's "overall" and "by segment" tables (Results, tables
//! `tab:main_results` and `tab:segment_results`) on a dataset, with the whole-scene metrics
//! beside the target's when the dataset has ground truth, printed as text or JSON (the engine is
//! [`roadfuse_experiment::eval`]).

use std::path::Path;

use anyhow::{Result, bail};
use roadfuse_experiment::eval::{MethodResult, evaluate_variant};
use roadfuse_experiment::{Delivery, Perturb, Variant, parse_methods, parse_split};
use roadfuse_fusion::config::Timing;

use crate::experiment::{SCENE_HEADER, scene_cells, scene_legend, with_hooks};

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
    #[arg(long, default_value = "lidar,radar,sekf,aekf", value_delimiter = ',', value_parser = crate::experiment::method_parser())]
    pub methods: Vec<String>,
    /// Parameter tune from methods.toml (`full`, `1hz`, or one written by `roadfuse tune`).
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Print the tables as JSON instead of text.
    #[arg(long)]
    pub json: bool,
    /// Fusion timing instead of tracker.toml's `[fusion] timing`: quantised (the paper's) or
    /// exact (every frame at its own stamp).
    #[arg(long, value_parser = ["quantised", "exact"])]
    pub timing: Option<String>,
    /// How frames reach the tracker: replay (every frame in; the paper's evaluation), or a
    /// live run simulated on the dataset's arrival times: drop (late frames dropped, today's
    /// real-time tracker) or fold (late frames within --horizon-ms folded in).
    #[arg(long, default_value = "replay", value_parser = ["replay", "drop", "fold"])]
    pub delivery: String,
    /// --delivery fold: the late-frame horizon, ms.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=6_400))]
    pub horizon_ms: u64,
    /// --delivery fold: fire each step at its first frame (tracks out at once).
    #[arg(long)]
    pub eager: bool,
    /// --delivery drop|fold: how long past its time a step waits for late frames, ms.
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u64).range(0..=10_000))]
    pub slack_ms: u64,
    /// Keep one LiDAR frame per 1/HZ (the paper's rate study: 10, 2, 1 Hz); default: all.
    #[arg(long)]
    pub lidar_hz: Option<f64>,
    /// Move every detection of every sensor by a uniform random offset of up to this much per
    /// axis, m (the stability check: a stable configuration's figures barely move).
    #[arg(long)]
    pub perturb_m: Option<f64>,
    /// --perturb-m: the offsets' seed.
    #[arg(long, default_value_t = 1)]
    pub perturb_seed: u64,
}

impl EvalArgs {
    /// The variant the options ask for, or what is wrong with them.
    fn variant(&self) -> Result<Variant> {
        let timing = self.timing.as_deref().map(|t| match t {
            "exact" => Timing::Exact,
            _ => Timing::Quantised,
        });
        let live = |horizon_ms: u64, eager: bool| Delivery::Live {
            slack_ns: self.slack_ms as i64 * 1_000_000,
            horizon_ns: horizon_ms as i64 * 1_000_000,
            eager,
        };
        let delivery = match self.delivery.as_str() {
            "drop" => live(0, false),
            "fold" => live(self.horizon_ms, self.eager),
            _ => Delivery::Replay,
        };
        if self.eager && self.delivery != "fold" {
            bail!("--eager needs --delivery fold (eager firing folds in the frames after a step)");
        }
        if let Some(hz) = self.lidar_hz
            && !(hz.is_finite() && hz > 0.0 && hz <= 10.0)
        {
            bail!("--lidar-hz {hz}: must be in (0, 10] (the LiDAR records at 10 Hz)");
        }
        if let Some(a) = self.perturb_m
            && !(a.is_finite() && a > 0.0 && a <= 10.0)
        {
            bail!("--perturb-m {a}: must be in (0, 10] m");
        }
        Ok(Variant {
            rate_hz: self.lidar_hz.filter(|&hz| hz < 10.0),
            delivery,
            timing,
            perturb: self.perturb_m.map(|amplitude_m| Perturb {
                amplitude_m,
                seed: self.perturb_seed,
            }),
            ..Variant::default()
        })
    }
}

/// Prints the overall and by-segment tables: the target's figures (RMSE averaged over segments
/// and pooled over samples), then the whole-scene ones.
fn print_tables(results: &[MethodResult], gate_m: f64, legend: &str) {
    println!(
        "\nOverall (target: RMSE averaged over segments, and pooled over samples; gate {gate_m} m, sticky matching)\n({legend})"
    );
    println!(
        "{:<6} {:>5} {:>16} {:>8} {:>8} {:>8} {:>11}{SCENE_HEADER}",
        "method", "segs", "RMSE [m] (std)", "MAE [m]", "match", "drop", "pooled [m]"
    );
    for r in results {
        let o = &r.overall;
        println!(
            "{:<6} {:>5} {:>9.2} ({:>4.2}) {:>8.2} {:>8.3} {:>8.3} {:>11.2} {}",
            r.method,
            o.segments,
            o.rmse_mean_m,
            o.rmse_std_m,
            o.mae_mean_m,
            o.match_rate_mean,
            o.drop_rate_mean,
            o.pooled.rmse_m,
            scene_cells(r.scene.as_ref())
        );
    }
    println!("\nBy segment");
    println!(
        "{:<6} {:<9} {:>5} {:>16} {:>8} {:>8} {:>11}{SCENE_HEADER}",
        "method", "segment", "segs", "RMSE [m] (std)", "MAE [m]", "match", "pooled [m]"
    );
    for r in results {
        for (kind, a) in &r.by_segment {
            let scene = r.scene_by_segment.get(kind).copied().flatten();
            println!(
                "{:<6} {:<9} {:>5} {:>9.2} ({:>4.2}) {:>8.2} {:>8.3} {:>11.2} {}",
                r.method,
                kind,
                a.segments,
                a.rmse_mean_m,
                a.rmse_std_m,
                a.mae_mean_m,
                a.match_rate_mean,
                a.pooled.rmse_m,
                scene_cells(scene.as_ref())
            );
        }
    }
}

/// Runs `roadfuse eval`.
pub fn eval(config_dir: &Path, args: &EvalArgs) -> Result<()> {
    let split = parse_split(&args.split)?;
    let methods = parse_methods(&args.methods)?;
    let variant = args.variant()?;
    let exp = args.data.open(config_dir, &[split])?;
    let runs = exp.runs_of(split);
    let results =
        with_hooks(|hooks| evaluate_variant(&exp, split, &methods, &args.tune, &variant, hooks))?;
    if args.json {
        return crate::experiment::print_json(
            &roadfuse_experiment::provenance::of(&exp)?,
            &results,
        );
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
    if variant != Variant::default() {
        let timing = variant.timing.map_or("tracker.toml's", Timing::name);
        let rate = args.lidar_hz.map_or("all LiDAR frames".to_owned(), |hz| {
            format!("LiDAR at {hz} Hz")
        });
        match variant.delivery {
            Delivery::Replay => println!("timing {timing}, replay, {rate}"),
            Delivery::Live {
                slack_ns,
                horizon_ns,
                eager,
            } => println!(
                "timing {timing}, simulated live run at the dataset's arrival times ({}: slack {} ms, horizon {} ms{}), {rate}",
                variant.delivery.name(),
                slack_ns / 1_000_000,
                horizon_ns / 1_000_000,
                if eager { ", eager firing" } else { "" }
            ),
        }
        if let Some(p) = variant.perturb {
            println!(
                "every detection moved by up to {} m per axis (uniform, seed {})",
                p.amplitude_m, p.seed
            );
        }
    }
    let legend = scene_legend(&exp);
    print_tables(&results, exp.eval.gate_m, &legend);
    Ok(())
}
