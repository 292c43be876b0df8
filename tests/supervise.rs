//! Supervision of the real processes (issue 11, defect 7 and "Must show"): `roadfuse serve`
//! restarts what dies while the others keep running, track output resumes, nothing is left in
//! /dev/shm or the root folder afterwards; neither `serve` nor `run` killed with SIGKILL leaves
//! a child; and `run` checks every sensor before it starts anything.
//!
//! Every test has its own output folder, iceoryx2 root and prefix, and a guard that kills what
//! it started even when an assertion fails. Nothing waits by sleeping: a child's exit is waited
//! for as an event, other conditions are polled against a generous watchdog that only fails the
//! test if the condition never comes.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use roadfuse_launcher::pid_alive;
use roadfuse_pipeline::health::{Status, read_status, status_path};
use roadfuse_testkit::shm_files;
use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG};

fn temp(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("supervise-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn prefix(tag: &str) -> String {
    format!("rfsv{tag}{}_", std::process::id())
}

/// Waits until `f` returns `Some` (polled; see the testkit's `wait_for`).
fn wait_for<T>(what: &str, f: impl FnMut() -> Option<T>) -> T {
    roadfuse_testkit::watchdog::wait_for(what, WATCHDOG, f)
}

/// A child of the test that is killed, with everything it started, on drop.
struct Guard {
    child: Option<ChildGuard>,
    out: PathBuf,
    prefix: String,
    root: PathBuf,
}

impl Guard {
    /// Pids of the deployment's children (from `children.json`), by name.
    fn children(&self) -> Vec<(String, Option<u32>)> {
        let Ok(text) = std::fs::read_to_string(self.out.join("children.json")) else {
            return Vec::new();
        };
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) else {
            return Vec::new();
        };
        v["children"]
            .as_array()
            .map(|a| {
                a.iter()
                    .map(|c| {
                        (
                            c["name"].as_str().unwrap_or("?").to_owned(),
                            c["pid"].as_u64().map(|p| p as u32),
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    }

    fn pid_of(&self, name: &str) -> Option<u32> {
        self.children()
            .into_iter()
            .find(|(n, _)| n == name)
            .and_then(|(_, p)| p)
    }

    fn status(&self) -> Option<Status> {
        read_status(&status_path(&self.out, "live")).ok()
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        let pids: Vec<u32> = self.children().into_iter().filter_map(|(_, p)| p).collect();
        // SIGKILL and reaped by its own guard.
        drop(self.child.take());
        for p in pids {
            if pid_alive(p) {
                // SAFETY: kill(2) of a process this test's deployment started.
                unsafe {
                    libc::kill(p as i32, libc::SIGKILL);
                }
            }
        }
        let _ = roadfuse_runtime::transport::remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn serve(tag: &str, extra: &[&str]) -> Guard {
    let out = temp(tag);
    let root = temp(&format!("{tag}-root"));
    let prefix = prefix(tag);
    let child = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args([
                "serve",
                "--sensors",
                "2",
                "--targets",
                "8",
                "--rate",
                "10",
                "--health-interval-s",
                "0.2",
                "--status-every",
                "1",
                "--restart-initial-ms",
                "20",
                "--iceoryx2-prefix",
                &prefix,
            ])
            .arg("--iceoryx2-root")
            .arg(&root)
            .arg("--out")
            .arg(&out)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    Guard {
        child: Some(child),
        out,
        prefix,
        root,
    }
}

/// The newest `live: first frame stamp_ns N` line of a driver's log (the current instance's).
fn first_stamp(log: &Path) -> Option<i64> {
    let text = std::fs::read_to_string(log).ok()?;
    text.lines()
        .rev()
        .find_map(|l| l.strip_prefix("live: first frame stamp_ns "))
        .and_then(|n| n.trim().parse().ok())
}

fn sensor<'a>(st: &'a Status, name: &str) -> &'a roadfuse_pipeline::health::SensorStatus {
    st.sensors
        .iter()
        .find(|s| s.name == name)
        .unwrap_or_else(|| panic!("no sensor {name} in the status"))
}

/// The late-frame horizon of the shipped configuration, ns: the track log holds a step once it
/// has left the horizon (issue 14), so it lags the newest sample by that much more.
fn horizon_ns() -> i64 {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let set = roadfuse_runtime::config_set::ConfigSet::load(Some(&dir)).expect("shipped config");
    set.tracker.live.horizon_ms as i64 * 1_000_000
}

/// The track log of a tracker killed with SIGKILL (rotated to `.1` by its successor) holds
/// only whole rows, and reaches to within the flush interval (1 s; 2 s allowed) plus the
/// late-frame horizon of the newest sample the killed tracker had reported in its last status
/// (issue 11, defect 6: the log sat in a 1 MiB buffer flushed at exit, so a SIGKILL lost ~200
/// steps and left a torn line).
fn killed_tracker_log_is_whole_and_recent(out: &Path, before_kill: &Status) {
    let log = std::fs::read_dir(out)
        .expect("output folder")
        .flatten()
        .map(|e| e.path())
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("tracks_") && n.ends_with(".csv.1"))
        })
        .expect("the killed tracker's track log, rotated to .1");
    let text = std::fs::read_to_string(&log).expect("track log");
    assert!(text.ends_with('\n'), "{}: torn last line", log.display());
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    let columns = header.split(',').count();
    let mut last_stamp_ns = i64::MIN;
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), columns, "{}: torn row {l:?}", log.display());
        last_stamp_ns = f[1].parse().expect("stamp_ns");
    }
    let newest = before_kill
        .sensors
        .iter()
        .filter_map(|s| s.newest_stamp_ns)
        .max()
        .expect("the killed tracker had fused frames");
    assert!(
        last_stamp_ns >= newest - 2_000_000_000 - horizon_ns(),
        "{}: the log ends at stamp {last_stamp_ns}, more than the flush interval and the \
         horizon before the newest sample reported before the kill ({newest})",
        log.display()
    );
}

