//! The experiment engine called directly, on a small simulated dataset generated once for this
//! test binary (3 runs: 1 calibration, 2 evaluation): the evaluation's shape against the
//! manifest, the stop and progress hooks, the grid search's choice against independently
//! evaluated points, the report's files, the replay and demo scores, and the whole-scene scores
//! against the simulator's ground truth (its frame, its bookkeeping, its absence).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

use roadfuse_data::convert::reference_at;
use roadfuse_data::manifest::{Manifest, SegmentKind, Split};
use roadfuse_experiment::eval::evaluate;
use roadfuse_experiment::replay::Replay;
use roadfuse_experiment::report::{ReportOptions, Section};
use roadfuse_experiment::tune::{
    Grid, Objective, Search, TuneOptions, TuneResult, compare, grid_search, method_table, search,
};
use roadfuse_experiment::{
    DatasetOptions, Experiment, ExperimentError, Hooks, Job, Perturb, Progress, ScoringOptions,
    Variant, demo, read_calibration, report,
};
use roadfuse_fusion::config::{Method, MethodParams, MethodsFile};
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_testkit::dataset::{Spec, private_copy, shared};

/// The tune the tests run (tuned on the default simulated dataset; present for every method).
const TUNE: &str = "sim";

fn dataset() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| shared(Path::new(env!("CARGO_TARGET_TMPDIR")), Spec::new(3, 1, 3)))
}

fn options() -> DatasetOptions {
    DatasetOptions {
        dataset: dataset().to_path_buf(),
        calibration: None,
        scoring: ScoringOptions::default(),
    }
}

fn open(loaded: ConfigSet, splits: &[Split]) -> Experiment {
    options().open(loaded, splits).expect("dataset opens")
}

/// Both splits with the compiled-in configuration, loaded once.
fn experiment() -> &'static Experiment {
    static EXP: OnceLock<Experiment> = OnceLock::new();
    EXP.get_or_init(|| {
        open(
            ConfigSet::load(None).expect("bundled configuration"),
            &[Split::Calibration, Split::Evaluation],
        )
    })
}

/// The segments of the evaluation split per kind, from the manifest.
fn manifest_segments(kind: Option<SegmentKind>) -> usize {
    let m = Manifest::load(dataset()).expect("manifest");
    m.runs
        .iter()
        .filter(|r| r.split == Split::Evaluation)
        .flat_map(|r| &r.segments)
        .filter(|s| kind.is_none_or(|k| s.kind == k))
        .count()
}

/// One job per method and evaluation run.
fn jobs(exp: &Experiment) -> Vec<Job> {
    let mut jobs = Vec::new();
    for m in Method::ALL {
        let cfg = exp.config(m, TUNE).expect("tune resolves");
        for run in exp.runs_of(Split::Evaluation) {
            jobs.push(Job {
                run,
                cfg: cfg.clone(),
                variant: Variant::default(),
            });
        }
    }
    jobs
}

#[test]
fn eval_of_every_method_counts_the_manifests_segments() {
    let exp = experiment();
    let results =
        evaluate(exp, Split::Evaluation, &Method::ALL, TUNE, &Hooks::none()).expect("eval runs");
    let names: Vec<&str> = results.iter().map(|r| r.method.as_str()).collect();
    assert_eq!(names, ["lidar", "radar", "sekf", "aekf"]);
    let total = manifest_segments(None);
    assert!(total >= 2, "two evaluation runs have segments");
    for r in &results {
        assert_eq!(r.tune, TUNE);
        assert_eq!(r.overall.segments, total, "{}", r.method);
        for (kind, name) in [
            (SegmentKind::Approach, "approach"),
            (SegmentKind::Depart, "depart"),
        ] {
            assert_eq!(
                r.by_segment[name].segments,
                manifest_segments(Some(kind)),
                "{} {name}",
                r.method
            );
        }
        assert!(r.overall.pooled.samples > 0, "{}: samples scored", r.method);
    }
}

