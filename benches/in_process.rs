//! Where the time goes in the offline path a researcher runs (`roadfuse eval`, `tune`,
//! `report`): a criterion bench spanning `roadfuse-data`, `roadfuse-pipeline`,
//! `roadfuse-runtime` and `roadfuse-experiment`, which no single crate can own.
//!
//! One small simulated dataset (one evaluation run of the default simulator, seed 11) is
//! generated once per bench process into the target's tmp folder (the test kit's shared
//! datasets), then:
//!
//! - `recording`: converting the run's recordings into sensor frames, as the drivers do:
//!   `radar_frames` (WGS84 → ENU with the simulator's true θ) and `cv_frames` (confidence filter,
//!   pose interpolation, body → ENU), each reading its CSV files from disk;
//! - `pipeline`: the in-process pipeline (`run_in_process`: one driver thread per sensor and
//!   the tracker node over crossbeam channels, writing the track log to memory) of that run with
//!   the bundled `full` SEKF and AEKF configurations;
//! - `score`: reading the track log back (`tracks_by_step`) and one whole experiment job
//!   (`Experiment::run_job`: the pipeline, the read-back, and the sticky evaluator on every
//!   segment), for SEKF; the job minus `pipeline/sekf` is what scoring costs.
//!
//! Throughput is in elements: sensor frames for `recording`, `pipeline` and `run_job`, track
//! log rows for `tracks_by_step`. Every group takes 10 samples over a few seconds (flat
//! sampling for the whole-run measurements, each of which takes tens of milliseconds or more);
//! the whole file runs in under a minute on a 2-core machine.
//!
//! Run: `cargo bench --bench in_process` (one group: `cargo bench --bench in_process -- pipeline`).

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::time::Duration;

use criterion::{
    BatchSize, BenchmarkGroup, Criterion, SamplingMode, Throughput, criterion_group,
    criterion_main, measurement::WallTime,
};
use roadfuse_data::convert::SensorFrame;
use roadfuse_data::manifest::{Manifest, Split};
use roadfuse_data::recording::{CvOptions, cv_frames, radar_frames};
use roadfuse_data::sim::SimConfig;
use roadfuse_data::transform::RadarCalibration;
use roadfuse_experiment::{Experiment, Job, Variant, tracks_by_step};
use roadfuse_fusion::config::{Method, SensorSpec};
use roadfuse_pipeline::{PublishOptions, SensorStream, run_in_process};
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::scheduler::SchedulerConfig;
use roadfuse_testkit::dataset::{Spec, shared};

/// The dataset: one evaluation run, no calibration run.
const SPEC: Spec = Spec::new(1, 0, 11);
/// The bundled tune benchmarked.
const TUNE: &str = "full";

/// The dataset, its one run, the configuration and the run's frames, prepared once.
struct Fixture {
    dataset: PathBuf,
    run: String,
    theta: RadarCalibration,
    loaded: ConfigSet,
    radar: SensorSpec,
    lidar: SensorSpec,
    radar_frames: Vec<SensorFrame>,
    lidar_frames: Vec<SensorFrame>,
}

impl Fixture {
    fn new() -> Self {
        let dataset = shared(Path::new(env!("CARGO_TARGET_TMPDIR")), SPEC);
        let manifest = Manifest::load(&dataset).expect("the simulated manifest");
        let run = manifest.runs.first().expect("one run").name.clone();
        let loaded = ConfigSet::load(None).expect("the bundled configuration");
        let sensor = |group: &str| {
            loaded
                .sensors
                .sensor
                .iter()
                .find(|s| s.group == group)
                .cloned()
                .expect("the bundled sensors have a radar and a lidar")
        };
        let (radar, lidar) = (sensor("radar"), sensor("lidar"));
        let theta = SimConfig::default().true_calibration;
        let (radar_frames, _) = radar_frames(&dataset, &run, theta, radar.id).expect("radar");
        let (lidar_frames, _) =
            cv_frames(&dataset, &run, &CvOptions::default(), lidar.id).expect("CV bridge");
        Self {
            dataset,
            run,
            theta,
            loaded,
            radar,
            lidar,
            radar_frames,
            lidar_frames,
        }
    }

