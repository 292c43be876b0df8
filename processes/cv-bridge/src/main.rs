//! The `cv-bridge` process binary: see [`roadfuse_pipeline::nodes::cv_bridge`].

use anyhow::Result;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "cv-bridge", version)]
struct Cli {
    #[command(flatten)]
    args: roadfuse_pipeline::nodes::cv_bridge::Args,
}

fn main() -> Result<()> {
    roadfuse_pipeline::process::init_logging();
    roadfuse_pipeline::nodes::cv_bridge::run(&Cli::parse().args)
}
