//! Three sensors declared in configuration alone, each its own process (issue 13, "Must
//! show"): two roadside radars on their own poles (the simulator's `radar` and `radar2`, each
//! its own recording, noise, miscalibration and clock) and the CV LiDAR. The second radar is one
//! `[[sensor]]` block in `sensors.toml`; `roadfuse run` starts exactly the drivers it names, and
//! every frame of every recording reaches the tracker.
//!
//! The expectations are derived independently of the pipeline: the frames each driver must
//! publish are read here from the dataset with the recording functions (each radar with its own
//! θ from the simulator's truth), and compared with what each driver process says it published
//! and what the tracker counted per sensor.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use roadfuse_data::recording::{CvOptions, cv_frames, radar_frames_of};
use roadfuse_data::transform::CalibrationSet;
use roadfuse_testkit::dataset::{Spec, shared};

/// A one-run, two-radar simulated dataset (evaluation split), read-only.
fn dataset() -> PathBuf {
    shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        Spec::new(1, 0, 31).with_second_radar(),
    )
}

/// A configuration folder: the shipped files, with the second radar declared.
fn config(tag: &str) -> PathBuf {
    let dir = roadfuse_testkit::fresh_dir(
        &std::env::temp_dir(),
        &format!("roadfuse-3s-{tag}-{}", std::process::id()),
    );
    let cfg = dir.join("config");
    roadfuse_testkit::copy_config(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config"), &cfg);
    let mut sensors = std::fs::read_to_string(cfg.join("sensors.toml")).expect("sensors");
    sensors.push_str(
        "\n[[sensor]]\nname = \"radar2\"\nid = 3\ngroup = \"radar\"\norder = 2\nsigma_m = 1.0\nvalid_speed_mps = [0.5, 30.0]\nframe = \"wgs84\"\n\n[sensor.driver]\ncommand = \"radar-driver\"\n",
    );
    std::fs::write(cfg.join("sensors.toml"), sensors).expect("write sensors");
    cfg
}

fn roadfuse(cfg: &Path, args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("--config-dir")
        .arg(cfg)
        .args(args)
        .output()
        .expect("roadfuse runs");
    assert!(
        out.status.success(),
        "roadfuse {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn counters(out: &Path) -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(out.join("counters_run01.txt")).expect("counters");
    text.lines()
        .filter_map(|l| l.split_once(" = "))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// The child logs `roadfuse run` wrote, by file name.
fn logs(out: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(out.join("logs"))
        .expect("logs")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Frames a driver says it published ("published N frames" on its stdout).
fn published(out: &Path, log: &str) -> u64 {
    let text = std::fs::read_to_string(out.join("logs").join(log)).expect("driver log");
    text.lines()
        .find_map(|l| l.strip_prefix("published "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no 'published' line in {log}:\n{text}"))
}

#[test]
fn two_radars_and_the_lidar_each_run_as_their_own_driver_process() {
    let ds = dataset();
    let ds_s = ds.to_str().expect("utf-8");
    let cfg = config("sekf");
    let out = cfg.with_file_name("out");
    let out_s = out.to_str().expect("utf-8");
    roadfuse(&cfg, &["validate"]);
    roadfuse(
        &cfg,
        &[
            "run",
            "--dataset",
            ds_s,
            "--run",
            "run01",
            "--method",
            "sekf",
            "--out",
            out_s,
        ],
    );
    // Exactly the three declared drivers (and the tracker) were started.
    assert_eq!(
        logs(&out),
        [
            "run01-cv-bridge-lidar.log",
            "run01-radar-driver-radar.log",
            "run01-radar-driver-radar2.log",
            "run01-tracker.log",
        ]
    );
    // What each recording holds, read here: each radar with its own θ.
    let truth = std::fs::read_to_string(ds.join("truth").join("calibration.toml")).expect("θ");
    let theta = CalibrationSet::from_toml(&truth, "truth").expect("both radars' θ");
    let expect = |name: &str, id: u16| -> u64 {
        let frames = match name {
            "lidar" => {
                cv_frames(&ds, "run01", &CvOptions::default(), id)
                    .expect("lidar")
                    .0
            }
            radar => {
                let t = theta.theta_of(radar).expect("θ of each radar");
                radar_frames_of(&ds, "run01", radar, t, id)
                    .expect("radar")
                    .0
            }
        };
        assert!(!frames.is_empty(), "{name} recorded frames");
        frames.len() as u64 + 1 // and its end-of-stream frame
    };
    let c = counters(&out);
    for (name, id, log) in [
        ("radar", 1, "run01-radar-driver-radar.log"),
        ("radar2", 3, "run01-radar-driver-radar2.log"),
        ("lidar", 2, "run01-cv-bridge-lidar.log"),
    ] {
        let want = expect(name, id);
        assert_eq!(published(&out, log), want, "{name}: published");
        assert_eq!(
            c.get(&format!("accepted.{name}")).map(String::as_str),
            Some(want.to_string().as_str()),
            "{name}: every frame accepted by the tracker; counters: {c:?}"
        );
    }
    // The two radars are two recordings, not one read twice.
    let first = |name: &str| {
        let t = theta.theta_of(name).expect("θ");
        radar_frames_of(&ds, "run01", name, t, 1).expect("frames").0[0].stamp_ns
    };
    assert_ne!(first("radar"), first("radar2"), "own scan phase and clock");
    let _ = std::fs::remove_dir_all(cfg.parent().expect("test folder"));
}

#[test]
fn the_radar_preset_fuses_every_radar_and_starts_no_lidar_driver() {
    let ds = dataset();
    let cfg = config("radar");
    let out = cfg.with_file_name("out");
    roadfuse(
        &cfg,
        &[
            "run",
            "--dataset",
            ds.to_str().expect("utf-8"),
            "--run",
            "run01",
            "--method",
            "radar",
            "--out",
            out.to_str().expect("utf-8"),
        ],
    );
    assert_eq!(
        logs(&out),
        [
            "run01-radar-driver-radar.log",
            "run01-radar-driver-radar2.log",
            "run01-tracker.log",
        ]
    );
    let c = counters(&out);
    let accepted = |name: &str| -> u64 {
        c.get(&format!("accepted.{name}"))
            .and_then(|v| v.parse().ok())
            .unwrap_or(0)
    };
    assert!(accepted("radar") > 1 && accepted("radar2") > 1, "{c:?}");
    let _ = std::fs::remove_dir_all(cfg.parent().expect("test folder"));
}
