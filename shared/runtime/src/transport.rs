//! Transports: how detection frames travel from a driver to the tracker and track frames from
//! the tracker to subscribers. Two implementations of the same four traits:
//!
//! - **iceoryx2** ([`Ipc`]): zero-copy shared memory between processes. A publisher loans a
//!   slot, the frame is built in place ([`DetectionFrame::init_in_place`]), `publish_mono_ns` is
//!   stamped, and the slot is sent. Detection services use back-pressure (no safe overflow),
//!   bounded by a send timeout per reader ([`SendPolicy`], "Back-pressure policy" below); the
//!   service settings come from [`roadfuse_wire::services`].
//! - **crossbeam** ([`channel_pair`], [`track_channel_pair`]): bounded channels between threads
//!   of one process, with boxed frames recycled through a return channel so that steady-state
//!   sending allocates nothing. The offline evaluation runs the same driver and tracker code
//!   over this path.
//!
//! The traits take `&mut dyn FnMut` builders and readers so that no frame is ever copied
//! through the stack and no closure is boxed.
//!
//! **Waiting** ([`WaitMode`]): a reader with nothing to read either busy-polls or blocks on an
//! iceoryx2 event. Every iceoryx2 publisher notifies its site's wake service after each send
//! (`roadfuse/<site>/detections/ready`, `roadfuse/<site>/tracks/ready`; a notify with no
//! listener attached costs a shared-memory check), and a reader in event mode waits on an
//! [`IpcWake`] listener of it. One wake service per site rather than one per sensor lets the
//! tracker block on a single listener for all its inputs.
//!
//! **Back-pressure policy** (docs/architecture.md, "Back-pressure policy"). A detection
//! publisher waits for a reader whose queue is full, so that a reader that keeps up loses
//! nothing, but never longer than its [`SendPolicy::send_timeout`]: then it gives up on that
//! reader for this frame, marks it *stuck*, and drops every later frame for it at once (no
//! wait) until the reader has room again, when it is waited for as before. No reader, stuck,
//! stopped (SIGSTOP) or killed, can therefore stall a driver for more than one timeout per stuck
//! episode, and the other readers keep getting every frame. Each frame not delivered to a reader
//! is counted ([`DetectionSink::undelivered`]), so are the episodes
//! ([`DetectionSink::given_up`]) and the frames that reached no reader at all
//! ([`DetectionSink::reached_none`]; `sample.send()` returns how many readers it reached). A
//! newly stuck reader also triggers iceoryx2's dead-node cleanup, so the port of a reader that
//! was killed is removed and no longer counts. The timeout is per process role in
//! `runtime.toml` (`send_timeout_ms`); without it a replay waits [`SendPolicy::REPLAY_MS`] (a
//! tracker descheduled on a loaded host must not lose frames) and a live driver
//! [`SendPolicy::LIVE_MS`] (a live sensor's frames must not queue behind a dead viewer). The
//! handler, the stuck table and the counters allocate nothing.

use std::path::Path;

use crossbeam_channel::{Receiver, Sender, TrySendError, bounded};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::*;
use roadfuse_wire::{DetectionFrame, TrackFrame, services};
use thiserror::Error;

use crate::clock::monotonic_ns;
use crate::secure;

/// A transport failure, naming the service or channel.
#[derive(Debug, Error)]
pub enum TransportError {
    /// The iceoryx2 configuration could not be loaded.
    #[error("iceoryx2 configuration {path}: {reason}")]
    Config {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
    /// A node, service or port could not be created.
    #[error("{what}: {reason}")]
    Setup {
        /// Which object.
        what: String,
        /// iceoryx2's error.
        reason: String,
    },
    /// Sending failed.
    #[error("sending on {channel}: {reason}")]
    Send {
        /// The service or channel.
        channel: String,
        /// Why.
        reason: String,
    },
    /// Receiving failed.
    #[error("receiving on {channel}: {reason}")]
    Receive {
        /// The service or channel.
        channel: String,
        /// Why.
        reason: String,
    },
    /// The other side is gone.
    #[error("{channel}: the other side disconnected")]
    Disconnected {
        /// The service or channel.
        channel: String,
    },
}

/// How a process waits when no input is there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WaitMode {
    /// Busy-poll: never sleep, yield the core between polls. Lowest latency, one core per
    /// waiting process.
    Poll,
    /// Block on the iceoryx2 wake event (see [`IpcWake`]): no CPU while idle, plus the OS
    /// wake-up latency.
    #[default]
    Event,
}

impl WaitMode {
    /// `"poll"` or `"event"`.
    pub const NAMES: &'static str = "poll, event";

    /// Parses `"poll"` or `"event"`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "poll" => Some(Self::Poll),
            "event" => Some(Self::Event),
            _ => None,
        }
    }

    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Poll => "poll",
            Self::Event => "event",
        }
    }
}

impl core::fmt::Display for WaitMode {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Something a reader can block on until input may be there.
pub trait Wake {
    /// Blocks until at least one notification arrived, `timeout` passed or a signal arrived;
    /// consumes every pending notification and returns how many there were (0 otherwise).
    fn wait(&self, timeout: core::time::Duration) -> Result<u64, TransportError>;
}

/// Longest a waiting reader should block before it looks at its stop flag again.
pub const MAX_WAIT: core::time::Duration = core::time::Duration::from_millis(2);

/// What a reader does when nothing is there: busy-poll (`wake` is `None`: yield the core once)
/// or block on `wake` for at most `timeout` (nothing when `timeout` is zero).
pub fn idle(wake: Option<&dyn Wake>, timeout: core::time::Duration) -> Result<(), TransportError> {
    match wake {
        None => std::thread::yield_now(),
        Some(w) if !timeout.is_zero() => {
            w.wait(timeout)?;
        }
        Some(_) => {}
    }
    Ok(())
}

/// Where detection frames go (a driver's output).
pub trait DetectionSink {
    /// Builds a frame in place with `build` (which receives a zeroed, schema-stamped frame),
    /// stamps `publish_mono_ns` and sends it. Blocks under back-pressure.
    fn send(&mut self, build: &mut dyn FnMut(&mut DetectionFrame)) -> Result<(), TransportError>;
    /// How many subscribers are attached (drivers wait for the tracker before replaying).
    fn subscribers(&self) -> usize;

