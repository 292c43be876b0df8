//! The viewer end to end (issue 17, "Must show" 1): a viewer serving in a thread of this test,
//! its own iceoryx2 deployment (a private prefix, root and site per test), a track or detection
//! publisher of the test, and a WebSocket client speaking the Foxglove protocol (subprotocol
//! `foxglove.sdk.v1`: JSON `advertise`/`subscribe`, binary message data = opcode 0x01, u32
//! subscription id, u64 log time, payload). Every wait is on an event (the listening callback,
//! a socket read) bounded by the watchdog; nothing sleeps to synchronise and nothing asserts a
//! duration.

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use clap::Parser;
use roadfuse_runtime::transport::{DetectionSink, Ipc, TrackSink, ipc_config, remove_prefix_files};
use roadfuse_testkit::watchdog::WATCHDOG;
use roadfuse_view::{Args, Report};
use roadfuse_wire::track::upper_index;
use roadfuse_wire::{Detection, TrackState, TrackStatus};
use tungstenite::client::IntoClientRequest as _;
use tungstenite::{Message, WebSocket};

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: Args,
}

fn config_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

/// One test's private iceoryx2 deployment and the viewer serving in it.
struct Deployment {
    prefix: String,
    root: PathBuf,
    site: String,
    dir: PathBuf,
}

impl Deployment {
    fn new(tag: &str) -> Self {
        let pid = std::process::id();
        let dir =
            roadfuse_testkit::fresh_dir(&std::env::temp_dir(), &format!("rf-view-{tag}-{pid}"));
        std::fs::create_dir_all(&dir).expect("test folder");
        Self {
            prefix: format!("rfvw{tag}{pid}_"),
            root: dir.join("ipc"),
            site: format!("vw{tag}"),
            dir,
        }
    }

    /// The test's own node in the deployment.
    fn node(&self, name: &str) -> Ipc {
        let cfg = ipc_config(
            &config_dir().join("iceoryx2.toml"),
            Some(&self.prefix),
            Some(&self.root),
        )
        .expect("iceoryx2 config");
        Ipc::new(&cfg, name, &self.site).expect("test node")
    }

    /// Starts the viewer in a thread; returns once it listens.
    fn start_viewer(&self) -> Viewer {
        self.start_viewer_with(&[])
    }

    /// [`Self::start_viewer`] with more options.
    fn start_viewer_with(&self, extra: &[&str]) -> Viewer {
        let port_file = self.dir.join("port");
        let argv: Vec<String> = [
            "view",
            "--port",
            "0",
            "--port-file",
            &port_file.display().to_string(),
            "--health-interval-s",
            "0.05",
            "--config-dir",
            &config_dir().display().to_string(),
            "--iceoryx2-prefix",
            &self.prefix,
            "--iceoryx2-root",
            &self.root.display().to_string(),
            "--site",
            &self.site,
        ]
        .iter()
        .chain(extra)
        .map(|s| s.to_string())
        .collect();
        let args = Cli::try_parse_from(argv).expect("viewer options").args;
        let stop = Arc::new(AtomicBool::new(false));
        let (addr_tx, addr_rx) = mpsc::channel();
        let (done_tx, done) = mpsc::channel();
        let flag = Arc::clone(&stop);
        std::thread::spawn(move || {
            let r = roadfuse_view::serve(&args, &|| flag.load(Ordering::SeqCst), &mut |a| {
                let _ = addr_tx.send(a);
            });
            let _ = done_tx.send(r.map_err(|e| format!("{e:#}")));
        });
        let addr = match addr_rx.recv_timeout(WATCHDOG) {
            Ok(a) => a,
            Err(_) => panic!("watchdog: the viewer did not listen: {:?}", done.try_recv()),
        };
        let written =
            std::fs::read_to_string(&port_file).expect("the port file exists once listening");
        assert_eq!(written.trim(), addr.port().to_string());
        Viewer { addr, stop, done }
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

struct Viewer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    done: mpsc::Receiver<Result<Report, String>>,
}

impl Viewer {
    /// Stops the viewer and returns its counters.
    fn finish(self) -> Report {
        self.stop.store(true, Ordering::SeqCst);
        self.done
            .recv_timeout(WATCHDOG)
            .expect("watchdog: the viewer stops when asked")
            .expect("the viewer ends without error")
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
    }
}

/// A Foxglove WebSocket client on the viewer; every read is bounded by the watchdog.
struct Client {
    ws: WebSocket<TcpStream>,
    channels: Vec<(u64, String)>,
}

/// One binary message-data frame.
struct MessageData {
    subscription: u32,
    log_time: u64,
    payload: Vec<u8>,
}

impl Client {
    fn connect(addr: SocketAddr) -> Self {
        let stream = TcpStream::connect(addr).expect("TCP connect");
        stream
            .set_read_timeout(Some(WATCHDOG))
            .expect("read timeout");
        let mut req = format!("ws://{addr}")
            .into_client_request()
            .expect("request");
        req.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            "foxglove.sdk.v1".parse().expect("header"),
        );
        let (ws, resp) = tungstenite::client::client(req, stream).expect("WebSocket handshake");
        assert_eq!(
            resp.headers()
                .get("sec-websocket-protocol")
                .and_then(|v| v.to_str().ok()),
            Some("foxglove.sdk.v1")
        );
        Self {
            ws,
            channels: Vec::new(),
        }
    }

