//! Criterion bench of a rollback (issue 14): what folding one late frame into the step `H`
//! steps back costs the tracker — restore the snapshot saved before that step, then re-run the
//! `H` steps up to the newest — for `H` in {1, 2, 5, 10, 20} at 32 and 128 tracks (two sensors,
//! one detection per target each, AEKF with exact timing, the shipped full tune). Also the
//! steady-state price of keeping the ring: one `Tracker::save` per step.
//!
//! The tracker is warmed up on the shared synthetic scene first, so every re-run step is a
//! steady-state step with one track per target.
//!
//! Run: `cargo bench -p roadfuse-fusion --bench rollback`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use roadfuse_fusion::config::{Method, Timing, bundled};
use roadfuse_fusion::synthetic::{Scene, SceneConfig};
use roadfuse_fusion::{SensorBatch, Tracker};
use roadfuse_wire::Detection;

const WARMUP_FRAMES: usize = 30;
const HORIZONS: [usize; 5] = [1, 2, 5, 10, 20];

/// (stamp, radar, LiDAR) per step; the radar frame taken 50–99 ms before the step.
fn frames(targets: usize, n: usize) -> Vec<(i64, Vec<Detection>, Vec<Detection>)> {
    let mut cfg = SceneConfig::paper_like(targets, 2026);
    cfg.radar.detection_prob = 1.0;
    cfg.radar.clutter_per_frame = 0;
    cfg.lidar.detection_prob = 1.0;
    let mut scene = Scene::new(cfg);
    (0..n)
        .map(|_| {
            let (mut r, mut l) = (Vec::new(), Vec::new());
            let stamp = scene.observe_and_advance(&mut r, &mut l);
            (stamp, r, l)
        })
        .collect()
}

fn step(tracker: &mut Tracker, f: &(i64, Vec<Detection>, Vec<Detection>), k: usize) -> usize {
    let (stamp, r, l) = f;
    let lag_ns = 50_000_000 + (k as i64 * 7 % 50) * 1_000_000;
    let batches = [
        SensorBatch {
            sensor_id: 1,
            stamp_ns: *stamp - lag_ns,
            detections: r,
        },
        SensorBatch {
            sensor_id: 2,
            stamp_ns: *stamp,
            detections: l,
        },
    ];
    tracker.step(*stamp, &batches).map_or(0, <[_]>::len)
}

fn bench_rollback(c: &mut Criterion) {
    let mut group = c.benchmark_group("rollback");
    group.measurement_time(Duration::from_secs(3));
    let max_h = *HORIZONS.iter().max().unwrap_or(&1);
    for n in [32usize, 128] {
        let data = frames(n, WARMUP_FRAMES + max_h);
        let mut cfg = bundled::tracker_config(Method::Aekf, "full").expect("shipped config");
        cfg.fusion.timing = Timing::Exact;
        let mut tracker = Tracker::new(cfg).expect("valid");
        for (k, f) in data[..WARMUP_FRAMES].iter().enumerate() {
            step(&mut tracker, f, k);
        }
        assert_eq!(tracker.confirmed().len(), n, "one track per target");
        // The state before step WARMUP_FRAMES: what a rollback restores.
        let snapshot = tracker.new_snapshot();
        for h in HORIZONS {
            let id = BenchmarkId::new(format!("restore+rerun-{n}tracks"), format!("H={h}"));
            group.bench_function(id, |b| {
                b.iter(|| {
                    tracker.restore(&snapshot);
                    let mut rows = 0;
                    for (k, f) in data.iter().enumerate().skip(WARMUP_FRAMES).take(h) {
                        rows += step(&mut tracker, f, k);
                    }
                    black_box(rows)
                });
            });
        }
        let mut ring = tracker.new_snapshot();
        group.bench_function(BenchmarkId::new("save", format!("{n}tracks")), |b| {
            b.iter(|| {
                tracker.save(&mut ring);
                black_box(ring.tracks().len())
            });
        });
    }
    group.finish();
}

criterion_group!(benches, bench_rollback);
criterion_main!(benches);
