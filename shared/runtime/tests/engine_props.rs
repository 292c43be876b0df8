//! Late frames folded in (issue 14, point 2): with a horizon, whatever the delays and the
//! arrival order of the frames (each sensor's own frames in stamp order, every frame within
//! the horizon), the final outputs of the real-time engine are bit-identical to a replay of
//! the same frames; a frame beyond the horizon is counted as late and changes nothing but its
//! own contribution; steady state and rollback allocate nothing.
//!
//! The replay reference is computed independently of the scheduler: the frames are grouped by
//! window `(t_{k−1}, t_k]` on the grid `t_0 = ⌈min stamp⌉_Δ`, ordered by (stamp, configured
//! sensor order), and handed to a fresh `Tracker` step by step.

use proptest::prelude::*;
use roadfuse_fusion::config::{Method, Timing, bundled};
use roadfuse_fusion::synthetic::{LaggedScene, LaggedSensor, SensorModel};
use roadfuse_fusion::{SensorBatch, Tracker, TrackerConfig};
use roadfuse_runtime::engine::Engine;
use roadfuse_runtime::scheduler::{Mode, Offer, SchedulerConfig};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in};
use roadfuse_wire::{Detection, DetectionFrame, FLAG_END_OF_STREAM};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const STEP_NS: i64 = 100_000_000;
const MS: i64 = 1_000_000;
/// Configured sensor order of the bundled configuration: radar (1), then LiDAR (2).
const IDS: [u16; 2] = [1, 2];

/// One sensor frame: sensor, sequence, sample stamp, detections.
#[derive(Debug, Clone)]
struct Frame {
    sensor_id: u16,
    sequence: u64,
    stamp_ns: i64,
    detections: Vec<Detection>,
}

/// `n` radar and `n` LiDAR frames of 6 vehicles: the radar sampled 0–60 ms before each
/// 100 ms mark, the LiDAR 20–99 ms before it (not in phase with the radar).
fn frames(n: usize, seed: u64) -> Vec<Frame> {
    let mut scene = LaggedScene::lanes(6, 4.0, 11.0, seed);
    let radar = LaggedSensor {
        model: SensorModel {
            sensor_id: 1,
            sigma_m: 1.0,
            detection_prob: 0.9,
            clutter_per_frame: 1,
            reports_motion: true,
        },
        lag_ns: [0, 60 * MS],
    };
    let lidar = LaggedSensor {
        model: SensorModel {
            sensor_id: 2,
            sigma_m: 0.2,
            detection_prob: 0.9,
            clutter_per_frame: 0,
            reports_motion: false,
        },
        lag_ns: [20 * MS, 99 * MS],
    };
    let mut out = Vec::new();
    let mut buf = Vec::new();
    for i in 0..n {
        // The marks start at 1 s so that every stamp is positive.
        let mark = 1_000 * MS + i as i64 * STEP_NS;
        for s in [&radar, &lidar] {
            let stamp_ns = scene.observe(s, mark, &mut buf);
            out.push(Frame {
                sensor_id: s.model.sensor_id,
                sequence: i as u64,
                stamp_ns,
                detections: buf.clone(),
            });
        }
    }
    out
}

fn config(timing: Timing) -> TrackerConfig {
    let mut cfg = bundled::tracker_config(Method::Aekf, "full").expect("bundled config");
    cfg.fusion.timing = timing;
    cfg
}

/// Bit patterns of one step's output: (k, t_k, per track id, status, hits, misses, x, P).
type StepBits = (u64, i64, Vec<(u64, u32, u32, u32, Vec<u64>)>);

fn bits(k: u64, t_k_ns: i64, tracks: &[roadfuse_fusion::Track]) -> StepBits {
    let rows = tracks
        .iter()
        .map(|t| {
            let w = t.to_wire();
            let v = w.x.iter().chain(&w.p_upper).map(|x| x.to_bits()).collect();
            (w.id, w.status, w.hits, w.misses, v)
        })
        .collect();
    (k, t_k_ns, rows)
}