    /// The next message; `None` when the server closed the connection.
    fn read(&mut self) -> Option<Message> {
        loop {
            match self.ws.read() {
                Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_)) => {}
                Ok(m) => return Some(m),
                Err(tungstenite::Error::Io(e))
                    if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) =>
                {
                    panic!("watchdog: no WebSocket message within {WATCHDOG:?}")
                }
                Err(_) => return None,
            }
        }
    }

    /// Notes the channels of a text message if it is an `advertise`.
    fn note(&mut self, text: &str) {
        let v: serde_json::Value = serde_json::from_str(text).expect("JSON text message");
        if v["op"] == "advertise" {
            for c in v["channels"].as_array().expect("channels") {
                let id = c["id"].as_u64().expect("channel id");
                let topic = c["topic"].as_str().expect("topic").to_owned();
                self.channels.push((id, topic));
            }
        }
    }

    /// Waits for the channel `topic` to be advertised and returns its id and advertisement.
    fn channel(&mut self, topic: &str) -> u64 {
        loop {
            if let Some((id, _)) = self.channels.iter().find(|(_, t)| t == topic) {
                return *id;
            }
            match self.read() {
                Some(Message::Text(t)) => self.note(t.as_str()),
                Some(_) => {}
                None => panic!("the server closed before advertising {topic}"),
            }
        }
    }

    fn subscribe(&mut self, subscription: u32, topic: &str) {
        let channel = self.channel(topic);
        let op = serde_json::json!({
            "op": "subscribe",
            "subscriptions": [{"id": subscription, "channelId": channel}],
        });
        self.ws
            .send(Message::text(op.to_string()))
            .expect("subscribe");
    }

    /// The next message data frame; `None` when the server closed.
    fn next_data(&mut self) -> Option<MessageData> {
        loop {
            match self.read()? {
                Message::Binary(b) => {
                    assert!(b.len() >= 13, "message data too short: {} bytes", b.len());
                    assert_eq!(b[0], 0x01, "opcode of message data");
                    let subscription = u32::from_le_bytes(b[1..5].try_into().expect("4 bytes"));
                    let log_time = u64::from_le_bytes(b[5..13].try_into().expect("8 bytes"));
                    return Some(MessageData {
                        subscription,
                        log_time,
                        payload: b[13..].to_vec(),
                    });
                }
                Message::Text(t) => self.note(t.as_str()),
                _ => {}
            }
        }
    }

    /// The next message data frame of `subscription`.
    fn next_of(&mut self, subscription: u32) -> MessageData {
        loop {
            let m = self.next_data().expect("the server is still serving");
            if m.subscription == subscription {
                return m;
            }
        }
    }
}

fn track(id: u64, status: TrackStatus, misses: u32, x: [f64; 5]) -> TrackState {
    let mut p_upper = [0.0; 15];
    for (i, v) in [(0, 4.0), (1, 1.0), (2, 0.25), (3, 0.01), (4, 0.001)] {
        p_upper[upper_index(i, i)] = v;
    }
    p_upper[upper_index(0, 1)] = 0.5;
    TrackState {
        id,
        status: status as u32,
        hits: 9,
        misses,
        reserved: 0,
        x,
        p_upper,
    }
}

