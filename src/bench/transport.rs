//! `roadfuse bench transport`: one-way latency and round trip of a [`DetectionFrame`] between two
//! processes over every transport a roadfuse user could pick, in one run of one harness.
//!
//! This module owns the benchmark's options, its measuring side ([`run`]), its far side (the
//! hidden `roadfuse bench-peer` subcommand, [`peer`]), the compact UDP frame layout ([`encode`],
//! [`decode`]) and the report (`transport.json`, `.hgrm` files, the table).
//!
//! Transports:
//! - `raw`: iceoryx2 used directly. The services are opened through
//!   [`roadfuse_wire::services::open_detections`], so their settings are roadfuse's; a frame is
//!   `loan_uninit` + [`DetectionFrame::init_in_place`] + fill + `send`. In event mode each
//!   direction also has a raw iceoryx2 event service, notified after every send.
//! - `roadfuse`: roadfuse's own layer ([`Ipc`], its detection publisher and subscriber, and in
//!   event mode the site's [`IpcWake`]). There is one wake service per site, so the ping direction
//!   uses the site `bench-ping` and the echo direction `bench-echo`: no process wakes on its own
//!   notifications.
//! - `crossbeam`: two threads of this process. Busy-poll runs over [`channel_pair`], roadfuse's
//!   in-process path; its receiver can only `try_recv`, so event mode runs over bounded crossbeam
//!   channels of recycled boxed frames (the same scheme) with a blocking `recv_timeout`.
//! - `udp`: loopback between two processes, each frame serialised into a compact little-endian
//!   layout (the header and the `count` used detections, see [`encode`]).
//!
//! Harness: this process sends a ping with `--detections` detections; the peer receives it and at
//! once sends an echo back with the same sequence and detections, and its receive time in the
//! echo's `header.stamp_ns` (both processes read the same CLOCK_MONOTONIC). With `t0` taken just
//! before the ping's send call, so that whatever a transport does to send a frame (loan, in-place
//! zeroing, fill, notification, serialisation) is inside the figures:
//! one-way = peer's receive time − `t0`, round trip = echo received − `t0`. "Received" means the
//! frame is in the reader's hands: a sample returned by iceoryx2 or a channel, a datagram decoded.
//! Busy-poll spins on the non-blocking receive (`std::hint::spin_loop`); event mode blocks (an
//! iceoryx2 listener, a blocking channel receive, a blocking socket receive) and then drains.
//! The sender sleeps `--gap-us` between pings, so that a busy-polling peer does not compete with a
//! spinning sender for a core. The first `--warmup` frames of every measurement are discarded.
//!
//! Every iceoryx2 measurement runs under a prefix (`rfbt<pid>_<n>_`) and root folder of its own,
//! both removed afterwards together with any dead-node resources; the peer process is always
//! killed and reaped, also on error paths (a guard kills it on drop). Measurements of the same
//! wait mode run back to back, `--rounds` times with the transport order rotated every two rounds
//! and reversed every other round (each transport takes every position), and each row merges its
//! rounds (`--frames` is split evenly over them).

use std::cell::{Cell, RefCell};
use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail, ensure};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, bounded};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::latency::{LatencySet, Summary};
use roadfuse_runtime::transport::{
    DetectionSink, DetectionSource, Ipc, IpcWake, WaitMode, Wake, channel_pair, cleanup_dead_nodes,
    ipc_config, remove_prefix_files,
};
use roadfuse_wire::{
    Detection, DetectionFrame, FrameHeader, MAX_DETECTIONS, SCHEMA_VERSION, services,
};
use serde::Serialize;

/// Sensor id of the ping frames.
const PING_SENSOR_ID: u16 = 1;
/// Sensor id of the echo frames.
const ECHO_SENSOR_ID: u16 = 2;
/// Sensor (service) name of the ping direction.
const PING_SENSOR: &str = "ping";
/// Sensor (service) name of the echo direction.
const ECHO_SENSOR: &str = "echo";
/// Site of the raw iceoryx2 services.
const RAW_SITE: &str = "bench-raw";
/// Site of the roadfuse-layer ping direction (its own wake service).
const PING_SITE: &str = "bench-ping";
/// Site of the roadfuse-layer echo direction (its own wake service).
const ECHO_SITE: &str = "bench-echo";
/// How long a new raw subscriber is given to connect after it shows up (as the layer's
/// `connection_settle`; iceoryx2 0.10 connects lazily).
const RAW_SETTLE: Duration = Duration::from_millis(100);
/// Capacity of the in-process channels (one frame is in flight at a time).
const CHANNEL_CAPACITY: usize = 4;
/// The project's bound on the roadfuse layer's one-way p99 over raw iceoryx2's.
const RATIO_LIMIT: f64 = 1.25;
/// Spins between two looks at the clock while busy-polling.
const SPINS_PER_CLOCK_CHECK: u32 = 256;
/// How often a long loop looks for Ctrl-C / SIGTERM.
const INTERRUPT_CHECK_NS: i64 = 20_000_000;

/// UDP layout: header bytes (schema_version u32, sensor_id u16, flags u16, sequence u64,
/// stamp_ns i64, publish_mono_ns i64, count u32; little-endian, no padding).
pub const UDP_HEADER_BYTES: usize = 36;
/// UDP layout: bytes per detection (7 × f64, confidence f32, object_id u32; little-endian).
pub const UDP_DETECTION_BYTES: usize = 64;
/// UDP layout: the largest datagram (a full frame).
pub const UDP_MAX_BYTES: usize = UDP_HEADER_BYTES + UDP_DETECTION_BYTES * MAX_DETECTIONS;
/// The first datagram of a UDP peer, telling the measuring side its address.
const UDP_HELLO: &[u8] = b"roadfuse bench-peer hello";

/// A transport under test.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// iceoryx2 used directly.
    Raw,
    /// roadfuse's publisher/subscriber layer over iceoryx2.
    Roadfuse,
    /// A channel between two threads of one process.
    Crossbeam,
    /// UDP loopback between two processes, frames serialised.
    Udp,
}

impl Transport {
    /// The option value.
    fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Roadfuse => "roadfuse",
            Self::Crossbeam => "crossbeam",
            Self::Udp => "udp",
        }
    }

    /// The table label.
    fn label(self) -> &'static str {
        match self {
            Self::Raw => "raw iceoryx2",
            Self::Roadfuse => "roadfuse layer",
            Self::Crossbeam => "crossbeam (threads)",
            Self::Udp => "UDP loopback",
        }
    }
}

fn parse_wait(s: &str) -> Result<WaitMode, String> {
    WaitMode::parse(s).ok_or_else(|| format!("expected one of: {}", WaitMode::NAMES))
}

/// Options of `roadfuse bench transport`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Transports, comma-separated: raw (iceoryx2 used directly), roadfuse (roadfuse's layer over
    /// iceoryx2), crossbeam (two threads), udp (loopback, frames serialised).
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "raw,roadfuse,crossbeam,udp"
    )]
    pub transports: Vec<Transport>,
    /// Wait modes, comma-separated: poll (busy-poll), event (block until woken).
    #[arg(long, value_delimiter = ',', default_value = "poll,event", value_parser = parse_wait)]
    pub wait: Vec<WaitMode>,
    /// Measured frames per row, all rounds together (split evenly over the rounds).
    #[arg(long, default_value_t = 60_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub frames: u64,
    /// Frames discarded at the start of every measurement (each round of each row).
    #[arg(long, default_value_t = 1000)]
    pub warmup: u64,
    /// Detections filled in each ping (0 to 128); the echo carries the same ones back.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(0..=MAX_DETECTIONS as i64))]
    pub detections: u32,
    /// Pause between an echo and the next ping, µs (slept, not spun).
    #[arg(long, default_value_t = 100)]
    pub gap_us: u64,
    /// Measurements per row; the rows' histograms merge their rounds. The transport order is
    /// rotated every two rounds and reversed every other round.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..))]
    pub rounds: u32,
    /// Longest wait for one echo (and for a peer to start or to exit), ms.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub timeout_ms: u64,
    /// A measurement that fails (an echo lost or not back within --timeout-ms, a peer that
    /// died) is run again with a fresh peer up to this many times, each retry reported; the
    /// bench stops only when a measurement fails every time (or on Ctrl-C).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(0..=10))]
    pub retries: u32,
    /// Fault injection for tests: the first raw-iceoryx2 peer does not answer its ping number N
    /// (0-based, warm-up included).
    #[arg(long, hide = true)]
    pub fault_drop_ping: Option<u64>,
    /// The iceoryx2 configuration (the prefix and root folder are overridden per measurement).
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
    /// Output folder for transport.json and one .hgrm file per row and figure (created).
    #[arg(long, default_value = "out/bench-transport")]
    pub out: PathBuf,
    /// Print the JSON document (transport.json) instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Options of the hidden peer process (`roadfuse bench-peer`), started by `roadfuse bench
