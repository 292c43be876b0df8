//! `roadfuse bench transport` as a user runs it, with tiny sizes: every transport × wait mode
//! gives a row with every measured frame counted, ordered percentiles, a round trip above the
//! one-way figure and the raw iceoryx2 rows as their own reference (ratio 1); `transport.json`
//! and the `.hgrm` files agree with the printed JSON; nothing is left in /dev/shm under the
//! run's iceoryx2 prefixes and the root folders are gone; bad options fail naming the option.
//! No timing thresholds: the figures depend on the machine.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use roadfuse_runtime::latency::read_hgrm;
use serde_json::Value;

const TRANSPORTS: [&str; 4] = ["raw", "roadfuse", "crossbeam", "udp"];
const WAITS: [&str; 2] = ["poll", "event"];

fn roadfuse(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .expect("roadfuse runs")
}

fn out_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("bt_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn f64_at(v: &Value, path: &[&str]) -> f64 {
    let mut cur = v;
    for p in path {
        cur = &cur[*p];
    }
    cur.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

fn shm_files_with(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .expect("/dev/shm")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

#[test]
fn every_transport_and_wait_mode_gives_a_consistent_row_and_nothing_is_left() {
    let out = out_dir("rows");
    let out_s = out.display().to_string();
    let run = roadfuse(&[
        "bench",
        "transport",
        "--frames",
        "200",
        "--warmup",
        "20",
        "--gap-us",
        "50",
        "--rounds",
        "2",
        "--json",
        "--out",
        &out_s,
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "failed:\n{stdout}\n{stderr}");
    let report: Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("stdout is not the JSON document ({e}):\n{stdout}"));

    // The same document on disk.
    let on_disk: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("transport.json")).expect("transport.json"),
    )
    .expect("transport.json parses");
    assert_eq!(on_disk, report);
    // And the one-way percentile plot beside it.
    let png = std::fs::read(out.join("one_way_percentiles.png")).expect("the figure");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "a PNG");

    let rows = report["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), TRANSPORTS.len() * WAITS.len(), "{report}");
    for w in WAITS {
        for t in TRANSPORTS {
            let matching: Vec<&Value> = rows
                .iter()
                .filter(|r| r["transport"] == t && r["wait"] == w)
                .collect();
            assert_eq!(matching.len(), 1, "one row for {t} {w}: {report}");
            let row = matching[0];
            assert_eq!(row["frames"], 200, "{row}");
            assert_eq!(row["count"], 200, "{row}");
            for fig in ["one_way", "round_trip"] {
                assert_eq!(row[fig]["count"], 200, "{t} {w} {fig}: {row}");
                let p: Vec<f64> = ["p50_us", "p90_us", "p99_us", "p999_us", "max_us"]
                    .iter()
                    .map(|k| f64_at(row, &[fig, k]))
                    .collect();
                assert!(p[0] > 0.0, "{t} {w} {fig}: {row}");
                assert!(
                    p.windows(2).all(|x| x[0] <= x[1]),
                    "{t} {w} {fig}: percentiles out of order {p:?}"
                );
                // The .hgrm file of the figure holds every frame.
                let hgrm = row[format!("hgrm_{fig}")].as_str().expect("hgrm path");
                let h = read_hgrm(Path::new(hgrm)).expect("hgrm reads back");
                assert_eq!(h.total_count, 200, "{hgrm}");
            }
            // Every round trip contains its one-way leg.
            assert!(
                f64_at(row, &["round_trip", "p50_us"]) > f64_at(row, &["one_way", "p50_us"]),
                "{t} {w}: {row}"
            );
            let ratio = f64_at(row, &["one_way_p99_vs_raw"]);
            if t == "raw" {
                assert_eq!(ratio, 1.0, "{row}");
            } else {
                assert!(ratio.is_finite() && ratio > 0.0, "{row}");
            }
        }
    }
    let verdicts = report["roadfuse_vs_raw"].as_array().expect("verdicts");
    assert_eq!(verdicts.len(), WAITS.len(), "{report}");
    for (v, w) in verdicts.iter().zip(WAITS) {
        assert_eq!(v["wait"], w);
        assert!(f64_at(v, &["ratio"]) > 0.0, "{v}");
        assert!(v["within_limit"].is_boolean(), "{v}");
    }

    // Every measurement as run: 4 transports × 2 wait modes × 2 rounds of 100 frames each.
    let measurements = report["measurements"].as_array().expect("measurements");
    assert_eq!(measurements.len(), 16, "{report}");
    assert!(measurements.iter().all(|m| m["frames"] == 100), "{report}");

    // raw and roadfuse, 2 wait modes, 2 rounds: 8 iceoryx2 measurements, each with its own
    // prefix and root, all cleaned up.
    let prefixes = report["iceoryx2_prefixes"].as_array().expect("prefixes");
    assert_eq!(prefixes.len(), 8, "{report}");
    for p in prefixes {
        let p = p.as_str().expect("prefix");
        assert!(p.starts_with("rfbt") && p.ends_with('_'), "{p}");
        let left = shm_files_with(p);
        assert!(left.is_empty(), "left in /dev/shm under {p}: {left:?}");
    }
    for r in report["iceoryx2_roots"].as_array().expect("roots") {
        let r = r.as_str().expect("root");
        assert!(!Path::new(r).exists(), "root folder {r} was not removed");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_options_fail_naming_the_option() {
    let out = out_dir("bad");
    let out_s = out.display().to_string();
    let cases: [(&[&str], &str); 7] = [
        (&["--transports", "bogus"], "--transports"),
        (&["--transports", "raw,bogus"], "--transports"),
        (&["--wait", "sometimes"], "--wait"),
        (&["--detections", "129"], "--detections"),
        (&["--frames", "0"], "--frames"),
        (&["--frames", "1", "--rounds", "2"], "--frames"),
        (
            &["--iceoryx2-config", "/nonexistent/iceoryx2.toml"],
            "--iceoryx2-config",
        ),
    ];
    for (args, option) in cases {
        let mut full = vec!["bench", "transport", "--out", &out_s];
        full.extend_from_slice(args);
        let run = roadfuse(&full);
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(!run.status.success(), "{args:?} should fail");
        assert!(
            stderr.contains(option),
            "{args:?}: the error should name {option}:\n{stderr}"
        );
    }
    // The peer refuses incomplete instructions the same way.
    let run = roadfuse(&[
        "bench-peer",
        "--transport",
        "udp",
        "--wait",
        "poll",
        "--frames",
        "1",
    ]);
    assert!(!run.status.success());
    assert!(
        String::from_utf8_lossy(&run.stderr).contains("--udp-port"),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// Issue 11, defect 9: `bench transport` with its defaults aborted once on a loaded machine
/// ("nothing arrived … within 5000 ms" in the raw-iceoryx2 poll row). A lost echo is injected
/// (the first raw peer does not answer one ping; `--timeout-ms` short so the test is quick): the
/// measurement is run again with a fresh peer, every frame is still counted, the retry is in
/// the JSON and the table says so. With `--retries 0` the same fault ends the bench with an
/// error naming the transport and the retry count.
#[test]
fn a_lost_echo_reruns_the_measurement_instead_of_ending_the_bench() {
    let out = out_dir("retry");
    let out_s = out.display().to_string();
    let common = [
        "bench",
        "transport",
        "--transports",
        "raw",
        "--wait",
        "poll",
        "--frames",
        "100",
        "--warmup",
        "10",
        "--rounds",
        "1",
        "--timeout-ms",
        "300",
        "--fault-drop-ping",
        "30",
        "--out",
        &out_s,
    ];
    let run = roadfuse(&[&common[..], &["--json"]].concat());
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "failed:\n{stdout}\n{stderr}");
    assert!(
        stderr.contains("running the measurement again (retry 1 of 2)"),
        "{stderr}"
    );
    let report: Value = serde_json::from_str(&stdout).expect("JSON");
    let m = report["measurements"].as_array().expect("measurements");
    assert_eq!(m.len(), 1, "{report}");
    assert_eq!(m[0]["retries"], 1, "{report}");
    assert_eq!(
        report["rows"][0]["count"], 100,
        "every frame of the rerun counted"
    );
    let table = roadfuse(&common);
    assert!(table.status.success());
    assert!(
        String::from_utf8_lossy(&table.stdout)
            .contains("measurements run again after a failure (--retries): raw poll round 1 ×1"),
        "{}",
        String::from_utf8_lossy(&table.stdout)
    );
    let refused = roadfuse(&[&common[..], &["--retries", "0"]].concat());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success(),
        "a lost echo without retries must fail"
    );
    assert!(
        err.contains("measuring raw iceoryx2 in poll mode") && err.contains("--retries 0"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