#[test]
fn a_stop_raised_before_the_start_interrupts_the_run() {
    let exp = experiment();
    let finished = AtomicUsize::new(0);
    let progress = |p: Progress<'_>| {
        if let Progress::Jobs { done, .. } = p {
            finished.fetch_max(done, Ordering::Relaxed);
        }
    };
    let hooks = Hooks {
        stop: &|| true,
        progress: &progress,
    };
    let e = evaluate(exp, Split::Evaluation, &Method::ALL, TUNE, &hooks).expect_err("stopped");
    assert!(matches!(e, ExperimentError::Interrupted), "{e:?}");
    assert_eq!(e.to_string(), "interrupted");
    assert_eq!(finished.load(Ordering::Relaxed), 0, "no job ran");
}

#[test]
fn a_stop_raised_after_n_jobs_ends_the_batch_there() {
    let exp = experiment();
    let jobs = jobs(exp);
    const N: usize = 3;
    assert!(jobs.len() > N);
    let done = AtomicUsize::new(0);
    let progress = |p: Progress<'_>| {
        if let Progress::Jobs { done: d, .. } = p {
            done.store(d, Ordering::Relaxed);
        }
    };
    let stop = || done.load(Ordering::Relaxed) >= N;
    let hooks = Hooks {
        stop: &stop,
        progress: &progress,
    };
    // One worker: the jobs run one after the other, so exactly N finish before the stop.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("pool");
    let e = pool
        .install(|| exp.run_jobs("stop", &jobs, &hooks))
        .expect_err("stopped");
    assert!(matches!(e, ExperimentError::Interrupted), "{e:?}");
    assert_eq!(done.load(Ordering::Relaxed), N);
}

#[test]
fn progress_counts_rise_by_one_to_the_total() {
    let exp = experiment();
    let jobs = jobs(exp);
    let seen = Mutex::new(Vec::new());
    let progress = |p: Progress<'_>| {
        if let Progress::Jobs { what, done, total } = p {
            seen.lock()
                .expect("lock")
                .push((what.to_owned(), done, total));
        }
    };
    let hooks = Hooks {
        stop: &|| false,
        progress: &progress,
    };
    let out = exp.run_jobs("batch", &jobs, &hooks).expect("runs");
    assert_eq!(out.len(), jobs.len());
    let seen = seen.into_inner().expect("lock");
    let expected: Vec<_> = (0..=jobs.len())
        .map(|d| ("batch".to_owned(), d, jobs.len()))
        .collect();
    assert_eq!(seen, expected);
}

#[test]
fn grid_search_picks_the_point_with_the_lower_rmse() {
    let exp = experiment();
    let grid = Grid {
        gate: vec![28.0],
        sigma_a_mps2: vec![4.5],
        sigma_yaw_rate_radps: vec![0.45],
        sigma_radar_m: vec![4.0],
        sigma_lidar_m: vec![0.3, 6.0],
        // Every point is eligible: the lower RMSE wins.
        match_tolerance: 1.0,
    };
    let result = grid_search(exp, Method::Lidar, &grid, None, &Hooks::none()).expect("grid search");
    assert_eq!(result.scored.len(), 2);
    assert_eq!(result.runs, exp.runs_of(Split::Calibration).len());
    // Each point on its own, as a tune of the configuration, through the evaluation path.
    let rmse_of = |sigma_lidar_m: f64| {
        let mut loaded = ConfigSet::load(None).expect("bundled configuration");
        let params = MethodParams {
            gate: 28.0,
            sigma_a_mps2: 4.5,
            sigma_yaw_rate_radps: 0.45,
            sigma_radar_m: None,
            sigma_lidar_m: Some(sigma_lidar_m),
            source: None,
            motion: Default::default(),
            estimator: Default::default(),
            sigma_m: Default::default(),
            groups: None,
        };
        loaded
            .methods
            .tune
            .entry("point".into())
            .or_default()
            .insert("lidar".into(), params.clone());
        let exp = open(loaded, &[Split::Calibration]);
        let r = evaluate(
            &exp,
            Split::Calibration,
            &[Method::Lidar],
            "point",
            &Hooks::none(),
        )
        .expect("eval");
        (r[0].overall.rmse_mean_m, params)
    };
    let (a, b) = (rmse_of(0.3), rmse_of(6.0));
    assert_ne!(a.0, b.0, "the two points must score differently");
    let (best, worst) = if a.0 < b.0 { (a, b) } else { (b, a) };
    assert_eq!(result.scored[0].params, best.1);
    assert_eq!(result.scored[0].rmse_m, best.0);
    assert_eq!(result.scored[1].rmse_m, worst.0);
    // The written table loads and carries the winner.
    let table = method_table(&result, "picked", dataset()).expect("table");
    let file = MethodsFile::from_toml(&table, "test").expect("loads");
    let p = &file.tune["picked"]["lidar"];
    assert_eq!(p.sigma_lidar_m, best.1.sigma_lidar_m);
}

