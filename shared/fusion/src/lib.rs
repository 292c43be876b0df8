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
//! ```
//! use roadfuse_fusion::config::{Method, bundled};
//! use roadfuse_fusion::{SensorBatch, Tracker};
//! use roadfuse_wire::Detection;
//!
//! let mut tracker = Tracker::new(bundled::tracker_config(Method::Aekf, "full")?)?;
//! let radar = [Detection::at(10.0, 5.0).with_motion(9.0, 0.0)];
//! let lidar = [Detection::at(10.3, 5.1)];
//! let tracks = tracker.step(0, &[
//!     SensorBatch { sensor_id: 1, stamp_ns: 0, detections: &radar },
//!     SensorBatch { sensor_id: 2, stamp_ns: 0, detections: &lidar },
//! ])?;
//! assert_eq!(tracks.len(), 1); // one vehicle, seen by both sensors
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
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
