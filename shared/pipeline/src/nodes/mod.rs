//! The three process bodies. Each binary in `processes/` is a thin `main` around one of these,
//! and `roadfuse` exposes the same bodies as subcommands so that `roadfuse run` can start them
//! from the one binary that `cargo run` builds.

pub mod cv_bridge;
pub mod radar_driver;
pub mod tracker;
