//! The `radar-driver` process binary: see [`roadfuse_pipeline::nodes::radar_driver`].

fn main() -> anyhow::Result<()> {
    roadfuse_pipeline::process::process_main(
        "radar-driver",
        "The roadfuse radar driver: replays a run's radar objects as detection frames",
        roadfuse_pipeline::nodes::radar_driver::run,
    )
}
