//! The back-pressure policy of the iceoryx2 detection publishers (see the module's
//! "Back-pressure policy"): [`SendPolicy`], the send timeout per reader, and the handler's
//! table of stuck readers with the delivery counters (undelivered frames, given-up episodes),
//! fixed size and atomics only, so that the handler allocates nothing.

use iceoryx2::port::{BackpressureAction, BackpressureInfo};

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
pub(super) struct StuckReaders {
    timeout: core::time::Duration,
    /// Incremented by every send; a slot not seen by the handler during a send had room.
    epoch: core::sync::atomic::AtomicU64,
    slots: [StuckSlot; STUCK_SLOTS],
    pub(super) undelivered: core::sync::atomic::AtomicU64,
    pub(super) given_up: core::sync::atomic::AtomicU64,
    /// A reader became stuck during the current send (consumed by the publisher).
    newly_stuck: core::sync::atomic::AtomicBool,
}

impl StuckReaders {
    pub(super) fn new(policy: SendPolicy) -> Self {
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
    pub(super) fn on_full(&self, info: &BackpressureInfo) -> BackpressureAction {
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
    pub(super) fn begin_send(&self) {
        self.epoch
            .fetch_add(1, core::sync::atomic::Ordering::Relaxed);
    }

    /// After a send: readers the handler did not see had room (or are gone) and are
    /// forgotten; returns whether a reader became stuck during the send.
    pub(super) fn end_send(&self) -> bool {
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

    pub(super) fn stuck(&self) -> usize {
        use core::sync::atomic::Ordering::Relaxed;
        self.slots
            .iter()
            .filter(|s| s.used.load(Relaxed) && s.stuck.load(Relaxed))
            .count()
    }
}
