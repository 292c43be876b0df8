//! The `record` process binary: see [`roadfuse_pipeline::nodes::recorder`].

fn main() -> anyhow::Result<()> {
    roadfuse_pipeline::process::process_main(
        "record",
        "The roadfuse recorder process: every detection frame, track frame and health snapshot to MCAP",
        roadfuse_pipeline::nodes::recorder::run,
    )
}
