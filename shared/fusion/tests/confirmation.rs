//! Track confirmation and deletion from evidence (issue 15, point 2), with hand-built scenes:
//! the paper's `hits` rule reproduces its outputs from before the rules were selectable; a
//! clutter burst confirms nothing under `m_of_n` and `score`; a vehicle seen every frame
//! confirms at the step computed by hand from the SPRT thresholds, with the score computed by
//! hand along an explicit EKF; a vehicle no longer detected is deleted after the hand-computed
//! number of frames inside a sensor's coverage and kept (until its coasting time) outside it;
//! a queued vehicle hidden behind another keeps its track when the radar declares its
//! occlusion; the rules are deterministic, roll back exactly and allocate nothing per step.

use nalgebra::{Matrix2, Vector2};
use roadfuse_fusion::config::{
    ConfirmationRule, Method, MethodsFile, SensorsFile, Timing, TrackerFile, bundled, resolve,
};
use roadfuse_fusion::initiator::initial_estimate;
use roadfuse_fusion::synthetic::{Scene, SceneConfig, SplitMix64};
use roadfuse_fusion::{Estimate, Estimator, Motion, SensorBatch, Track, Tracker, TrackerConfig};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in as count};
use roadfuse_wire::Detection;

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// 64-bit FNV-1a over bytes (stable across Rust versions).
fn fnv1a(h: &mut u64, bytes: &[u8]) {
    for &b in bytes {
        *h ^= u64::from(b);
        *h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
}

/// Runs the synthetic scene through a tracker of `cfg` and hashes every published track (its
/// wire form, bit for bit), the live-track count and the counters of every step.
fn scene_hash(cfg: TrackerConfig, steps: usize) -> u64 {
    let exact = cfg.fusion.timing == Timing::Exact;
    let mut scene = Scene::new(SceneConfig::paper_like(12, 5));
    let mut tracker = Tracker::new(cfg).expect("valid");
    let (mut r, mut l): (Vec<Detection>, Vec<Detection>) = (Vec::new(), Vec::new());
    let mut h = 0xcbf2_9ce4_8422_2325_u64;
    for k in 0..steps as i64 {
        r.clear();
        l.clear();
        let stamp = scene.observe_and_advance(&mut r, &mut l);
        let (lag_r, lag_l) = if exact {
            (
                30_000_000 + (k * 7 % 50) * 1_000_000,
                (k * 13 % 40) * 1_000_000,
            )
        } else {
            (0, 0)
        };
        let batches = [batch(1, stamp - lag_r, &r), batch(2, stamp - lag_l, &l)];
        let out = tracker.step(stamp, &batches).expect("step");
        for t in out {
            let w = t.to_wire();
            fnv1a(&mut h, &w.id.to_le_bytes());
            fnv1a(&mut h, &w.status.to_le_bytes());
            fnv1a(&mut h, &w.hits.to_le_bytes());
            fnv1a(&mut h, &w.misses.to_le_bytes());
            for v in w.x.iter().chain(w.p_upper.iter()) {
                fnv1a(&mut h, &v.to_bits().to_le_bytes());
            }
        }
        fnv1a(&mut h, &(tracker.all_tracks().len() as u64).to_le_bytes());
        let s = tracker.stats();
        for v in [
            s.steps,
            s.births,
            s.births_dropped,
            s.deletions,
            s.updates,
            s.update_failures,
        ] {
            fnv1a(&mut h, &v.to_le_bytes());
        }
    }
    h
}

/// The `hits` rule's outputs on the synthetic scene, per method and timing, with the paper's
/// limits (confirm at 1 hit, delete after 50 misses) and with a confirmation delay (3 hits, 8
/// misses, so tentative tracks and deletions occur), recorded before confirmation rules were
/// selectable (commit c5dd351). The default must reproduce them bit for bit.
#[test]
fn the_hits_rule_reproduces_the_outputs_from_before_rules_were_selectable() {
    let mut got = Vec::new();
    for method in Method::ALL {
        for timing in [Timing::Quantised, Timing::Exact] {
            for (confirm_hits, max_misses) in [(1, 50), (3, 8)] {
                let mut cfg = bundled::tracker_config(method, "full").expect("valid");
                cfg.fusion.timing = timing;
                cfg.limits.confirm_hits = confirm_hits;
                cfg.limits.max_misses = max_misses;
                got.push(format!(
                    "{method} {} {confirm_hits}/{max_misses}: {:#018x}",
                    timing.name(),
                    scene_hash(cfg, 400)
                ));
            }
        }
    }
    let want = [
        "lidar quantised 1/50: 0x676baaa0cefd274e",
        "lidar quantised 3/8: 0x62083eb843bfac2c",
        "lidar exact 1/50: 0x96102f3440e4ad2d",
        "lidar exact 3/8: 0x3ac6aad4b123610d",
        "radar quantised 1/50: 0xcc200f9f8c354ae6",
        "radar quantised 3/8: 0x3a4c39beead06131",
        "radar exact 1/50: 0x06c5464057cc8296",
        "radar exact 3/8: 0xb4211dbe1d2823e5",
        "sekf quantised 1/50: 0x874d44cc0e982872",
        "sekf quantised 3/8: 0x8d17af4a136c5112",
        "sekf exact 1/50: 0x035e76b3411dea30",
        "sekf exact 3/8: 0xce127fe8845b440a",
        "aekf quantised 1/50: 0x49d9651c15420f53",
        "aekf quantised 3/8: 0x8d2d2f2b5a0ea0c4",
        "aekf exact 1/50: 0x72b31d4a5f912e3c",
        "aekf exact 3/8: 0x93ae96c32c06c081",
    ];
    assert_eq!(got, want);
}

// ---------------------------------------------------------------------------------------------
// Hand-built scenes for the `m_of_n` and `score` rules.

/// A radar at the site origin facing east, seeing 100 m out and 45° either side, and a LiDAR on
/// a moving platform (no coverage: its misses are never counted). Both detect with P_D = 0.9
/// and see 1e-4 false detections per m² per frame.
const SENSORS: &str = r#"
[[sensor]]
name = "radar"
id = 1
group = "radar"
order = 0
sigma_m = 1.0
valid_speed_mps = [0.5, 30.0]
p_detect = 0.9
clutter_per_m2 = 1e-4
coverage = { range_m = 100.0, half_fov_deg = 45.0, boresight_deg = 90.0 }

[[sensor]]
name = "lidar"
id = 2
group = "lidar"
order = 1
sigma_m = 0.5
frame = "body"
pose_source = "cv_gnss"
p_detect = 0.9
clutter_per_m2 = 1e-4
"#;

/// The score rule with β_NT = 1e-4 (so a track starts at ln(0.9 · 1e-4 / 1e-4) = ln 0.9 =
/// −0.1054), α = 1e-7, β = 0.1 (confirm at ln(0.9e7) = 16.0127, delete a tentative track at
/// ln(0.1 / (1 − 1e-7)) = −2.3026), a confirmed track deleted 10 below its maximum or after 3 s
/// without a detection.
const SCORE: &str = r#"
[confirmation]
rule = "score"
new_target_per_m2 = 1e-4
false_confirm_prob = 1e-7
true_delete_prob = 0.1
confirmed_drop = 10.0
max_coast_s = 3.0
tentative_max_coast_s = 1.0
"#;

const DT: i64 = 100_000_000;
const RADAR: u16 = 1;
const LIDAR: u16 = 2;

fn config(sensors: &str, tracker: &str, method: Method) -> TrackerConfig {
    let s = SensorsFile::from_toml(sensors, "sensors.toml").expect("valid sensors");
    let t = TrackerFile::from_toml(tracker, "tracker.toml").expect("valid tracker");
    let m = MethodsFile::from_toml(bundled::METHODS_TOML, "methods.toml").expect("shipped");
    resolve(&s, &t, &m, "methods.toml", method, "full").expect("resolves")
}

fn batch(sensor_id: u16, stamp_ns: i64, detections: &[Detection]) -> SensorBatch<'_> {
    SensorBatch {
        sensor_id,
        stamp_ns,
        detections,
    }
}

