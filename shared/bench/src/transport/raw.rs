//! The reference: iceoryx2 used directly. The services are opened through
//! [`roadfuse_wire::services::open_detections`], so their settings are roadfuse's; a frame is
//! `loan_uninit` + [`DetectionFrame::init_in_place`] + fill + `send`. In event mode each
//! direction also has a raw iceoryx2 event service, notified after every send. Both sides: the
//! measuring one ([`measure_raw`]) and the peer's ([`peer_raw`]).

use std::time::Duration;

use anyhow::{Context, Result, anyhow, ensure};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::WaitMode;
use roadfuse_wire::{DetectionFrame, services};

use super::frames::{check_echo, fill_echo, fill_ping};
use super::harness::{Ctx, EchoTimes, Pinger, Sample, Spin, left, linger, timed_out};
use super::peer_options::peer_config;
use super::{ECHO_SENSOR, PING_SENSOR, PeerOptions, Transport};

/// Site of the raw iceoryx2 services.
const RAW_SITE: &str = "bench-raw";
/// How long a new raw subscriber is given to connect after it shows up (as the layer's
/// `connection_settle`; iceoryx2 0.10 connects lazily).
const RAW_SETTLE: Duration = Duration::from_millis(100);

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

/// What both halves of a raw iceoryx2 direction open: the detections service of roadfuse's
/// settings and, in event mode, the direction's event service.
struct RawService {
    service: PubSubFactory,
    event: Option<EventFactory>,
    name: String,
}

impl RawService {
    fn open(node: &Node<ipc::Service>, sensor: &str, wait: WaitMode) -> Result<Self> {
        let name = services::detections_name(RAW_SITE, sensor)?;
        let service = services::open_detections(node, RAW_SITE, sensor)
            .with_context(|| format!("opening {name}"))?;
        let event = match wait {
            WaitMode::Poll => None,
            WaitMode::Event => Some(raw_event(node, sensor)?),
        };
        Ok(Self {
            service,
            event,
            name,
        })
    }
}

/// The sending half of a raw iceoryx2 direction.
pub(super) struct RawOut {
    publisher: Publisher<ipc::Service, DetectionFrame, ()>,
    notifier: Option<Notifier<ipc::Service>>,
    raw: RawService,
}

impl RawOut {
    fn open(node: &Node<ipc::Service>, sensor: &str, wait: WaitMode) -> Result<Self> {
        let raw = RawService::open(node, sensor, wait)?;
        let name = &raw.name;
        let publisher = raw
            .service
            .publisher_builder()
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .create()
            .map_err(|e| anyhow!("publisher on {name}: {e:?}"))?;
        let notifier = match &raw.event {
            None => None,
            Some(event) => Some(
                event
                    .notifier_builder()
                    .create()
                    .map_err(|e| anyhow!("notifier for {name}: {e:?}"))?,
            ),
        };
        Ok(Self {
            publisher,
            notifier,
            raw,
        })
    }

    /// Loans a slot, zeroes it in place, fills it with `build`, stamps it, sends it and (event
    /// mode) notifies.
    fn send(&self, build: impl FnOnce(&mut DetectionFrame)) -> Result<()> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| anyhow!("loaning a sample on {}: {e:?}", self.raw.name))?;
        let f = DetectionFrame::init_in_place(sample.payload_mut(), 0, 0, 0);
        build(f);
        f.header.publish_mono_ns = monotonic_ns();
        // SAFETY: `init_in_place` initialised every byte of the payload.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| anyhow!("sending on {}: {e:?}", self.raw.name))?;
        if let Some(n) = &self.notifier {
            n.notify()
                .map_err(|e| anyhow!("notifying for {}: {e:?}", self.raw.name))?;
        }
        Ok(())
    }

    fn subscribers(&self) -> usize {
        self.raw.service.dynamic_config().number_of_subscribers()
    }
}

/// The receiving half of a raw iceoryx2 direction.
pub(super) struct RawIn {
    subscriber: Subscriber<ipc::Service, DetectionFrame, ()>,
    listener: Option<Listener<ipc::Service>>,
    raw: RawService,
}

impl RawIn {
    /// Opens the listener (event mode) before the subscriber, so that no notification is missed.
    fn open(node: &Node<ipc::Service>, sensor: &str, wait: WaitMode) -> Result<Self> {
        let raw = RawService::open(node, sensor, wait)?;
        let name = &raw.name;
        let listener = match &raw.event {
            None => None,
            Some(event) => Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| anyhow!("listener for {name}: {e:?}"))?,
            ),
        };
        let subscriber = raw
            .service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("subscriber on {name}: {e:?}"))?;
        Ok(Self {
            subscriber,
            listener,
            raw,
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
                .map_err(|e| anyhow!("receiving on {}: {e:?}", self.raw.name))?;
            if let Some(sample) = sample {
                let t = monotonic_ns();
                return on(sample.payload(), t);
            }
            match &self.listener {
                None => {
                    if spin.expired(deadline_ns) {
                        return Err(timed_out(&self.raw.name, timeout_ms));
                    }
                }
                Some(l) => {
                    let Some(left) = left(deadline_ns) else {
                        return Err(timed_out(&self.raw.name, timeout_ms));
                    };
                    l.timed_wait(|_| {}, left)
                        .map_err(|e| anyhow!("waiting for {}: {e:?}", self.raw.name))?;
                }
            }
        }
    }

    /// Fails if a frame is there (nothing may arrive before the first ping).
    fn expect_nothing(&self) -> Result<()> {
        let sample = self
            .subscriber
            .receive()
            .map_err(|e| anyhow!("receiving on {}: {e:?}", self.raw.name))?;
        ensure!(
            sample.is_none(),
            "a frame arrived on {} before the first ping",
            self.raw.name
        );
        Ok(())
    }

    fn publishers(&self) -> usize {
        self.raw.service.dynamic_config().number_of_publishers()
    }
}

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

pub(super) fn measure_raw(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let mut scope = ctx.ipc_scope()?;
    let node = raw_node(&scope.cfg, "bt-raw-measure")?;
    let out = RawOut::open(&node, PING_SENSOR, wait)?;
    let inp = RawIn::open(&node, ECHO_SENSOR, wait)?;
    let mut peer = ctx.spawn_ipc_peer(Transport::Raw, wait, frames, &scope)?;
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
    ctx.warn_left(&mut scope);
    Ok(samples)
}

pub(super) fn peer_raw(args: &PeerOptions) -> Result<()> {
    let cfg = peer_config(args)?;
    let timeout_ns = args.timeout_ms as i64 * 1_000_000;
    let node = raw_node(&cfg, "bt-raw-peer")?;
    let out = RawOut::open(&node, ECHO_SENSOR, args.wait)?;
    let deadline = monotonic_ns() + timeout_ns;
    while out.subscribers() == 0 {
        ensure!(
            monotonic_ns() < deadline,
            "no subscriber on {} within --timeout-ms",
            out.raw.name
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
