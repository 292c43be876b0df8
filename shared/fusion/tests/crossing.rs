//! Two vehicles whose paths cross keep their track ids (issue 15): at an intersection (at right
//! angles, both at the crossing point at the same instant) and in a shallow X (two lane changes
//! crossing at 4°), with the track-quality settings (optimal assignment, IMM, SPRT score rule
//! off: the LiDAR-only hits rule so that only association is under test) and with the paper's.

use roadfuse_fusion::config::{AssignmentMethod, EstimatorKind, Method, bundled};
use roadfuse_fusion::motion::{PX, PY};
use roadfuse_fusion::{SensorBatch, Tracker, TrackerConfig};
use roadfuse_wire::Detection;

const LIDAR: u16 = 2;
const STEP_NS: i64 = 100_000_000;
const STEPS: u64 = 100;

/// Deterministic noise in [−a, a].
fn jitter(k: u64, a: f64) -> f64 {
    let u = ((k.wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 11) as f64) / (1u64 << 53) as f64;
    a * (2.0 * u - 1.0)
}

/// A vehicle at constant velocity: position at `t` s.
#[derive(Clone, Copy)]
struct Path {
    start: (f64, f64),
    vel_mps: (f64, f64),
}

impl Path {
    fn at(&self, t: f64) -> (f64, f64) {
        (
            self.start.0 + self.vel_mps.0 * t,
            self.start.1 + self.vel_mps.1 * t,
        )
    }
}

fn cfg(assignment: AssignmentMethod, estimator: EstimatorKind) -> TrackerConfig {
    let mut c = bundled::tracker_config(Method::Lidar, "sim").expect("shipped config is valid");
    c.association.assignment = assignment;
    c.estimator = estimator;
    c
}

/// Runs the two vehicles, seen by the LiDAR every step with ±0.3 m noise (the detection order
/// alternates so that it carries no identity). Returns per step, per vehicle, its distance to
/// every track, as (track id, distance).
fn run(cfg: TrackerConfig, paths: [Path; 2]) -> Vec<[Vec<(u64, f64)>; 2]> {
    let mut tracker = Tracker::new(cfg).expect("valid");
    let mut out = Vec::new();
    for k in 0..STEPS {
        let t = k as f64 * 0.1;
        let det = |i: usize| {
            let (x, y) = paths[i].at(t);
            let n = 4 * k + 2 * i as u64;
            Detection::at(x + jitter(n, 0.3), y + jitter(n + 1, 0.3))
        };
        let dets = if k % 2 == 0 {
            [det(0), det(1)]
        } else {
            [det(1), det(0)]
        };
        let stamp = k as i64 * STEP_NS;
        let batches = [SensorBatch {
            sensor_id: LIDAR,
            stamp_ns: stamp,
            detections: &dets,
        }];
        let tracks = tracker.step(stamp, &batches).expect("step");
        let to = |i: usize| {
            let (x, y) = paths[i].at(t);
            tracks
                .iter()
                .map(|tr| (tr.id, (tr.estimate.x[PX] - x).hypot(tr.estimate.x[PY] - y)))
                .collect::<Vec<_>>()
        };
        out.push([to(0), to(1)]);
    }
    out
}

/// Each vehicle keeps the track nearest it at the second step (the two differ) to the last
/// step, never more than `max_err_m` from it, and no other track appears.
fn assert_ids_kept(name: &str, r: &[[Vec<(u64, f64)>; 2]], max_err_m: f64) {
    let nearest = |v: &[(u64, f64)]| {
        v.iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|p| p.0)
            .expect("a track")
    };
    let ids = [nearest(&r[1][0]), nearest(&r[1][1])];
    assert_ne!(ids[0], ids[1], "{name}: one track for both vehicles");
    for (k, s) in r.iter().enumerate().skip(1) {
        assert_eq!(s[0].len(), 2, "{name}: step {k}: {} tracks", s[0].len());
        for i in 0..2 {
            let d = s[i]
                .iter()
                .find(|p| p.0 == ids[i])
                .map(|p| p.1)
                .unwrap_or_else(|| panic!("{name}: step {k}: track {} is gone", ids[i]));
            assert!(
                d < max_err_m,
                "{name}: step {k}: vehicle {i} is {d:.2} m from its track {} ({:?})",
                ids[i],
                s[i]
            );
        }
    }
}

#[test]
fn two_vehicles_crossing_keep_their_ids() {
    // At an intersection: one eastbound, one northbound, both at the origin at t = 5 s.
    let intersection = [
        Path {
            start: (-60.0, 0.0),
            vel_mps: (12.0, 0.0),
        },
        Path {
            start: (0.0, -50.0),
            vel_mps: (0.0, 10.0),
        },
    ];
    // A shallow X: two lane changes crossing at t = 5 s, 4° apart, 3.5 m apart at the start.
    let x = [
        Path {
            start: (0.0, -1.75),
            vel_mps: (12.0, 0.35),
        },
        Path {
            start: (0.0, 1.75),
            vel_mps: (12.0, -0.35),
        },
    ];
    for (scene, paths) in [("intersection", intersection), ("shallow X", x)] {
        for (a, e) in [
            (AssignmentMethod::Optimal, EstimatorKind::Imm),
            (AssignmentMethod::Optimal, EstimatorKind::Ekf),
            (AssignmentMethod::Greedy, EstimatorKind::Ekf),
        ] {
            let name = format!("{scene}, {} assignment, {}", a.name(), e.name());
            assert_ids_kept(&name, &run(cfg(a, e), paths), 1.5);
        }
    }
}

#[test]
fn the_check_sees_a_swap() {
    // The same check on a record in which the tracks swap vehicles at step 50 fails.
    let mut r: Vec<[Vec<(u64, f64)>; 2]> =
        vec![[vec![(1, 0.1), (2, 9.0)], vec![(1, 9.0), (2, 0.1)]]; 100];
    for s in &mut r[50..] {
        s.swap(0, 1);
    }
    let swapped = std::panic::catch_unwind(|| assert_ids_kept("swap", &r, 1.5));
    assert!(swapped.is_err(), "a swap must fail the check");
    r.truncate(50);
    assert_ids_kept("no swap", &r, 1.5);
}
