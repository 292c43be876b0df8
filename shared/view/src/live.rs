//! The viewer's life: the Foxglove channels and WebSocket server, the one thread that drains
//! the iceoryx2 subscribers and turns each frame into messages, the replay of the latest state
//! to a client that subscribes, the health tick, and the counters ([`Report`]).
//!
//! **Why the viewer cannot slow the pipeline.** It reads each sensor's detections through
//! [`open_detections`] (the per-sensor tap service with overflow, which every driver publishes
//! a copy to while an observer is attached) and the tracks service, which allows overflow with history 1: a
//! slow or stopped viewer loses its own oldest samples, and no publisher ever waits for it.
//! Only this thread touches iceoryx2; it copies each frame out of shared memory at once,
//! releasing the sample, and converts it only when a client subscribes to the channel. The
//! WebSocket side never blocks it either: `foxglove`'s server (0.25, `websocket/connected_client.rs`
//! and `connected_client/send_lossy.rs`) gives every client a bounded queue
//! (`message_backlog_size`, [`crate::Args::backlog`]) filled with `try_send`, and when the queue
//! of a slow client is full it drops that client's *oldest* queued message to make room; the
//! socket writes happen on the server's own tokio threads.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use foxglove::messages::{FrameTransforms, SceneUpdate};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{
    Channel, ChannelId, Context, PartialMetadata, RawChannel, Schema, SinkId, WebSocketServer,
};
use roadfuse_fusion::config::SensorSpec;
use roadfuse_pipeline::health::{Status, read_status};
use roadfuse_runtime::transport::{
    DetectionSource, Ipc, IpcDetectionSubscriber, TrackSource, TransportError, WaitMode, Wake, idle,
};
use roadfuse_wire::{DetectionFrame, FLAG_HEARTBEAT, MAX_TRACKS, TrackFrame};
use serde::Serialize;

use crate::check::{check_detection_frame, check_track_frame};
use crate::convert::{
    SensorPose, compass_to_yaw_rad, cv_transforms, detection_scene, log_time_ns, reference_scene,
    sensor_color, sensor_transforms, track_scene, track_state_json,
};
use crate::reference::Reference;

/// The subscriber the viewer reads a sensor's detections through: the sensor's tap
/// ([`Ipc::detection_tap_subscriber`]), the observers' copy whose queue overflows, so that the
/// viewer can never stall its driver (frames it did not read in time are replaced and show as
/// gaps in `header.sequence`).
pub fn open_detections(node: &Ipc, sensor: &str) -> Result<IpcDetectionSubscriber, TransportError> {
    node.detection_tap_subscriber(sensor)
}

/// The longest the drain thread blocks when nothing arrived before it looks at its
/// subscribers, the stop request and the clock again (event mode: on the detections' wake
/// event; a track frame waits at most this long). In poll mode (`--wait poll`) the viewer
/// sleeps 1 ms instead of busy-polling a core: it is no part of the latency path.
pub const IDLE_WAIT: Duration = Duration::from_millis(5);

/// Topic of a sensor's detections.
pub fn detections_topic(sensor: &str) -> String {
    format!("/detections/{sensor}")
}

/// Topic of the tracks as a scene.
pub const TRACKS_TOPIC: &str = "/tracks";
/// Topic of the tracks as JSON (the exact state values).
pub const STATE_TOPIC: &str = "/tracks/state";
/// Topic of the health counters (JSON).
pub const HEALTH_TOPIC: &str = "/health";
/// Topic of the sensor poses.
pub const TF_TOPIC: &str = "/tf";
/// Topic of the reference marker (only with `--dataset --run`).
pub const REFERENCE_TOPIC: &str = "/reference";

/// What the viewer counted on one input (a sensor's detections, or the tracks).
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct InputCounters {
    /// The input: a sensor name, or `tracks`.
    pub name: String,
    /// Frames received from iceoryx2.
    pub received: u64,
    /// Frames dropped because they failed validation (never shown).
    pub invalid: u64,
    /// Heartbeat frames (nothing to show; the last scene stays).
    pub heartbeats: u64,
    /// Frames converted and handed to the WebSocket server (a client was subscribed).
    pub sent: u64,
    /// Frames the viewer never saw: gaps in the detection frames' `sequence` (the tap replaced
    /// them while the viewer was behind) or in the track frames' `step`.
    pub missed: u64,
}

