//! Sample time for a driver: what "now" is when a heartbeat is stamped, and how a driver that
//! generates its own frames waits for the next one ([`SampleClock`]).
//!
//! - [`LiveClock`] (live): sample time runs with CLOCK_MONOTONIC from an anchor, `speed` × real
//!   time. `roadfuse serve` gives every process of a deployment the same anchor
//!   (`--anchor-mono-ns`, `--anchor-stamp-ns`), so that a restarted driver continues on the same
//!   time base; a driver started on its own anchors at the wall clock ([`LiveClock::now`]).
//! - [`ReplayClock`] (replay): no pacing; "now" is the newest sample time the driver waited for,
//!   so a replayed or simulated sensor runs as fast as the tracker takes its frames and its
//!   heartbeats are stamped on its own frame grid.

use std::cell::Cell;
use std::time::Duration;

use roadfuse_runtime::clock::monotonic_ns;

pub use roadfuse_pipeline::synth::LiveClock;

/// Longest single sleep of a waiting driver, so that it sees a stop request soon.
const MAX_SLEEP_NS: i64 = 20_000_000;

/// A driver's sample time.
pub trait SampleClock {
    /// Sample time now, ns (the common time base of the frames' stamps).
    fn now_ns(&self) -> i64;
    /// Waits until sample time `stamp_ns` is due, checking `stop()` at least every 20 ms of wall
    /// time. Returns whether it is due (false: stopped first).
    fn wait_until(&self, stamp_ns: i64, stop: &dyn Fn() -> bool) -> bool;
    /// A frame stamped `stamp_ns` was published (a replay clock moves to it; a live clock
    /// ignores it).
    fn observe(&self, _stamp_ns: i64) {}
}

impl SampleClock for LiveClock {
    fn now_ns(&self) -> i64 {
        self.stamp_at(monotonic_ns())
    }

    fn wait_until(&self, stamp_ns: i64, stop: &dyn Fn() -> bool) -> bool {
        let due = self.mono_at(stamp_ns);
        loop {
            if stop() {
                return false;
            }
            let left = due - monotonic_ns();
            if left <= 0 {
                return true;
            }
            std::thread::sleep(Duration::from_nanos(left.min(MAX_SLEEP_NS) as u64));
        }
    }
}

/// Replay time: never waits; now is the newest sample time waited for (or set).
#[derive(Debug, Default)]
pub struct ReplayClock {
    now_ns: Cell<i64>,
}

impl ReplayClock {
    /// A replay clock at sample time `start_ns`.
    pub fn new(start_ns: i64) -> Self {
        Self {
            now_ns: Cell::new(start_ns),
        }
    }

    /// Moves the clock to `stamp_ns` (never backwards).
    pub fn advance_to(&self, stamp_ns: i64) {
        self.now_ns.set(self.now_ns.get().max(stamp_ns));
    }
}

impl SampleClock for ReplayClock {
    fn now_ns(&self) -> i64 {
        self.now_ns.get()
    }

    fn wait_until(&self, stamp_ns: i64, stop: &dyn Fn() -> bool) -> bool {
        if stop() {
            return false;
        }
        self.advance_to(stamp_ns);
        true
    }

    fn observe(&self, stamp_ns: i64) {
        self.advance_to(stamp_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replay_time_follows_the_waits_and_never_goes_back() {
        let c = ReplayClock::new(5);
        assert_eq!(c.now_ns(), 5);
        assert!(c.wait_until(100, &|| false));
        assert_eq!(c.now_ns(), 100);
        assert!(c.wait_until(50, &|| false));
        assert_eq!(c.now_ns(), 100, "not backwards");
        assert!(!c.wait_until(200, &|| true), "stopped");
        assert_eq!(c.now_ns(), 100);
    }

    #[test]
    fn live_time_is_due_at_once_for_the_past_and_stops_when_asked() {
        let c = LiveClock {
            anchor_mono_ns: monotonic_ns(),
            anchor_stamp_ns: 1_000_000_000_000,
            speed: 1.0,
        };
        assert!(c.now_ns() >= 1_000_000_000_000);
        assert!(c.wait_until(1_000_000_000_000, &|| false), "already due");
        // An hour ahead: only a stop request ends the wait.
        assert!(!c.wait_until(1_000_000_000_000 + 3_600_000_000_000, &|| true));
    }
}
