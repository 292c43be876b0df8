//! The example driver end to end: the tracker, the two shipped drivers (`radar-driver` and
//! `cv-bridge`, replaying a small simulated run from the test kit) and `minimal-driver` each run
//! as their own process over iceoryx2, with a configuration folder whose `sensors.toml` declares
//! a third sensor (noise group `line`, its driver the example's binary) for the example. The example's vehicle drives west along a
//! line behind the radar and far from the simulated road (y = −150 m, x from 300 m; the lanes
//! are within 12 m of the radar's east-west axis and the radar looks west), out of view for its
//! first 5 s (heartbeats), then in view. The test checks that no radar or LiDAR detection of
//! the run lies near that line, so every track there can only come from the example.
//!
//! Checked: the tracker received and accepted every frame the example published (its
//! heartbeats included) and dropped none of its detections at the input boundary; a track
//! follows the example's vehicle, updated at the steps the vehicle was in view, at the
//! positions the example's parameters give (`x = x0 + v·t`), and nothing is tracked there
//! while it was out of view.
//!
//! How the processes are started: the example through its binary (`CARGO_BIN_EXE_…` exists for
//! this package's binary only); the tracker and the shipped drivers through this test binary
//! re-executed in a child mode that runs the same process bodies (`roadfuse_pipeline::nodes`)
//! the `tracker`, `radar-driver` and `cv-bridge` binaries are thin `main`s around. Cargo does not
//! build another package's binaries for this package's tests, and one found in the target folder
//! may be stale. Each run has its own iceoryx2 prefix and root; every child is killed by its
//! guard if the test fails, and waits are watchdogs, not timings.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use clap::Parser;
use roadfuse_data::recording::{CvOptions, cv_frames, radar_frames};
use roadfuse_data::track_record::read_track_log;
use roadfuse_data::transform::RadarCalibration;
use roadfuse_testkit::dataset::{Spec, shared};
use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG};

/// The child mode: which process body to run, and its arguments (unit-separated).
const CHILD_ROLE: &str = "RF_E2E_CHILD_ROLE";
const CHILD_ARGS: &str = "RF_E2E_CHILD_ARGS";

/// The example's vehicle (its command line below): x = X0 + V·t at y = Y, seen while |x| ≤ VIEW.
const X0_M: f64 = 300.0;
const Y_M: f64 = -150.0;
const V_MPS: f64 = -10.0;
const VIEW_M: f64 = 250.0;
const RATE_HZ: f64 = 10.0;

#[derive(Parser)]
struct Cli<A: clap::Args> {
    #[command(flatten)]
    args: A,
}

/// Parses a child's arguments as its process binary would.
fn parse<A: clap::Args>(name: &str, args: &[String]) -> A {
    Cli::<A>::try_parse_from(std::iter::once(name.to_owned()).chain(args.iter().cloned()))
        .unwrap_or_else(|e| panic!("{name} arguments: {e}"))
        .args
}

/// The child mode of this test binary: a no-op unless started by [`spawn_body`].
#[test]
fn child_process() {
    use roadfuse_pipeline::nodes::{cv_bridge, radar_driver, tracker};
    let Ok(role) = std::env::var(CHILD_ROLE) else {
        return;
    };
    let args: Vec<String> = std::env::var(CHILD_ARGS)
        .expect("child arguments")
        .split('\u{1f}')
        .map(str::to_owned)
        .collect();
    roadfuse_pipeline::process::init_logging();
    let result = match role.as_str() {
        "tracker" => tracker::run(&parse(&role, &args)),
        "radar-driver" => radar_driver::run(&parse(&role, &args)),
        "cv-bridge" => cv_bridge::run(&parse(&role, &args)),
        other => panic!("unknown child role {other}"),
    };
    if let Err(e) = result {
        panic!("{role} failed: {e:#}");
    }
}

/// Starts `role`'s process body in a child of this test binary, its output into `logs`.
fn spawn_body(role: &str, args: &[String], logs: &Path) -> ChildGuard {
    let mut cmd = Command::new(std::env::current_exe().expect("test binary"));
    cmd.args([
        "--exact",
        "child_process",
        "--nocapture",
        "--test-threads=1",
    ])
    .env(CHILD_ROLE, role)
    .env(CHILD_ARGS, args.join("\u{1f}"));
    spawn_logged(&mut cmd, role, logs)
}

fn spawn_logged(cmd: &mut Command, name: &str, logs: &Path) -> ChildGuard {
    let out = std::fs::File::create(logs.join(format!("{name}.out"))).expect("log file");
    let err = std::fs::File::create(logs.join(format!("{name}.err"))).expect("log file");
    ChildGuard::spawn(
        cmd.stdin(Stdio::null())
            .stdout(Stdio::from(out))
            .stderr(Stdio::from(err)),
    )
}

