//! The systemd units in deploy/systemd cannot drift from the binaries: every flag an
//! `ExecStart=` passes exists in that process's `--help`, every flag the process requires is
//! passed, every `${VAR}` is set in deploy/etc/roadfuse.env, the units carry the supervision,
//! resource and hardening settings the deployment relies on, and `systemd-analyze verify`
//! accepts them (skipped, with the reason printed, where it is not installed).

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy")
}

/// A unit file as `(section, key) -> values` (a key may repeat), comments and blanks dropped.
fn parse_unit(path: &Path) -> BTreeMap<(String, String), Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    let mut section = String::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(';') {
            continue;
        }
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = s.to_owned();
            continue;
        }
        let (k, v) = line
            .split_once('=')
            .unwrap_or_else(|| panic!("{}:{}: not key=value: {line}", path.display(), n + 1));
        assert!(
            !line.ends_with('\\'),
            "{}:{}: keep ExecStart on one line",
            path.display(),
            n + 1
        );
        out.entry((section.clone(), k.trim().to_owned()))
            .or_default()
            .push(v.trim().to_owned());
    }
    out
}

fn services() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(deploy().join("systemd"))
        .expect("deploy/systemd")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "service"))
        .collect();
    v.sort();
    v
}

/// The `--long` flags a help text lists, and the ones its usage line requires.
fn help_flags(sub: &str) -> (BTreeSet<String>, BTreeSet<String>) {
    let o = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .args([sub, "--help"])
        .output()
        .expect("run roadfuse --help");
    assert!(o.status.success(), "roadfuse {sub} --help failed");
    let help = String::from_utf8_lossy(&o.stdout).into_owned();
    let flags_in = |text: &str| -> BTreeSet<String> {
        text.split(|c: char| c.is_whitespace() || matches!(c, ',' | '[' | ']' | '=' | '<' | '>'))
            .filter(|t| t.starts_with("--") && t.len() > 2)
            .map(str::to_owned)
            .collect()
    };
    let usage = help
        .lines()
        .find(|l| l.starts_with("Usage:"))
        .unwrap_or_else(|| panic!("no usage line in roadfuse {sub} --help"));
    // Optional flags are inside [..] on the usage line; what is left there is required.
    let required = flags_in(&usage.replace("[OPTIONS]", ""));
    (flags_in(&help), required)
}

fn env_file_keys() -> BTreeSet<String> {
    let path = deploy().join("etc/roadfuse.env");
    std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (k, _) = l
                .split_once('=')
                .unwrap_or_else(|| panic!("roadfuse.env: {l}"));
            k.to_owned()
        })
        .collect()
}

#[test]
fn exec_start_flags_exist_in_the_binaries_help() {
    let env_keys = env_file_keys();
    let units = services();
    let binaries: Vec<String> = units
        .iter()
        .map(|u| {
            let unit = parse_unit(u);
            let exec = &unit[&("Service".to_owned(), "ExecStart".to_owned())];
            assert_eq!(exec.len(), 1, "{}: one ExecStart", u.display());
            let words: Vec<&str> = exec[0].split_whitespace().collect();
            let bin = words[0]
                .strip_prefix("/usr/local/bin/")
                .unwrap_or_else(|| panic!("{}: binary outside /usr/local/bin", u.display()));
            let (known, required) = help_flags(bin);
            let passed: BTreeSet<String> = words
                .iter()
                .filter(|w| w.starts_with("--"))
                .map(|w| w.split('=').next().unwrap_or(w).to_owned())
                .collect();
            for flag in &passed {
                assert!(
                    known.contains(flag),
                    "{}: {bin} has no flag {flag} (its --help lists {known:?})",
                    u.display()
                );
            }
            for flag in &required {
                assert!(
                    passed.contains(flag),
                    "{}: {bin} requires {flag}",
                    u.display()
                );
            }
            // Every option takes a value here: a flag followed by another flag lost its value.
            for pair in words.windows(2) {
                if pair[0].starts_with("--") && !pair[0].contains('=') {
                    assert!(
                        !pair[1].starts_with("--"),
                        "{}: {} has no value",
                        u.display(),
                        pair[0]
                    );
                }
            }
            for w in &words {
                if let Some(var) = w.strip_prefix("${").and_then(|w| w.strip_suffix('}')) {
                    assert!(
                        env_keys.contains(var),
                        "{}: ${{{var}}} is not set in deploy/etc/roadfuse.env",
                        u.display()
                    );
                }
            }
            bin.to_owned()
        })
        .collect();
    let set: BTreeSet<&str> = binaries.iter().map(String::as_str).collect();
    assert_eq!(
        set,
        BTreeSet::from([
            "cv-bridge",
            "radar-driver",
            "record",
            "tracker",
            "udp-ingest",
            "view"
        ]),
        "a unit per process"
    );
}

