//! End to end on a small simulated dataset, through the `roadfuse` binary as a researcher runs
//! it: the shapes of the paper's findings (Results) hold.
//!
//! - overall (`tab:main_results`): LiDAR-only, SEKF and AEKF within 15 % RMSE of one another;
//!   radar-only at least 2× their RMSE with a far lower match rate;
//! - refresh rate (`tab:lidar_refresh_rate_ablation`): RMSE rises as the LiDAR rate falls from
//!   10 to 0.5 Hz;
//! - occlusion (`tab:lidar_occlusion_ablation`): occlusion windows raise the RMSE inside them
//!   and lower the match rate;
//! - `roadfuse report` writes its tables, JSON and figures.
//!
//! The methods use the `sim` tunes of `config/methods.toml` (selected by `roadfuse tune` on the
//! default simulated dataset's calibration split); the dataset here has another seed.

use std::path::{Path, PathBuf};
use std::process::Command;

use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, catches_signal, wait_for};
use serde_json::Value;

fn roadfuse() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn run_ok(args: &[&str]) -> String {
    let out = roadfuse().args(args).output().expect("roadfuse runs");
    assert!(
        out.status.success(),
        "roadfuse {args:?} failed\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// 7 runs (2 calibration, 5 evaluation: 10 evaluation segments), generated once per test binary
/// (as `roadfuse sim --runs 7 --calibration-runs 2 --seed 7` writes it).
fn dataset() -> PathBuf {
    roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(7, 2, 7),
    )
}

/// A command's `--json` results, after checking the document carries their provenance: the
/// build and the dataset the command was given, by its manifest's hash.
fn json(args: &[&str]) -> Value {
    let text = run_ok(args);
    let mut doc: Value =
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}):\n{text}"));
    let p = &doc["provenance"];
    assert_eq!(p["build"]["version"], env!("CARGO_PKG_VERSION"), "{args:?}");
    let at = args
        .iter()
        .position(|a| *a == "--dataset")
        .expect("--dataset");
    assert_eq!(p["dataset"]["path"], args[at + 1], "{args:?}");
    let manifest = std::fs::read(Path::new(args[at + 1]).join("dataset.toml")).expect("manifest");
    assert_eq!(
        p["dataset"]["manifest_fnv1a64"],
        format!("{:016x}", roadfuse_data::fnv1a64(&manifest)),
        "{args:?}"
    );
    doc["results"].take()
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in {v}"))
}

#[test]
fn overall_table_has_the_papers_shape() {
    let ds = dataset();
    let ds = ds.to_str().expect("utf-8");
    let v = json(&["eval", "--dataset", ds, "--tune", "sim", "--json"]);
    let rows = v.as_array().expect("one row per method");
    let get = |m: &str| {
        rows.iter()
            .find(|r| r["method"] == m)
            .unwrap_or_else(|| panic!("no {m} row"))
    };
    let rmse = |m: &str| num(get(m), &["overall", "rmse_mean_m"]);
    let matched = |m: &str| num(get(m), &["overall", "match_rate_mean"]);
    let lidar_like = [rmse("lidar"), rmse("sekf"), rmse("aekf")];
    let lo = lidar_like.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = lidar_like.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "RMSE lidar/sekf/aekf/radar {lidar_like:.3?} {:.3}; match {:.3} {:.3} {:.3} {:.3}",
        rmse("radar"),
        matched("lidar"),
        matched("sekf"),
        matched("aekf"),
        matched("radar")
    );
    assert!(
        hi <= 1.15 * lo,
        "LiDAR-only, SEKF and AEKF RMSE must lie within 15 % of one another: {lidar_like:?}"
    );
    assert!(
        rmse("radar") >= 2.0 * hi,
        "radar-only RMSE {} must be at least twice the others' {hi}",
        rmse("radar")
    );
    let lowest_other = [matched("lidar"), matched("sekf"), matched("aekf")]
        .into_iter()
        .fold(1.0, f64::min);
    assert!(
        matched("radar") < 0.6 * lowest_other,
        "radar-only match rate {} must be far below the others' ({lowest_other})",
        matched("radar")
    );
    // By segment: both kinds are reported for every method.
    for r in rows {
        for kind in ["approach", "depart"] {
            assert!(num(r, &["by_segment", kind, "segments"]) >= 1.0);
        }
    }
}