/// Values whose shortest decimal forms are long: a lossy float path would change their bits.
fn known_tracks() -> Vec<TrackState> {
    vec![
        track(
            3,
            TrackStatus::Confirmed,
            0,
            [0.1 + 0.2, -47.123_456_789_012_34, 11.0 / 3.0, -2.9, 1e-7],
        ),
        track(
            8,
            TrackStatus::Confirmed,
            2,
            [-1.0 / 7.0, 123.456_789, 0.0, std::f64::consts::PI, -0.0],
        ),
        track(
            11,
            TrackStatus::Tentative,
            0,
            [f64::MIN_POSITIVE, 2.0f64.sqrt(), 1e-300, 0.5, 5e-324],
        ),
    ]
}

#[test]
fn a_client_decodes_the_published_track_frame_bit_for_bit() {
    let dep = Deployment::new("tr");
    let viewer = dep.start_viewer();
    let node = dep.node("test-tracker");
    let mut tracks = node.track_publisher().expect("track publisher");
    let mut client = Client::connect(viewer.addr);
    client.subscribe(1, "/tracks/state");
    client.subscribe(2, "/tracks");

    const STAMP_NS: i64 = 1_765_000_000_123_456_789;
    // A malformed frame first (a NaN speed): counted, never shown.
    tracks
        .send(&mut |f| {
            f.header.step = 6;
            f.header.stamp_ns = STAMP_NS - 100_000_000;
            f.header.count = 1;
            f.tracks[0] = track(1, TrackStatus::Confirmed, 0, [1.0, 2.0, f64::NAN, 0.0, 0.0]);
        })
        .expect("send");
    let published = known_tracks();
    tracks
        .send(&mut |f| {
            f.header.step = 7;
            f.header.stamp_ns = STAMP_NS;
            f.header.revision = 1;
            for t in &published {
                f.push(*t).expect("valid track");
            }
        })
        .expect("send");

    let m = client.next_of(1);
    assert_eq!(m.log_time, STAMP_NS as u64, "log time = the frame's stamp");
    let doc: serde_json::Value = serde_json::from_slice(&m.payload).expect("JSON payload");
    assert_eq!(
        doc["step"], 7,
        "the first frame shown is the valid one: {doc}"
    );
    assert_eq!(doc["stamp_ns"].as_i64(), Some(STAMP_NS));
    assert_eq!(doc["revision"], 1);
    let got = doc["tracks"].as_array().expect("tracks");
    assert_eq!(got.len(), published.len());
    for (g, t) in got.iter().zip(&published) {
        assert_eq!(g["id"].as_u64(), Some(t.id));
        assert_eq!(g["hits"], 9);
        let x: Vec<f64> = g["x"]
            .as_array()
            .expect("x")
            .iter()
            .map(|v| v.as_f64().expect("number"))
            .collect();
        let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&x), bits(&t.x), "track {}: {g}", t.id);
    }
    let status: Vec<&str> = got
        .iter()
        .map(|g| g["status"].as_str().expect("status"))
        .collect();
    assert_eq!(status, ["confirmed", "coasting", "tentative"]);
    // The 2σ ellipse of [[4, 0.5], [0.5, 1]], by hand: λ = 2.5 ± sqrt(1.5² + 0.5²).
    let r = 1.5f64.hypot(0.5);
    let e = &got[0]["ellipse_2sigma"];
    let (a, b) = (e[0].as_f64().expect("a"), e[1].as_f64().expect("b"));
    assert!((a - 2.0 * (2.5 + r).sqrt()).abs() < 1e-12, "{e}");
    assert!((b - 2.0 * (2.5 - r).sqrt()).abs() < 1e-12, "{e}");

    // The scene of the same frame: one box per track at its position.
    let scene = client.next_of(2);
    assert_eq!(scene.log_time, STAMP_NS as u64);
    let update: foxglove::messages::SceneUpdate =
        prost::Message::decode(scene.payload.as_slice()).expect("SceneUpdate");
    let ids: Vec<&str> = update.entities.iter().map(|e| e.id.as_str()).collect();
    assert_eq!(ids, ["3", "8", "11"]);
    for (e, t) in update.entities.iter().zip(&published) {
        let p = e.cubes[0]
            .pose
            .and_then(|p| p.position)
            .expect("box position");
        assert_eq!(
            (p.x.to_bits(), p.y.to_bits()),
            (t.x[0].to_bits(), t.x[1].to_bits())
        );
        assert_eq!(e.frame_id, "site");
    }

    drop(client);
    let report = viewer.finish();
    assert_eq!(report.tracks.received, 2, "{report}");
    assert_eq!(report.tracks.invalid, 1, "{report}");
    assert_eq!(report.invalid(), 1, "{report}");
}

