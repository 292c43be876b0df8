//! The measurement harness of the transport benchmark, shared by every transport: the ping loop
//! ([`Ctx::harness`]: `t0` just before the send, one-way = the peer's receive time − `t0`,
//! round trip = the echo in hand − `t0`), the busy-poll and deadline helpers, the interrupt check
//! (iceoryx2's signal capture and the caller's stop hook), a measurement's own iceoryx2 prefix and
//! root ([`IpcScope`]) and the peer process guard ([`PeerGuard`], killed and reaped on drop).

use std::cell::{Cell, RefCell};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail, ensure};
use iceoryx2::prelude::*;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{WaitMode, cleanup_dead_nodes, ipc_config, remove_prefix_files};

use super::{INTERRUPT_CHECK_NS, Progress, SPINS_PER_CLOCK_CHECK, Transport};

pub(super) fn timed_out(what: &str, timeout_ms: u64) -> anyhow::Error {
    anyhow!("nothing arrived on {what} within {timeout_ms} ms (--timeout-ms)")
}

pub(super) fn left(deadline_ns: i64) -> Option<Duration> {
    let left = deadline_ns - monotonic_ns();
    (left > 0).then(|| Duration::from_nanos(left as u64))
}

/// Busy-poll bookkeeping: spin, and look at the clock every [`SPINS_PER_CLOCK_CHECK`] spins.
pub(super) struct Spin {
    pub(super) n: u32,
}

impl Spin {
    /// Spins once; `true` every [`SPINS_PER_CLOCK_CHECK`] spins (time for the slower checks).
    #[inline]
    pub(super) fn tick(&mut self) -> bool {
        std::hint::spin_loop();
        self.n = self.n.wrapping_add(1);
        self.n.is_multiple_of(SPINS_PER_CLOCK_CHECK)
    }

    /// Spins once; `true` when the deadline passed.
    #[inline]
    pub(super) fn expired(&mut self, deadline_ns: i64) -> bool {
        self.tick() && monotonic_ns() > deadline_ns
    }
}

/// Looks for SIGINT/SIGTERM. iceoryx2 catches both once any of its nodes or services exists, so a
/// process-local iceoryx2 node (no shared memory) asks it; at most every 20 ms.
pub(super) struct Interrupt<'a> {
    pub(super) node: Node<local::Service>,
    /// The caller's stop hook, asked as often as the signal capture.
    pub(super) stop: &'a dyn Fn() -> bool,
    pub(super) next_check_ns: Cell<i64>,
    pub(super) raised: Cell<bool>,
}

impl<'a> Interrupt<'a> {
    pub(super) fn new(cfg: &Config, stop: &'a dyn Fn() -> bool) -> Result<Self> {
        let node = NodeBuilder::new()
            .config(cfg)
            .create::<local::Service>()
            .map_err(|e| anyhow!("creating the process-local iceoryx2 node: {e:?}"))?;
        let me = Self {
            node,
            stop,
            next_check_ns: Cell::new(i64::MIN),
            raised: Cell::new(false),
        };
        me.check()?; // installs iceoryx2's signal capture now, before any measurement
        Ok(me)
    }

    pub(super) fn check(&self) -> Result<()> {
        let now = monotonic_ns();
        if now >= self.next_check_ns.get() {
            self.next_check_ns.set(now + INTERRUPT_CHECK_NS);
            if self.node.wait(Duration::ZERO).is_err() || (self.stop)() {
                self.raised.set(true);
            }
        }
        ensure!(!self.raised.get(), "interrupted (SIGINT or SIGTERM)");
        Ok(())
    }
}

/// The measuring side of one transport.
pub(super) trait Pinger {
    /// Sends ping `seq`.
    fn ping(&mut self, seq: u64) -> Result<()>;
    /// Waits for the echo of ping `seq`, checks it, and returns when it was received.
    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes>;
}

/// The two times an echo gives.
pub(super) struct EchoTimes {
    /// When the peer had the ping (the echo's `stamp_ns`).
    pub(super) peer_recv_ns: i64,
    /// When this side had the echo.
    pub(super) recv_ns: i64,
}

