//! `roadfuse bench transport`: one DetectionFrame between two processes over each transport (being built).

use anyhow::{Result, bail};

/// Options of `roadfuse bench transport`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {}

/// Options of the hidden peer process (`roadfuse bench-peer`).
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {}

/// Runs the benchmark.
pub fn run(_args: &Args) -> Result<()> {
    bail!("roadfuse bench transport is not built yet")
}

/// Runs the peer process.
pub fn peer(_args: &PeerArgs) -> Result<()> {
    bail!("roadfuse bench-peer is not built yet")
}
