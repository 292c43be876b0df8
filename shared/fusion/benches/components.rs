//! Criterion benches of the pieces of a `Tracker::step`, on states and detections taken from the
//! shared synthetic scene (a tracker warmed up on it with the paper's full-rate SEKF tune):
//!
//! - `ekf`: one CTRV prediction of a converged estimate (straight and turning), one constant
//!   velocity prediction, one Joseph-form position update, and the two together;
//! - `association`: [`Associator::assign`] (brute force) and [`Associator::assign_spatial`]
//!   (spatial gating; the same assignments, checked before timing) at 32×32 and 512×512
//!   tracks × detections, for a LiDAR batch (σ_l = 0.4 m, tight gates) and a radar batch
//!   (σ_r = 9 m, gates about 50 m wide), with the tracker's gate and `d² + ln det S` cost;
//! - `gnn`: greedy against optimal assignment ([`AssignmentMethod`]) on a dense scene, 50
//!   tracks × 60 detections (10 of them clutter), for a LiDAR and a radar batch;
//! - `frames`: building a `DetectionFrame` in place (`init_in_place` into a reused
//!   `MaybeUninit` slot, then 32 or 128 validated pushes) and filling a `TrackFrame` from 32 or
//!   256 tracks (`Track::to_wire`, `init_in_place`, push).
//!
//! Each group warms up for 1 s and measures for 2 s; the whole file runs in about a minute.
//! Run: `cargo bench -p roadfuse-fusion --bench components`.

use std::hint::black_box;
use std::mem::MaybeUninit;
use std::time::Duration;

use criterion::{BenchmarkGroup, BenchmarkId, Criterion, criterion_group, criterion_main};
use roadfuse_fusion::Estimator;
use roadfuse_fusion::associator::Associator;
use roadfuse_fusion::config::AssignmentMethod;
use roadfuse_fusion::config::{Method, TrackerConfig, bundled};
use roadfuse_fusion::ekf::Estimate;
use roadfuse_fusion::hypothesiser::measurement_cov;
use roadfuse_fusion::motion::YAW_RATE;
use roadfuse_fusion::motion::cv::Cv;
use roadfuse_fusion::synthetic::{Scene, SceneConfig};
use roadfuse_fusion::{SensorBatch, Track, Tracker};
use roadfuse_wire::{Detection, DetectionFrame, TrackFrame};

const WARMUP_FRAMES: usize = 30;
/// Step between frames of the synthetic scene, s.
const DT_S: f64 = 0.1;

/// A tracker warmed up on `n` targets, and the next frame's (radar, LiDAR) detections.
struct Warmed {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    radar: Vec<Detection>,
    lidar: Vec<Detection>,
}

impl Warmed {
    fn new(n: usize) -> Self {
        let mut scene_cfg = SceneConfig::paper_like(n, 2026);
        scene_cfg.radar.detection_prob = 1.0;
        scene_cfg.radar.clutter_per_frame = 0;
        scene_cfg.lidar.detection_prob = 1.0;
        let mut scene = Scene::new(scene_cfg);
        let mut cfg = bundled::tracker_config(Method::Sekf, "full").expect("shipped config");
        cfg.limits.max_tracks = cfg.limits.max_tracks.max(4 * n);
        cfg.limits.max_detections_per_batch = cfg.limits.max_detections_per_batch.max(n);
        let mut tracker = Tracker::new(cfg.clone()).expect("valid");
        let (mut radar, mut lidar) = (Vec::new(), Vec::new());
        for _ in 0..WARMUP_FRAMES {
            let stamp_ns = scene.observe_and_advance(&mut radar, &mut lidar);
            let batches = [
                SensorBatch {
                    sensor_id: 1,
                    stamp_ns,
                    detections: &radar,
                },
                SensorBatch {
                    sensor_id: 2,
                    stamp_ns,
                    detections: &lidar,
                },
            ];
            tracker.step(stamp_ns, &batches).expect("valid step");
        }
        assert_eq!(tracker.confirmed().len(), n, "one track per target");
        // The tracks as the association sees them: predicted to the next frame's stamp.
        let mut tracks = tracker.confirmed().to_vec();
        for t in &mut tracks {
            t.estimate.predict(DT_S, cfg.noise);
        }
        scene.observe_and_advance(&mut radar, &mut lidar);
        Self {
            cfg,
            tracks,
            radar,
            lidar,
        }
    }
}

