//! The `radar-driver` process binary: see [`roadfuse_pipeline::nodes::radar_driver`].

use anyhow::Result;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "radar-driver", version)]
struct Cli {
    #[command(flatten)]
    args: roadfuse_pipeline::nodes::radar_driver::Args,
}

fn main() -> Result<()> {
    roadfuse_pipeline::process::init_logging();
    roadfuse_pipeline::nodes::radar_driver::run(&Cli::parse().args)
}