/// transport`: it answers every ping with an echo.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    /// raw, roadfuse or udp (crossbeam runs in-process).
    #[arg(long, value_enum)]
    pub transport: Transport,
    /// poll or event.
    #[arg(long, value_parser = parse_wait)]
    pub wait: WaitMode,
    /// Pings to answer (warm-up included).
    #[arg(long)]
    pub frames: u64,
    /// Longest wait for one ping, ms.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub timeout_ms: u64,
    /// The iceoryx2 configuration (raw, roadfuse).
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
    /// The measurement's iceoryx2 prefix (raw, roadfuse).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
    /// The measurement's iceoryx2 root folder (raw, roadfuse).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// The measuring side's UDP port on 127.0.0.1 (udp).
    #[arg(long)]
    pub udp_port: Option<u16>,
    /// Fault injection for tests (raw): do not answer ping number N (0-based).
    #[arg(long, hide = true)]
    pub drop_ping: Option<u64>,
}

// ---------------------------------------------------------------- frames

/// The `i`-th detection of ping `seq`: every field set, so that a lost or stale byte shows.
fn ping_detection(seq: u64, i: usize) -> Detection {
    Detection::at((seq % 1024) as f64 + i as f64 * 0.5, -(i as f64))
        .with_motion(12.5, 0.25)
        .with_covariance(0.09, 0.01, 0.09)
        .with_confidence(0.875)
        .with_object_id(i as u32 + 1)
}

/// Fills a zeroed frame as ping `seq` with `n` detections.
fn fill_ping(f: &mut DetectionFrame, seq: u64, n: usize) {
    f.header.sensor_id = PING_SENSOR_ID;
    f.header.sequence = seq;
    let n = n.min(MAX_DETECTIONS);
    for (i, d) in f.detections.iter_mut().take(n).enumerate() {
        *d = ping_detection(seq, i);
    }
    f.header.count = n as u32;
}

/// Fills a zeroed frame as the echo of `ping`, received at `recv_ns`.
fn fill_echo(ping: &DetectionFrame, echo: &mut DetectionFrame, recv_ns: i64) {
    let dets = ping.detections();
    echo.header.sensor_id = ECHO_SENSOR_ID;
    echo.header.sequence = ping.header.sequence;
    echo.header.stamp_ns = recv_ns;
    echo.detections[..dets.len()].copy_from_slice(dets);
    echo.header.count = dets.len() as u32;
}

/// Checks that `echo` answers ping `seq` of `n` detections, byte for byte.
fn check_echo(echo: &DetectionFrame, seq: u64, n: usize) -> Result<()> {
    let h = &echo.header;
    ensure!(
        h.sensor_id == ECHO_SENSOR_ID && h.sequence == seq && h.count as usize == n,
        "unexpected echo: sensor {} sequence {} with {} detections, expected sensor {ECHO_SENSOR_ID} \
         sequence {seq} with {n}",
        h.sensor_id,
        h.sequence,
        h.count
    );
    for (i, d) in echo.detections().iter().enumerate() {
        ensure!(
            *d == ping_detection(seq, i),
            "echo {seq}: detection {i} differs from the ping's"
        );
    }
    Ok(())
}

/// The all-zero detection (the state of a freshly loaned, zeroed slot).
const ZERO_DETECTION: Detection = Detection {
    x_m: 0.0,
    y_m: 0.0,
    speed_mps: 0.0,
    heading_rad: 0.0,
    cov_xx_m2: 0.0,
    cov_xy_m2: 0.0,
    cov_yy_m2: 0.0,
    confidence: 0.0,
    object_id: 0,
};

/// Zeroes a recycled frame (as `init_in_place` does a loaned slot).
fn zero_frame(f: &mut DetectionFrame) {
    f.reset(0, 0, 0);
    f.detections.fill(ZERO_DETECTION);
}

// ---------------------------------------------------------------- UDP layout

/// Serialises the header and the `count` used detections of `f` into `buf` (the layout of
/// [`UDP_HEADER_BYTES`] and [`UDP_DETECTION_BYTES`]); returns the datagram length.
pub fn encode(f: &DetectionFrame, buf: &mut [u8; UDP_MAX_BYTES]) -> usize {
    let mut pos = 0;
    let mut put = |bytes: &[u8]| {
        buf[pos..pos + bytes.len()].copy_from_slice(bytes);
        pos += bytes.len();
    };
    let h = &f.header;
    put(&h.schema_version.to_le_bytes());
    put(&h.sensor_id.to_le_bytes());
    put(&h.flags.to_le_bytes());
    put(&h.sequence.to_le_bytes());
    put(&h.stamp_ns.to_le_bytes());
    put(&h.publish_mono_ns.to_le_bytes());
    let dets = f.detections();
    put(&(dets.len() as u32).to_le_bytes());
    for d in dets {
        for v in [
            d.x_m,
            d.y_m,
            d.speed_mps,
            d.heading_rad,
            d.cov_xx_m2,
            d.cov_xy_m2,
            d.cov_yy_m2,
        ] {
            put(&v.to_le_bytes());
        }
        put(&d.confidence.to_le_bytes());
        put(&d.object_id.to_le_bytes());
    }
    pos
}

/// Reads fixed-size little-endian fields from a datagram.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N]> {
        let s = self
            .bytes
            .get(self.pos..self.pos + N)
            .ok_or_else(|| anyhow!("datagram of {} bytes is truncated", self.bytes.len()))?;
        self.pos += N;
        let mut a = [0; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn i64(&mut self) -> Result<i64> {
        Ok(i64::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_le_bytes(self.take()?))
    }
}

/// Decodes a datagram of [`encode`]'s layout into `f` (header and the first `count`
/// detections; the rest of `f` is left as it was). Refuses a wrong schema version, a count over
/// [`MAX_DETECTIONS`] and a length that does not match the count.
pub fn decode(bytes: &[u8], f: &mut DetectionFrame) -> Result<()> {
    let mut r = Reader { bytes, pos: 0 };
    let schema_version = r.u32()?;
    ensure!(
        schema_version == SCHEMA_VERSION,
        "datagram schema version {schema_version}, expected {SCHEMA_VERSION}"
    );
    let sensor_id = r.u16()?;
    let flags = r.u16()?;
    let sequence = r.u64()?;
    let stamp_ns = r.i64()?;
    let publish_mono_ns = r.i64()?;
    let count = r.u32()?;
    ensure!(
        count as usize <= MAX_DETECTIONS,
        "datagram count {count} over the capacity {MAX_DETECTIONS}"
    );
    let expected = UDP_HEADER_BYTES + count as usize * UDP_DETECTION_BYTES;
    ensure!(
        bytes.len() == expected,
        "datagram of {} bytes, expected {expected} for {count} detections",
        bytes.len()
    );
    for d in f.detections.iter_mut().take(count as usize) {
        *d = Detection {
            x_m: r.f64()?,
            y_m: r.f64()?,
            speed_mps: r.f64()?,
            heading_rad: r.f64()?,
            cov_xx_m2: r.f64()?,
            cov_xy_m2: r.f64()?,
            cov_yy_m2: r.f64()?,
            confidence: r.f32()?,
            object_id: r.u32()?,
        };
    }
    f.header = FrameHeader {
        schema_version,
        sensor_id,
        flags,
        sequence,
        stamp_ns,
        publish_mono_ns,
        count,
        reserved: 0,
    };
    Ok(())
}

// ---------------------------------------------------------------- waiting

fn timed_out(what: &str, timeout_ms: u64) -> anyhow::Error {
    anyhow!("nothing arrived on {what} within {timeout_ms} ms (--timeout-ms)")
}

fn left(deadline_ns: i64) -> Option<Duration> {
    let left = deadline_ns - monotonic_ns();
    (left > 0).then(|| Duration::from_nanos(left as u64))
}

/// Busy-poll bookkeeping: spin, and look at the clock every [`SPINS_PER_CLOCK_CHECK`] spins.
struct Spin {
    n: u32,
}

impl Spin {
    /// Spins once; `true` every [`SPINS_PER_CLOCK_CHECK`] spins (time for the slower checks).
    #[inline]
    fn tick(&mut self) -> bool {
        std::hint::spin_loop();
        self.n = self.n.wrapping_add(1);
        self.n.is_multiple_of(SPINS_PER_CLOCK_CHECK)
    }

    /// Spins once; `true` when the deadline passed.
    #[inline]
    fn expired(&mut self, deadline_ns: i64) -> bool {
        self.tick() && monotonic_ns() > deadline_ns
    }
}

/// Looks for SIGINT/SIGTERM. iceoryx2 catches both once any of its nodes or services exists, so a
/// process-local iceoryx2 node (no shared memory) asks it; at most every 20 ms.
struct Interrupt {
    node: Node<local::Service>,
    next_check_ns: Cell<i64>,
    raised: Cell<bool>,
}

