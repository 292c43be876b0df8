//! `roadfuse bench pipeline` through the binary: the percentiles it reports equal a direct
//! nearest-rank computation over the raw samples the processes recorded, nothing is lost
//! between the synthetic drivers and the tracker, and a SCHED_FIFO request the OS refuses stops
//! a process with a message that says what to change (never a silent fallback).

use std::path::{Path, PathBuf};
use std::process::Command;

use hdrhistogram::Histogram;

fn temp(name: &str) -> PathBuf {
    let p = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("bench-pipeline-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// The q-quantile by definition: the value of rank ⌈q·n⌉ (at least 1) of the sorted samples,
/// reported as the top of its 3-significant-digit bucket, as HdrHistogram reports values.
fn nearest_rank(sorted: &[u64], q: f64, buckets: &Histogram<u64>) -> u64 {
    let n = sorted.len();
    let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
    buckets.highest_equivalent(sorted[rank - 1])
}

#[test]
fn bench_percentiles_equal_a_direct_computation_over_the_recorded_samples() {
    let out = temp("direct");
    let o = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "bench",
            "pipeline",
            "--sensors",
            "2",
            "--targets",
            "8",
            "--rate",
            "20",
            "--warmup",
            "0.5",
            "--duration",
            "2",
            "--wait",
            "event",
            "--scheduler",
            "deadline,fold",
            "--keep-samples",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    assert_eq!(report["phases"], "spread");
    let runs = report["runs"].as_array().expect("runs");
    let labels: Vec<&str> = runs
        .iter()
        .map(|r| r["label"].as_str().expect("label"))
        .collect();
    assert_eq!(labels, ["event-deadline", "event-fold"]);
    for run in runs {
        check_run(run, &out);
    }
    // The deadline scheduler never re-runs; the fold scheduler fires each step at its first
    // frame and folds the other sensor's frame of the window in (sensors half a period apart:
    // the LiDAR's frame, stamped 25 ms into a window, comes first; the radar's, at its end,
    // 25 ms later).
    let c = |i: usize, k: &str| runs[i]["counters"][k].as_u64().unwrap_or(0);
    let folded = |i| c(i, "tracker.folded.lidar1") + c(i, "tracker.folded.radar0");
    assert_eq!((c(0, "tracker.rollbacks"), folded(0)), (0, 0));
    assert!(c(1, "tracker.rollbacks") >= 40, "{}", runs[1]["counters"]);
    assert!(folded(1) >= 40, "{}", runs[1]["counters"]);
    assert_eq!(c(1, "tracker.late.lidar1") + c(1, "tracker.late.radar0"), 0);
    let leftovers: Vec<String> = std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            runs.iter()
                .any(|r| n.starts_with(r["iceoryx2_prefix"].as_str().expect("prefix")))
        })
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let _ = std::fs::remove_dir_all(&out);
}