/// The replay reference, independent of the scheduler (see the module documentation).
fn reference(cfg: &TrackerConfig, frames: &[Frame]) -> Vec<StepBits> {
    let mut tracker = Tracker::new(cfg.clone()).expect("valid");
    let min = frames.iter().map(|f| f.stamp_ns).min().expect("frames");
    let max = frames.iter().map(|f| f.stamp_ns).max().expect("frames");
    let t0 = min.div_euclid(STEP_NS) * STEP_NS + if min % STEP_NS == 0 { 0 } else { STEP_NS };
    let mut out = Vec::new();
    let mut k = 0u64;
    loop {
        let t_k = t0 + k as i64 * STEP_NS;
        let mut in_window: Vec<&Frame> = frames
            .iter()
            .filter(|f| f.stamp_ns <= t_k && f.stamp_ns > t_k - STEP_NS)
            .collect();
        let rank = |id: u16| IDS.iter().position(|&i| i == id);
        in_window.sort_by_key(|f| (f.stamp_ns, rank(f.sensor_id), f.sequence));
        let batches: Vec<SensorBatch<'_>> = in_window
            .iter()
            .map(|f| SensorBatch {
                sensor_id: f.sensor_id,
                stamp_ns: f.stamp_ns,
                detections: &f.detections,
            })
            .collect();
        let tracks = tracker.step(t_k, &batches).expect("step");
        out.push(bits(k, t_k, tracks));
        if t_k >= max {
            return out;
        }
        k += 1;
    }
}

fn wire(f: &Frame) -> Box<DetectionFrame> {
    let mut w = DetectionFrame::boxed(f.sensor_id, f.sequence, f.stamp_ns);
    for d in &f.detections {
        w.push(*d).expect("fits");
    }
    w
}

/// The real-time run: each frame offered at its arrival time (the virtual monotonic clock is
/// the sample time base), the engine stepped after every arrival until nothing is due, then
/// every sensor's end of stream with its last frame. Returns the final outputs and the
/// engine.
fn realtime(
    cfg: &TrackerConfig,
    frames: &[(Frame, i64)],
    horizon_steps: i64,
    eager: bool,
) -> (Vec<StepBits>, Engine) {
    let sched = SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 5 * MS,
        },
        horizon_ns: horizon_steps * STEP_NS,
        eager,
        ..SchedulerConfig::default()
    };
    let mut engine = Engine::new(cfg.clone(), sched, &IDS).expect("valid");
    let mut order: Vec<usize> = (0..frames.len()).collect();
    order.sort_by_key(|&i| (frames[i].1, frames[i].0.sensor_id, frames[i].0.sequence));
    let mut finals = Vec::new();
    let mut now = 0;
    for i in order {
        let (f, arrival) = &frames[i];
        now = *arrival;
        let offer = engine.offer(&wire(f), now);
        assert!(
            matches!(offer, Offer::Accepted | Offer::Folded { .. } | Offer::Late),
            "{offer:?}"
        );
        drive(&mut engine, now, &mut finals);
    }
    for (n, id) in IDS.iter().enumerate() {
        let mut eos = DetectionFrame::boxed(*id, 1_000_000 + n as u64, 0);
        eos.header.flags = FLAG_END_OF_STREAM;
        engine.offer(&eos, now);
    }
    drive(&mut engine, now, &mut finals);
    assert!(engine.is_done(), "{engine:?}");
    engine.finish();
    drive(&mut engine, now, &mut finals);
    (finals, engine)
}

/// Steps the engine until nothing is due, handing out the final outputs after each step.
fn drive(engine: &mut Engine, now: i64, finals: &mut Vec<StepBits>) {
    loop {
        let fired = engine.step(now, true);
        while let Some(f) = engine.next_final() {
            finals.push(bits(f.k, f.t_k_ns, f.tracks));
        }
        if fired.is_none() {
            break;
        }
    }
}

/// Arrival times: FIFO per sensor (`a_i = max(stamp_i + delay_i, a_{i−1})`), the globally
/// first frame on time (it fixes the real-time grid, as a replay's first stamp does).
fn arrivals(frames: &[Frame], delays_ns: &[i64]) -> Vec<(Frame, i64)> {
    let first = frames
        .iter()
        .enumerate()
        .min_by_key(|(_, f)| f.stamp_ns)
        .map(|(i, _)| i)
        .expect("frames");
    let mut last = [i64::MIN; 2];
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let d = if i == first {
                0
            } else {
                delays_ns[i % delays_ns.len()]
            };
            let s = IDS.iter().position(|&id| id == f.sensor_id).expect("known");
            let a = (f.stamp_ns + d).max(last[s]);
            last[s] = a;
            (f.clone(), a)
        })
        .collect()
}