const LN_09: f64 = -0.105_360_515_657_826_3; // ln 0.9
/// ln P_D − ln β_FA − ln 2π for P_D = 0.9, β_FA = 1e-4: −0.1054 + 9.2103 − 1.8379.
const HIT_CONST: f64 = 7.267_102_789_909_01;
const MISS: f64 = -core::f64::consts::LN_10; // ln(1 − 0.9) = −ln 10 = −2.3026

#[test]
fn the_hand_derived_constants() {
    assert!((LN_09 - 0.9f64.ln()).abs() < 1e-15);
    let hc = 0.9f64.ln() - 1e-4f64.ln() - core::f64::consts::TAU.ln();
    assert!((HIT_CONST - hc).abs() < 1e-12, "{hc}");
    assert!((MISS - 0.1f64.ln()).abs() < 1e-15);
    let c = TrackerFile::from_toml(SCORE, "t")
        .expect("valid")
        .confirmation;
    assert!((c.confirm_threshold() - 16.012_735_135_300_49).abs() < 1e-9);
    assert!((c.delete_threshold() - (-2.302_584_992_994_04)).abs() < 1e-9);
}

/// A vehicle driving east at 10 m/s from (20, 0), seen by the radar in every frame with its
/// speed and heading, exactly (noise-free). Returns the detections of step k.
fn driving(k: i64) -> [Detection; 1] {
    [Detection::at(20.0 + k as f64, 0.0).with_motion(10.0, 0.0)]
}

