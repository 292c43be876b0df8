//! Synthetic sensor frames for the benchmarks and the live deployment: a controllable number of
//! moving targets seen by one sensor, generated frame by frame without allocating (the load
//! generator behind the `synth-driver` processes of `roadfuse bench pipeline`, and, in live
//! mode ([`LiveSource`], [`publish_live`]), of `roadfuse serve` and `roadfuse soak`).
//!
//! The targets are those of the shared synthetic scene ([`roadfuse_fusion::synthetic`]): lanes
//! 20 m apart with alternating directions and speeds oscillating around 8–9.5 m/s. Every target
//! is detected in every frame (so a steady-state step has one track per target and one detection
//! per target from every sensor), with Gaussian position noise of the sensor's σ; a radar-kind
//! sensor also reports speed and heading, as the paper's radar does. Sensors of one run share
//! the truth (it does not depend on the seed) and differ in their noise (the seed).

use std::time::Duration;

use roadfuse_fusion::synthetic::{Scene, SceneConfig, SensorModel, SplitMix64};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{DetectionSink, TransportError};
use roadfuse_wire::{Detection, MAX_DETECTIONS};

use crate::driver::{Delivery, FrameSource, Next, PublishStats, send_end_of_stream};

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

/// When a synthetic sensor's frames are taken and delivered (issue 14): a phase against the
/// step grid, and a delivery delay (a V2X link) with jitter, FIFO like one radio link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SynthDelivery {
    /// Frame `i` is stamped at `(i + 1)·period + phase_ns`, in `[0, period)`.
    pub phase_ns: i64,
    /// Mean delivery delay, ns (0: on time).
    pub delay_ns: i64,
    /// Standard deviation of the delay (normal, clamped to `[delay/2, 2·delay]`), ns.
    pub jitter_ns: i64,
    /// Seed of the delays.
    pub seed: u64,
}

impl SynthDelivery {
    /// Every problem, each naming its field, for a sensor of `period_ns`.
    pub fn problems(&self, period_ns: i64) -> Vec<String> {
        let mut p = Vec::new();
        if !(0..period_ns).contains(&self.phase_ns) {
            p.push(format!(
                "phase {} ms: must be in [0, {}) ms (one frame period)",
                self.phase_ns as f64 * 1e-6,
                period_ns as f64 * 1e-6
            ));
        }
        if !(0..=10_000_000_000).contains(&self.delay_ns) {
            p.push(format!(
                "delay {} ms: must be in [0, 10000]",
                self.delay_ns as f64 * 1e-6
            ));
        }
        if !(0..=10_000_000_000).contains(&self.jitter_ns) {
            p.push(format!(
                "jitter {} ms: must be in [0, 10000]",
                self.jitter_ns as f64 * 1e-6
            ));
        }
        p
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
    delivery: SynthDelivery,
    delays: SplitMix64,
    last_arrival_ns: i64,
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
            delivery: SynthDelivery::default(),
            delays: SplitMix64::new(0),
            last_arrival_ns: i64::MIN,
        }
    }

    /// The same source with a phase and a delivery delay (check
    /// [`SynthDelivery::problems`] first).
    pub fn with_delivery(mut self, delivery: SynthDelivery) -> Self {
        self.delays = SplitMix64::new(delivery.seed);
        self.delivery = delivery;
        self
    }

    /// When frame `stamp_ns` arrives: `max(stamp + delay, previous arrival)`.
    fn arrival_of(&mut self, stamp_ns: i64) -> i64 {
        let d = &self.delivery;
        let delay_ns = if d.delay_ns == 0 {
            0
        } else {
            let x = d.delay_ns as f64 + d.jitter_ns as f64 * self.delays.normal();
            (x.round() as i64).clamp(d.delay_ns / 2, 2 * d.delay_ns)
        };
        let a = (stamp_ns + delay_ns).max(self.last_arrival_ns);
        self.last_arrival_ns = a;
        a
    }
}

impl SynthSource {
    /// Number of frames the source produces.
    pub fn frames(&self) -> usize {
        self.opts.frames
    }

