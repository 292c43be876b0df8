//! Recovery of the simulator's true θ (paper, Methods, "Temporal and Spatial Calibration"):
//! a small dataset is generated with `roadfuse_data::sim::generate`, loaded through the
//! drivers' conversions, and calibrated from the full default search space Ω.
//!
//! Run with `--nocapture` to see the recovered θ, its error, the evaluations and the wall time.
//! `calibrates_a_dataset_folder` (ignored by default) does the same on an existing dataset, by
//! default `/tmp/sim15` (`ROADFUSE_CALIB_DATASET` overrides), with the default options.

use std::path::Path;
use std::time::Instant;

use roadfuse_calib::{
    CalibError, CalibrationOptions, CalibrationResult, LoadOptions, calibrate,
    load_calibration_data,
};
use roadfuse_data::sim::{SimConfig, SimOptions, generate};
use roadfuse_data::transform::{CalibrationFile, RadarCalibration};

/// The brief's tolerances: 0.3 m in Δx and Δy, 0.5° in ψ, 20 ms in Δt.
fn assert_close(got: &RadarCalibration, truth: &RadarCalibration) {
    let (ex, ey) = (got.dx_m - truth.dx_m, got.dy_m - truth.dy_m);
    let eyaw = (got.yaw_rad - truth.yaw_rad).to_degrees();
    let edt_ms = (got.dt_ns - truth.dt_ns) as f64 / 1e6;
    assert!(ex.abs() < 0.3, "Δx error {ex:+.3} m");
    assert!(ey.abs() < 0.3, "Δy error {ey:+.3} m");
    assert!(eyaw.abs() < 0.5, "ψ error {eyaw:+.3}°");
    assert!(edt_ms.abs() < 20.0, "Δt error {edt_ms:+.1} ms");
}

fn report(what: &str, r: &CalibrationResult, truth: &RadarCalibration, secs: f64) {
    let t = &r.theta;
    println!(
        "{what}: θ = (Δx {:.3} m, Δy {:.3} m, ψ {:.3}°, Δt {:.1} ms), J = {:.4} ({:?}; DE {:.4}, Powell {:?})",
        t.dx_m,
        t.dy_m,
        t.yaw_rad.to_degrees(),
        t.dt_ns as f64 / 1e6,
        r.objective,
        r.winner,
        r.de_objective,
        r.powell_objective,
    );
    println!(
        "{what}: error (Δx {:+.3} m, Δy {:+.3} m, ψ {:+.3}°, Δt {:+.1} ms); {} evaluations, {} DE generations, {} pairs; {secs:.1} s wall",
        t.dx_m - truth.dx_m,
        t.dy_m - truth.dy_m,
        (t.yaw_rad - truth.yaw_rad).to_degrees(),
        (t.dt_ns - truth.dt_ns) as f64 / 1e6,
        r.evaluations,
        r.de_generations,
        r.evaluation.residuals.pairs,
    );
}

