//! Live inputs over UDP, end to end with the real processes (issue 13, "Must show"):
//!
//! - **bit for bit**: the tracker in replay timing gives the same track log, byte for byte,
//!   with the LiDAR fed by `roadfuse stream` → `roadfuse udp-ingest` as with `cv-bridge`
//!   reading the file (the radar from its file driver), and with both sensors fed over UDP;
//! - **kill and restart**: in real time, the UDP-fed LiDAR's ingest process is SIGKILLed
//!   mid-run and started again on the same address; the tracker never stops (same pid, still
//!   running) and fuses the sensor again (frames stamped after the restart are accepted); a
//!   SIGTERM then stops the ingest cleanly and the tracker sees the sensor end.
//!
//! Every test has its own folder, configuration folder, iceoryx2 root and prefix; every
//! process is a `ChildGuard` (killed and reaped at the end, also when an assertion fails).
//! Nothing waits by sleeping: exits are waited for as events, lines of a child's stdout are
//! read as they come, and status-file conditions are polled against the test kit's watchdog.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;

use roadfuse_pipeline::health::{SensorState, SensorStatus, Status, read_status, status_path};
use roadfuse_testkit::dataset::{Spec, shared};
use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, wait_for};

/// A one-run simulated dataset shared by this binary's tests (read-only).
fn dataset() -> PathBuf {
    shared(Path::new(env!("CARGO_TARGET_TMPDIR")), Spec::new(1, 0, 21))
}

/// The radar calibration `roadfuse run` would use on the simulated dataset.
fn calibration(ds: &Path) -> PathBuf {
    let p = ds.join("truth").join("calibration.toml");
    assert!(p.is_file(), "{} exists", p.display());
    p
}

/// One test's deployment: its folder, configuration copy, iceoryx2 root and prefix.
struct Deployment {
    dir: PathBuf,
    config: PathBuf,
    root: PathBuf,
    prefix: String,
}