    /// Sample time of frame `i`, ns. Frame 0 is at one period, so that it falls inside the
    /// scheduler's first step window.
    pub fn stamp_ns(&self, i: usize) -> i64 {
        (i as i64 + 1) * self.opts.period_ns() + self.delivery.phase_ns
    }
}

impl FrameSource for SynthSource {
    fn next_with_arrival(&mut self, out: &mut [Detection]) -> (Next, Option<i64>) {
        let next = self.next(out);
        match next {
            Next::Frame { stamp_ns, .. } => (next, Some(self.arrival_of(stamp_ns))),
            _ => (next, None),
        }
    }

    fn next(&mut self, out: &mut [Detection]) -> Next {
        if self.next >= self.opts.frames {
            return Next::End;
        }
        let stamp_ns = self.stamp_ns(self.next);
        self.scene
            .observe_and_advance(&mut self.radar, &mut self.lidar);
        self.next += 1;
        let d = if self.opts.reports_motion {
            &self.radar
        } else {
            &self.lidar
        };
        let n = d.len().min(out.len());
        out[..n].copy_from_slice(&d[..n]);
        Next::Frame { stamp_ns, count: n }
    }
}

/// The live deployment's sample clock: sample time `anchor_stamp_ns` is due at monotonic time
/// `anchor_mono_ns`, and sample time runs `speed` × as fast as the wall clock. `roadfuse serve`
/// fixes one anchor per deployment and passes it to every child, so that a restarted driver
/// continues on the same time base (and never goes back).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveClock {
    /// CLOCK_MONOTONIC ns at which `anchor_stamp_ns` is due.
    pub anchor_mono_ns: i64,
    /// Sample time due at `anchor_mono_ns`, ns.
    pub anchor_stamp_ns: i64,
    /// Sample ns per wall ns (1.0: real time).
    pub speed: f64,
}

impl LiveClock {
    /// A clock anchored now at the wall clock (Unix ns rounded down to whole seconds), for a
    /// driver started on its own.
    pub fn now(speed: f64) -> Self {
        let unix_ns = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as i64 * 1_000_000_000);
        Self {
            anchor_mono_ns: monotonic_ns(),
            anchor_stamp_ns: unix_ns,
            speed,
        }
    }

    /// The sample time at monotonic time `mono_ns`.
    pub fn stamp_at(&self, mono_ns: i64) -> i64 {
        let ahead = (mono_ns.saturating_sub(self.anchor_mono_ns)) as f64 * self.speed;
        self.anchor_stamp_ns.saturating_add(ahead as i64)
    }

    /// The monotonic time at which sample time `stamp_ns` is due.
    pub fn mono_at(&self, stamp_ns: i64) -> i64 {
        let ahead = (stamp_ns.saturating_sub(self.anchor_stamp_ns)) as f64 / self.speed;
        self.anchor_mono_ns.saturating_add(ahead as i64)
    }
}

/// Length of the live scene's ring road, m: targets leaving one end re-enter at the other, so
/// a deployment that runs for days keeps its targets inside the site (x in [−L/2, L/2)).
pub const LIVE_RING_M: f64 = 500.0;

/// A live synthetic sensor: the truth is a pure function of sample time (the lanes of
/// [`Scene`], integrated in closed form, on a ring road of [`LIVE_RING_M`]), so every sensor
/// and every restart of a sensor sees the same targets at the same stamp; the noise of frame
/// `k` is drawn from a generator seeded by `(seed, k)`. Frame `k` is stamped
/// `epoch + k · period`. Nothing is allocated per frame.
#[derive(Debug, Clone)]
pub struct LiveSource {
    opts: SynthOptions,
    epoch_ns: i64,
    cols: usize,
    ring_m: f64,
}

/// Amplitude (m/s) and period (s) of the lanes' speed oscillation (as in [`Scene`]).
const SPEED_AMPLITUDE_MPS: f64 = 1.5;
const SPEED_PERIOD_S: f64 = 20.0;
const SPACING_M: f64 = 20.0;

