//! The `view` process binary: it starts in its own iceoryx2 deployment, writes its port file
//! once listening, and on SIGTERM stops cleanly and prints its counters.

use std::path::Path;
use std::process::{Command, Stdio};

use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, catches_signal, wait_for};

#[test]
fn sigterm_stops_the_viewer_cleanly_with_its_counters() {
    let pid = std::process::id();
    let dir = roadfuse_testkit::fresh_dir(&std::env::temp_dir(), &format!("rf-view-proc-{pid}"));
    std::fs::create_dir_all(&dir).expect("test folder");
    let prefix = format!("rfvwp{pid}_");
    let port_file = dir.join("port");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    let child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_view"))
            .args([
                "--port",
                "0",
                "--site",
                "vwproc",
                "--iceoryx2-prefix",
                &prefix,
            ])
            .arg("--port-file")
            .arg(&port_file)
            .arg("--iceoryx2-root")
            .arg(dir.join("ipc"))
            .arg("--config-dir")
            .arg(&config)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null()),
    );
    // No event tells when a file appears: poll it against the watchdog.
    let port: u16 = wait_for("the viewer writes its port file", WATCHDOG, || {
        std::fs::read_to_string(&port_file)
            .ok()?
            .trim()
            .parse()
            .ok()
    });
    assert!(port > 0);
    assert!(
        catches_signal(child.id(), libc::SIGTERM),
        "iceoryx2's termination handler is installed before the server listens"
    );
    child.signal(libc::SIGTERM);
    let out = child.output_with_deadline("the viewer exits on SIGTERM", WATCHDOG);
    let _ = remove_shm(&prefix);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(out.status.success(), "{:?}", out.status);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains(&format!("view: port {port}; radar 0 frames"))
            && stdout.contains("tracks 0 frames")
            && stdout.contains("dropped 0"),
        "{stdout}"
    );
}

/// Removes the test deployment's shared-memory files.
fn remove_shm(prefix: &str) -> Vec<String> {
    roadfuse_testkit::shm_files(prefix)
        .into_iter()
        .filter(|f| std::fs::remove_file(Path::new("/dev/shm").join(f)).is_ok())
        .collect()
}