#[test]
fn kill_9_of_each_process_restarts_only_it_and_track_output_resumes() {
    let g = serve("kill9", &[]);
    let names = ["tracker", "synth-driver-radar0", "synth-driver-lidar1"];
    // Everything up, and every sensor fused, for longer than the late-frame horizon (the
    // track log holds a step once it left the horizon).
    let min_steps = (horizon_ns() / 100_000_000 + 3) as u64;
    wait_for("the deployment runs and fuses both sensors", || {
        let st = g.status()?;
        (names.iter().all(|n| g.pid_of(n).is_some())
            && st.steps > min_steps
            && st.sensors.iter().all(|s| s.accepted > 0))
        .then_some(())
    });
    let mut restart_ms = Vec::new();
    for victim in names {
        let before: Vec<(&str, u32)> = names
            .iter()
            .map(|n| (*n, g.pid_of(n).expect("running")))
            .collect();
        let old = g.pid_of(victim).expect("running");
        let st0 = g.status().expect("status");
        // SAFETY: kill(2) of a child of the deployment under test.
        assert_eq!(unsafe { libc::kill(old as i32, libc::SIGKILL) }, 0);
        // Measured for the log line below only: no bound is asserted on it.
        let killed = Instant::now();
        let new = wait_for(&format!("{victim} restarted"), || {
            g.pid_of(victim).filter(|p| *p != old && pid_alive(*p))
        });
        restart_ms.push((victim, killed.elapsed().as_secs_f64() * 1e3));
        assert!(!pid_alive(old), "the killed {victim} is gone");
        for (n, p) in &before {
            if *n != victim {
                assert_eq!(g.pid_of(n), Some(*p), "{n} kept running with the same pid");
                assert!(pid_alive(*p), "{n} alive");
            }
        }
        if victim == "tracker" {
            // The new tracker picks up the running drivers: its own status, steps, both
            // sensors accepted.
            wait_for("the restarted tracker fuses both running drivers", || {
                let st = g.status()?;
                (st.pid == new && st.steps > 0 && st.sensors.iter().all(|s| s.accepted > 0))
                    .then_some(())
            });
            killed_tracker_log_is_whole_and_recent(&g.out, &st0);
        } else {
            let sensor_name = victim.trim_start_matches("synth-driver-");
            let log = g.out.join("logs").join(format!("{victim}.log"));
            // The restarted driver's first stamp (printed after the restart marker).
            let first = wait_for("the restarted driver's first stamp", || {
                let text = std::fs::read_to_string(&log).ok()?;
                let after = text.rsplit("roadfuse-launcher: restart").next()?;
                after
                    .contains("live: first frame stamp_ns")
                    .then(|| first_stamp(&log))?
            });
            let before_sensor = sensor(&st0, sensor_name).clone();
            assert!(
                before_sensor.newest_stamp_ns.is_some_and(|s| s < first),
                "the restarted driver continues after its last stamp, never before"
            );
            // Its first frame was fused by the step that covers it: accepted (not late, not
            // invalid), and the tracker's newest stamp of that sensor reached it.
            let st = wait_for("the restarted driver's frames are fused", || {
                let st = g.status()?;
                (st.pid == st0.pid
                    && sensor(&st, sensor_name)
                        .newest_stamp_ns
                        .is_some_and(|s| s >= first))
                .then_some(st)
            });
            let s = sensor(&st, sensor_name);
            assert!(s.accepted > before_sensor.accepted, "accepted again");
            assert_eq!(
                s.late, before_sensor.late,
                "no frame of the restarted driver came too late for its step"
            );
            assert_eq!(
                s.invalid_total(),
                before_sensor.invalid_total(),
                "nothing of the restarted driver was refused"
            );
            assert!(st.steps > st0.steps, "track output resumed");
        }
    }
    eprintln!("measured restart times (kill -9 to the new pid seen), ms: {restart_ms:?}");
    // Stop: SIGTERM to serve, which terminates its children and removes the iceoryx2 files.
    let pids: Vec<u32> = g.children().into_iter().filter_map(|(_, p)| p).collect();
    g.child.as_ref().expect("serve").signal(libc::SIGTERM);
    let mut g = g;
    let status = g
        .child
        .take()
        .expect("serve")
        .wait_with_deadline("serve stops on SIGTERM", WATCHDOG);
    assert!(status.success(), "serve stops cleanly: {status}");
    for p in pids {
        assert!(!pid_alive(p), "child {p} stopped with serve");
    }
    assert_eq!(
        shm_files(&g.prefix),
        Vec::<String>::new(),
        "nothing left in /dev/shm"
    );
    assert!(
        std::fs::read_dir(&g.root).map_or(true, |mut d| d.next().is_none()),
        "nothing left in the root folder {}",
        g.root.display()
    );
}