    /// Frames not delivered to a reader because its queue stayed full beyond the send timeout
    /// (one per frame and reader; see the module's back-pressure policy). 0 for transports
    /// that never give up.
    fn undelivered(&self) -> u64 {
        0
    }

    /// How many times a reader was given up on (a new stuck episode).
    fn given_up(&self) -> u64 {
        0
    }

    /// Frames that reached no reader at all.
    fn reached_none(&self) -> u64 {
        0
    }

    /// Readers currently marked stuck (their frames are dropped without waiting).
    fn stuck_readers(&self) -> usize {
        0
    }

    /// How long a new subscriber needs to be fully connected after it shows in
    /// [`Self::subscribers`]; sending earlier can lose frames (see [`IpcDetectionPublisher`]).
    fn connection_settle(&self) -> core::time::Duration {
        core::time::Duration::ZERO
    }

    /// Waits until a subscriber is attached and connected, or `timeout_ms` passed, or `stop()`.
    /// Returns whether a subscriber is there.
    fn wait_for_subscriber(&self, timeout_ms: u64, stop: &dyn Fn() -> bool) -> bool {
        let deadline = monotonic_ns() + timeout_ms as i64 * 1_000_000;
        while self.subscribers() == 0 {
            if monotonic_ns() > deadline || stop() {
                return false;
            }
            std::thread::sleep(core::time::Duration::from_millis(1));
        }
        std::thread::sleep(self.connection_settle());
        true
    }
}

/// Where detection frames come from (the tracker's input for one sensor).
pub trait DetectionSource {
    /// Calls `read` with the next frame if one is there; `Ok(false)` when none is waiting.
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError>;
    /// Whether the publishing side has gone away and nothing is left to read.
    fn is_disconnected(&self) -> bool;
}

/// Where track frames go (the tracker's output).
pub trait TrackSink {
    /// Builds a track frame in place, stamps `publish_mono_ns`, sends it; never blocks.
    fn send(&mut self, build: &mut dyn FnMut(&mut TrackFrame)) -> Result<(), TransportError>;
}

/// Where track frames come from (probes, viewers).
pub trait TrackSource {
    /// Calls `read` with the next frame if one is there.
    fn try_recv(&mut self, read: &mut dyn FnMut(&TrackFrame)) -> Result<bool, TransportError>;
}

// ---------------------------------------------------------------- iceoryx2

/// Every key path (`a.b.c`) of a TOML value's tables, leaves and sub-tables alike.
fn key_paths(v: &toml::Value, at: &str, out: &mut Vec<String>) {
    if let toml::Value::Table(t) = v {
        for (k, sub) in t {
            let p = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            key_paths(sub, &p, out);
            out.push(p);
        }
    }
}

/// iceoryx2 0.10's `Config` as TOML, every optional key set, so that its key tree is complete.
fn reference_config() -> Option<toml::Value> {
    let mut c = Config::default();
    c.global.service.flatbuffer_schema_path = iceoryx2::prelude::Path::new(b"/").ok();
    c.defaults.event.deadline = Some(core::time::Duration::from_secs(1));
    c.defaults.event.notifier_created_event = Some(0);
    c.defaults.event.notifier_dropped_event = Some(0);
    c.defaults.event.notifier_dead_event = Some(0);
    toml::Value::try_from(&c).ok()
}

/// Every problem of an iceoryx2 configuration file, each as `file: message`: unreadable, not
/// TOML, a key iceoryx2 0.10 does not know (its own loader ignores them silently; all are
/// listed), or a value of the wrong type. Empty: the file is valid.
pub fn check_ipc_config_file(path: &Path) -> Vec<String> {
    let origin = path.display();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return vec![format!("{origin}: cannot read it: {e}")],
    };
    let value: toml::Value = match toml::from_str(&text) {
        Ok(v) => v,
        Err(e) => return vec![format!("{origin}: {}", e.to_string().trim())],
    };
    let mut problems = Vec::new();
    let mut known = Vec::new();
    if let Some(r) = reference_config() {
        key_paths(&r, "", &mut known);
    }
    let mut keys = Vec::new();
    key_paths(&value, "", &mut keys);
    keys.sort();
    for k in &keys {
        let parent_unknown = k
            .rsplit_once('.')
            .is_some_and(|(parent, _)| !known.iter().any(|n| n == parent));
        if !known.iter().any(|n| n == k) && !parent_unknown {
            problems.push(format!(
                "{origin}: unknown key `{k}` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
            ));
        }
    }
    if let Err(e) = toml::from_str::<Config>(&text) {
        problems.push(format!("{origin}: {}", e.to_string().trim()));
    }
    problems
}

/// Loads the iceoryx2 configuration every roadfuse process uses (`<config-dir>/iceoryx2.toml`),
/// refusing unknown keys ([`check_ipc_config_file`]), with an optional prefix and root folder
/// override: the processes always pass their deployment's ([`crate::secure`]), so that
/// parallel deployments and tests never share services.
pub fn ipc_config(
    path: &Path,
    prefix: Option<&str>,
    root: Option<&Path>,
) -> Result<Config, TransportError> {
    let err = |reason: String| TransportError::Config {
        path: path.display().to_string(),
        reason,
    };
    let problems = check_ipc_config_file(path);
    if !problems.is_empty() {
        return Err(err(problems.join("\n")));
    }
    let text = path
        .to_str()
        .ok_or_else(|| err("path is not UTF-8".into()))?;
    let file = FilePath::new(text.as_bytes()).map_err(|e| err(format!("{e:?}")))?;
    let cfg = Config::from_file(&file).map_err(|e| err(format!("{e:?}")))?;
    with_overrides(cfg, path, prefix, root)
}