/// One measured frame.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sample {
    pub(super) one_way_ns: i64,
    pub(super) round_trip_ns: i64,
}

/// What every measurement shares.
pub(super) struct Ctx<'a> {
    pub(super) exe: PathBuf,
    pub(super) cfg_path: PathBuf,
    pub(super) detections: usize,
    pub(super) warmup: u64,
    pub(super) gap: Duration,
    pub(super) timeout_ms: u64,
    pub(super) interrupt: Interrupt<'a>,
    /// The caller's progress hook (warnings about files left behind).
    pub(super) progress: RefCell<&'a mut dyn FnMut(Progress<'_>)>,
    pub(super) pid: u32,
    pub(super) counter: Cell<u32>,
    pub(super) prefixes: RefCell<Vec<String>>,
    pub(super) roots: RefCell<Vec<PathBuf>>,
    /// `--fault-drop-ping`, handed to the first raw peer only.
    pub(super) drop_ping: Cell<Option<u64>>,
}

impl Ctx<'_> {
    pub(super) fn timeout_ns(&self) -> i64 {
        self.timeout_ms as i64 * 1_000_000
    }

    pub(super) fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// A fresh iceoryx2 prefix and root folder, removed when the scope drops.
    pub(super) fn ipc_scope(&self) -> Result<IpcScope> {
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
    pub(super) fn spawn_peer(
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

    /// Starts the peer of an iceoryx2 transport in `scope`, to answer the warm-up and `frames`
    /// measured pings.
    pub(super) fn spawn_ipc_peer(
        &self,
        transport: Transport,
        wait: WaitMode,
        frames: u64,
        scope: &IpcScope,
    ) -> Result<PeerGuard> {
        self.spawn_peer(transport, wait, self.warmup + frames, Some(scope), None)
    }

    /// Polls `ready` every millisecond until it holds; fails on timeout, interrupt or a peer that
    /// exited.
    pub(super) fn await_peer(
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

    /// Cleans up a measurement's iceoryx2 scope and reports files that were left.
    pub(super) fn warn_left(&self, scope: &mut IpcScope) {
        let left = scope.cleanup();
        if !left.is_empty() {
            (self.progress.borrow_mut())(Progress::LeftFiles {
                count: left.len(),
                prefix: &scope.prefix,
            });
        }
    }

    /// Runs `warmup + frames` pings and keeps the last `frames`.
    pub(super) fn harness(&self, p: &mut dyn Pinger, frames: u64) -> Result<Vec<Sample>> {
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
pub(super) struct IpcScope {
    pub(super) prefix: String,
    pub(super) root: PathBuf,
    pub(super) cfg: Config,
    pub(super) done: bool,
}

impl IpcScope {
    /// Removes dead-node resources, every `/dev/shm` file of the prefix and the root folder.
    /// Returns the files that were left besides iceoryx2's per-prefix management segment.
    pub(super) fn cleanup(&mut self) -> Vec<String> {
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
pub(super) struct PeerGuard {
    pub(super) child: Option<Child>,
    pub(super) what: String,
}

impl PeerGuard {
    /// Fails if the peer has exited.
    pub(super) fn ensure_running(&mut self) -> Result<()> {
        if let Some(c) = self.child.as_mut()
            && let Some(status) = c.try_wait().context("polling the peer process")?
        {
            self.child = None;
            bail!("{} exited early with {status}", self.what);
        }
        Ok(())
    }

    /// Waits up to `timeout` for a clean exit.
    pub(super) fn finish(&mut self, timeout: Duration) -> Result<()> {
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
    pub(super) fn kill(&mut self) -> Option<ExitStatus> {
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
    pub(super) fn conclude<T>(&mut self, result: Result<T>, timeout: Duration) -> Result<T> {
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

pub(super) fn linger(timeout: Duration, done: &mut dyn FnMut() -> bool) {
    let deadline = monotonic_ns() + timeout.as_nanos() as i64;
    while !done() && monotonic_ns() < deadline {
        std::thread::sleep(Duration::from_millis(1));
    }
}