#[test]
fn a_vehicle_seen_every_frame_confirms_at_its_third_hit_with_the_hand_computed_score() {
    // By hand: the birth score is ln 0.9 = −0.105; each hit adds HIT_CONST − ½ ln det S − ½ d²
    // with d² ≈ 0 (exact detections on the predicted path) and 1 ≤ det S (S ≥ R = I), so a hit
    // adds at most 7.267: after two hits L ≤ 14.43 < 16.01, not confirmed. A hit adds at least
    // 7.267 − ½ ln 44 = 5.375 while det S ≤ 44 (checked below: the radar-born track has
    // S ≈ diag(2.0, 2.3) after its birth and less later), so after three hits
    // L ≥ −0.105 + 16.12 = 16.02 ≥ 16.01: confirmed at the fourth step (birth + 3 hits).
    let cfg = config(SENSORS, SCORE, Method::Radar);
    let r = Matrix2::identity() * cfg.sensors[0].sigma_m.powi(2);
    assert_eq!(cfg.sensors[0].sigma_m, 1.0, "radar-only tune: σ = 1 m");
    let motion = Motion::new(cfg.motion, cfg.noise);
    let mut t = Tracker::new(cfg.clone()).expect("valid");
    // The score replayed by hand along an explicit EKF.
    let mut e = None::<Estimate>;
    let mut want = LN_09;
    for k in 0..6 {
        let d = driving(k);
        let published = t
            .step(k * DT, &[batch(RADAR, k * DT, &d)])
            .expect("step")
            .len();
        match e.as_mut() {
            None => {
                e = Some(initial_estimate(&d[0], &cfg.sensors[0], &cfg.init));
            }
            Some(e) => {
                e.predict_by(&motion, 0.1);
                let s = e.position_cov() + r;
                let nu = Vector2::new(d[0].x_m, d[0].y_m) - e.position();
                let d2 = (nu.transpose() * s.try_inverse().expect("S") * nu)[(0, 0)];
                assert!(d2 < 1e-12, "on the path: d² = {d2}");
                assert!(s.determinant() <= 44.0, "the bound used above");
                want += HIT_CONST - 0.5 * s.determinant().ln() - 0.5 * d2;
                e.update(&Vector2::new(d[0].x_m, d[0].y_m), &r)
                    .expect("update");
            }
        }
        assert_eq!(t.all_tracks().len(), 1);
        let got = t.all_tracks()[0];
        assert!(
            (got.score - want).abs() < 1e-9,
            "step {k}: score {} against {want} by hand",
            got.score
        );
        assert_eq!(
            published,
            usize::from(k >= 3),
            "published from the third hit on (k = {k})"
        );
    }
}

