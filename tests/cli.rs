//! The `roadfuse` binary as a user runs it: configuration validation with every error listed,
//! and the default job.

use std::path::Path;
use std::process::Command;

fn roadfuse() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

/// Runs `cmd`, which must fail, and returns its stderr.
fn failing_stderr(cmd: &mut Command) -> String {
    let out = cmd.output().expect("runs");
    assert!(!out.status.success(), "{cmd:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn shipped_configuration_validates() {
    let out = roadfuse().arg("validate").output().expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // 4 full-rate tables + 3 at 1 Hz, for the paper and for the simulator, and the 4
    // constant-velocity tables of the `cv` tune.
    assert!(
        stdout.contains("2 sensors (each with a driver), 18 method tables resolve, runtime.toml has 2 process blocks"),
        "{stdout}"
    );
}

#[test]
fn broken_configuration_lists_every_error_with_its_file() {
    let dir = std::env::temp_dir().join(format!("roadfuse-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let sensors = std::fs::read_to_string(shipped.join("sensors.toml")).expect("shipped");
    std::fs::write(
        dir.join("sensors.toml"),
        sensors.replace("sigma_m = 0.5", "sigma_m = -0.5"),
    )
    .expect("write");
    std::fs::write(dir.join("tracker.toml"), "[limits]\nconfirm_hits = 0\n").expect("write");
    std::fs::copy(shipped.join("methods.toml"), dir.join("methods.toml")).expect("copy");
    std::fs::write(
        dir.join("runtime.toml"),
        "[process.tracker]\nfifo_priority = 100\n",
    )
    .expect("write");
    let stderr = failing_stderr(roadfuse().args([
        "--config-dir",
        dir.to_str().expect("utf-8 path"),
        "validate",
    ]));
    assert!(stderr.contains("3 configuration errors"), "{stderr}");
    assert!(
        stderr.contains("runtime.toml: process.tracker.fifo_priority: 100 is outside 1..=99"),
        "{stderr}"
    );
    assert!(
        stderr.contains("sensors.toml: sensor[1].sigma_m: must be in (0, 1000], got -0.5"),
        "{stderr}"
    );
    assert!(
        stderr.contains("tracker.toml: limits.confirm_hits: must be in [1, 1000], got 0"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn missing_configuration_folder_is_named() {
    let stderr = failing_stderr(roadfuse().args([
        "--config-dir",
        "/nonexistent/roadfuse-config",
        "validate",
    ]));
    assert!(
        stderr.contains("/nonexistent/roadfuse-config/sensors.toml"),
        "{stderr}"
    );
}

#[test]
fn the_demo_tracks_every_target_with_every_method() {
    let out = roadfuse()
        .args(["demo", "--targets", "6", "--steps", "120"])
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for method in ["lidar", "radar", "sekf", "aekf"] {
        let row = stdout
            .lines()
            .find(|l| l.starts_with(method))
            .unwrap_or_else(|| panic!("no row for {method}:\n{stdout}"));
        // The "matched" column: every target within 5 m of a confirmed track at least 95 % of
        // the time.
        let matched: f64 = row
            .split_whitespace()
            .find_map(|w| w.strip_suffix('%'))
            .and_then(|w| w.parse().ok())
            .unwrap_or_else(|| panic!("no matched column in {row:?}"));
        assert!(matched >= 95.0, "{row}");
    }
}

/// Two runs, one of them for calibration (`roadfuse sim --runs 2 --calibration-runs 1 --seed
/// 4`), generated once for this binary.
fn small_dataset() -> std::path::PathBuf {
    roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(2, 1, 4),
    )
}

fn temp(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("roadfuse-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn default_job_generates_the_default_scenario_once_and_runs_the_pipeline() {
    let cache = temp("cache");
    // The default job writes out/ under the working folder: a temporary one, so a test run
    // leaves the checkout's out/ alone; the configuration is the shipped one.
    let cwd = temp("cwd");
    std::fs::create_dir_all(&cwd).expect("working folder");
    let out_dir = cwd.join("out");
    let run = || {
        let out = roadfuse()
            .current_dir(&cwd)
            .env(
                "ROADFUSE_CONFIG_DIR",
                Path::new(env!("CARGO_MANIFEST_DIR")).join("config"),
            )
            .env("ROADFUSE_CACHE_DIR", &cache)
            .output()
            .expect("runs");
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let log = std::fs::read(out_dir.join("tracks_run02.csv")).expect("track log of run02");
        (stdout, log)
    };
    let (first, log1) = run();
    assert!(first.contains("(generated now)"), "{first}");
    // The default scenario's two evaluation runs, each through the three processes.
    for r in ["run02", "run03"] {
        let line = first
            .lines()
            .find(|l| l.starts_with(&format!("{r}:")))
            .unwrap_or_else(|| panic!("no summary for {r}:\n{first}"));
        assert!(
            line.contains("confirmed tracks") && line.contains(" 0 late"),
            "{line}"
        );
    }
    for metric in [
        "transport_radar",
        "transport_lidar",
        "scheduler_wait",
        "update_loop",
        "track_published",
    ] {
        assert!(
            first.lines().any(|l| l.starts_with(metric)),
            "no {metric} row:\n{first}"
        );
    }
    assert!(first.contains("outputs: "), "{first}");
    assert!(
        first.contains("(replay: "),
        "the latency table says it is replay: {first}"
    );
    // What it achieved, equal to the in-process evaluation of the same runs (`roadfuse eval`,
    // the path the process pipeline is proven bit-identical to).
    let accuracy = first
        .lines()
        .find(|l| l.starts_with("accuracy against the dataset's reference"))
        .unwrap_or_else(|| panic!("no accuracy line:\n{first}"));
    let dataset = first
        .lines()
        .find_map(|l| l.strip_prefix("default scenario: "))
        .and_then(|l| l.strip_suffix(" (generated now)"))
        .unwrap_or_else(|| panic!("no dataset line:\n{first}"));
    let eval = roadfuse()
        .args(["eval", "--methods", "aekf", "--json", "--dataset", dataset])
        .output()
        .expect("eval");
    assert!(eval.status.success(), "{eval:?}");
    let v: serde_json::Value = serde_json::from_slice(&eval.stdout).expect("JSON");
    let o = &v["results"][0]["overall"];
    let want = format!(
        "target RMSE {:.3} m averaged over segments, {:.3} m pooled; match rate {:.3}",
        o["rmse_mean_m"].as_f64().expect("rmse"),
        o["pooled"]["rmse_m"].as_f64().expect("pooled"),
        o["match_rate_mean"].as_f64().expect("match")
    );
    assert!(accuracy.contains(&want), "{accuracy}\nwant: {want}");
    assert!(accuracy.contains("MOTA"), "{accuracy}");
    let png = std::fs::read(out_dir.join("birdseye_run02.png")).expect("bird's-eye PNG");
    assert!(png.starts_with(b"\x89PNG"), "a PNG");
    assert!(first.contains("bird's-eye view: "), "{first}");
    let (second, log2) = run();
    assert!(second.contains("(cached)"), "{second}");
    assert!(
        log1 == log2,
        "same data, same pipeline: identical track logs"
    );
    std::fs::remove_dir_all(&cache).ok();
    std::fs::remove_dir_all(&cwd).ok();
}

#[test]
fn sim_writes_a_dataset_and_prints_its_summary() {
    let out_dir = temp("sim");
    let out = roadfuse()
        .args([
            "sim",
            "--runs",
            "2",
            "--calibration-runs",
            "1",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&out_dir)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("runs 2, segments 4"), "{stdout}");
    assert!(stdout.contains("below confidence 0.2"), "{stdout}");
    assert!(stdout.contains("by motion bin: stationary"), "{stdout}");
    for f in [
        "dataset.toml",
        "run01/radar.csv",
        "run02/lidar.csv",
        "truth/calibration.toml",
    ] {
        assert!(out_dir.join(f).is_file(), "{f} missing");
    }
    std::fs::remove_dir_all(&out_dir).ok();
}

#[test]
fn sim_config_errors_name_the_file_and_every_key() {
    let dir = temp("simcfg");
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = dir.join("sim.toml");
    std::fs::write(&cfg, "[radar]\nsigma_m = -1.0\ndetection_prob = 1.5\n").expect("write");
    let stderr = failing_stderr(
        roadfuse()
            .args(["sim", "--runs", "1", "--out"])
            .arg(dir.join("out"))
            .arg("--config")
            .arg(&cfg),
    );
    assert!(stderr.contains("sim.toml"), "{stderr}");
    assert!(
        stderr.contains("radar.sigma_m: must be > 0, got -1"),
        "{stderr}"
    );
    assert!(
        stderr.contains("radar.detection_prob: must be in [0, 1], got 1.5"),
        "{stderr}"
    );
    std::fs::write(&cfg, "[radar]\nsigma = 1.0\n").expect("write");
    let stderr = failing_stderr(
        roadfuse()
            .args(["sim", "--runs", "1", "--config"])
            .arg(&cfg)
            .arg("--out")
            .arg(dir.join("out")),
    );
    assert!(stderr.contains("unknown field `sigma`"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn eval_prints_the_overall_and_by_segment_tables_and_json() {
    let ds = small_dataset();
    let o = roadfuse()
        .args(["eval", "--dataset"])
        .arg(&ds)
        .output()
        .expect("eval");
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for method in ["lidar", "radar", "sekf", "aekf"] {
        // One evaluation run: 2 segments overall, 1 approach and 1 depart.
        let overall = stdout
            .lines()
            .find(|l| l.starts_with(method) && l.split_whitespace().nth(1) == Some("2"))
            .unwrap_or_else(|| panic!("no overall row for {method}:\n{stdout}"));
        let rmse: f64 = overall
            .split_whitespace()
            .nth(2)
            .and_then(|v| v.parse().ok())
            .expect("RMSE");
        assert!(rmse > 0.0 && rmse < 5.0, "{overall}");
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with(method) && l.contains("approach"))
        );
        assert!(
            stdout
                .lines()
                .any(|l| l.starts_with(method) && l.contains("depart"))
        );
    }
    let o = roadfuse()
        .args(["eval", "--methods", "lidar,aekf", "--json", "--dataset"])
        .arg(&ds)
        .output()
        .expect("eval --json");
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_str(&text).expect("eval --json is JSON");
    let methods: Vec<&str> = v["results"]
        .as_array()
        .expect("a result per method")
        .iter()
        .filter_map(|r| r["method"].as_str())
        .collect();
    assert_eq!(methods, ["lidar", "aekf"], "{text}");
    assert!(v["results"][1]["by_segment"].is_object(), "{text}");
    // The provenance (issue 16): the build, the command line, the dataset with the simulator's
    // seed and split it was generated with, θ, the scoring and every method's parameters.
    let p = &v["provenance"];
    assert_eq!(p["build"]["version"], env!("CARGO_PKG_VERSION"));
    let commit = p["build"]["commit"].as_str().expect("commit");
    assert!(
        commit == "unknown"
            || (commit.len() == 12 && commit.bytes().all(|b| b.is_ascii_hexdigit())),
        "{commit}"
    );
    let line: Vec<&str> = p["build"]["command_line"]
        .as_array()
        .expect("command line")
        .iter()
        .filter_map(|a| a.as_str())
        .collect();
    assert_eq!(line[1..4], ["eval", "--methods", "lidar,aekf"], "{line:?}");
    assert!(
        p["build"]["machine"]["cores"]
            .as_u64()
            .is_some_and(|c| c >= 1)
    );
    assert_eq!(p["dataset"]["path"], ds.to_str().expect("utf-8"));
    let sim = &p["dataset"]["generated_with"];
    assert_eq!(
        (&sim["runs"], &sim["calibration_runs"], &sim["seed"]),
        (&2.into(), &1.into(), &4.into())
    );
    assert!(
        p["calibration"]["radars"]["radar"]["dx_m"].is_number(),
        "{p}"
    );
    assert_eq!(p["scoring"]["target"]["gate_m"], 5.0);
    let aekf_full = &p["config"]["methods"]["tune"]["full"]["aekf"];
    assert!(
        aekf_full.is_object(),
        "the full tune's AEKF parameters: {p}"
    );
    assert!(
        p["config"]["sensors"]["sensor"]
            .as_array()
            .is_some_and(|s| s.len() >= 2),
        "{p}"
    );
    let bad = roadfuse()
        .args(["eval", "--methods", "kalman", "--dataset"])
        .arg(&ds)
        .output()
        .expect("runs");
    assert!(!bad.status.success());
    // Refused by the command line itself, with the values it takes (they are in --help too).
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.contains("invalid value 'kalman' for '--methods <METHODS>'")
            && stderr.contains("[possible values: lidar, radar, sekf, aekf]"),
        "{stderr}"
    );
}

/// A dataset whose runs are all in one split (what `sim --runs 5` made before the split
/// scaled with the runs): every experiment command that scores the other split refuses it
/// with a non-zero exit and the fix, instead of printing a table of "–".
#[test]
fn experiments_refuse_a_selection_without_runs_to_score() {
    let dir = temp("nosplit");
    let ds = dir.join("d");
    let sim = roadfuse()
        .args(["sim", "--runs", "2", "--seed", "5", "--out"])
        .arg(&ds)
        .output()
        .expect("sim");
    assert!(sim.status.success(), "{sim:?}");
    let manifest = ds.join("dataset.toml");
    let text = std::fs::read_to_string(&manifest).expect("manifest");
    // The default split of two runs: one of each.
    assert_eq!(text.matches("split = \"calibration\"").count(), 1, "{text}");
    assert_eq!(text.matches("split = \"evaluation\"").count(), 1, "{text}");

    let all_calibration = text.replace("split = \"evaluation\"", "split = \"calibration\"");
    std::fs::write(&manifest, &all_calibration).expect("write");
    let want = format!("{} has no evaluation runs", ds.display());
    let report_out = dir.join("report");
    let commands: [Vec<std::ffi::OsString>; 3] = [
        vec!["eval".into(), "--dataset".into(), ds.clone().into()],
        vec![
            "ablate".into(),
            "rate".into(),
            "--dataset".into(),
            ds.clone().into(),
        ],
        vec![
            "report".into(),
            "--dataset".into(),
            ds.clone().into(),
            "--out".into(),
            report_out.clone().into(),
        ],
    ];
    for args in &commands {
        let stderr = failing_stderr(roadfuse().args(args));
        assert!(stderr.contains(&want), "{args:?}: {stderr}");
        assert!(stderr.contains("--calibration-runs"), "the fix: {stderr}");
    }

    let all_evaluation = text.replace("split = \"calibration\"", "split = \"evaluation\"");
    std::fs::write(&manifest, &all_evaluation).expect("write");
    let stderr = failing_stderr(
        roadfuse()
            .args(["tune", "--method", "lidar", "--dataset"])
            .arg(&ds),
    );
    assert!(
        stderr.contains(&format!("{} has no calibration runs", ds.display())),
        "{stderr}"
    );

    // A split asked for that leaves no evaluation run is refused before anything is written.
    let stderr = failing_stderr(
        roadfuse()
            .args(["sim", "--runs", "4", "--calibration-runs", "4", "--out"])
            .arg(dir.join("none")),
    );
    assert!(
        stderr
            .contains("--calibration-runs 4 leaves no evaluation run of --runs 4: give at most 3"),
        "{stderr}"
    );
    assert!(!dir.join("none").exists(), "nothing written");
    std::fs::remove_dir_all(&dir).ok();
}

/// `-v` logs debug lines, `-q` only warnings; logs piped to a file carry no ANSI colour codes
/// (colour is for terminals, and never with `NO_COLOR`).
#[test]
fn verbosity_flags_set_the_log_level_and_piped_logs_have_no_colour() {
    let stderr_of = |args: &[&str]| {
        let out = roadfuse()
            .env_remove("RUST_LOG")
            .env_remove("NO_COLOR")
            .args(args)
            .output()
            .expect("runs");
        assert!(out.status.success(), "{args:?}: {out:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let verbose = stderr_of(&["-v", "validate"]);
    assert!(verbose.contains("loading the configuration"), "{verbose}");
    assert!(verbose.contains("DEBUG"), "{verbose}");
    assert!(
        !verbose.contains('\u{1b}'),
        "ANSI escape in piped logs: {verbose:?}"
    );
    let default = stderr_of(&["validate"]);
    assert!(!default.contains("loading the configuration"), "{default}");
    let quiet = stderr_of(&["validate", "--quiet"]);
    assert!(quiet.is_empty(), "{quiet}");
    let stderr = failing_stderr(roadfuse().args(["-q", "-v", "validate"]));
    assert!(stderr.contains("cannot be used with"), "{stderr}");
}

/// The process commands (`tracker`, the drivers) are not in the top-level command list but
/// are named below it and still run; shell completions and man pages are generated from the
/// same command tree.
#[test]
fn help_hides_the_process_commands_and_completions_and_man_pages_are_generated() {
    let out = roadfuse().arg("--help").output().expect("runs");
    let help = String::from_utf8_lossy(&out.stdout);
    let commands: Vec<&str> = help
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert!(
        commands.contains(&"eval") && commands.contains(&"completions"),
        "{help}"
    );
    for hidden in [
        "tracker",
        "radar-driver",
        "cv-bridge",
        "udp-ingest",
        "synth-driver",
        "probe",
    ] {
        assert!(!commands.contains(&hidden), "{hidden} listed: {help}");
    }
    assert!(help.contains("Process commands"), "{help}");
    let out = roadfuse()
        .args(["tracker", "--help"])
        .output()
        .expect("runs");
    assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("--method"));

    let out = roadfuse()
        .args(["completions", "bash"])
        .output()
        .expect("runs");
    let script = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{out:?}");
    assert!(
        script.contains("_roadfuse()") && script.contains("complete "),
        "{script}"
    );
    assert!(
        script.contains("--calibration-runs"),
        "subcommand options completed"
    );

    let out = roadfuse().arg("man").output().expect("runs");
    let page = String::from_utf8_lossy(&out.stdout);
    assert!(
        page.starts_with(".ie") || page.contains(".TH roadfuse"),
        "{page}"
    );
    let dir = temp("man");
    let out = roadfuse()
        .args(["man", "--out"])
        .arg(&dir)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{out:?}");
    let eval = std::fs::read_to_string(dir.join("roadfuse-eval.1")).expect("eval page");
    assert!(
        eval.contains("scene\\-seen\\-within") || eval.contains("scene-seen-within"),
        "{eval}"
    );
    assert!(
        !dir.join("roadfuse-tracker.1").exists(),
        "no page for a hidden command"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// Ctrl-C (SIGINT) ends a command with the shell's convention, 130, once it has stopped
/// cleanly: here a real-time run that would take minutes, signalled once it has installed its
/// handler.
#[test]
fn ctrl_c_exits_130() {
    use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, catches_signal, wait_for};
    let ds = small_dataset();
    let out = temp("sigint");
    let child = ChildGuard::spawn(
        roadfuse()
            .args(["run", "--run", "run02", "--realtime", "--dataset"])
            .arg(&ds)
            .arg("--out")
            .arg(&out)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped()),
    );
    let pid = child.id();
    wait_for("roadfuse run installs its signal handler", WATCHDOG, || {
        catches_signal(pid, libc::SIGINT).then_some(())
    });
    child.signal(libc::SIGINT);
    let o = child.output_with_deadline("the interrupted run exits", WATCHDOG);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    std::fs::remove_dir_all(&out).ok();
}

/// `validate --json` and `replay --json` print one JSON document on stdout; an invalid
/// configuration gives `valid: false` with every problem and a non-zero exit.
#[test]
fn validate_and_replay_print_json() {
    let out = roadfuse()
        .args(["validate", "--json"])
        .output()
        .expect("runs");
    assert!(out.status.success(), "{out:?}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["valid"], true);
    assert_eq!(v["sensors"], 2);
    assert_eq!(v["method_tables"], 18);
    assert_eq!(v["problems"].as_array().map(Vec::len), Some(0));

    let missing = temp("nojsoncfg");
    let out = roadfuse()
        .arg("--config-dir")
        .arg(&missing)
        .args(["validate", "--json"])
        .output()
        .expect("runs");
    assert!(!out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["valid"], false);
    let problems: Vec<&str> = v["problems"]
        .as_array()
        .expect("problems")
        .iter()
        .filter_map(|p| p.as_str())
        .collect();
    for f in ["sensors.toml", "tracker.toml", "methods.toml"] {
        assert!(problems.iter().any(|p| p.contains(f)), "{f}: {problems:?}");
    }

    let ds = small_dataset();
    let out = roadfuse()
        .args(["replay", "--json", "--dataset"])
        .arg(&ds)
        .output()
        .expect("runs");
    assert!(out.status.success(), "{out:?}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON only on stdout");
    assert_eq!(
        doc["provenance"]["dataset"]["path"],
        ds.to_str().expect("utf-8")
    );
    let v = &doc["results"];
    let methods: Vec<&str> = v["methods"]
        .as_array()
        .expect("methods")
        .iter()
        .filter_map(|m| m["method"].as_str())
        .collect();
    assert_eq!(methods, ["lidar", "radar", "sekf", "aekf"]);
    assert_eq!(v["runs"], 1, "the one evaluation run");
    assert!(
        v["methods"][3]["match_rate_mean"]
            .as_f64()
            .is_some_and(|m| m > 0.5),
        "{v}"
    );
}

/// `dataset check` on a good dataset prints its summary and says it is valid; on a broken one
/// it still prints the summary, lists every problem with its file, line and field, and exits 1.
#[test]
fn dataset_check_validates_a_good_and_a_broken_dataset() {
    let shared = small_dataset();
    let out = roadfuse()
        .args(["dataset", "check"])
        .arg(&shared)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("2 runs (1 calibration, 1 evaluation)"),
        "{stdout}"
    );
    assert!(stdout.contains("2 with ground truth"), "{stdout}");
    assert!(stdout.contains("the dataset is valid"), "{stdout}");

    let dir = temp("dscheck");
    let ds = roadfuse_testkit::dataset::private_copy(&shared, &dir.join("d"));
    // A bad number on the third data row of run01's LiDAR file (line 4), and a missing file.
    let lidar = ds.join("run01/lidar.csv");
    let text = std::fs::read_to_string(&lidar).expect("lidar.csv");
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut cells: Vec<String> = lines[3].split(',').map(str::to_owned).collect();
    cells[1] = "east".into();
    lines[3] = cells.join(",");
    std::fs::write(&lidar, lines.join("\n") + "\n").expect("write");
    std::fs::remove_file(ds.join("run02/cv_gnss.csv")).expect("remove");
    let out = roadfuse()
        .args(["dataset", "check"])
        .arg(&ds)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stdout}{stderr}");
    assert!(
        stdout.contains("run01"),
        "the summary is still printed: {stdout}"
    );
    assert!(stderr.contains("2 problems"), "{stderr}");
    assert!(
        stderr.contains("run01/lidar.csv:4: field `x_m`"),
        "file, line and field: {stderr}"
    );
    assert!(stderr.contains("run02/cv_gnss.csv"), "{stderr}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `tune --into DIR` adds the tune to a configuration folder, which then runs it as it is;
/// the same tune again is refused and leaves the file alone.
#[test]
fn a_tune_written_into_a_configuration_folder_is_usable_as_it_is() {
    let ds = small_dataset();
    let dir = temp("tuneinto");
    let cfg = dir.join("config");
    roadfuse_testkit::copy_config(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config"), &cfg);
    let grid = dir.join("grid.toml");
    std::fs::write(
        &grid,
        "gate = [16.0, 28.0]\nsigma_a_mps2 = [2.5]\nsigma_yaw_rate_radps = [0.25]\nsigma_radar_m = [4.0]\nsigma_lidar_m = [0.5]\n",
    )
    .expect("grid");
    let tune = || {
        roadfuse()
            .args(["tune", "--method", "lidar", "--name", "mine", "--grid"])
            .arg(&grid)
            .arg("--into")
            .arg(&cfg)
            .arg("--dataset")
            .arg(&ds)
            .output()
            .expect("tune")
    };
    let out = tune();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("added [tune.mine.lidar]"), "{stderr}");
    let written = std::fs::read_to_string(cfg.join("methods.toml")).expect("methods");
    assert!(written.contains("[tune.mine.lidar]"), "{written}");

    let out = roadfuse()
        .arg("--config-dir")
        .arg(&cfg)
        .args([
            "eval",
            "--tune",
            "mine",
            "--methods",
            "lidar",
            "--json",
            "--dataset",
        ])
        .arg(&ds)
        .output()
        .expect("eval");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["results"][0]["tune"], "mine");
    // The provenance records the tune's parameters as they were used.
    let used = &v["provenance"]["config"]["methods"]["tune"]["mine"]["lidar"];
    assert!(used.is_object(), "{v}");

    let again = tune();
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success());
    assert!(stderr.contains("already has [tune.mine.lidar]"), "{stderr}");
    assert_eq!(
        std::fs::read_to_string(cfg.join("methods.toml")).expect("methods"),
        written,
        "unchanged"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// `run --json`: one JSON document on stdout with every run's counters and outputs and the
/// accuracy; the human lines go to stderr.
#[test]
fn run_prints_json() {
    let ds = small_dataset();
    let out = temp("runjson");
    let o = roadfuse()
        .args(["run", "--json", "--dataset"])
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).expect("JSON only on stdout");
    assert_eq!(
        doc["provenance"]["dataset"]["path"],
        ds.to_str().expect("utf-8")
    );
    let v = &doc["results"];
    assert_eq!(v["runs"][0]["run"], "run02", "the evaluation run: {v}");
    let steps: u64 = v["runs"][0]["counters"]["steps"]
        .as_str()
        .and_then(|s| s.parse().ok())
        .expect("steps counter");
    assert!(steps > 100, "{v}");
    assert!(
        std::path::Path::new(v["runs"][0]["track_log"].as_str().expect("path")).is_file(),
        "{v}"
    );
    assert!(
        v["accuracy"]["match_rate_mean"]
            .as_f64()
            .is_some_and(|m| m > 0.5),
        "{v}"
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("roadfuse run: 1 run(s)"), "{stderr}");
    std::fs::remove_dir_all(&out).ok();
}
