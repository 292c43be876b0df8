//! Evaluation of tracks against the target vehicle's reference (paper, Methods, "Evaluation
//! Procedure", "Track-to-Reference Matching", "Motion-Conditioned Evaluation"), and of every
//! track against every ground-truth vehicle of the scene.
//!
//! - [`matching`]: sticky nearest-track matching inside the evaluation gate, per segment;
//! - [`metrics`]: RMSE, MAE, match and drop rates per segment, averaged over segments (the
//!   paper's primary figure, with std) and pooled, and per motion bin;
//! - [`scene`]: every track against every ground-truth object (issue 15): CLEAR-MOT (MOTA, MOTP,
//!   ID switches), IDF1 and GOSPA, in sums that merge across segments and runs.
//!
//! Pure functions over plain data: no files, no clock. The experiments feed it from the
//! in-process pipeline.

pub mod matching;
pub mod metrics;
pub mod scene;

pub use matching::{EvalConfig, Match, RefSample, TrackPoint, match_segment};
pub use metrics::{Aggregate, Metrics, SegmentMetrics, aggregate, segment_metrics};
pub use scene::{SceneConfig, SceneCounts, SceneMetrics, SceneScorer, TruthPoint, score_sequence};
