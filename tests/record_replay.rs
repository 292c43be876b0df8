//! Recording and replay (issue 17, "Must show"): a real-time run of the real processes is
//! recorded to MCAP (`run --record`); the file, read back with the `mcap` crate alone, holds the
//! documented channels and schemas with exactly as many messages as the tracker's counters say
//! it received and published; and `replay --mcap` of it, in both paces, writes a track log
//! byte-identical to the live run's and reproduces every recorded step.
//!
//! The run uses its own iceoryx2 prefix and root (`roadfuse run` makes them) and its own
//! folders. The late-frame horizon is widened to 5 s of sample time in a configuration copy, so
//! that a host too loaded to deliver a frame within the default 500 ms (25 ms of wall time at
//! 20×) still folds it in: the test is about recording, not about lateness.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use roadfuse_testkit::watchdog::ChildGuard;

fn temp(tag: &str) -> PathBuf {
    let d =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("record-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn dataset() -> PathBuf {
    roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(2, 1, 4),
    )
}

/// A copy of the bundled configuration with a 5 s late-frame horizon.
fn config(dir: &Path) -> PathBuf {
    let dst = dir.join("config");
    roadfuse_testkit::copy_config(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config"), &dst);
    roadfuse_testkit::edit_config(
        &dst,
        "tracker.toml",
        "horizon_ms = 500",
        "horizon_ms = 5000",
    );
    dst
}

/// Runs `roadfuse` with `args` to completion under the watchdog; panics with its output on
/// failure.
fn roadfuse(config: &Path, args: &[&str]) -> String {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    cmd.arg("--config-dir")
        .arg(config)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let out = ChildGuard::spawn(&mut cmd)
        .output_with_deadline("roadfuse", roadfuse_testkit::watchdog::WATCHDOG * 4);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "roadfuse {args:?} failed:\n{text}");
    text
}

#[test]
fn a_recorded_run_has_every_frame_and_replays_to_a_byte_identical_track_log() {
    let dir = temp("rt");
    let cfg = config(&dir);
    let (out, rec, ds) = (dir.join("out"), dir.join("rec"), dataset());
    let s = |p: &Path| p.display().to_string();
    let text = roadfuse(
        &cfg,
        &[
            "run",
            "--dataset",
            &s(&ds),
            "--run",
            "run02",
            "--out",
            &s(&out),
            "--record",
            &s(&rec),
            "--realtime",
            "20",
        ],
    );
    assert!(text.contains("recording: "), "{text}");
    let tracker = roadfuse_testkit::read_counters(&out.join("counters_run02.txt"));
    let recorder = roadfuse_testkit::read_counters(&out.join("record_counters_run02.txt"));
    let file = rec.join("run02.mcap");

    // The file, with the mcap crate alone: channels, schemas, and a count per channel.
    let bytes = std::fs::read(&file).expect("recording");
    let mut count: BTreeMap<String, u64> = BTreeMap::new();
    let mut schemas: BTreeMap<String, String> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a valid message");
        *count.entry(m.channel.topic.clone()).or_default() += 1;
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        schemas.insert(m.channel.topic.clone(), schema.to_owned());
    }
    let topics: Vec<&str> = count.keys().map(String::as_str).collect();
    assert_eq!(
        topics,
        [
            "/detections/lidar",
            "/detections/radar",
            "/health",
            "/reference",
            "/tracks"
        ]
    );
    assert_eq!(schemas["/reference"], "roadfuse.Reference");
    assert_eq!(schemas["/detections/radar"], "roadfuse.DetectionFrame");
    assert_eq!(schemas["/tracks"], "roadfuse.TrackFrame");
    assert_eq!(schemas["/health"], "roadfuse.HealthCounters");
    for sensor in ["radar", "lidar"] {
        let received = tracker[&format!("received.{sensor}")];
        assert!(received > 100, "{sensor} sent frames: {tracker:?}");
        assert_eq!(
            count[&format!("/detections/{sensor}")],
            received,
            "every {sensor} frame the tracker received is recorded"
        );
        assert_eq!(recorder[&format!("recorder.missed.{sensor}")], 0);
    }
    assert_eq!(
        count["/tracks"], tracker["track_frames"],
        "every track frame the tracker published is recorded (re-runs included)"
    );
    assert!(tracker["rerun_steps"] > 0, "eager firing re-ran steps");
    assert_eq!(recorder["recorder.queue_full"], 0);
    assert!(count["/health"] >= 1);

    // Replay, in real time on the recorded arrivals and in replay mode on the stamps: the same
    // track log, byte for byte, and every step reproduced.
    let live_log = std::fs::read(out.join("tracks_run02.csv")).expect("live track log");
    assert!(live_log.len() > 10_000, "the run confirmed tracks");
    for (tag, extra) in [("arrivals", &["--realtime", "20"][..]), ("stamps", &[][..])] {
        let rp = dir.join(format!("replay-{tag}"));
        let mut args = vec![
            "replay",
            "--mcap",
            file.to_str().expect("utf-8"),
            "--out",
            rp.to_str().expect("utf-8"),
            "--expect-identical",
        ];
        args.extend_from_slice(extra);
        let text = roadfuse(&cfg, &args);
        assert!(text.contains("reproduced: every recorded step"), "{text}");
        let log = std::fs::read(rp.join("tracks_run02.csv")).expect("replayed track log");
        assert!(
            log == live_log,
            "{tag}: the replayed track log differs from the live one ({} vs {} bytes)",
            log.len(),
            live_log.len()
        );
    }
    // And back to the dataset format, with the run's reference and segments (`run` gave the
    // recorder the dataset run): a dataset `roadfuse eval` scores.
    let exported = dir.join("exported");
    let text = roadfuse(
        &cfg,
        &[
            "export",
            "--mcap",
            file.to_str().expect("utf-8"),
            "--out",
            exported.to_str().expect("utf-8"),
        ],
    );
    assert!(exported.join("dataset.toml").is_file(), "{text}");
    roadfuse(
        &cfg,
        &["eval", "--dataset", exported.to_str().expect("utf-8")],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn replay_refuses_a_recording_without_the_methods_sensors_and_a_broken_file() {
    let dir = temp("bad");
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    // A recording of the radar only.
    let base = dir.join("radar-only.mcap");
    let mut r = roadfuse_record::Recorder::create(&base, Default::default()).expect("create");
    r.add_sensor(1, "radar").expect("sensor");
    let f = roadfuse_wire::DetectionFrame::boxed(1, 0, 1_000_000_000);
    r.write_detection(5, &f).expect("write");
    r.finish().expect("finish");
    let run = |args: &[&str]| {
        let out = ChildGuard::spawn(
            Command::new(env!("CARGO_BIN_EXE_roadfuse"))
                .arg("--config-dir")
                .arg(&cfg)
                .args(args)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        )
        .output_with_deadline("roadfuse", roadfuse_testkit::watchdog::WATCHDOG * 4);
        assert!(!out.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let out = dir.join("o");
    let e = run(&[
        "replay",
        "--mcap",
        base.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(e.contains("lidar (id 2)"), "names the missing sensor: {e}");
    assert!(e.contains("radar-only.mcap"), "names the file: {e}");
    // A truncated file: its name and what is wrong, no panic.
    let bytes = std::fs::read(&base).expect("read");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).expect("write");
    let e = run(&[
        "replay",
        "--mcap",
        cut.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--method",
        "radar",
    ]);
    assert!(e.contains("cut.mcap"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
