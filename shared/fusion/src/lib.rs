//! The fusion core of roadfuse: the paper's estimator, with no I/O and no clock.
//!
//! - [`ctrv`]: the CTRV motion model, its Jacobian and process noise;
//! - [`ekf`]: prediction and the Joseph-form position update;
//! - [`policy`]: sequential (SEKF) and averaged (AEKF) multi-sensor fusion;
//! - [`association`]: the Mahalanobis gate and greedy one-to-one assignment;
//! - [`track`]: tracks and the track initiator;
//! - [`tracker`]: [`Tracker::step`], which composes all of the above;
//! - [`config`]: sensors, limits, method tables, validation;
//! - [`synthetic`]: a seeded synthetic scene shared by tests, benches and the demo.
//!
//! Paper references are to Pippuri, Jayawickrama, Ojala, "Multi-Observer Vehicle Localization
//! Case Study with Roadside Radar and Connected Vehicle Sensing" (`../shared/seed/`).

pub mod association;
pub mod config;
pub mod ctrv;
pub mod ekf;
pub mod policy;
pub mod synthetic;
pub mod track;
pub mod tracker;

pub use config::{Method, TrackerConfig};
pub use policy::FusionPolicy;
pub use track::Track;
pub use tracker::{SensorBatch, StepError, Tracker, TrackerStats};
