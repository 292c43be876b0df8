//! The score of `roadfuse demo`, the load generator: every method in-process on a seeded
//! synthetic lane scene, each target against its nearest confirmed track. This is a demo score,
//! not the paper's sticky evaluator ([`crate::eval`]).

use std::time::Instant;

use roadfuse_fusion::config::Method;
use roadfuse_fusion::synthetic::{Scene, SceneConfig, Truth};
use roadfuse_fusion::{SensorBatch, Track, Tracker};
use roadfuse_runtime::config_set::ConfigSet;

use crate::Result;

/// Steps before scoring starts (the trackers confirm their first tracks).
pub const WARM_UP_STEPS: usize = 20;
/// A target is matched by a confirmed track within this distance, m.
pub const GATE_M: f64 = 5.0;

/// The demo's settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DemoOptions {
    /// Number of synthetic targets.
    pub targets: usize,
    /// Steps of 100 ms to run.
    pub steps: usize,
    /// Seed of the scene.
    pub seed: u64,
    /// Parameter tune from methods.toml.
    pub tune: String,
}

/// Position error statistics against the synthetic truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Score {
    /// Sum of the squared errors of the matched samples, m².
    pub sq_sum: f64,
    /// Samples with a track within the gate.
    pub matched: usize,
    /// Samples scored.
    pub samples: usize,
}

impl Score {
    /// RMSE of the matched samples, m (NaN without one).
    pub fn rmse_m(&self) -> f64 {
        if self.matched > 0 {
            (self.sq_sum / self.matched as f64).sqrt()
        } else {
            f64::NAN
        }
    }
}

/// For each target, the nearest confirmed track within `gate_m`, after both are at the same
/// time.
pub fn score(score: &mut Score, truth: &[Truth], tracks: &[Track], gate_m: f64) {
    for t in truth {
        score.samples += 1;
        let best = tracks
            .iter()
            .map(|k| (k.estimate.x[0] - t.x_m).hypot(k.estimate.x[1] - t.y_m))
            .fold(f64::INFINITY, f64::min);
        if best <= gate_m {
            score.matched += 1;
            score.sq_sum += best * best;
        }
    }
}

/// One method's run on the scene.
#[derive(Debug, Clone)]
pub struct DemoRow {
    /// The method.
    pub method: Method,
    /// Confirmed tracks after the last step.
    pub confirmed: usize,
    /// Tracks born.
    pub births: u64,
    /// Tracks deleted.
    pub deletions: u64,
    /// The score from step [`WARM_UP_STEPS`] on.
    pub score: Score,
    /// Mean wall time of `Tracker::step`, µs.
    pub step_us: f64,
    /// The confirmed tracks after the last step.
    pub tracks: Vec<Track>,
}

/// The scene of the options.
pub fn scene(opts: &DemoOptions) -> SceneConfig {
    SceneConfig::paper_like(opts.targets, opts.seed)
}

/// Runs every method of [`Method::ALL`] on the scene, handing each one's row to `on_row` as it
/// finishes (`None`: the tune has no parameters for it).
pub fn run(
    loaded: &ConfigSet,
    opts: &DemoOptions,
    on_row: &mut dyn FnMut(Method, Option<&DemoRow>),
) -> Result<()> {
    let scene_cfg = scene(opts);
    for method in Method::ALL {
        if !loaded.has_table(method, &opts.tune) {
            on_row(method, None);
            continue;
        }
        let cfg = loaded.resolve(method, &opts.tune)?;
        tracing::debug!(?cfg, "resolved tracker configuration");
        let mut tracker = Tracker::new(cfg)?;
        let mut scene = Scene::new(scene_cfg);
        let (mut radar, mut lidar) = (Vec::new(), Vec::new());
        let mut s = Score::default();
        let mut step_s = 0.0;
        for k in 0..opts.steps {
            let truth = scene.truth().to_vec();
            let stamp = scene.observe_and_advance(&mut radar, &mut lidar);
            let batches = [
                SensorBatch {
                    sensor_id: scene_cfg.radar.sensor_id,
                    stamp_ns: stamp,
                    detections: &radar,
                },
                SensorBatch {
                    sensor_id: scene_cfg.lidar.sensor_id,
                    stamp_ns: stamp,
                    detections: &lidar,
                },
            ];
            let start = Instant::now();
            let tracks = tracker.step(stamp, &batches)?;
            step_s += start.elapsed().as_secs_f64();
            if k >= WARM_UP_STEPS {
                score(&mut s, &truth, tracks, GATE_M);
            }
        }
        let st = tracker.stats();
        let row = DemoRow {
            method,
            confirmed: tracker.confirmed().len(),
            births: st.births,
            deletions: st.deletions,
            score: s,
            step_us: 1e6 * step_s / opts.steps.max(1) as f64,
            tracks: tracker.confirmed().to_vec(),
        };
        on_row(method, Some(&row));
    }
    Ok(())
}
