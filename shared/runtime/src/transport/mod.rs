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
//! Files: this one holds the traits, the errors and the wait mode; `ipc_config.rs` loads and
//! checks the iceoryx2 configuration; `ipc.rs` is the iceoryx2 implementation (node, ports,
//! wake service, shared-memory housekeeping); `send_policy.rs` is the detection publishers'
//! back-pressure policy and delivery counters; `channel.rs` is the crossbeam implementation.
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
//!
//! **Observers** (the recorder, the viewer) do not read the detections service: every detection
//! publisher also copies each frame, while an observer is attached, to the sensor's *tap*
//! (`roadfuse/<site>/sensors/<sensor>/tap`, [`roadfuse_wire::services::TAP`]), whose queues
//! overflow. An observer that is slow, stopped or dead therefore costs a driver one 8 KiB copy
//! per frame and never a wait, and the tracker's back-pressure is untouched
//! ([`Ipc::detection_tap_subscriber`]). Observers read tracks from the tracks service, which
//! overflows already.

use iceoryx2::prelude::ZeroCopySend;
use roadfuse_wire::{DetectionFrame, TrackFrame};
use thiserror::Error;

use crate::clock::monotonic_ns;

mod channel;
mod ipc;
mod ipc_config;
mod send_policy;

pub use channel::{
    ChannelDetectionReceiver, ChannelDetectionSender, ChannelTrackReceiver, ChannelTrackSender,
    channel_pair, track_channel_pair,
};
pub use ipc::{
    Ipc, IpcDetectionPublisher, IpcDetectionSubscriber, IpcTrackPublisher, IpcTrackSubscriber,
    IpcWake, cleanup_dead_nodes, open_node, remove_prefix_files,
};
pub use ipc_config::{check_ipc_config_file, ipc_config, ipc_default_config};
pub use send_policy::SendPolicy;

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

/// Re-initialises a recycled boxed frame to the state of a freshly loaned slot.
fn reinit<T: WireFrame>(frame: &mut T) -> &mut T {
    // SAFETY: a `&mut T` is a valid `&mut MaybeUninit<T>`; `init_zeroed` writes only valid
    // values (zero bytes, then the header).
    let slot: &mut core::mem::MaybeUninit<T> = unsafe { &mut *(frame as *mut T).cast() };
    T::init_zeroed(slot)
}