impl Deployment {
    fn new(tag: &str) -> Self {
        let dir = roadfuse_testkit::fresh_dir(
            Path::new(env!("CARGO_TARGET_TMPDIR")),
            &format!("udp-{tag}-{}", std::process::id()),
        );
        let config = dir.join("config");
        std::fs::create_dir_all(&config).expect("config folder");
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        for e in std::fs::read_dir(&shipped)
            .expect("shipped config")
            .flatten()
        {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "toml") {
                std::fs::copy(&p, config.join(e.file_name())).expect("copy config");
            }
        }
        // The shipped sensors as this test feeds them over UDP: `roadfuse stream` sends the
        // frames the file drivers would publish, already in the site ENU frame (the file
        // drivers themselves ignore the declared frame).
        let sensors = std::fs::read_to_string(config.join("sensors.toml")).expect("sensors");
        let sensors = sensors
            .replace(
                "frame = \"body\"\npose_source = \"cv_gnss\"",
                "frame = \"enu\"",
            )
            .replace("frame = \"wgs84\"", "frame = \"enu\"");
        assert_eq!(sensors.matches("frame = \"enu\"").count(), 2, "{sensors}");
        std::fs::write(config.join("sensors.toml"), sensors).expect("sensors.toml");
        std::fs::create_dir_all(dir.join("logs")).expect("logs");
        Self {
            root: dir.join("ipc"),
            prefix: format!("rfud{tag}{}_", std::process::id()),
            dir,
            config,
        }
    }

    /// `roadfuse <sub> <args>` in this deployment, stderr into `logs/<name>.log`.
    fn command(&self, name: &str, sub: &str, args: &[&str]) -> Command {
        let log = std::fs::File::create(self.log(name)).expect("log file");
        let mut c = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
        c.current_dir(env!("CARGO_MANIFEST_DIR"))
            .arg(sub)
            .args(args)
            .arg("--config-dir")
            .arg(&self.config)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log);
        if sub != "stream" {
            c.args(["--iceoryx2-prefix", &self.prefix])
                .arg("--iceoryx2-root")
                .arg(&self.root);
        }
        c
    }

    fn log(&self, name: &str) -> PathBuf {
        self.dir.join("logs").join(format!("{name}.log"))
    }

    fn log_text(&self, name: &str) -> String {
        std::fs::read_to_string(self.log(name)).unwrap_or_default()
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        let _ = roadfuse_runtime::transport::remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// A child whose stdout lines arrive on a channel as they are written.
struct Lines {
    child: ChildGuard,
    lines: mpsc::Receiver<String>,
}

impl Lines {
    fn spawn(cmd: &mut Command) -> Self {
        let mut child = ChildGuard::spawn(cmd);
        let out = child
            .child_mut()
            .and_then(|c| c.stdout.take())
            .expect("piped stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        Self { child, lines }
    }

    /// The first line starting with `prefix` (its rest), waited for as it is written.
    fn line_after(&self, prefix: &str, what: &str) -> String {
        loop {
            match self.lines.recv_timeout(WATCHDOG) {
                Ok(l) => {
                    if let Some(rest) = l.strip_prefix(prefix) {
                        return rest.to_owned();
                    }
                }
                Err(e) => panic!("watchdog: {what}: no line {prefix:?} ({e})"),
            }
        }
    }

    /// Waits for the exit and returns the status with the stdout lines not read yet.
    fn finish(mut self, what: &str) -> (std::process::ExitStatus, String) {
        let status = self.child.wait_with_deadline(what, WATCHDOG);
        let rest: Vec<String> = self.lines.try_iter().collect();
        (status, rest.join("\n"))
    }
}

/// The bound address in `udp-ingest`'s "listening on ADDR for ..." line.
fn listening(ingest: &Lines) -> String {
    ingest
        .line_after("udp-ingest: listening on ", "udp-ingest is ready")
        .split_whitespace()
        .next()
        .expect("an address")
        .to_owned()
}

fn succeeded(what: &str, o: &Output) {
    assert!(
        o.status.success(),
        "{what} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// How a sensor reaches the tracker in a replay.
#[derive(Clone, Copy, PartialEq)]
enum Feed {
    /// Its file driver reads the recording (`radar-driver`, `cv-bridge`).
    File,
    /// `roadfuse stream` → UDP → `roadfuse udp-ingest`.
    Udp,
}

/// What a UDP-fed sensor's two processes said at the end.
struct UdpReport {
    stream: String,
    ingest: String,
}

/// The replay run of run01 (AEKF) with the radar and the LiDAR each on `radar`/`lidar`'s path;
/// returns the track log and the UDP sensors' reports.
fn replay_track_log(d: &Deployment, radar: Feed, lidar: Feed) -> (Vec<u8>, Vec<UdpReport>) {
    let ds = dataset();
    let ds_s = ds.to_str().expect("utf-8");
    let out = d.dir.join("out");
    let out_s = out.to_str().expect("utf-8");
    let tracker = ChildGuard::spawn(&mut d.command(
        "tracker",
        "tracker",
        &["--out", out_s, "--run", "run01", "--method", "aekf"],
    ));
    let cal = calibration(&ds);
    let cal_s = cal.to_str().expect("utf-8");
    let recording =
        |sensor: &'static str| ["--dataset", ds_s, "--run", "run01", "--sensor", sensor];
    let mut drivers = Vec::new();
    let mut udp = Vec::new();
    for (sensor, path) in [("radar", radar), ("lidar", lidar)] {
        match path {
            Feed::File => {
                let (sub, extra): (&str, &[&str]) = if sensor == "radar" {
                    ("radar-driver", &["--calibration", cal_s])
                } else {
                    ("cv-bridge", &[])
                };
                let mut args = recording(sensor).to_vec();
                args.extend_from_slice(extra);
                drivers.push((sub, ChildGuard::spawn(&mut d.command(sub, sub, &args))));
            }
            Feed::Udp => {
                // Heartbeats are extra (empty) frames; in a replay at full speed a stalled
                // sender could trigger one, so their period is set longer than the run: what
                // is compared is the datagram path, frame for frame.
                let name = format!("udp-ingest-{sensor}");
                let ingest = Lines::spawn(&mut d.command(
                    &name,
                    "udp-ingest",
                    &[
                        "--listen",
                        "127.0.0.1:0",
                        "--sensor",
                        sensor,
                        "--replay",
                        "--once",
                        "--rate-hz",
                        "0.001",
                    ],
                ));
                let addr = listening(&ingest);
                let mut args = recording(sensor).to_vec();
                args.extend_from_slice(&["--to", &addr]);
                let stream =
                    Lines::spawn(&mut d.command(&format!("stream-{sensor}"), "stream", &args));
                udp.push((sensor, ingest, stream));
            }
        }
    }
    let o = tracker.output_with_deadline("the tracker finishes the replay", WATCHDOG * 3);
    succeeded("tracker", &o);
    for (sub, g) in drivers {
        let o = g.output_with_deadline(&format!("{sub} exits"), WATCHDOG);
        succeeded(sub, &o);
    }
    let mut reports = Vec::new();
    for (sensor, ingest, stream) in udp {
        let line = stream.line_after("streamed ", "roadfuse stream finishes");
        let (st, _) = stream.finish("roadfuse stream exits");
        assert!(
            st.success(),
            "stream: {}",
            d.log_text(&format!("stream-{sensor}"))
        );
        let stats = ingest.line_after("published ", "udp-ingest's last line");
        let (st, _) = ingest.finish("udp-ingest exits after the end-of-stream");
        assert!(
            st.success(),
            "udp-ingest: {}",
            d.log_text(&format!("udp-ingest-{sensor}"))
        );
        reports.push(UdpReport {
            stream: line,
            ingest: stats,
        });
    }
    let log = std::fs::read(out.join("tracks_run01.csv")).expect("track log");
    (log, reports)
}

#[test]
fn replay_through_udp_gives_the_file_path_track_log_bit_for_bit() {
    let (file_log, _) = replay_track_log(&Deployment::new("file"), Feed::File, Feed::File);
    assert!(file_log.len() > 10_000, "a real track log");
    for (tag, radar, lidar) in [("ul", Feed::File, Feed::Udp), ("uu", Feed::Udp, Feed::Udp)] {
        let (udp_log, reports) = replay_track_log(&Deployment::new(tag), radar, lidar);
        // Nothing was lost or refused on the way.
        for r in &reports {
            assert!(r.stream.contains("; 0 send errors"), "{}", r.stream);
            assert!(
                r.ingest.contains("lost 0 in 0 gaps")
                    && r.ingest.contains(", 1 end-of-stream)")
                    && r.ingest.ends_with("dropped 0"),
                "{}",
                r.ingest
            );
        }
        assert!(
            udp_log == file_log,
            "{tag}: the UDP path's track log ({} bytes) equals the file path's ({} bytes)",
            udp_log.len(),
            file_log.len()
        );
    }
}

fn lidar_status(out: &Path) -> Option<(Status, SensorStatus)> {
    let st = read_status(&status_path(out, "live")).ok()?;
    let s = st.sensors.iter().find(|s| s.name == "lidar")?.clone();
    Some((st, s))
}

/// The stamp in the newest "first frame stamp_ns N" line of an ingest's log.
fn first_stamp(log: &str) -> Option<i64> {
    log.lines()
        .rev()
        .find_map(|l| l.split("first frame stamp_ns ").nth(1))
        .and_then(|r| r.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

#[test]
fn a_killed_udp_ingest_restarts_and_is_fused_again_while_the_tracker_runs_on() {
    let ds = dataset();
    let ds_s = ds.to_str().expect("utf-8");
    let d = Deployment::new("kill");
    // The LiDAR's own liveness timeout: silent 1 s of wall time, it is absent.
    let sensors = std::fs::read_to_string(d.config.join("sensors.toml")).expect("sensors");
    let sensors = sensors.replace(
        "name = \"lidar\"\n",
        "name = \"lidar\"\nliveness_timeout_ms = 1000\n",
    );
    std::fs::write(d.config.join("sensors.toml"), sensors).expect("sensors.toml");
    let out = d.dir.join("out");
    let out_s = out.to_str().expect("utf-8");
    // Real time at 2×; the LiDAR alone (method lidar); a generous slack for a loaded machine.
    let mut tracker = ChildGuard::spawn(&mut d.command(
        "tracker",
        "tracker",
        &[
            "--out",
            out_s,
            "--run",
            "live",
            "--method",
            "lidar",
            "--realtime",
            "2",
            "--slack-ms",
            "1000",
            "--health-interval-s",
            "0.2",
        ],
    ));
    let tracker_pid = tracker.id();
    let ingest_args = |addr: &str| {
        vec![
            "--listen".to_owned(),
            addr.to_owned(),
            "--sensor".to_owned(),
            "lidar".to_owned(),
        ]
    };
    let args1 = ingest_args("127.0.0.1:0");
    let args1: Vec<&str> = args1.iter().map(String::as_str).collect();
    let mut ingest = Lines::spawn(&mut d.command("udp-ingest-1", "udp-ingest", &args1));
    let addr = listening(&ingest);
    let stream = Lines::spawn(&mut d.command(
        "stream",
        "stream",
        &[
            "--dataset",
            ds_s,
            "--run",
            "run01",
            "--sensor",
            "lidar",
            "--to",
            &addr,
            "--realtime=2",
        ],
    ));

    // Fused from the first ingest.
    wait_for("the tracker fuses the UDP-fed LiDAR", WATCHDOG, || {
        lidar_status(&out).filter(|(_, s)| s.accepted >= 5)
    });

    // SIGKILL, reaped.
    ingest.child.signal(libc::SIGKILL);
    let st = ingest
        .child
        .wait_with_deadline("the killed udp-ingest is reaped", WATCHDOG);
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&st),
        Some(libc::SIGKILL)
    );
    // Silent past its liveness timeout: absent (the tracker runs on without it).
    wait_for("the killed sensor goes absent", WATCHDOG, || {
        lidar_status(&out).filter(|(_, s)| s.state == SensorState::Absent)
    });
    let (_, before) = lidar_status(&out).expect("a status");

    // Started again on the same address; the stream never stopped sending.
    let args2 = ingest_args(&addr);
    let args2: Vec<&str> = args2.iter().map(String::as_str).collect();
    ingest = Lines::spawn(&mut d.command("udp-ingest-2", "udp-ingest", &args2));
    assert_eq!(listening(&ingest), addr);
    let restart_stamp = wait_for("the restarted udp-ingest publishes", WATCHDOG, || {
        first_stamp(&d.log_text("udp-ingest-2"))
    });
    // Frames stamped from the restart on can only have come through the new process (the
    // stream's stamps increase, and the old process was dead before the new one bound).
    let (status, after) = wait_for("the tracker fuses the LiDAR again", WATCHDOG, || {
        lidar_status(&out).filter(|(_, s)| {
            s.newest_stamp_ns.is_some_and(|t| t >= restart_stamp) && s.accepted > before.accepted
        })
    });
    assert!(after.accepted > before.accepted);
    // Each transition was logged, by the tracker, as it happened.
    let log = d.log_text("tracker");
    assert!(log.contains("sensor lidar is absent"), "{log}");
    assert!(log.contains("sensor lidar is back"), "{log}");
    // The same tracker all along, still running.
    assert_eq!(status.pid, tracker_pid, "the status is the first tracker's");
    assert!(
        tracker
            .child_mut()
            .expect("tracker")
            .try_wait()
            .expect("try_wait")
            .is_none(),
        "the tracker never stopped"
    );

    // SIGTERM stops the ingest cleanly: it ends its stream, so the tracker sees the sensor
    // end rather than fall silent, and it exits with its counters.
    let pid = ingest.child.id();
    wait_for("udp-ingest handles SIGTERM", WATCHDOG, || {
        roadfuse_testkit::watchdog::catches_signal(pid, libc::SIGTERM).then_some(())
    });
    ingest.child.signal(libc::SIGTERM);
    let last = ingest.line_after("published ", "udp-ingest's counters at SIGTERM");
    let (st, _) = ingest.finish("udp-ingest exits on SIGTERM");
    assert!(st.success(), "udp-ingest: {}", d.log_text("udp-ingest-2"));
    assert!(last.ends_with("dropped 0"), "{last}");
    // (Its only sensor ended, the real-time tracker may now finish on its own: that is
    // correct, so nothing is asserted about it after this point.)
    wait_for("the tracker sees the LiDAR end", WATCHDOG, || {
        lidar_status(&out).filter(|(_, s)| s.state == SensorState::Ended)
    });
    drop((stream, tracker));
}
