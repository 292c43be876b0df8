//! roadfuse datasets (paper, Methods, "Experiment Design", "System Configuration", "Data
//! Preprocessing"): the on-disk format documented in `docs/dataset-format.md`, the geodesy and
//! frame transforms the sensor drivers apply, a run's recordings as sensor frames, the tracker's
//! track-log record, and a simulator of the paper's intersection that writes the same format.
//!
//! - [`records`]: one row type per CSV file, in the sensors' native frames;
//! - [`arrivals`]: the optional per-sensor arrival times of a run's frames (delivery delay and
//!   loss), their reader with every problem at once, and their writer;
//! - [`csvio`]: strict and lenient CSV readers and the writer;
//! - [`manifest`]: `dataset.toml` (site, time base, the site's radars with their reference
//!   points, runs with a file per radar, splits, segments) and loading a dataset;
//! - [`geodesy`]: WGS84 geodetic ↔ ECEF ↔ local ENU;
//! - [`transform`]: CV body → ENU with an interpolated pose, radar calibration θ and
//!   `calibration.toml` (a θ per radar);
//! - [`convert`]: the drivers' conversions of rows into sensor frames, the target's reference
//!   track, decimation, and grouping frames into steps;
//! - [`recording`]: a run of a dataset read from disk as the drivers' sensor frames (any radar by
//!   name with its θ, decimation, occlusion injection);
//! - [`track_record`]: the tracker's CSV track log, one typed row per track and step: its
//!   header, writer and reader;
//! - [`sim`]: the deterministic intersection simulator;
//! - [`truth`]: the optional ground truth of the scene (every vehicle's position, each sensor's
//!   coverage) that the whole-scene evaluator reads.

pub mod arrivals;
pub mod check;
pub mod convert;
pub mod csvio;
pub mod geodesy;
pub mod manifest;
pub mod recording;
pub mod records;
pub mod sim;
pub mod track_record;
pub mod transform;
pub mod truth;

/// FNV-1a, 64 bit, of `bytes`: a content fingerprint that is stable across platforms and
/// releases (not a cryptographic hash).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}
