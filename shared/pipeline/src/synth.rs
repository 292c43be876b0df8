//! Synthetic sensor frames for the benchmarks: a controllable number of moving targets seen by
//! one sensor, generated frame by frame without allocating (the load generator behind
//! `roadfuse bench pipeline`'s `synth-driver` processes).
//!
//! The targets are those of the shared synthetic scene ([`roadfuse_fusion::synthetic`]): lanes
//! 20 m apart with alternating directions and speeds oscillating around 8–9.5 m/s. Every target
//! is detected in every frame (so a steady-state step has one track per target and one detection
//! per target from every sensor), with Gaussian position noise of the sensor's σ; a radar-kind
//! sensor also reports speed and heading, as the paper's radar does. Sensors of one run share
//! the truth (it does not depend on the seed) and differ in their noise (the seed).

use roadfuse_fusion::synthetic::{Scene, SceneConfig, SensorModel};
use roadfuse_wire::{Detection, MAX_DETECTIONS};

use crate::driver::FrameSource;

/// What a synthetic sensor produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthOptions {
    /// Targets per frame, 1..=[`MAX_DETECTIONS`].
    pub targets: usize,
    /// Frame rate, Hz.
    pub rate_hz: f64,
    /// Frames to produce.
    pub frames: usize,
    /// Position noise σ, m.
    pub sigma_m: f64,
    /// Whether detections carry speed and heading (radar-kind sensors).
    pub reports_motion: bool,
    /// Seed of the noise.
    pub seed: u64,
}

impl SynthOptions {
    /// Every problem of the options, each naming its field.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if !(1..=MAX_DETECTIONS).contains(&self.targets) {
            p.push(format!(
                "targets {}: must be in 1..={MAX_DETECTIONS} (one frame holds {MAX_DETECTIONS} detections)",
                self.targets
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            p.push(format!("rate {} Hz: must be in (0, 1000]", self.rate_hz));
        }
        if !(self.sigma_m.is_finite() && self.sigma_m >= 0.0) {
            p.push(format!("sigma {} m: must be finite and ≥ 0", self.sigma_m));
        }
        p
    }

    /// The frame period, ns.
    pub fn period_ns(&self) -> i64 {
        (1e9 / self.rate_hz).round() as i64
    }
}

/// A synthetic sensor's frames.
#[derive(Debug, Clone)]
pub struct SynthSource {
    opts: SynthOptions,
    scene: Scene,
    radar: Vec<Detection>,
    lidar: Vec<Detection>,
    next: usize,
}

impl SynthSource {
    /// The source of `opts` (check [`SynthOptions::problems`] first; targets are capped at
    /// [`MAX_DETECTIONS`]). All buffers are allocated here.
    pub fn new(opts: SynthOptions) -> Self {
        let targets = opts.targets.clamp(1, MAX_DETECTIONS);
        let model = |sensor_id| SensorModel {
            sensor_id,
            sigma_m: opts.sigma_m,
            detection_prob: 1.0,
            clutter_per_frame: 0,
            reports_motion: opts.reports_motion,
        };
        let cfg = SceneConfig {
            targets,
            spacing_m: 20.0,
            dt_ns: opts.period_ns(),
            radar: model(1),
            lidar: model(2),
            seed: opts.seed,
        };
        Self {
            opts,
            scene: Scene::new(cfg),
            radar: Vec::with_capacity(targets),
            lidar: Vec::with_capacity(targets),
            next: 0,
        }
    }
}

impl FrameSource for SynthSource {
    fn frames(&self) -> usize {
        self.opts.frames
    }

    fn stamp_ns(&self, i: usize) -> i64 {
        // Frame 0 is at one period, so that it falls inside the scheduler's first step window.
        (i as i64 + 1) * self.opts.period_ns()
    }

    fn fill(&mut self, i: usize, out: &mut [Detection]) -> usize {
        // Frames are produced in order; a skipped index advances the scene to it.
        while self.next <= i {
            self.scene
                .observe_and_advance(&mut self.radar, &mut self.lidar);
            self.next += 1;
        }
        let d = if self.opts.reports_motion {
            &self.radar
        } else {
            &self.lidar
        };
        let n = d.len().min(out.len());
        out[..n].copy_from_slice(&d[..n]);
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(reports_motion: bool) -> SynthOptions {
        SynthOptions {
            targets: 12,
            rate_hz: 20.0,
            frames: 5,
            sigma_m: 0.0,
            reports_motion,
            seed: 3,
        }
    }

    #[test]
    fn every_target_in_every_frame_at_the_scene_truth() {
        let mut src = SynthSource::new(opts(true));
        assert_eq!(src.frames(), 5);
        assert_eq!(src.stamp_ns(0), 50_000_000);
        assert_eq!(src.stamp_ns(4), 250_000_000);
        let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
        let n = src.fill(0, &mut out);
        assert_eq!(n, 12);
        // σ = 0: the first frame is the scene's initial truth (a 4 × 3 grid, 20 m apart).
        assert_eq!((out[0].x_m, out[0].y_m), (0.0, 0.0));
        assert_eq!((out[5].x_m, out[5].y_m), (20.0, 20.0));
        assert!(out[0].speed_mps > 0.0, "radar kind reports motion");
        let n = src.fill(1, &mut out);
        assert_eq!(n, 12);
        // Lane 0 drives east: after 50 ms at 8–9.5 m/s the first target moved 0.4–0.5 m.
        assert!((0.35..0.5).contains(&out[0].x_m), "{}", out[0].x_m);
        let mut lidar = SynthSource::new(opts(false));
        lidar.fill(0, &mut out);
        assert!(
            out[0].speed_mps.is_nan(),
            "LiDAR kind reports positions only"
        );
    }

    #[test]
    fn bad_options_are_named() {
        let p = SynthOptions {
            targets: 500,
            rate_hz: 0.0,
            sigma_m: f64::NAN,
            ..opts(true)
        }
        .problems();
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(p[0].contains("targets 500"), "{p:?}");
        assert!(opts(true).problems().is_empty());
    }
}
