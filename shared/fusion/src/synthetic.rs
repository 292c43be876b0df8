//! A seeded synthetic traffic scene with a radar and a LiDAR, shared by the tests, the criterion
//! benches and the demo, so that all of them exercise the same kind of load.
//!
//! Targets drive in lanes `spacing_m` apart, alternating direction lane by lane, with a speed
//! that oscillates around each lane's mean (so the filter sees accelerations). Each sensor
//! detects a target with probability `detection_prob`, adds Gaussian position noise `sigma_m`,
//! and adds `clutter_per_frame` uniformly placed false detections. The radar also reports speed
//! and heading, as the paper's radar does. [`Scene::observe_with`] observes the same step with
//! further sensors (e.g. two radars and two LiDARs). It is not the intersection simulator of the
//! dataset work; it is a controllable, repeatable load.
//!
//! [`LaggedScene`] is the timing counterpart: constant-velocity targets whose true position is
//! known in closed form at any instant, observed by sensors whose frames are sampled some time
//! *before* the step stamp they are handed to the tracker with (a scan taken 50–99 ms before
//! t_k), for the tests and benches of exact timing ([`crate::config::Timing`]).

use roadfuse_wire::Detection;

/// A tiny, fully specified PRNG (SplitMix64) so that scenes are identical on every platform and
/// every dependency version.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Seeds the generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }
}

/// How one synthetic sensor observes the targets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Sensor id written into the batches.
    pub sensor_id: u16,
    /// Position noise σ, m.
    pub sigma_m: f64,
    /// Probability of detecting each target per frame.
    pub detection_prob: f64,
    /// False detections per frame.
    pub clutter_per_frame: usize,
    /// Whether detections carry speed and heading (noisy).
    pub reports_motion: bool,
}

/// Scene parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneConfig {
    /// Number of targets.
    pub targets: usize,
    /// Distance between neighbouring targets and lanes, m.
    pub spacing_m: f64,
    /// Step between frames, ns.
    pub dt_ns: i64,
    /// The radar.
    pub radar: SensorModel,
    /// The LiDAR.
    pub lidar: SensorModel,
    /// Seed of the scene's PRNG.
    pub seed: u64,
}

impl SceneConfig {
    /// The shipped sensors (ids 1 and 2) at 10 Hz with paper-like noise: radar σ 1.5 m, 70 %
    /// detection, 1 clutter per frame; LiDAR σ 0.3 m, 95 % detection.
    pub fn paper_like(targets: usize, seed: u64) -> Self {
        Self {
            targets,
            spacing_m: 20.0,
            dt_ns: 100_000_000,
            radar: SensorModel {
                sensor_id: 1,
                sigma_m: 1.5,
                detection_prob: 0.7,
                clutter_per_frame: 1,
                reports_motion: true,
            },
            lidar: SensorModel {
                sensor_id: 2,
                sigma_m: 0.3,
                detection_prob: 0.95,
                clutter_per_frame: 0,
                reports_motion: false,
            },
            seed,
        }
    }
}

/// True state of one target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Heading, rad.
    pub heading_rad: f64,
}

/// The running scene.
#[derive(Debug, Clone)]
pub struct Scene {
    cfg: SceneConfig,
    rng: SplitMix64,
    truth: Vec<Truth>,
    lane: Vec<usize>,
    step: u64,
}

impl Scene {
    /// Places the targets on their lanes at t = 0.
    pub fn new(cfg: SceneConfig) -> Self {
        let cols = (cfg.targets as f64).sqrt().ceil().max(1.0) as usize;
        let mut truth = Vec::with_capacity(cfg.targets);
        let mut lane = Vec::with_capacity(cfg.targets);
        for i in 0..cfg.targets {
            let (row, col) = (i / cols, i % cols);
            let heading = if row % 2 == 0 {
                0.0
            } else {
                core::f64::consts::PI
            };
            truth.push(Truth {
                x_m: col as f64 * cfg.spacing_m,
                y_m: row as f64 * cfg.spacing_m,
                speed_mps: Self::lane_speed(row, 0.0),
                heading_rad: heading,
            });
            lane.push(row);
        }
        Self {
            rng: SplitMix64::new(cfg.seed),
            cfg,
            truth,
            lane,
            step: 0,
        }
    }

