//! `roadfuse soak` through the binary: a short soak (65 simulated s at 20×, a fault every 10
//! simulated s, so every fault kind once) completes, every process is back at the end, the
//! counters show the faults were seen (restarts ≥ SIGKILLs, the stalled reader did not stop the
//! sensor it reads, the hostile frames were counted as invalid), RSS is reported for every
//! process, and nothing is left in /dev/shm or the root folder.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use roadfuse_testkit::watchdog::ChildGuard;

fn temp(tag: &str) -> PathBuf {
    roadfuse_testkit::fresh_dir(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        &format!("soak-{tag}-{}", std::process::id()),
    )
}

/// Removes the test's iceoryx2 files even when an assertion fails.
struct Cleanup {
    prefix: String,
    root: PathBuf,
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = roadfuse_runtime::transport::remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

#[test]
fn a_short_soak_sees_every_fault_and_ends_with_every_process_back() {
    let out = temp("out");
    let root = temp("root");
    let prefix = format!("rfsk{}_", std::process::id());
    let _cleanup = Cleanup {
        prefix: prefix.clone(),
        root: root.clone(),
    };
    std::fs::create_dir_all(&out).expect("out");
    let (so, se) = (out.join("soak.stdout"), out.join("soak.stderr"));
    let mut child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args([
                "soak",
                "--sensors",
                "2",
                "--targets",
                "8",
                "--rate",
                "10",
                "--speed",
                "20",
                "--duration",
                "65",
                "--fault-every",
                "10",
                "--report-every",
                "5",
                "--health-interval-s",
                "0.1",
                "--restart-initial-ms",
                "20",
                "--iceoryx2-prefix",
                &prefix,
            ])
            .arg("--iceoryx2-root")
            .arg(&root)
            .arg("--out")
            .arg(&out)
            .stdout(std::fs::File::create(&so).expect("stdout file"))
            .stderr(std::fs::File::create(&se).expect("stderr file")),
    );
    // A watchdog, not a bound: 65 simulated s at 20× take a few seconds of wall time.
    let status = child.wait_with_deadline("the soak finishes", Duration::from_secs(120));
    let stdout = std::fs::read_to_string(&so).unwrap_or_default();
    let stderr = std::fs::read_to_string(&se).unwrap_or_default();
    assert!(status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("soak summary"), "{stdout}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("soak.json")).expect("soak.json"))
            .expect("JSON");
    let faults: Vec<String> = report["faults"]
        .as_array()
        .expect("faults")
        .iter()
        .map(|f| f[1].to_string())
        .collect();
    for kind in [
        "kill_tracker",
        "kill_driver",
        "stall_reader",
        "hostile_frames",
        "clock_jump",
    ] {
        assert!(
            faults.iter().any(|f| f.contains(kind)),
            "fault {kind} injected: {faults:?}"
        );
    }
    let kills = report["kills"].as_u64().expect("kills");
    let restarts = report["restarts_total"].as_u64().expect("restarts");
    // Tracker, both drivers, the hostile-frame and the clock-jump restarts.
    assert_eq!(kills, 5, "{report}");
    assert!(
        restarts >= kills,
        "every kill was restarted: {restarts} < {kills}"
    );
    assert_eq!(report["all_running_at_end"], true, "{report}");
    assert_eq!(
        report["given_up"].as_array().map(Vec::len),
        Some(0),
        "nothing given up"
    );
    let rows = report["rows"].as_array().expect("rows");
    assert!(
        rows.len() >= 10,
        "a row every 5 simulated s: {}",
        rows.len()
    );
    let last = rows.last().expect("a last row");
    for (name, rss) in last["rss_kb"]
        .as_array()
        .expect("rss")
        .iter()
        .map(|r| (r[0].as_str().unwrap_or("?"), r[1].as_u64()))
    {
        assert!(rss.is_some_and(|kb| kb > 0), "RSS of {name} at the end");
    }
    // The stalled reader held no sensor back: frames kept being accepted while it was stopped
    // (between the stall and the next fault).
    let at = |kind: &str| {
        report["faults"]
            .as_array()
            .and_then(|a| a.iter().find(|f| f[1].to_string().contains(kind)))
            .and_then(|f| f[0].as_f64())
            .expect("fault time")
    };
    let (stall, hostile) = (at("stall_reader"), at("hostile_frames"));
    let during: Vec<u64> = rows
        .iter()
        .filter(|r| {
            let t = r["sim_s"].as_f64().unwrap_or(0.0);
            t > stall && t <= hostile
        })
        .map(|r| r["accepted"].as_u64().unwrap_or(0))
        .collect();
    assert!(
        during.len() >= 2 && during.windows(2).all(|w| w[1] > w[0]),
        "accepted frames kept growing while a reader was stopped: {during:?}"
    );
    // The hostile frames reached the input boundary and were counted, not fused.
    assert!(
        rows.iter()
            .filter(|r| r["sim_s"].as_f64().unwrap_or(0.0) > hostile)
            .any(|r| r["invalid"].as_u64().unwrap_or(0) > 0),
        "hostile frames counted as invalid: {rows:?}"
    );
    // Nothing left behind.
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    assert!(!root.exists(), "the root folder was removed");
    let _ = std::fs::remove_dir_all(&out);
}
