//! `Tracker::step` allocates nothing in steady state: 1,000 steps with 32 targets and 2×32
//! detections per step (plus radar clutter), counted by a global allocator, with quantised
//! timing and with exact timing (frames stamped before the step, apart from each other), with
//! greedy, optimal and gnn assignment, the EKF and the IMM, and the paper's hit count and the
//! track score with every situated P_D declaration (motion, occlusion, range).
//!
//! The counter only counts on the thread that armed it, so the test harness's own threads
//! cannot disturb the figure.

use roadfuse_fusion::config::{
    AssignmentMethod, ConfirmationRule, Coverage, EstimatorKind, Method, MotionDetect, Occlusion,
    RangeFalloff, Timing, TrackerConfig, bundled,
};
use roadfuse_fusion::synthetic::{Scene, SceneConfig};
use roadfuse_fusion::{SensorBatch, Tracker};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in as count};
use roadfuse_wire::Detection;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Pre-generates `steps` frames of the scene: (stamp, radar, lidar).
fn frames(steps: usize) -> Vec<(i64, Vec<Detection>, Vec<Detection>)> {
    let mut cfg = SceneConfig::paper_like(32, 11);
    cfg.radar.detection_prob = 1.0; // 32 radar detections (+1 clutter) per step
    cfg.lidar.detection_prob = 1.0; // 32 LiDAR detections per step
    let mut scene = Scene::new(cfg);
    (0..steps)
        .map(|_| {
            let (mut r, mut l) = (Vec::with_capacity(64), Vec::with_capacity(64));
            let stamp = scene.observe_and_advance(&mut r, &mut l);
            (stamp, r, l)
        })
        .collect()
}

/// The score rule with each sensor's evidence declared as a fixed sensor's at the scene's origin:
/// all round, P_D by motion, hidden behind a nearer track, falling with range.
fn score_rule(cfg: &mut TrackerConfig) {
    cfg.confirmation.rule = ConfirmationRule::Score;
    cfg.confirmation.outside_max_coast_s = Some(1.0);
    cfg.confirmation.max_position_sd_m = Some(5.0);
    for s in &mut cfg.sensors {
        s.p_detect = Some(0.8);
        s.clutter_per_m2 = Some(1e-5);
        s.coverage = Some(Coverage {
            range_m: 1000.0,
            half_fov_deg: 180.0,
            boresight_deg: 0.0,
            east_m: 0.0,
            north_m: 0.0,
        });
        s.p_detect_by_motion = Some(MotionDetect {
            standing: Some(0.05),
            standing_below_mps: 0.5,
            receding: Some(0.3),
        });
        s.occlusion = Some(Occlusion {
            factor: 0.1,
            half_width_m: 1.0,
        });
        s.p_detect_falloff = Some(RangeFalloff {
            range_m: 1000.0,
            exponent: 2.0,
        });
    }
}

#[test]
fn the_counter_sees_allocations() {
    // Guards the guard: a counter that never counts would pass everything below.
    let (n, v) = count(|| vec![1u8; 100]);
    assert!(n >= 1, "allocation not counted");
    drop(v);
}

#[test]
fn steady_state_steps_allocate_nothing() {
    const WARMUP: usize = 100;
    const MEASURED: usize = 1000;
    let data = frames(WARMUP + MEASURED);
    // Each method with brute-force association and with spatial gating on every batch, with
    // both timings, with greedy, optimal and gnn assignment, and with the EKF and the IMM.
    for (method, spatial, timing, assignment, estimator) in
        [Method::Sekf, Method::Aekf, Method::Lidar, Method::Radar]
            .into_iter()
            .flat_map(|m| [(m, false), (m, true)])
            .flat_map(|(m, s)| [(m, s, Timing::Quantised), (m, s, Timing::Exact)])
            .flat_map(|(m, s, t)| {
                [
                    (m, s, t, AssignmentMethod::Greedy),
                    (m, s, t, AssignmentMethod::Optimal),
                    (m, s, t, AssignmentMethod::Gnn),
                ]
            })
            .flat_map(|(m, s, t, a)| {
                [
                    (m, s, t, a, EstimatorKind::Ekf),
                    (m, s, t, a, EstimatorKind::Imm),
                ]
            })
    {
        for score in [false, true] {
            let mut cfg = bundled::tracker_config(method, "full").expect("valid");
            cfg.association.spatial_min_pairs = if spatial { 0 } else { usize::MAX };
            cfg.association.assignment = assignment;
            cfg.fusion.timing = timing;
            cfg.estimator = estimator;
            if score {
                score_rule(&mut cfg);
            }
            let exact = timing == Timing::Exact;
            let mut tracker = Tracker::new(cfg).expect("valid");
            let run = |tracker: &mut Tracker, range: std::ops::Range<usize>| {
                let mut confirmed = 0usize;
                for (k, (stamp, r, l)) in data[range.clone()].iter().enumerate() {
                    // Exact timing: the radar frame taken 50–99 ms before the step, the LiDAR frame
                    // 0–39 ms before it, so every step has two instants and a track's estimate
                    // lags the report.
                    let k = (range.start + k) as i64;
                    let (lag_r, lag_l) = if exact {
                        (
                            50_000_000 + (k * 7 % 50) * 1_000_000,
                            (k * 13 % 40) * 1_000_000,
                        )
                    } else {
                        (0, 0)
                    };
                    let batches = [
                        SensorBatch {
                            sensor_id: 1,
                            stamp_ns: *stamp - lag_r,
                            detections: r,
                        },
                        SensorBatch {
                            sensor_id: 2,
                            stamp_ns: *stamp - lag_l,
                            detections: l,
                        },
                    ];
                    confirmed += tracker.step(*stamp, &batches).expect("step").len();
                }
                confirmed
            };
            run(&mut tracker, 0..WARMUP);
            let tracks_before = tracker.all_tracks().len();
            let (allocs, confirmed) = count(|| run(&mut tracker, WARMUP..WARMUP + MEASURED));
            assert!(
                tracks_before >= 32,
                "{method} {}: {tracks_before} tracks in steady state",
                timing.name()
            );
            assert!(
                confirmed >= 30 * MEASURED,
                "{method}: the steps did real work ({confirmed} confirmed track-steps, score rule {score})"
            );
            assert_eq!(
                allocs,
                0,
                "{method} ({} assignment, spatial gating {spatial}, {} timing, {}, score rule {score}): {allocs} allocations in {MEASURED} steps",
                assignment.name(),
                timing.name(),
                estimator.name()
            );
        }
    }
}
