//! Time for latency measurement and real-time pacing (DESIGN §3). Sample time never comes from
//! here: filtering uses the samples' own stamps. Wall time is CLOCK_MONOTONIC in nanoseconds,
//! which Linux keeps system-wide, so a publish stamp taken in one process and a receive stamp
//! taken in another compare directly.

use std::sync::atomic::{AtomicI64, Ordering};

/// A source of monotonic nanoseconds.
pub trait Clock: Send + Sync {
    /// Monotonic now, ns.
    fn now_ns(&self) -> i64;
}

/// CLOCK_MONOTONIC.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

/// CLOCK_MONOTONIC now, ns.
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC is always available on Linux.
    unsafe {
        libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
    }
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

impl Clock for MonotonicClock {
    fn now_ns(&self) -> i64 {
        monotonic_ns()
    }
}

/// A clock that moves only when told to (tests).
#[derive(Debug, Default)]
pub struct SimClock(AtomicI64);

impl SimClock {
    /// Starts at `t_ns`.
    pub fn new(t_ns: i64) -> Self {
        Self(AtomicI64::new(t_ns))
    }

    /// Sets the time.
    pub fn set(&self, t_ns: i64) {
        self.0.store(t_ns, Ordering::SeqCst);
    }

    /// Advances the time.
    pub fn advance(&self, dt_ns: i64) {
        self.0.fetch_add(dt_ns, Ordering::SeqCst);
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> i64 {
        self.0.load(Ordering::SeqCst)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_moves_forward() {
        let a = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(2));
        let b = monotonic_ns();
        assert!(b - a >= 2_000_000, "{a} {b}");
    }

    #[test]
    fn sim_clock_moves_when_told() {
        let c = SimClock::new(5);
        assert_eq!(c.now_ns(), 5);
        c.advance(10);
        assert_eq!(c.now_ns(), 15);
        c.set(3);
        assert_eq!(c.now_ns(), 3);
    }
}