/// The iceoryx2 configuration of a process whose configuration folder has no `iceoryx2.toml`:
/// iceoryx2 0.10's defaults (what the shipped file holds) with the deployment's prefix and
/// root.
pub fn ipc_default_config(
    prefix: Option<&str>,
    root: Option<&Path>,
) -> Result<Config, TransportError> {
    with_overrides(
        Config::default(),
        Path::new("(iceoryx2 defaults)"),
        prefix,
        root,
    )
}

fn with_overrides(
    mut cfg: Config,
    path: &Path,
    prefix: Option<&str>,
    root: Option<&Path>,
) -> Result<Config, TransportError> {
    let err = |reason: String| TransportError::Config {
        path: path.display().to_string(),
        reason,
    };
    if let Some(p) = prefix {
        cfg.global.prefix =
            FileName::new(p.as_bytes()).map_err(|e| err(format!("prefix {p:?}: {e:?}")))?;
    }
    if let Some(r) = root {
        let r = r.to_str().ok_or_else(|| err("root is not UTF-8".into()))?;
        let mut r = r.to_owned();
        if !r.ends_with('/') {
            r.push('/');
        }
        let p = iceoryx2::prelude::Path::new(r.as_bytes())
            .map_err(|e| err(format!("root {r:?}: {e:?}")))?;
        cfg.global.set_root_path(&p);
    }
    Ok(cfg)
}

/// Removes the shared-memory resources of dead nodes under `cfg` (after a crash). Returns how
/// many dead nodes were cleaned.
pub fn cleanup_dead_nodes(cfg: &Config) -> usize {
    let mut cleaned = 0;
    let _ = Node::<ipc::Service>::list(cfg, |state| {
        if let NodeState::Dead(dead) = state
            && dead.try_remove_stale_resources().is_ok()
        {
            cleaned += 1;
        }
        CallbackProgression::Continue
    });
    cleaned
}

/// Removes every `/dev/shm` file whose name starts with `prefix` and returns the names removed.
/// iceoryx2 keeps a per-prefix `global_mgmt` segment after its last node exits; call this only
/// for a prefix that no live process uses (a run's or a test's own).
pub fn remove_prefix_files(prefix: &str) -> Vec<String> {
    let mut removed = Vec::new();
    if prefix.is_empty() {
        return removed;
    }
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if name.starts_with(prefix) && std::fs::remove_file(e.path()).is_ok() {
                removed.push(name);
            }
        }
    }
    removed
}

/// Creates the node `name` of `site` with `cfg` (whose prefix and root come from a
/// [`crate::secure::Deployment`]) the safe way: refuses tampered files ([`secure::check_shm`]), creates the
/// `global_mgmt` segment privately ([`secure::precreate_global_mgmt`]), waits for iceoryx2 at most
/// `bound`, and tightens any file of the prefix left readable by others.
pub fn open_node(
    cfg: &Config,
    name: &str,
    site: &str,
    bound: core::time::Duration,
) -> Result<Ipc, secure::SecureError> {
    let prefix = String::from_utf8_lossy(cfg.global.prefix.as_bytes()).into_owned();
    let root = String::from_utf8_lossy(cfg.global.root_path().as_bytes()).into_owned();
    let prefix_file = Path::new(&root).join(secure::PREFIX_FILE);
    secure::check_shm(&prefix, &prefix_file)?;
    let (tx, rx) = std::sync::mpsc::channel();
    let (c, n, s) = (cfg.clone(), name.to_owned(), site.to_owned());
    std::thread::Builder::new()
        .name("iceoryx2-node".into())
        .spawn(move || {
            let _ = tx.send(Ipc::new(&c, &n, &s));
        })
        .map_err(secure::io("starting the node thread for", Path::new(&root)))?;
    let ipc = match rx.recv_timeout(bound) {
        Ok(r) => r.map_err(|e| secure::SecureError::Node(e.to_string()))?,
        Err(_) => {
            return Err(secure::SecureError::NodeCreationHangs {
                name: name.to_owned(),
                prefix: prefix.clone(),
                root,
                bound_s: bound.as_secs(),
                files: secure::describe(&secure::prefix_files(&prefix)),
            });
        }
    };
    secure::restrict_prefix_files(&prefix);
    Ok(ipc)
}

/// An iceoryx2 node of one roadfuse process.
pub struct Ipc {
    node: Node<ipc::Service>,
    site: String,
    last_check_ns: core::cell::Cell<i64>,
    terminated: core::cell::Cell<bool>,
}

fn setup(what: impl Into<String>, e: impl core::fmt::Debug) -> TransportError {
    TransportError::Setup {
        what: what.into(),
        reason: format!("{e:?}"),
    }
}

impl Ipc {
    /// Creates the node `name` for `site` with `cfg`. iceoryx2 installs its SIGINT/SIGTERM
    /// handling; [`Self::termination_requested`] reports it. The prefix's `global_mgmt`
    /// segment is created private (0600) first, where iceoryx2 would make it world-writable
    /// ([`crate::secure::precreate_global_mgmt`]). A process of a deployment uses
    /// [`open_node`], which also checks for tampering and bounds the wait.
    pub fn new(cfg: &Config, name: &str, site: &str) -> Result<Self, TransportError> {
        let node_name = NodeName::new(name).map_err(|e| setup(format!("node name {name:?}"), e))?;
        crate::secure::precreate_global_mgmt(cfg)
            .map_err(|e| setup(format!("node {name}: global_mgmt segment"), e.to_string()))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(cfg)
            .create::<ipc::Service>()
            .map_err(|e| setup(format!("node {name}"), e))?;
        crate::secure::restrict_prefix_files(&String::from_utf8_lossy(
            cfg.global.prefix.as_bytes(),
        ));
        let ipc = Self {
            node,
            site: site.to_owned(),
            last_check_ns: core::cell::Cell::new(i64::MIN),
            terminated: core::cell::Cell::new(false),
        };
        // iceoryx2 installs its SIGINT/SIGTERM capture on the first wait: do it now, so that a
        // termination request right after start-up is a clean stop, not death by signal.
        ipc.termination_requested();
        Ok(ipc)
    }

