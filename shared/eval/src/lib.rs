//! Evaluation of tracks against the target vehicle's reference (paper, Methods, "Evaluation
//! Procedure", "Track-to-Reference Matching", "Motion-Conditioned Evaluation").
//!
//! - [`matching`]: sticky nearest-track matching inside the evaluation gate, per segment;
//! - [`metrics`]: RMSE, MAE, match and drop rates per segment, averaged over segments (the
//!   paper's primary figure, with std) and pooled, and per motion bin.
//!
//! Pure functions over plain data: no files, no clock. The experiments feed it from the
//! in-process pipeline.

pub mod matching;
pub mod metrics;

pub use matching::{EvalConfig, Match, RefSample, TrackPoint, match_segment};
pub use metrics::{Aggregate, Metrics, SegmentMetrics, aggregate, segment_metrics};
