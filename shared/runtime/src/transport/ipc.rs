//! The iceoryx2 implementation of the transport traits: the node of a process ([`Ipc`],
//! [`open_node`]), the detection and track publishers and subscribers, the wake service
//! ([`IpcWake`]) and the shared-memory housekeeping ([`cleanup_dead_nodes`],
//! [`remove_prefix_files`]). The detection publishers' back-pressure handler is in
//! `send_policy.rs`.

use std::path::Path;

use iceoryx2::port::BackpressureInfo;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use roadfuse_wire::{DetectionFrame, TrackFrame, services};

use super::send_policy::{SendPolicy, StuckReaders};
use super::{
    DetectionSink, DetectionSource, TrackSink, TrackSource, TransportError, Wake, WireFrame,
};
use crate::clock::monotonic_ns;
use crate::secure;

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
        let tap_name =
            services::tap_name(&self.site, sensor).map_err(|e| setup("service name", e))?;
        let tap_factory =
            services::open_tap(&self.node, &self.site, sensor).map_err(|e| setup(&tap_name, e))?;
        let tap = tap_factory
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| setup(format!("publisher on {tap_name}"), e))?;
        Ok(IpcDetectionPublisher {
            factory,
            publisher,
            wake,
            name,
            readers,
            reached_none: 0,
            config: self.node.config().clone(),
            tap: Tap {
                factory: tap_factory,
                publisher: tap,
                name: tap_name,
                sent: 0,
                failed: 0,
            },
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
        IpcDetectionSubscriber::on(factory, name)
    }

    /// A subscriber on a sensor's tap (`roadfuse/<site>/sensors/<sensor>/tap`): the copy of its
    /// detection frames for observers (recorder, viewer). The tap's queue overflows, so this
    /// reader can never stall the driver; frames it did not read in time are replaced, and show
    /// as gaps in `header.sequence`.
    pub fn detection_tap_subscriber(
        &self,
        sensor: &str,
    ) -> Result<IpcDetectionSubscriber, TransportError> {
        let name = services::tap_name(&self.site, sensor).map_err(|e| setup("service name", e))?;
        let factory =
            services::open_tap(&self.node, &self.site, sensor).map_err(|e| setup(&name, e))?;
        IpcDetectionSubscriber::on(factory, name)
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
    ipc_send_then(publisher, wake, name, build, &mut |_| {})
}

/// [`ipc_send`], with `before_send` given the finished frame (stamped) just before it is sent.
fn ipc_send_then<T: WireFrame>(
    publisher: &Publisher<ipc::Service, T, ()>,
    wake: &WakeNotifier,
    name: &str,
    build: &mut dyn FnMut(&mut T),
    before_send: &mut dyn FnMut(&T),
) -> Result<usize, TransportError> {
    let send_err = |e: &dyn core::fmt::Debug| TransportError::Send {
        channel: name.to_owned(),
        reason: format!("{e:?}"),
    };
    let mut sample = publisher.loan_uninit().map_err(|e| send_err(&e))?;
    let frame = T::init_zeroed(sample.payload_mut());
    build(frame);
    frame.stamp_publish(monotonic_ns());
    before_send(frame);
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

type DetFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    DetectionFrame,
    (),
>;
type WakeFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
type TrackFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, TrackFrame, ()>;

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
    tap: Tap,
}

/// The publisher of a sensor's tap service ([`services::TAP`]): a copy of each frame, sent only
/// while an observer is attached, into queues that overflow.
struct Tap {
    factory: DetFactory,
    publisher: Publisher<ipc::Service, DetectionFrame, ()>,
    name: String,
    sent: u64,
    failed: u64,
}

impl Tap {
    /// Sends a copy of `frame` if any observer is attached (one shared-memory read otherwise).
    /// A failure is counted, never returned: observers must not be able to fail a driver.
    fn copy(&mut self, frame: &DetectionFrame) {
        if self.factory.dynamic_config().number_of_subscribers() == 0 {
            return;
        }
        let Ok(mut sample) = self.publisher.loan_uninit() else {
            self.failed += 1;
            return;
        };
        // SAFETY: `frame` is a valid, initialised `DetectionFrame` and the slot is a distinct
        // allocation of the same type, so the two cannot overlap; after the copy every byte of
        // the slot is initialised (the type is plain old data: integers and floats only).
        let sample = unsafe {
            sample
                .payload_mut()
                .as_mut_ptr()
                .copy_from_nonoverlapping(frame, 1);
            sample.assume_init()
        };
        match sample.send() {
            Ok(_) => self.sent += 1,
            Err(_) => self.failed += 1,
        }
    }
}

impl IpcDetectionPublisher {
    /// The service name, for log lines.
    pub fn service_name(&self) -> &str {
        &self.name
    }

    /// Frames copied to the sensor's tap for observers.
    pub fn tapped(&self) -> u64 {
        self.tap.sent
    }

    /// Frames the tap could not take (loan or send refused; the detections service is not
    /// affected).
    pub fn tap_failed(&self) -> u64 {
        self.tap.failed
    }

    /// The tap's service name.
    pub fn tap_name(&self) -> &str {
        &self.tap.name
    }
}

impl DetectionSink for IpcDetectionPublisher {
    fn send(&mut self, build: &mut dyn FnMut(&mut DetectionFrame)) -> Result<(), TransportError> {
        self.readers.begin_send();
        let tap = &mut self.tap;
        let sent = ipc_send_then(&self.publisher, &self.wake, &self.name, build, &mut |f| {
            tap.copy(f)
        });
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

impl IpcDetectionSubscriber {
    /// A subscriber on the opened service `name`.
    fn on(factory: DetFactory, name: String) -> Result<Self, TransportError> {
        let subscriber = factory
            .subscriber_builder()
            .create()
            .map_err(|e| setup(format!("subscriber on {name}"), e))?;
        Ok(Self {
            factory,
            subscriber,
            name,
        })
    }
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