    /// Whether SIGINT or SIGTERM arrived. Asks iceoryx2 (a system call) at most every 2 ms, so
    /// it is cheap enough to call per frame.
    pub fn termination_requested(&self) -> bool {
        if self.terminated.get() {
            return true;
        }
        let now = monotonic_ns();
        if now.saturating_sub(self.last_check_ns.get()) >= 2_000_000 {
            self.last_check_ns.set(now);
            if self.node.wait(core::time::Duration::ZERO).is_err() {
                self.terminated.set(true);
            }
        }
        self.terminated.get()
    }

    /// A publisher on `roadfuse/<site>/sensors/<sensor>/detections` with the replay policy
    /// ([`SendPolicy::replay`]).
    pub fn detection_publisher(
        &self,
        sensor: &str,
    ) -> Result<IpcDetectionPublisher, TransportError> {
        self.detection_publisher_with(sensor, SendPolicy::replay())
    }

    /// A publisher on a sensor's detections service that gives up on a reader after
    /// `policy.send_timeout` (the module's back-pressure policy).
    pub fn detection_publisher_with(
        &self,
        sensor: &str,
        policy: SendPolicy,
    ) -> Result<IpcDetectionPublisher, TransportError> {
        let name =
            services::detections_name(&self.site, sensor).map_err(|e| setup("service name", e))?;
        let factory = services::open_detections(&self.node, &self.site, sensor)
            .map_err(|e| setup(&name, e))?;
        let readers = std::sync::Arc::new(StuckReaders::new(policy));
        let handler = std::sync::Arc::clone(&readers);
        let publisher = factory
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &BackpressureInfo| handler.on_full(info))
            .create()
            .map_err(|e| setup(format!("publisher on {name}"), e))?;
        let wake = self.notifier(services::detections_ready_name(&self.site))?;
        Ok(IpcDetectionPublisher {
            factory,
            publisher,
            wake,
            name,
            readers,
            reached_none: 0,
            config: self.node.config().clone(),
        })
    }

    /// A subscriber on a sensor's detections service.
    pub fn detection_subscriber(
        &self,
        sensor: &str,
    ) -> Result<IpcDetectionSubscriber, TransportError> {
        let name =
            services::detections_name(&self.site, sensor).map_err(|e| setup("service name", e))?;
        let factory = services::open_detections(&self.node, &self.site, sensor)
            .map_err(|e| setup(&name, e))?;
        let subscriber = factory
            .subscriber_builder()
            .create()
            .map_err(|e| setup(format!("subscriber on {name}"), e))?;
        Ok(IpcDetectionSubscriber {
            factory,
            subscriber,
            name,
        })
    }

    /// Opens the wake service `name` (a name from [`services`]).
    fn wake_service(
        &self,
        name: Result<String, roadfuse_wire::WireError>,
    ) -> Result<(String, WakeFactory), TransportError> {
        let name = name.map_err(|e| setup("service name", e))?;
        let factory = services::open_wake(&self.node, &name).map_err(|e| setup(&name, e))?;
        Ok((name, factory))
    }

    fn notifier(
        &self,
        name: Result<String, roadfuse_wire::WireError>,
    ) -> Result<WakeNotifier, TransportError> {
        let (name, factory) = self.wake_service(name)?;
        let notifier = factory
            .notifier_builder()
            .create()
            .map_err(|e| setup(format!("notifier on {name}"), e))?;
        Ok(WakeNotifier { factory, notifier })
    }

    fn wake(
        &self,
        name: Result<String, roadfuse_wire::WireError>,
    ) -> Result<IpcWake, TransportError> {
        let (name, factory) = self.wake_service(name)?;
        let listener = factory
            .listener_builder()
            .create()
            .map_err(|e| setup(format!("listener on {name}"), e))?;
        Ok(IpcWake {
            _factory: factory,
            listener,
            name,
        })
    }

    /// A listener on `roadfuse/<site>/detections/ready`, which every detection publisher of the
    /// site notifies after each frame: the tracker's event-mode wait. Create it before the
    /// subscribers so that no notification of a first frame can be missed.
    pub fn detection_wake(&self) -> Result<IpcWake, TransportError> {
        self.wake(services::detections_ready_name(&self.site))
    }

    /// A listener on `roadfuse/<site>/tracks/ready`, notified after each track frame.
    pub fn track_wake(&self) -> Result<IpcWake, TransportError> {
        self.wake(services::tracks_ready_name(&self.site))
    }

    /// A publisher on `roadfuse/<site>/tracks`.
    pub fn track_publisher(&self) -> Result<IpcTrackPublisher, TransportError> {
        let name = services::tracks_name(&self.site).map_err(|e| setup("service name", e))?;
        let factory = services::open_tracks(&self.node, &self.site).map_err(|e| setup(&name, e))?;
        let publisher = factory
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| setup(format!("publisher on {name}"), e))?;
        let wake = self.notifier(services::tracks_ready_name(&self.site))?;
        Ok(IpcTrackPublisher {
            _factory: factory,
            publisher,
            wake,
            name,
        })
    }

    /// A subscriber on the tracks service.
    pub fn track_subscriber(&self) -> Result<IpcTrackSubscriber, TransportError> {
        let name = services::tracks_name(&self.site).map_err(|e| setup("service name", e))?;
        let factory = services::open_tracks(&self.node, &self.site).map_err(|e| setup(&name, e))?;
        let subscriber = factory
            .subscriber_builder()
            .create()
            .map_err(|e| setup(format!("subscriber on {name}"), e))?;
        Ok(IpcTrackSubscriber {
            factory,
            subscriber,
            name,
        })
    }
}

