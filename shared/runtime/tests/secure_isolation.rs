//! Security on one host (issue 11, defect 5): a deployment's iceoryx2 root is created 0700 and
//! checked, its prefix is random and shared through `<root>/prefix`, every shared-memory file
//! of it is 0600 (iceoryx2 0.10 alone makes `global_mgmt` 0666), and another Unix user
//! (`nobody`) can neither open, read nor write any of it, nor block a new node: a planted root
//! folder or a planted segment is refused with a clear error naming it, never a hang.
//!
//! The tests switch to `nobody` in child processes (`CommandExt::uid`), which needs root: CI
//! runs as root; elsewhere the uid tests print why they are skipped. No wall-clock bound is
//! asserted; the watchdogs (60 s) only fail a test whose awaited event never happens.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use roadfuse_runtime::secure::{
    self, Deployment, NODE_CREATION_BOUND, SecureError, global_mgmt_path, prefix_files,
    prepare_root,
};
use roadfuse_runtime::transport::{DetectionSink, Ipc, ipc_config, remove_prefix_files};

const NOBODY: u32 = 65534;
const WATCHDOG: Duration = Duration::from_secs(60);

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml")
}

fn is_root() -> bool {
    secure::euid() == 0
}

/// A test's own root folder (not created) and the prefix files it leads to, removed on drop.
struct Scope {
    root: PathBuf,
    prefixes: Vec<String>,
}

