//! The real pipeline: `roadfuse run` starts the tracker, the radar driver and the CV bridge as
//! separate processes over iceoryx2 on a simulated run. The tests share one simulated dataset
//! (generated once per test binary; the test that corrupts it takes a private copy); every test
//! uses its own output folder and (through `roadfuse run`) its own iceoryx2 prefix and root, and
//! the orchestrator kills what it starts.
//!
//! - every published detection frame is received (counts equal), nothing is late or dropped;
//! - three repeated runs give bit-identical track logs, equal to the in-process (crossbeam)
//!   result of the same driver and tracker code;
//! - real time with a delayed sensor: steps fire on time, the late frames are counted, the run
//!   completes;
//! - the `.hgrm` and V2 files read back and match the printed table;
//! - nothing is left in /dev/shm under the run's prefix.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use roadfuse_data::recording::{CvOptions, cv_frames, radar_frames};
use roadfuse_data::sim::SimConfig;
use roadfuse_fusion::config::{Method, bundled};
use roadfuse_pipeline::{PublishOptions, SensorStream, run_in_process};
use roadfuse_runtime::latency::{read_hgrm, read_v2_log_total};
use roadfuse_runtime::scheduler::SchedulerConfig;
use roadfuse_testkit::dataset::{Spec, private_copy, shared};
use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, wait_for};

fn temp(tag: &str) -> PathBuf {
    roadfuse_testkit::fresh_dir(
        &std::env::temp_dir(),
        &format!("roadfuse-pipe-{tag}-{}", std::process::id()),
    )
}

/// A one-run simulated dataset (evaluation split), shared by the tests of this binary: read-only.
fn dataset() -> PathBuf {
    shared(Path::new(env!("CARGO_TARGET_TMPDIR")), Spec::new(1, 0, 21))
}

fn roadfuse(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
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

/// `roadfuse run` of run01 of `ds` with `method` into `out`, plus `extra` options.
fn run01(ds: &str, method: &str, out: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "run",
        "--dataset",
        ds,
        "--run",
        "run01",
        "--method",
        method,
        "--out",
        out,
    ];
    args.extend_from_slice(extra);
    roadfuse(&args)
}