#[test]
fn killing_serve_with_sigkill_leaves_no_child() {
    let mut g = serve("sigkill", &[]);
    let pids: Vec<u32> = wait_for("all children running", || {
        let c = g.children();
        (c.len() == 3 && c.iter().all(|(_, p)| p.is_some()))
            .then(|| c.into_iter().filter_map(|(_, p)| p).collect())
    });
    // SIGKILL and reaped by its guard.
    drop(g.child.take());
    for p in pids {
        wait_for(&format!("child {p} dies with serve"), || {
            (!pid_alive(p)).then_some(())
        });
    }
}

/// A one-run simulated dataset, shared by the tests of this binary: read-only.
fn dataset() -> PathBuf {
    roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(1, 0, 21),
    )
}

/// Children of `pid` (from /proc).
fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, r)| r.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u32>().ok());
        if ppid == Some(pid) && pid_alive(p) {
            out.push(p);
        }
    }
    out
}

#[test]
fn killing_run_with_sigkill_leaves_no_child() {
    let ds = dataset();
    let out = temp("run-kill-out");
    let run = ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .args(["run", "--run", "run01", "--realtime", "--dataset"])
            .arg(&ds)
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    let run_pid = run.id();
    // `run`'s own prefix and root for its first run (see src/run.rs).
    let mut g = Guard {
        child: Some(run),
        out: out.clone(),
        prefix: format!("rf{run_pid}r0_"),
        root: std::env::temp_dir().join(format!("roadfuse-iox-{run_pid}-0")),
    };
    let kids = wait_for("run's tracker and two drivers", || {
        let k = children_of(run_pid);
        (k.len() == 3).then_some(k)
    });
    // SIGKILL and reaped by its guard.
    drop(g.child.take());
    for p in &kids {
        wait_for(&format!("child {p} dies with run"), || {
            (!pid_alive(*p)).then_some(())
        });
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn run_refuses_a_sensor_it_cannot_drive_before_starting_anything() {
    let ds = dataset();
    let out = temp("other-out");
    let cfg = temp("other-cfg");
    std::fs::create_dir_all(&cfg).expect("config dir");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    for f in [
        "tracker.toml",
        "methods.toml",
        "runtime.toml",
        "iceoryx2.toml",
    ] {
        std::fs::copy(src.join(f), cfg.join(f)).expect("copy config");
    }
    let mut sensors = std::fs::read_to_string(src.join("sensors.toml")).expect("sensors");
    // A sensor whose declared driver is not there.
    sensors.push_str(
        "\n[[sensor]]\nname = \"thermal\"\nid = 7\ngroup = \"thermal\"\norder = 2\nsigma_m = 2.0\n[sensor.driver]\ncommand = \"drivers/thermal-driver\"\n",
    );
    std::fs::write(cfg.join("sensors.toml"), sensors).expect("write sensors");
    let o = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .arg("--config-dir")
        .arg(&cfg)
        .args(["run", "--run", "run01", "--method", "aekf", "--dataset"])
        .arg(&ds)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("\"thermal\"") && stderr.contains("nothing was started"),
        "{stderr}"
    );
    // No process was started: no log of any child exists.
    let logs: Vec<String> = std::fs::read_dir(out.join("logs"))
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    assert!(logs.is_empty(), "children were started: {logs:?}");
    // `validate` names it too, with its key; and a sensor of a group with no built-in driver
    // that declares none is refused when the configuration is read.
    let refused = |needles: &[&str]| {
        let v = Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .arg("--config-dir")
            .arg(&cfg)
            .arg("validate")
            .output()
            .expect("runs");
        let stderr = String::from_utf8_lossy(&v.stderr);
        assert!(!v.status.success());
        assert!(needles.iter().all(|n| stderr.contains(n)), "{stderr}");
    };
    refused(&["sensor[2].driver.command", "thermal-driver"]);
    let sensors = std::fs::read_to_string(cfg.join("sensors.toml")).expect("sensors");
    let undriven = sensors.replace(
        "[sensor.driver]\ncommand = \"drivers/thermal-driver\"\n",
        "",
    );
    std::fs::write(cfg.join("sensors.toml"), undriven).expect("write sensors");
    refused(&["sensor[2].driver", "no built-in driver"]);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&cfg);
}