/// The real-time run's steps up to the reference's last (a live run goes on firing empty
/// steps by deadline after the data ends; a replay stops at its last frame).
fn head(mut v: Vec<StepBits>, n: usize) -> Vec<StepBits> {
    v.truncate(n);
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    #[test]
    fn any_delays_within_the_horizon_give_the_replay_bit_for_bit(
        seed in 0u64..1_000,
        horizon_steps in 2i64..=6,
        eager in any::<bool>(),
        exact in any::<bool>(),
        delays in proptest::collection::vec(0.0f64..1.0, 1..40),
    ) {
        let timing = if exact { Timing::Exact } else { Timing::Quantised };
        let cfg = config(timing);
        let data = frames(40, seed);
        // Every frame arrives less than H − 1 steps after its stamp: within the horizon.
        let max_delay = (horizon_steps - 1) * STEP_NS - 1;
        let delays_ns: Vec<i64> = delays.iter().map(|u| (u * max_delay as f64) as i64).collect();
        let expected = reference(&cfg, &data);
        let (got, engine) = realtime(&cfg, &arrivals(&data, &delays_ns), horizon_steps, eager);
        let stats = engine.scheduler().stats();
        for c in &stats.sensors {
            prop_assert_eq!(c.late, 0, "sensor {} dropped late frames", c.sensor_id);
        }
        prop_assert!(got.len() >= expected.len(), "{} final steps, replay {}", got.len(), expected.len());
        prop_assert_eq!(head(got, expected.len()), expected);
    }
}

#[test]
fn without_delay_and_without_a_horizon_the_live_run_is_the_replay() {
    // Guards the reference: no frame late, no rollback, the plain real-time scheduler.
    let cfg = config(Timing::Quantised);
    let data = frames(30, 5);
    let expected = reference(&cfg, &data);
    let on_time: Vec<(Frame, i64)> = data.iter().map(|f| (f.clone(), f.stamp_ns)).collect();
    // A LiDAR frame sampled after the radar frame of the same window arrives before the step
    // fires by deadline (5 ms slack after t_k): nothing is late even without a horizon.
    let (got, engine) = realtime(&cfg, &on_time, 0, false);
    assert_eq!(engine.stats().rollbacks, 0);
    assert_eq!(head(got, expected.len()), expected);
}

#[test]
fn late_frames_are_folded_in_by_rollbacks_and_change_the_result_only_back_to_the_replay() {
    let cfg = config(Timing::Exact);
    let data = frames(40, 9);
    let expected = reference(&cfg, &data);
    // Every LiDAR frame 250 ms late (V2X), the radar on time; horizon 5 steps.
    let delayed: Vec<(Frame, i64)> = data
        .iter()
        .map(|f| {
            let d = if f.sensor_id == 2 { 250 * MS } else { 0 };
            (f.clone(), f.stamp_ns + d)
        })
        .collect();
    let (got, engine) = realtime(&cfg, &delayed, 5, false);
    let st = engine.scheduler().stats();
    assert_eq!(st.sensors[1].late, 0);
    assert_eq!(
        st.sensors[1].folded, 40,
        "every LiDAR frame arrives after its window"
    );
    assert!(engine.stats().rollbacks >= 30, "{:?}", engine.stats());
    assert!(
        engine.stats().deepest_rollback_steps >= 2,
        "{:?}",
        engine.stats()
    );
    assert_eq!(head(got, expected.len()), expected.clone());

    // Without a horizon the same LiDAR frames are dropped: the result is the radar alone.
    let (dropped, engine) = realtime(&cfg, &delayed, 0, false);
    assert_eq!(engine.scheduler().stats().sensors[1].late, 40);
    let radar_only: Vec<Frame> = data.iter().filter(|f| f.sensor_id == 1).cloned().collect();
    let expected_radar = reference(&cfg, &radar_only);
    assert_eq!(head(dropped, expected_radar.len()), expected_radar);
    assert_ne!(expected_radar, expected, "the LiDAR frames matter");
}

