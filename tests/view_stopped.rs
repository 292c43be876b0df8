//! The live view during a run, and a viewer that stops (issue 17, "Must show"). Two real-time
//! runs of the same dataset run side by side: one plain, one with the Foxglove viewer and the
//! recorder (`run --view 0 --record`). A WebSocket client connects to the viewer during the
//! run, subscribes to `/tracks/state` and decodes the track frames it is sent; then the viewer
//! is SIGSTOPped for the rest of the pipeline's run (resumed only so that it can stop).
//!
//! - every decoded message equals, bit for bit, the track frame the tracker published at that
//!   step and revision (as the recorder recorded it);
//! - the stopped viewer changed nothing for the tracker: the same frames received and accepted
//!   per sensor, no late frame, the same steps, and a byte-identical track log, against the
//!   plain run.
//!
//! Each run makes its own iceoryx2 prefix and root; nothing waits by sleeping (events, and
//! polled conditions under the watchdog); no duration is asserted. The late-frame horizon is
//! widened to 5 s of sample time (see `tests/record_replay.rs`).

use std::collections::BTreeMap;
use std::io::ErrorKind;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, wait_for};
use roadfuse_view::convert::TrackFrameJson;
use tungstenite::client::IntoClientRequest as _;
use tungstenite::{Message, WebSocket};

fn temp(tag: &str) -> PathBuf {
    let d =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("view-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `roadfuse run` of run02 at 20× real time into `out`, with `extra` options.
fn start_run(cfg: &Path, ds: &Path, out: &Path, extra: &[&str]) -> ChildGuard {
    ChildGuard::spawn(
        Command::new(env!("CARGO_BIN_EXE_roadfuse"))
            .arg("--config-dir")
            .arg(cfg)
            .args(["run", "--run", "run02", "--realtime", "20", "--dataset"])
            .arg(ds)
            .arg("--out")
            .arg(out)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    )
}

fn finish(run: ChildGuard, what: &str) {
    let out = run.output_with_deadline(what, WATCHDOG * 4);
    assert!(
        out.status.success(),
        "{what} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The pid of the process whose command line holds `needle` (the viewer, named by its port
/// file, which only it has).
fn pid_with_arg(needle: &str) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        if args.first().is_some_and(|a| a.ends_with(b"roadfuse"))
            && args.contains(&&b"view"[..])
            && args.contains(&needle.as_bytes())
        {
            return Some(pid);
        }
    }
    None
}

/// A Foxglove WebSocket client subscribed to one topic (protocol `foxglove.sdk.v1`).
fn subscribe(port: u16, topic: &str) -> WebSocket<TcpStream> {
    let stream = TcpStream::connect(("127.0.0.1", port)).expect("TCP connect");
    stream.set_read_timeout(Some(WATCHDOG)).expect("timeout");
    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .expect("request");
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        "foxglove.sdk.v1".parse().expect("header"),
    );
    let (mut ws, _) = tungstenite::client::client(req, stream).expect("handshake");
    // The channel id from the `advertise` op.
    let channel = loop {
        let Message::Text(t) = read(&mut ws) else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&t).expect("JSON op");
        if v["op"] != "advertise" {
            continue;
        }
        let found = v["channels"].as_array().and_then(|cs| {
            cs.iter()
                .find(|c| c["topic"] == topic)
                .and_then(|c| c["id"].as_u64())
        });
        if let Some(id) = found {
            break id;
        }
    };
    let op =
        serde_json::json!({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": channel}]});
    ws.send(Message::text(op.to_string())).expect("subscribe");
    ws
}

fn read(ws: &mut WebSocket<TcpStream>) -> Message {
    loop {
        match ws.read() {
            Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_)) => {}
            Ok(m) => return m,
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
            {
                panic!("watchdog: no WebSocket message within {WATCHDOG:?}")
            }
            Err(e) => panic!("the viewer closed the connection: {e}"),
        }
    }
}

/// The next `/tracks/state` document (binary message data: opcode 1, u32 subscription id,
/// u64 log time, JSON payload).
fn next_state(ws: &mut WebSocket<TcpStream>) -> (u64, TrackFrameJson) {
    loop {
        if let Message::Binary(b) = read(ws)
            && b.first() == Some(&1)
            && b.len() > 13
        {
            let log_time = u64::from_le_bytes(b[5..13].try_into().expect("8 bytes"));
            let doc = serde_json::from_slice(&b[13..]).expect("a /tracks/state document");
            return (log_time, doc);
        }
    }
}