#[test]
fn detections_are_shown_per_sensor_and_a_malformed_frame_is_counted_not_shown() {
    let dep = Deployment::new("det");
    let viewer = dep.start_viewer();
    let node = dep.node("test-radar-driver");
    // A driver's publisher: it copies every frame to the radar's tap, which the viewer reads
    // (its tap subscriber exists once the viewer listens); no tracker reads the detections.
    let mut radar = node.detection_publisher("radar").expect("radar publisher");
    let mut client = Client::connect(viewer.addr);
    client.subscribe(1, "/detections/radar");
    client.subscribe(2, "/tf");
    // Every configured sensor has its channel.
    client.channel("/detections/lidar");

    const STAMP_NS: i64 = 1_765_000_001_000_000_000;
    // Malformed: a NaN position, written past `push`'s checks.
    radar
        .send(&mut |f| {
            f.header.sensor_id = 1;
            f.header.stamp_ns = STAMP_NS - 1;
            f.header.count = 1;
            f.detections[0] = Detection::at(f64::NAN, 1.0);
        })
        .expect("send");
    let good = [
        Detection::at(-30.5, 4.25),
        Detection::at(12.0, -3.0)
            .with_motion(9.5, 3.0)
            .with_covariance(4.0, 0.0, 1.0)
            .with_object_id(17),
    ];
    radar
        .send(&mut |f| {
            f.header.sensor_id = 1;
            f.header.stamp_ns = STAMP_NS;
            for d in good {
                f.push(d).expect("valid detection");
            }
        })
        .expect("send");

    let m = client.next_of(1);
    assert_eq!(
        m.log_time, STAMP_NS as u64,
        "the first frame shown is the valid one"
    );
    let update: foxglove::messages::SceneUpdate =
        prost::Message::decode(m.payload.as_slice()).expect("SceneUpdate");
    assert_eq!(update.entities.len(), 2);
    for (e, d) in update.entities.iter().zip(&good) {
        let p = e.spheres[0]
            .pose
            .and_then(|p| p.position)
            .expect("position");
        assert_eq!((p.x, p.y), (d.x_m, d.y_m));
    }
    let second = &update.entities[1];
    assert_eq!(second.arrows.len(), 1, "heading arrow");
    // The covariance diag(4, 1): the 2σ ellipse reaches 4 m east of the detection.
    let east = second.lines[0].points[0];
    assert!((east.x - 16.0).abs() < 1e-12 && (east.y + 3.0).abs() < 1e-12);

    // The radar's pose: at the origin, facing west (boresight 270° in sensors.toml).
    let tf = client.next_of(2);
    let tf: foxglove::messages::FrameTransforms =
        prost::Message::decode(tf.payload.as_slice()).expect("FrameTransforms");
    let radar_tf = tf
        .transforms
        .iter()
        .find(|t| t.child_frame_id == "sensor/radar")
        .expect("the radar's pose");
    assert_eq!(radar_tf.parent_frame_id, "site");
    let q = radar_tf.rotation.expect("rotation");
    assert!((q.z.abs() - 1.0).abs() < 1e-12, "a half turn: {q:?}");

    let report = viewer.finish();
    let radar_counts = &report.detections[0];
    assert_eq!(radar_counts.name, "radar");
    assert_eq!(
        (radar_counts.received, radar_counts.invalid),
        (2, 1),
        "{report}"
    );
    // Until the server closed, every radar message was of the valid frame.
    while let Some(m) = client.next_data() {
        if m.subscription == 1 {
            assert_eq!(m.log_time, STAMP_NS as u64, "only the valid frame is shown");
        }
    }
}

