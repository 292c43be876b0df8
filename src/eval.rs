//! `roadfuse eval`: the paper's "overall" and "by segment" tables on a dataset. Every run of the
//! split goes through the in-process pipeline (the same driver and tracker code as the
//! processes, over crossbeam channels; `tests/pipeline.rs` proves the track logs identical) for
//! each method, and the confirmed tracks are scored against the target reference with the
//! sticky evaluator of `roadfuse-eval`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::manifest::{Manifest, SegmentKind, Split};
use roadfuse_data::records::TargetFix;
use roadfuse_data::replay::{reference_at, reference_track};
use roadfuse_data::transform::CalibrationFile;
use roadfuse_eval::{
    Aggregate, EvalConfig, Match, RefSample, TrackPoint, aggregate, match_segment, segment_metrics,
};
use roadfuse_fusion::config::{Method, SensorKind};
use roadfuse_pipeline::driver::{CvOptions, cv_frames, radar_frames};
use roadfuse_pipeline::{PublishOptions, SensorStream, run_in_process};
use roadfuse_runtime::scheduler::SchedulerConfig;
use serde::Serialize;

use crate::load;

/// Options of `roadfuse eval`.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Split to evaluate.
    #[arg(long, default_value = "evaluation", value_parser = ["evaluation", "calibration"])]
    pub split: String,
    /// Methods, comma-separated.
    #[arg(long, default_value = "lidar,radar,sekf,aekf", value_delimiter = ',')]
    pub methods: Vec<String>,
    /// Parameter tune from methods.toml (`full` or `1hz`).
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else `truth/calibration.toml`).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Print the tables as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// One segment's matches: label (`run/kind`), kind, matches.
type SegmentMatches = (String, SegmentKind, Vec<Match>);

/// One method's results.
#[derive(Debug, Serialize)]
struct MethodResult {
    method: String,
    tune: String,
    overall: Aggregate,
    by_segment: BTreeMap<String, Aggregate>,
}

/// Confirmed tracks per step stamp, parsed back from a track log.
fn tracks_by_step(log: &[u8]) -> Result<BTreeMap<i64, Vec<TrackPoint>>> {
    let text = std::str::from_utf8(log).context("track log is not UTF-8")?;
    let mut out: BTreeMap<i64, Vec<TrackPoint>> = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let parse = |k: usize| {
            f.get(k)
                .with_context(|| format!("track log line {}: field {k} missing", i + 1))
        };
        let stamp: i64 = parse(1)?
            .parse()
            .with_context(|| format!("track log line {}", i + 1))?;
        let id: u64 = parse(2)?
            .parse()
            .with_context(|| format!("track log line {}", i + 1))?;
        let x: f64 = parse(3)?
            .parse()
            .with_context(|| format!("track log line {}", i + 1))?;
        let y: f64 = parse(4)?
            .parse()
            .with_context(|| format!("track log line {}", i + 1))?;
        out.entry(stamp)
            .or_default()
            .push(TrackPoint { id, x_m: x, y_m: y });
    }
    Ok(out)
}

/// The target's speed at `t_ns` from the nearest GNSS fix at or after it.
fn speed_at(fixes: &[TargetFix], t_ns: i64) -> f64 {
    let i = fixes
        .partition_point(|f| f.t_ns < t_ns)
        .min(fixes.len().saturating_sub(1));
    fixes
        .get(i)
        .map_or(0.0, |f| f.vel_east_mps.hypot(f.vel_north_mps))
}

fn kind_name(k: SegmentKind) -> &'static str {
    match k {
        SegmentKind::Approach => "approach",
        SegmentKind::Depart => "depart",
    }
}

