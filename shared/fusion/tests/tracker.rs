//! Behaviour of `Tracker::step` through its public API: the fusion policies against explicit
//! EKF updates, the track lifecycle, the gate, ordering and determinism.

use nalgebra::{Matrix2, Vector2};
use roadfuse_fusion::config::Timing;
use roadfuse_fusion::config::{Method, bundled};
use roadfuse_fusion::motion::ctrv::Ctrv;
use roadfuse_fusion::motion::{PX, PY, V, YAW};
use roadfuse_fusion::synthetic::{LaggedScene, LaggedSensor, Scene, SceneConfig, SensorModel};
use roadfuse_fusion::{
    Estimate, Estimator, FusionPolicy, SensorBatch, StepError, Tracker, TrackerConfig,
};
use roadfuse_wire::{Detection, TrackStatus};

const RADAR: u16 = 1;
const LIDAR: u16 = 2;
const DT_NS: i64 = 100_000_000;

fn cfg(method: Method) -> TrackerConfig {
    bundled::tracker_config(method, "full").expect("shipped config is valid")
}

fn batch(sensor_id: u16, stamp_ns: i64, detections: &[Detection]) -> SensorBatch<'_> {
    SensorBatch {
        sensor_id,
        stamp_ns,
        detections,
    }
}

/// One track born from a LiDAR detection at the origin, then one step with a radar and a LiDAR
/// detection. Returns the tracker and the track's estimate just before the second step.
fn born_then(
    method: Method,
    zr: [f64; 2],
    zl: [f64; 2],
) -> (Tracker, roadfuse_fusion::ekf::Estimate) {
    let mut t = Tracker::new(cfg(method)).expect("valid");
    t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step 0");
    assert_eq!(t.all_tracks().len(), 1);
    let before = t.all_tracks()[0].estimate;
    let r = [Detection::at(zr[0], zr[1])];
    let l = [Detection::at(zl[0], zl[1])];
    // Slice order deliberately lidar first: the tracker must still apply radar first.
    t.step(DT_NS, &[batch(LIDAR, DT_NS, &l), batch(RADAR, DT_NS, &r)])
        .expect("step 1");
    (t, before)
}

#[test]
fn sekf_equals_two_explicit_sequential_updates_radar_first() {
    let c = cfg(Method::Sekf);
    let (sr, sl) = (c.sensors[0].sigma_m, c.sensors[1].sigma_m);
    assert_eq!((sr, sl), (9.0, 0.4), "paper SEKF table");
    let (t, mut e) = born_then(Method::Sekf, [1.0, 0.2], [0.9, 0.1]);
    e.predict(0.1, c.noise);
    let mut reversed = e;
    e.update(&Vector2::new(1.0, 0.2), &(Matrix2::identity() * sr * sr))
        .expect("radar");
    e.update(&Vector2::new(0.9, 0.1), &(Matrix2::identity() * sl * sl))
        .expect("lidar");
    let got = t.all_tracks()[0];
    assert_eq!(got.estimate, e, "bit-identical to radar-then-lidar updates");
    assert_eq!(t.all_tracks().len(), 1, "both detections were associated");
    assert_eq!((got.hits, got.misses), (2, 0));
    // The order matters (the test would catch a lidar-first implementation).
    reversed
        .update(&Vector2::new(0.9, 0.1), &(Matrix2::identity() * sl * sl))
        .expect("lidar");
    reversed
        .update(&Vector2::new(1.0, 0.2), &(Matrix2::identity() * sr * sr))
        .expect("radar");
    assert_ne!(got.estimate, reversed);
}

#[test]
fn aekf_applies_one_update_with_the_information_average() {
    let c = cfg(Method::Aekf);
    let (sr, sl) = (c.sensors[0].sigma_m, c.sensors[1].sigma_m);
    assert_eq!((sr, sl), (9.0, 0.5), "paper AEKF table");
    let (t, mut e) = born_then(Method::Aekf, [1.0, 0.2], [0.9, 0.1]);
    // R̄ = (1/81 + 1/0.25)⁻¹ I = (81·0.25 / (0.25 + 81)) I; z̄ = (0.25 z_r + 81 z_l) / 81.25.
    let r_bar = 81.0 * 0.25 / 81.25;
    let z_bar = Vector2::new(
        (0.25 * 1.0 + 81.0 * 0.9) / 81.25,
        (0.25 * 0.2 + 81.0 * 0.1) / 81.25,
    );
    e.predict(0.1, c.noise);
    e.update(&z_bar, &(Matrix2::identity() * r_bar))
        .expect("fused");
    let got = t.all_tracks()[0].estimate;
    assert!((got.x - e.x).norm() < 1e-12, "{} vs {}", got.x, e.x);
    assert!((got.p - e.p).norm() < 1e-12);
    assert_eq!(t.all_tracks()[0].hits, 2);
    assert_eq!(t.stats().updates, 1, "one fused update, not two");
}

#[test]
fn aekf_with_a_single_sensor_is_the_plain_update() {
    let c = cfg(Method::Aekf);
    let mut t = Tracker::new(c.clone()).expect("valid");
    t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step 0");
    let mut e = t.all_tracks()[0].estimate;
    t.step(DT_NS, &[batch(LIDAR, DT_NS, &[Detection::at(0.5, -0.2)])])
        .expect("step 1");
    e.predict(0.1, c.noise);
    e.update(&Vector2::new(0.5, -0.2), &(Matrix2::identity() * 0.25))
        .expect("lidar");
    assert_eq!(t.all_tracks()[0].estimate, e);
}