/// What the transports need of a sample type: an in-place zeroed start and a publish stamp.
trait WireFrame: core::fmt::Debug + ZeroCopySend + 'static {
    /// Zero-fills `slot` (schema version set) and returns it initialised.
    fn init_zeroed(slot: &mut core::mem::MaybeUninit<Self>) -> &mut Self
    where
        Self: Sized;
    /// Sets `publish_mono_ns`.
    fn stamp_publish(&mut self, mono_ns: i64);
}

impl WireFrame for DetectionFrame {
    fn init_zeroed(slot: &mut core::mem::MaybeUninit<Self>) -> &mut Self {
        DetectionFrame::init_in_place(slot, 0, 0, 0)
    }
    fn stamp_publish(&mut self, mono_ns: i64) {
        self.header.publish_mono_ns = mono_ns;
    }
}

impl WireFrame for TrackFrame {
    fn init_zeroed(slot: &mut core::mem::MaybeUninit<Self>) -> &mut Self {
        TrackFrame::init_in_place(slot, 0, 0)
    }
    fn stamp_publish(&mut self, mono_ns: i64) {
        self.header.publish_mono_ns = mono_ns;
    }
}

/// A publisher's notifier on its site's wake service.
struct WakeNotifier {
    factory: WakeFactory,
    notifier: Notifier<ipc::Service>,
}

impl WakeNotifier {
    /// Notifies the listeners, if any: with none attached (every reader busy-polls) this is one
    /// read of shared memory, so poll-mode deployments do not pay for the event path.
    fn notify(&self) -> Result<(), iceoryx2::port::notifier::NotifierNotifyError> {
        if self.factory.dynamic_config().number_of_listeners() > 0 {
            self.notifier.notify()?;
        }
        Ok(())
    }
}

/// Loans a slot, builds the frame in it, stamps it, sends it and notifies the wake service.
/// Returns how many readers the frame reached.
fn ipc_send<T: WireFrame>(
    publisher: &Publisher<ipc::Service, T, ()>,
    wake: &WakeNotifier,
    name: &str,
    build: &mut dyn FnMut(&mut T),
) -> Result<usize, TransportError> {
    let send_err = |e: &dyn core::fmt::Debug| TransportError::Send {
        channel: name.to_owned(),
        reason: format!("{e:?}"),
    };
    let mut sample = publisher.loan_uninit().map_err(|e| send_err(&e))?;
    let frame = T::init_zeroed(sample.payload_mut());
    build(frame);
    frame.stamp_publish(monotonic_ns());
    // SAFETY: `init_zeroed` initialised every byte of the payload.
    let sample = unsafe { sample.assume_init() };
    let reached = sample.send().map_err(|e| send_err(&e))?;
    wake.notify().map_err(|e| send_err(&e))?;
    Ok(reached)
}

/// Reads the next sample, if any.
fn ipc_recv<T: WireFrame>(
    subscriber: &Subscriber<ipc::Service, T, ()>,
    name: &str,
    read: &mut dyn FnMut(&T),
) -> Result<bool, TransportError> {
    match subscriber.receive() {
        Ok(Some(sample)) => {
            read(sample.payload());
            Ok(true)
        }
        Ok(None) => Ok(false),
        Err(e) => Err(TransportError::Receive {
            channel: name.to_owned(),
            reason: format!("{e:?}"),
        }),
    }
}

/// Re-initialises a recycled boxed frame to the state of a freshly loaned slot.
fn reinit<T: WireFrame>(frame: &mut T) -> &mut T {
    // SAFETY: a `&mut T` is a valid `&mut MaybeUninit<T>`; `init_zeroed` writes only valid
    // values (zero bytes, then the header).
    let slot: &mut core::mem::MaybeUninit<T> = unsafe { &mut *(frame as *mut T).cast() };
    T::init_zeroed(slot)
}

type DetFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    DetectionFrame,
    (),
>;
type WakeFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
type TrackFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, TrackFrame, ()>;

/// How long a detection publisher waits for a reader whose queue is full before it gives up on
/// that reader (the module's back-pressure policy).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SendPolicy {
    /// Longest wait for one reader in one stuck episode.
    pub send_timeout: core::time::Duration,
}

impl SendPolicy {
    /// Default send timeout of a replay, ms: long enough that a tracker descheduled on a
    /// loaded host loses nothing; a stuck reader costs it once per episode.
    pub const REPLAY_MS: u64 = 5_000;
    /// Default send timeout of a live (real-time) driver, ms: a live sensor must not queue
    /// behind a dead viewer; a reader that is 64 frames behind is not keeping up anyway.
    pub const LIVE_MS: u64 = 20;

    /// The replay default ([`Self::REPLAY_MS`]).
    pub fn replay() -> Self {
        Self::from_ms(Self::REPLAY_MS)
    }

    /// The live default ([`Self::LIVE_MS`]).
    pub fn live() -> Self {
        Self::from_ms(Self::LIVE_MS)
    }

    /// A send timeout of `ms` milliseconds.
    pub fn from_ms(ms: u64) -> Self {
        Self {
            send_timeout: core::time::Duration::from_millis(ms),
        }
    }

    /// `send_timeout_ms` if configured, else the default of the mode (`live`: real time).
    pub fn resolve(send_timeout_ms: Option<u64>, live: bool) -> Self {
        match send_timeout_ms {
            Some(ms) => Self::from_ms(ms),
            None if live => Self::live(),
            None => Self::replay(),
        }
    }
}

/// Readers one publisher can remember as stuck at once (the detections service allows 4).
const STUCK_SLOTS: usize = 8;

/// One reader the back-pressure handler has seen with a full queue.
#[derive(Default)]
struct StuckSlot {
    used: core::sync::atomic::AtomicBool,
    port_hi: core::sync::atomic::AtomicU64,
    port_lo: core::sync::atomic::AtomicU64,
    stuck: core::sync::atomic::AtomicBool,
    seen_epoch: core::sync::atomic::AtomicU64,
}