/// Runs `roadfuse eval`.
pub fn eval(config_dir: &Path, args: &EvalArgs) -> Result<()> {
    let loaded = load(config_dir)?;
    let cfg_eval = EvalConfig::default();
    let manifest = Manifest::load(&args.dataset)
        .with_context(|| format!("loading {}", args.dataset.display()))?;
    let split = if args.split == "calibration" {
        Split::Calibration
    } else {
        Split::Evaluation
    };
    let methods: Vec<Method> = args
        .methods
        .iter()
        .map(|m| {
            Method::parse(m).with_context(|| {
                format!(
                    "--methods: unknown method {m:?}; expected {}",
                    Method::NAMES
                )
            })
        })
        .collect::<Result<_>>()?;
    let theta_path = args.calibration.clone().or_else(|| {
        [
            args.dataset.join("calibration.toml"),
            args.dataset.join("truth").join("calibration.toml"),
        ]
        .into_iter()
        .find(|p| p.is_file())
    });
    let theta = match &theta_path {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            CalibrationFile::from_toml(&text, &p.display().to_string())
                .map_err(anyhow::Error::msg)?
                .radar
        }
        None => Default::default(),
    };
    let runs: Vec<_> = manifest.runs.iter().filter(|r| r.split == split).collect();
    if runs.is_empty() {
        bail!("{} has no {} runs", args.dataset.display(), args.split);
    }
    let sensor = |kind: SensorKind| loaded.sensors.sensor.iter().find(|s| s.kind == kind);
    let (Some(radar), Some(lidar)) = (sensor(SensorKind::Radar), sensor(SensorKind::Lidar)) else {
        bail!("the sensors configuration needs a radar and a lidar sensor");
    };
    // Per method: every segment's matches, labelled.
    let mut per_method: Vec<(Method, Vec<SegmentMatches>)> =
        methods.iter().map(|m| (*m, Vec::new())).collect();
    for run in &runs {
        let (radar_frames, _) = radar_frames(&args.dataset, &run.name, theta, radar.id)?;
        let (lidar_frames, _) =
            cv_frames(&args.dataset, &run.name, &CvOptions::default(), lidar.id)?;
        let (fixes, _) =
            read_records::<TargetFix>(&args.dataset.join(run.target_gnss_path()), Mode::Strict)?;
        let reference = reference_track(&manifest.site, &fixes);
        for (method, segs) in &mut per_method {
            let cfg = loaded.resolve(*method, &args.tune)?;
            let streams = vec![
                SensorStream {
                    sensor_id: radar.id,
                    name: radar.name.clone(),
                    frames: radar_frames.clone(),
                },
                SensorStream {
                    sensor_id: lidar.id,
                    name: lidar.name.clone(),
                    frames: lidar_frames.clone(),
                },
            ];
            let mut log = Vec::new();
            run_in_process(
                cfg,
                SchedulerConfig::default(),
                streams,
                PublishOptions::default(),
                &mut log,
            )
            .with_context(|| format!("run {} with {method}", run.name))?;
            let tracks = tracks_by_step(&log)?;
            let steps = {
                let cfg = SchedulerConfig::default();
                let first = tracks.keys().next().copied().unwrap_or(0);
                (first, cfg.step_ns)
            };
            for seg in &run.segments {
                // Every step time inside the segment (steps with no confirmed track included).
                let mut t = steps.0 + (seg.start_ns - steps.0).div_euclid(steps.1) * steps.1;
                if t < seg.start_ns {
                    t += steps.1;
                }
                let mut samples = Vec::new();
                while t <= seg.end_ns {
                    if let Some((x, y)) = reference_at(&reference, t, 100_000_000) {
                        samples.push((
                            RefSample {
                                t_ns: t,
                                x_m: x,
                                y_m: y,
                                speed_mps: speed_at(&fixes, t),
                            },
                            t,
                        ));
                    }
                    t += steps.1;
                }
                let empty: Vec<TrackPoint> = Vec::new();
                let matches = match_segment(
                    &cfg_eval,
                    samples
                        .iter()
                        .map(|(r, t)| (*r, tracks.get(t).map_or(empty.as_slice(), Vec::as_slice))),
                );
                segs.push((
                    format!("{}/{}", run.name, kind_name(seg.kind)),
                    seg.kind,
                    matches,
                ));
            }
        }
    }
    let results: Vec<MethodResult> = per_method
        .iter()
        .map(|(method, segs)| {
            let all: Vec<_> = segs
                .iter()
                .map(|(l, _, m)| (segment_metrics(l, m), m.as_slice()))
                .collect();
            let mut by_segment = BTreeMap::new();
            for kind in [SegmentKind::Approach, SegmentKind::Depart] {
                let these: Vec<_> = segs
                    .iter()
                    .filter(|(_, k, _)| *k == kind)
                    .map(|(l, _, m)| (segment_metrics(l, m), m.as_slice()))
                    .collect();
                by_segment.insert(kind_name(kind).to_owned(), aggregate(&these));
            }
            MethodResult {
                method: method.name().to_owned(),
                tune: args.tune.clone(),
                overall: aggregate(&all),
                by_segment,
            }
        })
        .collect();
    if args.json {
        println!("{}", serde_json::to_string_pretty(&results)?);
        return Ok(());
    }
    println!(
        "{} {} runs of {}, tune {}, radar calibration {}",
        runs.len(),
        args.split,
        args.dataset.display(),
        args.tune,
        theta_path
            .as_ref()
            .map_or("none".into(), |p| p.display().to_string())
    );
    println!(
        "\nOverall (averaged over segments; gate {} m, sticky matching)",
        cfg_eval.gate_m
    );
    println!(
        "{:<6} {:>5} {:>16} {:>8} {:>8} {:>8}",
        "method", "segs", "RMSE [m] (std)", "MAE [m]", "match", "drop"
    );
    for r in &results {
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
    for r in &results {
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
    Ok(())
}
