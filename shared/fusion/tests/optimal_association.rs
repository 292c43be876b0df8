//! Optimal (global nearest neighbour) association through the public API: the configuration
//! reaches the tracker and resolves a conflict that the paper's greedy order loses, and the
//! associator's optimal mode allocates nothing once its buffers have seen the scene's peak
//! (brute-force and spatial gating, dense scenes with clutter and large components).
//!
//! A global counting allocator counts on the thread that armed it only.

#![allow(clippy::type_complexity)]

use roadfuse_fusion::associator::Associator;
use roadfuse_fusion::config::{AssignmentMethod, AssociationCost, Method, bundled};
use roadfuse_fusion::hypothesiser::{Candidate, gate_d2_det};
use roadfuse_fusion::synthetic::SplitMix64;
use roadfuse_fusion::{Estimator, SensorBatch, Tracker};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in as count};
use roadfuse_wire::Detection;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const RADAR: u16 = 1;
const LIDAR: u16 = 2;
const DT_NS: i64 = 100_000_000;

fn batch(sensor_id: u16, stamp_ns: i64, detections: &[Detection]) -> SensorBatch<'_> {
    SensorBatch {
        sensor_id,
        stamp_ns,
        detections,
    }
}

/// A converged LiDAR track A at the origin and a radar-born track B (σ_r = 9 m, P ≈ 81 m²) at
/// x = 4 m; then one LiDAR batch with d0 at x = 0.3 m and d1 at x = 8 m, by the paper's `d²`
/// cost. Returns the tracker after that batch, the ids of A and B, and the d² of the pairs
/// (B-d0, B-d1, A-d0, A-d1) against the predicted estimates.
fn conflict(assignment: AssignmentMethod) -> (Tracker, u64, u64, [f64; 4]) {
    let mut c = bundled::tracker_config(Method::Sekf, "full").expect("shipped config");
    c.association.cost = AssociationCost::Mahalanobis;
    c.association.assignment = assignment;
    let (noise, gate, sigma_l) = (c.noise, c.gate, c.sensors[1].sigma_m);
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
    assert_eq!(t.all_tracks().len(), 2, "the far radar detection starts B");
    let (a, b) = (t.all_tracks()[0], t.all_tracks()[1]);
    let lidar = [Detection::at(0.3, 0.0), Detection::at(8.0, 0.0)];
    // The d² the association will see: both estimates predicted by one step.
    let d2 = |track: &roadfuse_fusion::Track, det: &Detection| {
        let mut e = track.estimate;
        e.predict(DT_NS as f64 * 1e-9, noise);
        let (d2, _) = gate_d2_det(&e, &Candidate::new(*det, sigma_l)).expect("regular S");
        d2
    };
    let d2s = [
        d2(&b, &lidar[0]),
        d2(&b, &lidar[1]),
        d2(&a, &lidar[0]),
        d2(&a, &lidar[1]),
    ];
    assert!(d2s[..3].iter().all(|&d| d <= gate), "{d2s:?}, gate {gate}");
    assert!(d2s[3] > gate, "A does not gate d1: {d2s:?}");
    t.step(stamp, &[batch(LIDAR, stamp, &lidar)]).expect("step");
    (t, a.id, b.id, d2s)
}

/// The conflict by hand: B's covariance is about 81 m², so B-d0 has d² ≈ 3.7² / 81 ≈ 0.17 and
/// B-d1 ≈ 4² / 81 ≈ 0.20, both below A-d0 (0.3² over A's converged S, well under 1 m²); A cannot
/// reach d1 at 8 m. Greedy takes B-d0 first; A's only detection is gone, so A misses and d1
/// starts a third track. The optimum assigns both tracks: A-d0 and B-d1.
#[test]
fn optimal_assignment_keeps_both_tracks_where_greedy_loses_one() {
    let find = |t: &Tracker, id: u64| *t.all_tracks().iter().find(|x| x.id == id).expect("track");
    let (greedy, a, b, d2s) = conflict(AssignmentMethod::Greedy);
    assert!(
        d2s[0] < d2s[1] && d2s[1] < d2s[2],
        "the premise: B-d0 < B-d1 < A-d0, {d2s:?}"
    );
    assert!((0.15..0.2).contains(&d2s[0]) && (0.18..0.22).contains(&d2s[1]));
    assert_eq!(find(&greedy, a).misses, 1, "greedy: A lost d0 to B");
    assert_eq!(find(&greedy, b).misses, 0);
    assert!((find(&greedy, b).estimate.position()[0] - 0.3).abs() < 0.2);
    assert_eq!(greedy.all_tracks().len(), 3, "greedy: d1 starts a track");
    let (optimal, a, b, _) = conflict(AssignmentMethod::Optimal);
    assert_eq!(optimal.all_tracks().len(), 2, "optimal: no new track");
    assert_eq!(find(&optimal, a).misses, 0, "optimal: A keeps d0");
    assert!(find(&optimal, a).estimate.position()[0].abs() < 0.35);
    assert_eq!(find(&optimal, b).misses, 0, "optimal: B takes d1");
    assert!(find(&optimal, b).estimate.position()[0] > 4.0);
}