/// What a detection publisher's back-pressure handler shares with the publisher: the readers
/// seen full, which of them are stuck, and the counters. Fixed size, atomics only: the handler
/// runs inside `send` on the publishing thread and allocates nothing.
struct StuckReaders {
    timeout: core::time::Duration,
    /// Incremented by every send; a slot not seen by the handler during a send had room.
    epoch: core::sync::atomic::AtomicU64,
    slots: [StuckSlot; STUCK_SLOTS],
    undelivered: core::sync::atomic::AtomicU64,
    given_up: core::sync::atomic::AtomicU64,
    /// A reader became stuck during the current send (consumed by the publisher).
    newly_stuck: core::sync::atomic::AtomicBool,
}

impl StuckReaders {
    fn new(policy: SendPolicy) -> Self {
        Self {
            timeout: policy.send_timeout,
            epoch: core::sync::atomic::AtomicU64::new(1),
            slots: Default::default(),
            undelivered: core::sync::atomic::AtomicU64::new(0),
            given_up: core::sync::atomic::AtomicU64::new(0),
            newly_stuck: core::sync::atomic::AtomicBool::new(false),
        }
    }

    /// The slot of `port`, claiming a free one if it has none; `None` when the table is full.
    fn slot(&self, port: u128) -> Option<&StuckSlot> {
        use core::sync::atomic::Ordering::Relaxed;
        let (hi, lo) = ((port >> 64) as u64, port as u64);
        let found = self.slots.iter().find(|s| {
            s.used.load(Relaxed) && s.port_hi.load(Relaxed) == hi && s.port_lo.load(Relaxed) == lo
        });
        found.or_else(|| {
            let free = self.slots.iter().find(|s| !s.used.load(Relaxed))?;
            free.port_hi.store(hi, Relaxed);
            free.port_lo.store(lo, Relaxed);
            free.stuck.store(false, Relaxed);
            free.used.store(true, Relaxed);
            Some(free)
        })
    }

    /// The back-pressure handler: a reader's queue is full.
    fn on_full(&self, info: &BackpressureInfo) -> BackpressureAction {
        use core::sync::atomic::Ordering::Relaxed;
        let slot = self.slot(info.receiver_port_id);
        if let Some(s) = slot {
            s.seen_epoch.store(self.epoch.load(Relaxed), Relaxed);
            if s.stuck.load(Relaxed) {
                self.undelivered.fetch_add(1, Relaxed);
                return BackpressureAction::DiscardData;
            }
        }
        if info.elapsed_time < self.timeout {
            return BackpressureAction::Retry;
        }
        if let Some(s) = slot {
            s.stuck.store(true, Relaxed);
        }
        self.undelivered.fetch_add(1, Relaxed);
        self.given_up.fetch_add(1, Relaxed);
        self.newly_stuck.store(true, Relaxed);
        BackpressureAction::DiscardData
    }

    /// Before a send: a new epoch.
    fn begin_send(&self) {
        self.epoch
            .fetch_add(1, core::sync::atomic::Ordering::Relaxed);
    }

    /// After a send: readers the handler did not see had room (or are gone) and are
    /// forgotten; returns whether a reader became stuck during the send.
    fn end_send(&self) -> bool {
        use core::sync::atomic::Ordering::Relaxed;
        let epoch = self.epoch.load(Relaxed);
        for s in &self.slots {
            if s.used.load(Relaxed) && s.seen_epoch.load(Relaxed) != epoch {
                s.stuck.store(false, Relaxed);
                s.used.store(false, Relaxed);
            }
        }
        self.newly_stuck.swap(false, Relaxed)
    }

    fn stuck(&self) -> usize {
        use core::sync::atomic::Ordering::Relaxed;
        self.slots
            .iter()
            .filter(|s| s.used.load(Relaxed) && s.stuck.load(Relaxed))
            .count()
    }
}

/// iceoryx2 detection publisher, with the module's back-pressure policy: it waits for a reader
/// with a full queue at most [`SendPolicy::send_timeout`] per stuck episode, counts what it could
/// not deliver, and cleans up dead nodes when a reader gets stuck.
///
/// iceoryx2 0.10 connects a subscriber to a new publisher lazily, on the subscriber's next
/// `receive`; until then a full queue counts as "not connected" and a blocking send discards
/// instead of waiting. A driver that starts replaying the instant the tracker's subscriber shows
/// up therefore loses everything beyond the first queue-full (measured: 64 of 1,000 frames).
/// [`DetectionSink::connection_settle`] gives the subscriber 100 ms to connect first; the
/// cross-process test in `tests/ipc_roundtrip.rs` checks that nothing is lost after it.
pub struct IpcDetectionPublisher {
    factory: DetFactory,
    publisher: Publisher<ipc::Service, DetectionFrame, ()>,
    wake: WakeNotifier,
    name: String,
    readers: std::sync::Arc<StuckReaders>,
    reached_none: u64,
    config: Config,
}

impl IpcDetectionPublisher {
    /// The service name, for log lines.
    pub fn service_name(&self) -> &str {
        &self.name
    }
}

impl DetectionSink for IpcDetectionPublisher {
    fn send(&mut self, build: &mut dyn FnMut(&mut DetectionFrame)) -> Result<(), TransportError> {
        self.readers.begin_send();
        let sent = ipc_send(&self.publisher, &self.wake, &self.name, build);
        if self.readers.end_send() {
            // A reader was given up on: if it was killed, remove its port now so that it is
            // not waited for again (iceoryx2 would otherwise keep it until the next node
            // creation). Rare (once per stuck episode), so its allocations do not matter.
            cleanup_dead_nodes(&self.config);
        }
        if sent? == 0 {
            self.reached_none += 1;
        }
        Ok(())
    }

    fn subscribers(&self) -> usize {
        self.factory.dynamic_config().number_of_subscribers()
    }

    fn undelivered(&self) -> u64 {
        self.readers
            .undelivered
            .load(core::sync::atomic::Ordering::Relaxed)
    }