    fn lane_speed(row: usize, t_s: f64) -> f64 {
        let mean = 8.0 + 0.5 * (row % 4) as f64;
        let phase = row as f64 * 0.7;
        mean + 1.5 * (core::f64::consts::TAU * t_s / 20.0 + phase).sin()
    }

    /// The scene parameters.
    pub fn config(&self) -> &SceneConfig {
        &self.cfg
    }

    /// The targets' true states at the current step.
    pub fn truth(&self) -> &[Truth] {
        &self.truth
    }

    /// Stamp of the current step, ns.
    pub fn stamp_ns(&self) -> i64 {
        self.step as i64 * self.cfg.dt_ns
    }

    /// Fills `radar` and `lidar` (cleared first; no allocation once they have the capacity of
    /// targets + clutter) with the current step's detections, then advances the truth by one
    /// step. Returns the stamp the detections belong to.
    pub fn observe_and_advance(
        &mut self,
        radar: &mut Vec<Detection>,
        lidar: &mut Vec<Detection>,
    ) -> i64 {
        let stamp_ns = self.stamp_ns();
        let (rm, lm) = (self.cfg.radar, self.cfg.lidar);
        Self::observe(&mut self.rng, &self.truth, &rm, radar);
        Self::observe(&mut self.rng, &self.truth, &lm, lidar);
        let dt_s = self.cfg.dt_ns as f64 * 1e-9;
        self.step += 1;
        let t_s = self.stamp_ns() as f64 * 1e-9;
        for (tr, &row) in self.truth.iter_mut().zip(&self.lane) {
            let v_new = Self::lane_speed(row, t_s);
            let v_mid = 0.5 * (tr.speed_mps + v_new);
            tr.x_m += v_mid * dt_s * tr.heading_rad.cos();
            tr.y_m += v_mid * dt_s * tr.heading_rad.sin();
            tr.speed_mps = v_new;
        }
        stamp_ns
    }

    /// Fills `out` (cleared first) with the current step's detections by an extra sensor
    /// `model` (any id, noise, detection rate and clutter), without advancing the truth; returns
    /// the stamp the detections belong to. Call it before [`Self::observe_and_advance`] to add
    /// sensors to a step (e.g. a second radar and a second LiDAR). It draws from the scene's
    /// PRNG, so the noise of later frames depends on the calls made; the same sequence of calls
    /// gives the same detections.
    pub fn observe_with(&mut self, model: &SensorModel, out: &mut Vec<Detection>) -> i64 {
        Self::observe(&mut self.rng, &self.truth, model, out);
        self.stamp_ns()
    }

    fn observe(rng: &mut SplitMix64, truth: &[Truth], m: &SensorModel, out: &mut Vec<Detection>) {
        out.clear();
        for (i, t) in truth.iter().enumerate() {
            if rng.uniform() >= m.detection_prob {
                continue;
            }
            let mut d = Detection::at(
                t.x_m + m.sigma_m * rng.normal(),
                t.y_m + m.sigma_m * rng.normal(),
            )
            .with_object_id(i as u32 + 1)
            .with_confidence(0.5 + 0.5 * rng.uniform() as f32);
            if m.reports_motion {
                let speed = (t.speed_mps + 0.3 * rng.normal()).max(0.0);
                d = d.with_motion(speed, t.heading_rad + 0.05 * rng.normal());
            }
            out.push(d);
        }
        if m.clutter_per_frame > 0 && !truth.is_empty() {
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for t in truth {
                x0 = x0.min(t.x_m);
                x1 = x1.max(t.x_m);
                y0 = y0.min(t.y_m);
                y1 = y1.max(t.y_m);
            }
            for _ in 0..m.clutter_per_frame {
                let x = x0 - 20.0 + (x1 - x0 + 40.0) * rng.uniform();
                let y = y0 - 20.0 + (y1 - y0 + 40.0) * rng.uniform();
                out.push(Detection::at(x, y).with_confidence(0.3));
            }
        }
    }
}

/// A target moving at constant velocity: `p(t) = p₀ + v t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CvTarget {
    /// East at t = 0, m.
    pub x_m: f64,
    /// North at t = 0, m.
    pub y_m: f64,
    /// East velocity, m/s.
    pub vx_mps: f64,
    /// North velocity, m/s.
    pub vy_mps: f64,
}

