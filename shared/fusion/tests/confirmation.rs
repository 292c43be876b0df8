//! Track confirmation and deletion from evidence (issue 15, point 2): golden outputs of the
//! paper's `hits` rule.

use roadfuse_fusion::config::{Method, Timing, bundled};
use roadfuse_fusion::synthetic::{Scene, SceneConfig};
use roadfuse_fusion::{SensorBatch, Tracker, TrackerConfig};
use roadfuse_wire::Detection;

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
        let batches = [
            SensorBatch {
                sensor_id: 1,
                stamp_ns: stamp - lag_r,
                detections: &r,
            },
            SensorBatch {
                sensor_id: 2,
                stamp_ns: stamp - lag_l,
                detections: &l,
            },
        ];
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