fn short(group: &mut BenchmarkGroup<'_, criterion::measurement::WallTime>) {
    group.warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(2));
}

fn bench_ekf(c: &mut Criterion) {
    let w = Warmed::new(32);
    let noise = w.cfg.noise;
    // A converged estimate, and a turning copy for the ψ̇ ≠ 0 branch of the CTRV model.
    let straight = w.tracks[0].estimate;
    let mut turning = straight;
    turning.x[YAW_RATE] = 0.3;
    // A LiDAR measurement near the estimate: R = σ_l² I.
    let r = measurement_cov(&Detection::at(0.0, 0.0), w.cfg.sensors[1].sigma_m);
    let near = |e: &Estimate| {
        let mut z = e.x.fixed_rows::<2>(0).into_owned();
        z[0] += 0.3;
        z[1] -= 0.2;
        z
    };
    let z = near(&straight);
    let mut after_predict = straight;
    after_predict.predict(DT_S, noise);
    let z_next = near(&after_predict);
    let mut check = straight;
    check
        .update(&z, &r)
        .expect("a regular update on a converged estimate");

    let mut group = c.benchmark_group("ekf");
    short(&mut group);
    for (name, e0) in [("straight", straight), ("turning", turning)] {
        group.bench_with_input(BenchmarkId::new("predict", name), &e0, |b, e0| {
            b.iter(|| {
                let mut e = black_box(*e0);
                e.predict(black_box(DT_S), noise);
                e
            });
        });
    }
    // The same prediction with the constant velocity model (`motion = "cv"`).
    let cv = Cv::new(noise);
    group.bench_with_input(
        BenchmarkId::new("predict_cv", "straight"),
        &straight,
        |b, e0| {
            b.iter(|| {
                let mut e = black_box(*e0);
                e.predict_by(&cv, black_box(DT_S));
                e
            });
        },
    );
    group.bench_function("update", |b| {
        b.iter(|| {
            let mut e = black_box(straight);
            let ok = e.update(black_box(&z), &r).is_ok();
            (e, ok)
        });
    });
    group.bench_function("predict+update", |b| {
        b.iter(|| {
            let mut e = black_box(straight);
            e.predict(black_box(DT_S), noise);
            let ok = e.update(black_box(&z_next), &r).is_ok();
            (e, ok)
        });
    });
    group.finish();
}

/// One batch as the associator sees it: track positions and covariances, detection positions,
/// the sensor's `R = σ² I`.
struct Problem {
    ids: Vec<u64>,
    estimates: Vec<Estimate>,
    /// `(x, y, λmax(HPHᵀ))` per track.
    track_at: Vec<(f64, f64, f64)>,
    dets: Vec<(f64, f64)>,
    r_m2: f64,
    gate: f64,
}

impl Problem {
    fn new(w: &Warmed, dets: &[Detection], sigma_m: f64) -> Self {
        let lambda_max =
            |a: f64, b: f64, d: f64| 0.5 * (a + d) + (0.25 * (a - d).powi(2) + b * b).sqrt();
        Self {
            ids: w.tracks.iter().map(|t| t.id).collect(),
            estimates: w.tracks.iter().map(|t| t.estimate).collect(),
            track_at: w
                .tracks
                .iter()
                .map(|t| {
                    let (x, p) = (&t.estimate.x, &t.estimate.p);
                    (x[0], x[1], lambda_max(p[(0, 0)], p[(0, 1)], p[(1, 1)]))
                })
                .collect(),
            dets: dets.iter().map(|d| (d.x_m, d.y_m)).collect(),
            r_m2: sigma_m * sigma_m,
            gate: w.cfg.gate,
        }
    }