impl InputCounters {
    /// Counts the frames missed before the frame numbered `n` (a sequence or a step) after
    /// `last`; a number that does not advance (a restarted publisher, a revision) misses none.
    fn note_number(&mut self, last: &mut Option<u64>, n: u64) {
        if let Some(l) = *last
            && n > l
        {
            self.missed += n - l - 1;
        }
        *last = Some(n);
    }
}

/// The viewer's counters, printed at exit and published on `/health`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct Report {
    /// The WebSocket port the server listened on.
    pub port: u16,
    /// Per sensor, in configured order.
    pub detections: Vec<InputCounters>,
    /// The tracks service.
    pub tracks: InputCounters,
    /// Latest state sent again to a client that subscribed (one per subscription).
    pub replays: u64,
    /// `/health` messages published.
    pub health: u64,
    /// Clients connected at the last health tick.
    pub clients: usize,
}

impl Report {
    /// Frames dropped as invalid, on every input.
    pub fn invalid(&self) -> u64 {
        self.tracks.invalid + self.detections.iter().map(|d| d.invalid).sum::<u64>()
    }
}

impl std::fmt::Display for Report {
    /// `view: port P; radar N frames (I invalid, H heartbeats, S sent); …; tracks …; dropped D`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "view: port {}", self.port)?;
        for c in self.detections.iter().chain([&self.tracks]) {
            write!(
                f,
                "; {} {} frames ({} invalid, {} heartbeats, {} missed, {} sent)",
                c.name, c.received, c.invalid, c.heartbeats, c.missed, c.sent
            )?;
        }
        write!(
            f,
            "; dropped {}; replays {}; health {}",
            self.invalid(),
            self.replays,
            self.health
        )
    }
}

/// What the drain thread needs to know of the server's events: a client subscribed to a
/// channel (so that it gets the latest state at once, not at the next frame).
struct Subscriptions(mpsc::Sender<(ChannelId, SinkId)>);

impl ServerListener for Subscriptions {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        if let Some(sink) = client.sink_id() {
            let _ = self.0.send((channel.id(), sink));
        }
    }
}

/// The JSON schema of `/tracks/state`.
fn state_schema() -> Schema {
    let number = serde_json::json!({"type": "number"});
    let schema = serde_json::json!({
        "title": "roadfuse.TrackFrameState",
        "description": "One track frame of the roadfuse tracker: the CTRV state of every track, exactly as published",
        "type": "object",
        "properties": {
            "step": {"type": "integer", "description": "scheduler step k"},
            "stamp_ns": {"type": "integer", "description": "step time t_k, ns on the common time base"},
            "revision": {"type": "integer", "description": "output revision of the step (a late frame re-runs it)"},
            "truncated": {"type": "boolean"},
            "tracks": {"type": "array", "items": {
                "type": "object",
                "properties": {
                    "id": {"type": "integer"},
                    "status": {"type": "string", "enum": ["tentative", "confirmed", "coasting"]},
                    "hits": {"type": "integer"},
                    "misses": {"type": "integer"},
                    "x": {"type": "array", "items": number, "minItems": 5, "maxItems": 5,
                          "description": "[px_m, py_m, v_mps, psi_rad, psi_dot_radps]"},
                    "ellipse_2sigma": {"type": ["array", "null"], "items": number,
                          "description": "[a_m, b_m, angle_rad] of the 2-sigma position ellipse"}
                }
            }},
            "reference": {"type": "object", "properties": {"east_m": number, "north_m": number}}
        }
    });
    Schema::new(
        "roadfuse.TrackFrameState",
        "jsonschema",
        schema.to_string().into_bytes(),
    )
}

/// The JSON schema of `/health`.
fn health_schema() -> Schema {
    let counters = serde_json::json!({"type": "object", "properties": {
        "name": {"type": "string"}, "received": {"type": "integer"}, "invalid": {"type": "integer"},
        "heartbeats": {"type": "integer"}, "sent": {"type": "integer"},
        "missed": {"type": "integer"}}});
    let schema = serde_json::json!({
        "title": "roadfuse.ViewHealth",
        "description": "The viewer's counters and, with --status, the tracker's status file (docs/operations.md)",
        "type": "object",
        "properties": {
            "viewer": {"type": "object", "properties": {
                "port": {"type": "integer"}, "detections": {"type": "array", "items": counters},
                "tracks": counters, "replays": {"type": "integer"}, "health": {"type": "integer"},
                "clients": {"type": "integer"}}},
            "tracker": {"type": ["object", "null"], "description": "roadfuse_pipeline::health::Status"},
            "tracker_error": {"type": ["string", "null"]}
        }
    });
    Schema::new(
        "roadfuse.ViewHealth",
        "jsonschema",
        schema.to_string().into_bytes(),
    )
}