#[test]
fn the_report_writes_markdown_json_and_figures() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("experiment-engine-report");
    let _ = std::fs::remove_dir_all(&out);
    let opts = ReportOptions {
        config_dir: None,
        data: options(),
        out: out.clone(),
        sections: vec![Section::Eval],
        tunes: vec![TUNE.into(), "sim_1hz".into()],
    };
    let stages = Mutex::new(Vec::new());
    let progress = |p: Progress<'_>| {
        if let Progress::Stage { name, .. } = p {
            stages.lock().expect("lock").push(name.to_owned());
        }
    };
    let hooks = Hooks {
        stop: &|| false,
        progress: &progress,
    };
    let done = report::write(&opts, &hooks).expect("report");
    assert_eq!(done.path, out.join("report.md"));
    assert_eq!(
        stages.into_inner().expect("lock"),
        [
            "calibration",
            "tune",
            "eval",
            "ablate rate + motion",
            "ablate occlusion"
        ]
    );
    let md = std::fs::read_to_string(&done.path).expect("report.md");
    for needle in [
        "## Overall",
        "## By segment",
        "error_clouds.png",
        "birdseye.png",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}");
    }
    let eval: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).expect("eval.json"))
            .expect("JSON");
    let methods: Vec<&str> = eval
        .as_array()
        .expect("rows")
        .iter()
        .filter_map(|r| r["method"].as_str())
        .collect();
    assert_eq!(methods, ["lidar", "radar", "sekf", "aekf"]);
    let timing: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("timing.json")).expect("timing.json"))
            .expect("JSON");
    assert_eq!(timing["stages"].as_array().map(Vec::len), Some(5));
    for f in ["error_clouds.png", "birdseye.png"] {
        let bytes = std::fs::read(out.join(f)).expect("figure");
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{f} is a PNG");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn replay_scores_every_method_over_the_evaluation_segments() {
    let loaded = ConfigSet::load(None).expect("bundled configuration");
    let replay = Replay::prepare(&loaded, dataset(), None, None).expect("prepares");
    assert_eq!(replay.runs(), 2);
    let rows = replay.run(&loaded, TUNE, &Hooks::none()).expect("replays");
    let methods: Vec<Method> = rows.iter().map(|r| r.method).collect();
    assert_eq!(methods, Method::ALL);
    for r in &rows {
        assert_eq!(r.segments, manifest_segments(None), "{:?}", r.method);
        assert!((0.0..=1.0).contains(&r.match_rate_mean));
    }
    let stopped = Hooks {
        stop: &|| true,
        progress: &|_| {},
    };
    let e = replay.run(&loaded, TUNE, &stopped).expect_err("stopped");
    assert!(matches!(e, ExperimentError::Interrupted), "{e:?}");
    let e = Replay::prepare(&loaded, dataset(), Some("nope"), None).expect_err("no such run");
    assert!(e.to_string().contains("no run \"nope\""), "{e}");
}

#[test]
fn the_demo_scores_every_target_after_the_warm_up() {
    let loaded = ConfigSet::load(None).expect("bundled configuration");
    let opts = demo::DemoOptions {
        targets: 4,
        steps: 60,
        seed: 1,
        tune: "full".into(),
    };
    let mut rows = Vec::new();
    demo::run(&loaded, &opts, &mut |m, r| rows.push((m, r.cloned()))).expect("demo runs");
    assert_eq!(rows.iter().map(|r| r.0).collect::<Vec<_>>(), Method::ALL);
    for (m, r) in rows {
        let r = r.unwrap_or_else(|| panic!("{m:?} has a full tune"));
        // Every target at every step from the warm-up on.
        assert_eq!(r.score.samples, 4 * (60 - demo::WARM_UP_STEPS), "{m:?}");
        assert!(r.score.matched <= r.score.samples);
        assert_eq!(r.confirmed, r.tracks.len());
    }
}