#[derive(Parser)]
struct TrackerCli {
    #[command(flatten)]
    args: roadfuse_pipeline::nodes::tracker::Args,
}

/// The target of the run: 10 m/s east along y = 5 m, seen by both sensors.
fn target_x_m(t_ns: i64) -> f64 {
    -60.0 + 10.0 * t_ns as f64 * 1e-9
}

#[test]
fn during_a_run_the_tracks_shown_are_the_tracks_the_tracker_published() {
    let dep = Deployment::new("run");
    let viewer = dep.start_viewer();
    let out = dep.dir.join("tracker");
    let argv: Vec<String> = [
        "tracker",
        "--out",
        &out.display().to_string(),
        "--run",
        "viewed",
        "--health-interval-s",
        "0",
        "--config-dir",
        &config_dir().display().to_string(),
        "--iceoryx2-prefix",
        &dep.prefix,
        "--iceoryx2-root",
        &dep.root.display().to_string(),
        "--site",
        &dep.site,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let tracker_args = TrackerCli::try_parse_from(argv)
        .expect("tracker options")
        .args;
    let (tracker_tx, tracker_done) = mpsc::channel();
    std::thread::spawn(move || {
        let r = roadfuse_pipeline::nodes::tracker::run(&tracker_args);
        let _ = tracker_tx.send(r.map_err(|e| format!("{e:#}")));
    });
    let mut client = Client::connect(viewer.addr);
    client.subscribe(1, "/tracks/state");

    // The drivers: 3 s of a radar and a LiDAR at 10 Hz, then the end of both streams.
    let node = dep.node("test-drivers");
    let mut radar = node.detection_publisher("radar").expect("radar publisher");
    let mut lidar = node.detection_publisher("lidar").expect("lidar publisher");
    for p in [&radar, &lidar] {
        assert!(
            p.wait_for_subscriber(WATCHDOG.as_millis() as u64, &|| false),
            "the tracker subscribes"
        );
    }
    const T0_NS: i64 = 1_765_000_000_000_000_000;
    for k in 0..30u64 {
        let t = T0_NS + k as i64 * 100_000_000;
        let x = target_x_m(t - T0_NS);
        radar
            .send(&mut |f| {
                f.header.sensor_id = 1;
                f.header.sequence = k;
                f.header.stamp_ns = t;
                f.push(Detection::at(x, 5.0).with_motion(10.0, 0.0))
                    .expect("valid");
            })
            .expect("radar frame");
        lidar
            .send(&mut |f| {
                f.header.sensor_id = 2;
                f.header.sequence = k;
                f.header.stamp_ns = t + 20_000_000;
                f.push(Detection::at(x + 0.2, 5.1)).expect("valid");
            })
            .expect("lidar frame");
    }
    for (p, id) in [(&mut radar, 1u16), (&mut lidar, 2u16)] {
        p.send(&mut |f| {
            f.header.sensor_id = id;
            f.header.sequence = 30;
            f.header.stamp_ns = T0_NS + 3_000_000_000;
            f.header.flags = roadfuse_wire::FLAG_END_OF_STREAM;
        })
        .expect("end of stream");
    }

    // At least one frame with a track is shown while the tracker runs.
    let mut shown = Vec::new();
    loop {
        let m = client.next_of(1);
        let doc: serde_json::Value = serde_json::from_slice(&m.payload).expect("JSON");
        let has_tracks = !doc["tracks"].as_array().expect("tracks").is_empty();
        shown.push(doc);
        if has_tracks {
            break;
        }
    }
    tracker_done
        .recv_timeout(WATCHDOG)
        .expect("watchdog: the tracker ends at the end of its streams")
        .expect("the tracker ends without error");
    let report = viewer.finish();
    while let Some(m) = client.next_data() {
        if m.subscription == 1 {
            shown.push(serde_json::from_slice(&m.payload).expect("JSON"));
        }
    }
    assert_eq!(report.invalid(), 0, "{report}");

    // Every frame shown holds exactly the tracker's rows of its step, bit for bit.
    let log = std::fs::read(out.join("tracks_viewed.csv")).expect("the tracker's track log");
    let rows = roadfuse_data::track_record::read_track_log(&log).expect("track log");
    assert!(!rows.is_empty(), "the tracker confirmed the target");
    let mut compared = 0;
    for doc in &shown {
        let step = doc["step"].as_u64().expect("step");
        let want: Vec<_> = rows.iter().filter(|r| r.step == step).collect();
        let got = doc["tracks"].as_array().expect("tracks");
        assert_eq!(got.len(), want.len(), "step {step}: {doc}");
        for (g, r) in got.iter().zip(want) {
            assert_eq!(g["id"].as_u64(), Some(r.id));
            assert_eq!(doc["stamp_ns"].as_i64(), Some(r.stamp_ns));
            let x: Vec<u64> = g["x"]
                .as_array()
                .expect("x")
                .iter()
                .map(|v| v.as_f64().expect("number").to_bits())
                .collect();
            let logged = [r.x_m, r.y_m, r.v_mps, r.yaw_rad, r.yaw_rate_radps].map(f64::to_bits);
            assert_eq!(x, logged, "step {step} track {}", r.id);
            compared += 1;
        }
    }
    assert!(compared > 0, "no shown frame held a track");
}

#[test]
fn replaying_a_dataset_run_shows_the_targets_reference_at_each_track_frame() {
    use roadfuse_data::csvio::{Mode, read_records};
    use roadfuse_data::manifest::Manifest;
    use roadfuse_data::records::TargetFix;
    let dataset = roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(1, 0, 3),
    );
    let manifest = Manifest::load(&dataset).expect("manifest");
    let run = &manifest.runs[0];
    let (fixes, _) = read_records::<TargetFix>(&dataset.join(run.target_gnss_path()), Mode::Strict)
        .expect("target GNSS");
    let reference = roadfuse_data::convert::reference_track(&manifest.site, &fixes);
    // Two fixes in the middle of the run: a frame at the first one's time and one half way.
    let (a, b) = (
        reference[reference.len() / 2],
        reference[reference.len() / 2 + 1],
    );
    let half_ns = a.0 + (b.0 - a.0) / 2;
    let w = (half_ns - a.0) as f64 / (b.0 - a.0) as f64;
    let want_half = (a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2));

    let dep = Deployment::new("ref");
    let viewer = dep.start_viewer_with(&[
        "--dataset",
        &dataset.display().to_string(),
        "--run",
        &run.name,
    ]);
    let node = dep.node("test-tracker");
    let mut tracks = node.track_publisher().expect("track publisher");
    let mut client = Client::connect(viewer.addr);
    client.subscribe(1, "/tracks/state");
    client.subscribe(2, "/reference");
    for (step, stamp) in [(1u64, a.0), (2, half_ns)] {
        tracks
            .send(&mut |f| {
                f.header.step = step;
                f.header.stamp_ns = stamp;
                f.push(known_tracks()[0]).expect("valid");
            })
            .expect("send");
        // The latest frame may come twice (sent, and replayed to the new subscription).
        let doc = loop {
            let doc: serde_json::Value =
                serde_json::from_slice(&client.next_of(1).payload).expect("JSON");
            assert!(doc["step"].as_u64() <= Some(step), "{doc}");
            if doc["step"] == step {
                break doc;
            }
        };
        let r = &doc["reference"];
        let got = (
            r["east_m"].as_f64().expect("east"),
            r["north_m"].as_f64().expect("north"),
        );
        let want = if step == 1 { (a.1, a.2) } else { want_half };
        assert!(
            (got.0 - want.0).abs() < 1e-9 && (got.1 - want.1).abs() < 1e-9,
            "step {step}: {got:?} != {want:?}"
        );
        let scene = loop {
            let m = client.next_of(2);
            if m.log_time == stamp as u64 {
                break m;
            }
        };
        let scene: foxglove::messages::SceneUpdate =
            prost::Message::decode(scene.payload.as_slice()).expect("SceneUpdate");
        let marker = scene
            .entities
            .iter()
            .find(|e| e.id == "reference")
            .expect("the reference marker");
        let p = marker.spheres[0]
            .pose
            .and_then(|p| p.position)
            .expect("position");
        assert_eq!((p.x, p.y), got);
        assert!(
            scene.entities.iter().any(|e| e.id == "cv"),
            "the CV is drawn from its GNSS"
        );
    }
    drop(client);
    viewer.finish();
}