impl Scope {
    fn new(tag: &str) -> Self {
        let root = std::env::temp_dir().join(format!("rf-sec-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        Self {
            root,
            prefixes: Vec::new(),
        }
    }
}

impl Drop for Scope {
    fn drop(&mut self) {
        for p in &self.prefixes {
            remove_prefix_files(p);
        }
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// Runs `script` with `/bin/sh -c` as `nobody`; returns whether it succeeded and its stderr.
fn as_nobody(script: &str) -> (bool, String) {
    let out = Command::new("/bin/sh")
        .arg("-c")
        .arg(script)
        .uid(NOBODY)
        .gid(NOBODY)
        .stdin(Stdio::null())
        .output()
        .expect("run /bin/sh as nobody");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `f` on a thread, waited for at most the watchdog: a hang fails the test instead of
/// blocking it.
fn within_watchdog<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(f());
    });
    rx.recv_timeout(WATCHDOG)
        .unwrap_or_else(|_| panic!("watchdog: {what} did not return within {WATCHDOG:?}"))
}

fn open(dep: &Deployment, name: &str) -> Result<Ipc, SecureError> {
    let cfg = ipc_config(&shipped(), Some(&dep.prefix), Some(&dep.root.path)).expect("config");
    roadfuse_runtime::transport::open_node(&cfg, name, "sec", NODE_CREATION_BOUND)
}

fn mode_of(p: &Path) -> u32 {
    std::fs::symlink_metadata(p).expect("stat").mode() & 0o7777
}

#[test]
fn a_deployment_is_private_to_its_user_and_nobody_cannot_touch_or_block_it() {
    let mut scope = Scope::new("priv");
    let dep = Deployment::prepare(Some(&scope.root), None).expect("deployment");
    scope.prefixes.push(dep.prefix.clone());
    assert!(dep.root.created);
    assert_eq!(mode_of(&scope.root), 0o700, "root created 0700");
    let p = &dep.prefix;
    assert!(
        p.len() == 11
            && p.starts_with("rf")
            && p.ends_with('_')
            && p[2..10].bytes().all(|b| b.is_ascii_hexdigit()),
        "random prefix rf<8 hex>_: {p}"
    );
    assert_eq!(mode_of(&dep.prefix_file()), 0o600);
    assert_eq!(
        Deployment::prepare(Some(&scope.root), None)
            .expect("again")
            .prefix,
        dep.prefix,
        "every process of the deployment finds the same prefix"
    );

    // A running deployment: a node with a publisher, a subscriber and a wake listener.
    let node = open(&dep, "owner").expect("node");
    let _wake = node.detection_wake().expect("wake");
    let _sub = node.detection_subscriber("radar").expect("subscriber");
    let mut publ = node.detection_publisher("radar").expect("publisher");
    publ.send(&mut |f| f.header.sequence = 7).expect("send");
    let files = prefix_files(&dep.prefix);
    assert!(files.len() >= 5, "{files:?}");
    for f in &files {
        assert_eq!(
            (f.uid, f.mode & 0o077),
            (secure::euid(), 0),
            "{} must be ours and private",
            f.path.display()
        );
    }
    // iceoryx2 took our 0600 global_mgmt segment (it would have made its own 0666): its node
    // counter went from 0 to 1.
    let gm = global_mgmt_path(&ipc_config(&shipped(), Some(&dep.prefix), None).expect("cfg"));
    assert_eq!(mode_of(&gm), 0o600, "{}", gm.display());
    let bytes = std::fs::read(&gm).expect("read global_mgmt");
    assert_eq!(bytes.len(), 16);
    assert_eq!(
        u32::from_ne_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]),
        1
    );

    if !is_root() {
        println!("skipped the `nobody` half: needs root to switch uid (CI runs as root)");
        return;
    }
    let root = scope.root.display().to_string();
    // The root folder: not listable, not enterable, the prefix file not readable.
    for script in [
        format!("ls '{root}'"),
        format!("cat '{root}/prefix'"),
        format!("ls '{root}/nodes'"),
        format!("touch '{root}/planted'"),
    ] {
        let (ok, err) = as_nobody(&script);
        assert!(!ok, "nobody succeeded: {script}");
        assert!(err.contains("Permission denied"), "{script}: {err}");
    }
    // Every shared-memory file: not readable, not writable (16 bytes were enough to stop
    // every later node before), not truncatable.
    for f in &files {
        let path = f.path.display().to_string();
        let before = std::fs::read(&f.path).expect("read");
        for script in [
            format!("cat '{path}' > /dev/null"),
            format!("printf 0123456789abcdef | dd of='{path}' conv=notrunc status=none"),
            format!(": > '{path}'"),
        ] {
            let (ok, err) = as_nobody(&script);
            assert!(!ok, "nobody succeeded: {script}");
            assert!(err.contains("Permission denied"), "{script}: {err}");
        }
        // The data segment changes as frames go out; every other file must be untouched.
        if !path.ends_with(".data") {
            assert_eq!(std::fs::read(&f.path).expect("read"), before, "{path}");
        }
    }
    // The intruder's iceoryx2 cannot open the deployment's services either.
    let out = Command::new(std::env::current_exe().expect("exe"))
        .args([
            "--exact",
            "child_intruder",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("RF_SEC_PREFIX", &dep.prefix)
        .env("RF_SEC_ROOT", &scope.root)
        .uid(NOBODY)
        .gid(NOBODY)
        .output()
        .expect("run the intruder");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("INTRUDER REFUSED"), "{stdout}");
    println!(
        "{}",
        stdout
            .lines()
            .find(|l| l.contains("INTRUDER"))
            .unwrap_or_default()
    );
    // ... and a new process of the deployment still starts and reads the service.
    let dep2 = Deployment::prepare(Some(&scope.root), None).expect("deployment");
    let node2 = within_watchdog("a new node after the intrusion attempts", move || {
        open(&dep2, "second").map(|_| ()).map_err(|e| e.to_string())
    });
    assert_eq!(node2, Ok(()));
    drop((publ, node));
}

/// The intruder, run as `nobody` by the test above: tries to join the deployment.
#[test]
fn child_intruder() {
    let Ok(prefix) = std::env::var("RF_SEC_PREFIX") else {
        return; // only meaningful as the child of the test above
    };
    let root = PathBuf::from(std::env::var("RF_SEC_ROOT").expect("root"));
    let cfg = ipc_config(&shipped(), Some(&prefix), Some(&root)).expect("config");
    match Ipc::new(&cfg, "intruder", "sec").and_then(|n| n.detection_subscriber("radar").map(|_| n))
    {
        Ok(_) => println!("INTRUDER OPENED the deployment"),
        Err(e) => println!("INTRUDER REFUSED: {e}"),
    }
}