#[test]
fn a_missing_calibration_file_names_the_file() {
    let p = dataset().join("no-such-calibration.toml");
    let e = read_calibration(&p).expect_err("missing");
    assert!(matches!(e, ExperimentError::Io { .. }), "{e:?}");
    assert_eq!(e.to_string(), format!("reading {}", p.display()));
}

#[test]
fn the_ground_truth_is_in_the_frame_of_the_reference_and_the_tracks() {
    // The target (role 1) in truth/<run>/vehicles.csv against the reference the target metric
    // uses (its GNSS, σ = 0.02 m, through the site's ENU frame): a frame or time mismatch would
    // be metres off; the same frame leaves only the GNSS noise. The simulator drives the target
    // once per segment (depart, then approach), each pass a vehicle of its own.
    let exp = experiment();
    for run in &exp.runs {
        let truth = run
            .truth
            .as_ref()
            .expect("the simulator writes ground truth");
        let targets: Vec<_> = truth.with_role(1).collect();
        assert_eq!(
            targets.len(),
            run.segments.len(),
            "{}: one target vehicle per segment",
            run.name
        );
        let (mut n, mut sq, mut worst) = (0usize, 0.0, 0.0f64);
        for s in targets.iter().flat_map(|t| &t.samples) {
            if let Some((e, nn)) = reference_at(&run.reference, s.t_ns, 100_000_000) {
                let d = (e - s.east_m).hypot(nn - s.north_m);
                n += 1;
                sq += d * d;
                worst = worst.max(d);
            }
        }
        let rms = (sq / n as f64).sqrt();
        assert!(n > 100, "{}: {n} samples compared", run.name);
        assert!(
            rms < 0.05 && worst < 0.2,
            "{}: rms {rms} m, worst {worst} m",
            run.name
        );
    }
}

#[test]
fn scene_scores_add_up_and_cover_the_targets_steps() {
    let exp = experiment();
    let results = evaluate(
        exp,
        Split::Evaluation,
        &[Method::Lidar, Method::Aekf],
        TUNE,
        &Hooks::none(),
    )
    .expect("eval runs");
    for r in &results {
        let scene = r.scene.expect("ground truth: scene metrics");
        let c = scene.counts;
        // One frame per scored target sample; every truth object and track accounted for.
        assert_eq!(c.frames as usize, r.overall.pooled.samples, "{}", r.method);
        assert_eq!(c.matched + c.misses, c.truth, "{}", r.method);
        assert_eq!(c.matched + c.false_positives, c.tracks, "{}", r.method);
        assert!(
            c.truth > c.frames,
            "{}: more than one vehicle per frame",
            r.method
        );
        assert!(c.idtp <= c.truth.min(c.tracks));
        let mota = 1.0 - (c.misses + c.false_positives + c.id_switches) as f64 / c.truth as f64;
        assert!(
            (scene.mota - mota).abs() < 1e-12,
            "{} against {mota}",
            scene.mota
        );
        assert!(scene.motp_m <= exp.scene.match_threshold_m);
        // The approach and depart sums are the overall sums.
        let mut parts = roadfuse_eval::SceneCounts::default();
        for m in r.scene_by_segment.values() {
            parts.merge(&m.expect("scored").counts);
        }
        assert_eq!(parts.frames, c.frames);
        assert_eq!((parts.truth, parts.idtp), (c.truth, c.idtp));
    }
}