#[test]
fn a_vehicle_no_longer_detected_inside_coverage_goes_after_five_frames_outside_after_3_s() {
    // Both runs: a stationary vehicle seen for 10 steps, then not at all, while both sensors'
    // frames keep coming (empty). Inside the radar's coverage each empty radar frame scores
    // ln(1 − 0.9) = −2.303 (the LiDAR has no coverage and scores nothing): 4 misses fall 9.21
    // below the maximum, 5 fall 11.51 > 10: deleted at the fifth empty step. Outside it nothing
    // scores it down; it goes when more than 3 s have passed since its last detection: kept at
    // 30 steps (3.0 s), deleted at the 31st.
    for (at, seen_by_radar, deleted_after) in [((50.0, 0.0), true, 5), ((-50.0, 0.0), false, 31)] {
        let cfg = config(SENSORS, SCORE, Method::Sekf);
        let mut t = Tracker::new(cfg).expect("valid");
        let d = [Detection::at(at.0, at.1)];
        let none: [Detection; 0] = [];
        for k in 0..10 {
            let radar: &[Detection] = if seen_by_radar { &d } else { &none };
            t.step(
                k * DT,
                &[batch(RADAR, k * DT, radar), batch(LIDAR, k * DT, &d)],
            )
            .expect("step");
        }
        assert_eq!(t.confirmed().len(), 1, "{at:?}: confirmed while seen");
        let top = t.all_tracks()[0].score_max;
        for m in 1..=40 {
            let k = 9 + m;
            t.step(
                k * DT,
                &[batch(RADAR, k * DT, &none), batch(LIDAR, k * DT, &none)],
            )
            .expect("step");
            if m < deleted_after {
                assert_eq!(t.confirmed().len(), 1, "{at:?}: kept after {m} empty steps");
                let want = if seen_by_radar {
                    top + m as f64 * MISS
                } else {
                    top
                };
                assert!((t.all_tracks()[0].score - want).abs() < 1e-9, "{at:?} {m}");
            } else {
                assert!(
                    t.all_tracks().is_empty(),
                    "{at:?}: deleted after {m} empty steps"
                );
                assert_eq!(m, deleted_after, "{at:?}");
                break;
            }
        }
        assert_eq!(t.stats().deletions, 1);
    }
}

