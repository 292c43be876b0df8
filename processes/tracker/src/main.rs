//! The `tracker` process binary: see [`roadfuse_pipeline::nodes::tracker`].

use anyhow::Result;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "tracker", version)]
struct Cli {
    #[command(flatten)]
    args: roadfuse_pipeline::nodes::tracker::Args,
}

fn main() -> Result<()> {
    roadfuse_pipeline::process::init_logging();
    roadfuse_pipeline::nodes::tracker::run(&Cli::parse().args)
}
