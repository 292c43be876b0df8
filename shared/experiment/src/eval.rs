//! The paper's "overall" and "by segment" tables (Results, tables `tab:main_results` and
//! `tab:segment_results`): every run of a split through the in-process pipeline for each
//! method, each method's segments aggregated; beside the target's figures, the whole-scene
//! metrics (CLEAR-MOT, IDF1, GOSPA) of the same segments when the dataset has ground truth.

use std::collections::BTreeMap;

use roadfuse_data::manifest::{SegmentKind, Split};
use roadfuse_eval::{Aggregate, SceneCounts, SceneMetrics, aggregate, segment_metrics};
use roadfuse_fusion::config::Method;
use serde::Serialize;

use crate::{Experiment, Hooks, Job, JobOutput, Result, SegmentResult, Variant, kind_name};

/// One method's results.
#[derive(Debug, Clone, Serialize)]
pub struct MethodResult {
    /// Method name.
    pub method: String,
    /// Tune name.
    pub tune: String,
    /// Averaged over all segments.
    pub overall: Aggregate,
    /// Averaged over the approach and over the depart segments.
    pub by_segment: BTreeMap<String, Aggregate>,
    /// Whole-scene metrics pooled over every segment (`None`: a segment has no ground truth).
    pub scene: Option<SceneMetrics>,
    /// Whole-scene metrics pooled over the approach and over the depart segments.
    pub scene_by_segment: BTreeMap<String, Option<SceneMetrics>>,
}

/// The whole-scene metrics of `segs` pooled; `None` unless every one of them was scored (so that
/// the scene and the target figures always cover the same segments).
pub fn scene_of<'a>(segs: impl IntoIterator<Item = &'a SegmentResult>) -> Option<SceneMetrics> {
    let mut all = SceneCounts::default();
    for s in segs {
        all.merge(s.scene.as_ref()?);
    }
    Some(all.metrics())
}

/// Aggregates one method's segments into the overall and by-segment figures.
pub fn summarize(method: Method, tune: &str, segs: &[SegmentResult]) -> MethodResult {
    let metrics = |filter: &dyn Fn(SegmentKind) -> bool| {
        let these: Vec<_> = segs
            .iter()
            .filter(|s| filter(s.kind))
            .map(|s| (segment_metrics(&s.label, &s.matches), s.matches.as_slice()))
            .collect();
        aggregate(&these)
    };
    let mut by_segment = BTreeMap::new();
    let mut scene_by_segment = BTreeMap::new();
    for kind in [SegmentKind::Approach, SegmentKind::Depart] {
        by_segment.insert(kind_name(kind).to_owned(), metrics(&|k| k == kind));
        scene_by_segment.insert(
            kind_name(kind).to_owned(),
            scene_of(segs.iter().filter(|s| s.kind == kind)),
        );
    }
    MethodResult {
        method: method.name().to_owned(),
        tune: tune.to_owned(),
        overall: metrics(&|_| true),
        by_segment,
        scene: scene_of(segs),
        scene_by_segment,
    }
}

/// Runs every method over `runs` and returns each method's segments (method order kept).
pub fn run_methods(
    exp: &Experiment,
    methods: &[Method],
    tune: &str,
    runs: &[usize],
    variant: &Variant,
    hooks: &Hooks<'_>,
) -> Result<Vec<Vec<SegmentResult>>> {
    let mut jobs = Vec::new();
    for m in methods {
        let cfg = exp.config(*m, tune)?;
        for &run in runs {
            jobs.push(Job {
                run,
                cfg: cfg.clone(),
                variant: variant.clone(),
            });
        }
    }
    let out = exp.run_jobs("eval", &jobs, hooks)?;
    let mut per_method = vec![Vec::new(); methods.len()];
    for (k, o) in out.into_iter().enumerate() {
        let JobOutput { segments, .. } = o;
        per_method[k / runs.len()].extend(segments);
    }
    Ok(per_method)
}

/// The overall and by-segment figures of every method on the runs of `split`, in the order of
/// `methods`.
pub fn evaluate(
    exp: &Experiment,
    split: Split,
    methods: &[Method],
    tune: &str,
    hooks: &Hooks<'_>,
) -> Result<Vec<MethodResult>> {
    evaluate_variant(exp, split, methods, tune, &Variant::default(), hooks)
}

/// [`evaluate`] with the streams, the delivery or the timing altered by `variant` (a LiDAR
/// rate, a simulated live run, exact timing).
pub fn evaluate_variant(
    exp: &Experiment,
    split: Split,
    methods: &[Method],
    tune: &str,
    variant: &Variant,
    hooks: &Hooks<'_>,
) -> Result<Vec<MethodResult>> {
    let runs = exp.scored_runs(split)?;
    let per_method = run_methods(exp, methods, tune, &runs, variant, hooks)?;
    Ok(methods
        .iter()
        .zip(&per_method)
        .map(|(m, segs)| summarize(*m, tune, segs))
        .collect())
}
