//! roadfuse's experiment engine: the paper's Results on a dataset, as a library.
//!
//! - [`dataset`]: a dataset loaded once ([`Experiment`]) and jobs of (run, tracker
//!   configuration, LiDAR variant) run in parallel through the in-process pipeline and scored
//!   by the sticky evaluator of `roadfuse-eval`;
//! - [`eval`]: the overall and by-segment tables (`tab:main_results`, `tab:segment_results`);
//! - [`ablate`]: the LiDAR refresh-rate, occlusion and motion-bin experiments;
//! - [`tune`]: the grid search on the calibration split and the method table it writes;
//! - [`calibrate`]: θ from the calibration runs with `roadfuse-calib`, and its file;
//! - [`report`]: every experiment into a folder (report.md, JSON tables, PNG figures);
//! - [`replay`]: the plain nearest-track replay score and the default scenario's cache folder;
//! - [`demo`]: the synthetic-scene load generator's score.
//!
//! Nothing here is process-global: the caller passes [`Hooks`] (a stop predicate, checked
//! between jobs and steps, and a progress callback) and prints the typed results it gets back.
//! Configuration comes from [`roadfuse_runtime::config_set::ConfigSet`].

pub mod ablate;
pub mod calibrate;
pub mod dataset;
pub mod demo;
pub mod error;
pub mod eval;
pub mod provenance;
pub mod replay;
pub mod report;
pub mod track_log;
pub mod tune;

pub use dataset::{
    DatasetOptions, Delivery, Experiment, Job, JobOutput, Perturb, RunData, ScoringOptions,
    SegmentResult, Stream, StreamSource, Variant, find_calibration, kind_name, parse_methods,
    parse_split, radar_of, read_calibration, read_calibration_set,
};
pub use error::ExperimentError;
pub use track_log::tracks_by_step;

/// The crate's result type.
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;

/// What the engine reports while it works, for a progress bar or a log.
#[derive(Debug, Clone, Copy)]
pub enum Progress<'a> {
    /// `done` of the `total` jobs of the batch labelled `what` have finished: called with 0
    /// when the batch starts, then once per finished job with counts rising by one.
    Jobs {
        /// The batch's label (`eval`, `tune sekf`, `occlusion 3s@25%`, …).
        what: &'a str,
        /// Jobs finished.
        done: usize,
        /// Jobs in the batch.
        total: usize,
    },
    /// A step of the radar-calibration search.
    Calibration(roadfuse_calib::Progress),
    /// A stage of the report finished after `wall_s` seconds.
    Stage {
        /// The stage (`calibration`, `tune`, `eval`, …).
        name: &'a str,
        /// Its wall time, s.
        wall_s: f64,
    },
}

/// The caller's hooks: when to stop, and where progress goes.
#[derive(Clone, Copy)]
pub struct Hooks<'a> {
    /// Raised: the work in flight ends at the next job or step boundary with
    /// [`ExperimentError::Interrupted`] (the calibration search ends with its best so far).
    pub stop: &'a (dyn Fn() -> bool + Sync),
    /// Called from the worker threads, one call at a time.
    pub progress: &'a (dyn Fn(Progress<'_>) + Sync),
}

impl Hooks<'static> {
    /// Never stops, reports nothing.
    pub fn none() -> Self {
        Hooks {
            stop: &|| false,
            progress: &|_| {},
        }
    }
}

impl Hooks<'_> {
    /// Whether a stop was requested.
    pub fn stopped(&self) -> bool {
        (self.stop)()
    }
}