    /// Both sensors' frames in one run.
    fn frames(&self) -> u64 {
        (self.radar_frames.len() + self.lidar_frames.len()) as u64
    }

    /// The two streams `run_in_process` takes (as the experiment engine builds them).
    fn streams(&self) -> Vec<SensorStream> {
        vec![
            SensorStream {
                sensor_id: self.radar.id,
                name: self.radar.name.clone(),
                frames: self.radar_frames.clone(),
            },
            SensorStream {
                sensor_id: self.lidar.id,
                name: self.lidar.name.clone(),
                frames: self.lidar_frames.clone(),
            },
        ]
    }

    /// The run through the in-process pipeline with `method`: its track log.
    fn pipeline(&self, method: Method, streams: Vec<SensorStream>) -> Vec<u8> {
        let cfg = self.loaded.resolve(method, TUNE).expect("a bundled method");
        let mut log = Vec::new();
        let (report, _) = run_in_process(
            cfg,
            SchedulerConfig::default(),
            streams,
            PublishOptions::default(),
            &mut log,
            &|| false,
        )
        .expect("the in-process pipeline");
        assert!(!report.interrupted, "nothing stops the run");
        log
    }
}

/// Ten samples, a short warm-up and a few seconds of measurement.
fn short(group: &mut BenchmarkGroup<'_, WallTime>) {
    group.sample_size(10);
    group.warm_up_time(Duration::from_millis(500));
    group.measurement_time(Duration::from_secs(3));
}

fn bench(c: &mut Criterion) {
    let fx = Fixture::new();

    let mut group = c.benchmark_group("recording");
    short(&mut group);
    group.throughput(Throughput::Elements(fx.radar_frames.len() as u64));
    group.bench_function("radar_frames", |b| {
        b.iter(|| {
            radar_frames(
                black_box(&fx.dataset),
                &fx.run,
                black_box(fx.theta),
                fx.radar.id,
            )
            .expect("radar")
        });
    });
    group.throughput(Throughput::Elements(fx.lidar_frames.len() as u64));
    group.bench_function("cv_frames", |b| {
        b.iter(|| {
            cv_frames(
                black_box(&fx.dataset),
                &fx.run,
                &CvOptions::default(),
                fx.lidar.id,
            )
            .expect("CV bridge")
        });
    });
    group.finish();

    // A run takes tens of milliseconds or more: the same few iterations in every sample.
    let mut group = c.benchmark_group("pipeline");
    short(&mut group);
    group.sampling_mode(SamplingMode::Flat);
    group.throughput(Throughput::Elements(fx.frames()));
    for method in [Method::Sekf, Method::Aekf] {
        group.bench_function(method.name(), |b| {
            b.iter_batched(
                || fx.streams(),
                |streams| fx.pipeline(method, streams),
                BatchSize::PerIteration,
            );
        });
    }
    group.finish();

    let log = fx.pipeline(Method::Sekf, fx.streams());
    let rows = log
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        .saturating_sub(1);
    let experiment = Experiment::load(
        &fx.dataset,
        fx.loaded.clone(),
        &[Split::Evaluation],
        ([("radar".to_owned(), fx.theta)].into_iter().collect(), None),
    )
    .expect("the experiment's dataset");
    let job = Job {
        run: 0,
        cfg: experiment.config(Method::Sekf, TUNE).expect("SEKF"),
        variant: Variant::default(),
    };
    let mut group = c.benchmark_group("score");
    short(&mut group);
    group.sampling_mode(SamplingMode::Flat);
    group.throughput(Throughput::Elements(rows as u64));
    group.bench_function("tracks_by_step", |b| {
        b.iter(|| tracks_by_step(black_box(&log)).expect("the tracker's own log"));
    });
    // A job is a pipeline run and its scoring: ten of them need more than three seconds.
    group.measurement_time(Duration::from_secs(5));
    group.throughput(Throughput::Elements(fx.frames()));
    group.bench_function("run_job/sekf", |b| {
        b.iter(|| {
            experiment
                .run_job(black_box(&job), false, &|| false)
                .expect("one job")
        });
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
