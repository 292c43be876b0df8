//! `roadfuse status` on status files written with `roadfuse_pipeline::health::write_status`: the
//! report, STALE detection, `--json`, and the exit status a monitor relies on (0 well, 1 needs
//! attention, 2 unreadable).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{SystemTime, UNIX_EPOCH};

use roadfuse_pipeline::health::{
    STATUS_VERSION, SensorState, SensorStatus, Status, status_path, write_status,
};

fn now_unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .expect("clock after 1970")
        .as_secs_f64()
}

fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roadfuse-status-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    dir
}

fn sensor(name: &str, id: u16, state: SensorState) -> SensorStatus {
    SensorStatus {
        name: name.into(),
        id,
        state,
        rate_hz: 10.0,
        received: 1_260,
        accepted: 1_200,
        late: 2,
        folded: 7,
        overflow: 0,
        invalid: vec![("stamp_future".into(), 3), ("schema".into(), 1)],
        restarts: 1,
        newest_stamp_ns: Some(126_000_000_000),
        silent_s: Some(0.05),
    }
}

/// A healthy snapshot taken now. Its interval is an hour, so it cannot turn stale while the
/// test runs, however loaded the machine.
fn healthy(run: &str) -> Status {
    Status {
        version: STATUS_VERSION,
        process: "tracker".into(),
        run: run.into(),
        pid: 4242,
        unix_time_s: now_unix_s(),
        uptime_s: 3_723.0,
        interval_s: 3_600.0,
        steps: 37_230,
        steps_interval: 50,
        confirmed_tracks: 7,
        update_p99_us: Some(41.25),
        update_max_us: Some(80.0),
        sensors: vec![
            sensor("radar", 1, SensorState::Live),
            sensor("lidar", 2, SensorState::Live),
        ],
        warnings: vec![],
    }
}

