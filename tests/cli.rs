//! The `roadfuse` binary as a user runs it: configuration validation with every error listed,
//! and the default job.

use std::path::Path;
use std::process::Command;

fn roadfuse() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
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
    // 4 full-rate tables + 3 at 1 Hz.
    assert!(
        stdout.contains("2 sensors, 7 method tables resolve"),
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
    let out = roadfuse()
        .args([
            "--config-dir",
            dir.to_str().expect("utf-8 path"),
            "validate",
        ])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("2 configuration errors"), "{stderr}");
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
    let out = roadfuse()
        .args(["--config-dir", "/nonexistent/roadfuse-config", "validate"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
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
