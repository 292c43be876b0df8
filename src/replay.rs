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
    #[arg(long, conflicts_with = "mcap")]
    pub json: bool,
    /// Replay this MCAP recording (`roadfuse record`, `run --record`) through the tracker
    /// instead of a dataset, and compare the track frames with the recorded ones.
    #[arg(long, conflicts_with_all = ["dataset", "run", "calibration"])]
    pub mcap: Option<PathBuf>,
    /// The tracker options of the recorded run (the same configuration reproduces its tracks).
    #[command(flatten)]
    pub tracker: McapTrackerArgs,
}

/// The tracker options of `replay --mcap`: those of the tracker process, with its defaults.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct McapTrackerArgs {
    /// Method preset: lidar, radar, sekf, aekf.
    #[arg(long, requires = "mcap", default_value = "aekf")]
    pub method: String,
    /// Output folder of the replay's track log (`tracks_<name>.csv`).
    #[arg(long, requires = "mcap", default_value = "out")]
    pub out: PathBuf,
    /// Name of the replay's outputs (default: the recording's file stem).
    #[arg(long, requires = "mcap")]
    pub name: Option<String>,
    /// Real-time mode at this multiple of real time, each frame at its recorded arrival on a
    /// simulated clock (what a live tracker did); without it, replay mode (steps closed by
    /// stamps, as `roadfuse run` without `--realtime`).
    #[arg(long, requires = "mcap", num_args = 0..=1, default_missing_value = "1.0")]
    pub realtime: Option<f64>,
    /// Real time: how long after its wall time a step may wait for late sensors, ms.
    #[arg(long, requires = "mcap", default_value_t = 50.0)]
    pub slack_ms: f64,
    /// Real time: the late-frame horizon, ms (default: tracker.toml `[live]`).
    #[arg(long, requires = "mcap", value_parser = clap::value_parser!(u64).range(0..=60_000))]
    pub horizon_ms: Option<u64>,
    /// Real time: fire a step at its first frame (default: tracker.toml `[live]`).
    #[arg(long, requires = "mcap")]
    pub eager: Option<bool>,
    /// Silence after which a sensor is absent, ms.
    #[arg(long, requires = "mcap", default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub sensor_timeout_ms: u64,
    /// Scheduler step, ms.
    #[arg(long, requires = "mcap", default_value_t = 100.0)]
    pub step_ms: f64,
    /// Fail (exit status 1) unless every recorded step is reproduced bit for bit.
    #[arg(long, requires = "mcap")]
    pub expect_identical: bool,
}

/// Runs the replay job.
pub fn replay(config_dir: &Path, args: &ReplayArgs) -> Result<()> {
    if let Some(mcap) = &args.mcap {
        return replay_mcap(config_dir, mcap, &args.tune, &args.tracker);
    }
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

/// `roadfuse replay --mcap`: the recording through the tracker node's loop, its track log
/// written, its track frames compared with the recorded ones
/// ([`roadfuse_pipeline::mcap_replay`]).
fn replay_mcap(config_dir: &Path, mcap: &Path, tune: &str, a: &McapTrackerArgs) -> Result<()> {
    use anyhow::{Context, bail};
    use roadfuse_pipeline::mcap_replay::{Pace, replay_mcap};
    use roadfuse_pipeline::nodes::tracker::{Timing, scheduler_config};
    let set = load(config_dir)?;
    let Some(method) = roadfuse_fusion::config::Method::parse(&a.method) else {
        bail!(
            "--method {:?}: expected one of {}",
            a.method,
            roadfuse_fusion::config::Method::NAMES
        );
    };
    let cfg = set.resolve(method, tune)?;
    let sched = scheduler_config(
        &set,
        &cfg,
        &Timing {
            realtime: a.realtime,
            slack_ms: a.slack_ms,
            horizon_ms: a.horizon_ms,
            eager: a.eager,
            sensor_timeout_ms: a.sensor_timeout_ms,
            step_ms: a.step_ms,
        },
    )?;
    let pace = if a.realtime.is_some() {
        Pace::Arrivals
    } else {
        Pace::Stamps
    };
    let name = match &a.name {
        Some(n) => n.clone(),
        None => mcap
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("replay")
            .to_owned(),
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let log_path = roadfuse_pipeline::fusion_loop::track_log_path(&a.out, &name);
    let mut log = roadfuse_pipeline::track_log::RotatingFile::create(
        &log_path,
        roadfuse_pipeline::fusion_loop::TRACK_LOG_HEADER,
        roadfuse_pipeline::track_log::RotationSettings::default(),
    )
    .with_context(|| format!("creating the track log {}", log_path.display()))?;
    println!(
        "replaying {} through {} ({tune}) in {} mode",
        mcap.display(),
        method.name(),
        if pace == Pace::Arrivals {
            "real-time (recorded arrivals, simulated clock)"
        } else {
            "replay (stamps)"
        }
    );
    let r = replay_mcap(
        mcap,
        cfg,
        sched,
        pace,
        &mut log,
        &roadfuse_pipeline::NodeOptions {
            health_interval_ns: 0,
            log_header: false,
            ..Default::default()
        },
    )
    .with_context(|| format!("replaying {}", mcap.display()))?;
    std::io::Write::flush(&mut log).context("flushing the track log")?;
    let frames: Vec<String> = r.frames.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!(
        "  read: {} detection frames ({}), {} health snapshots",
        r.frames.values().sum::<u64>(),
        frames.join(", "),
        r.health_snapshots
    );
    println!(
        "  tracker: {} steps, {} track frames, {} confirmed tracks, {} track-log rows -> {}",
        r.report.scheduler.steps,
        r.report.track_frames,
        r.report.confirmed_tracks,
        r.report.track_rows,
        log_path.display()
    );
    let c = &r.comparison;
    println!(
        "  compared with the recording: {} recorded steps ({} frames), {} replayed ({} frames): {} identical, {} differing, {} only recorded, {} only replayed",
        c.recorded_steps,
        c.recorded_frames,
        c.replayed_steps,
        c.replayed_frames,
        c.identical,
        c.differing,
        c.only_recorded,
        c.only_replayed
    );
    if c.reproduced() {
        println!("  reproduced: every recorded step's final track frame, bit for bit");
    } else if let Some(step) = c.first_difference {
        println!(
            "  NOT reproduced: the first difference is at step {step} (same configuration? the recorded run's --method, --tune, --realtime and timing options)"
        );
    }
    if a.expect_identical && !c.reproduced() {
        bail!("--expect-identical: the replay did not reproduce the recording's track frames");
    }
    Ok(())
}
