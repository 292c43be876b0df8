//! The `tracker` process binary: see [`roadfuse_pipeline::nodes::tracker`].

fn main() -> anyhow::Result<()> {
    roadfuse_pipeline::process::process_main(
        "tracker",
        "The roadfuse tracker process: fuses every sensor's detections and publishes tracks",
        roadfuse_pipeline::nodes::tracker::run,
    )
}
