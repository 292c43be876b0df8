//! The simulator's radars as the dataset declares them: the default radar is declared
//! near-face with half the mean vehicle length, a centre-reporting one as `centre`; a second
//! radar on its own pole is written as its own recording, declared with its pole and reference
//! point, its true θ beside the first's in `truth/calibration.toml`, and drawn from its own
//! random stream, so that every file of the one-radar dataset stays byte-identical.

use std::path::{Path, PathBuf};

use roadfuse_data::manifest::{Manifest, ReferencePoint, Reports};
use roadfuse_data::recording::{radar_frames, radar_frames_of};
use roadfuse_data::sim::config::SecondRadarConfig;
use roadfuse_data::sim::{RadarLabel, SimConfig, SimOptions, generate};
use roadfuse_data::transform::{CalibrationFile, CalibrationSet};

const ONE_RUN: SimOptions = SimOptions {
    runs: 1,
    calibration_runs: 1,
    seed: 7,
};

fn simulate(tag: &str, cfg: &SimConfig) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roadfuse-sim-radars-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    if let Err(e) = generate(cfg, &d, &ONE_RUN, 1, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    d
}

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn truth(dir: &Path) -> CalibrationSet {
    let p = dir.join("truth").join("calibration.toml");
    CalibrationSet::from_toml(&String::from_utf8_lossy(&bytes(&p)), "truth").expect("truth")
}

#[test]
fn the_default_radar_is_declared_near_face_and_a_centre_radar_centre() {
    let dir = simulate("default", &SimConfig::default());
    let m = Manifest::load(&dir).expect("manifest");
    let radars = m.radar_decls();
    assert_eq!(radars.len(), 1);
    assert_eq!(radars[0].name, "radar");
    // Half of the mean of the uniform 4.2–5.0 m lengths.
    assert_eq!(
        radars[0].reference(),
        ReferencePoint::NearFace {
            offset_m: 0.25 * (4.2 + 5.0)
        }
    );
    // The one-radar truth keeps the one-radar shape.
    let text =
        String::from_utf8_lossy(&bytes(&dir.join("truth").join("calibration.toml"))).into_owned();
    assert!(text.contains("\n[radar]\n"), "{text}");
    let one = CalibrationFile::from_toml(&text, "truth").expect("one-radar view");
    assert_eq!(one.radar, SimConfig::default().true_calibration);

    let mut cfg = SimConfig::default();
    cfg.radar.reports = Reports::Centre;
    let centre = simulate("centre", &cfg);
    let m = Manifest::load(&centre).expect("manifest");
    assert_eq!(m.primary_radar().reference(), ReferencePoint::Centre);
    assert_eq!(m.primary_radar().face_offset_m, None);
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&centre);
}