#[test]
fn a_queued_vehicle_hidden_behind_another_keeps_its_track_when_the_radar_declares_occlusion() {
    // Three standing vehicles, seen by both sensors for 10 steps: A at (30, 0) on the radar's
    // boresight, B behind it at (37, 0), C beside B at (37, 3). Then the LiDAR sees nothing and
    // the radar only A (B is behind A; C, 2.4 m off A's line, is simply not detected any more).
    // Without `occlusion` B and C score ln(1 − 0.9) = −2.303 per empty radar frame: deleted at
    // the fifth (as in the test above). With `occlusion = { factor = 0.1 }` B, hidden behind the
    // confirmed A, misses at P_D 0.09: ln 0.91 = −0.0943 per frame, 10 below its maximum only
    // after 107 frames, so it stays until its 3 s coasting limit (deleted at the 31st empty
    // step); C goes at the fifth as before.
    let occluding = SENSORS.replace(
        "coverage = { range_m = 100.0, half_fov_deg = 45.0, boresight_deg = 90.0 }\n",
        "coverage = { range_m = 100.0, half_fov_deg = 45.0, boresight_deg = 90.0 }\n\
         occlusion = { factor = 0.1 }\n",
    );
    assert_ne!(occluding, SENSORS);
    let (a, b, c) = ((30.0, 0.0), (37.0, 0.0), (37.0, 3.0));
    for (sensors, b_goes_after) in [(SENSORS, 5), (occluding.as_str(), 31)] {
        let mut t = Tracker::new(config(sensors, SCORE, Method::Sekf)).expect("valid");
        let all = [a, b, c].map(|(e, n)| Detection::at(e, n));
        let front = [Detection::at(a.0, a.1)];
        let none: [Detection; 0] = [];
        for k in 0..10 {
            t.step(
                k * DT,
                &[batch(RADAR, k * DT, &all), batch(LIDAR, k * DT, &all)],
            )
            .expect("step");
        }
        assert_eq!(t.confirmed().len(), 3, "all three confirmed while seen");
        let near = |p: (f64, f64)| {
            move |tr: &&Track| (tr.estimate.x[0] - p.0).hypot(tr.estimate.x[1] - p.1) < 0.5
        };
        let id_of = |t: &Tracker, p| t.all_tracks().iter().find(near(p)).map(|tr| tr.id);
        let (id_a, id_b) = (id_of(&t, a), id_of(&t, b));
        let top_b = t.all_tracks().iter().find(near(b)).expect("B").score_max;
        for m in 1..=40i64 {
            let k = 9 + m;
            t.step(
                k * DT,
                &[batch(RADAR, k * DT, &front), batch(LIDAR, k * DT, &none)],
            )
            .expect("step");
            let ids: Vec<u64> = t.all_tracks().iter().map(|tr| tr.id).collect();
            assert!(ids.contains(&id_a.expect("A")), "A is still seen: {m}");
            assert_eq!(id_of(&t, c).is_some(), m < 5, "C goes at the fifth: {m}");
            let b_now = t.all_tracks().iter().find(|tr| Some(tr.id) == id_b);
            if m < b_goes_after {
                let got = b_now.unwrap_or_else(|| panic!("B kept after {m} empty steps"));
                let per_frame = if b_goes_after == 5 {
                    MISS
                } else {
                    (1.0 - 0.9 * 0.1f64).ln()
                };
                let want = top_b + m as f64 * per_frame;
                assert!(
                    (got.score - want).abs() < 1e-9,
                    "B after {m}: {}",
                    got.score
                );
            } else {
                assert!(b_now.is_none(), "B deleted after {m} empty steps");
                assert_eq!(m, b_goes_after);
                break;
            }
        }
    }
}

/// `frames` frames of `per_frame` false detections uniform in the square of half-side
/// `half_m` about the origin, each at least `apart_m` from every false detection of the
/// previous `memory` frames (clutter that never repeats at the same place).
fn clutter(
    frames: usize,
    per_frame: usize,
    half_m: f64,
    apart_m: f64,
    memory: usize,
    seed: u64,
) -> Vec<Vec<Detection>> {
    let mut rng = SplitMix64::new(seed);
    let mut out: Vec<Vec<Detection>> = Vec::with_capacity(frames);
    for k in 0..frames {
        let mut f = Vec::with_capacity(per_frame);
        while f.len() < per_frame {
            let (x, y) = (
                half_m * (2.0 * rng.uniform() - 1.0),
                half_m * (2.0 * rng.uniform() - 1.0),
            );
            let recent = out[k.saturating_sub(memory)..].iter().flatten();
            if recent
                .chain(f.iter())
                .all(|d: &Detection| (d.x_m - x).hypot(d.y_m - y) >= apart_m)
            {
                f.push(Detection::at(x, y));
            }
        }
        out.push(f);
    }
    out
}

/// Sensors whose radar sees all round to 2 km with the given clutter density.
fn all_round(clutter_per_m2: f64) -> String {
    SENSORS.replace(
        "clutter_per_m2 = 1e-4\ncoverage = { range_m = 100.0, half_fov_deg = 45.0, boresight_deg = 90.0 }",
        &format!("clutter_per_m2 = {clutter_per_m2:e}\ncoverage = {{ range_m = 2000.0 }}"),
    )
}

/// Runs radar-only frames through a tracker; returns (most tracks published at once, tracks
/// started).
fn run_radar(cfg: TrackerConfig, frames: &[Vec<Detection>]) -> (usize, u64) {
    let mut t = Tracker::new(cfg).expect("valid");
    let mut most = 0;
    for (k, f) in frames.iter().enumerate() {
        let s = k as i64 * DT;
        most = most.max(t.step(s, &[batch(RADAR, s, f)]).expect("step").len());
    }
    (most, t.stats().births)
}