fn json_channel(ctx: &Arc<Context>, topic: &str, schema: Schema) -> Result<Arc<RawChannel>> {
    ctx.channel_builder(topic)
        .message_encoding("json")
        .schema(schema)
        .build_raw()
        .with_context(|| format!("creating the channel {topic}"))
}

/// One sensor's input: its subscriber, its channel, the last valid frame.
struct SensorInput {
    spec: SensorSpec,
    sub: IpcDetectionSubscriber,
    channel: Channel<SceneUpdate>,
    color: foxglove::messages::Color,
    scratch: Box<DetectionFrame>,
    last: Option<Box<DetectionFrame>>,
    last_sequence: Option<u64>,
    counters: InputCounters,
}

/// The channels of the tracks.
struct TrackOutputs {
    scene: Channel<SceneUpdate>,
    state: Arc<RawChannel>,
    reference: Option<(Channel<SceneUpdate>, Reference)>,
    /// `/tf`: the fixed poses, and with a reference the CV's pose at each track frame.
    tf: Channel<FrameTransforms>,
    /// The sensors riding on the CV (`frame = "body"`, `pose_source = "cv_gnss"`).
    cv_sensors: Vec<String>,
}

/// Copies the header and the valid entries of a received frame (the rest is never read).
fn copy_detections(dst: &mut DetectionFrame, src: &DetectionFrame) {
    dst.header = src.header;
    let n = src.detections().len();
    dst.detections[..n].copy_from_slice(&src.detections[..n]);
}

fn copy_tracks(dst: &mut TrackFrame, src: &TrackFrame) {
    dst.header = src.header;
    let n = (src.header.count as usize).min(MAX_TRACKS);
    dst.tracks[..n].copy_from_slice(&src.tracks[..n]);
}

/// The poses the configuration declares: a fixed sensor's coverage position and boresight; a
/// radar without a coverage stands at the site origin facing east (the site frame is
/// radar-centric); a sensor on a moving platform (`frame = "body"`) has no fixed pose.
pub fn sensor_poses(sensors: &[SensorSpec]) -> Vec<SensorPose> {
    use roadfuse_fusion::config::CoordinateFrame;
    sensors
        .iter()
        .filter_map(|s| match (&s.coverage, s.frame) {
            (_, CoordinateFrame::Body) => None,
            (Some(c), _) => Some(SensorPose {
                name: s.name.clone(),
                east_m: c.east_m,
                north_m: c.north_m,
                yaw_rad: compass_to_yaw_rad(c.boresight_deg),
            }),
            (None, _) if s.group == "radar" => Some(SensorPose {
                name: s.name.clone(),
                east_m: 0.0,
                north_m: 0.0,
                yaw_rad: 0.0,
            }),
            (None, _) => None,
        })
        .collect()
}

/// Writes `port` to `path` atomically (beside it, then renamed), so a reader never sees a
/// partial number.
fn write_port_file(path: &Path, port: u16) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, format!("{port}\n"))
        .with_context(|| format!("--port-file: writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| {
        format!(
            "--port-file: renaming {} to {}",
            tmp.display(),
            path.display()
        )
    })
}

/// The `/health` document.
#[derive(Serialize)]
struct HealthDoc<'a> {
    viewer: &'a Report,
    tracker: Option<&'a Status>,
    tracker_error: Option<&'a str>,
}