    fn given_up(&self) -> u64 {
        self.readers
            .given_up
            .load(core::sync::atomic::Ordering::Relaxed)
    }

    fn reached_none(&self) -> u64 {
        self.reached_none
    }

    fn stuck_readers(&self) -> usize {
        self.readers.stuck()
    }

    fn connection_settle(&self) -> core::time::Duration {
        core::time::Duration::from_millis(100)
    }
}

/// iceoryx2 detection subscriber.
pub struct IpcDetectionSubscriber {
    factory: DetFactory,
    subscriber: Subscriber<ipc::Service, DetectionFrame, ()>,
    name: String,
}

impl DetectionSource for IpcDetectionSubscriber {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        ipc_recv(&self.subscriber, &self.name, read)
    }

    fn is_disconnected(&self) -> bool {
        self.factory.dynamic_config().number_of_publishers() == 0
            && !self.subscriber.has_samples().unwrap_or(false)
    }
}

/// iceoryx2 track publisher.
pub struct IpcTrackPublisher {
    _factory: TrackFactory,
    publisher: Publisher<ipc::Service, TrackFrame, ()>,
    wake: WakeNotifier,
    name: String,
}

impl TrackSink for IpcTrackPublisher {
    fn send(&mut self, build: &mut dyn FnMut(&mut TrackFrame)) -> Result<(), TransportError> {
        ipc_send(&self.publisher, &self.wake, &self.name, build).map(|_| ())
    }
}

impl IpcTrackSubscriber {
    /// Whether the tracks service has a publisher (false: the tracker is gone or not yet there).
    pub fn has_publisher(&self) -> bool {
        self.factory.dynamic_config().number_of_publishers() > 0
    }
}

/// A listener on a site's wake service ([`Ipc::detection_wake`], [`Ipc::track_wake`]).
pub struct IpcWake {
    _factory: WakeFactory,
    listener: Listener<ipc::Service>,
    name: String,
}

impl Wake for IpcWake {
    fn wait(&self, timeout: core::time::Duration) -> Result<u64, TransportError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n),
            // A signal (SIGINT/SIGTERM) interrupted the wait: the caller's stop check sees it.
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
            Err(e) => Err(TransportError::Receive {
                channel: self.name.clone(),
                reason: format!("{e:?}"),
            }),
        }
    }
}

/// iceoryx2 track subscriber.
pub struct IpcTrackSubscriber {
    factory: TrackFactory,
    subscriber: Subscriber<ipc::Service, TrackFrame, ()>,
    name: String,
}

impl TrackSource for IpcTrackSubscriber {
    fn try_recv(&mut self, read: &mut dyn FnMut(&TrackFrame)) -> Result<bool, TransportError> {
        ipc_recv(&self.subscriber, &self.name, read)
    }
}

// ---------------------------------------------------------------- crossbeam

/// Sending half of an in-process detection channel.
pub struct ChannelDetectionSender {
    tx: Sender<Box<DetectionFrame>>,
    recycle: Receiver<Box<DetectionFrame>>,
    name: String,
}

/// Receiving half of an in-process detection channel.
pub struct ChannelDetectionReceiver {
    rx: Receiver<Box<DetectionFrame>>,
    recycle: Sender<Box<DetectionFrame>>,
    disconnected: bool,
}

/// A bounded in-process detection channel of `capacity` frames (back-pressure when full), with
/// `capacity + 2` frames preallocated and recycled.
pub fn channel_pair(
    name: &str,
    capacity: usize,
) -> (ChannelDetectionSender, ChannelDetectionReceiver) {
    let (tx, rx) = bounded(capacity);
    let (rtx, rrx) = bounded(capacity + 2);
    for _ in 0..capacity + 2 {
        let _ = rtx.try_send(DetectionFrame::boxed(0, 0, 0));
    }
    (
        ChannelDetectionSender {
            tx,
            recycle: rrx,
            name: name.to_owned(),
        },
        ChannelDetectionReceiver {
            rx,
            recycle: rtx,
            disconnected: false,
        },
    )
}

impl DetectionSink for ChannelDetectionSender {
    fn send(&mut self, build: &mut dyn FnMut(&mut DetectionFrame)) -> Result<(), TransportError> {
        // Waiting for a recycled frame is the back-pressure: all frames are in flight.
        let mut frame = self
            .recycle
            .recv()
            .map_err(|_| TransportError::Disconnected {
                channel: self.name.clone(),
            })?;
        // Same initial state as a loaned iceoryx2 slot.
        let f = reinit(frame.as_mut());
        build(f);
        f.stamp_publish(monotonic_ns());
        self.tx
            .send(frame)
            .map_err(|_| TransportError::Disconnected {
                channel: self.name.clone(),
            })
    }

    fn subscribers(&self) -> usize {
        // In-process wiring always connects the receiver before the sender is used.
        1
    }
}

impl DetectionSource for ChannelDetectionReceiver {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        match self.rx.try_recv() {
            Ok(frame) => {
                read(&frame);
                let _ = self.recycle.try_send(frame);
                Ok(true)
            }
            Err(crossbeam_channel::TryRecvError::Empty) => Ok(false),
            Err(crossbeam_channel::TryRecvError::Disconnected) => {
                self.disconnected = true;
                Ok(false)
            }
        }
    }

    fn is_disconnected(&self) -> bool {
        self.disconnected
    }
}

/// Sending half of an in-process track channel (drops frames when the reader is behind, like
/// the tracks service).
pub struct ChannelTrackSender {
    tx: Sender<Box<TrackFrame>>,
    recycle: Receiver<Box<TrackFrame>>,
    name: String,
}

/// Receiving half of an in-process track channel.
pub struct ChannelTrackReceiver {
    rx: Receiver<Box<TrackFrame>>,
    recycle: Sender<Box<TrackFrame>>,
}

