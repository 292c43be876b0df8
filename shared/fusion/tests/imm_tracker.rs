//! The IMM estimator inside the tracker (`estimator = "imm"`, issue 15): a vehicle that stops
//! at a light and is hidden for a while stays on its track, and the tracker's other guarantees
//! (determinism, exact rollback through snapshots) hold with it.

use roadfuse_fusion::config::{EstimatorKind, Method, bundled};
use roadfuse_fusion::motion::{PX, PY, V};
use roadfuse_fusion::{SensorBatch, Tracker, TrackerConfig};
use roadfuse_wire::Detection;

const LIDAR: u16 = 2;
const STEP_NS: i64 = 100_000_000;

fn cfg(estimator: EstimatorKind) -> TrackerConfig {
    let mut c = bundled::tracker_config(Method::Lidar, "sim").expect("shipped config is valid");
    c.estimator = estimator;
    c
}

/// The vehicle's east position at `t` s: 12 m/s for 10 s, braking at 3 m/s² to a stop at 50 m
/// past that (4 s), standing until 40 s, then pulling away at 2 m/s².
fn truth_m(t: f64) -> f64 {
    if t < 10.0 {
        12.0 * t
    } else if t < 14.0 {
        let s = t - 10.0;
        120.0 + 12.0 * s - 1.5 * s * s
    } else if t < 40.0 {
        144.0
    } else {
        144.0 + (t - 40.0).powi(2)
    }
}

/// Deterministic noise in [−a, a] (a fixed quasi-random sequence; no generator needed).
fn jitter(k: u64, a: f64) -> f64 {
    let u = ((k.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 11) as f64) / (1u64 << 53) as f64;
    a * (2.0 * u - 1.0)
}

/// Runs the scene: a LiDAR detection every step while moving, once a second while standing,
/// none from 20 s to 24 s (hidden behind a truck; the paper deletes a track after 5 s unseen). Returns, per step, the time, the id and
/// position of the track nearest the truth, and its speed.
fn run(estimator: EstimatorKind) -> Vec<(f64, u64, f64, f64, f64)> {
    let mut tracker = Tracker::new(cfg(estimator)).expect("valid");
    let mut out = Vec::new();
    for k in 0..500u64 {
        let t = k as f64 * 0.1;
        let standing = (14.0..40.0).contains(&t);
        let hidden = (20.0..24.0).contains(&t);
        let seen = !hidden && (!standing || k % 10 == 0);
        let det = [Detection::at(
            truth_m(t) + jitter(2 * k, 0.4),
            jitter(2 * k + 1, 0.4),
        )];
        let stamp = k as i64 * STEP_NS;
        let batches = [SensorBatch {
            sensor_id: LIDAR,
            stamp_ns: stamp,
            detections: if seen { &det } else { &[] },
        }];
        let tracks = tracker.step(stamp, &batches).expect("step");
        if let Some(n) = tracks.iter().min_by(|a, b| {
            let d = |x: &roadfuse_fusion::Track| (x.estimate.x[PX] - truth_m(t)).abs();
            d(a).total_cmp(&d(b))
        }) {
            out.push((t, n.id, n.estimate.x[PX], n.estimate.x[PY], n.estimate.x[V]));
        }
    }
    out
}

#[test]
fn a_vehicle_stopping_at_the_light_stays_on_its_track() {
    let imm = run(EstimatorKind::Imm);
    assert_eq!(imm.len(), 500, "a track at every step");
    let first = imm[0].1;
    for &(t, id, x, y, v) in &imm {
        assert_eq!(id, first, "t = {t:.1}: the vehicle changed track");
        let err = (x - truth_m(t)).hypot(y);
        assert!(err < 2.5, "t = {t:.1}: {err:.2} m off");
        if (16.0..40.0).contains(&t) {
            // Standing, seen once a second or hidden: the track stands too.
            assert!(v < 0.5, "t = {t:.1}: speed {v:.2} m/s while standing");
            assert!(err < 0.6, "t = {t:.1}: {err:.2} m off while standing");
        }
    }
    // The single CTRV EKF on the same scene: while the vehicle stands hidden its track drifts
    // on with the speed it had left (1.6 m by the end of the gap here, against 0.17 m).
    let ekf = run(EstimatorKind::Ekf);
    let worst = |r: &[(f64, u64, f64, f64, f64)]| {
        r.iter()
            .filter(|s| (20.0..24.5).contains(&s.0))
            .map(|s| (s.2 - truth_m(s.0)).hypot(s.3))
            .fold(0.0, f64::max)
    };
    assert!(
        worst(&imm) < 0.5 * worst(&ekf),
        "hidden: IMM {:.2} m, EKF {:.2} m",
        worst(&imm),
        worst(&ekf)
    );
}

#[test]
fn imm_steps_are_deterministic_and_roll_back_exactly() {
    let mut a = Tracker::new(cfg(EstimatorKind::Imm)).expect("valid");
    let mut snap = None;
    let mut after = Vec::new();
    let dets: Vec<[Detection; 2]> = (0..40u64)
        .map(|k| {
            let t = k as f64 * 0.1;
            [
                Detection::at(truth_m(t) + jitter(k, 0.3), 3.5),
                Detection::at(60.0 + jitter(k + 99, 0.3), -3.5),
            ]
        })
        .collect();
    for (k, d) in dets.iter().enumerate() {
        if k == 20 {
            snap = Some(a.new_snapshot());
        }
        let stamp = k as i64 * STEP_NS;
        let b = [SensorBatch {
            sensor_id: LIDAR,
            stamp_ns: stamp,
            detections: d,
        }];
        let out = a.step(stamp, &b).expect("step").to_vec();
        if k >= 20 {
            after.push(out);
        }
    }
    assert!(
        a.all_tracks().iter().all(|t| t.modes.is_some()),
        "IMM tracks carry their modes"
    );
    let mut b = Tracker::new(cfg(EstimatorKind::Imm)).expect("valid");
    b.restore(snap.as_ref().expect("saved"));
    for (k, d) in dets.iter().enumerate().skip(20) {
        let stamp = k as i64 * STEP_NS;
        let batch = [SensorBatch {
            sensor_id: LIDAR,
            stamp_ns: stamp,
            detections: d,
        }];
        let out = b.step(stamp, &batch).expect("step").to_vec();
        assert_eq!(out, after[k - 20], "step {k} after the restore");
    }
}
