//! The `udp-ingest` process binary: see [`roadfuse_pipeline::nodes::udp_ingest`].

fn main() -> anyhow::Result<()> {
    roadfuse_pipeline::process::process_main(
        "udp-ingest",
        "The roadfuse UDP ingest: a live sensor's detection datagrams as detection frames",
        roadfuse_pipeline::nodes::udp_ingest::run,
    )
}