/// The observers' units (recorder, viewer): optional, not on the fusion path, so they neither
/// speak the notify protocol nor have a watchdog (a stuck observer holds nothing up).
fn is_observer(unit: &Path) -> bool {
    unit.file_name()
        .is_some_and(|n| n == "roadfuse-record.service" || n == "roadfuse-view.service")
}

#[test]
fn units_carry_supervision_limits_and_hardening() {
    let want_service = [
        ("Restart", "always"),
        ("RuntimeDirectory", "roadfuse"),
        ("RuntimeDirectoryMode", "0700"),
        ("RuntimeDirectoryPreserve", "yes"),
        ("User", "roadfuse"),
        ("NoNewPrivileges", "yes"),
        ("ProtectSystem", "strict"),
        ("ReadWritePaths", "/var/lib/roadfuse"),
        ("PrivateTmp", "yes"),
        ("RemoveIPC", "no"),
        ("EnvironmentFile", "/etc/roadfuse/roadfuse.env"),
    ];
    let present = [
        ("Unit", "StartLimitIntervalSec"),
        ("Unit", "StartLimitBurst"),
        ("Service", "RestartSec"),
        ("Service", "LimitMEMLOCK"),
        ("Service", "LimitRTPRIO"),
    ];
    // A private /dev (its own /dev/shm) or no real-time scheduling would break the pipeline.
    let forbidden = [
        "PrivateDevices",
        "RestrictRealtime",
        "DynamicUser",
        "PrivateIPC",
    ];
    for u in services() {
        let unit = parse_unit(&u);
        let get = |s: &str, k: &str| unit.get(&(s.to_owned(), k.to_owned()));
        let (kind, watchdog) = if is_observer(&u) {
            ("simple", None)
        } else {
            ("notify", Some(()))
        };
        assert_eq!(
            get("Service", "Type").map(|v| v.as_slice()),
            Some(&[kind.to_owned()][..]),
            "{}: Type",
            u.display()
        );
        assert_eq!(
            get("Service", "WatchdogSec").map(|_| ()),
            watchdog,
            "{}: WatchdogSec on the fusion path only",
            u.display()
        );
        for (k, v) in want_service {
            assert_eq!(
                get("Service", k).map(|v| v.as_slice()),
                Some(&[v.to_owned()][..]),
                "{}: {k}",
                u.display()
            );
        }
        for (s, k) in present {
            assert!(get(s, k).is_some(), "{}: [{s}] {k} missing", u.display());
        }
        for k in forbidden {
            assert!(
                get("Service", k).is_none(),
                "{}: {k} must not be set",
                u.display()
            );
        }
        let exec = &get("Service", "ExecStart").expect("ExecStart")[0];
        for flag in [
            "--config-dir /etc/roadfuse",
            "--iceoryx2-root /run/roadfuse",
        ] {
            assert!(exec.contains(flag), "{}: {flag}", u.display());
        }
        assert_eq!(
            get("Install", "WantedBy").map(|v| v.as_slice()),
            Some(&["roadfuse.target".to_owned()][..])
        );
        assert_eq!(
            get("Unit", "PartOf").map(|v| v.as_slice()),
            Some(&["roadfuse.target".to_owned()][..])
        );
    }
    // The target wants one unit per process, each backed by a unit file (or a template).
    let target = parse_unit(&deploy().join("systemd/roadfuse.target"));
    let wants = &target[&("Unit".to_owned(), "Wants".to_owned())][0];
    for w in wants.split_whitespace() {
        let file = match w.split_once('@') {
            Some((stem, _)) => format!("{stem}@.service"),
            None => w.to_owned(),
        };
        assert!(
            deploy().join("systemd").join(&file).is_file(),
            "{w}: no {file}"
        );
    }
}

