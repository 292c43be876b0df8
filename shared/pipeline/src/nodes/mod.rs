//! The process bodies. Each binary in `processes/` is a thin `main` around one of these, and
//! `roadfuse` exposes the same bodies as subcommands so that `roadfuse run` and `roadfuse bench`
//! can start them from the one binary that `cargo run` builds: the two drivers and the tracker
//! of the paper's pipeline, and the benchmarks' synthetic driver and track probe.

pub mod cv_bridge;
pub mod probe;
pub mod radar_driver;
pub mod recorder;
pub mod synth_driver;
pub mod tracker;
pub mod udp_ingest;