fn counters(out: &Path) -> BTreeMap<String, String> {
    let text = std::fs::read_to_string(out.join("counters_run01.txt")).expect("counters");
    text.lines()
        .filter_map(|l| l.split_once(" = "))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// Frames each driver says it published ("published N frames" on its stdout).
fn published(out: &Path, log: &str) -> u64 {
    let text = std::fs::read_to_string(out.join("logs").join(log)).expect("driver log");
    text.lines()
        .find_map(|l| l.strip_prefix("published "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no 'published' line in {log}:\n{text}"))
}

/// The iceoryx2 prefix `roadfuse run` used (printed as "iceoryx2 prefix <p>,").
fn prefix_of(stdout: &str) -> String {
    stdout
        .split("iceoryx2 prefix ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .unwrap_or_else(|| panic!("no prefix in:\n{stdout}"))
        .to_owned()
}

fn no_shm_left(prefix_hint: &str) {
    let left = roadfuse_testkit::shm_files(prefix_hint);
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

#[test]
fn processes_lose_nothing_repeat_bit_identically_and_match_in_process() {
    let ds = dataset();
    let ds_s = ds.to_str().expect("utf-8");
    let mut logs = Vec::new();
    for i in 0..3 {
        let out = temp(&format!("out{i}"));
        let out_s = out.to_str().expect("utf-8");
        let o = run01(ds_s, "aekf", out_s, &[]);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("confirmed tracks"), "{stdout}");
        let c = counters(&out);
        let radar_pub = published(&out, "run01-radar-driver-radar.log");
        let lidar_pub = published(&out, "run01-cv-bridge-lidar.log");
        assert!(
            radar_pub > 1000 && lidar_pub > 300,
            "{radar_pub} {lidar_pub}"
        );
        assert_eq!(
            c["received.radar"],
            radar_pub.to_string(),
            "every radar frame received"
        );
        assert_eq!(
            c["received.lidar"],
            lidar_pub.to_string(),
            "every LiDAR frame received"
        );
        assert_eq!(c["accepted.radar"], radar_pub.to_string());
        assert_eq!(c["accepted.lidar"], lidar_pub.to_string());
        for k in [
            "late.radar",
            "late.lidar",
            "overflow.radar",
            "overflow.lidar",
        ] {
            assert_eq!(c[k], "0", "{k}");
        }
        logs.push(std::fs::read(out.join("tracks_run01.csv")).expect("track log"));
        no_shm_left(&prefix_of(&stdout));
        let _ = std::fs::remove_dir_all(&out);
    }
    assert!(logs[0].len() > 10_000, "a real track log");
    assert!(
        logs[0] == logs[1] && logs[1] == logs[2],
        "three process runs, identical track logs"
    );

    // The same driver and tracker code as threads over crossbeam channels.
    let theta = SimConfig::default().true_calibration;
    let (radar, _) = radar_frames(&ds, "run01", theta, 1).expect("radar");
    let (lidar, _) = cv_frames(&ds, "run01", &CvOptions::default(), 2).expect("lidar");
    let streams = vec![
        SensorStream {
            sensor_id: 1,
            name: "radar".into(),
            frames: radar,
        },
        SensorStream {
            sensor_id: 2,
            name: "lidar".into(),
            frames: lidar,
        },
    ];
    let cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
    let mut log = Vec::new();
    run_in_process(
        cfg,
        SchedulerConfig::default(),
        streams,
        PublishOptions::default(),
        &mut log,
        &|| false,
    )
    .expect("in process");
    assert!(
        log == logs[0],
        "in-process track log equals the processes' track log"
    );
}

#[test]
fn realtime_with_a_delayed_sensor_fires_on_time_and_counts_late_frames() {
    let ds = dataset();
    let out = temp("rt-out");
    let (ds_s, out_s) = (ds.to_str().expect("utf-8"), out.to_str().expect("utf-8"));
    // 50× real time: a step every 2 ms of wall time, 50 ms slack; every LiDAR frame is held
    // back 200 ms of wall time, far past its step's deadline.
    run01(
        ds_s,
        "aekf",
        out_s,
        &["--realtime=50", "--lidar-delay-ms", "200"],
    );
    let c = counters(&out);
    let deadline_steps: u64 = c["deadline_steps"].parse().expect("number");
    let late: u64 = c["late.lidar"].parse().expect("number");
    let steps: u64 = c["steps"].parse().expect("number");
    let lidar_pub = published(&out, "run01-cv-bridge-lidar.log");
    assert!(deadline_steps > 0, "steps fired by deadline");
    assert!(
        late > lidar_pub / 2,
        "most delayed LiDAR frames are late: {late} of {lidar_pub}"
    );
    assert_eq!(
        c["received.lidar"],
        lidar_pub.to_string(),
        "late frames are received, then dropped"
    );
    assert!(steps > 2000, "the run completed: {steps} steps");
    assert_eq!(c["interrupted"], "false");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn latency_files_read_back_and_match_the_printed_table() {
    let ds = dataset();
    let out = temp("lat-out");
    let (ds_s, out_s) = (ds.to_str().expect("utf-8"), out.to_str().expect("utf-8"));
    let o = run01(ds_s, "sekf", out_s, &[]);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let lat = out.join("latency_run01");
    for metric in [
        "transport_radar",
        "transport_lidar",
        "scheduler_wait",
        "update_loop",
        "track_published",
    ] {
        let row: Vec<String> = stdout
            .lines()
            .find(|l| l.split_whitespace().next() == Some(metric))
            .unwrap_or_else(|| panic!("no {metric} row in:\n{stdout}"))
            .split_whitespace()
            .map(String::from)
            .collect();
        // metric count p50 p90 p99 p99.9 max (µs, 1 decimal)
        // One interval per health period; the table is over the whole run, their sum.
        let (_, h) = read_v2_log_total(&lat.join(format!("{metric}.hlog"))).expect("V2 log");
        let h = &h;
        assert_eq!(row[1], h.len().to_string(), "{metric} count");
        for (col, q) in [(2, 0.5), (3, 0.9), (4, 0.99), (5, 0.999)] {
            let want = format!("{:.1}", h.value_at_quantile(q) as f64 / 1000.0);
            assert_eq!(row[col], want, "{metric} q{q}");
        }
        assert_eq!(
            row[6],
            format!("{:.1}", h.max() as f64 / 1000.0),
            "{metric} max"
        );
        let hgrm = read_hgrm(&lat.join(format!("{metric}.hgrm"))).expect(".hgrm");
        assert_eq!(hgrm.total_count, h.len(), "{metric} .hgrm count");
        assert!((hgrm.max_us - h.max() as f64 / 1000.0).abs() < 1e-3 * hgrm.max_us.max(1.0));
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_failing_child_is_reported_with_its_status_and_log() {
    let ds = private_copy(&dataset(), &temp("ds-fail"));
    let out = temp("fail-out");
    // Break the LiDAR recording after the dataset was written: the CV bridge fails to read it.
    std::fs::write(ds.join("run01").join("lidar.csv"), "not,a,lidar,header\n").expect("corrupt");
    let o = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "run",
            "--dataset",
            ds.to_str().expect("utf-8"),
            "--run",
            "run01",
            "--out",
            out.to_str().expect("utf-8"),
        ])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("run01-cv-bridge-lidar failed with exit status"),
        "{stderr}"
    );
    assert!(stderr.contains("lidar.csv"), "names the file: {stderr}");
    no_shm_left(&prefix_of(&String::from_utf8_lossy(&o.stdout)));
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&ds);
}

#[test]
fn sigterm_stops_the_run_cleanly_with_outputs_flushed() {
    let ds = dataset();
    let out = temp("term-out");
    // Real time at 1×: the run would take minutes; stop it once the tracker has written track
    // rows (its log is flushed every second).
    let child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args([
                "run",
                "--dataset",
                ds.to_str().expect("utf-8"),
                "--run",
                "run01",
                "--realtime",
                "--out",
            ])
            .arg(&out)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped()),
    );
    let log = out.join("tracks_run01.csv");
    wait_for("the tracker writes track rows", WATCHDOG, || {
        let text = std::fs::read_to_string(&log).ok()?;
        (text.lines().count() > 1).then_some(())
    });
    child.signal(libc::SIGTERM);
    let o = child.output_with_deadline("the interrupted run exits", WATCHDOG);
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "an interrupted run is not a success");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let c = counters(&out);
    assert_eq!(
        c["interrupted"], "true",
        "the tracker saw the termination request"
    );
    let text = std::fs::read_to_string(&log).expect("track log flushed");
    assert!(
        text.starts_with("step,stamp_ns,id,"),
        "{}",
        &text[..text.len().min(200)]
    );
    assert!(
        out.join("latency_run01").join("update_loop.hgrm").is_file(),
        "histograms written"
    );
    no_shm_left(&prefix_of(&stdout));
    let _ = std::fs::remove_dir_all(&out);
}
