//! `roadfuse bench`: the latency benchmarks a user runs on their own roadside unit.
//!
//! - [`pipeline`]: the real processes (synthetic drivers, tracker, a probe on the tracks
//!   service), with the transport per sensor, scheduler wait, update loop and end-to-end
//!   percentiles, CPU time per process and the loss/late counters;
//! - [`transport`]: one-way latency and round trip of a `DetectionFrame` between two processes
//!   over raw iceoryx2, roadfuse's layer, a crossbeam channel and UDP loopback, in one harness;
//! - [`scaling`]: `Tracker::step` cost as tracks and detections grow.

pub mod pipeline;
pub mod scaling;
pub mod transport;

use std::path::Path;

use anyhow::Result;

/// Options of `roadfuse bench`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Which benchmark.
    #[command(subcommand)]
    pub what: What,
}

/// The benchmarks.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum What {
    /// End to end through the real processes: driver publish → tracker → probe.
    Pipeline(pipeline::Args),
    /// One-way and round-trip latency of a DetectionFrame over each transport, side by side.
    Transport(transport::Args),
    /// `Tracker::step` cost as tracks and detections per sensor grow from 8 to 2,048.
    Scaling(scaling::Args),
}

/// Runs `roadfuse bench`.
pub fn bench(config_dir: &Path, args: &BenchArgs) -> Result<()> {
    // The machine before the measurement: recorded in every JSON result, and a warning now
    // when other work would compete with it.
    let at_start = roadfuse_runtime::provenance::Provenance::at_start();
    if let Some(w) = at_start.machine.busy_warning() {
        eprintln!("warning: {w}");
    }
    match &args.what {
        What::Pipeline(a) => pipeline::run(config_dir, a),
        What::Transport(a) => transport::run(a),
        What::Scaling(a) => scaling::run(config_dir, a),
    }
}
