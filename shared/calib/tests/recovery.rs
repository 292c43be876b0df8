//! Recovery of the simulator's true θ (paper, Methods, "Temporal and Spatial Calibration"):
//! a small dataset is generated with `roadfuse_data::sim::generate`, loaded through the
//! drivers' conversions, and calibrated from the full default search space Ω: the simulator's
//! near-face radar, a radar that reports box centres with no miscalibration (identity θ), and
//! both radars of a two-radar site.
//!
//! Run with `--nocapture` to see the recovered θ, its error, the evaluations and the wall time.
//! `calibrates_a_dataset_folder` (ignored by default) does the same on an existing dataset, by
//! default `/tmp/sim15` (`ROADFUSE_CALIB_DATASET` overrides), with the default options.

use std::path::Path;
use std::time::Instant;

use roadfuse_calib::{
    CalibError, CalibrationOptions, CalibrationResult, EstimateOptions, LoadOptions, calibrate,
    calibration_set, estimate_radars, load_calibration_data,
};
use roadfuse_data::manifest::{Manifest, ReferencePoint, Reports};
use roadfuse_data::sim::config::{RadarModel, SecondRadarConfig};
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

/// The sensor models pinned for two-run recoveries, rather than taken from the defaults, which
/// are tuned for tracking realism and change: with the radar missing most receding and
/// stationary vehicles and a LiDAR centre biased toward the CV, two runs no longer hold enough
/// information to pin θ to these tolerances (see the crate's notes); these tests are about the
/// calibration, so they fix what it is given.
fn pin_radar(m: &mut RadarModel) {
    m.detection_prob = 0.75;
    m.stationary_factor = 0.35;
    m.receding_factor = 1.0;
}

/// The default scene and traffic with the pinned sensor models.
fn pinned_config() -> SimConfig {
    let mut cfg = SimConfig::default();
    pin_radar(&mut cfg.radar);
    cfg.lidar.sigma_m = 0.4;
    cfg.lidar.centre_bias_m = 0.0;
    cfg
}

const TWO_CALIBRATION_RUNS: SimOptions = SimOptions {
    runs: 2,
    calibration_runs: 2,
    seed: 1,
};

#[test]
fn recovers_the_simulators_theta_from_two_calibration_runs() {
    let dir = tempfile::tempdir().expect("temporary folder");
    // The default scene, traffic and true θ, the pinned sensor models.
    let cfg = pinned_config();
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
fn recovers_the_identity_on_a_radar_that_reports_box_centres() {
    // A radar that reports box centres and is perfectly calibrated: the dataset declares it
    // `centre`, so no near-face shift may be applied and the estimate is the identity (a fixed
    // 2.3 m shift would give Δx ≈ +2 m here).
    let dir = tempfile::tempdir().expect("temporary folder");
    let mut cfg = pinned_config();
    cfg.radar.reports = Reports::Centre;
    cfg.true_calibration = RadarCalibration::default();
    if let Err(e) = generate(&cfg, dir.path(), &TWO_CALIBRATION_RUNS, 2, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    let manifest = Manifest::load(dir.path()).expect("manifest");
    assert_eq!(manifest.primary_radar().reference(), ReferencePoint::Centre);
    assert_eq!(truth_of(dir.path()), RadarCalibration::default());
    let data = match load_calibration_data(dir.path(), &LoadOptions::default()) {
        Ok(d) => d,
        Err(e) => panic!("load failed: {e}"),
    };
    let copts = CalibrationOptions::default();
    assert_eq!(copts.face_offset_m(&data), 0.0);
    let t1 = Instant::now();
    let r = match calibrate(&data, &copts, &|_| {}, &|| false) {
        Ok(r) => r,
        Err(e) => panic!("calibrate failed: {e}"),
    };
    report(
        "centre radar",
        &r,
        &RadarCalibration::default(),
        t1.elapsed().as_secs_f64(),
    );
    assert_close(&r.theta, &RadarCalibration::default());
    // The old constant shift explains this radar worse at its true θ than no shift.
    let shifted = CalibrationOptions {
        radar_face_offset_m: Some(2.3),
        ..CalibrationOptions::default()
    };
    let id = RadarCalibration::default();
    let (j_declared, j_shifted) = (
        roadfuse_calib::objective(&data, &copts, &id),
        roadfuse_calib::objective(&data, &shifted, &id),
    );
    assert!(
        j_declared < j_shifted - 0.3,
        "J at identity: declared {j_declared}, shifted {j_shifted}"
    );
}

#[test]
fn recovers_both_radars_of_a_two_radar_site() {
    // The pinned first radar and a second one on its own pole (the default second radar: across
    // the road, looking east, its own miscalibration and clock offset), also near-face.
    let dir = tempfile::tempdir().expect("temporary folder");
    let mut cfg = pinned_config();
    let mut second = SecondRadarConfig::default();
    pin_radar(&mut second.model);
    let truth2 = second.true_calibration;
    let name2 = second.name.clone();
    cfg.second_radar = Some(second);
    if let Err(e) = generate(&cfg, dir.path(), &TWO_CALIBRATION_RUNS, 2, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    let t1 = Instant::now();
    let estimates =
        match estimate_radars(dir.path(), &EstimateOptions::default(), &|_, _| {}, &|| {
            false
        }) {
            Ok(e) => e,
            Err(e) => panic!("estimate failed: {e}"),
        };
    let secs = t1.elapsed().as_secs_f64();
    let names: Vec<&str> = estimates.iter().map(|e| e.radar.name.as_str()).collect();
    assert_eq!(names, vec!["radar", name2.as_str()]);
    for (e, truth) in estimates.iter().zip([cfg.true_calibration, truth2]) {
        report(&e.radar.name, &e.result, &truth, secs);
        assert!(!e.result.interrupted);
        assert_eq!(e.truth, Some(truth), "the truth file holds every radar's θ");
        assert!(
            e.face_offset_m > 2.0,
            "near-face radar: {}",
            e.face_offset_m
        );
        assert_close(&e.result.theta, &truth);
    }
    let set = calibration_set(&estimates);
    assert_eq!(set.len(), 2);
    assert_eq!(set.theta_of(&name2), Some(estimates[1].result.theta));
    // Asking for one radar estimates that one only; an unknown radar is refused by name.
    let only = |names: &[&str]| EstimateOptions {
        radars: names.iter().map(|n| (*n).to_owned()).collect(),
        ..EstimateOptions::default()
    };
    let err = estimate_radars(dir.path(), &only(&["radar9"]), &|_, _| {}, &|| false).err();
    assert!(
        err.as_ref()
            .is_some_and(|e| e.to_string().contains("radar9") && e.to_string().contains("radar2")),
        "{err:?}"
    );
    // Stopped at once: the first radar's search ends with its best so far, the second is not
    // started.
    let stopped = estimate_radars(dir.path(), &EstimateOptions::default(), &|_, _| {}, &|| {
        true
    })
    .expect("stopped estimate");
    assert_eq!(stopped.len(), 1);
    assert!(stopped[0].result.interrupted);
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
