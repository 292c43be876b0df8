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
use roadfuse_fusion::Tracker;
use roadfuse_fusion::config::{Method, Timing, bundled};

mod scene;
use scene::Frames;

const WARMUP_FRAMES: usize = 30;
const HORIZONS: [usize; 5] = [1, 2, 5, 10, 20];

fn bench_rollback(c: &mut Criterion) {
    let mut group = c.benchmark_group("rollback");
    group.measurement_time(Duration::from_secs(3));
    let max_h = *HORIZONS.iter().max().unwrap_or(&1);
    for n in [32usize, 128] {
        let frames = Frames::new(n, WARMUP_FRAMES + max_h);
        let mut cfg = bundled::tracker_config(Method::Aekf, "full").expect("shipped config");
        cfg.fusion.timing = Timing::Exact;
        let mut tracker = Tracker::new(cfg).expect("valid");
        for k in 0..WARMUP_FRAMES {
            frames.step(&mut tracker, k);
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
                    for k in WARMUP_FRAMES..WARMUP_FRAMES + h {
                        rows += frames.step(&mut tracker, k);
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