/// A dense scene: `n_t` tracks in three lanes over 150 m (converged ones, every fourth wide
/// like a radar-born track), and `n_d` detections: one near most tracks (σ 1.5 m, so gates are
/// contested) and the rest clutter over the road. Returns per track `(x, y, var)` (isotropic
/// position covariance) and per detection `(x, y)`.
fn dense(seed: u64, n_t: usize, n_d: usize) -> Scene {
    let mut rng = SplitMix64::new(seed);
    let tracks: Vec<_> = (0..n_t)
        .map(|k| {
            let lane = (k % 3) as f64 * 3.5;
            let x = 150.0 * (k as f64 / n_t as f64) + 2.0 * rng.uniform();
            let var = if k % 4 == 0 { 20.0 } else { 0.5 };
            (x, lane, var)
        })
        .collect();
    let dets = (0..n_d)
        .map(|j| {
            if j < n_t * 9 / 10 {
                let (x, y, _) = tracks[j];
                (x + 1.5 * rng.normal(), y + 1.5 * rng.normal())
            } else {
                (150.0 * rng.uniform(), 7.0 * rng.uniform())
            }
        })
        .collect();
    (tracks, dets)
}

const R_M2: f64 = 2.25;

fn cost(t: &(f64, f64, f64), z: &(f64, f64)) -> Option<(f64, f64)> {
    let s = t.2 + R_M2;
    let (nx, ny) = (z.0 - t.0, z.1 - t.1);
    let d2 = (nx * nx + ny * ny) / s;
    Some((d2, d2 + 2.0 * s.ln()))
}

type Scene = (Vec<(f64, f64, f64)>, Vec<(f64, f64)>);

/// One association pass over a dense scene: (pairs, total cost).
fn pass(
    assoc: &mut Associator,
    spatial: bool,
    method: AssignmentMethod,
    gate: f64,
    (t, d): &Scene,
) -> (usize, f64) {
    let id = |i: usize| 10 + i as u64;
    let c = |i: usize, j: usize| cost(&t[i], &d[j]);
    let out = if spatial {
        assoc.assign_spatial(
            method,
            t.len(),
            id,
            |i| t[i],
            d.len(),
            |j| d[j],
            R_M2,
            gate,
            c,
        )
    } else {
        assoc.assign(method, t.len(), id, d.len(), gate, c)
    };
    (out.len(), out.iter().map(|a| a.cost).sum::<f64>())
}

/// Optimal assignment wins on dense scenes with clutter, spatial gating gives the same result,
/// and once the buffers have seen the scenes' peak, 400 more passes (greedy and optimal,
/// brute-force and spatial gating) allocate nothing.
#[test]
fn optimal_association_allocates_nothing_in_steady_state() {
    let (n_t, n_d, gate) = (50, 60, 16.0);
    let scenes: Vec<_> = (0..20).map(|s| dense(s, n_t, n_d)).collect();
    let mut assoc = Associator::with_capacity(n_t, n_d);
    let pass = |assoc: &mut Associator, spatial: bool, method, s: &Scene| {
        pass(assoc, spatial, method, gate, s)
    };
    // The scenes are real conflicts: the optimum assigns more pairs (or pays less) than the
    // greedy order on every one, which takes a solve of a component with several tracks and
    // several detections (a component with one of either is assigned as greedy would).
    let mut better = 0;
    for s in &scenes {
        let (kg, cg) = pass(&mut assoc, false, AssignmentMethod::Greedy, s);
        let (ko, co) = pass(&mut assoc, false, AssignmentMethod::Optimal, s);
        assert!(
            ko > kg || (ko == kg && co <= cg + 1e-9),
            "{kg} {cg} {ko} {co}"
        );
        better += usize::from(ko > kg || co < cg - 1e-9);
        // Spatial gating: the same pairs, the same optimum.
        assert_eq!(
            pass(&mut assoc, true, AssignmentMethod::Optimal, s),
            (ko, co)
        );
    }
    assert!(
        better >= 10,
        "only {better} of 20 scenes where optimal wins"
    );
    // Every buffer has seen the peak of these scenes: nothing more is allocated.
    let (allocs, work) = count(|| {
        let mut work = 0;
        for _ in 0..5 {
            for s in &scenes {
                for spatial in [false, true] {
                    for method in [AssignmentMethod::Optimal, AssignmentMethod::Greedy] {
                        work += pass(&mut assoc, spatial, method, s).0;
                    }
                }
            }
        }
        work
    });
    assert!(work > 5 * 20 * 4 * 30, "the passes assigned pairs: {work}");
    assert_eq!(allocs, 0, "{allocs} allocations in 400 passes");
}

/// `gnn` prices a miss from each used sensor's declared evidence and the likelihood cost: a
/// configuration without them is refused, naming what is missing.
#[test]
fn gnn_needs_the_likelihood_cost_and_each_used_sensors_evidence() {
    let mut c = bundled::tracker_config(Method::Sekf, "full").expect("shipped config");
    c.association.assignment = AssignmentMethod::Gnn;
    assert!(
        Tracker::new(c.clone()).is_ok(),
        "the shipped sensors declare P_D and β_FA"
    );
    let mut m = c.clone();
    m.association.cost = AssociationCost::Mahalanobis;
    let e = Tracker::new(m).expect_err("d² alone");
    assert!(e.0.iter().any(|e| e.key == "association.assignment"), "{e}");
    let mut bare = c;
    bare.sensors[0].p_detect = None;
    let e = Tracker::new(bare).expect_err("no P_D");
    let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
    assert_eq!(keys, ["sensors[0].p_detect"], "{e}");
}