#[test]
fn a_clutter_burst_confirms_no_track_under_score_or_m_of_n() {
    // 300 frames of 5 false detections in a 1 km square (5e-6 per m², as declared), none within
    // 40 m of one of the previous 5 frames: no clutter track ever takes a second detection.
    let frames = clutter(300, 5, 500.0, 40.0, 5, 7);
    let sensors = all_round(5e-6);
    let m_of_n = "[confirmation]\nrule = \"m_of_n\"\nm_hits = 2\nn_steps = 3\n";
    for (name, tracker, confirms) in [
        ("hits (the paper's)", "", true),
        ("m_of_n", m_of_n, false),
        ("score", SCORE, false),
    ] {
        let (most, births) = run_radar(config(&sensors, tracker, Method::Radar), &frames);
        if confirms {
            // The contrast: the paper's rule publishes every false detection.
            assert!(most >= 5, "{name}: {most}");
        } else {
            assert_eq!(most, 0, "{name}: a clutter track was published");
            // Short-lived tentative tracks: no false detection fell into another's gate.
            assert_eq!(births, 1500, "{name}: every false detection starts a track");
        }
    }
    // By hand, score: a clutter track starts at ln(0.9 · 1e-4 / 5e-6) = ln 18 = 2.890 and each
    // empty frame in coverage adds −2.303: −1.715 after two, −4.017 ≤ −2.303 after three: each
    // is deleted at its third step, so at most 3 × 5 tracks are alive at once.
    let mut t = Tracker::new(config(&sensors, SCORE, Method::Radar)).expect("valid");
    for (k, f) in frames.iter().enumerate() {
        let s = k as i64 * DT;
        t.step(s, &[batch(RADAR, s, f)]).expect("step");
        assert_eq!(t.all_tracks().len(), 5 * (k + 1).min(3), "frame {k}");
        let first = t.all_tracks()[0];
        let age = (k + 1).min(3);
        let want = (18.0f64).ln() + (age as f64 - 1.0) * MISS;
        assert!(
            (first.score - want).abs() < 1e-9,
            "frame {k}: {}",
            first.score
        );
    }
}

#[test]
fn dense_clutter_at_the_declared_density_confirms_nothing_under_score() {
    // 400 frames of 10 false detections in a 200 m square (2.5e-4 per m², declared), free to
    // fall into each other's gates: clutter tracks do take clutter (the paper's rule shows it),
    // but a detection far inside a gate costs more than it brings (−d²/2), and with α = 1e-7 no
    // clutter track reaches the confirmation threshold.
    let frames = clutter(400, 10, 100.0, 0.0, 0, 11);
    let sensors = all_round(2.5e-4);
    let mut cfg = config(&sensors, SCORE, Method::Radar);
    let (most, _) = run_radar(cfg.clone(), &frames);
    assert_eq!(most, 0, "a clutter track was confirmed");
    // The contrast: with the paper's rule some clutter tracks take clutter (hits ≥ 2).
    cfg.confirmation = Default::default();
    let mut t = Tracker::new(cfg).expect("valid");
    let mut taken = 0;
    for (k, f) in frames.iter().enumerate() {
        let s = k as i64 * DT;
        t.step(s, &[batch(RADAR, s, f)]).expect("step");
        taken = taken.max(t.all_tracks().iter().map(|t| t.hits).max().unwrap_or(0));
    }
    assert!(
        taken >= 2,
        "the clutter never associated: the test shows nothing"
    );
}