#[test]
fn a_dataset_without_ground_truth_has_no_scene_scores_and_the_same_target_scores() {
    let exp = experiment();
    let with = evaluate(
        exp,
        Split::Evaluation,
        &[Method::Aekf],
        TUNE,
        &Hooks::none(),
    )
    .expect("eval runs");
    let copy = private_copy(
        dataset(),
        &Path::new(env!("CARGO_TARGET_TMPDIR")).join("experiment-engine-no-truth"),
    );
    let truth_dir = copy.join("truth");
    for e in std::fs::read_dir(&truth_dir).expect("truth/") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            std::fs::remove_file(p.join("vehicles.csv")).expect("remove vehicles.csv");
        }
    }
    let opts = DatasetOptions {
        dataset: copy.clone(),
        ..options()
    };
    let load = |opts: &DatasetOptions| {
        opts.open(
            ConfigSet::load(None).expect("bundled configuration"),
            &[Split::Evaluation],
        )
    };
    let bare = load(&opts).expect("opens without ground truth");
    let without = evaluate(
        &bare,
        Split::Evaluation,
        &[Method::Aekf],
        TUNE,
        &Hooks::none(),
    )
    .expect("eval runs");
    assert!(without[0].scene.is_none());
    assert!(without[0].scene_by_segment.values().all(Option::is_none));
    assert_eq!(without[0].overall, with[0].overall);
    let json = serde_json::to_value(&without[0]).expect("JSON");
    assert!(json["scene"].is_null(), "{json}");

    // A bad truth row is an error naming the file and the line.
    let run = exp.runs_of(Split::Evaluation)[0];
    let name = &exp.runs[run].name;
    let vehicles = truth_dir.join(name).join("vehicles.csv");
    std::fs::write(
        &vehicles,
        "t_ns,vehicle_id,role,east_m,north_m\n0,1,0,0,0\n100,1,0,NaN,0\n",
    )
    .expect("write");
    let e = load(&opts).err().expect("a NaN is refused");
    let chain = format!(
        "{e}: {}",
        std::error::Error::source(&e).map_or(String::new(), |s| s.to_string())
    );
    assert!(
        chain.contains("vehicles.csv") && chain.contains("line 3"),
        "{chain}"
    );
    let _ = std::fs::remove_dir_all(&copy);
}

/// A small grid for the search tests: 3 × 1 × 1 × 3 = 9 points of the LiDAR-only method
/// (σ_r unused).
fn small_grid() -> Grid {
    Grid {
        gate: vec![9.0, 28.0, 60.0],
        sigma_a_mps2: vec![4.5],
        sigma_yaw_rate_radps: vec![0.45],
        sigma_radar_m: vec![4.0],
        sigma_lidar_m: vec![0.2, 0.8, 4.0],
        match_tolerance: 0.01,
    }
}

fn tuned(grid: &Grid, objective: Objective, search_kind: Search) -> TuneResult {
    let opts = TuneOptions {
        objective,
        search: search_kind,
        ..TuneOptions::default()
    };
    search(experiment(), Method::Lidar, grid, &opts, &Hooks::none()).expect("search runs")
}

/// The grid point of `r` with these parameters.
fn find<'a>(r: &'a TuneResult, p: &MethodParams) -> Option<&'a roadfuse_experiment::tune::Scored> {
    r.scored.iter().find(|s| &s.params == p)
}