#[test]
fn aekf_second_sensor_updates_a_track_born_in_the_same_step() {
    // No tracks yet: radar and LiDAR see the same new vehicle. The LiDAR detection must update
    // the radar-born track rather than start a duplicate.
    let mut t = Tracker::new(cfg(Method::Aekf)).expect("valid");
    t.step(
        0,
        &[
            batch(RADAR, 0, &[Detection::at(10.0, 0.0)]),
            batch(LIDAR, 0, &[Detection::at(10.5, 0.3)]),
        ],
    )
    .expect("step");
    assert_eq!(t.all_tracks().len(), 1);
    assert_eq!(t.all_tracks()[0].born_sensor, RADAR);
    assert_eq!(t.all_tracks()[0].hits, 1, "one step, one hit");
}

#[test]
fn prediction_only_when_nothing_associates() {
    let c = cfg(Method::Lidar);
    let mut t = Tracker::new(c.clone()).expect("valid");
    t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step 0");
    let mut e = t.all_tracks()[0].estimate;
    t.step(DT_NS, &[]).expect("empty step");
    e.predict(0.1, c.noise);
    let got = t.all_tracks()[0];
    assert_eq!(got.estimate, e);
    assert_eq!((got.hits, got.misses), (1, 1));
}

#[test]
fn the_gate_separates_update_from_birth() {
    // LiDAR-only, γ = 24, σ_l = 0.5. After one 0.1 s step the predicted position variance is
    // 0.25 + 100·0.1² (unknown speed prior) + tiny Q ≈ 1.25, so S ≈ 1.5 per axis and
    // d² = dx²/1.5: a detection 5 m away (d² ≈ 16.7) is inside, 7 m away (d² ≈ 32.7) outside.
    for (dx, inside) in [(5.0, true), (7.0, false)] {
        let mut t = Tracker::new(cfg(Method::Lidar)).expect("valid");
        t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
            .expect("step 0");
        t.step(DT_NS, &[batch(LIDAR, DT_NS, &[Detection::at(dx, 0.0)])])
            .expect("step 1");
        let n = t.all_tracks().len();
        assert_eq!(n, if inside { 1 } else { 2 }, "dx = {dx}");
    }
}

#[test]
fn one_detection_updates_at_most_one_track_and_vice_versa() {
    let mut t = Tracker::new(cfg(Method::Lidar)).expect("valid");
    let two = [Detection::at(0.0, 0.0), Detection::at(3.0, 0.0)];
    t.step(0, &[batch(LIDAR, 0, &two)]).expect("step 0");
    assert_eq!(t.all_tracks().len(), 2);
    // One detection halfway: exactly one track gets it (the nearer; ties → lower id).
    t.step(DT_NS, &[batch(LIDAR, DT_NS, &[Detection::at(1.5, 0.0)])])
        .expect("step 1");
    let hits: Vec<_> = t.all_tracks().iter().map(|k| (k.id, k.hits)).collect();
    assert_eq!(hits, [(1, 2), (2, 1)], "tie broken by lower track id");
    // Two detections both nearest to track 1: track 1 takes the closer, the other starts a track
    // or goes to track 2 — never two updates of one track.
    let near = [Detection::at(0.2, 0.0), Detection::at(0.1, 0.0)];
    t.step(2 * DT_NS, &[batch(LIDAR, 2 * DT_NS, &near)])
        .expect("step 2");
    let t1 = t.all_tracks()[0];
    assert_eq!(t1.hits, 3);
}

#[test]
fn lifecycle_birth_confirmation_and_deletion_after_51_misses() {
    let mut c = cfg(Method::Lidar);
    c.limits.confirm_hits = 3;
    let mut t = Tracker::new(c).expect("valid");
    let d = [Detection::at(0.0, 0.0)];
    for k in 0..3 {
        let out = t
            .step(k * DT_NS, &[batch(LIDAR, k * DT_NS, &d)])
            .expect("step");
        let confirmed = !out.is_empty();
        assert_eq!(
            confirmed,
            k == 2,
            "confirmed only at the third hit (k = {k})"
        );
        assert_eq!(t.all_tracks().len(), 1);
        let want = if k == 2 {
            TrackStatus::Confirmed
        } else {
            TrackStatus::Tentative
        };
        assert_eq!(t.all_tracks()[0].status, want);
    }
    // Now 50 steps without detections: still there, misses counting up to 50.
    for m in 1..=50i64 {
        let out = t.step((2 + m) * DT_NS, &[]).expect("step");
        assert_eq!(out.len(), 1, "kept at {m} misses");
        assert_eq!(out[0].misses, m as u32);
    }
    // The 51st consecutive miss deletes it.
    let out = t.step(53 * DT_NS, &[]).expect("step");
    assert!(out.is_empty());
    assert!(t.all_tracks().is_empty());
    assert_eq!(t.stats().deletions, 1);
}

#[test]
fn paper_default_confirms_immediately() {
    let mut t = Tracker::new(cfg(Method::Lidar)).expect("valid");
    let out = t
        .step(0, &[batch(LIDAR, 0, &[Detection::at(1.0, 1.0)])])
        .expect("step");
    assert_eq!(out.len(), 1);
    assert_eq!(
        (out[0].id, out[0].status, out[0].hits),
        (1, TrackStatus::Confirmed, 1)
    );
}