/// One run's rows against its raw samples, its counters and its files.
fn check_run(run: &serde_json::Value, out: &Path) {
    let fold = run["scheduler"] == "fold";
    let rows = run["rows"].as_array().expect("rows");
    let metrics: Vec<&str> = rows
        .iter()
        .map(|r| r["metric"].as_str().expect("name"))
        .collect();
    assert_eq!(
        metrics,
        [
            "transport_radar0",
            "transport_lidar1",
            "scheduler_wait",
            "update_loop",
            "rerun_step",
            "rollback",
            "track_published",
            "tracks_transport",
            "end_to_end"
        ]
    );
    let buckets = Histogram::<u64>::new_with_bounds(1, 600_000_000_000, 3).expect("bounds");
    for r in rows {
        let name = r["metric"].as_str().expect("name");
        let path = r["samples"].as_str().expect("samples kept");
        let mut samples: Vec<u64> = std::fs::read_to_string(path)
            .expect("samples file")
            .lines()
            .map(|l| l.parse().expect("ns"))
            .collect();
        samples.sort_unstable();
        if name == "rerun_step" || name == "rollback" {
            // Re-runs happen with the fold scheduler only.
            assert_eq!(
                samples.is_empty(),
                !fold,
                "{name}: {} samples",
                samples.len()
            );
            if !fold {
                continue;
            }
        }
        assert!(!samples.is_empty(), "{name}: no samples");
        assert_eq!(r["count"], samples.len() as u64, "{name}: count");
        for (key, q) in [
            ("p50_ns", 0.5),
            ("p90_ns", 0.9),
            ("p99_ns", 0.99),
            ("p999_ns", 0.999),
            ("p9999_ns", 0.9999),
        ] {
            assert_eq!(
                r[key],
                nearest_rank(&samples, q, &buckets),
                "{name} {key}: bench against the direct computation over {} samples",
                samples.len()
            );
        }
        assert_eq!(
            r["max_ns"],
            buckets.highest_equivalent(*samples.last().expect("non-empty")),
            "{name} max"
        );
    }
    // 20 Hz over 2.5 s of sample time: 50 frames per driver plus the end-of-stream frame, all
    // of them received (back-pressure, no loss); the measured part starts at 0.5 s.
    let c = &run["counters"];
    for s in ["radar0", "lidar1"] {
        assert_eq!(c[format!("driver.{s}.frames")], 51, "{c}");
        assert_eq!(c[format!("tracker.received.{s}")], 51, "{c}");
    }
    let transport = rows[0]["count"].as_u64().expect("count");
    assert!(
        (40..=42).contains(&transport),
        "frames stamped from 0.5 s to 2.5 s (+ end of stream): {transport}"
    );
    let p99 = |i: usize| rows[i]["p99_ns"].as_u64().expect("p99");
    assert_eq!(
        run["sum_of_parts_p99_ns"],
        p99(0).max(p99(1)) + p99(2) + p99(3) + p99(7),
        "sum of the parts"
    );
    assert_eq!(run["end_to_end_p99_ns"], p99(8));
    let procs: Vec<&str> = run["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .map(|p| p["name"].as_str().expect("name"))
        .collect();
    assert_eq!(
        procs,
        [
            "tracker",
            "probe",
            "synth-driver-radar0",
            "synth-driver-lidar1"
        ]
    );
    let label = run["label"].as_str().expect("label");
    assert!(
        out.join(format!("run_{label}"))
            .join(format!("percentiles_{label}.png"))
            .is_file()
    );
}

#[test]
fn a_refused_sched_fifo_request_stops_the_process_with_what_to_change() {
    let dir = temp("fifo");
    std::fs::create_dir_all(&dir).expect("dir");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    for f in ["sensors.toml", "tracker.toml", "methods.toml"] {
        std::fs::copy(root.join(f), dir.join(f)).expect("copy");
    }
    std::fs::write(
        dir.join("runtime.toml"),
        "[default]\nwait = \"event\"\n\n[process.tracker]\nfifo_priority = 10\n",
    )
    .expect("write");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    cmd.current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("tracker")
        .arg("--config-dir")
        .arg(&dir)
        .arg("--out")
        .arg(dir.join("out"));
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                // No real-time priority allowed by the limit …
                let lim = libc::rlimit {
                    rlim_cur: 0,
                    rlim_max: 0,
                };
                libc::setrlimit(libc::RLIMIT_RTPRIO, &lim);
                Ok(())
            });
        }
        // … and as root, no capability to override it: run as nobody.
        // SAFETY: plain getter.
        if unsafe { libc::geteuid() } == 0 {
            cmd.uid(65534).gid(65534);
        }
    }
    let o = cmd.output().expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "must not fall back silently: {stderr}");
    for needle in [
        "tracker: SCHED_FIFO priority 10 is not permitted",
        "CAP_SYS_NICE",
        "RLIMIT_RTPRIO",
        "remove fifo_priority from [process.tracker]",
    ] {
        assert!(stderr.contains(needle), "missing {needle:?}: {stderr}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_options_are_all_named_at_once() {
    let o = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "bench",
            "pipeline",
            "--sensors",
            "0",
            "--targets",
            "500",
            "--wait",
            "spin",
            "--scheduler",
            "eager",
            "--out",
        ])
        .arg(temp("bad"))
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    for needle in [
        "--sensors 0",
        "--targets 500",
        "--wait \"spin\"",
        "--scheduler \"eager\"",
    ] {
        assert!(stderr.contains(needle), "missing {needle:?}: {stderr}");
    }
}

/// Without `--wait` a run is labelled with the mode runtime.toml gives the tracker (the shipped
/// file: event), not with where it came from alone; and its JSON carries the provenance.
#[test]
fn the_default_wait_mode_is_named_from_runtime_toml() {
    let out = temp("defaultwait");
    let o = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "bench",
            "pipeline",
            "--sensors",
            "2",
            "--targets",
            "4",
            "--rate",
            "20",
            "--warmup",
            "0.2",
            "--duration",
            "1",
            "--json",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON on stdout");
    assert_eq!(report["runs"][0]["wait"], "event-from-runtime", "{report}");
    assert!(
        report["provenance"]["machine"]["cores"].as_u64().is_some(),
        "{report}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