#[test]
fn rmse_rises_as_the_lidar_rate_falls() {
    let ds = dataset();
    let ds = ds.to_str().expect("utf-8");
    let v = json(&[
        "ablate",
        "rate",
        "--dataset",
        ds,
        "--tune",
        "sim",
        "--sparse-tune",
        "sim_1hz",
        "--rates",
        "10,2,0.5",
        "--json",
    ]);
    let rows = v.as_array().expect("rows");
    assert_eq!(rows.len(), 3 * 3 * 2, "3 rates × 3 methods × 2 tunes");
    for m in ["lidar", "sekf", "aekf"] {
        let at = |hz: f64| {
            rows.iter()
                .find(|r| r["method"] == m && r["tune"] == "sim" && num(r, &["rate_hz"]) == hz)
                .map(|r| num(r, &["rmse_m"]))
                .unwrap_or_else(|| panic!("no {m} row at {hz} Hz"))
        };
        let (a, b, c) = (at(10.0), at(2.0), at(0.5));
        eprintln!("{m}: 10 Hz {a:.3}, 2 Hz {b:.3}, 0.5 Hz {c:.3}");
        assert!(
            a < b && b < c,
            "{m}: RMSE must rise as the rate falls: {a} {b} {c}"
        );
    }
    // The change column is relative to the best row at the same rate, so each rate has a 0.
    for hz in [10.0, 2.0, 0.5] {
        let best = rows
            .iter()
            .filter(|r| num(r, &["rate_hz"]) == hz)
            .map(|r| num(r, &["delta_pct"]))
            .fold(f64::INFINITY, f64::min);
        assert!(best.abs() < 1e-9, "{hz} Hz: smallest Δ {best}");
    }
}

#[test]
fn occlusion_windows_raise_the_rmse_inside_them() {
    let ds = dataset();
    let ds = ds.to_str().expect("utf-8");
    let v = json(&[
        "ablate",
        "occlusion",
        "--dataset",
        ds,
        "--tune",
        "sim",
        "--durations",
        "5",
        "--json",
    ]);
    let rows = v.as_array().expect("rows");
    assert_eq!(rows.len(), 3);
    for r in rows {
        let (d_rmse, d_match) = (num(r, &["rmse_delta_m"]), num(r, &["match_delta"]));
        eprintln!(
            "{}: RMSE {:.3} (Δ {d_rmse:+.3}), match Δ {d_match:+.3}, {} windows",
            r["method"],
            num(r, &["rmse_m"]),
            r["windows"]
        );
        assert!(num(r, &["windows"]) >= 20.0, "3 starts × 10 segments");
        assert!(d_rmse > 0.0, "{}: occlusion must raise RMSE", r["method"]);
        assert!(
            d_match <= 0.0,
            "{}: occlusion must not raise the match rate",
            r["method"]
        );
    }
}