#[test]
fn a_second_radar_is_its_own_recording_and_leaves_the_first_untouched() {
    let one = simulate("one", &SimConfig::default());
    let mut cfg = SimConfig::default();
    let mut second = SecondRadarConfig {
        name: "pole2".to_owned(),
        ..SecondRadarConfig::default()
    };
    second.model.reports = Reports::Centre;
    cfg.second_radar = Some(second.clone());
    let two = simulate("two", &cfg);

    // Every file of the one-radar dataset is byte-identical in the two-radar one.
    for f in [
        "run01/radar.csv",
        "run01/lidar.csv",
        "run01/cv_gnss.csv",
        "run01/target_gnss.csv",
        "truth/run01/vehicles.csv",
        "truth/run01/radar_labels.csv",
        "truth/run01/radar_opportunities.csv",
        "truth/run01/lidar_labels.csv",
    ] {
        assert!(bytes(&one.join(f)) == bytes(&two.join(f)), "{f} differs");
    }

    // Declared with its pole, boresight and reference point.
    let m = Manifest::load(&two).expect("manifest");
    let names: Vec<String> = m.radar_decls().into_iter().map(|r| r.name).collect();
    assert_eq!(names, vec!["radar", "pole2"]);
    let d2 = m.require_radar("pole2").expect("declared");
    assert_eq!(d2.position_m(), [second.east_m, second.north_m]);
    assert_eq!(d2.boresight_deg, Some(second.boresight_deg));
    assert_eq!(d2.reference(), ReferencePoint::Centre);
    assert_eq!(m.primary_radar().name, "radar");
    assert_eq!(
        m.radar_path(&m.runs[0], "pole2").as_deref(),
        Some("run01/pole2.csv")
    );

    // truth/sim.toml is a `--config` that gives the same configuration back.
    let sim_toml = String::from_utf8_lossy(&bytes(&two.join("truth/sim.toml"))).into_owned();
    assert_eq!(
        SimConfig::from_toml(&sim_toml, "sim.toml").expect("config"),
        cfg
    );
    // Both true θ in the truth file.
    let t = truth(&two);
    assert_eq!(t.theta_of("radar"), Some(cfg.true_calibration));
    assert_eq!(t.theta_of("pole2"), Some(second.true_calibration));

    // Its recording, read through the driver's conversion with its true θ, lands on the true
    // reflection points of its labels (the box centres) within the radar noise; with the
    // first radar's θ it does not.
    let labels: Vec<RadarLabel> = {
        let mut r =
            csv::Reader::from_path(two.join("truth/run01/pole2_labels.csv")).expect("labels");
        r.deserialize().map(|x| x.expect("label row")).collect()
    };
    assert!(labels.len() > 100, "{} labels", labels.len());
    let mean_error = |theta| {
        let (frames, _) = radar_frames_of(&two, "run01", "pole2", theta, 9).expect("frames");
        let dets: Vec<_> = frames.iter().flat_map(|f| f.detections.iter()).collect();
        assert_eq!(dets.len(), labels.len());
        let (mut sum, mut n) = (0.0, 0usize);
        for (d, l) in dets.iter().zip(&labels) {
            if l.vehicle_id != 0 {
                sum += (d.x_m - l.ref_east_m).hypot(d.y_m - l.ref_north_m);
                n += 1;
            }
        }
        sum / n as f64
    };
    let right = mean_error(second.true_calibration);
    let wrong = mean_error(cfg.true_calibration);
    assert!(right < 2.0 * second.model.sigma_m, "mean error {right} m");
    assert!(wrong > right + 1.0, "wrong θ {wrong} m vs {right} m");
    // Its scans are stamped on its own clock: scan times differ from the first radar's.
    let (f1, _) = radar_frames(&two, "run01", cfg.true_calibration, 1).expect("first");
    let (f2, _) =
        radar_frames_of(&two, "run01", "pole2", second.true_calibration, 2).expect("second");
    let phase = |f: &[roadfuse_data::convert::SensorFrame]| f[0].stamp_ns.rem_euclid(100_000_000);
    assert_ne!(phase(&f1), phase(&f2));
    // An undeclared radar is an error naming the declared ones.
    let err = radar_frames_of(&two, "run01", "pole9", cfg.true_calibration, 2)
        .expect_err("unknown radar")
        .to_string();
    assert!(
        err.contains("pole9") && err.contains("radar, pole2"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&one);
    let _ = std::fs::remove_dir_all(&two);
}

#[test]
fn second_radar_configuration_is_validated_with_every_problem() {
    let text = "[second_radar]\nname = \"radar\"\nboresight_deg = 400.0\nnorth_m = nan\n\
                [second_radar.model]\nnoise_dof = 3\ndetection_prob = 1.5\nperiod_ns = 5\n";
    let err = SimConfig::from_toml(text, "sim.toml").expect_err("invalid");
    for key in [
        "second_radar.name",
        "second_radar.north_m",
        "second_radar.boresight_deg",
        "second_radar.model.period_ns",
        "second_radar.model.detection_prob",
        "second_radar.model.noise_dof",
    ] {
        assert!(err.contains(key), "{key} missing in {err}");
    }
    let cfg = SimConfig::from_toml("[second_radar]\neast_m = -80.0\n", "sim.toml").expect("ok");
    let r2 = cfg.second_radar.expect("a second radar");
    assert_eq!(r2.east_m, -80.0);
    assert_eq!(r2.name, SecondRadarConfig::default().name);
    assert!(SimConfig::default().second_radar.is_none());
}
