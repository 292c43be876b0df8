//! `roadfuse bench scaling` as a user runs it, at small sizes: the table and the JSON document
//! have a row per method, sensor count and size, the figure is a PNG, and bad options are refused
//! with a message naming the option. Shapes only; no timing is asserted.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
const SIZES: [u64; 3] = [8, 16, 32];

fn roadfuse(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .expect("the binary runs")
}

fn out_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    // A stale result of an earlier run must not satisfy the assertions.
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn small_run(out: &Path, json: bool) -> Output {
    let out = out.to_str().expect("utf-8 path");
    let mut args = vec![
        "bench",
        "scaling",
        "--min-tracks",
        "8",
        "--max-tracks",
        "32",
        "--steps",
        "20",
        "--out",
        out,
    ];
    if json {
        args.push("--json");
    }
    let o = roadfuse(&args);
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `(method, sensors, tracks)` of every row, in order.
fn row_keys(doc: &serde_json::Value) -> Vec<(String, u64, u64)> {
    doc["rows"]
        .as_array()
        .expect("rows is an array")
        .iter()
        .map(|r| {
            assert_eq!(r["detections_per_sensor"], r["tracks"], "{r}");
            assert_eq!(r["steps"], 20, "{r}");
            for key in ["median_us", "p99_us", "mean_us", "max_us", "us_per_track"] {
                let v = r[key].as_f64().unwrap_or(-1.0);
                assert!(v.is_finite() && v >= 0.0, "{key} in {r}");
            }
            let first = r["tracks"] == 8;
            assert_eq!(r["ratio_per_doubling"].is_null(), first, "{r}");
            (
                r["method"].as_str().expect("method").to_owned(),
                r["sensors"].as_u64().expect("sensors"),
                r["tracks"].as_u64().expect("tracks"),
            )
        })
        .collect()
}

fn expected_keys() -> Vec<(String, u64, u64)> {
    let mut want = Vec::new();
    for method in ["sekf", "aekf"] {
        for sensors in [2, 4] {
            for n in SIZES {
                want.push((method.to_owned(), sensors, n));
            }
        }
    }
    want
}

#[test]
fn json_run_writes_every_row_and_a_png() {
    let dir = out_dir("bench-scaling-json");
    let o = small_run(&dir, true);
    let stdout: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("--json prints one JSON document");
    let file = std::fs::read(dir.join("scaling.json")).expect("scaling.json written");
    let file: serde_json::Value = serde_json::from_slice(&file).expect("scaling.json parses");
    assert_eq!(
        stdout, file,
        "stdout and scaling.json hold the same document"
    );
    assert_eq!(row_keys(&file), expected_keys());
    assert_eq!(file["timed_steps"], 20);
    assert_eq!(file["tune"], "full");
    // 1024 tracks were not measured: no summary ratio.
    assert_eq!(file["summaries"], serde_json::json!([]));
    // The build and the machine it was measured on.
    let p = &file["provenance"];
    assert_eq!(p["version"], env!("CARGO_PKG_VERSION"));
    assert!(p["commit"].as_str().is_some_and(|c| !c.is_empty()), "{p}");
    assert!(
        p["machine"]["cores"].as_u64().is_some_and(|c| c >= 1),
        "{p}"
    );
    assert!(
        p["machine"]["kernel"]
            .as_str()
            .is_some_and(|k| !k.is_empty()),
        "{p}"
    );
    assert_eq!(p["command_line"][1], "bench", "{p}");

    let png = std::fs::read(dir.join("scaling.png")).expect("scaling.png written");
    assert!(png.len() > 1000, "{} bytes", png.len());
    assert_eq!(png[..8], PNG_SIGNATURE);
}

#[test]
fn table_run_prints_a_table_per_method_and_sensor_count() {
    let dir = out_dir("bench-scaling-table");
    let o = small_run(&dir, false);
    let stdout = String::from_utf8_lossy(&o.stdout);
    for method in ["sekf", "aekf"] {
        for sensors in [2, 4] {
            let title = format!("\n{method}, {sensors} sensors (tune full;");
            let start = stdout
                .find(&title)
                .unwrap_or_else(|| panic!("no table {title:?} in\n{stdout}"));
            // Title, header, then one row per size: tracks and five numbers (or "-").
            let sizes: Vec<u64> = stdout[start + 1..]
                .lines()
                .skip(2)
                .map_while(|l| {
                    let cols: Vec<&str> = l.split_whitespace().collect();
                    let n = cols.first()?.parse().ok()?;
                    assert_eq!(cols.len(), 6, "{l}");
                    Some(n)
                })
                .collect();
            assert_eq!(sizes, SIZES, "{method}, {sensors} sensors:\n{stdout}");
        }
    }
    assert!(dir.join("scaling.png").is_file() && dir.join("scaling.json").is_file());
}

#[test]
fn bad_options_are_refused_naming_the_option() {
    let dir = out_dir("bench-scaling-refused");
    let out = dir.to_str().expect("utf-8 path");
    for (args, option) in [
        (&["--min-tracks", "0"][..], "--min-tracks"),
        (
            &["--min-tracks", "64", "--max-tracks", "32"][..],
            "--max-tracks",
        ),
        (&["--methods", "sekf,ukf"][..], "--methods"),
        (&["--sensors", "0"][..], "--sensors"),
        (&["--steps", "0"][..], "--steps"),
    ] {
        let mut all = vec!["bench", "scaling", "--out", out];
        all.extend_from_slice(args);
        let o = roadfuse(&all);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} was accepted");
        assert!(stderr.contains(option), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
    assert!(!dir.exists(), "nothing is written for refused options");
}