fn status(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .arg("status")
        .args(args)
        .output()
        .expect("run roadfuse status")
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn write(dir: &Path, s: &Status) -> PathBuf {
    let path = status_path(dir, &s.run);
    write_status(&path, s).expect("write status");
    path
}

#[test]
fn a_healthy_snapshot_prints_every_figure_and_exits_0() {
    let dir = temp_dir("healthy");
    let path = write(&dir, &healthy("live"));
    let o = status(&["--file", path.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    for want in [
        "tracker, run live, pid 4242 (",
        "status_live.json): ok\n",
        "uptime 1h02m03s",
        "steps 37230 (+50 in the interval), confirmed tracks 7, update p99 41.2 us, max 80.0 us",
        "no warnings",
    ] {
        assert!(out.contains(want), "{want:?} missing in\n{out}");
    }
    assert!(!out.contains("STALE"), "{out}");
    // The sensor table: a header, then one row per sensor with every counter.
    let lines: Vec<&str> = out.lines().collect();
    let header = lines
        .iter()
        .position(|l| l.trim_start().starts_with("sensor"))
        .expect("table header");
    for col in [
        "state", "rate[Hz]", "received", "accepted", "late", "folded", "overflow", "invalid",
        "restarts", "silent",
    ] {
        assert!(lines[header].contains(col), "{col} in {}", lines[header]);
    }
    for (row, name) in lines[header + 1..header + 3]
        .iter()
        .zip(["radar (id 1)", "lidar (id 2)"])
    {
        let cells: Vec<&str> = row.split_whitespace().collect();
        assert!(row.trim_start().starts_with(name), "{row}");
        // name (id n) | state rate received accepted late folded overflow | invalid ...
        assert_eq!(
            &cells[3..10],
            ["live", "10.0", "1260", "1200", "2", "7", "0"],
            "{row}"
        );
        assert!(row.contains("4 (stamp_future=3, schema=1)"), "{row}");
        assert_eq!(
            cells[cells.len() - 2..],
            ["1", "0.1s"],
            "restarts, silent: {row}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stale_snapshot_says_so_with_its_age_and_exits_1() {
    let dir = temp_dir("stale");
    let mut s = healthy("old");
    s.interval_s = 5.0;
    s.unix_time_s = now_unix_s() - 600.0;
    let path = write(&dir, &s);
    let o = status(&["--file", path.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(
        out.contains("tracker, run old, pid 4242 (") && out.contains("): STALE\n"),
        "{out}"
    );
    assert!(
        out.contains("STALE: the snapshot is 10m0") && out.contains("is the tracker running?"),
        "{out}"
    );
    // Not stale one interval short of the limit (14 s at 5 s): exit 0.
    s.unix_time_s = now_unix_s() - 10.0;
    s.interval_s = 3_600.0;
    write(&dir, &s);
    let o = status(&["--file", path.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(0), "{:?}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn warnings_and_absent_sensors_exit_1() {
    let dir = temp_dir("attention");
    let mut warned = healthy("warned");
    warned.warnings = vec!["lidar: 500 frames late in the last interval".into()];
    let path = write(&dir, &warned);
    let o = status(&["--file", path.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    assert!(out.contains("): NEEDS ATTENTION\n"), "{out}");
    assert!(
        out.contains("warnings:\n    - lidar: 500 frames late in the last interval"),
        "{out}"
    );

    let mut absent = healthy("absent");
    absent.sensors[1].state = SensorState::Absent;
    absent.sensors[1].silent_s = Some(75.0);
    let path = write(&dir, &absent);
    let o = status(&["--file", path.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{out}{err}");
    let row = out
        .lines()
        .find(|l| l.contains("lidar (id 2)"))
        .expect("lidar row");
    assert!(
        row.contains("ABSENT") && row.trim_end().ends_with("1m15s"),
        "{row}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_folder_is_read_whole_and_json_round_trips() {
    let dir = temp_dir("folder");
    let a = healthy("a");
    let mut b = healthy("b");
    b.sensors.truncate(1);
    write(&dir, &a);
    write(&dir, &b);
    std::fs::write(dir.join("tracks_a.csv"), "not a status file").expect("write");
    let out_dir = dir.to_str().expect("utf-8");
    let o = status(&["--out", out_dir]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(
        out.contains("run a, pid") && out.contains("run b, pid"),
        "{out}"
    );

    let o = status(&["--out", out_dir, "--json"]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    let read: Vec<Status> = serde_json::from_str(&out).expect("a JSON array of snapshots");
    assert_eq!(read, [a, b.clone()]);

    // One stale file among healthy ones: the whole answer is "needs attention".
    b.unix_time_s -= 1e6;
    write(&dir, &b);
    let o = status(&["--out", out_dir, "--json"]);
    assert_eq!(o.status.code(), Some(1), "{:?}", text(&o));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unreadable_files_and_folders_exit_2_naming_them() {
    let dir = temp_dir("unreadable");
    write(&dir, &healthy("good"));
    let bad = dir.join("status_bad.json");
    std::fs::write(&bad, "{\"version\": 1, \"process\": ").expect("write");
    let o = status(&["--out", dir.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}{err}");
    assert!(err.contains("status_bad.json"), "{err}");
    assert!(
        out.contains("run good, pid"),
        "the readable file is still shown: {out}"
    );

    let missing = dir.join("nope.json");
    let o = status(&["--file", missing.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}{err}");
    assert!(err.contains("nope.json"), "{err}");

    let empty = temp_dir("unreadable-empty");
    let o = status(&["--out", empty.to_str().expect("utf-8")]);
    let (out, err) = text(&o);
    assert_eq!(o.status.code(), Some(2), "{out}{err}");
    assert!(err.contains("no status_*.json in"), "{err}");
    let o = status(&["--out", dir.join("no-such-dir").to_str().expect("utf-8")]);
    let (_, err) = text(&o);
    assert_eq!(o.status.code(), Some(2));
    assert!(err.contains("no-such-dir"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&empty);
}
