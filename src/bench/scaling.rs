//! `roadfuse bench scaling`: `Tracker::step` cost against the number of tracks (being built).

use std::path::Path;

use anyhow::{Result, bail};

/// Options of `roadfuse bench scaling`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {}

/// Runs the benchmark.
pub fn run(_config_dir: &Path, _args: &Args) -> Result<()> {
    bail!("roadfuse bench scaling is not built yet")
}