/// Runs the viewer with `args` until `stop()` or a termination request (SIGINT/SIGTERM),
/// calling `on_listening` once with the bound address when the server accepts connections
/// (after every iceoryx2 subscriber exists). Returns the counters.
pub fn serve(
    args: &crate::Args,
    stop: &dyn Fn() -> bool,
    on_listening: &mut dyn FnMut(SocketAddr),
) -> Result<Report> {
    args.check()?;
    let reference = match (&args.dataset, &args.run) {
        (Some(dir), Some(run)) => Some(Reference::load(dir, run)?),
        _ => None,
    };
    let started = args.process.start("view")?;
    let node = started.node("view")?;
    // The wake listener before the subscribers, so no first frame's notification is missed.
    let wake = match started.rt.wait {
        WaitMode::Event => Some(node.detection_wake()?),
        WaitMode::Poll => None,
    };
    let ctx = Context::new();
    let sensors = started.config.sensors.sensor.clone();
    let mut inputs = Vec::with_capacity(sensors.len());
    for (i, spec) in sensors.into_iter().enumerate() {
        let sub = open_detections(&node, &spec.name)
            .with_context(|| format!("subscribing to sensor {}", spec.name))?;
        let channel = ctx
            .channel_builder(detections_topic(&spec.name))
            .build::<SceneUpdate>();
        inputs.push(SensorInput {
            counters: InputCounters {
                name: spec.name.clone(),
                ..InputCounters::default()
            },
            spec,
            sub,
            channel,
            color: sensor_color(i),
            scratch: DetectionFrame::boxed(0, 0, 0),
            last: None,
            last_sequence: None,
        });
    }
    let mut track_sub = node
        .track_subscriber()
        .context("subscribing to the tracks")?;
    let outputs = TrackOutputs {
        scene: ctx.channel_builder(TRACKS_TOPIC).build::<SceneUpdate>(),
        state: json_channel(&ctx, STATE_TOPIC, state_schema())?,
        reference: reference.map(|r| {
            (
                ctx.channel_builder(REFERENCE_TOPIC).build::<SceneUpdate>(),
                r,
            )
        }),
        tf: ctx.channel_builder(TF_TOPIC).build::<FrameTransforms>(),
        cv_sensors: inputs
            .iter()
            .filter(|i| {
                i.spec.frame == roadfuse_fusion::config::CoordinateFrame::Body
                    && i.spec.pose_source.as_deref() == Some("cv_gnss")
            })
            .map(|i| i.spec.name.clone())
            .collect(),
    };
    let health = json_channel(&ctx, HEALTH_TOPIC, health_schema())?;
    let tf = &outputs.tf;
    let poses = sensor_transforms(
        &sensor_poses(&inputs.iter().map(|s| s.spec.clone()).collect::<Vec<_>>()),
        0,
    );

    let (sub_tx, sub_rx) = mpsc::channel();
    let server = WebSocketServer::new()
        .name("roadfuse view")
        .bind(args.host.clone(), args.port)
        .context(&ctx)
        .message_backlog_size(args.backlog)
        .listener(Arc::new(Subscriptions(sub_tx)))
        .start_blocking()
        .with_context(|| {
            format!(
                "starting the WebSocket server on {}:{}",
                args.host, args.port
            )
        })?;
    let port = server.port();
    let addr = listening_addr(&args.host, port);
    if let Some(path) = &args.port_file
        && let Err(e) = write_port_file(path, port)
    {
        // The server would otherwise go on serving without its owner.
        drop(server.stop());
        return Err(e);
    }
    tracing::info!(
        url = %format!("ws://{}:{port}", args.host),
        sensors = inputs.len(),
        "view: serving the Foxglove WebSocket protocol"
    );
    on_listening(addr);

    let mut report = Report {
        port,
        ..Report::default()
    };
    report.tracks.name = "tracks".to_owned();
    let mut track_scratch = TrackFrame::boxed(0, 0);
    let mut last_tracks: Option<Box<TrackFrame>> = None;
    let mut status: (Option<Status>, Option<String>) = (None, None);
    let mut newest_stamp_ns: Option<i64> = None;
    let health_every = Duration::from_secs_f64(args.health_interval_s);
    let mut next_health = Instant::now();
    let mut last_step = None;
    loop {
        if stop() || node.termination_requested() {
            break;
        }
        let mut got = false;
        for input in &mut inputs {
            // At most a buffer's worth per pass, so that one busy sensor cannot starve the rest.
            for _ in 0..roadfuse_wire::services::TAP.subscriber_max_buffer_size {
                let scratch = &mut input.scratch;
                if !input.sub.try_recv(&mut |f| copy_detections(scratch, f))? {
                    break;
                }
                got = true;
                on_detection_frame(input, &mut newest_stamp_ns);
            }
        }
        while track_sub.try_recv(&mut |f| copy_tracks(&mut track_scratch, f))? {
            got = true;
            report.tracks.received += 1;
            if let Err(e) = check_track_frame(&track_scratch) {
                report.tracks.invalid += 1;
                if report.tracks.invalid == 1 {
                    tracing::warn!(
                        "view: dropped an invalid track frame: {e} (later ones are counted)"
                    );
                }
                continue;
            }
            report
                .tracks
                .note_number(&mut last_step, track_scratch.header.step);
            let stamp = track_scratch.header.stamp_ns;
            newest_stamp_ns = Some(newest_stamp_ns.map_or(stamp, |n| n.max(stamp)));
            let frame = match &mut last_tracks {
                Some(last) => {
                    std::mem::swap(last, &mut track_scratch);
                    last
                }
                None => last_tracks.insert(std::mem::replace(
                    &mut track_scratch,
                    TrackFrame::boxed(0, 0),
                )),
            };
            if send_tracks(&outputs, frame, None) {
                report.tracks.sent += 1;
            }
        }
        while let Ok((channel, sink)) = sub_rx.try_recv() {
            report.replays += u64::from(replay(
                channel,
                sink,
                &inputs,
                &outputs,
                last_tracks.as_deref(),
                tf,
                &poses,
            ));
        }
        if Instant::now() >= next_health {
            next_health = Instant::now() + health_every;
            if let Some(path) = &args.status {
                status = match read_status(path) {
                    Ok(s) => (Some(s), None),
                    Err(e) => (None, Some(e.to_string())),
                };
            }
            report.clients = server.client_count();
            report.detections = inputs.iter().map(|i| i.counters.clone()).collect();
            if health.has_sinks() {
                let doc = HealthDoc {
                    viewer: &report,
                    tracker: status.0.as_ref(),
                    tracker_error: status.1.as_deref(),
                };
                let text = serde_json::to_vec(&doc).context("encoding /health")?;
                health.log_with_meta(
                    &text,
                    PartialMetadata::with_log_time(health_time(newest_stamp_ns)),
                );
                report.health += 1;
            }
            // The poses again, for a panel opened after the client subscribed.
            tf.log_with_time(&poses, 0u64);
        }
        if !got {
            match &wake {
                Some(w) => idle(Some(w as &dyn Wake), IDLE_WAIT)?,
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }
    report.detections = inputs.iter().map(|i| i.counters.clone()).collect();
    report.clients = server.client_count();
    // Dropping the shutdown handle aborts the client tasks at once.
    drop(server.stop());
    Ok(report)
}

/// The address a client reaches the server at: `host` (an address, or a name resolved) and the
/// bound port; 127.0.0.1 when the name does not resolve.
fn listening_addr(host: &str, port: u16) -> SocketAddr {
    use std::net::ToSocketAddrs as _;
    (host, port)
        .to_socket_addrs()
        .ok()
        .and_then(|mut a| a.next())
        .unwrap_or_else(|| SocketAddr::from(([127, 0, 0, 1], port)))
}

/// The log time of a `/health` message: the newest sample stamp seen (so that the Plot panel
/// shows it on the same time axis as the frames), or the wall clock before the first frame.
fn health_time(newest_stamp_ns: Option<i64>) -> u64 {
    match newest_stamp_ns {
        Some(ns) => log_time_ns(ns),
        None => std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)),
    }
}