impl CvTarget {
    /// The true position at `t_ns`, m (the motion law, closed form).
    pub fn position_at(&self, t_ns: i64) -> (f64, f64) {
        let t_s = t_ns as f64 * 1e-9;
        (self.x_m + self.vx_mps * t_s, self.y_m + self.vy_mps * t_s)
    }

    /// Speed, m/s.
    pub fn speed_mps(&self) -> f64 {
        self.vx_mps.hypot(self.vy_mps)
    }

    /// Heading, rad.
    pub fn heading_rad(&self) -> f64 {
        self.vy_mps.atan2(self.vx_mps)
    }
}

/// A sensor whose frames are sampled before the step stamp they are delivered with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaggedSensor {
    /// Noise, detection rate, clutter and motion reports (clutter is placed around the targets).
    pub model: SensorModel,
    /// The lag of a frame's sample time behind the step stamp, drawn uniformly per frame from
    /// `[lo, hi]`, ns (`[0, 0]`: sampled at the step stamp).
    pub lag_ns: [i64; 2],
}

/// Constant-velocity targets observed by [`LaggedSensor`]s.
#[derive(Debug, Clone)]
pub struct LaggedScene {
    targets: Vec<CvTarget>,
    rng: SplitMix64,
}

impl LaggedScene {
    /// The targets (positions at t = 0) and the seed of the noise.
    pub fn new(targets: Vec<CvTarget>, seed: u64) -> Self {
        Self {
            targets,
            rng: SplitMix64::new(seed),
        }
    }

    /// `n` targets side by side in lanes `spacing_m` apart, all driving east at `speed_mps`.
    pub fn lanes(n: usize, spacing_m: f64, speed_mps: f64, seed: u64) -> Self {
        let targets = (0..n)
            .map(|i| CvTarget {
                x_m: 0.0,
                y_m: i as f64 * spacing_m,
                vx_mps: speed_mps,
                vy_mps: 0.0,
            })
            .collect();
        Self::new(targets, seed)
    }

    /// The targets.
    pub fn targets(&self) -> &[CvTarget] {
        &self.targets
    }

