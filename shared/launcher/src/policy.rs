//! The restart policy of a child: when it is started again, after what back-off
//! (`initial_backoff · 2^n`, at most `max_backoff`, `n` the restarts within the window), and when
//! it is given up.

use std::time::Duration;

/// When a child that exited is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Never: the child runs once.
    Never,
    /// When it exited with a non-zero status or was killed by a signal.
    OnFailure,
    /// Whenever it exits (a service that must always run).
    Always,
}

/// A child's restart policy: when, how soon, and how often.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// When to restart.
    pub restart: Restart,
    /// Delay before the first restart within a window.
    pub initial_backoff: Duration,
    /// Longest delay.
    pub max_backoff: Duration,
    /// Most restarts within `window`; one more failure and the child is given up.
    pub max_restarts: u32,
    /// The window the restarts are counted in.
    pub window: Duration,
}

impl RestartPolicy {
    /// Runs once, never restarted (a batch job).
    pub fn never() -> Self {
        Self {
            restart: Restart::Never,
            ..Self::always()
        }
    }

    /// Restarted whenever it exits: 100 ms back-off doubling up to 10 s, at most 10 restarts
    /// within 60 s.
    pub fn always() -> Self {
        Self {
            restart: Restart::Always,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(10),
            max_restarts: 10,
            window: Duration::from_secs(60),
        }
    }

    /// Restarted when it fails, with the back-off and limit of [`Self::always`].
    pub fn on_failure() -> Self {
        Self {
            restart: Restart::OnFailure,
            ..Self::always()
        }
    }

    /// The delay before a restart when `recent` restarts happened within the window.
    pub fn backoff(&self, recent: u32) -> Duration {
        let factor = 1u32.checked_shl(recent.min(31)).unwrap_or(u32::MAX);
        self.initial_backoff
            .checked_mul(factor)
            .unwrap_or(self.max_backoff)
            .min(self.max_backoff)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_the_maximum() {
        let p = RestartPolicy {
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(700),
            ..RestartPolicy::always()
        };
        let ms: Vec<u128> = (0..6).map(|n| p.backoff(n).as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 700, 700, 700]);
        assert_eq!(p.backoff(200), Duration::from_millis(700), "no overflow");
    }
}