/// A detection frame just copied into `input.scratch`: counted, checked, kept as the last one
/// and sent when a client listens.
fn on_detection_frame(input: &mut SensorInput, newest: &mut Option<i64>) {
    input.counters.received += 1;
    let f = &input.scratch;
    if let Err(e) = check_detection_frame(f, input.spec.id) {
        input.counters.invalid += 1;
        if input.counters.invalid == 1 {
            tracing::warn!(sensor = %input.spec.name, "view: dropped an invalid detection frame: {e} (later ones are counted)");
        }
        return;
    }
    input
        .counters
        .note_number(&mut input.last_sequence, f.header.sequence);
    if f.header.flags & FLAG_HEARTBEAT != 0 {
        input.counters.heartbeats += 1;
        return;
    }
    let stamp = f.header.stamp_ns;
    *newest = Some(newest.map_or(stamp, |n| n.max(stamp)));
    let last = match &mut input.last {
        Some(last) => {
            std::mem::swap(last, &mut input.scratch);
            last
        }
        None => input.last.insert(std::mem::replace(
            &mut input.scratch,
            DetectionFrame::boxed(0, 0, 0),
        )),
    };
    if input.channel.has_sinks() {
        let scene = detection_scene(&input.spec.name, last, input.color);
        input.channel.log_with_meta_to_sink(
            &scene,
            PartialMetadata::with_log_time(log_time_ns(stamp)),
            None,
        );
        input.counters.sent += 1;
    }
}