#[test]
fn report_writes_tables_json_and_figures() {
    let ds = dataset();
    let ds = ds.to_str().expect("utf-8");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join("experiments-report");
    let _ = std::fs::remove_dir_all(&out);
    let o = out.to_str().expect("utf-8");
    run_ok(&[
        "report",
        "--dataset",
        ds,
        "--out",
        o,
        "--sections",
        "eval",
        "--tunes",
        "sim,sim_1hz",
    ]);
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for needle in [
        "## Overall",
        "## By segment",
        "error_clouds.png",
        "birdseye.png",
    ] {
        assert!(md.contains(needle), "report.md lacks {needle}:\n{md}");
    }
    for f in ["error_clouds.png", "birdseye.png"] {
        let bytes = std::fs::read(out.join(f)).expect("figure");
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{f} is a PNG");
    }
    let eval: Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).expect("eval.json"))
            .expect("JSON");
    assert_eq!(eval.as_array().map(Vec::len), Some(4));
    // Where it comes from: the build, the command, the machine, the data and the parameters.
    assert!(md.contains("## Provenance"), "{md}");
    assert!(
        md.contains(&format!("roadfuse {}", env!("CARGO_PKG_VERSION"))),
        "{md}"
    );
    let p: Value = serde_json::from_slice(
        &std::fs::read(out.join("provenance.json")).expect("provenance.json"),
    )
    .expect("JSON");
    let p = &p["provenance"];
    let args: Vec<&str> = p["build"]["command_line"]
        .as_array()
        .expect("command line")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(&args[1..3], ["report", "--dataset"], "{p}");
    assert!(
        p["build"]["machine"]["cores"]
            .as_u64()
            .is_some_and(|c| c >= 1),
        "{p}"
    );
    let manifest = std::fs::read(Path::new(ds).join("dataset.toml")).expect("manifest");
    let fnv = manifest.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    });
    assert_eq!(p["dataset"]["manifest_fnv1a64"], format!("{fnv:016x}"));
    // config/methods.toml, [tune.sim.aekf]: gate = 16.0.
    assert_eq!(
        p["config"]["methods"]["tune"]["sim"]["aekf"]["gate"], 16.0,
        "the sim tune's AEKF gate: {p}"
    );
    // θ in use, per radar, and the simulator's options read back from the dataset.
    assert!(
        p["calibration"]["radars"]["radar"]["dx_m"].is_number(),
        "{p}"
    );
    assert!(
        md.contains("roadfuse sim, seed 7, 7 runs of which 2 calibration"),
        "{md}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn calibrate_writes_a_theta_the_radar_driver_reads() {
    let ds = dataset();
    // Written beside, not into, the shared dataset.
    let out_dir = roadfuse_testkit::fresh_dir(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        "experiments-calibrate",
    );
    std::fs::create_dir_all(&out_dir).expect("output folder");
    let out = out_dir.join("estimated-calibration.toml");
    let v = json(&[
        "calibrate",
        "--dataset",
        ds.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
        "--json",
    ]);
    // One estimate per radar of the dataset; the simulator's has one, `radar`.
    assert_eq!(v["radars"].as_array().map(Vec::len), Some(1));
    let v = v["radars"][0].clone();
    assert_eq!(v["radar"]["name"], "radar");
    let text = std::fs::read_to_string(&out).expect("calibration file written");
    let file: toml::Value = toml::from_str(&text).expect("TOML");
    for (key, json_key) in [("dx_m", "dx_m"), ("dy_m", "dy_m"), ("yaw_rad", "yaw_rad")] {
        let written = file["radar"][key].as_float().expect("float");
        let reported = num(&v, &["result", "theta", json_key]);
        assert!(
            (written - reported).abs() <= 1e-12 * reported.abs().max(1.0),
            "{key}"
        );
    }
    // The estimate explains the radar–LiDAR pairs better than no calibration, and lands near the
    // simulator's truth (2 calibration runs only: looser than the 15-run figures).
    let j = num(&v, &["result", "objective"]);
    let j0 = num(&v, &["identity_objective"]);
    assert!(j < j0, "J at the estimate {j} must beat the identity {j0}");
    let err = v["error"].as_array().expect("truth is known");
    let e: Vec<f64> = err.iter().map(|x| x.as_f64().expect("number")).collect();
    eprintln!(
        "θ error: {:.3} m, {:.3} m, {:.3}°, {:.1} ms",
        e[0], e[1], e[2], e[3]
    );
    assert!(
        e[0] < 1.0 && e[1] < 1.0 && e[2] < 1.0 && e[3] < 150.0,
        "{e:?}"
    );
}

#[test]
fn ctrl_c_stops_a_long_experiment_cleanly() {
    let ds = dataset();
    let ds = ds.to_str().expect("utf-8");
    let child = ChildGuard::spawn(
        roadfuse()
            .args([
                "ablate",
                "occlusion",
                "--dataset",
                ds,
                "--tune",
                "sim",
                "--json",
            ])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped()),
    );
    // Interrupt it as a terminal would, once it catches SIGINT (its stop handler is installed
    // before the experiment starts its jobs).
    let pid = child.id();
    wait_for("ablate installs its SIGINT handler", WATCHDOG, || {
        catches_signal(pid, libc::SIGINT).then_some(())
    });
    child.signal(libc::SIGINT);
    let out = child.output_with_deadline("the interrupted experiment exits", WATCHDOG);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "an interrupted experiment does not report success"
    );
    assert!(
        stderr.contains("interrupted"),
        "says why it stopped:\n{stderr}"
    );
    assert!(
        out.stdout.is_empty(),
        "no partial table is printed as if complete"
    );
}
