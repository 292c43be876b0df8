//! Configuration of the fusion core: sensors, tracker limits and priors, and the method tables
//! (paper, Methods, "Evaluation Procedure", Tables "Final parameter values selected after tuning"
//! and "... with LiDAR at 1 Hz"), one file per document:
//!
//! - [`sensors`]: the sensors document (`config/sensors.toml`), one `[[sensor]]` block per input
//!   channel;
//! - [`tracker`]: the tracker document (`config/tracker.toml`), `[limits]`, `[init]` and
//!   `[association]` and `[fusion]` (timing: quantised or exact), `[coast]` and
//!   `[confirmation]` (the confirmation and deletion rule);
//! - [`methods`]: the methods document (`config/methods.toml`), `[tune.<tune>.<method>]`
//!   parameter sets (gate, process noise, σ per noise group, motion model), and the presets;
//! - [`resolve`](mod@resolve): the three combined with a preset and a tune into the
//!   [`TrackerConfig`] that [`crate::Tracker::new`] takes;
//! - [`errors`]: [`ConfigError`], [`ConfigErrors`] and the checks;
//! - [`bundled`]: the shipped files, compiled in.
//!
//! Each document is parsed from text (this crate reads no files). Unknown keys are refused by
//! serde; every value is then range-checked and *all* problems are reported at once, each naming
//! its file and key ([`ConfigErrors`]).

pub mod bundled;
pub mod errors;
pub mod methods;
pub mod resolve;
pub mod sensors;
pub mod tracker;

pub use errors::{ConfigError, ConfigErrors};
pub use methods::{EstimatorKind, Method, MethodParams, MethodsFile};
pub use resolve::{SensorConfig, TrackerConfig, resolve};
pub use sensors::{
    BUILTIN_DRIVERS, CoordinateFrame, Coverage, DriverSpec, MotionClass, MotionDetect, NoiseModel,
    Occlusion, RangeFalloff, SensorSpec, SensorsFile, SiteOrigin,
};
pub use tracker::{
    AssignmentMethod, AssociationCost, AssociationOptions, CoastOptions, ConfirmationOptions,
    ConfirmationRule, FusionOptions, InitPriors, Limits, LiveOptions, MAX_BATCHES_PER_STEP,
    MAX_COAST_TIME_CONSTANT_S, MAX_HORIZON_MS, MAX_M_OF_N_STEPS, MAX_SAME_INSTANT_NS, Timing,
    TrackerFile,
};

pub use crate::motion::MotionKind;