#[test]
fn a_frame_beyond_the_horizon_is_counted_late_and_changes_nothing_else() {
    let cfg = config(Timing::Quantised);
    let data = frames(30, 21);
    // LiDAR frame 12 comes 900 ms late, past a 3-step horizon (its own sensor's later frames
    // come on time before it).
    let victim = data
        .iter()
        .position(|f| f.sensor_id == 2 && f.sequence == 12)
        .expect("frame");
    let timed: Vec<(Frame, i64)> = data
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let d = if i == victim { 900 * MS } else { 0 };
            (f.clone(), f.stamp_ns + d)
        })
        .collect();
    let (got, engine) = realtime(&cfg, &timed, 3, true);
    let st = engine.scheduler().stats();
    assert_eq!((st.sensors[1].late, st.sensors[0].late), (1, 0));
    let mut without = data.clone();
    without.remove(victim);
    let expected = reference(&cfg, &without);
    assert_eq!(head(got, expected.len()), expected);
}

#[test]
fn eager_firing_publishes_a_step_at_its_first_frame_and_revises_it() {
    let cfg = config(Timing::Exact);
    let data = frames(10, 3);
    let timed: Vec<(Frame, i64)> = data.iter().map(|f| (f.clone(), f.stamp_ns)).collect();
    let sched = SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 5 * MS,
        },
        horizon_ns: 3 * STEP_NS,
        eager: true,
        ..SchedulerConfig::default()
    };
    let mut engine = Engine::new(cfg, sched, &IDS).expect("valid");
    let mut order: Vec<&(Frame, i64)> = timed.iter().collect();
    order.sort_by_key(|(f, a)| (*a, f.sensor_id));
    let mut revisions = Vec::new();
    for (f, a) in order {
        engine.offer(&wire(f), *a);
        // Nothing is due by deadline at the arrival (t_k ≥ stamp), so whatever fires here
        // fired on the arrival.
        while let Some(fired) = engine.step(*a, true) {
            revisions.push((fired.k, fired.revision, f.sensor_id));
            while engine.next_final().is_some() {}
        }
    }
    // Step k fires at the first frame of its window, then is re-run once when the other
    // sensor's frame of the window comes.
    for k in 1..9u64 {
        let of_k: Vec<u32> = revisions
            .iter()
            .filter(|(s, _, _)| *s == k)
            .map(|(_, r, _)| *r)
            .collect();
        assert_eq!(of_k, [0, 1], "step {k}: {revisions:?}");
    }
}

#[test]
fn steady_state_and_rollbacks_allocate_nothing() {
    let cfg = config(Timing::Exact);
    let data = frames(400, 17);
    // The LiDAR 150–250 ms late (FIFO), the radar on time: a rollback of 2–3 steps for every
    // LiDAR frame.
    let delays: Vec<i64> = (0..data.len())
        .map(|i| 150 * MS + (i as i64 * 37 % 100) * MS)
        .collect();
    let timed = arrivals(&data, &delays);
    let timed: Vec<(Frame, i64)> = timed
        .into_iter()
        .map(|(f, a)| {
            let a = if f.sensor_id == 1 { f.stamp_ns } else { a };
            (f, a)
        })
        .collect();
    let sched = SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 5 * MS,
        },
        horizon_ns: 5 * STEP_NS,
        ..SchedulerConfig::default()
    };
    let mut engine = Engine::new(cfg, sched, &IDS).expect("valid");
    let mut order: Vec<usize> = (0..timed.len()).collect();
    order.sort_by_key(|&i| (timed[i].1, timed[i].0.sensor_id));
    let wired: Vec<(Box<DetectionFrame>, i64)> = order
        .iter()
        .map(|&i| (wire(&timed[i].0), timed[i].1))
        .collect();
    let run = |engine: &mut Engine, range: std::ops::Range<usize>| {
        let mut rows = 0usize;
        for (w, a) in &wired[range] {
            engine.offer(w, *a);
            while engine.step(*a, true).is_some() {}
            while let Some(f) = engine.next_final() {
                rows += f.tracks.len();
            }
        }
        rows
    };
    let warm = wired.len() / 4;
    run(&mut engine, 0..warm);
    let before = engine.stats();
    let (allocs, rows) = allocations_in(|| run(&mut engine, warm..wired.len()));
    let after = engine.stats();
    assert!(
        after.rollbacks - before.rollbacks >= 200,
        "{before:?} → {after:?}"
    );
    assert!(rows >= 6 * 200, "the steps did real work: {rows} rows");
    assert_eq!(allocs, 0, "{allocs} allocations");
}