#[test]
fn the_trackers_status_file_is_published_on_health() {
    use roadfuse_pipeline::health::{STATUS_VERSION, Status, write_status};
    let dep = Deployment::new("hl");
    let status_path = dep.dir.join("status_live.json");
    let status = Status {
        version: STATUS_VERSION,
        process: "tracker".into(),
        run: "live".into(),
        pid: 1,
        unix_time_s: 1.0,
        uptime_s: 2.0,
        interval_s: 5.0,
        steps: 4321,
        steps_interval: 50,
        confirmed_tracks: 3,
        update_p99_us: Some(12.5),
        update_max_us: Some(40.0),
        sensors: Vec::new(),
        warnings: Vec::new(),
    };
    write_status(&status_path, &status).expect("status file");
    let viewer = dep.start_viewer_with(&["--status", &status_path.display().to_string()]);
    let mut client = Client::connect(viewer.addr);
    client.subscribe(1, "/health");
    let doc: serde_json::Value = serde_json::from_slice(&client.next_of(1).payload).expect("JSON");
    assert_eq!(doc["tracker"]["steps"], 4321, "{doc}");
    assert_eq!(doc["tracker"]["confirmed_tracks"], 3);
    assert_eq!(doc["viewer"]["tracks"]["name"], "tracks");
    assert!(doc["tracker_error"].is_null(), "{doc}");
    // A status file that goes away is reported, not fatal.
    std::fs::remove_file(&status_path).expect("remove");
    loop {
        let doc: serde_json::Value =
            serde_json::from_slice(&client.next_of(1).payload).expect("JSON");
        if doc["tracker"].is_null() {
            assert!(doc["tracker_error"].is_string(), "{doc}");
            break;
        }
    }
    drop(client);
    let report = viewer.finish();
    assert!(report.health >= 2, "{report}");
}