#[test]
fn score_rule_needs_every_used_sensors_evidence() {
    let bare = SENSORS.replace(
        "p_detect = 0.9\nclutter_per_m2 = 1e-4\ncoverage",
        "coverage",
    );
    let s = SensorsFile::from_toml(&bare, "s").expect("valid");
    let t = TrackerFile::from_toml(SCORE, "t").expect("valid");
    let m = MethodsFile::from_toml(bundled::METHODS_TOML, "m").expect("shipped");
    let cfg = resolve(&s, &t, &m, "m", Method::Sekf, "full").expect("resolves");
    let e = Tracker::new(cfg).expect_err("radar has no evidence parameters");
    let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
    assert_eq!(keys, ["sensors[0].p_detect", "sensors[0].clutter_per_m2"]);
    // A method that does not use the radar does not need them.
    let cfg = resolve(&s, &t, &m, "m", Method::Lidar, "full").expect("resolves");
    assert!(Tracker::new(cfg).is_ok());
}

#[test]
fn the_score_rule_is_deterministic_and_rolls_back_exactly() {
    // The synthetic scene (radar clutter, misses) with the shipped sensors' evidence: a
    // snapshot restored and stepped again gives the same tracks, scores included, bit for bit.
    for method in [Method::Sekf, Method::Aekf] {
        let mut cfg = bundled::tracker_config(method, "full").expect("valid");
        cfg.confirmation.rule = ConfirmationRule::Score;
        let mut scene = Scene::new(SceneConfig::paper_like(8, 3));
        let frames: Vec<_> = (0..120)
            .map(|_| {
                let (mut r, mut l) = (Vec::new(), Vec::new());
                let s = scene.observe_and_advance(&mut r, &mut l);
                (s, r, l)
            })
            .collect();
        let mut t = Tracker::new(cfg).expect("valid");
        let mut snap = t.new_snapshot();
        let mut first: Vec<Vec<Track>> = Vec::new();
        for (k, (s, r, l)) in frames.iter().enumerate() {
            if k == 60 {
                t.save(&mut snap);
            }
            let out = t
                .step(*s, &[batch(RADAR, *s, r), batch(LIDAR, *s, l)])
                .expect("step");
            first.push(out.to_vec());
        }
        assert!(
            first.last().is_some_and(|o| !o.is_empty()),
            "{method}: the scene's vehicles are confirmed"
        );
        t.restore(&snap);
        for (k, (s, r, l)) in frames.iter().enumerate().skip(60) {
            let out = t
                .step(*s, &[batch(RADAR, *s, r), batch(LIDAR, *s, l)])
                .expect("step");
            assert_eq!(out, &first[k][..], "{method}: step {k} after the rollback");
        }
    }
}

#[test]
fn steps_allocate_nothing_under_the_m_of_n_and_score_rules() {
    let mut scene = Scene::new({
        let mut c = SceneConfig::paper_like(32, 11);
        c.radar.detection_prob = 1.0;
        c.lidar.detection_prob = 1.0;
        c
    });
    let frames: Vec<_> = (0..600)
        .map(|_| {
            let (mut r, mut l) = (Vec::with_capacity(64), Vec::with_capacity(64));
            let s = scene.observe_and_advance(&mut r, &mut l);
            (s, r, l)
        })
        .collect();
    for method in [Method::Sekf, Method::Aekf, Method::Radar] {
        for rule in [ConfirmationRule::MOfN, ConfirmationRule::Score] {
            for timing in [Timing::Quantised, Timing::Exact] {
                let mut cfg = bundled::tracker_config(method, "full").expect("valid");
                cfg.confirmation.rule = rule;
                cfg.fusion.timing = timing;
                let mut t = Tracker::new(cfg).expect("valid");
                let run = |t: &mut Tracker, range: std::ops::Range<usize>| {
                    let mut published = 0;
                    for (s, r, l) in &frames[range] {
                        let b = [batch(RADAR, *s - 20_000_000, r), batch(LIDAR, *s, l)];
                        published += t.step(*s, &b).expect("step").len();
                    }
                    published
                };
                run(&mut t, 0..100);
                let (allocs, published) = count(|| run(&mut t, 100..600));
                assert!(published >= 30 * 500, "{method} {rule:?}: {published}");
                assert_eq!(allocs, 0, "{method} {rule:?} {timing:?}");
            }
        }
    }
}