fn log(logs: &Path, name: &str) -> String {
    let read =
        |ext: &str| std::fs::read_to_string(logs.join(format!("{name}.{ext}"))).unwrap_or_default();
    format!("{}\n{}", read("out"), read("err"))
}

/// Waits for `child` to exit and fails the test, with its log, unless it succeeded.
fn expect_success(mut child: ChildGuard, name: &str, logs: &Path) {
    let status = child.wait_with_deadline(name, WATCHDOG);
    assert!(status.success(), "{name}: {status:?}\n{}", log(logs, name));
}

/// Frames a driver says it published ("published N frames" on its stdout; in a child of this
/// test binary, after the harness's "test child_process ... ").
fn published(logs: &Path, name: &str) -> u64 {
    let text = log(logs, name);
    text.lines()
        .find_map(|l| l.split_once("published ").map(|(_, rest)| rest))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no 'published' line from {name}:\n{text}"))
}

fn counters(path: &Path) -> BTreeMap<String, String> {
    std::fs::read_to_string(path)
        .expect("counters")
        .lines()
        .filter_map(|l| l.split_once(" = "))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

/// A configuration folder: the shipped documents, with a third sensor for the example.
fn config_dir(dir: &Path) -> PathBuf {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let cfg = dir.join("config");
    std::fs::create_dir_all(&cfg).expect("config folder");
    for f in [
        "tracker.toml",
        "methods.toml",
        "runtime.toml",
        "iceoryx2.toml",
    ] {
        std::fs::copy(shipped.join(f), cfg.join(f)).expect("copy a shipped document");
    }
    let sensors = std::fs::read_to_string(shipped.join("sensors.toml")).expect("sensors.toml");
    let third = format!(
        "\n[[sensor]]\nname = \"line\"\nid = 3\ngroup = \"line\"\norder = 2\nsigma_m = 0.5\ncan_start_tracks = true\n[sensor.driver]\ncommand = {:?}\n",
        env!("CARGO_BIN_EXE_minimal-driver")
    );
    std::fs::write(cfg.join("sensors.toml"), sensors + &third).expect("sensors.toml");
    cfg
}

#[test]
fn the_example_driver_feeds_the_tracker_beside_the_shipped_drivers() {
    let ds = shared(Path::new(env!("CARGO_TARGET_TMPDIR")), Spec::new(1, 0, 21));
    let dir = roadfuse_testkit::fresh_dir(
        &std::env::temp_dir(),
        &format!("roadfuse-e2e-example-{}", std::process::id()),
    );
    let (logs, out) = (dir.join("logs"), dir.join("out"));
    std::fs::create_dir_all(&logs).expect("logs folder");
    let cfg = config_dir(&dir);
    let prefix = format!("rfex_{}_", std::process::id());
    let s = |p: &Path| p.display().to_string();
    let common = [
        "--config-dir".to_owned(),
        s(&cfg),
        "--iceoryx2-prefix".to_owned(),
        prefix.clone(),
        "--iceoryx2-root".to_owned(),
        s(&dir.join("ipc")),
    ];
    // The example runs over the radar's time span, from its first frame.
    let (radar, _) =
        radar_frames(&ds, "run01", RadarCalibration::default(), 1).expect("radar frames");
    let (lidar, _) = cv_frames(&ds, "run01", &CvOptions::default(), 2).expect("LiDAR frames");
    let near_line = radar
        .iter()
        .chain(&lidar)
        .flat_map(|f| &f.detections)
        .filter(|d| (d.y_m - Y_M).abs() < 30.0 && d.x_m > 0.0)
        .count();
    assert_eq!(
        near_line, 0,
        "the shipped sensors see nothing near the example's line"
    );
    let start_ns = radar.first().expect("radar frames").stamp_ns;
    let span_s = (radar.last().expect("radar frames").stamp_ns - start_ns) as f64 * 1e-9;
    let duration_s = span_s.min(30.0).floor();
    assert!(duration_s >= 10.0, "a run of {span_s} s");

    let with_common = |args: &[&str]| -> Vec<String> {
        args.iter()
            .map(|a| (*a).to_owned())
            .chain(common.iter().cloned())
            .collect()
    };
    let tracker = spawn_body(
        "tracker",
        &with_common(&[
            "--out",
            &s(&out),
            "--run",
            "run01",
            "--method",
            "aekf",
            "--health-interval-s",
            "0",
        ]),
        &logs,
    );
    let radar_driver = spawn_body(
        "radar-driver",
        &with_common(&["--dataset", &s(&ds), "--run", "run01", "--sensor", "radar"]),
        &logs,
    );
    let cv_bridge = spawn_body(
        "cv-bridge",
        &with_common(&["--dataset", &s(&ds), "--run", "run01", "--sensor", "lidar"]),
        &logs,
    );
    let example = spawn_logged(
        Command::new(env!("CARGO_BIN_EXE_minimal-driver")).args(with_common(&[
            "--sensor",
            "line",
            "--replay",
            &start_ns.to_string(),
            "--duration-s",
            &duration_s.to_string(),
            "--x0-m",
            &X0_M.to_string(),
            "--y-m",
            &Y_M.to_string(),
            "--speed-mps",
            &V_MPS.to_string(),
            "--view-m",
            &VIEW_M.to_string(),
            "--rate-hz",
            &RATE_HZ.to_string(),
        ])),
        "minimal-driver",
        &logs,
    );
    expect_success(tracker, "tracker", &logs);
    expect_success(radar_driver, "radar-driver", &logs);
    expect_success(cv_bridge, "cv-bridge", &logs);
    expect_success(example, "minimal-driver", &logs);
    roadfuse_runtime::transport::remove_prefix_files(&prefix);

    // Every frame of the example (detections, heartbeats, end-of-stream) reached the tracker
    // and passed its boundary, none of its detections dropped.
    let frames = (duration_s * RATE_HZ).round() as u64;
    let example_published = published(&logs, "minimal-driver");
    // Out of view while x > VIEW: the first (X0 − VIEW)/|V| = 5 s, one heartbeat per period.
    let heartbeats = ((X0_M - VIEW_M) / V_MPS.abs() * RATE_HZ).round() as u64;
    assert!(
        log(&logs, "minimal-driver").contains(&format!("heartbeats={heartbeats} ")),
        "{}",
        log(&logs, "minimal-driver")
    );
    assert_eq!(
        example_published,
        frames + 1,
        "one frame per period, then end-of-stream"
    );
    let c = counters(&out.join("counters_run01.txt"));
    assert_eq!(c["received.line"], example_published.to_string());
    assert_eq!(c["accepted.line"], example_published.to_string());
    for k in ["late.line", "overflow.line"] {
        assert_eq!(c[k], "0", "{k}");
    }
    for (k, v) in c.iter().filter(|(k, _)| k.starts_with("invalid.line.")) {
        assert_eq!(v, "0", "{k}");
    }
    assert_eq!(
        c["received.radar"],
        published(&logs, "radar-driver").to_string()
    );
    assert_eq!(
        c["received.lidar"],
        published(&logs, "cv-bridge").to_string()
    );

    // The tracks near the example's line: only its detections are there.
    let text = std::fs::read(out.join("tracks_run01.csv")).expect("track log");
    let rows = read_track_log(&text).expect("track log rows");
    let truth = |stamp_ns: i64| X0_M + V_MPS * (stamp_ns - start_ns) as f64 * 1e-9;
    let near: Vec<_> = rows
        .iter()
        .filter(|r| (r.y_m - Y_M).abs() < 30.0 && r.x_m > 0.0)
        .collect();
    assert!(!near.is_empty(), "no track near the example's line");
    let ids: std::collections::BTreeSet<u64> = near.iter().map(|r| r.id).collect();
    // Nothing there before the vehicle came into view (the heartbeats carry no detection).
    let first = near.iter().map(|r| r.stamp_ns).min().unwrap_or(i64::MAX);
    assert!(
        truth(first) <= VIEW_M,
        "a track at {first} ns, before the vehicle was in view"
    );
    // In view the example detects the vehicle in every period (one frame per 100 ms step):
    // one track follows it, updated (misses = 0) at the steps of its frames, close to the line.
    let updated: Vec<_> = near.iter().filter(|r| r.misses == 0).collect();
    let in_view_steps = near
        .iter()
        .filter(|r| truth(r.stamp_ns).abs() <= VIEW_M - 1.0)
        .count();
    assert!(
        updated.len() as f64 >= 0.9 * in_view_steps as f64 && updated.len() >= 100,
        "{} updated rows of {in_view_steps} in view (tracks {ids:?})",
        updated.len()
    );
    let best = updated.iter().map(|r| r.hits).max().expect("updated rows");
    assert!(best >= 100, "the longest track has {best} hits");
    for r in &updated {
        let dx = r.x_m - truth(r.stamp_ns);
        assert!(
            dx.abs() < 1.5 && (r.y_m - Y_M).abs() < 1.0,
            "step {} at {} ns: track {} at ({}, {}), the vehicle at ({}, {Y_M})",
            r.step,
            r.stamp_ns,
            r.id,
            r.x_m,
            r.y_m,
            truth(r.stamp_ns)
        );
        assert!(
            truth(r.stamp_ns).abs() <= VIEW_M + 0.5,
            "updated out of view"
        );
    }
    // Its speed and heading are the vehicle's, once it has settled.
    let settled: Vec<_> = updated.iter().filter(|r| r.hits >= 30).collect();
    assert!(!settled.is_empty());
    for r in settled {
        assert!(
            (r.v_mps - V_MPS.abs()).abs() < 1.0,
            "speed {} at step {}",
            r.v_mps,
            r.step
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
