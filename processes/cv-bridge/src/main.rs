//! The `cv-bridge` process binary: see [`roadfuse_pipeline::nodes::cv_bridge`].

fn main() -> anyhow::Result<()> {
    roadfuse_pipeline::process::process_main(
        "cv-bridge",
        "The roadfuse CV bridge: replays a run's CV LiDAR detections as detection frames",
        roadfuse_pipeline::nodes::cv_bridge::run,
    )
}