impl Interrupt {
    fn new(cfg: &Config) -> Result<Self> {
        let node = NodeBuilder::new()
            .config(cfg)
            .create::<local::Service>()
            .map_err(|e| anyhow!("creating the process-local iceoryx2 node: {e:?}"))?;
        let me = Self {
            node,
            next_check_ns: Cell::new(i64::MIN),
            raised: Cell::new(false),
        };
        me.check()?; // installs iceoryx2's signal capture now, before any measurement
        Ok(me)
    }

    fn check(&self) -> Result<()> {
        let now = monotonic_ns();
        if now >= self.next_check_ns.get() {
            self.next_check_ns.set(now + INTERRUPT_CHECK_NS);
            if self.node.wait(Duration::ZERO).is_err() {
                self.raised.set(true);
            }
        }
        ensure!(!self.raised.get(), "interrupted (SIGINT or SIGTERM)");
        Ok(())
    }
}

// ---------------------------------------------------------------- raw iceoryx2

type PubSubFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    DetectionFrame,
    (),
>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

fn raw_node(cfg: &Config, name: &str) -> Result<Node<ipc::Service>> {
    let node_name = NodeName::new(name).map_err(|e| anyhow!("node name {name:?}: {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(cfg)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("creating iceoryx2 node {name}: {e:?}"))
}

fn raw_event(node: &Node<ipc::Service>, sensor: &str) -> Result<EventFactory> {
    let name = format!("roadfuse/{RAW_SITE}/{sensor}/ready");
    let service_name = ServiceName::new(&name).map_err(|e| anyhow!("service {name}: {e:?}"))?;
    node.service_builder(&service_name)
        .event()
        .open_or_create()
        .map_err(|e| anyhow!("event service {name}: {e:?}"))
}

/// The sending half of a raw iceoryx2 direction.
struct RawOut {
    publisher: Publisher<ipc::Service, DetectionFrame, ()>,
    notifier: Option<Notifier<ipc::Service>>,
    _event: Option<EventFactory>,
    service: PubSubFactory,
    name: String,
}

impl RawOut {
    fn open(node: &Node<ipc::Service>, sensor: &str, wait: WaitMode) -> Result<Self> {
        let name = services::detections_name(RAW_SITE, sensor)?;
        let service = services::open_detections(node, RAW_SITE, sensor)
            .with_context(|| format!("opening {name}"))?;
        let publisher = service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .create()
            .map_err(|e| anyhow!("publisher on {name}: {e:?}"))?;
        let (event, notifier) = match wait {
            WaitMode::Poll => (None, None),
            WaitMode::Event => {
                let event = raw_event(node, sensor)?;
                let notifier = event
                    .notifier_builder()
                    .create()
                    .map_err(|e| anyhow!("notifier for {name}: {e:?}"))?;
                (Some(event), Some(notifier))
            }
        };
        Ok(Self {
            publisher,
            notifier,
            _event: event,
            service,
            name,
        })
    }

    /// Loans a slot, zeroes it in place, fills it with `build`, stamps it, sends it and (event
    /// mode) notifies.
    fn send(&self, build: impl FnOnce(&mut DetectionFrame)) -> Result<()> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loaning a sample on {}: {e:?}", self.name))?;
        let f = DetectionFrame::init_in_place(sample.payload_mut(), 0, 0, 0);
        build(f);
        f.header.publish_mono_ns = monotonic_ns();
        // SAFETY: `init_in_place` initialised every byte of the payload.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| anyhow!("sending on {}: {e:?}", self.name))?;
        if let Some(n) = &self.notifier {
            n.notify()
                .map_err(|e| anyhow!("notifying for {}: {e:?}", self.name))?;
        }
        Ok(())
    }

    fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// The receiving half of a raw iceoryx2 direction.
struct RawIn {
    subscriber: Subscriber<ipc::Service, DetectionFrame, ()>,
    listener: Option<Listener<ipc::Service>>,
    _event: Option<EventFactory>,
    service: PubSubFactory,
    name: String,
}

impl RawIn {
    /// Opens the listener (event mode) before the subscriber, so that no notification is missed.
    fn open(node: &Node<ipc::Service>, sensor: &str, wait: WaitMode) -> Result<Self> {
        let name = services::detections_name(RAW_SITE, sensor)?;
        let service = services::open_detections(node, RAW_SITE, sensor)
            .with_context(|| format!("opening {name}"))?;
        let (event, listener) = match wait {
            WaitMode::Poll => (None, None),
            WaitMode::Event => {
                let event = raw_event(node, sensor)?;
                let listener = event
                    .listener_builder()
                    .create()
                    .map_err(|e| anyhow!("listener for {name}: {e:?}"))?;
                (Some(event), Some(listener))
            }
        };
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("subscriber on {name}: {e:?}"))?;
        Ok(Self {
            subscriber,
            listener,
            _event: event,
            service,
            name,
        })
    }

    /// Waits until a frame arrives (busy-poll or listener) and calls `on` with it and the
    /// receive time.
    fn recv<R>(
        &self,
        deadline_ns: i64,
        timeout_ms: u64,
        on: impl FnOnce(&DetectionFrame, i64) -> Result<R>,
    ) -> Result<R> {
        let mut spin = Spin { n: 0 };
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| anyhow!("receiving on {}: {e:?}", self.name))?;
            if let Some(sample) = sample {
                let t = monotonic_ns();
                return on(sample.payload(), t);
            }
            match &self.listener {
                None => {
                    if spin.expired(deadline_ns) {
                        return Err(timed_out(&self.name, timeout_ms));
                    }
                }
                Some(l) => {
                    let Some(left) = left(deadline_ns) else {
                        return Err(timed_out(&self.name, timeout_ms));
                    };
                    l.timed_wait(|_| {}, left)
                        .map_err(|e| anyhow!("waiting for {}: {e:?}", self.name))?;
                }
            }
        }
    }

    /// Fails if a frame is there (nothing may arrive before the first ping).
    fn expect_nothing(&self) -> Result<()> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("receiving on {}: {e:?}", self.name))?;
        ensure!(
            sample.is_none(),
            "a frame arrived on {} before the first ping",
            self.name
        );
        Ok(())
    }

    fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

// ---------------------------------------------------------------- harness

/// The measuring side of one transport.
trait Pinger {
    /// Sends ping `seq`.
    fn ping(&mut self, seq: u64) -> Result<()>;
    /// Waits for the echo of ping `seq`, checks it, and returns when it was received.
    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes>;
}

/// The two times an echo gives.
struct EchoTimes {
    /// When the peer had the ping (the echo's `stamp_ns`).
    peer_recv_ns: i64,
    /// When this side had the echo.
    recv_ns: i64,
}

/// One measured frame.
#[derive(Debug, Clone, Copy)]
struct Sample {
    one_way_ns: i64,
    round_trip_ns: i64,
}

/// What every measurement shares.
struct Ctx {
    exe: PathBuf,
    cfg_path: PathBuf,
    detections: usize,
    warmup: u64,
    gap: Duration,
    timeout_ms: u64,
    interrupt: Interrupt,
    pid: u32,
    counter: Cell<u32>,
    prefixes: RefCell<Vec<String>>,
    roots: RefCell<Vec<PathBuf>>,
    /// `--fault-drop-ping`, handed to the first raw peer only.
    drop_ping: Cell<Option<u64>>,
}

impl Ctx {
    fn timeout_ns(&self) -> i64 {
        self.timeout_ms as i64 * 1_000_000
    }

    fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// A fresh iceoryx2 prefix and root folder, removed when the scope drops.
    fn ipc_scope(&self) -> Result<IpcScope> {
        let n = self.counter.get();
        self.counter.set(n + 1);
        let prefix = format!("rfbt{}_{n}_", self.pid);
        let root = std::env::temp_dir().join(format!("rfbt-{}-{n}", self.pid));
        self.prefixes.borrow_mut().push(prefix.clone());
        self.roots.borrow_mut().push(root.clone());
        let cfg = ipc_config(&self.cfg_path, Some(&prefix), Some(&root))
            .with_context(|| format!("--iceoryx2-config {}", self.cfg_path.display()))?;
        Ok(IpcScope {
            prefix,
            root,
            cfg,
            done: false,
        })
    }

    /// Starts the peer process.
    fn spawn_peer(
        &self,
        transport: Transport,
        wait: WaitMode,
        frames: u64,
        ipc: Option<&IpcScope>,
        udp_port: Option<u16>,
    ) -> Result<PeerGuard> {
        let mut cmd = Command::new(&self.exe);
        cmd.arg("bench-peer")
            .args(["--transport", transport.name(), "--wait", wait.name()])
            .args(["--frames", &frames.to_string()])
            .args(["--timeout-ms", &self.timeout_ms.to_string()])
            .arg("--iceoryx2-config")
            .arg(&self.cfg_path);
        if let Some(s) = ipc {
            cmd.args(["--iceoryx2-prefix", &s.prefix])
                .arg("--iceoryx2-root")
                .arg(&s.root);
        }
        if let Some(p) = udp_port {
            cmd.args(["--udp-port", &p.to_string()]);
        }
        if transport == Transport::Raw
            && let Some(k) = self.drop_ping.take()
        {
            cmd.args(["--drop-ping", &k.to_string()]);
        }
        let what = format!("bench-peer --transport {} --wait {wait}", transport.name());
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting {what} ({})", self.exe.display()))?;
        Ok(PeerGuard {
            child: Some(child),
            what,
        })
    }

