//! The processes as a user starts them (issue 11, defects 5 and 8): `--config-dir` and
//! `ROADFUSE_CONFIG_DIR` reach `iceoryx2.toml`, whose unknown keys the tracker and `validate`
//! refuse with file and key; a tracker creates its deployment root 0700 with a random prefix
//! and only private shared memory; a root planted by another user stops it with a clear error,
//! not a hang. No wall-clock bound is asserted (watchdogs of 60 s only fail a test whose
//! awaited event never happens); every process started is killed on drop.

use std::os::unix::fs::MetadataExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, wait_for};

fn roadfuse() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("ROADFUSE_CONFIG_DIR")
        .stdin(Stdio::null());
    c
}

/// A temp folder of the test, removed on drop, with the processes it started killed first and
/// the shared memory of `prefixes` removed.
struct Scope {
    dir: PathBuf,
    children: Vec<ChildGuard>,
    prefixes: Vec<String>,
}

impl Scope {
    fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("rf-ipcsec-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("temp dir");
        Self {
            dir,
            children: Vec::new(),
            prefixes: Vec::new(),
        }
    }

    /// A copy of the shipped configuration folder, with `edit` applied to iceoryx2.toml.
    fn config(&self, edit: impl Fn(String) -> String) -> PathBuf {
        let to = self.dir.join("config");
        std::fs::create_dir_all(&to).expect("config dir");
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        for e in std::fs::read_dir(&from).expect("shipped config").flatten() {
            if e.path().is_file() {
                std::fs::copy(e.path(), to.join(e.file_name())).expect("copy");
            }
        }
        let ipc = to.join("iceoryx2.toml");
        let text = std::fs::read_to_string(&ipc).expect("iceoryx2.toml");
        std::fs::write(&ipc, edit(text)).expect("write");
        to
    }
}

impl Drop for Scope {
    fn drop(&mut self) {
        // Each child is killed and reaped by its guard.
        self.children.clear();
        for p in &self.prefixes {
            roadfuse_runtime::transport::remove_prefix_files(p);
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Waits for `child` to exit (killing it at the watchdog) and returns its output.
fn finish(child: ChildGuard) -> Output {
    child.output_with_deadline("the process exits", WATCHDOG)
}

fn unknown_key(text: String) -> String {
    text.replace(
        "max-subscribers = 8",
        "max-subscribers = 8\nmax-subscriber = 9",
    ) + "\n[global.nodes]\ndirectory = \"n\"\n"
}

#[test]
fn the_config_dir_reaches_iceoryx2_toml_and_its_unknown_keys_are_refused() {
    let scope = Scope::new("keys");
    let cfg = scope.config(unknown_key);
    let file = cfg.join("iceoryx2.toml").display().to_string();
    // `validate`, through the environment variable, lists both keys with the file.
    let out = roadfuse()
        .arg("validate")
        .env("ROADFUSE_CONFIG_DIR", &cfg)
        .output()
        .expect("validate");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    for key in ["defaults.publish-subscribe.max-subscriber", "global.nodes"] {
        assert!(
            stderr.contains(&format!("{file}: unknown key `{key}`")),
            "{key} in: {stderr}"
        );
    }
    assert!(stderr.contains("2 configuration errors"), "{stderr}");
    // The tracker, through --config-dir, refuses to start on it (it used to load
    // config/iceoryx2.toml whatever --config-dir said, and iceoryx2 ignored the keys).
    let child = ChildGuard::spawn(
        roadfuse()
            .args(["tracker", "--config-dir"])
            .arg(&cfg)
            .arg("--out")
            .arg(scope.dir.join("out"))
            .arg("--iceoryx2-root")
            .arg(scope.dir.join("root"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let out = finish(child);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains(&file) && stderr.contains("unknown key `global.nodes`"),
        "{stderr}"
    );
}

#[test]
fn a_tracker_creates_a_private_deployment_with_a_random_prefix() {
    let mut scope = Scope::new("priv");
    let cfg = scope.config(|t| t);
    let root = scope.dir.join("root");
    let child = ChildGuard::spawn(
        roadfuse()
            .args(["tracker", "--out"])
            .arg(scope.dir.join("out"))
            .arg("--iceoryx2-root")
            .arg(&root)
            .env("ROADFUSE_CONFIG_DIR", &cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    scope.children.push(child);
    // The tracker is up when its services exist: the prefix file, then its /dev/shm files.
    let prefix = wait_for("the tracker comes up", WATCHDOG, || {
        let p = std::fs::read_to_string(root.join("prefix")).ok()?;
        (roadfuse_runtime::secure::prefix_files(p.trim()).len() >= 3).then(|| p.trim().to_owned())
    });
    scope.prefixes.push(prefix.clone());
    assert_eq!(
        std::fs::metadata(&root).expect("root").mode() & 0o777,
        0o700
    );
    assert!(prefix.starts_with("rf") && prefix.len() == 11, "{prefix}");
    for f in roadfuse_runtime::secure::prefix_files(&prefix) {
        assert_eq!(f.mode & 0o077, 0, "{} is private", f.path.display());
    }
    let child = scope.children.pop().expect("child");
    child.signal(libc::SIGTERM);
    let out = finish(child);
    assert!(out.status.success(), "tracker exit: {:?}", out.status);
}

#[test]
fn a_root_planted_by_another_user_stops_the_tracker_with_a_clear_error() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        println!("skipped: needs root to act as `nobody` (CI runs as root)");
        return;
    }
    let scope = Scope::new("plant");
    let planted = std::env::temp_dir().join(format!("rf-ipcsec-{}-planted", std::process::id()));
    let _ = std::fs::remove_dir_all(&planted);
    let st = Command::new("/bin/mkdir")
        .arg(&planted)
        .uid(65534)
        .gid(65534)
        .status()
        .expect("mkdir as nobody");
    assert!(st.success());
    let child = ChildGuard::spawn(
        roadfuse()
            .args(["tracker", "--out"])
            .arg(scope.dir.join("out"))
            .arg("--iceoryx2-root")
            .arg(&planted)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    let out = finish(child);
    let _ = std::fs::remove_dir_all(&planted);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    for needle in [
        planted.display().to_string(),
        "owned by uid 65534".to_owned(),
        "Remove it".to_owned(),
    ] {
        assert!(stderr.contains(&needle), "missing {needle:?} in: {stderr}");
    }
}