#[test]
fn a_root_planted_or_opened_up_by_someone_else_is_refused_with_what_to_do() {
    let scope = Scope::new("root");
    // Group/world-writable, even if ours.
    std::fs::create_dir_all(&scope.root).expect("mkdir");
    std::fs::set_permissions(&scope.root, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let e = prepare_root(&scope.root)
        .expect_err("writable root")
        .to_string();
    assert!(
        e.contains(&scope.root.display().to_string())
            && e.contains("mode 0777")
            && e.contains("chmod 0700"),
        "{e}"
    );
    // Ours and only readable by others (systemd's default RuntimeDirectoryMode): tightened.
    std::fs::set_permissions(&scope.root, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    let state = prepare_root(&scope.root).expect("readable root of ours");
    assert_eq!(state.tightened_from, Some(0o755));
    assert_eq!(mode_of(&scope.root), 0o700);
    // A symbolic link is not followed.
    let link = scope.root.join("link");
    std::os::unix::fs::symlink("/tmp", &link).expect("symlink");
    let e = prepare_root(&link).expect_err("symlink").to_string();
    assert!(e.contains("a symbolic link"), "{e}");

    // A root inside a folder others may write (not sticky): they could replace it.
    let open_parent = scope.root.join("open");
    std::fs::create_dir_all(&open_parent).expect("mkdir");
    std::fs::set_permissions(&open_parent, std::fs::Permissions::from_mode(0o777)).expect("chmod");
    let e = prepare_root(&open_parent.join("root"))
        .expect_err("open parent")
        .to_string();
    assert!(
        e.contains("its parent folder") && e.contains("mode 0777"),
        "{e}"
    );
    std::fs::set_permissions(&open_parent, std::fs::Permissions::from_mode(0o1777)).expect("chmod");
    prepare_root(&open_parent.join("root")).expect("a sticky parent, like /tmp, is fine");

    if !is_root() {
        println!("skipped the `nobody` half: needs root to switch uid (CI runs as root)");
        return;
    }
    // Planted by nobody in the shared temp folder before the deployment's first start (the
    // predictable `<temp>/roadfuse-<uid>` of old): a clear refusal, not a hang.
    let planted = std::env::temp_dir().join(format!("rf-sec-{}-planted", std::process::id()));
    let _ = std::fs::remove_dir_all(&planted);
    let (ok, err) = as_nobody(&format!("mkdir -m 0700 '{}'", planted.display()));
    assert!(ok, "{err}");
    assert_eq!(std::fs::metadata(&planted).expect("planted").uid(), NOBODY);
    let p2 = planted.clone();
    let r = within_watchdog("preparing a planted root", move || {
        Deployment::prepare(Some(&p2), None)
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
    let e = r.expect_err("planted root refused");
    for needle in [
        planted.display().to_string(),
        "owned by uid 65534".into(),
        "mode 0700".into(),
        format!("runs as uid {}", secure::euid()),
        "Remove it".into(),
    ] {
        assert!(e.contains(&needle), "missing {needle:?} in: {e}");
    }
    let _ = std::fs::remove_dir_all(&planted);
}

#[test]
fn a_planted_or_damaged_segment_is_refused_naming_the_file_not_a_hang() {
    let mut scope = Scope::new("shm");
    let dep = Deployment::prepare(Some(&scope.root), None).expect("deployment");
    scope.prefixes.push(dep.prefix.clone());
    let gm = global_mgmt_path(&ipc_config(&shipped(), Some(&dep.prefix), None).expect("cfg"));
    let gm_s = gm.display().to_string();

    // A truncated segment of ours (iceoryx2 0.10 alone waits for it forever).
    std::fs::write(&gm, b"").expect("empty segment");
    std::fs::set_permissions(&gm, std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let d = dep.clone();
    let e = within_watchdog("a node on an empty global_mgmt", move || {
        open(&d, "victim").map(|_| ()).map_err(|e| e.to_string())
    })
    .expect_err("refused");
    assert!(e.contains(&gm_s) && e.contains("empty"), "{e}");
    std::fs::remove_file(&gm).expect("rm");

    if !is_root() {
        println!("skipped the `nobody` half: needs root to switch uid (CI runs as root)");
        return;
    }
    // 16 bytes written by nobody, who learnt the prefix from /dev/shm.
    let (ok, err) = as_nobody(&format!("printf 0123456789abcdef > '{gm_s}'"));
    assert!(ok, "{err}");
    let d = dep.clone();
    let e = within_watchdog("a node on a planted global_mgmt", move || {
        open(&d, "victim").map(|_| ()).map_err(|e| e.to_string())
    })
    .expect_err("refused");
    for needle in [
        gm_s.as_str(),
        "owned by another user",
        "owner uid 65534",
        "rm ",
        &dep.prefix_file().display().to_string(),
    ] {
        assert!(e.contains(needle), "missing {needle:?} in: {e}");
    }
    std::fs::remove_file(&gm).expect("rm planted");
    // Once the planted file is gone, the deployment starts.
    let d = dep.clone();
    let ok = within_watchdog("a node after removal", move || {
        open(&d, "victim").map(|_| ()).map_err(|e| e.to_string())
    });
    assert_eq!(ok, Ok(()));
}

#[test]
fn processes_starting_at_once_agree_on_one_prefix() {
    let scope = Scope::new("race");
    let root = scope.root.clone();
    let threads: Vec<_> = (0..8)
        .map(|_| {
            let r = root.clone();
            std::thread::spawn(move || match Deployment::prepare(Some(&r), None) {
                Ok(d) => d.prefix,
                Err(e) => panic!("{e}"),
            })
        })
        .collect();
    let prefixes: Vec<String> = threads
        .into_iter()
        .map(|t| t.join().expect("thread"))
        .collect();
    assert!(prefixes.iter().all(|p| *p == prefixes[0]), "{prefixes:?}");
    let names: Vec<_> = std::fs::read_dir(&root)
        .expect("root")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["prefix".to_owned()], "no temporary file left");
}

/// Prints the root this process would use (for the test below, with its environment).
#[test]
fn child_print_root() {
    if std::env::var_os("RF_SEC_PRINT_ROOT").is_none() {
        return;
    }
    println!("ROOT={}", secure::resolve_root(None).display());
}

#[test]
fn the_root_comes_from_systemd_then_xdg_then_the_temp_dir() {
    let run = |env: &[(&str, &str)], remove: &[&str]| -> String {
        let mut c = Command::new(std::env::current_exe().expect("exe"));
        c.args([
            "--exact",
            "child_print_root",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("RF_SEC_PRINT_ROOT", "1");
        for k in remove {
            c.env_remove(k);
        }
        for (k, v) in env {
            c.env(k, v);
        }
        let out = c.output().expect("child");
        let s = String::from_utf8_lossy(&out.stdout).into_owned();
        let at = s.find("ROOT=").unwrap_or_else(|| panic!("no ROOT= in {s}"));
        s[at + 5..].lines().next().unwrap_or_default().to_owned()
    };
    let all = ["RUNTIME_DIRECTORY", "XDG_RUNTIME_DIR"];
    assert_eq!(
        run(
            &[
                ("RUNTIME_DIRECTORY", "/run/roadfuse:/run/other"),
                ("XDG_RUNTIME_DIR", "/run/user/7")
            ],
            &[]
        ),
        "/run/roadfuse"
    );
    assert_eq!(
        run(
            &[("XDG_RUNTIME_DIR", "/run/user/7")],
            &["RUNTIME_DIRECTORY"]
        ),
        "/run/user/7/roadfuse"
    );
    assert_eq!(
        run(&[("TMPDIR", "/var/tmp")], &all),
        format!("/var/tmp/roadfuse-{}", secure::euid())
    );
    let _ = Instant::now();
}
