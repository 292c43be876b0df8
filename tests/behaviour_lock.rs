//! The behaviour lock of the structural refactor (issue 12): on a fixed simulated dataset, the
//! track log of every method through the process pipeline (`roadfuse run`) and the output of
//! results of `roadfuse eval --json` hash to the values they had before the first file moved.
//!
//! The test speaks only to the `roadfuse` binary, the interface that stays put while the code
//! behind it is rearranged; a refactor that changes one bit of a track or of a score fails here.
//! A deliberate change of behaviour updates the expected hashes in the same commit, and says why.

use std::path::{Path, PathBuf};
use std::process::Command;

/// 64-bit FNV-1a: small, dependency-free, and stable across Rust versions (unlike the std
/// hasher, whose algorithm is unspecified).
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

#[test]
fn fnv1a_matches_the_published_test_vectors() {
    // The reference values of the FNV specification's test suite.
    assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
}

fn roadfuse(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .args(args)
        .output()
        .expect("roadfuse runs");
    assert!(
        out.status.success(),
        "roadfuse {args:?} failed\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn temp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("behaviour-lock-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The expected hashes, recorded on main before the refactor (commit a8b6365's behaviour).
const EXPECTED_TRACK_LOGS: [(&str, u64); 4] = [
    ("lidar", 0x82a9_1f9a_6f72_bce5),
    ("radar", 0x9a41_67ca_b62c_9782),
    ("sekf", 0xfb0d_5423_c9fa_b8fe),
    ("aekf", 0xf22a_6eba_bbec_e3f1),
];
/// Re-recorded when the eval JSON gained the pooled RMSE and the whole-scene metrics (issue 15;
/// the track logs above did not change), and again when the scene score left out tracks on
/// present but uncounted ("don't care") vehicles and counted them (`ignored_tracks`; the track
/// logs again unchanged). Re-recorded once more when `eval --json` put its results beside their
/// provenance (issue 16), now hashing the results in canonical form: the results before (b3ecb1e)
/// and of the new document parsed to equal JSON values.
const EXPECTED_EVAL_JSON: u64 = 0x79ec_b1b1_2d3d_8c76;

#[test]
fn track_logs_of_every_method_and_eval_json_are_unchanged() {
    let ds = temp("dataset");
    let ds_s = ds.to_str().expect("utf-8 temp path");
    roadfuse(&[
        "sim",
        "--out",
        ds_s,
        "--runs",
        "2",
        "--calibration-runs",
        "1",
        "--seed",
        "12",
    ]);
    let mut got = Vec::new();
    for (method, _) in EXPECTED_TRACK_LOGS {
        let out = temp(&format!("out-{method}"));
        let out_s = out.to_str().expect("utf-8 temp path");
        roadfuse(&[
            "run",
            "--dataset",
            ds_s,
            "--run",
            "run01",
            "--method",
            method,
            "--out",
            out_s,
        ]);
        let log = std::fs::read(out.join("tracks_run01.csv")).expect("track log written");
        assert!(log.len() > 1_000, "{method}: a real track log");
        got.push((method, fnv1a(&log)));
        let _ = std::fs::remove_dir_all(&out);
    }
    let json = roadfuse(&["eval", "--dataset", ds_s, "--json"]);
    let doc: serde_json::Value = serde_json::from_str(&json).expect("eval --json is JSON");
    // The provenance names this dataset and its seed; the results are what is locked, in
    // serde_json's canonical form (sorted keys, no whitespace).
    let generated = &doc["provenance"]["dataset"]["generated_with"];
    assert_eq!(generated["seed"], 12, "{json}");
    assert_eq!(generated["runs"], 2, "{json}");
    let results = &doc["results"];
    assert!(results[0]["overall"].is_object(), "{json}");
    let eval_hash = fnv1a(results.to_string().as_bytes());
    let _ = std::fs::remove_dir_all(&ds);
    let shown: Vec<String> = got
        .iter()
        .map(|(m, h)| format!("(\"{m}\", {h:#018x})"))
        .collect();
    let report = format!(
        "track logs: [{}], eval --json: {eval_hash:#018x}",
        shown.join(", ")
    );
    assert_eq!(got, EXPECTED_TRACK_LOGS, "{report}");
    assert_eq!(eval_hash, EXPECTED_EVAL_JSON, "{report}");
}