    /// Fills `out` (cleared first; no allocation once it has the capacity of targets + clutter)
    /// with the frame `sensor` delivers for the step at `step_ns`: sampled at `step_ns − lag`,
    /// each detection the target's true position at that instant plus noise. Returns the frame's
    /// sample stamp.
    pub fn observe(
        &mut self,
        sensor: &LaggedSensor,
        step_ns: i64,
        out: &mut Vec<Detection>,
    ) -> i64 {
        let [lo, hi] = sensor.lag_ns;
        let lag_ns = lo + ((hi - lo).max(0) as f64 * self.rng.uniform()).round() as i64;
        let stamp_ns = step_ns - lag_ns;
        let m = &sensor.model;
        out.clear();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (i, t) in self.targets.iter().enumerate() {
            let (x, y) = t.position_at(stamp_ns);
            (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            if self.rng.uniform() >= m.detection_prob {
                continue;
            }
            let mut d = Detection::at(
                x + m.sigma_m * self.rng.normal(),
                y + m.sigma_m * self.rng.normal(),
            )
            .with_object_id(i as u32 + 1);
            if m.reports_motion {
                let speed = (t.speed_mps() + 0.3 * self.rng.normal()).max(0.0);
                d = d.with_motion(speed, t.heading_rad() + 0.05 * self.rng.normal());
            }
            out.push(d);
        }
        if !self.targets.is_empty() {
            for _ in 0..m.clutter_per_frame {
                let x = x0 - 20.0 + (x1 - x0 + 40.0) * self.rng.uniform();
                let y = y0 - 20.0 + (y1 - y0 + 40.0) * self.rng.uniform();
                out.push(Detection::at(x, y).with_confidence(0.3));
            }
        }
        stamp_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_scene() {
        let cfg = SceneConfig::paper_like(10, 7);
        let (mut a, mut b) = (Scene::new(cfg), Scene::new(cfg));
        let (mut ra, mut la, mut rb, mut lb) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..50 {
            assert_eq!(
                a.observe_and_advance(&mut ra, &mut la),
                b.observe_and_advance(&mut rb, &mut lb)
            );
            assert_eq!((&ra, &la), (&rb, &lb));
        }
        let mut c = Scene::new(SceneConfig::paper_like(10, 8));
        let (mut rc, mut lc) = (Vec::new(), Vec::new());
        c.observe_and_advance(&mut rc, &mut lc);
        let mut a = Scene::new(cfg);
        a.observe_and_advance(&mut ra, &mut la);
        assert_ne!(la, lc, "another seed gives other noise");
    }

    #[test]
    fn noise_and_detection_rate_match_the_model() {
        let mut cfg = SceneConfig::paper_like(50, 3);
        cfg.radar.clutter_per_frame = 0;
        let mut s = Scene::new(cfg);
        let (mut r, mut l) = (Vec::new(), Vec::new());
        let (mut n, mut sq, mut frames) = (0usize, 0.0, 0usize);
        for _ in 0..200 {
            let truth = s.truth().to_vec();
            s.observe_and_advance(&mut r, &mut l);
            for d in &l {
                let t = truth[d.object_id as usize - 1];
                sq += (d.x_m - t.x_m).powi(2) + (d.y_m - t.y_m).powi(2);
                n += 1;
            }
            frames += 1;
        }
        let rate = n as f64 / (frames * 50) as f64;
        let sigma = (sq / (2 * n) as f64).sqrt();
        assert!((rate - 0.95).abs() < 0.01, "rate {rate}");
        assert!((sigma - 0.3).abs() < 0.01, "sigma {sigma}");
    }

    #[test]
    fn an_extra_sensor_observes_the_current_truth_without_advancing() {
        let cfg = SceneConfig::paper_like(20, 11);
        let mut s = Scene::new(cfg);
        let (mut r, mut l) = (Vec::new(), Vec::new());
        s.observe_and_advance(&mut r, &mut l);
        let extra = SensorModel {
            sensor_id: 7,
            sigma_m: 0.1,
            detection_prob: 1.0,
            clutter_per_frame: 2,
            reports_motion: true,
        };
        let (truth, stamp_ns) = (s.truth().to_vec(), s.stamp_ns());
        let mut out = vec![Detection::at(1e6, 1e6)];
        assert_eq!(s.observe_with(&extra, &mut out), stamp_ns);
        assert_eq!(s.stamp_ns(), stamp_ns, "the step did not advance");
        assert_eq!(s.truth(), &truth[..], "the truth did not move");
        assert_eq!(
            out.len(),
            20 + 2,
            "every target plus the clutter; cleared first"
        );
        for (i, d) in out[..20].iter().enumerate() {
            assert_eq!(d.object_id as usize, i + 1);
            let t = truth[i];
            assert!((d.x_m - t.x_m).abs() < 1.0 && (d.y_m - t.y_m).abs() < 1.0);
            assert!(d.motion().is_some());
        }
        // Deterministic: the same calls on the same scene give the same detections.
        let mut again = Scene::new(cfg);
        again.observe_and_advance(&mut r, &mut l);
        let mut out2 = Vec::new();
        again.observe_with(&extra, &mut out2);
        assert_eq!(out, out2);
    }

    #[test]
    fn lagged_frames_sample_the_motion_law_at_their_own_stamp() {
        let mut s = LaggedScene::lanes(3, 10.0, 11.0, 4);
        let sensor = LaggedSensor {
            model: SensorModel {
                sensor_id: 1,
                sigma_m: 1e-9,
                detection_prob: 1.0,
                clutter_per_frame: 0,
                reports_motion: true,
            },
            lag_ns: [50_000_000, 99_000_000],
        };
        let mut out = Vec::new();
        let mut lags = Vec::new();
        for k in 1..200 {
            let step_ns = k * 100_000_000;
            let stamp = s.observe(&sensor, step_ns, &mut out);
            lags.push(step_ns - stamp);
            assert_eq!(out.len(), 3);
            for (i, d) in out.iter().enumerate() {
                // x = 11 m/s · t, y = 10 m · lane.
                let want_x = 11.0 * stamp as f64 * 1e-9;
                assert!((d.x_m - want_x).abs() < 1e-6, "{} vs {want_x}", d.x_m);
                assert!((d.y_m - 10.0 * i as f64).abs() < 1e-6);
            }
        }
        assert!(lags.iter().all(|l| (50_000_000..=99_000_000).contains(l)));
        let (min, max) = (lags.iter().min(), lags.iter().max());
        assert!(
            min < Some(&55_000_000) && max > Some(&94_000_000),
            "{min:?} {max:?}"
        );
    }
}
