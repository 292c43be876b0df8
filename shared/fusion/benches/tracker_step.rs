//! Criterion bench of `Tracker::step` for (tracks, detections per sensor) in {(8,8), (32,32),
//! (128,128), (512,512)}, two sensors, SEKF and AEKF, on the shared synthetic scene with the
//! paper's full-rate tune; each with quantised timing (`sekf`, `aekf`: the paper's, every batch
//! at the step stamp) and with exact timing (`sekf-exact`, `aekf-exact`: the radar frame stamped
//! 50–99 ms before the step, so every step has two instants and every report is a prediction).
//!
//! Each measured step continues a real track history: a tracker warmed up on the scene is
//! cloned (untimed) and then stepped through the following frames (timed), so every timed step
//! is a steady-state step with `n` live tracks and `n` detections from each sensor.
//!
//! Run: `cargo bench -p roadfuse-fusion --bench tracker_step`.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use roadfuse_fusion::Tracker;
use roadfuse_fusion::config::{Method, Timing, bundled};

mod scene;
use scene::Frames;

const WARMUP_FRAMES: usize = 30;
const MEASURED_FRAMES: usize = 200;

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("tracker_step");
    group.measurement_time(Duration::from_secs(4));
    for n in [8usize, 32, 128, 512] {
        let frames = Frames::new(n, WARMUP_FRAMES + MEASURED_FRAMES);
        for (method, timing) in [Method::Sekf, Method::Aekf]
            .into_iter()
            .flat_map(|m| [(m, Timing::Quantised), (m, Timing::Exact)])
        {
            let mut cfg = bundled::tracker_config(method, "full").expect("shipped config");
            cfg.limits.max_tracks = cfg.limits.max_tracks.max(4 * n);
            cfg.fusion.timing = timing;
            let mut warmed = Tracker::new(cfg).expect("valid");
            for k in 0..WARMUP_FRAMES {
                frames.step(&mut warmed, k);
            }
            assert_eq!(
                warmed.confirmed().len(),
                n,
                "{method} {} {n}: one track per target",
                timing.name()
            );
            let name = match timing {
                Timing::Quantised => method.name().to_owned(),
                Timing::Exact => format!("{method}-exact"),
            };
            let id = BenchmarkId::new(name, format!("{n}x{n}"));
            group.bench_function(id, |b| {
                b.iter_custom(|iters| {
                    let mut total = Duration::ZERO;
                    let mut done = 0u64;
                    while done < iters {
                        let mut tracker = warmed.clone();
                        let chunk = (iters - done).min(MEASURED_FRAMES as u64) as usize;
                        let start = Instant::now();
                        for k in WARMUP_FRAMES..WARMUP_FRAMES + chunk {
                            black_box(frames.step(&mut tracker, k));
                        }
                        total += start.elapsed();
                        done += chunk as u64;
                    }
                    total
                });
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