    /// `(d², d² + ln det S)` of track `i` and detection `j` (`S = HPHᵀ + σ² I`), with the 2×2
    /// inverse written out as the tracker does; `None` when `S` is not positive-definite.
    #[inline(always)]
    fn cost(&self, i: usize, j: usize) -> Option<(f64, f64)> {
        let e = &self.estimates[i];
        let (x, y) = self.dets[j];
        let (nx, ny) = (x - e.x[0], y - e.x[1]);
        let a = e.p[(0, 0)] + self.r_m2;
        let b = e.p[(0, 1)];
        let d = e.p[(1, 1)] + self.r_m2;
        let det = a * d - b * b;
        if !(det > 0.0 && a > 0.0) {
            return None;
        }
        let d2 = (d * nx * nx - 2.0 * b * nx * ny + a * ny * ny) / det;
        Some((d2, d2 + det.ln()))
    }

    fn brute(&self, assoc: &mut Associator) -> usize {
        self.brute_by(assoc, AssignmentMethod::Greedy)
    }

    fn brute_by(&self, assoc: &mut Associator, method: AssignmentMethod) -> usize {
        assoc
            .assign(
                method,
                self.ids.len(),
                |i| self.ids[i],
                self.dets.len(),
                self.gate,
                |i, j| self.cost(i, j),
            )
            .len()
    }

    fn spatial(&self, assoc: &mut Associator) -> usize {
        assoc
            .assign_spatial(
                AssignmentMethod::Greedy,
                self.ids.len(),
                |i| self.ids[i],
                |i| self.track_at[i],
                self.dets.len(),
                |j| self.dets[j],
                self.r_m2,
                self.gate,
                |i, j| self.cost(i, j),
            )
            .len()
    }
}

fn bench_association(c: &mut Criterion) {
    let mut group = c.benchmark_group("association");
    short(&mut group);
    group.sample_size(30);
    for n in [32usize, 512] {
        let w = Warmed::new(n);
        let (radar_sigma_m, lidar_sigma_m) = (w.cfg.sensors[0].sigma_m, w.cfg.sensors[1].sigma_m);
        for (sensor, dets, sigma_m) in [
            ("lidar", &w.lidar, lidar_sigma_m),
            ("radar", &w.radar, radar_sigma_m),
        ] {
            let p = Problem::new(&w, dets, sigma_m);
            let mut assoc = Associator::with_capacity(n, dets.len());
            // Spatial gating must find exactly the brute-force assignments.
            p.brute(&mut assoc);
            let want = assoc.assignments().to_vec();
            p.spatial(&mut assoc);
            assert_eq!(assoc.assignments(), &want[..], "{sensor} {n}");
            assert_eq!(want.len(), n, "{sensor} {n}: every track assigned");
            let size = format!("{n}x{}", dets.len());
            group.bench_function(BenchmarkId::new(format!("brute/{sensor}"), &size), |b| {
                b.iter(|| black_box(p.brute(&mut assoc)));
            });
            group.bench_function(BenchmarkId::new(format!("spatial/{sensor}"), &size), |b| {
                b.iter(|| black_box(p.spatial(&mut assoc)));
            });
        }
    }
    group.finish();
}

