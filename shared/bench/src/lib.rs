//! `roadfuse-bench`: the latency benchmarks a user runs on their own roadside unit, as a
//! library. Each harness takes a plain option struct and hooks (stop, progress) and returns a
//! typed report, with its text rendering beside it; the command line (`roadfuse bench …`) parses
//! the flags into the options and prints.
//!
//! - [`pipeline`]: the real processes (synthetic drivers, tracker, a probe on the tracks
//!   service), with the transport per sensor, scheduler wait, update loop and end-to-end
//!   percentiles, CPU time per process and the loss/late counters;
//! - [`transport`]: one-way latency and round trip of a `DetectionFrame` between two processes
//!   over raw iceoryx2, roadfuse's layer, a crossbeam channel and UDP loopback, in one harness;
//! - [`scaling`]: `Tracker::step` cost as tracks and detections grow.

pub mod pipeline;
pub mod scaling;
pub mod transport;

/// `report` as pretty JSON with `provenance` (the build, the command line, the date and the
/// machine when the benchmark started: [`Provenance::at_start`]) added at its top level.
///
/// [`Provenance::at_start`]: roadfuse_runtime::provenance::Provenance::at_start
pub fn json_with_provenance(report: &impl serde::Serialize) -> serde_json::Result<String> {
    let mut v = serde_json::to_value(report)?;
    if let serde_json::Value::Object(m) = &mut v {
        m.insert(
            "provenance".into(),
            serde_json::to_value(roadfuse_runtime::provenance::Provenance::at_start())?,
        );
    }
    serde_json::to_string_pretty(&v)
}