#[test]
fn systemd_analyze_verify_accepts_the_units() {
    let Ok(version) = Command::new("systemd-analyze").arg("--version").output() else {
        println!("skipped: systemd-analyze is not installed");
        return;
    };
    if !version.status.success() {
        println!("skipped: systemd-analyze --version failed");
        return;
    }
    // verify checks that ExecStart= is executable: point the units at the built binary.
    let dir = std::env::temp_dir().join(format!("roadfuse-deploy-verify-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).expect("dir");
    for b in [
        "tracker",
        "radar-driver",
        "cv-bridge",
        "udp-ingest",
        "record",
        "view",
    ] {
        std::os::unix::fs::symlink(env!("CARGO_BIN_EXE_roadfuse"), bin.join(b)).expect("link");
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(deploy().join("systemd")).expect("deploy/systemd") {
        let path = entry.expect("entry").path();
        let name = path
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        let text = std::fs::read_to_string(&path)
            .expect("read")
            .replace("/usr/local/bin/", &format!("{}/", bin.display()));
        std::fs::write(dir.join(&name), text).expect("write");
        files.push(name);
    }
    let args: Vec<PathBuf> = files
        .iter()
        .map(|f| match f.strip_suffix("@.service") {
            Some(stem) => dir.join(format!("{stem}@test.service")),
            None => dir.join(f),
        })
        .collect();
    let o = Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .args(&args)
        .output()
        .expect("run systemd-analyze verify");
    let out = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    // verify prints parse problems without failing: any line about our units is a failure.
    let ours: Vec<&str> = out.lines().filter(|l| l.contains("roadfuse")).collect();
    assert!(
        o.status.success() && ours.is_empty(),
        "systemd-analyze verify:\n{out}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The processes speak systemd's notify protocol (`Type=notify`, `WatchdogSec=` in the units):
/// a real tracker sends READY=1 once its services are open, WATCHDOG=1 from its loop while it
/// waits for input, and STOPPING=1 on SIGTERM, then exits 0. Without this the units would be
/// failed at start (no READY) or killed by the watchdog.
#[test]
fn the_tracker_reports_ready_watchdog_and_stopping_to_systemd() {
    use std::os::unix::net::UnixDatagram;
    use std::time::{Duration, Instant};
    let dir = std::env::temp_dir().join(format!("rf-deploy-notify-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let sock_path = dir.join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).expect("notify socket");
    sock.set_read_timeout(Some(Duration::from_millis(200)))
        .expect("timeout");
    let prefix = format!("rfnotify{}_", std::process::id());
    let mut guard = roadfuse_testkit::watchdog::ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .env_remove("ROADFUSE_CONFIG_DIR")
            .env("NOTIFY_SOCKET", &sock_path)
            // 200 ms: a ping at least every 100 ms.
            .env("WATCHDOG_USEC", "200000")
            .args(["tracker", "--out"])
            .arg(dir.join("out"))
            .arg("--iceoryx2-root")
            .arg(dir.join("root"))
            .args(["--iceoryx2-prefix", &prefix])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null()),
    );
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut got: Vec<String> = Vec::new();
    // Reads one datagram (or times out after 200 ms) into `got`.
    let recv = |got: &mut Vec<String>| {
        let mut buf = [0u8; 4096];
        if let Ok(n) = sock.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
    };
    let count =
        |got: &[String], what: &str| got.iter().filter(|m| m.lines().any(|l| l == what)).count();
    while count(&got, "READY=1") == 0 {
        assert!(
            Instant::now() < deadline,
            "watchdog: no READY=1; got {got:?}"
        );
        recv(&mut got);
    }
    let ready_at = got.len();
    // Two pings after readiness: the loop keeps the watchdog fed while idle.
    while count(&got[ready_at..], "WATCHDOG=1") < 2 {
        assert!(
            Instant::now() < deadline,
            "watchdog: fewer than two WATCHDOG=1 after READY=1; got {got:?}"
        );
        recv(&mut got);
    }
    guard.signal(libc::SIGTERM);
    while count(&got, "STOPPING=1") == 0 {
        assert!(
            Instant::now() < deadline,
            "watchdog: no STOPPING=1; got {got:?}"
        );
        recv(&mut got);
    }
    let left = deadline.saturating_duration_since(Instant::now());
    let status = guard.wait_with_deadline("the tracker exits after STOPPING=1", left);
    assert!(status.success(), "tracker exit: {status:?}");
    roadfuse_runtime::transport::remove_prefix_files(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
}
