//! `roadfuse bench pipeline`: the flags, parsed into [`roadfuse_bench::pipeline`]'s options,
//! and the printing of its tables (or JSON).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use roadfuse_bench::pipeline::{self, Options};

/// Options of `roadfuse bench pipeline`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Synthetic sensors (alternately radar- and LiDAR-kind), 1..=8.
    #[arg(long, default_value_t = 2)]
    pub sensors: usize,
    /// Frame rate of every sensor and the tracker's step rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Moving targets per sensor frame (1..=128).
    #[arg(long, default_value_t = 32)]
    pub targets: usize,
    /// Sample time to measure, s (after the warm-up).
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Sample time before the measurement, s: published and tracked like the rest (tracks are
    /// born, connections settle) but not recorded.
    #[arg(long, default_value_t = 2.0)]
    pub warmup: f64,
    /// realtime: drivers pace frames on the wall clock and the scheduler fires at deadlines;
    /// flood: drivers publish as fast as the tracker takes frames (replay, back-pressure).
    #[arg(long, default_value = "realtime", value_parser = ["realtime", "flood"])]
    pub mode: String,
    /// Wait mode of every process, overriding runtime.toml; `poll,event` runs both, one after
    /// the other, and compares them. Default: what runtime.toml says.
    #[arg(long, value_delimiter = ',')]
    pub wait: Vec<String>,
    /// Method preset (sekf or aekf fuse every sensor; lidar/radar use one kind).
    #[arg(long, default_value = "aekf", value_parser = crate::experiment::method_parser())]
    pub method: String,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Real time: how long after its deadline a step waits for a late sensor, ms.
    #[arg(long, default_value_t = 50.0)]
    pub slack_ms: f64,
    /// Tracker schedulers, run one after the other and compared: deadline (steps at their
    /// deadline, late frames dropped: the tracker without a horizon) and fold (steps at their
    /// first frame, late frames within --horizon-ms folded in by re-running). Default: both in
    /// real time, deadline in flood mode.
    #[arg(long, value_delimiter = ',')]
    pub scheduler: Vec<String>,
    /// The fold scheduler's late-frame horizon, ms.
    #[arg(long, default_value_t = 500)]
    pub horizon_ms: u64,
    /// Observers beside the pipeline, run one after the other and compared: none, record (the
    /// MCAP recorder), view (the Foxglove viewer), record+view; e.g. `none,record+view` gives
    /// their cost in the same run of the machine. Default: none.
    #[arg(long, value_delimiter = ',')]
    pub observers: Vec<String>,
    /// Stamp every sensor at the period boundary (by default sensor i of n samples i/n of a
    /// period later, as unsynchronised sensors do).
    #[arg(long)]
    pub in_phase: bool,
    /// Mean delivery delay of the LiDAR-kind sensors' frames, ms (a V2X link: normal jitter of
    /// a quarter of it, clamped to [delay/2, 2·delay], FIFO); 0: on time.
    #[arg(long, default_value_t = 0.0)]
    pub v2x_delay_ms: f64,
    /// Output folder: the configuration used, per run the processes' logs, `.hgrm`/`.hlog`
    /// files, `pipeline.json` and `percentiles_<wait>.png`.
    #[arg(long, default_value = "out/bench-pipeline")]
    pub out: PathBuf,
    /// Keep every raw sample (the processes write `.samples` files beside the histograms).
    #[arg(long)]
    pub keep_samples: bool,
    /// Print the JSON report instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// The iceoryx2 configuration file.
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
}

/// Runs the benchmark.
pub fn run(config_dir: &Path, a: &Args) -> Result<()> {
    let opts = Options {
        sensors: a.sensors,
        rate: a.rate,
        targets: a.targets,
        duration: a.duration,
        warmup: a.warmup,
        mode: a.mode.clone(),
        wait: a.wait.clone(),
        method: a.method.clone(),
        tune: a.tune.clone(),
        slack_ms: a.slack_ms,
        schedulers: a.scheduler.clone(),
        horizon_ms: a.horizon_ms,
        observers: a.observers.clone(),
        in_phase: a.in_phase,
        v2x_delay_ms: a.v2x_delay_ms,
        out: a.out.clone(),
        keep_samples: a.keep_samples,
        iceoryx2_config: a.iceoryx2_config.clone(),
        exe: std::env::current_exe().context("locating the roadfuse binary")?,
    };
    let report = pipeline::run(config_dir, &opts, &|| false, &mut |label| {
        eprintln!(
            "bench pipeline: {} sensors × {} targets at {} Hz, {} s, {}, {label} …",
            a.sensors, a.targets, a.rate, a.duration, a.mode
        )
    })?;
    if a.json {
        println!(
            "{}",
            roadfuse_bench::json_with_provenance(&report).context("serialising the report")?
        );
    } else {
        print!("{}", pipeline::render(&report, &a.out));
    }
    Ok(())
}
