//! Two threads of one process. Busy-poll runs over
//! [`channel_pair`], roadfuse's in-process path, with the layer's pinger and answer loop; its
//! receiver can only `try_recv`, so event mode runs over bounded crossbeam channels of recycled
//! boxed frames (the same scheme) with a blocking `recv_timeout` ([`BlockingTx`], [`BlockingRx`]).

use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, bounded};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{WaitMode, channel_pair};
use roadfuse_wire::DetectionFrame;

use super::frames::{check_echo, fill_echo, fill_ping, zero_frame};
use super::harness::{Ctx, EchoTimes, Pinger, Sample, left, timed_out};
use super::layer::{LayerPinger, layer_serve};

/// Capacity of the in-process channels (one frame is in flight at a time).
const CHANNEL_CAPACITY: usize = 4;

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

pub(super) fn measure_crossbeam(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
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