#[test]
fn radar_born_tracks_take_speed_and_heading_only_in_range() {
    // Shipped radar range: [0.5, 30] m/s.
    for (speed, used) in [(0.3, false), (12.0, true), (35.0, false)] {
        let mut t = Tracker::new(cfg(Method::Radar)).expect("valid");
        let d = [Detection::at(5.0, 5.0).with_motion(speed, 1.0)];
        t.step(0, &[batch(RADAR, 0, &d)]).expect("step");
        let x = t.all_tracks()[0].estimate.x;
        assert_eq!((x[PX], x[PY]), (5.0, 5.0));
        if used {
            assert_eq!((x[V], x[YAW]), (12.0, 1.0));
        } else {
            assert_eq!((x[V], x[YAW]), (0.0, 0.0), "speed {speed}");
        }
    }
    // LiDAR detections carry no kinematics into a track even if they report motion.
    let mut t = Tracker::new(cfg(Method::Lidar)).expect("valid");
    let d = [Detection::at(0.0, 0.0).with_motion(10.0, 1.0)];
    t.step(0, &[batch(LIDAR, 0, &d)]).expect("step");
    assert_eq!(t.all_tracks()[0].estimate.x[V], 0.0);
}

#[test]
fn can_start_tracks_false_only_updates() {
    let mut c = cfg(Method::Sekf);
    c.sensors[0].can_start_tracks = false; // radar
    let mut t = Tracker::new(c).expect("valid");
    t.step(0, &[batch(RADAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step");
    assert!(t.all_tracks().is_empty());
    t.step(DT_NS, &[batch(LIDAR, DT_NS, &[Detection::at(0.0, 0.0)])])
        .expect("step");
    t.step(
        2 * DT_NS,
        &[batch(RADAR, 2 * DT_NS, &[Detection::at(0.5, 0.0)])],
    )
    .expect("step");
    assert_eq!(t.all_tracks().len(), 1);
    assert_eq!(t.all_tracks()[0].hits, 2, "the radar may still update");
}

#[test]
fn methods_ignore_the_sensors_they_do_not_use() {
    let mut t = Tracker::new(cfg(Method::Lidar)).expect("valid");
    t.step(0, &[batch(RADAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step");
    assert!(t.all_tracks().is_empty());
    assert_eq!(t.stats().batches_ignored, 1);
}

#[test]
fn refused_steps_change_nothing() {
    let mut t = Tracker::new(cfg(Method::Sekf)).expect("valid");
    t.step(DT_NS, &[batch(LIDAR, DT_NS, &[Detection::at(0.0, 0.0)])])
        .expect("step");
    let before = t.all_tracks().to_vec();
    assert_eq!(
        t.step(0, &[]).unwrap_err(),
        StepError::StampRegressed {
            stamp_ns: 0,
            last_ns: DT_NS
        }
    );
    let e = t
        .step(2 * DT_NS, &[batch(LIDAR, 0, &[]), batch(9, 0, &[])])
        .unwrap_err();
    assert_eq!(
        e,
        StepError::UnknownSensor {
            index: 1,
            sensor_id: 9
        }
    );
    assert_eq!(t.all_tracks(), &before[..]);
    assert_eq!(t.last_stamp_ns(), Some(DT_NS));
    assert_eq!(t.stats().steps, 1);
}

#[test]
fn invalid_detections_are_skipped_and_counted() {
    let mut t = Tracker::new(cfg(Method::Lidar)).expect("valid");
    let d = [
        Detection::at(f64::NAN, 0.0),
        Detection::at(1.0, 1.0),
        Detection::at(0.0, 0.0).with_covariance(1.0, 2.0, 1.0),
    ];
    t.step(0, &[batch(LIDAR, 0, &d)]).expect("step");
    assert_eq!(t.all_tracks().len(), 1);
    assert_eq!(t.stats().detections_invalid, 2);
}

fn run_scene(
    method: Method,
    steps: usize,
    reverse_batches: bool,
) -> Vec<Vec<roadfuse_wire::TrackState>> {
    let mut scene = Scene::new(SceneConfig::paper_like(12, 99));
    let mut t = Tracker::new(cfg(method)).expect("valid");
    let (mut r, mut l) = (Vec::new(), Vec::new());
    let mut out = Vec::new();
    for _ in 0..steps {
        let stamp = scene.observe_and_advance(&mut r, &mut l);
        let mut b = vec![batch(RADAR, stamp, &r), batch(LIDAR, stamp, &l)];
        if reverse_batches {
            b.reverse();
        }
        let tracks = t.step(stamp, &b).expect("step");
        out.push(tracks.iter().map(|k| k.to_wire()).collect());
    }
    out
}

#[test]
fn same_inputs_give_bit_identical_outputs_whatever_the_slice_order() {
    for method in Method::ALL {
        let a = run_scene(method, 120, false);
        let b = run_scene(method, 120, false);
        let c = run_scene(method, 120, true);
        assert_eq!(a, b, "{method}: repeat");
        assert_eq!(a, c, "{method}: batch slice order must not matter");
        assert!(
            a.last().is_some_and(|x| !x.is_empty()),
            "{method}: tracks exist"
        );
    }
}

#[test]
fn fusion_tracks_the_synthetic_targets() {
    // A sanity check of the whole loop: with LiDAR at σ 0.3 m, every target has a confirmed
    // track within 1 m after 10 s.
    for method in [Method::Lidar, Method::Sekf, Method::Aekf] {
        let mut scene = Scene::new(SceneConfig::paper_like(12, 5));
        let mut t = Tracker::new(cfg(method)).expect("valid");
        let (mut r, mut l) = (Vec::new(), Vec::new());
        for _ in 0..100 {
            let stamp = scene.observe_and_advance(&mut r, &mut l);
            t.step(stamp, &[batch(RADAR, stamp, &r), batch(LIDAR, stamp, &l)])
                .expect("step");
        }
        // Truth has advanced one step past the last observation; predict the tracks to it.
        for truth in scene.truth() {
            let best = t
                .confirmed()
                .iter()
                .map(|k| {
                    let x = roadfuse_fusion::motion::ctrv::predict_state(&k.estimate.x, 0.1);
                    ((x[0] - truth.x_m).powi(2) + (x[1] - truth.y_m).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            assert!(best < 1.0, "{method}: nearest track {best} m from a target");
        }
    }
}

/// A converged LiDAR track at the origin and a radar-born track (σ_r = 9 m, so its covariance is
/// 81 m²) 4 m away; then a LiDAR detection 0.3 m from the converged track. By `d²` alone the
/// wide track is "closer" (3.7² / 81 < 0.3² / 0.3); by `d² + ln det S` the converged one is.
fn converged_and_wide(cost: roadfuse_fusion::config::AssociationCost) -> (Tracker, u64, u64) {
    let mut c = cfg(Method::Sekf);
    c.association.cost = cost;
    let mut t = Tracker::new(c).expect("valid");
    let mut stamp = 0;
    for _ in 0..30 {
        t.step(stamp, &[batch(LIDAR, stamp, &[Detection::at(0.0, 0.0)])])
            .expect("step");
        stamp += DT_NS;
    }
    let radar = [Detection::at(0.0, 0.0), Detection::at(4.0, 0.0)];
    t.step(stamp, &[batch(RADAR, stamp, &radar)]).expect("step");
    stamp += DT_NS;
    assert_eq!(
        t.all_tracks().len(),
        2,
        "the far radar detection starts a track"
    );
    let (a, b) = (t.all_tracks()[0].id, t.all_tracks()[1].id);
    t.step(stamp, &[batch(LIDAR, stamp, &[Detection::at(0.3, 0.0)])])
        .expect("step");
    (t, a, b)
}

#[test]
fn likelihood_cost_keeps_the_lidar_detection_on_the_converged_track() {
    use roadfuse_fusion::config::AssociationCost;
    let find = |t: &Tracker, id: u64| *t.all_tracks().iter().find(|x| x.id == id).expect("track");
    let (t, a, b) = converged_and_wide(AssociationCost::Likelihood);
    assert_eq!(
        find(&t, a).misses,
        0,
        "the converged track took the detection"
    );
    assert_eq!(find(&t, b).misses, 1, "the wide track coasted");
    assert!((find(&t, b).estimate.x[PX] - 4.0).abs() < 0.5);
    let (t, a, b) = converged_and_wide(AssociationCost::Mahalanobis);
    assert_eq!(
        find(&t, a).misses,
        1,
        "by d² alone the wide track outbids it"
    );
    assert_eq!(find(&t, b).misses, 0);
    assert!(
        (find(&t, b).estimate.x[PX] - 0.3).abs() < 0.2,
        "and jumps onto the detection"
    );
}

/// Spatial gating changes how the gated pairs are found, never which: a busy synthetic scene
/// tracked with the grid on every batch and with brute force gives bit-identical tracks at every
/// step, for both policies.
#[test]
fn spatial_gating_tracks_bit_identically_to_brute_force() {
    for method in [Method::Sekf, Method::Aekf] {
        let mut brute_cfg = cfg(method);
        brute_cfg.association.spatial_min_pairs = usize::MAX;
        let mut grid_cfg = cfg(method);
        grid_cfg.association.spatial_min_pairs = 0;
        let (mut brute, mut grid) = (
            Tracker::new(brute_cfg).expect("valid"),
            Tracker::new(grid_cfg).expect("valid"),
        );
        let mut scene = Scene::new(SceneConfig::paper_like(96, 5));
        let (mut r, mut l) = (Vec::new(), Vec::new());
        for _ in 0..150 {
            r.clear();
            l.clear();
            let stamp = scene.observe_and_advance(&mut r, &mut l);
            let batches = [batch(RADAR, stamp, &r), batch(LIDAR, stamp, &l)];
            let a = brute.step(stamp, &batches).expect("step").to_vec();
            let b = grid.step(stamp, &batches).expect("step").to_vec();
            assert_eq!(a, b, "{method} at {stamp}");
        }
        assert!(brute.confirmed().len() >= 80, "the scene is busy");
    }
}

/// The motion model is the method table's: a `cv` track coasts with the constant velocity model
/// (explicit `predict_by` with `Cv`, bit for bit), a `full` track with CTRV.
#[test]
fn the_configured_motion_model_predicts_the_tracks() {
    use roadfuse_fusion::Estimator;
    use roadfuse_fusion::motion::{MotionKind, cv::Cv};
    let c = bundled::tracker_config(Method::Lidar, "cv").expect("shipped cv tune");
    assert_eq!(c.motion, MotionKind::Cv);
    let mut t = Tracker::new(c.clone()).expect("valid");
    let mut stamp = 0;
    // A few updates so that the speed and heading are no longer zero.
    for k in 0..5 {
        let d = [Detection::at(1.2 * k as f64, 0.4 * k as f64)];
        t.step(stamp, &[batch(LIDAR, stamp, &d)]).expect("step");
        stamp += DT_NS;
    }
    let mut e = t.all_tracks()[0].estimate;
    assert!(e.x[V] > 1.0, "moving: {}", e.x);
    t.step(stamp, &[]).expect("coast");
    e.predict_by(&Cv::new(c.noise), 0.1);
    assert_eq!(t.all_tracks()[0].estimate, e);
    let mut ctrv = e;
    ctrv.predict(0.1, c.noise);
    let mut cv = e;
    cv.predict_by(&Cv::new(c.noise), 0.1);
    assert_ne!(ctrv, cv, "the models differ");
}

/// A vehicle on a circle (radius 25 m, 10 m/s, so ψ̇ = 0.4 rad/s) seen by a noise-free LiDAR
/// every 0.1 s: CTRV, which models the turn, predicts the next position closer than CV, which
/// does not; both follow the vehicle.
#[test]
fn ctrv_predicts_a_turn_better_than_cv() {
    let (radius_m, speed_mps) = (25.0_f64, 10.0_f64);
    let omega = speed_mps / radius_m;
    let at = |k: usize| {
        let a = omega * 0.1 * k as f64;
        (radius_m * a.sin(), radius_m * (1.0 - a.cos()))
    };
    let mut err = Vec::new();
    for tune in ["full", "cv"] {
        let mut t = Tracker::new(bundled::tracker_config(Method::Lidar, tune).expect("tune"))
            .expect("valid");
        let mut total = 0.0;
        for k in 0..120 {
            let stamp = k as i64 * DT_NS;
            let (x, y) = at(k);
            if k >= 60 {
                // One-step prediction error of the track, before this step's update.
                let mut probe = t.clone();
                probe.step(stamp, &[]).expect("coast");
                let e = probe.all_tracks()[0].estimate.x;
                total += ((e[PX] - x).powi(2) + (e[PY] - y).powi(2)).sqrt();
            }
            t.step(stamp, &[batch(LIDAR, stamp, &[Detection::at(x, y)])])
                .expect("step");
            assert_eq!(t.all_tracks().len(), 1, "{tune}: one track at step {k}");
        }
        err.push(total / 60.0);
    }
    let (ctrv, cv) = (err[0], err[1]);
    assert!(cv < 1.0, "cv follows the turn, lagging: {cv} m");
    assert!(ctrv < 0.1 * cv, "ctrv {ctrv} m vs cv {cv} m");
}

// ---- Timing: quantised (the paper's) against exact (every batch at its own stamp). ----------

fn timed(method: Method, timing: Timing) -> TrackerConfig {
    let mut c = cfg(method);
    c.fusion.timing = timing;
    c
}

#[test]
fn exact_timing_with_every_batch_at_the_step_stamp_is_quantised_bit_for_bit() {
    for method in Method::ALL {
        let mut scene = Scene::new(SceneConfig::paper_like(12, 99));
        let mut q = Tracker::new(timed(method, Timing::Quantised)).expect("valid");
        let mut e = Tracker::new(timed(method, Timing::Exact)).expect("valid");
        let (mut r, mut l) = (Vec::new(), Vec::new());
        for k in 0..150 {
            let stamp = scene.observe_and_advance(&mut r, &mut l);
            // Lidar first in the slice: the order rules must agree whatever the input order.
            let b = [batch(LIDAR, stamp, &l), batch(RADAR, stamp, &r)];
            let out_q = q.step(stamp, &b).expect("step").to_vec();
            let out_e = e.step(stamp, &b).expect("step").to_vec();
            assert_eq!(out_q, out_e, "{method}: step {k}");
            assert_eq!(q.all_tracks(), e.all_tracks(), "{method}: step {k}");
        }
        assert_eq!(q.stats(), e.stats(), "{method}");
        assert!(!q.confirmed().is_empty(), "{method}: tracks exist");
    }
}

/// Mean position error, m, at the step stamps of `steps`, of the nearest confirmed track to each
/// target, over the steps after `warmup`; the truth is the targets' motion law at t_k. The
/// `lagged` sensor's frames are sampled 50–99 ms before t_k, the other's at t_k.
fn lag_error(method: Method, timing: Timing, lagged: u16) -> (f64, usize) {
    let model = |sensor_id: u16, sigma_m: f64, reports_motion: bool| SensorModel {
        sensor_id,
        sigma_m,
        detection_prob: 1.0,
        clutter_per_frame: 0,
        reports_motion,
    };
    let lag = |id: u16| {
        if id == lagged {
            [50_000_000, 99_000_000]
        } else {
            [0, 0]
        }
    };
    let radar = LaggedSensor {
        model: model(RADAR, 0.3, true),
        lag_ns: lag(RADAR),
    };
    let lidar = LaggedSensor {
        model: model(LIDAR, 0.1, false),
        lag_ns: lag(LIDAR),
    };
    let mut scene = LaggedScene::lanes(4, 15.0, 11.0, 21);
    let mut t = Tracker::new(timed(method, timing)).expect("valid");
    let (mut r, mut l) = (Vec::new(), Vec::new());
    let (mut sum_m, mut n) = (0.0, 0usize);
    for k in 1..=300i64 {
        let step_ns = k * DT_NS;
        let sr = scene.observe(&radar, step_ns, &mut r);
        let sl = scene.observe(&lidar, step_ns, &mut l);
        let out = t
            .step(step_ns, &[batch(RADAR, sr, &r), batch(LIDAR, sl, &l)])
            .expect("step");
        if k <= 50 {
            continue;
        }
        for target in scene.targets() {
            let (x, y) = target.position_at(step_ns);
            let best = out
                .iter()
                .map(|k| (k.estimate.x[PX] - x).hypot(k.estimate.x[PY] - y))
                .fold(f64::INFINITY, f64::min);
            sum_m += best;
            n += 1;
        }
    }
    (sum_m / n as f64, t.confirmed().len())
}

#[test]
fn exact_timing_removes_the_error_of_a_lagging_sensor() {
    // 11 m/s and a 50–99 ms lag: fusing a frame as if taken at t_k puts it 0.55–1.09 m behind
    // the vehicle. Exact timing fuses it where and when it was taken.
    for (method, lagged) in [
        (Method::Radar, RADAR),
        (Method::Lidar, LIDAR),
        (Method::Sekf, LIDAR),
        (Method::Aekf, LIDAR),
    ] {
        let (quantised_m, nq) = lag_error(method, Timing::Quantised, lagged);
        let (exact_m, ne) = lag_error(method, Timing::Exact, lagged);
        eprintln!("{method}: mean error quantised {quantised_m:.3} m, exact {exact_m:.3} m");
        assert_eq!((nq, ne), (4, 4), "{method}: one track per vehicle");
        assert!(
            quantised_m > 0.3,
            "{method}: the lag shows ({quantised_m} m)"
        );
        assert!(
            exact_m < 0.4 * quantised_m,
            "{method}: exact {exact_m} m against quantised {quantised_m} m"
        );
    }
}

/// A track born from a LiDAR detection at the origin at stamp 0 (AEKF, exact timing, `policy`).
fn exact_born(policy: FusionPolicy) -> (Tracker, Estimate) {
    let mut c = timed(Method::Aekf, Timing::Exact);
    c.policy = policy;
    let mut t = Tracker::new(c).expect("valid");
    t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step 0");
    let e = t.all_tracks()[0].estimate;
    (t, e)
}

#[test]
fn exact_aekf_averages_batches_of_the_same_instant() {
    let c = timed(Method::Aekf, Timing::Exact);
    let model = Ctrv::new(c.noise);
    let (sr, sl) = (c.sensors[0].sigma_m, c.sensors[1].sigma_m);
    let (mut t, mut e) = exact_born(FusionPolicy::Averaged);
    // Radar at 70 ms, LiDAR 0.5 ms later: within the 1 ms default tolerance, one instant.
    let (s_r, s_l) = (70_000_000, 70_500_000);
    assert!(s_l - s_r <= c.fusion.same_instant_ns as i64);
    let (zr, zl) = ([1.0, 0.2], [0.9, 0.1]);
    t.step(
        DT_NS,
        &[
            batch(LIDAR, s_l, &[Detection::at(zl[0], zl[1])]),
            batch(RADAR, s_r, &[Detection::at(zr[0], zr[1])]),
        ],
    )
    .expect("step 1");
    // Closed form: R̄ = (1/σ_r² + 1/σ_l²)⁻¹ I, z̄ = R̄ (z_r/σ_r² + z_l/σ_l²); one update at the
    // instant's latest stamp.
    let (ir, il) = (1.0 / (sr * sr), 1.0 / (sl * sl));
    let r_bar = 1.0 / (ir + il);
    let z_bar = Vector2::new(
        r_bar * (ir * zr[0] + il * zl[0]),
        r_bar * (ir * zr[1] + il * zl[1]),
    );
    e.predict_to(&model, 0, s_l);
    e.update(&z_bar, &(Matrix2::identity() * r_bar))
        .expect("fused");
    let got = t.all_tracks()[0];
    assert!(
        (got.estimate.x - e.x).norm() < 1e-12,
        "{} vs {}",
        got.estimate.x,
        e.x
    );
    assert!((got.estimate.p - e.p).norm() < 1e-12);
    assert_eq!(got.estimate_ns, s_l);
    assert_eq!(t.stats().updates, 1, "one fused update, not two");
    assert_eq!((got.hits, got.misses), (2, 0));
}

#[test]
fn exact_aekf_updates_sequentially_when_batches_are_apart() {
    let c = timed(Method::Aekf, Timing::Exact);
    let model = Ctrv::new(c.noise);
    let (sr, sl) = (c.sensors[0].sigma_m, c.sensors[1].sigma_m);
    // LiDAR at 60 ms, radar at 80 ms: 20 ms apart, two instants, in stamp order (LiDAR first,
    // although radar is first in the configured sensor order).
    let (s_l, s_r) = (60_000_000, 80_000_000);
    let (zl, zr) = (Vector2::new(0.6, 0.1), Vector2::new(1.0, 0.2));
    let step = |t: &mut Tracker| {
        t.step(
            DT_NS,
            &[
                batch(RADAR, s_r, &[Detection::at(zr[0], zr[1])]),
                batch(LIDAR, s_l, &[Detection::at(zl[0], zl[1])]),
            ],
        )
        .expect("step 1");
    };
    let (mut aekf, mut e) = exact_born(FusionPolicy::Averaged);
    let (mut sekf, _) = exact_born(FusionPolicy::Sequential);
    step(&mut aekf);
    step(&mut sekf);
    // Two explicit SEKF updates, each at its own stamp.
    e.predict_to(&model, 0, s_l);
    e.update(&zl, &(Matrix2::identity() * sl * sl))
        .expect("lidar");
    e.predict_to(&model, s_l, s_r);
    e.update(&zr, &(Matrix2::identity() * sr * sr))
        .expect("radar");
    let got = aekf.all_tracks()[0];
    assert_eq!(got.estimate, e, "bit-identical to two sequential updates");
    assert_eq!(got.estimate_ns, s_r);
    assert_eq!(aekf.stats().updates, 2);
    assert_eq!(aekf.all_tracks(), sekf.all_tracks(), "the SEKF's result");
    assert_eq!(aekf.confirmed(), sekf.confirmed());
}

#[test]
fn exact_reports_are_predictions_that_leave_the_state_at_its_last_update() {
    let c = timed(Method::Sekf, Timing::Exact);
    let model = Ctrv::new(c.noise);
    let sl = c.sensors[1].sigma_m;
    let r_l = Matrix2::identity() * sl * sl;
    let mut t = Tracker::new(c).expect("valid");
    t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("step 0");
    let mut e = t.all_tracks()[0].estimate;

    // Step at 100 ms with a LiDAR frame taken at 40 ms, and a new vehicle far away.
    let z1 = Vector2::new(0.4, 0.05);
    let dets = [Detection::at(z1[0], z1[1]), Detection::at(50.0, 50.0)];
    let out = t
        .step(DT_NS, &[batch(LIDAR, 40_000_000, &dets)])
        .expect("step 1")
        .to_vec();
    e.predict_to(&model, 0, 40_000_000);
    e.update(&z1, &r_l).expect("lidar");
    let state = t.all_tracks()[0];
    assert_eq!(state.estimate, e, "updated at the frame's stamp");
    assert_eq!(
        state.estimate_ns, 40_000_000,
        "the state stays at its last update"
    );
    let born = t.all_tracks()[1];
    assert_eq!(
        (born.born_ns, born.estimate_ns),
        (40_000_000, 40_000_000),
        "a birth at its own stamp"
    );
    // The report: a copy predicted to t_k.
    let mut want = state;
    want.estimate.predict_to(&model, 40_000_000, DT_NS);
    want.estimate_ns = DT_NS;
    assert_eq!(out[0], want);
    assert_ne!(out[0].estimate, state.estimate);
    assert_eq!(t.confirmed(), &out[..]);

    // Next frame at 150 ms: predicted once from 40 ms (not from the 100 ms report).
    let z2 = Vector2::new(1.5, 0.2);
    t.step(
        2 * DT_NS,
        &[batch(LIDAR, 150_000_000, &[Detection::at(z2[0], z2[1])])],
    )
    .expect("step 2");
    e.predict_to(&model, 40_000_000, 150_000_000);
    e.update(&z2, &r_l).expect("lidar");
    assert_eq!(
        t.all_tracks()[0].estimate,
        e,
        "the report did not move the state"
    );
    let mut via_report = want.estimate;
    via_report.predict_to(&model, DT_NS, 150_000_000);
    via_report.update(&z2, &r_l).expect("lidar");
    assert_ne!(via_report, e, "the test tells the two apart");

    // A frame stamped after the step stamp is fused at the step stamp.
    t.step(
        3 * DT_NS,
        &[batch(LIDAR, 350_000_000, &[Detection::at(2.6, 0.3)])],
    )
    .expect("step 3");
    assert_eq!(t.all_tracks()[0].estimate_ns, 3 * DT_NS);
}

/// Speeds and P(v, v) of the radar-born track over `steps` empty steps after its birth.
fn coasting(
    timing: Timing,
    speed_tau_s: f64,
    steps: usize,
    after_misses: u32,
) -> Vec<(f64, f64, f64)> {
    let mut c = cfg(Method::Radar);
    c.fusion.timing = timing;
    c.coast.speed_time_constant_s = speed_tau_s;
    c.coast.yaw_rate_time_constant_s = speed_tau_s;
    c.coast.after_misses = after_misses;
    let mut t = Tracker::new(c).expect("valid");
    let det = [Detection::at(10.0, 5.0).with_motion(10.0, 0.3)];
    t.step(0, &[batch(RADAR, 0, &det)]).expect("birth");
    (1..=steps)
        .map(|k| {
            let out = t.step(k as i64 * DT_NS, &[]).expect("empty step");
            let e = &out[0].estimate;
            (e.x[V], e.p[(V, V)], e.p[(PX, V)])
        })
        .collect()
}

#[test]
fn a_coasting_track_slows_down_with_the_configured_time_constant() {
    // Off (the paper's, the default): CTRV keeps the speed of a track no sensor sees.
    let off = coasting(Timing::Quantised, 0.0, 10, 1);
    assert!(off.iter().all(|(v, _, _)| *v == 10.0), "{off:?}");
    // τ = 1 s, quantised: the first prediction after the birth step is not coasting (the track
    // was updated in the step before); from step 2 on each 0.1 s prediction scales the speed
    // by e^(−0.1), P(v, v) by e^(−0.2) and P(x, v) by e^(−0.1) against the uncoasted run.
    let on = coasting(Timing::Quantised, 1.0, 10, 1);
    assert_eq!(on[0], off[0], "step 1 predicts a track updated in step 0");
    for (k, (v, _, _)) in on.iter().enumerate() {
        let expected = 10.0 * (-(k as f64) * 0.1).exp();
        assert!(
            (v - expected).abs() < 1e-9,
            "step {}: {v} vs {expected}",
            k + 1
        );
    }
    let a = (-0.1f64).exp();
    let (p_on, p_off) = (on[1], off[1]);
    assert!(
        (p_on.1 - a * a * p_off.1).abs() < 1e-9 * p_off.1,
        "{p_on:?} {p_off:?}"
    );
    assert!((p_on.2 - a * p_off.2).abs() < 1e-9 * p_off.2.abs().max(1e-12));
    // Exact timing: an empty step predicts nothing; the report is one prediction from the
    // birth, coasted over the whole gap (the track was not updated since).
    let exact = coasting(Timing::Exact, 1.0, 5, 1);
    for (k, (v, _, _)) in exact.iter().enumerate() {
        let expected = 10.0 * (-((k + 1) as f64) * 0.1).exp();
        assert!(
            (v - expected).abs() < 1e-9,
            "exact step {}: {v} vs {expected}",
            k + 1
        );
    }
    // after_misses = 3: the prediction of step k sees k − 1 misses; coasting from step 4 on.
    let late = coasting(Timing::Quantised, 1.0, 8, 3);
    for (k, (v, _, _)) in late.iter().enumerate() {
        let step = k as f64 + 1.0;
        let expected = 10.0 * (-(step - 3.0).max(0.0) * 0.1).exp();
        assert!(
            (v - expected).abs() < 1e-9,
            "step {step}: {v} vs {expected}"
        );
    }
}

#[test]
fn coast_time_constants_are_checked_in_the_file() {
    use roadfuse_fusion::config::TrackerFile;
    let f = TrackerFile::from_toml(
        "[coast]\nspeed_time_constant_s = 2.0\nyaw_rate_time_constant_s = 0.5\n",
        "t.toml",
    )
    .expect("valid");
    assert_eq!(
        (
            f.coast.speed_time_constant_s,
            f.coast.yaw_rate_time_constant_s
        ),
        (2.0, 0.5)
    );
    let e = TrackerFile::from_toml(
        "[coast]\nspeed_time_constant_s = -1.0\nyaw_rate_time_constant_s = 1e9\n",
        "t.toml",
    )
    .expect_err("invalid");
    let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
    assert_eq!(
        keys,
        [
            "coast.speed_time_constant_s",
            "coast.yaw_rate_time_constant_s"
        ]
    );
    assert!(e.to_string().contains("0 (off)"), "{e}");
}

/// A LiDAR-born track at the origin, then one radar detection at `z` (SEKF, the radar with
/// Huber threshold `huber_k`): the track's estimate after it, and the estimate before.
fn radar_outlier(huber_k: Option<f64>, z: [f64; 2]) -> (Estimate, Estimate) {
    let mut c = cfg(Method::Sekf);
    c.sensors[0].huber_k = huber_k;
    let mut t = Tracker::new(c).expect("valid");
    t.step(0, &[batch(LIDAR, 0, &[Detection::at(0.0, 0.0)])])
        .expect("birth");
    let before = t.all_tracks()[0].estimate;
    t.step(DT_NS, &[batch(RADAR, DT_NS, &[Detection::at(z[0], z[1])])])
        .expect("step");
    assert_eq!(t.all_tracks().len(), 1, "the detection was associated");
    (t.all_tracks()[0].estimate, before)
}

#[test]
fn a_huber_sensor_applies_an_outlier_with_its_covariance_inflated_by_d_over_k() {
    let c = cfg(Method::Sekf);
    let sr = c.sensors[0].sigma_m;
    let z = Vector2::new(20.0, 0.0);
    let (got, before) = radar_outlier(Some(1.0), [20.0, 0.0]);
    // By hand: predict, the Mahalanobis distance d with R = σ² I, then the update with R·d/k.
    let mut e = before;
    e.predict(0.1, c.noise);
    let r = Matrix2::identity() * sr * sr;
    let d = e.innovation(&z, &r).expect("innovation").d2().sqrt();
    assert!(d > 2.0, "an outlier: d = {d}");
    e.update(&z, &(r * (d / 1.0))).expect("update");
    assert_eq!(got, e, "bit-identical to the hand-weighted update");
    // The Gaussian update pulls the track further toward the outlier.
    let (plain, _) = radar_outlier(None, [20.0, 0.0]);
    assert!(
        plain.x[PX] > got.x[PX] && got.x[PX] > 0.0,
        "{} {}",
        plain.x[PX],
        got.x[PX]
    );
    // Inside the threshold nothing changes.
    let (inside, _) = radar_outlier(Some(5.0), [20.0, 0.0]);
    assert_eq!(inside, plain, "d ≤ k: the plain update");
}

#[test]
fn a_huber_threshold_is_checked_in_sensors_toml() {
    use roadfuse_fusion::config::SensorsFile;
    let base =
        "[[sensor]]\nname = \"radar\"\nid = 1\ngroup = \"radar\"\norder = 0\nsigma_m = 2.0\n";
    let f = SensorsFile::from_toml(&format!("{base}huber_k = 1.5\n"), "s.toml").expect("valid");
    assert_eq!(f.sensor[0].huber_k, Some(1.5));
    let e =
        SensorsFile::from_toml(&format!("{base}huber_k = 0.1\n"), "s.toml").expect_err("too small");
    assert_eq!(e.0[0].key, "sensor[0].huber_k");
    assert!(e.to_string().contains("0.1"), "{e}");
}