impl LiveSource {
    /// The live source of `opts` (its `frames` is ignored), with the truth's time origin and
    /// the frame grid at `epoch_ns` (the deployment's anchor stamp).
    pub fn new(opts: SynthOptions, epoch_ns: i64) -> Self {
        let targets = opts.targets.clamp(1, MAX_DETECTIONS);
        let cols = (targets as f64).sqrt().ceil().max(1.0) as usize;
        Self {
            opts: SynthOptions { targets, ..opts },
            epoch_ns,
            cols,
            ring_m: LIVE_RING_M.max(cols as f64 * SPACING_M),
        }
    }

    /// The stamp of frame `k`.
    pub fn stamp_of(&self, k: u64) -> i64 {
        let t = i128::from(self.epoch_ns) + i128::from(k) * i128::from(self.opts.period_ns());
        i64::try_from(t).unwrap_or(i64::MAX)
    }

    /// The first frame stamped strictly after `stamp_ns` (0 before the epoch).
    pub fn first_frame_after(&self, stamp_ns: i64) -> u64 {
        let since = i128::from(stamp_ns) - i128::from(self.epoch_ns);
        if since < 0 {
            return 0;
        }
        u64::try_from(since / i128::from(self.opts.period_ns()) + 1).unwrap_or(u64::MAX)
    }

    /// The true position, speed and heading of target `i` at sample time `stamp_ns`.
    pub fn truth(&self, i: usize, stamp_ns: i64) -> (f64, f64, f64, f64) {
        let (row, col) = (i / self.cols, i % self.cols);
        let t = (stamp_ns.saturating_sub(self.epoch_ns)) as f64 * 1e-9;
        let mean = 8.0 + 0.5 * (row % 4) as f64;
        let phase = row as f64 * 0.7;
        let w = core::f64::consts::TAU / SPEED_PERIOD_S;
        let speed = mean + SPEED_AMPLITUDE_MPS * (w * t + phase).sin();
        // ∫ speed dt from 0 to t.
        let dist = mean * t + SPEED_AMPLITUDE_MPS / w * (phase.cos() - (w * t + phase).cos());
        let (dir, heading) = if row % 2 == 0 {
            (1.0, 0.0)
        } else {
            (-1.0, core::f64::consts::PI)
        };
        let half = 0.5 * self.ring_m;
        let x = (col as f64 * SPACING_M + dir * dist + half).rem_euclid(self.ring_m) - half;
        (x, row as f64 * SPACING_M, speed, heading)
    }

    /// Writes frame `k`'s detections into `out` and returns how many.
    pub fn fill(&self, k: u64, out: &mut [Detection]) -> usize {
        let stamp = self.stamp_of(k);
        let mut rng = SplitMix64::new(self.opts.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ k);
        let sigma = self.opts.sigma_m;
        let n = self.opts.targets.min(out.len());
        for (i, d) in out[..n].iter_mut().enumerate() {
            let (x, y, speed, heading) = self.truth(i, stamp);
            let mut det = Detection::at(x + sigma * rng.normal(), y + sigma * rng.normal())
                .with_object_id(i as u32 + 1)
                .with_confidence(0.5 + 0.5 * rng.uniform() as f32);
            if self.opts.reports_motion {
                det = det.with_motion(
                    (speed + 0.3 * rng.normal()).max(0.0),
                    heading + 0.05 * rng.normal(),
                );
            }
            *d = det;
        }
        n
    }
}

/// Hostile frames a live driver can send (fault injection for `roadfuse soak`), in the order
/// [`publish_live`] cycles through them.
pub const HOSTILE_KINDS: [&str; 6] = [
    "far_future_stamp",
    "unknown_sensor_id",
    "schema_version_99",
    "count_100000",
    "nan_position",
    "stamp_one_hour_back",
];