#[test]
fn a_client_that_stops_reading_never_holds_up_the_viewer() {
    let dep = Deployment::new("slow");
    let viewer = dep.start_viewer_with(&["--backlog", "8"]);
    let node = dep.node("test-tracker");
    let mut tracks = node.track_publisher().expect("track publisher");
    // A subscribes and then never reads again: its socket and its queue fill up.
    let mut stuck = Client::connect(viewer.addr);
    stuck.subscribe(1, "/tracks/state");
    let full: Vec<TrackState> = (1..=roadfuse_wire::MAX_TRACKS as u64)
        .map(|id| {
            track(
                id,
                TrackStatus::Confirmed,
                0,
                [id as f64, -(id as f64), 1.0, 0.5, 0.0],
            )
        })
        .collect();
    // About 60 KB of JSON per frame: 120 MB in all, far more than the socket buffers hold.
    const FRAMES: u64 = 2_000;
    for step in 1..=FRAMES {
        tracks
            .send(&mut |f| {
                f.header.step = step;
                f.header.stamp_ns = step as i64 * 100_000_000;
                for t in &full {
                    f.push(*t).expect("valid");
                }
            })
            .expect("the tracks service never waits for a reader");
    }
    // The viewer still serves: a second client gets the last frame.
    let mut fresh = Client::connect(viewer.addr);
    fresh.subscribe(1, "/tracks/state");
    loop {
        let doc: serde_json::Value =
            serde_json::from_slice(&fresh.next_of(1).payload).expect("JSON");
        if doc["step"] == FRAMES {
            assert_eq!(doc["tracks"].as_array().map(Vec::len), Some(full.len()));
            break;
        }
    }
    drop((stuck, fresh));
    let report = viewer.finish();
    // From its first frame on, every frame was received or counted as missed (the tracks
    // service replaces the oldest for a reader that is behind); none was invalid.
    assert!(report.tracks.sent >= 1, "{report}");
    assert!(
        report.tracks.received + report.tracks.missed <= FRAMES,
        "{report}"
    );
    assert_eq!(report.invalid(), 0, "{report}");
}