/// A bounded in-process track channel.
pub fn track_channel_pair(
    name: &str,
    capacity: usize,
) -> (ChannelTrackSender, ChannelTrackReceiver) {
    let (tx, rx) = bounded(capacity);
    let (rtx, rrx) = bounded(capacity + 2);
    for _ in 0..capacity + 2 {
        let _ = rtx.try_send(TrackFrame::boxed(0, 0));
    }
    (
        ChannelTrackSender {
            tx,
            recycle: rrx,
            name: name.to_owned(),
        },
        ChannelTrackReceiver { rx, recycle: rtx },
    )
}

impl TrackSink for ChannelTrackSender {
    fn send(&mut self, build: &mut dyn FnMut(&mut TrackFrame)) -> Result<(), TransportError> {
        let Ok(mut frame) = self.recycle.try_recv() else {
            // Every frame is queued at a slow reader: drop this one, as the tracks service does.
            return Ok(());
        };
        let f = reinit(frame.as_mut());
        build(f);
        f.stamp_publish(monotonic_ns());
        match self.tx.try_send(frame) {
            Ok(()) | Err(TrySendError::Full(_)) => Ok(()),
            Err(TrySendError::Disconnected(_)) => Err(TransportError::Disconnected {
                channel: self.name.clone(),
            }),
        }
    }
}

impl TrackSource for ChannelTrackReceiver {
    fn try_recv(&mut self, read: &mut dyn FnMut(&TrackFrame)) -> Result<bool, TransportError> {
        match self.rx.try_recv() {
            Ok(frame) => {
                read(&frame);
                let _ = self.recycle.try_send(frame);
                Ok(true)
            }
            Err(_) => Ok(false),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_wire::Detection;

    fn shipped_config() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml")
    }

    #[test]
    fn shipped_iceoryx2_config_loads_with_the_roadfuse_prefix() {
        let path = shipped_config();
        assert_eq!(check_ipc_config_file(&path), Vec::<String>::new());
        let cfg = ipc_config(&path, None, None).expect("shipped config loads");
        assert_eq!(cfg.global.prefix.as_bytes(), b"roadfuse_");
        assert_eq!(cfg.global.root_path().as_bytes(), b"/run/roadfuse/");
        let mut expected = Config::default();
        expected.global.prefix = cfg.global.prefix;
        expected.global.set_root_path(cfg.global.root_path());
        assert_eq!(
            cfg, expected,
            "config/iceoryx2.toml: iceoryx2 defaults except the prefix and the root path"
        );
        let o =
            ipc_config(&path, Some("rf_test_"), Some(Path::new("/tmp/rf-root"))).expect("override");
        assert_eq!(o.global.prefix.as_bytes(), b"rf_test_");
        assert_eq!(o.global.root_path().as_bytes(), b"/tmp/rf-root/");
        assert!(ipc_config(Path::new("/nonexistent.toml"), None, None).is_err());
    }

    #[test]
    fn unknown_iceoryx2_keys_are_all_listed_with_file_and_key() {
        let dir = std::env::temp_dir().join(format!("rf-iox-keys-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let file = dir.join("iceoryx2.toml");
        let shipped = std::fs::read_to_string(shipped_config()).expect("shipped");
        // Three misspellings iceoryx2's own loader accepts silently, one of them a whole table,
        // plus the optional keys iceoryx2 knows but does not write by default.
        let text = shipped
            .replace(
                "prefix = \"roadfuse_\"",
                "prefix = \"roadfuse_\"\nroot_path = \"/x/\"",
            )
            .replace(
                "max-subscribers = 8",
                "max-subscribers = 8\nmax-subscriber = 9",
            )
            + "\n[defaults.event.deadline]\nsecs = 1\nnanos = 0\n\n[global.nodes]\ndirectory = \"n\"\n";
        std::fs::write(&file, &text).expect("write");
        // iceoryx2 itself loads it without a word.
        let fp = FilePath::new(file.to_str().expect("utf-8").as_bytes()).expect("path");
        assert!(
            Config::from_file(&fp).is_ok(),
            "iceoryx2 ignores unknown keys"
        );
        let problems = check_ipc_config_file(&file);
        let f = file.display().to_string();
        assert_eq!(
            problems,
            vec![
                format!(
                    "{f}: unknown key `defaults.publish-subscribe.max-subscriber` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
                ),
                format!(
                    "{f}: unknown key `global.nodes` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
                ),
                format!(
                    "{f}: unknown key `global.root_path` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
                ),
            ]
        );
        let e = ipc_config(&file, None, None)
            .expect_err("refused")
            .to_string();
        assert!(
            e.contains("global.root_path") && e.contains("global.nodes"),
            "{e}"
        );
        // A wrong type is reported too, with the file.
        std::fs::write(
            &file,
            shipped.replace("max-subscribers = 8", "max-subscribers = \"8\""),
        )
        .expect("write");
        let problems = check_ipc_config_file(&file);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(
            problems[0].starts_with(&format!("{f}: ")) && problems[0].contains("max-subscribers"),
            "{problems:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn channel_round_trip_keeps_order_and_content() {
        let (mut tx, mut rx) = channel_pair("test", 4);
        let producer = std::thread::spawn(move || {
            for i in 0..100u64 {
                tx.send(&mut |f| {
                    f.header.sequence = i;
                    f.push(Detection::at(i as f64, 0.0)).expect("room");
                })
                .expect("send");
            }
        });
        let mut got = Vec::new();
        while got.len() < 100 {
            rx.try_recv(&mut |f| {
                got.push((
                    f.header.sequence,
                    f.detections()[0].x_m,
                    f.header.publish_mono_ns,
                ))
            })
            .expect("recv");
        }
        producer.join().expect("producer");
        assert!(!rx.try_recv(&mut |_| {}).expect("recv"), "nothing left");
        for (i, (seq, x, mono)) in got.iter().enumerate() {
            assert_eq!((*seq, *x), (i as u64, i as f64));
            assert!(*mono > 0);
        }
        assert!(rx.is_disconnected());
    }
}