/// How a live driver publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveOptions {
    /// The deployment's sample clock (pacing).
    pub clock: LiveClock,
    /// Added to every stamp, ns, without changing the pacing (a sensor with a wrong clock).
    pub stamp_offset_ns: i64,
    /// Before each of its first `hostile_frames` frames, send one hostile frame
    /// ([`HOSTILE_KINDS`], cycled).
    pub hostile_frames: u32,
    /// The first frame to send (`None`: the first stamped after now).
    pub first_frame: Option<u64>,
}

/// Publishes `src` live until `stop()`: frame `k` is sent when it is due on `opts.clock`
/// (the first one being the first stamped after now, so a restarted driver continues where the
/// deployment's time is, never before), stamped `stamp_of(k) + stamp_offset_ns`. On stop it
/// sends an end-of-stream marker (the sensor stopped on purpose) and returns. Nothing is
/// allocated per frame; the wait between frames checks `stop()` at least every 20 ms.
pub fn publish_live(
    sensor_id: u16,
    src: &LiveSource,
    opts: &LiveOptions,
    sink: &mut dyn DetectionSink,
    stop: &dyn Fn() -> bool,
) -> Result<PublishStats, TransportError> {
    let mut stats = PublishStats::default();
    let mut k = opts
        .first_frame
        .unwrap_or_else(|| src.first_frame_after(opts.clock.stamp_at(monotonic_ns())));
    let mut seq = 0u64;
    let mut hostile_left = opts.hostile_frames;
    let mut last_stamp = src.stamp_of(k).saturating_add(opts.stamp_offset_ns);
    let mut delivery = Delivery::new(sink);
    'frames: loop {
        let due = opts.clock.mono_at(src.stamp_of(k));
        loop {
            if stop() {
                stats.interrupted = true;
                break 'frames;
            }
            let left = due - monotonic_ns();
            if left <= 0 {
                break;
            }
            std::thread::sleep(Duration::from_nanos(left.min(20_000_000) as u64));
        }
        let stamp_ns = src.stamp_of(k).saturating_add(opts.stamp_offset_ns);
        if hostile_left > 0 {
            let kind = (opts.hostile_frames - hostile_left) as usize % HOSTILE_KINDS.len();
            hostile_left -= 1;
            sink.send(&mut |frame| {
                frame.header.sensor_id = sensor_id;
                frame.header.sequence = seq;
                frame.header.stamp_ns = stamp_ns;
                let n = src.fill(k, &mut frame.detections);
                frame.header.count = n as u32;
                match kind {
                    0 => frame.header.stamp_ns = stamp_ns.saturating_add(100_000_000_000_000_000),
                    1 => frame.header.sensor_id = sensor_id.wrapping_add(1000),
                    2 => frame.header.schema_version = 99,
                    3 => frame.header.count = 100_000,
                    4 => frame.detections[0].x_m = f64::NAN,
                    _ => frame.header.stamp_ns = stamp_ns.saturating_sub(3_600_000_000_000),
                }
            })?;
            seq += 1;
            stats.frames += 1;
            delivery.note(sensor_id, sink, &mut stats);
        }
        let mut count = 0;
        sink.send(&mut |frame| {
            frame.header.sensor_id = sensor_id;
            frame.header.sequence = seq;
            frame.header.stamp_ns = stamp_ns;
            let n = src.fill(k, &mut frame.detections);
            frame.header.count = n as u32;
            count = n;
        })?;
        seq += 1;
        stats.frames += 1;
        stats.detections += count as u64;
        last_stamp = stamp_ns;
        k += 1;
        delivery.note(sensor_id, sink, &mut stats);
    }
    send_end_of_stream(sink, sensor_id, seq, last_stamp)?;
    stats.frames += 1;
    delivery.note(sensor_id, sink, &mut stats);
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_wire::FLAG_END_OF_STREAM;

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
    fn a_phase_shifts_the_stamps_and_a_delay_the_arrivals_fifo() {
        let mut o = opts(false);
        o.frames = 2000;
        o.rate_hz = 10.0;
        let delivery = SynthDelivery {
            phase_ns: 37_000_000,
            delay_ns: 200_000_000,
            jitter_ns: 50_000_000,
            seed: 9,
        };
        assert!(delivery.problems(o.period_ns()).is_empty());
        let mut src = SynthSource::new(o).with_delivery(delivery);
        let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
        let (mut last, mut sum, mut n, mut held) = (i64::MIN, 0i64, 0i64, 0);
        while let (Next::Frame { stamp_ns, .. }, Some(a)) = src.next_with_arrival(&mut out) {
            assert_eq!(stamp_ns, (n + 1) * 100_000_000 + 37_000_000, "phase");
            assert!(a >= last, "FIFO: arrivals never go back");
            let d = a - stamp_ns;
            // The drawn delay is clamped to [100, 400] ms; a frame held back by the one before
            // it arrives with that one.
            assert!((100_000_000..=400_000_000).contains(&d) || a == last, "{d}");
            held += usize::from(a == last);
            last = a;
            sum += d;
            n += 1;
        }
        assert_eq!(n, 2000);
        // Mean of the delays: 200 ms within 5 standard errors (50 ms / √2000 ≈ 1.1 ms), plus
        // what FIFO hold-back adds (a frame 100 ms behind one drawn ≥ 100 ms later).
        let mean_ms = sum as f64 / n as f64 * 1e-6;
        assert!(
            (194.0..215.0).contains(&mean_ms),
            "mean {mean_ms} ms, {held} held"
        );
        // Bad settings are named.
        let bad = SynthDelivery {
            phase_ns: 100_000_000,
            delay_ns: -1,
            ..SynthDelivery::default()
        };
        let p = bad.problems(100_000_000).join("; ");
        assert!(p.contains("phase") && p.contains("delay"), "{p}");
    }

    #[test]
    fn every_target_in_every_frame_at_the_scene_truth() {
        let mut src = SynthSource::new(opts(true));
        assert_eq!(src.frames(), 5);
        assert_eq!(src.stamp_ns(0), 50_000_000);
        assert_eq!(src.stamp_ns(4), 250_000_000);
        let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
        assert_eq!(
            src.next(&mut out),
            Next::Frame {
                stamp_ns: 50_000_000,
                count: 12
            }
        );
        // σ = 0: the first frame is the scene's initial truth (a 4 × 3 grid, 20 m apart).
        assert_eq!((out[0].x_m, out[0].y_m), (0.0, 0.0));
        assert_eq!((out[5].x_m, out[5].y_m), (20.0, 20.0));
        assert!(out[0].speed_mps > 0.0, "radar kind reports motion");
        assert_eq!(
            src.next(&mut out),
            Next::Frame {
                stamp_ns: 100_000_000,
                count: 12
            }
        );
        // Lane 0 drives east: after 50 ms at 8–9.5 m/s the first target moved 0.4–0.5 m.
        assert!((0.35..0.5).contains(&out[0].x_m), "{}", out[0].x_m);
        // Five frames, then the end, for good.
        for k in 2..5 {
            assert!(
                matches!(src.next(&mut out), Next::Frame { stamp_ns, .. } if stamp_ns == src.stamp_ns(k))
            );
        }
        assert_eq!(src.next(&mut out), Next::End);
        assert_eq!(src.next(&mut out), Next::End);
        let mut lidar = SynthSource::new(opts(false));
        lidar.next(&mut out);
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

    fn live_opts() -> SynthOptions {
        SynthOptions {
            targets: 9,
            rate_hz: 10.0,
            frames: 0,
            sigma_m: 0.0,
            reports_motion: true,
            seed: 5,
        }
    }

    #[test]
    fn the_live_truth_is_a_function_of_time_shared_by_every_sensor_and_restart() {
        let epoch = 1_700_000_000_000_000_000;
        let a = LiveSource::new(live_opts(), epoch);
        let b = LiveSource::new(
            SynthOptions {
                seed: 99,
                reports_motion: false,
                ..live_opts()
            },
            epoch,
        );
        // At the epoch the targets stand on the 3 × 3 grid of the scene.
        assert_eq!(
            a.truth(4, epoch),
            (20.0, 20.0, a.truth(4, epoch).2, core::f64::consts::PI)
        );
        // Frame k is on the period grid; the first frame after a stamp is strictly later.
        assert_eq!(a.stamp_of(3), epoch + 300_000_000);
        assert_eq!(a.first_frame_after(epoch + 300_000_000), 4);
        assert_eq!(a.first_frame_after(epoch + 299_999_999), 3);
        assert_eq!(a.first_frame_after(epoch - 5), 0);
        let mut da = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
        let mut db = da;
        // σ = 0: both sensors see the truth exactly, whatever their seed.
        let k = 12_345;
        assert_eq!(a.fill(k, &mut da), 9);
        b.fill(k, &mut db);
        for i in 0..9 {
            assert_eq!((da[i].x_m, da[i].y_m), (db[i].x_m, db[i].y_m));
        }
        // The closed form moves as the speed says: over 0.1 s about speed × 0.1 m.
        let (x0, _, v0, _) = a.truth(0, epoch + 1_000_000_000);
        let (x1, _, v1, _) = a.truth(0, epoch + 1_100_000_000);
        let moved = x1 - x0;
        assert!((moved - 0.05 * (v0 + v1)).abs() < 1e-3, "{moved} {v0} {v1}");
        // After a day the targets are still on the ring road.
        let day = epoch + 86_400_000_000_000;
        for i in 0..9 {
            let (x, y, _, _) = a.truth(i, day);
            assert!(
                (-250.0..250.0).contains(&x) && (0.0..=40.0).contains(&y),
                "{x} {y}"
            );
        }
    }

    #[test]
    fn publish_live_stamps_on_the_shared_clock_injects_hostile_frames_and_stops() {
        use roadfuse_runtime::transport::{DetectionSource, channel_pair};
        let (mut tx, mut rx) = channel_pair("live", 512);
        // Sample time runs 100× faster than the wall: a 10 Hz sensor sends a frame per ms.
        let clock = LiveClock {
            anchor_mono_ns: monotonic_ns(),
            anchor_stamp_ns: 5_000_000_000,
            speed: 100.0,
        };
        let src = LiveSource::new(live_opts(), clock.anchor_stamp_ns);
        let opts = LiveOptions {
            clock,
            stamp_offset_ns: 7,
            hostile_frames: 2,
            first_frame: None,
        };
        let sent = std::cell::Cell::new(0u32);
        let stop = || {
            sent.set(sent.get() + 1);
            sent.get() > 100
        };
        let started_at = clock.stamp_at(monotonic_ns());
        let stats = publish_live(3, &src, &opts, &mut tx, &stop).expect("publish");
        assert!(stats.interrupted);
        let mut frames = Vec::new();
        while rx
            .try_recv(&mut |f| frames.push((f.header, f.detections().first().copied())))
            .expect("recv")
        {}
        assert_eq!(frames.len() as u64, stats.frames);
        // Two hostile frames, each before a good one.
        assert_eq!(
            frames[0].0.stamp_ns,
            frames[1].0.stamp_ns + 100_000_000_000_000_000
        );
        assert_eq!(frames[2].0.sensor_id, 1003);
        let good: Vec<_> = frames
            .iter()
            .filter(|(h, _)| h.sensor_id == 3 && h.stamp_ns < 1_000_000_000_000_000)
            .collect();
        assert!(good.len() >= 3, "{}", good.len());
        // Good frames: on the period grid plus the offset, strictly increasing, never before
        // the clock's time at start.
        for w in good.windows(2) {
            assert!(w[1].0.stamp_ns > w[0].0.stamp_ns || w[1].0.flags & FLAG_END_OF_STREAM != 0);
        }
        assert!(good[0].0.stamp_ns > started_at);
        assert_eq!((good[0].0.stamp_ns - 7 - 5_000_000_000) % 100_000_000, 0);
        let last = frames.last().expect("frames");
        assert_ne!(
            last.0.flags & FLAG_END_OF_STREAM,
            0,
            "ends with end-of-stream"
        );
    }
}