/// Sends a track frame on the channels that have a subscriber: to every client, or with
/// `target = (channel, sink)` only on that channel to that client (a replay). Returns whether
/// any channel had a subscriber.
fn send_tracks(
    out: &TrackOutputs,
    frame: &TrackFrame,
    target: Option<(ChannelId, SinkId)>,
) -> bool {
    let stamp = frame.header.stamp_ns;
    let meta = PartialMetadata::with_log_time(log_time_ns(stamp));
    let reference = out.reference.as_ref().and_then(|(_, r)| r.at(stamp));
    let cv = out.reference.as_ref().and_then(|(_, r)| r.cv_at(stamp));
    let sink = target.map(|(_, s)| s);
    let wanted = |id: ChannelId| target.is_none_or(|(c, _)| c == id);
    let mut sent = false;
    if wanted(out.scene.id()) && out.scene.has_sinks() {
        out.scene
            .log_with_meta_to_sink(&track_scene(frame), meta, sink);
        sent = true;
    }
    if wanted(out.state.id()) && out.state.has_sinks() {
        match serde_json::to_vec(&track_state_json(frame, reference)) {
            Ok(text) => out.state.log_with_meta_to_sink(&text, meta, sink),
            Err(e) => tracing::warn!("view: encoding {STATE_TOPIC}: {e}"),
        }
        sent = true;
    }
    if let Some((channel, _)) = &out.reference
        && wanted(channel.id())
        && channel.has_sinks()
    {
        channel.log_with_meta_to_sink(&reference_scene(stamp, reference, cv), meta, sink);
        sent = true;
    }
    if let Some(cv) = cv
        && target.is_none()
        && !out.cv_sensors.is_empty()
        && out.tf.has_sinks()
    {
        out.tf
            .log_with_meta(&cv_transforms(&out.cv_sensors, stamp, cv), meta);
    }
    sent
}

/// Sends the latest state of `channel` to the client `sink` that has just subscribed to it;
/// returns whether there was something to send.
fn replay(
    channel: ChannelId,
    sink: SinkId,
    inputs: &[SensorInput],
    tracks: &TrackOutputs,
    last_tracks: Option<&TrackFrame>,
    tf: &Channel<FrameTransforms>,
    poses: &FrameTransforms,
) -> bool {
    if channel == tf.id() {
        tf.log_with_meta_to_sink(poses, PartialMetadata::with_log_time(0u64), Some(sink));
        return true;
    }
    if let Some(input) = inputs.iter().find(|i| i.channel.id() == channel) {
        let Some(last) = &input.last else {
            return false;
        };
        let scene = detection_scene(&input.spec.name, last, input.color);
        input.channel.log_with_meta_to_sink(
            &scene,
            PartialMetadata::with_log_time(log_time_ns(last.header.stamp_ns)),
            Some(sink),
        );
        return true;
    }
    match last_tracks {
        Some(frame) => send_tracks(tracks, frame, Some((channel, sink))),
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_in_the_numbering_are_counted_as_missed_frames() {
        let mut c = InputCounters::default();
        let mut last = None;
        for n in [4, 5, 9, 9, 2, 3] {
            c.note_number(&mut last, n);
        }
        // 6, 7, 8 were never seen; a repeat (a revision) and a restart (2) miss nothing.
        assert_eq!(c.missed, 3);
        assert_eq!(last, Some(3));
    }

    #[test]
    fn the_listening_address_resolves_names_and_keeps_addresses() {
        assert_eq!(
            listening_addr("127.0.0.1", 9),
            SocketAddr::from(([127, 0, 0, 1], 9))
        );
        assert_eq!(listening_addr("::1", 9).port(), 9);
        assert!(listening_addr("::1", 9).is_ipv6());
        assert!(listening_addr("localhost", 10).ip().is_loopback());
    }
}
