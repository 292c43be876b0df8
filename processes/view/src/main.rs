//! The `view` process binary: see [`roadfuse_view`].

fn main() -> anyhow::Result<()> {
    roadfuse_pipeline::process::process_main(
        "view",
        "The roadfuse live viewer: detections and tracks over the Foxglove WebSocket protocol",
        roadfuse_view::run,
    )
}