#[test]
fn a_client_sees_the_tracks_published_and_a_stopped_viewer_changes_nothing() {
    let dir = temp("stop");
    let cfg = dir.join("config");
    roadfuse_testkit::copy_config(&Path::new(env!("CARGO_MANIFEST_DIR")).join("config"), &cfg);
    roadfuse_testkit::edit_config(
        &cfg,
        "tracker.toml",
        "horizon_ms = 500",
        "horizon_ms = 5000",
    );
    let ds = roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(2, 1, 4),
    );
    let (plain_out, seen_out, rec) = (dir.join("plain"), dir.join("seen"), dir.join("rec"));
    let plain = start_run(&cfg, &ds, &plain_out, &[]);
    let seen = start_run(
        &cfg,
        &ds,
        &seen_out,
        &["--view", "0", "--record", rec.to_str().expect("utf-8")],
    );
    // The viewer writes its port once listening, before the pipeline starts.
    let port_file = seen_out.join("view_port_run02.txt");
    let port: u16 = wait_for("the viewer's port file", WATCHDOG, || {
        std::fs::read_to_string(&port_file)
            .ok()?
            .trim()
            .parse()
            .ok()
    });
    let mut ws = subscribe(port, "/tracks/state");
    // Frames with tracks, during the run.
    let mut shown = Vec::new();
    while shown.len() < 20 {
        let (log_time, doc) = next_state(&mut ws);
        assert_eq!(log_time, doc.stamp_ns as u64, "log time = the step's stamp");
        if !doc.tracks.is_empty() {
            shown.push(doc);
        }
    }
    // Stop the viewer for the rest of the pipeline's run.
    let pid = wait_for("the viewer's pid", WATCHDOG, || {
        pid_with_arg(port_file.to_str().expect("utf-8"))
    });
    // SAFETY: kill(2) on a process this test's run started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    let tracker_done = seen_out.join("counters_run02.txt");
    wait_for("the tracker's end", WATCHDOG * 4, || {
        tracker_done.exists().then_some(())
    });
    // SAFETY: as above. Resumed, it sees the launcher's SIGTERM and stops.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    drop(ws);
    finish(seen, "the run with a viewer");
    finish(plain, "the plain run");

    // What the client was shown is what the tracker published at that step and revision.
    let mut published = BTreeMap::new();
    for m in roadfuse_record::read_recording(rec.join("run02.mcap")) {
        if let roadfuse_record::Recorded::Track { frame, .. } = m.expect("recording") {
            published.insert((frame.header.step, frame.header.revision), frame);
        }
    }
    for doc in &shown {
        let frame = published
            .get(&(doc.step, doc.revision))
            .unwrap_or_else(|| panic!("step {} revision {} was published", doc.step, doc.revision));
        let tracks = frame.tracks();
        assert_eq!(tracks.len(), doc.tracks.len(), "step {}", doc.step);
        for (t, j) in tracks.iter().zip(&doc.tracks) {
            assert_eq!((t.id, t.hits, t.misses), (j.id, j.hits, j.misses));
            let bits = |x: &[f64; 5]| x.map(f64::to_bits);
            assert_eq!(
                bits(&t.x),
                bits(&j.x),
                "track {} at step {}",
                t.id,
                doc.step
            );
        }
    }

    // The stopped viewer (and the recorder) changed nothing for the tracker.
    let a = roadfuse_testkit::read_counters(&plain_out.join("counters_run02.txt"));
    let b = roadfuse_testkit::read_counters(&tracker_done);
    for sensor in ["radar", "lidar"] {
        for what in ["received", "accepted"] {
            let k = format!("{what}.{sensor}");
            assert_eq!(a[&k], b[&k], "{k}");
        }
        let late = format!("late.{sensor}");
        assert_eq!((a[&late], b[&late]), (0, 0), "{late}");
    }
    assert_eq!(a["steps"], b["steps"]);
    let log = |out: &Path| std::fs::read(out.join("tracks_run02.csv")).expect("track log");
    assert!(
        log(&plain_out) == log(&seen_out),
        "the track logs of the two runs differ"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