#[test]
fn cheaper_searches_score_grid_points_as_the_grid_does_and_say_where_they_rank() {
    let grid = small_grid();
    let full = tuned(&grid, Objective::Rmse, Search::Grid);
    assert_eq!((full.grid_points, full.scored.len()), (9, 9));
    // The grid's winner under the default objective, found independently of its sort.
    let best_match = full.scored.iter().map(|s| s.match_rate).fold(0.0, f64::max);
    let want = full
        .scored
        .iter()
        .filter(|s| s.match_rate >= best_match - grid.match_tolerance)
        .min_by(|a, b| a.rmse_m.total_cmp(&b.rmse_m))
        .expect("an eligible point");
    assert_eq!(full.scored[0].params, want.params);

    let random = Search::Random {
        samples: 4,
        seed: 11,
    };
    let r = tuned(&grid, Objective::Rmse, random);
    assert_eq!(r.scored.len(), 4, "four distinct points");
    for s in &r.scored {
        let g = find(&full, &s.params).expect("a grid point");
        assert_eq!((s.rmse_m, s.match_rate), (g.rmse_m, g.match_rate));
    }
    let again = tuned(&grid, Objective::Rmse, random);
    let params = |r: &TuneResult| {
        r.scored
            .iter()
            .map(|s| s.params.clone())
            .collect::<Vec<_>>()
    };
    assert_eq!(params(&again), params(&r), "the seed decides the sample");
    let c = compare(&r, &full).expect("comparable");
    let rank = full
        .scored
        .iter()
        .position(|s| s.params == r.scored[0].params)
        .expect("in the grid")
        + 1;
    assert_eq!(
        (c.grid_rank, c.evaluations, c.grid_evaluations),
        (rank, 4, 9)
    );

    // Coordinate descent: at most the grid, and its winner is a local optimum of the grid
    // along every axis it varied (gate, σ_l) under the objective.
    let cd = tuned(&grid, Objective::Rmse, Search::Coordinate);
    assert!(
        cd.scored.len() <= 9 && cd.scored.len() >= 5,
        "{}",
        cd.scored.len()
    );
    let w = &cd.scored[0].params;
    for s in &cd.scored {
        let g = find(&full, &s.params).expect("a grid point");
        assert_eq!(s.rmse_m, g.rmse_m);
    }
    let line: Vec<_> = full
        .scored
        .iter()
        .filter(|s| s.params.gate == w.gate || s.params.sigma_lidar_m == w.sigma_lidar_m)
        .collect();
    assert_eq!(line.len(), 5, "the winner's two grid lines");
    for s in &line {
        assert!(
            cd.scored.iter().any(|c| c.params == s.params),
            "coordinate descent scored every point on its winner's lines"
        );
    }
}

#[test]
fn a_scene_objective_picks_the_best_scene_figure() {
    let grid = small_grid();
    let r = tuned(&grid, Objective::Mota, Search::Grid);
    let mota = |s: &roadfuse_experiment::tune::Scored| s.scene.expect("ground truth").mota;
    let best = r.scored.iter().map(mota).fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(mota(&r.scored[0]), best);
    assert!(r.criterion.contains("MOTA"), "{}", r.criterion);
    let g = tuned(&grid, Objective::Gospa, Search::Grid);
    let gospa = |s: &roadfuse_experiment::tune::Scored| s.scene.expect("truth").gospa_mean_m;
    let least = g.scored.iter().map(gospa).fold(f64::INFINITY, f64::min);
    assert_eq!(gospa(&g.scored[0]), least);
}

#[test]
fn a_perturbation_moves_every_detection_within_its_amplitude_and_is_seeded() {
    let exp = experiment();
    let p = Perturb {
        amplitude_m: 0.001,
        seed: 3,
    };
    let stream = &exp.runs[0].streams[0];
    let mut a = stream.frames.clone();
    p.apply(&mut a, 0);
    let mut b = stream.frames.clone();
    p.apply(&mut b, 0);
    let mut moved = 0usize;
    for ((f, g), h) in stream.frames.iter().zip(&a).zip(&b) {
        for ((d, e), x) in f.detections.iter().zip(&g.detections).zip(&h.detections) {
            let (dx, dy) = (e.x_m - d.x_m, e.y_m - d.y_m);
            assert!(dx.abs() <= 0.001 + 1e-9 && dy.abs() <= 0.001 + 1e-9);
            assert_eq!(
                (e.x_m, e.y_m),
                (x.x_m, x.y_m),
                "the same seed, the same offsets"
            );
            moved += usize::from(dx != 0.0 && dy != 0.0);
        }
    }
    let total: usize = stream.frames.iter().map(|f| f.detections.len()).sum();
    assert!(total > 100 && moved == total, "{moved} of {total} moved");
    // Through a job: the variant changes the input, so the figures may move, but it runs.
    let cfg = exp.config(Method::Aekf, TUNE).expect("tune");
    let job = Job {
        run: 0,
        cfg,
        variant: Variant {
            perturb: Some(p),
            ..Variant::default()
        },
    };
    let out = exp.run_job(&job, false, &|| false).expect("runs");
    assert_eq!(out.segments.len(), exp.runs[0].segments.len());
}
