//! roadfuse's own layer over iceoryx2 ([`Ipc`], its detection publisher and subscriber, and in
//! event mode the site's [`IpcWake`]), measured through roadfuse's transport traits
//! ([`DetectionSink`], [`DetectionSource`], [`Wake`]) — the same traits the in-process
//! [`channel_pair`](roadfuse_runtime::transport::channel_pair) implements, so the busy-poll
//! crossbeam row reuses [`LayerPinger`] and [`layer_serve`]. There is one wake service per site,
//! so the ping direction uses the site `bench-ping` and the echo direction `bench-echo`: no
//! process wakes on its own notifications.

use std::time::Duration;

use anyhow::{Context, Result, anyhow, ensure};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{DetectionSink, DetectionSource, Ipc, IpcWake, WaitMode, Wake};
use roadfuse_wire::DetectionFrame;

use super::frames::{check_echo, fill_echo, fill_ping};
use super::harness::{Ctx, EchoTimes, Pinger, Sample, Spin, left, linger, timed_out};
use super::peer_options::peer_config;
use super::{ECHO_SENSOR, PING_SENSOR, PeerOptions, Transport};

/// Site of the roadfuse-layer ping direction (its own wake service).
const PING_SITE: &str = "bench-ping";
/// Site of the roadfuse-layer echo direction (its own wake service).
const ECHO_SITE: &str = "bench-echo";

/// Waits for a frame on a roadfuse [`DetectionSource`] (busy-poll without `wake`, else blocking on
/// it and then draining) and calls `on` with it and the receive time.
pub(super) fn layer_recv<R>(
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
pub(super) struct LayerPinger<'a> {
    pub(super) sink: &'a mut dyn DetectionSink,
    pub(super) source: &'a mut dyn DetectionSource,
    pub(super) wake: Option<&'a dyn Wake>,
    pub(super) n: usize,
    pub(super) timeout_ms: u64,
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
pub(super) fn layer_serve(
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

pub(super) fn measure_layer(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let mut scope = ctx.ipc_scope()?;
    let ping_node = Ipc::new(&scope.cfg, "bt-layer-ping", PING_SITE)?;
    let mut publisher = ping_node.detection_publisher(PING_SENSOR)?;
    let echo_node = Ipc::new(&scope.cfg, "bt-layer-echo", ECHO_SITE)?;
    let wake: Option<IpcWake> = match wait {
        WaitMode::Poll => None,
        WaitMode::Event => Some(echo_node.detection_wake()?),
    };
    let mut subscriber = echo_node.detection_subscriber(ECHO_SENSOR)?;
    let mut peer = ctx.spawn_ipc_peer(Transport::Roadfuse, wait, frames, &scope)?;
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
    ctx.warn_left(&mut scope);
    Ok(samples)
}

pub(super) fn peer_layer(args: &PeerOptions) -> Result<()> {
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
