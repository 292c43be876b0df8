//! roadfuse datasets (paper, Methods, "Experiment Design", "System Configuration", "Data
//! Preprocessing"): the on-disk format documented in `docs/dataset-format.md`, the geodesy and
//! frame transforms the sensor drivers apply, and a simulator of the paper's intersection that
//! writes the same format.
//!
//! - [`records`]: one row type per CSV file, in the sensors' native frames;
//! - [`csvio`]: strict and lenient CSV readers and the writer;
//! - [`manifest`]: `dataset.toml` (site, time base, runs, splits, segments) and loading a dataset;
//! - [`geodesy`]: WGS84 geodetic ↔ ECEF ↔ local ENU;
//! - [`transform`]: CV body → ENU with an interpolated pose, radar calibration θ;
//! - [`replay`]: the drivers' conversions as functions, and grouping frames into steps;
//! - [`sim`]: the deterministic intersection simulator.

pub mod csvio;
pub mod geodesy;
pub mod manifest;
pub mod records;
pub mod replay;
pub mod sim;
pub mod transform;