/// Greedy against optimal assignment on a dense scene: 50 converged tracks and 60 detections
/// (one per target and 10 clutter points spread over the scene), brute-force gating as the
/// tracker uses below `spatial_min_pairs`. The radar batch (gates about 50 m wide) makes one
/// large component; the LiDAR batch many small ones.
fn bench_gnn(c: &mut Criterion) {
    let mut group = c.benchmark_group("gnn");
    short(&mut group);
    group.sample_size(30);
    let (n, clutter) = (50usize, 10usize);
    let w = Warmed::new(n);
    let (radar_sigma_m, lidar_sigma_m) = (w.cfg.sensors[0].sigma_m, w.cfg.sensors[1].sigma_m);
    // Clutter uniform over the tracks' bounding box.
    let (mut lo, mut hi) = ((f64::MAX, f64::MAX), (f64::MIN, f64::MIN));
    for t in &w.tracks {
        let (x, y) = (t.estimate.x[0], t.estimate.x[1]);
        (lo, hi) = ((lo.0.min(x), lo.1.min(y)), (hi.0.max(x), hi.1.max(y)));
    }
    let mut rng = roadfuse_fusion::synthetic::SplitMix64::new(15);
    let mut with_clutter = |dets: &[Detection]| {
        let mut d = dets.to_vec();
        for _ in 0..clutter {
            d.push(Detection::at(
                lo.0 + (hi.0 - lo.0) * rng.uniform(),
                lo.1 + (hi.1 - lo.1) * rng.uniform(),
            ));
        }
        d
    };
    let (radar, lidar) = (with_clutter(&w.radar), with_clutter(&w.lidar));
    for (sensor, dets, sigma_m) in [
        ("lidar", &lidar, lidar_sigma_m),
        ("radar", &radar, radar_sigma_m),
    ] {
        let p = Problem::new(&w, dets, sigma_m);
        let mut assoc = Associator::with_capacity(n, dets.len());
        let size = format!("{n}x{}", dets.len());
        for method in [AssignmentMethod::Greedy, AssignmentMethod::Optimal] {
            p.brute_by(&mut assoc, method);
            let a = assoc.assignments();
            eprintln!(
                "gnn/{}/{sensor}/{size}: {} pairs, total cost {:.3}",
                method.name(),
                a.len(),
                a.iter().map(|a| a.cost).sum::<f64>()
            );
            group.bench_function(
                BenchmarkId::new(format!("{}/{sensor}", method.name()), &size),
                |b| {
                    b.iter(|| black_box(p.brute_by(&mut assoc, method)));
                },
            );
        }
    }
    group.finish();
}

fn bench_frames(c: &mut Criterion) {
    let w = Warmed::new(256);
    let mut group = c.benchmark_group("frames");
    short(&mut group);
    let mut det_slot = Box::<DetectionFrame>::new_uninit();
    for k in [32usize, 128] {
        let dets = &w.radar[..k];
        let frame = DetectionFrame::init_in_place(&mut det_slot, 1, 0, 0);
        for d in dets {
            frame.push(*d).expect("valid detection, room in the frame");
        }
        let mut sequence = 0u64;
        group.bench_function(BenchmarkId::new("detection_frame", k), |b| {
            b.iter(|| {
                sequence += 1;
                let frame = DetectionFrame::init_in_place(&mut det_slot, 1, sequence, black_box(0));
                for d in dets {
                    let _ = frame.push(black_box(*d));
                }
                black_box(frame.header.count)
            });
        });
    }
    let mut track_slot: Box<MaybeUninit<TrackFrame>> = Box::new_uninit();
    for k in [32usize, 256] {
        let tracks = &w.tracks[..k];
        let frame = TrackFrame::init_in_place(&mut track_slot, 0, 0);
        for t in tracks {
            frame
                .push(t.to_wire())
                .expect("valid track, room in the frame");
        }
        let mut step = 0u64;
        group.bench_function(BenchmarkId::new("track_frame", k), |b| {
            b.iter(|| {
                step += 1;
                let frame = TrackFrame::init_in_place(&mut track_slot, step, black_box(0));
                for t in tracks {
                    let _ = frame.push(black_box(t).to_wire());
                }
                black_box(frame.header.count)
            });
        });
    }
    group.finish();
}

criterion_group!(
    benches,
    bench_ekf,
    bench_association,
    bench_gnn,
    bench_frames
);
criterion_main!(benches);