fn truth_of(dataset: &Path) -> RadarCalibration {
    let path = dataset.join("truth").join("calibration.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    match CalibrationFile::from_toml(&text, &path.display().to_string()) {
        Ok(f) => f.radar,
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn recovers_the_simulators_theta_from_two_calibration_runs() {
    let dir = tempfile::tempdir().expect("temporary folder");
    // The default scene, traffic and true θ. The sensor models are pinned here rather than
    // taken from the defaults, which are tuned for tracking realism and change: with the
    // radar missing most receding and stationary vehicles and a LiDAR centre biased toward
    // the CV, two runs no longer hold enough information to pin θ to these tolerances (see the
    // crate's notes); this test is about the calibration, so it fixes what it is given.
    let mut cfg = SimConfig::default();
    cfg.radar.detection_prob = 0.75;
    cfg.radar.stationary_factor = 0.35;
    cfg.radar.receding_factor = 1.0;
    cfg.lidar.sigma_m = 0.4;
    cfg.lidar.centre_bias_m = 0.0;
    let opts = SimOptions {
        runs: 2,
        calibration_runs: 2,
        seed: 1,
    };
    let t0 = Instant::now();
    if let Err(e) = generate(&cfg, dir.path(), &opts, 2, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    let t_sim = t0.elapsed().as_secs_f64();
    let truth = truth_of(dir.path());
    assert_eq!(truth, SimConfig::default().true_calibration);

    let data = match load_calibration_data(dir.path(), &LoadOptions::default()) {
        Ok(d) => d,
        Err(e) => panic!("load failed: {e}"),
    };
    assert_eq!(data.summary().len(), 2);
    // The default options: the full Ω, every LiDAR frame (a few seconds even unoptimised).
    let copts = CalibrationOptions::default();
    let t1 = Instant::now();
    let r = match calibrate(&data, &copts, &|_| {}, &|| false) {
        Ok(r) => r,
        Err(e) => panic!("calibrate failed: {e}"),
    };
    let secs = t1.elapsed().as_secs_f64();
    println!("simulated 2 runs in {t_sim:.1} s");
    report("two runs", &r, &truth, secs);
    assert!(!r.interrupted);
    assert_close(&r.theta, &truth);
    // Far better than the uncalibrated radar.
    let identity = roadfuse_calib::objective(&data, &copts, &RadarCalibration::default());
    assert!(
        r.objective < identity - 0.3,
        "J {} vs identity {identity}",
        r.objective
    );
}

#[test]
fn recovers_theta_on_the_default_datasets_calibration_split() {
    // The simulator's defaults as shipped, and the calibration split of the default dataset
    // (`roadfuse sim`: 5 calibration runs, seed 1).
    let dir = tempfile::tempdir().expect("temporary folder");
    let opts = SimOptions {
        runs: 5,
        calibration_runs: 5,
        seed: 1,
    };
    if let Err(e) = generate(&SimConfig::default(), dir.path(), &opts, 2, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    let truth = truth_of(dir.path());
    let data = match load_calibration_data(dir.path(), &LoadOptions::default()) {
        Ok(d) => d,
        Err(e) => panic!("load failed: {e}"),
    };
    let t1 = Instant::now();
    let r = match calibrate(&data, &CalibrationOptions::default(), &|_| {}, &|| false) {
        Ok(r) => r,
        Err(e) => panic!("calibrate failed: {e}"),
    };
    report("default dataset", &r, &truth, t1.elapsed().as_secs_f64());
    assert_close(&r.theta, &truth);
}

#[test]
#[ignore = "needs a dataset folder: ROADFUSE_CALIB_DATASET or /tmp/sim15"]
fn calibrates_a_dataset_folder() {
    let dir = std::env::var("ROADFUSE_CALIB_DATASET").unwrap_or_else(|_| "/tmp/sim15".to_owned());
    let dir = Path::new(&dir);
    let t0 = Instant::now();
    let data = match load_calibration_data(dir, &LoadOptions::default()) {
        Ok(d) => d,
        Err(e) => panic!("load failed: {e}"),
    };
    let t_load = t0.elapsed().as_secs_f64();
    let truth = truth_of(dir);
    let t1 = Instant::now();
    let r = match calibrate(&data, &CalibrationOptions::default(), &|_| {}, &|| false) {
        Ok(r) => r,
        Err(e) => panic!("calibrate failed: {e}"),
    };
    let secs = t1.elapsed().as_secs_f64();
    println!(
        "{}: {} runs loaded in {t_load:.2} s",
        dir.display(),
        data.summary().len()
    );
    report(&dir.display().to_string(), &r, &truth, secs);
    assert_close(&r.theta, &truth);
}

#[test]
fn load_errors_name_the_dataset_and_the_run() {
    let missing = Path::new("/nonexistent/roadfuse-calib-dataset");
    let err = load_calibration_data(missing, &LoadOptions::default()).err();
    assert!(
        matches!(&err, Some(CalibError::Manifest { path, .. }) if path.contains("roadfuse-calib-dataset")),
        "{err:?}"
    );
    // One evaluation run only: no calibration run to use.
    let dir = tempfile::tempdir().expect("temporary folder");
    let opts = SimOptions {
        runs: 1,
        calibration_runs: 0,
        seed: 3,
    };
    if let Err(e) = generate(&SimConfig::default(), dir.path(), &opts, 1, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    let err = load_calibration_data(dir.path(), &LoadOptions::default()).err();
    assert!(
        matches!(&err, Some(CalibError::NoUsableRuns { reasons, .. }) if reasons.is_empty()),
        "{err:?}"
    );
    assert!(err.is_some_and(|e| e.to_string().contains("no calibration-split run")));
    // An unknown run name is refused; a named evaluation run can be used on purpose.
    let named = |names: &[&str]| LoadOptions {
        runs: names.iter().map(|n| (*n).to_owned()).collect(),
        ..LoadOptions::default()
    };
    let err = load_calibration_data(dir.path(), &named(&["run09"])).err();
    assert!(err.is_some_and(|e| e.to_string().contains("run09")));
    let data = load_calibration_data(dir.path(), &named(&["run01"]));
    assert!(data.is_ok_and(|d| d.summary().len() == 1));
}
