//! The steady-state load of the tracker benches (`tracker_step`, `rollback`): the shared
//! synthetic scene with every target seen by both sensors in every frame, and one step of it
//! with the batch stamps the tracker's timing calls for.

use roadfuse_fusion::config::Timing;
use roadfuse_fusion::synthetic::{Scene, SceneConfig};
use roadfuse_fusion::{SensorBatch, Tracker};
use roadfuse_wire::Detection;

/// (stamp, radar, LiDAR) per step.
pub struct Frames {
    pub data: Vec<(i64, Vec<Detection>, Vec<Detection>)>,
}

impl Frames {
    /// `n` steps of `targets` targets, each detected by both sensors, no clutter.
    pub fn new(targets: usize, n: usize) -> Self {
        let mut cfg = SceneConfig::paper_like(targets, 2026);
        cfg.radar.detection_prob = 1.0;
        cfg.radar.clutter_per_frame = 0;
        cfg.lidar.detection_prob = 1.0;
        let mut scene = Scene::new(cfg);
        let data = (0..n)
            .map(|_| {
                let (mut r, mut l) = (Vec::new(), Vec::new());
                let stamp = scene.observe_and_advance(&mut r, &mut l);
                (stamp, r, l)
            })
            .collect();
        Self { data }
    }

    /// Step `k`: quantised timing, both batches at the step stamp; exact timing, the radar
    /// frame taken 50–99 ms before the step. Returns the confirmed tracks' count.
    pub fn step(&self, tracker: &mut Tracker, k: usize) -> usize {
        let (stamp, r, l) = &self.data[k];
        let lag_ns = match tracker.config().fusion.timing {
            Timing::Quantised => 0,
            Timing::Exact => 50_000_000 + (k as i64 * 7 % 50) * 1_000_000,
        };
        let batches = [
            SensorBatch {
                sensor_id: 1,
                stamp_ns: *stamp - lag_ns,
                detections: r,
            },
            SensorBatch {
                sensor_id: 2,
                stamp_ns: *stamp,
                detections: l,
            },
        ];
        tracker.step(*stamp, &batches).map_or(0, <[_]>::len)
    }
}