    /// Polls `ready` every millisecond until it holds; fails on timeout, interrupt or a peer that
    /// exited.
    fn await_peer(
        &self,
        peer: &mut PeerGuard,
        what: &str,
        ready: &mut dyn FnMut() -> Result<bool>,
    ) -> Result<()> {
        let deadline = monotonic_ns() + self.timeout_ns();
        while !ready()? {
            self.interrupt.check()?;
            peer.ensure_running()?;
            ensure!(
                monotonic_ns() < deadline,
                "{} did not {what} within {} ms (--timeout-ms)",
                peer.what,
                self.timeout_ms
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    /// Runs `warmup + frames` pings and keeps the last `frames`.
    fn harness(&self, p: &mut dyn Pinger, frames: u64) -> Result<Vec<Sample>> {
        let mut samples = Vec::with_capacity(usize::try_from(frames).unwrap_or(0));
        for seq in 0..self.warmup + frames {
            self.interrupt.check()?;
            let t0 = monotonic_ns();
            p.ping(seq).with_context(|| format!("sending ping {seq}"))?;
            let t = p
                .echo(seq, t0 + self.timeout_ns())
                .with_context(|| format!("waiting for the echo of ping {seq}"))?;
            if seq >= self.warmup {
                samples.push(Sample {
                    one_way_ns: t.peer_recv_ns - t0,
                    round_trip_ns: t.recv_ns - t0,
                });
            }
            if !self.gap.is_zero() {
                std::thread::sleep(self.gap);
            }
        }
        Ok(samples)
    }
}

/// A measurement's iceoryx2 prefix and root folder; cleaned up on drop.
struct IpcScope {
    prefix: String,
    root: PathBuf,
    cfg: Config,
    done: bool,
}

impl IpcScope {
    /// Removes dead-node resources, every `/dev/shm` file of the prefix and the root folder.
    /// Returns the files that were left besides iceoryx2's per-prefix management segment.
    fn cleanup(&mut self) -> Vec<String> {
        self.done = true;
        cleanup_dead_nodes(&self.cfg);
        let left = remove_prefix_files(&self.prefix)
            .into_iter()
            .filter(|n| !n.ends_with(".global_mgmt"))
            .collect();
        let _ = std::fs::remove_dir_all(&self.root);
        left
    }
}

impl Drop for IpcScope {
    fn drop(&mut self) {
        if !self.done {
            self.cleanup();
        }
    }
}

/// The peer process; killed and reaped on drop unless it was waited for.
struct PeerGuard {
    child: Option<Child>,
    what: String,
}

impl PeerGuard {
    /// Fails if the peer has exited.
    fn ensure_running(&mut self) -> Result<()> {
        if let Some(c) = self.child.as_mut()
            && let Some(status) = c.try_wait().context("polling the peer process")?
        {
            self.child = None;
            bail!("{} exited early with {status}", self.what);
        }
        Ok(())
    }

    /// Waits up to `timeout` for a clean exit.
    fn finish(&mut self, timeout: Duration) -> Result<()> {
        let Some(child) = self.child.as_mut() else {
            return Ok(());
        };
        let deadline = monotonic_ns() + timeout.as_nanos() as i64;
        loop {
            if let Some(status) = child.try_wait().context("waiting for the peer process")? {
                self.child = None;
                ensure!(status.success(), "{} failed with {status}", self.what);
                return Ok(());
            }
            ensure!(
                monotonic_ns() < deadline,
                "{} did not exit within {} ms (--timeout-ms)",
                self.what,
                timeout.as_millis()
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Kills the peer (if still running) and returns its exit status.
    fn kill(&mut self) -> Option<ExitStatus> {
        let mut child = self.child.take()?;
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        let _ = child.kill();
        let _ = child.wait();
        None
    }

    /// After the measurement: on success the peer must exit cleanly; on failure it is killed and
    /// its exit status (if it had already exited) is added to the error.
    fn conclude<T>(&mut self, result: Result<T>, timeout: Duration) -> Result<T> {
        match result {
            Ok(v) => {
                self.finish(timeout)?;
                Ok(v)
            }
            Err(e) => Err(match self.kill() {
                Some(status) => e.context(format!("{} had exited with {status}", self.what)),
                None => e,
            }),
        }
    }
}

impl Drop for PeerGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

// ---------------------------------------------------------------- raw: both sides

struct RawPinger {
    out: RawOut,
    inp: RawIn,
    n: usize,
    timeout_ms: u64,
}

impl Pinger for RawPinger {
    fn ping(&mut self, seq: u64) -> Result<()> {
        let n = self.n;
        self.out.send(|f| fill_ping(f, seq, n))
    }

    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes> {
        let n = self.n;
        self.inp.recv(deadline_ns, self.timeout_ms, |f, t| {
            check_echo(f, seq, n)?;
            Ok(EchoTimes {
                peer_recv_ns: f.header.stamp_ns,
                recv_ns: t,
            })
        })
    }
}

fn measure_raw(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let mut scope = ctx.ipc_scope()?;
    let node = raw_node(&scope.cfg, "bt-raw-measure")?;
    let out = RawOut::open(&node, PING_SENSOR, wait)?;
    let inp = RawIn::open(&node, ECHO_SENSOR, wait)?;
    let mut peer = ctx.spawn_peer(
        Transport::Raw,
        wait,
        ctx.warmup + frames,
        Some(&scope),
        None,
    )?;
    let result = (|| {
        // The peer's echo publisher connects to `inp` on its receives; the peer's subscriber shows
        // up once it is ready for pings, and then gets the settle time to connect.
        ctx.await_peer(&mut peer, "subscribe to the pings", &mut || {
            inp.expect_nothing()?;
            Ok(out.subscribers() > 0)
        })?;
        let settle_end = monotonic_ns() + RAW_SETTLE.as_nanos() as i64;
        ctx.await_peer(&mut peer, "settle", &mut || {
            inp.expect_nothing()?;
            Ok(monotonic_ns() >= settle_end)
        })?;
        let mut p = RawPinger {
            out,
            inp,
            n: ctx.detections,
            timeout_ms: ctx.timeout_ms,
        };
        ctx.harness(&mut p, frames)
    })();
    drop(node);
    let samples = peer.conclude(result, ctx.timeout())?;
    warn_left(&mut scope);
    Ok(samples)
}

fn warn_left(scope: &mut IpcScope) {
    let left = scope.cleanup();
    if !left.is_empty() {
        eprintln!(
            "bench transport: warning: {} iceoryx2 file(s) of prefix {} were left and removed",
            left.len(),
            scope.prefix
        );
    }
}

/// The peer's iceoryx2 configuration (a prefix is required: never a live deployment's).
fn peer_config(args: &PeerArgs) -> Result<Config> {
    let prefix = args.iceoryx2_prefix.as_deref().ok_or_else(|| {
        anyhow!(
            "--iceoryx2-prefix is required for --transport {}",
            args.transport.name()
        )
    })?;
    ipc_config(
        &args.iceoryx2_config,
        Some(prefix),
        args.iceoryx2_root.as_deref(),
    )
    .with_context(|| format!("--iceoryx2-config {}", args.iceoryx2_config.display()))
}

/// Waits until `done` holds or `timeout` passed (the measuring side leaving).
fn linger(timeout: Duration, done: &mut dyn FnMut() -> bool) {
    let deadline = monotonic_ns() + timeout.as_nanos() as i64;
    while !done() && monotonic_ns() < deadline {
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn peer_raw(args: &PeerArgs) -> Result<()> {
    let cfg = peer_config(args)?;
    let timeout_ns = args.timeout_ms as i64 * 1_000_000;
    let node = raw_node(&cfg, "bt-raw-peer")?;
    let out = RawOut::open(&node, ECHO_SENSOR, args.wait)?;
    let deadline = monotonic_ns() + timeout_ns;
    while out.subscribers() == 0 {
        ensure!(
            monotonic_ns() < deadline,
            "no subscriber on {} within --timeout-ms",
            out.name
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(RAW_SETTLE);
    let inp = RawIn::open(&node, PING_SENSOR, args.wait)?;
    for k in 0..args.frames {
        inp.recv(monotonic_ns() + timeout_ns, args.timeout_ms, |ping, t| {
            if args.drop_ping == Some(k) {
                return Ok(());
            }
            out.send(|e| fill_echo(ping, e, t))
        })?;
    }
    linger(Duration::from_millis(args.timeout_ms), &mut || {
        inp.publishers() == 0
    });
    Ok(())
}

// ---------------------------------------------------------------- roadfuse layer: both sides

/// Waits for a frame on a roadfuse [`DetectionSource`] (busy-poll without `wake`, else blocking on
/// it and then draining) and calls `on` with it and the receive time.
fn layer_recv<R>(
    source: &mut dyn DetectionSource,
    wake: Option<&dyn Wake>,
    deadline_ns: i64,
    what: &str,
    timeout_ms: u64,
    on: impl FnOnce(&DetectionFrame, i64) -> Result<R>,
) -> Result<R> {
    let mut on = Some(on);
    let mut out: Option<Result<R>> = None;
    let mut spin = Spin { n: 0 };
    loop {
        let got = source
            .try_recv(&mut |f| {
                let t = monotonic_ns();
                if let Some(on) = on.take() {
                    out = Some(on(f, t));
                }
            })
            .with_context(|| format!("receiving on {what}"))?;
        if got {
            return out.unwrap_or_else(|| Err(anyhow!("{what}: the reader was called twice")));
        }
        match wake {
            None => {
                if spin.tick() {
                    ensure!(
                        !source.is_disconnected(),
                        "{what}: the other side disconnected"
                    );
                    if monotonic_ns() > deadline_ns {
                        return Err(timed_out(what, timeout_ms));
                    }
                }
            }
            Some(w) => {
                ensure!(
                    !source.is_disconnected(),
                    "{what}: the other side disconnected"
                );
                let Some(left) = left(deadline_ns) else {
                    return Err(timed_out(what, timeout_ms));
                };
                w.wait(left)
                    .with_context(|| format!("waiting for {what}"))?;
            }
        }
    }
}

/// The measuring side over roadfuse's traits (the iceoryx2 layer, or `channel_pair`).
struct LayerPinger<'a> {
    sink: &'a mut dyn DetectionSink,
    source: &'a mut dyn DetectionSource,
    wake: Option<&'a dyn Wake>,
    n: usize,
    timeout_ms: u64,
}

impl Pinger for LayerPinger<'_> {
    fn ping(&mut self, seq: u64) -> Result<()> {
        let n = self.n;
        self.sink
            .send(&mut |f| fill_ping(f, seq, n))
            .context("sending a ping")
    }

    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes> {
        let n = self.n;
        layer_recv(
            self.source,
            self.wake,
            deadline_ns,
            "the echoes",
            self.timeout_ms,
            |f, t| {
                check_echo(f, seq, n)?;
                Ok(EchoTimes {
                    peer_recv_ns: f.header.stamp_ns,
                    recv_ns: t,
                })
            },
        )
    }
}

/// The peer over roadfuse's traits: answers `frames` pings.
fn layer_serve(
    source: &mut dyn DetectionSource,
    sink: &mut dyn DetectionSink,
    wake: Option<&dyn Wake>,
    frames: u64,
    timeout_ms: u64,
) -> Result<()> {
    for _ in 0..frames {
        let deadline = monotonic_ns() + timeout_ms as i64 * 1_000_000;
        layer_recv(
            source,
            wake,
            deadline,
            "the pings",
            timeout_ms,
            |ping, t| {
                sink.send(&mut |e| fill_echo(ping, e, t))
                    .context("sending an echo")
            },
        )?;
    }
    Ok(())
}

fn measure_layer(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let mut scope = ctx.ipc_scope()?;
    let ping_node = Ipc::new(&scope.cfg, "bt-layer-ping", PING_SITE)?;
    let mut publisher = ping_node.detection_publisher(PING_SENSOR)?;
    let echo_node = Ipc::new(&scope.cfg, "bt-layer-echo", ECHO_SITE)?;
    let wake: Option<IpcWake> = match wait {
        WaitMode::Poll => None,
        WaitMode::Event => Some(echo_node.detection_wake()?),
    };
    let mut subscriber = echo_node.detection_subscriber(ECHO_SENSOR)?;
    let mut peer = ctx.spawn_peer(
        Transport::Roadfuse,
        wait,
        ctx.warmup + frames,
        Some(&scope),
        None,
    )?;
    let result = (|| {
        let unexpected = |s: &mut dyn DetectionSource| -> Result<()> {
            ensure!(
                !s.try_recv(&mut |_| {})?,
                "a frame arrived on the echoes before the first ping"
            );
            Ok(())
        };
        ctx.await_peer(&mut peer, "subscribe to the pings", &mut || {
            unexpected(&mut subscriber)?;
            Ok(publisher.subscribers() > 0)
        })?;
        let settle_end = monotonic_ns() + publisher.connection_settle().as_nanos() as i64;
        ctx.await_peer(&mut peer, "settle", &mut || {
            unexpected(&mut subscriber)?;
            Ok(monotonic_ns() >= settle_end)
        })?;
        let mut p = LayerPinger {
            sink: &mut publisher,
            source: &mut subscriber,
            wake: wake.as_ref().map(|w| w as &dyn Wake),
            n: ctx.detections,
            timeout_ms: ctx.timeout_ms,
        };
        ctx.harness(&mut p, frames)
    })();
    drop((publisher, subscriber, wake, ping_node, echo_node));
    let samples = peer.conclude(result, ctx.timeout())?;
    warn_left(&mut scope);
    Ok(samples)
}

fn peer_layer(args: &PeerArgs) -> Result<()> {
    let cfg = peer_config(args)?;
    let echo_node = Ipc::new(&cfg, "bt-layer-peer-echo", ECHO_SITE)?;
    let mut publisher = echo_node.detection_publisher(ECHO_SENSOR)?;
    ensure!(
        publisher.wait_for_subscriber(args.timeout_ms, &|| false),
        "no subscriber on the echoes within --timeout-ms"
    );
    let ping_node = Ipc::new(&cfg, "bt-layer-peer-ping", PING_SITE)?;
    let wake: Option<IpcWake> = match args.wait {
        WaitMode::Poll => None,
        WaitMode::Event => Some(ping_node.detection_wake()?),
    };
    let mut subscriber = ping_node.detection_subscriber(PING_SENSOR)?;
    layer_serve(
        &mut subscriber,
        &mut publisher,
        wake.as_ref().map(|w| w as &dyn Wake),
        args.frames,
        args.timeout_ms,
    )?;
    linger(Duration::from_millis(args.timeout_ms), &mut || {
        subscriber.is_disconnected()
    });
    Ok(())
}

// ---------------------------------------------------------------- crossbeam: two threads

/// Sending half of a blocking in-process channel: boxed frames, recycled through a return
/// channel as in `channel_pair`.
struct BlockingTx {
    tx: Sender<Box<DetectionFrame>>,
    recycle: Receiver<Box<DetectionFrame>>,
}

/// Receiving half of a blocking in-process channel.
struct BlockingRx {
    rx: Receiver<Box<DetectionFrame>>,
    recycle: Sender<Box<DetectionFrame>>,
}

fn blocking_pair(capacity: usize) -> (BlockingTx, BlockingRx) {
    let (tx, rx) = bounded(capacity);
    let (rtx, rrx) = bounded(capacity + 2);
    for _ in 0..capacity + 2 {
        let _ = rtx.try_send(DetectionFrame::boxed(0, 0, 0));
    }
    (
        BlockingTx { tx, recycle: rrx },
        BlockingRx { rx, recycle: rtx },
    )
}

impl BlockingTx {
    fn send(&self, timeout: Duration, build: impl FnOnce(&mut DetectionFrame)) -> Result<()> {
        let mut f = self
            .recycle
            .recv_timeout(timeout)
            .map_err(|e| anyhow!("no free frame to send: {e}"))?;
        zero_frame(&mut f);
        build(&mut f);
        f.header.publish_mono_ns = monotonic_ns();
        self.tx
            .send(f)
            .map_err(|_| anyhow!("the channel's reader is gone"))
    }
}

impl BlockingRx {
    fn recv<R>(
        &self,
        deadline_ns: i64,
        what: &str,
        timeout_ms: u64,
        on: impl FnOnce(&DetectionFrame, i64) -> Result<R>,
    ) -> Result<R> {
        let left = left(deadline_ns).ok_or_else(|| timed_out(what, timeout_ms))?;
        let f = match self.rx.recv_timeout(left) {
            Ok(f) => f,
            Err(RecvTimeoutError::Timeout) => return Err(timed_out(what, timeout_ms)),
            Err(RecvTimeoutError::Disconnected) => bail!("{what}: the other side disconnected"),
        };
        let t = monotonic_ns();
        let r = on(&f, t);
        let _ = self.recycle.try_send(f);
        r
    }
}

struct BlockingPinger {
    tx: BlockingTx,
    rx: BlockingRx,
    n: usize,
    timeout_ms: u64,
}

impl Pinger for BlockingPinger {
    fn ping(&mut self, seq: u64) -> Result<()> {
        let n = self.n;
        self.tx.send(Duration::from_millis(self.timeout_ms), |f| {
            fill_ping(f, seq, n)
        })
    }

    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes> {
        let n = self.n;
        self.rx
            .recv(deadline_ns, "the echoes", self.timeout_ms, |f, t| {
                check_echo(f, seq, n)?;
                Ok(EchoTimes {
                    peer_recv_ns: f.header.stamp_ns,
                    recv_ns: t,
                })
            })
    }
}

fn measure_crossbeam(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let total = ctx.warmup + frames;
    let timeout_ms = ctx.timeout_ms;
    std::thread::scope(|s| {
        let (result, peer) = match wait {
            WaitMode::Poll => {
                let (mut ping_tx, mut ping_rx) = channel_pair("bench/ping", CHANNEL_CAPACITY);
                let (mut echo_tx, mut echo_rx) = channel_pair("bench/echo", CHANNEL_CAPACITY);
                let peer = std::thread::Builder::new()
                    .name("bench-peer".into())
                    .spawn_scoped(s, move || {
                        layer_serve(&mut ping_rx, &mut echo_tx, None, total, timeout_ms)
                    })
                    .context("starting the peer thread")?;
                let mut p = LayerPinger {
                    sink: &mut ping_tx,
                    source: &mut echo_rx,
                    wake: None,
                    n: ctx.detections,
                    timeout_ms,
                };
                (ctx.harness(&mut p, frames), peer)
                // Dropping the channel ends here lets a peer still waiting see the disconnect.
            }
            WaitMode::Event => {
                let (ping_tx, ping_rx) = blocking_pair(CHANNEL_CAPACITY);
                let (echo_tx, echo_rx) = blocking_pair(CHANNEL_CAPACITY);
                let peer = std::thread::Builder::new()
                    .name("bench-peer".into())
                    .spawn_scoped(s, move || -> Result<()> {
                        let timeout = Duration::from_millis(timeout_ms);
                        for _ in 0..total {
                            let deadline = monotonic_ns() + timeout_ms as i64 * 1_000_000;
                            ping_rx.recv(deadline, "the pings", timeout_ms, |ping, t| {
                                echo_tx.send(timeout, |e| fill_echo(ping, e, t))
                            })?;
                        }
                        Ok(())
                    })
                    .context("starting the peer thread")?;
                let mut p = BlockingPinger {
                    tx: ping_tx,
                    rx: echo_rx,
                    n: ctx.detections,
                    timeout_ms,
                };
                (ctx.harness(&mut p, frames), peer)
            }
        };
        let peer_result = peer
            .join()
            .map_err(|_| anyhow!("the crossbeam peer thread panicked"))?;
        let samples = result?;
        peer_result.context("the crossbeam peer thread")?;
        Ok(samples)
    })
}

// ---------------------------------------------------------------- UDP: both sides

/// One side of the UDP path: a connected loopback socket and its buffers.
struct UdpEnd {
    socket: UdpSocket,
    frame: Box<DetectionFrame>,
    buf: Box<[u8; UDP_MAX_BYTES]>,
    /// One byte more than the largest datagram, so that an oversized one shows as such.
    rbuf: Box<[u8; UDP_MAX_BYTES + 1]>,
    wait: WaitMode,
    timeout_ms: u64,
}

impl UdpEnd {
    fn new(socket: UdpSocket, wait: WaitMode, timeout_ms: u64) -> Result<Self> {
        match wait {
            WaitMode::Poll => socket.set_nonblocking(true),
            WaitMode::Event => socket
                .set_nonblocking(false)
                .and_then(|()| socket.set_read_timeout(Some(Duration::from_millis(timeout_ms)))),
        }
        .context("setting up the UDP socket")?;
        Ok(Self {
            socket,
            frame: DetectionFrame::boxed(0, 0, 0),
            buf: Box::new([0; UDP_MAX_BYTES]),
            rbuf: Box::new([0; UDP_MAX_BYTES + 1]),
            wait,
            timeout_ms,
        })
    }

    /// Stamps `self.frame`, encodes it and sends it.
    fn send_frame(&mut self) -> Result<()> {
        self.frame.header.publish_mono_ns = monotonic_ns();
        let len = encode(&self.frame, &mut self.buf);
        let sent = self
            .socket
            .send(&self.buf[..len])
            .context("sending a UDP datagram")?;
        ensure!(sent == len, "sent {sent} of {len} bytes");
        Ok(())
    }

    /// Receives the next datagram into `self.frame`; returns the receive time (after decoding).
    fn recv_frame(&mut self, deadline_ns: i64) -> Result<i64> {
        let mut spin = Spin { n: 0 };
        loop {
            match self.socket.recv(&mut self.rbuf[..]) {
                Ok(len) => {
                    decode(&self.rbuf[..len], &mut self.frame)?;
                    return Ok(monotonic_ns());
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    let expired = match self.wait {
                        WaitMode::Poll => spin.expired(deadline_ns),
                        WaitMode::Event => monotonic_ns() > deadline_ns,
                    };
                    if expired {
                        return Err(timed_out("the UDP socket", self.timeout_ms));
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e).context("receiving a UDP datagram"),
            }
        }
    }
}

struct UdpPinger {
    end: UdpEnd,
    n: usize,
}

impl Pinger for UdpPinger {
    fn ping(&mut self, seq: u64) -> Result<()> {
        let f = &mut self.end.frame;
        f.reset(0, 0, 0);
        fill_ping(f, seq, self.n);
        self.end.send_frame()
    }

    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes> {
        let t = self.end.recv_frame(deadline_ns)?;
        check_echo(&self.end.frame, seq, self.n)?;
        Ok(EchoTimes {
            peer_recv_ns: self.end.frame.header.stamp_ns,
            recv_ns: t,
        })
    }
}

fn loopback() -> SocketAddr {
    SocketAddr::from((Ipv4Addr::LOCALHOST, 0))
}

fn measure_udp(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let socket = UdpSocket::bind(loopback()).context("binding a UDP socket on 127.0.0.1")?;
    let port = socket.local_addr().context("UDP socket address")?.port();
    let mut peer = ctx.spawn_peer(Transport::Udp, wait, ctx.warmup + frames, None, Some(port))?;
    let result =
        (|| {
            // The peer's first datagram tells its address.
            socket
                .set_read_timeout(Some(Duration::from_millis(10)))
                .context("setting up the UDP socket")?;
            let mut hello = [0u8; 64];
            let mut from = None;
            ctx.await_peer(&mut peer, "say hello over UDP", &mut || match socket
                .recv_from(&mut hello)
            {
                Ok((len, addr)) => {
                    ensure!(
                        hello.get(..len) == Some(UDP_HELLO),
                        "unexpected first datagram from {addr}"
                    );
                    from = Some(addr);
                    Ok(true)
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    Ok(false)
                }
                Err(e) => Err(e).context("receiving the peer's hello"),
            })?;
            let from = from.ok_or_else(|| anyhow!("no hello from the UDP peer"))?;
            socket
                .connect(from)
                .with_context(|| format!("connecting the UDP socket to {from}"))?;
            let mut p = UdpPinger {
                end: UdpEnd::new(socket, wait, ctx.timeout_ms)?,
                n: ctx.detections,
            };
            ctx.harness(&mut p, frames)
        })();
    peer.conclude(result, ctx.timeout())
}

fn peer_udp(args: &PeerArgs) -> Result<()> {
    let port = args
        .udp_port
        .ok_or_else(|| anyhow!("--udp-port is required for --transport udp"))?;
    let socket = UdpSocket::bind(loopback()).context("binding a UDP socket on 127.0.0.1")?;
    socket
        .connect((Ipv4Addr::LOCALHOST, port))
        .with_context(|| format!("connecting to 127.0.0.1:{port} (--udp-port)"))?;
    socket.send(UDP_HELLO).context("sending the hello")?;
    let mut end = UdpEnd::new(socket, args.wait, args.timeout_ms)?;
    let timeout_ns = args.timeout_ms as i64 * 1_000_000;
    for _ in 0..args.frames {
        let t = end.recv_frame(monotonic_ns() + timeout_ns)?;
        // The echo is the ping with the peer's sensor id and receive time.
        end.frame.header.sensor_id = ECHO_SENSOR_ID;
        end.frame.header.stamp_ns = t;
        end.send_frame()?;
    }
    Ok(())
}

// ---------------------------------------------------------------- entry points

/// Runs the peer process.
pub fn peer(args: &PeerArgs) -> Result<()> {
    match args.transport {
        Transport::Raw => peer_raw(args),
        Transport::Roadfuse => peer_layer(args),
        Transport::Udp => peer_udp(args),
        Transport::Crossbeam => bail!(
            "--transport crossbeam runs in-process (two threads); bench-peer serves raw, roadfuse \
             and udp"
        ),
    }
    .with_context(|| {
        format!(
            "bench-peer --transport {} --wait {}",
            args.transport.name(),
            args.wait
        )
    })
}

/// Percentiles of one figure, µs.
#[derive(Debug, Clone, Serialize)]
struct Percentiles {
    count: u64,
    p50_us: f64,
    p90_us: f64,
    p99_us: f64,
    p999_us: f64,
    p9999_us: f64,
    max_us: f64,
    mean_us: f64,
}

impl From<Summary> for Percentiles {
    fn from(s: Summary) -> Self {
        let us = |ns: u64| ns as f64 / 1_000.0;
        Self {
            count: s.count,
            p50_us: us(s.p50_ns),
            p90_us: us(s.p90_ns),
            p99_us: us(s.p99_ns),
            p999_us: us(s.p999_ns),
            p9999_us: us(s.p9999_ns),
            max_us: us(s.max_ns),
            mean_us: s.mean_ns / 1_000.0,
        }
    }
}

/// One row of the report: a transport in a wait mode, all rounds merged.
#[derive(Debug, Clone, Serialize)]
struct Row {
    transport: &'static str,
    label: &'static str,
    wait: &'static str,
    /// Measured frames requested (all rounds together).
    frames: u64,
    /// Frames recorded.
    count: u64,
    one_way: Percentiles,
    round_trip: Percentiles,
    /// One-way p99 over raw iceoryx2's one-way p99 in the same wait mode (absent without a raw
    /// row).
    one_way_p99_vs_raw: Option<f64>,
    hgrm_one_way: String,
    hgrm_round_trip: String,
}

/// The roadfuse layer against raw iceoryx2 in one wait mode.
#[derive(Debug, Clone, Serialize)]
struct Verdict {
    wait: &'static str,
    roadfuse_one_way_p99_us: f64,
    raw_one_way_p99_us: f64,
    ratio: f64,
    limit: f64,
    within_limit: bool,
}

/// `transport.json`.
#[derive(Debug, Clone, Serialize)]
struct Report {
    benchmark: &'static str,
    frame_bytes: usize,
    udp_ping_bytes: usize,
    detections: u32,
    warmup: u64,
    gap_us: u64,
    rounds: u32,
    one_way_definition: &'static str,
    round_trip_definition: &'static str,
    rows: Vec<Row>,
    roadfuse_vs_raw: Vec<Verdict>,
    /// Every measurement in the order run (to see drift between rounds).
    measurements: Vec<Measurement>,
    iceoryx2_prefixes: Vec<String>,
    iceoryx2_roots: Vec<String>,
}

/// One measurement (a transport, a wait mode, a round) as run.
#[derive(Debug, Clone, Serialize)]
struct Measurement {
    transport: &'static str,
    wait: &'static str,
    /// 1-based.
    round: u32,
    frames: u64,
    one_way_p50_us: f64,
    one_way_p99_us: f64,
    /// Wall time of the measurement, set-up and warm-up included.
    seconds: f64,
    /// Times the measurement was run again after a failure (`--retries`).
    retries: u32,
}

fn dedup<T: PartialEq + Copy>(v: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::with_capacity(v.len());
    for x in v {
        if !out.contains(x) {
            out.push(*x);
        }
    }
    out
}

/// Frames of round `round` (0-based) when `frames` are split over `rounds`.
fn round_frames(frames: u64, rounds: u32, round: u32) -> u64 {
    let rounds = u64::from(rounds);
    frames / rounds + u64::from(u64::from(round) < frames % rounds)
}

fn quantile_us(sorted: &[i64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i] as f64 / 1_000.0
}

/// Runs the benchmark.
pub fn run(args: &Args) -> Result<()> {
    let transports = dedup(&args.transports);
    let waits = dedup(&args.wait);
    ensure!(!transports.is_empty(), "--transports: none given");
    ensure!(!waits.is_empty(), "--wait: none given");
    ensure!(
        args.frames >= u64::from(args.rounds),
        "--frames {} is fewer than --rounds {}: every round needs a frame",
        args.frames,
        args.rounds
    );
    ensure!(
        args.warmup.checked_add(args.frames).is_some(),
        "--warmup {} plus --frames {} overflows",
        args.warmup,
        args.frames
    );
    let uses_ipc = transports
        .iter()
        .any(|t| matches!(t, Transport::Raw | Transport::Roadfuse));
    let cfg_path = args.iceoryx2_config.canonicalize().with_context(|| {
        format!(
            "--iceoryx2-config {}: cannot open it",
            args.iceoryx2_config.display()
        )
    })?;
    let base_cfg = ipc_config(&cfg_path, None, None)
        .with_context(|| format!("--iceoryx2-config {}", args.iceoryx2_config.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}: cannot create it", args.out.display()))?;
    let exe = std::env::current_exe().context("locating the roadfuse binary")?;

    let ctx = Ctx {
        exe,
        cfg_path,
        detections: args.detections as usize,
        warmup: args.warmup,
        gap: Duration::from_micros(args.gap_us),
        timeout_ms: args.timeout_ms,
        interrupt: Interrupt::new(&base_cfg)?,
        pid: std::process::id(),
        counter: Cell::new(0),
        prefixes: RefCell::new(Vec::new()),
        roots: RefCell::new(Vec::new()),
        drop_ping: Cell::new(args.fault_drop_ping),
    };

    // Rows: wait modes outer, transports inner; two metrics per row.
    let rows: Vec<(WaitMode, Transport)> = waits
        .iter()
        .flat_map(|&w| transports.iter().map(move |&t| (w, t)))
        .collect();
    let names: Vec<String> = rows
        .iter()
        .flat_map(|(w, t)| {
            [
                format!("{}_{w}_one_way", t.name()),
                format!("{}_{w}_round_trip", t.name()),
            ]
        })
        .collect();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut set = LatencySet::new(&name_refs);

    // Schedule: per round, per wait mode, the transports, rotated by one every two rounds and
    // reversed every other round, so that each transport takes every position and every
    // neighbour in turn (the VM's state after a busy-polling row carries into the next one).
    let mut schedule = Vec::new();
    for round in 0..args.rounds {
        for (wi, _) in waits.iter().enumerate() {
            let mut order: Vec<usize> = (0..transports.len()).collect();
            order.rotate_left((round as usize / 2) % transports.len().max(1));
            if round % 2 == 1 {
                order.reverse();
            }
            for ti in order {
                schedule.push((round, wi * transports.len() + ti));
            }
        }
    }
    eprintln!(
        "bench transport: {} measurement(s): {} × {} × {} round(s); {} detections per frame, \
         warm-up {}, gap {} µs{}",
        schedule.len(),
        transports
            .iter()
            .map(|t| t.name())
            .collect::<Vec<_>>()
            .join(","),
        waits.iter().map(|w| w.name()).collect::<Vec<_>>().join(","),
        args.rounds,
        args.detections,
        args.warmup,
        args.gap_us,
        if uses_ipc {
            format!(", iceoryx2 prefixes rfbt{}_<n>_", ctx.pid)
        } else {
            String::new()
        }
    );
    let mut measurements = Vec::with_capacity(schedule.len());
    for (k, &(round, r)) in schedule.iter().enumerate() {
        let (wait, transport) = rows[r];
        let frames = round_frames(args.frames, args.rounds, round);
        eprintln!(
            "bench transport: [{}/{}] round {}/{}, {wait}, {}: {frames} frames (+{} warm-up)",
            k + 1,
            schedule.len(),
            round + 1,
            args.rounds,
            transport.label(),
            args.warmup
        );
        let started = std::time::Instant::now();
        // A loaded machine can lose an echo or starve a peer past --timeout-ms; one such
        // measurement is run again (fresh peer, fresh services) instead of ending the bench.
        let mut retries = 0;
        let samples = loop {
            let result = match transport {
                Transport::Raw => measure_raw(&ctx, wait, frames),
                Transport::Roadfuse => measure_layer(&ctx, wait, frames),
                Transport::Crossbeam => measure_crossbeam(&ctx, wait, frames),
                Transport::Udp => measure_udp(&ctx, wait, frames),
            }
            .with_context(|| format!("measuring {} in {wait} mode", transport.label()));
            match result {
                Ok(samples) => break samples,
                Err(e) if retries < args.retries && !ctx.interrupt.raised.get() => {
                    retries += 1;
                    eprintln!(
                        "bench transport: warning: {e:#}; running the measurement again \
                         (retry {retries} of {})",
                        args.retries
                    );
                }
                Err(e) => {
                    return Err(e.context(format!(
                        "the measurement failed {} time(s) (--retries {})",
                        retries + 1,
                        args.retries
                    )));
                }
            }
        };
        for s in &samples {
            set.metric_mut(2 * r).record(s.one_way_ns);
            set.metric_mut(2 * r + 1).record(s.round_trip_ns);
        }
        let mut ow: Vec<i64> = samples.iter().map(|s| s.one_way_ns).collect();
        ow.sort_unstable();
        let m = Measurement {
            transport: transport.name(),
            wait: wait.name(),
            round: round + 1,
            frames,
            one_way_p50_us: quantile_us(&ow, 0.5),
            one_way_p99_us: quantile_us(&ow, 0.99),
            seconds: started.elapsed().as_secs_f64(),
            retries,
        };
        eprintln!(
            "bench transport:        one-way p50 {:.2} µs, p99 {:.2} µs ({:.1} s)",
            m.one_way_p50_us, m.one_way_p99_us, m.seconds
        );
        measurements.push(m);
    }

    let hgrm = set
        .write_hgrm(&args.out)
        .with_context(|| format!("writing .hgrm files to {}", args.out.display()))?;
    let report = build_report(args, &rows, &set, &hgrm, &ctx, measurements);
    let json = serde_json::to_string_pretty(&report).context("serialising the report")?;
    let json_path = args.out.join("transport.json");
    std::fs::write(&json_path, format!("{json}\n"))
        .with_context(|| format!("writing {}", json_path.display()))?;
    if args.json {
        println!("{json}");
    } else {
        print!("{}", table(&report));
        println!(
            "wrote {} and {} .hgrm files to {}",
            json_path.display(),
            hgrm.len(),
            args.out.display()
        );
    }
    Ok(())
}

fn build_report(
    args: &Args,
    rows: &[(WaitMode, Transport)],
    set: &LatencySet,
    hgrm: &[PathBuf],
    ctx: &Ctx,
    measurements: Vec<Measurement>,
) -> Report {
    let metrics = set.metrics();
    let path_of = |i: usize| {
        hgrm.get(i)
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    };
    let raw_p99 = |w: WaitMode| {
        rows.iter()
            .position(|&(rw, rt)| rw == w && rt == Transport::Raw)
            .map(|r| metrics[2 * r].summary().p99_ns)
            .filter(|&p| p > 0)
    };
    let out_rows: Vec<Row> = rows
        .iter()
        .enumerate()
        .map(|(r, &(w, t))| {
            let one_way = metrics[2 * r].summary();
            let round_trip = metrics[2 * r + 1].summary();
            Row {
                transport: t.name(),
                label: t.label(),
                wait: w.name(),
                frames: args.frames,
                count: one_way.count,
                one_way_p99_vs_raw: raw_p99(w).map(|raw| one_way.p99_ns as f64 / raw as f64),
                one_way: one_way.into(),
                round_trip: round_trip.into(),
                hgrm_one_way: path_of(2 * r),
                hgrm_round_trip: path_of(2 * r + 1),
            }
        })
        .collect();
    let verdicts = out_rows
        .iter()
        .filter(|row| row.transport == Transport::Roadfuse.name())
        .filter_map(|row| {
            let raw = out_rows
                .iter()
                .find(|r| r.wait == row.wait && r.transport == Transport::Raw.name())?;
            let ratio = row.one_way_p99_vs_raw?;
            Some(Verdict {
                wait: row.wait,
                roadfuse_one_way_p99_us: row.one_way.p99_us,
                raw_one_way_p99_us: raw.one_way.p99_us,
                ratio,
                limit: RATIO_LIMIT,
                within_limit: ratio <= RATIO_LIMIT,
            })
        })
        .collect();
    Report {
        benchmark: "transport",
        frame_bytes: size_of::<DetectionFrame>(),
        udp_ping_bytes: UDP_HEADER_BYTES + args.detections as usize * UDP_DETECTION_BYTES,
        detections: args.detections,
        warmup: args.warmup,
        gap_us: args.gap_us,
        rounds: args.rounds,
        one_way_definition: "the peer's receive time (frame in hand: sample returned, datagram \
                             decoded) minus the time just before the ping's send call \
                             (CLOCK_MONOTONIC on both sides)",
        round_trip_definition: "the echo in hand minus the time just before the ping's send call",
        rows: out_rows,
        roadfuse_vs_raw: verdicts,
        measurements,
        iceoryx2_prefixes: ctx.prefixes.borrow().clone(),
        iceoryx2_roots: ctx
            .roots
            .borrow()
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
    }
}

fn table(r: &Report) -> String {
    let mut out = format!(
        "DetectionFrame one-way and round trip between two processes (crossbeam: two threads): \
         {} detections ({} B frame, {} B UDP datagram), warm-up {} per measurement, gap {} µs, \
         {} round(s)\n",
        r.detections, r.frame_bytes, r.udp_ping_bytes, r.warmup, r.gap_us, r.rounds
    );
    let retried: Vec<String> = r
        .measurements
        .iter()
        .filter(|m| m.retries > 0)
        .map(|m| {
            format!(
                "{} {} round {} ×{}",
                m.transport, m.wait, m.round, m.retries
            )
        })
        .collect();
    if !retried.is_empty() {
        out.push_str(&format!(
            "measurements run again after a failure (--retries): {}\n",
            retried.join(", ")
        ));
    }
    out.push_str(&format!(
        "{:<20} {:<5} {:>7} | {:>8} {:>8} {:>8} {:>8} {:>9} | {:>8} {:>8} | {:>10}\n",
        "transport",
        "wait",
        "count",
        "1way p50",
        "p90",
        "p99",
        "p99.9",
        "max [µs]",
        "rtt p50",
        "p99 [µs]",
        "p99 / raw"
    ));
    for row in &r.rows {
        let o = &row.one_way;
        out.push_str(&format!(
            "{:<20} {:<5} {:>7} | {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2} | {:>8.2} {:>8.2} | {:>10}\n",
            row.label,
            row.wait,
            row.count,
            o.p50_us,
            o.p90_us,
            o.p99_us,
            o.p999_us,
            o.max_us,
            row.round_trip.p50_us,
            row.round_trip.p99_us,
            row.one_way_p99_vs_raw
                .map_or_else(|| "-".to_owned(), |x| format!("{x:.3}×")),
        ));
    }
    for v in &r.roadfuse_vs_raw {
        out.push_str(&format!(
            "{}: roadfuse layer one-way p99 {:.2} µs / raw iceoryx2 p99 {:.2} µs = {:.3}× \
             (limit {:.2}×: {})\n",
            v.wait,
            v.roadfuse_one_way_p99_us,
            v.raw_one_way_p99_us,
            v.ratio,
            v.limit,
            if v.within_limit { "within" } else { "EXCEEDED" }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn udp_layout_round_trips_and_refuses_bad_datagrams() {
        let mut f = DetectionFrame::boxed(0, 0, 0);
        fill_ping(&mut f, 77, 5);
        f.header.stamp_ns = -12;
        f.header.publish_mono_ns = 99;
        let mut buf = Box::new([0u8; UDP_MAX_BYTES]);
        let len = encode(&f, &mut buf);
        assert_eq!(len, UDP_HEADER_BYTES + 5 * UDP_DETECTION_BYTES);
        let mut g = DetectionFrame::boxed(0, 0, 0);
        decode(&buf[..len], &mut g).expect("decodes");
        assert_eq!(g.header, f.header);
        assert_eq!(g.detections(), f.detections());
        assert!(decode(&buf[..len - 1], &mut g).is_err(), "short");
        assert!(decode(&buf[..10], &mut g).is_err(), "truncated header");
        let mut bad = buf.clone();
        bad[32..36].copy_from_slice(&(MAX_DETECTIONS as u32 + 1).to_le_bytes());
        assert!(decode(&bad[..len], &mut g).is_err(), "count over capacity");
        let mut bad = buf.clone();
        bad[0] = 9;
        assert!(decode(&bad[..len], &mut g).is_err(), "schema version");
        let full = {
            let mut f = DetectionFrame::boxed(0, 0, 0);
            fill_ping(&mut f, 1, MAX_DETECTIONS);
            encode(&f, &mut buf)
        };
        assert_eq!(full, UDP_MAX_BYTES);
    }

    #[test]
    fn echo_check_catches_a_wrong_frame() {
        let mut ping = DetectionFrame::boxed(0, 0, 0);
        fill_ping(&mut ping, 3, 4);
        let mut echo = DetectionFrame::boxed(0, 0, 0);
        fill_echo(&ping, &mut echo, 1234);
        assert_eq!(echo.header.stamp_ns, 1234);
        check_echo(&echo, 3, 4).expect("a proper echo");
        assert!(check_echo(&echo, 4, 4).is_err(), "sequence");
        assert!(check_echo(&echo, 3, 5).is_err(), "count");
        echo.detections[2].object_id = 0;
        assert!(check_echo(&echo, 3, 4).is_err(), "content");
    }

    #[test]
    fn rounds_split_the_frames_exactly() {
        for (frames, rounds) in [(200, 2), (201, 2), (7, 3), (5, 5)] {
            let total: u64 = (0..rounds).map(|r| round_frames(frames, rounds, r)).sum();
            assert_eq!(total, frames);
        }
    }
}
