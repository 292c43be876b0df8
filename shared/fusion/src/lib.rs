//! The fusion core of roadfuse: the paper's estimator, with no I/O and no clock, as named parts
//! (in the vocabulary of the Stone Soup tracking framework) that [`Tracker`] composes with static
//! dispatch:
//!
//! - [`motion`]: the [`MotionModel`] trait, the shared state layout and the model registry:
//!   [`motion::ctrv`] (the paper's CTRV, the default) and [`motion::cv`] (constant velocity),
//!   selected per method by `motion = "ctrv" | "cv"`;
//! - [`estimator`]: the [`Estimator`] trait (predict with a model, position and its covariance,
//!   update with `z` and `R`, to and from the wire state);
//! - [`ekf`]: [`Estimate`], the EKF: prediction through the model and the Joseph-form position
//!   update;
//! - [`imm`]: the interacting multiple model estimator (stationary, CV, CTRV modes);
//! - [`hypothesiser`]: the measurement `(z, R)` of a detection, the Mahalanobis gate and the
//!   assignment cost;
//! - [`assign`]: optimal rectangular assignment with forbidden pairs (global nearest neighbour);
//! - [`associator`]: greedy one-to-one assignment of the gated pairs (brute force or spatial);
//! - [`policy`]: sequential (SEKF) and averaged (AEKF) multi-sensor fusion;
//! - [`initiator`]: births, ids and the initial estimate;
//! - [`deleter`]: hits, misses, confirmation and deletion;
//! - [`track`]: a track and its wire form;
//! - [`tracker`]: [`Tracker::step`], the order of a step, composing all of the above, with
//!   quantised timing (the paper's: every detection at the step stamp) or exact timing (every
//!   batch at its own stamp), [`config::Timing`];
//! - [`config`]: sensors, limits, method tables, validation, one file per document;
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

pub mod assign;
pub mod associator;
pub mod config;
pub mod deleter;
pub mod ekf;
pub mod estimator;
pub mod hypothesiser;
pub mod imm;
pub mod initiator;
pub mod motion;
pub mod policy;
pub mod synthetic;
pub mod track;
pub mod tracker;

pub use config::{Method, TrackerConfig};
pub use ekf::Estimate;
pub use estimator::Estimator;
pub use motion::{Motion, MotionKind, MotionModel};
pub use policy::FusionPolicy;
pub use track::Track;
pub use tracker::{SensorBatch, StepError, Tracker, TrackerSnapshot, TrackerStats};
