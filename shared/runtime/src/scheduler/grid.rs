//! The step grid and the firing rule of the [`Scheduler`] (the module's contract): `t_0` on the
//! Δ grid ([`ceil_grid`]), `t_k`, the real-time wall anchor and deadlines, the watermark
//! frontier of the live sensors, when a step is due, skipping a run of idle steps in O(1),
//! and restarting the grid for a time base that went back ([`Scheduler::rebase`]).

#[cfg(doc)]
use super::SchedulerStats;
use super::{Mode, Scheduler, Trigger};

/// The real-time wall anchor: the first frame received.
#[derive(Debug, Clone, Copy)]
pub(super) struct Anchor {
    pub(super) stamp_ns: i64,
    pub(super) mono_ns: i64,
}

/// The smallest multiple of `step_ns` (> 0) that is ≥ `stamp_ns`, saturated to `i64`.
pub(super) fn ceil_grid(stamp_ns: i64, step_ns: i64) -> i64 {
    let (s, d) = (i128::from(stamp_ns), i128::from(step_ns));
    let c = -((-s).div_euclid(d)) * d;
    i64::try_from(c).unwrap_or(i64::MAX)
}

impl Scheduler {
    pub(super) fn set_t0(&mut self, t0_ns: i64) {
        self.t0_ns = Some(t0_ns);
        self.closed_ns = Some(t0_ns.saturating_sub(self.cfg.step_ns));
    }

    /// `t_k`, saturated to `i64`.
    pub(super) fn t_of(&self, k: u64) -> i64 {
        let t0 = i128::from(self.t0_ns.unwrap_or(0));
        let t = t0 + i128::from(k) * i128::from(self.cfg.step_ns);
        i64::try_from(t).unwrap_or(i64::MAX)
    }

    /// Deadline of step `k` in real-time mode, once anchored.
    pub(super) fn deadline(&self, k: u64) -> Option<i64> {
        let Mode::RealTime { speed, slack_ns } = self.cfg.mode else {
            return None;
        };
        let anchor = self.anchor?;
        self.t0_ns?;
        let ahead_ns = (i128::from(self.t_of(k)) - i128::from(anchor.stamp_ns)) as f64 / speed;
        // `as` saturates a float outside the i64 range.
        Some(
            anchor
                .mono_ns
                .saturating_add(ahead_ns.round() as i64)
                .saturating_add(slack_ns),
        )
    }

    /// Wall time (CLOCK_MONOTONIC, ns) at which the next step fires by deadline in real-time
    /// mode, for the caller to sleep until; `None` in replay, before the first frame, and once
    /// done.
    pub fn next_deadline_mono_ns(&self) -> Option<i64> {
        if self.is_done() {
            return None;
        }
        self.deadline(self.next_k)
    }

    /// Replay: fixes `t_0` once every live sensor has a first stamp or has ended.
    pub(super) fn fix_t0_replay(&mut self) {
        if self.t0_ns.is_some() {
            return;
        }
        let ready = self
            .sensors
            .iter()
            .all(|s| s.eos || s.absent || s.first_stamp_ns.is_some());
        if !ready {
            return;
        }
        if let Some(first) = self.sensors.iter().filter_map(|s| s.first_stamp_ns).min() {
            self.set_t0(ceil_grid(first, self.cfg.step_ns));
        }
    }

    /// The newest sample time every live sensor vouches for; `None` when no sensor is live.
    pub(super) fn frontier(&self) -> Option<i64> {
        let p = self.cfg.max_pending_per_sensor;
        let mut frontier: Option<i64> = None;
        for s in &self.sensors {
            if s.eos || s.absent {
                continue;
            }
            let reach = if s.pending >= p {
                // Full: it cannot deliver more before a step fires, so it blocks nothing
                // beyond the window of its newest frame.
                s.watermark_ns
                    .map_or(i64::MIN, |w| ceil_grid(w, self.cfg.step_ns))
            } else {
                s.watermark_ns.unwrap_or(i64::MIN)
            };
            frontier = Some(frontier.map_or(reach, |f| f.min(reach)));
        }
        frontier
    }

    /// Eager firing: the end of the window of the newest stamp any sensor has sent (every step
    /// up to it has a frame of its window, or a later one, from some sensor; a sensor that has
    /// ended or gone absent since counts too: its frames are in); `None` without eager firing
    /// or a watermark.
    pub(super) fn eager_frontier(&self) -> Option<i64> {
        if !self.cfg.eager {
            return None;
        }
        self.sensors
            .iter()
            .filter_map(|s| s.watermark_ns)
            .max()
            .map(|w| ceil_grid(w, self.cfg.step_ns))
    }

    /// Why step `k` at `t_k` is due now, if it is.
    pub(super) fn due(&self, t_k: i64, now_mono_ns: i64, deadline_ok: bool) -> Option<Trigger> {
        match self.frontier() {
            Some(f) if t_k <= f => return Some(Trigger::Watermark),
            None if self.sensors.iter().any(|s| s.pending > 0) => {
                return Some(Trigger::EndOfStream);
            }
            _ => {}
        }
        if self.eager_frontier().is_some_and(|f| t_k <= f) {
            return Some(Trigger::Arrival);
        }
        if !deadline_ok {
            return None;
        }
        let deadline = self.deadline(self.next_k)?;
        (now_mono_ns >= deadline).then_some(Trigger::Deadline)
    }

    /// The index of the last step due at `now_mono_ns` (by watermark, end of stream, or, when
    /// `deadline_ok`, deadline), `u64::MAX` when every step up to the pending frames is due
    /// (end of stream), `None` when none is.
    pub(super) fn due_horizon(&self, now_mono_ns: i64, deadline_ok: bool) -> Option<u64> {
        let t0 = i128::from(self.t0_ns?);
        let d = i128::from(self.cfg.step_ns);
        let k_of = |t: i128| -> Option<u64> {
            // Largest k with t0 + k·Δ ≤ t.
            (t >= t0).then(|| u64::try_from((t - t0).div_euclid(d)).unwrap_or(u64::MAX))
        };
        let mut horizon = match self.frontier() {
            Some(f) => k_of(i128::from(f)),
            None if self.sensors.iter().any(|s| s.pending > 0) => return Some(u64::MAX),
            None => None,
        };
        if let Some(k) = self.eager_frontier().and_then(|f| k_of(i128::from(f))) {
            horizon = Some(horizon.map_or(k, |h| h.max(k)));
        }
        if deadline_ok
            && let (Mode::RealTime { speed, slack_ns }, Some(a)) = (self.cfg.mode, self.anchor)
        {
            // Invert deadline(k) ≤ now, then correct the float rounding on the exact test.
            let ahead = (now_mono_ns as f64 - slack_ns as f64 - a.mono_ns as f64) * speed;
            if ahead.is_finite() {
                let t_max = i128::from(a.stamp_ns) + ahead.floor() as i128;
                if let Some(mut k) = k_of(t_max.clamp(i128::from(i64::MIN), i128::from(i64::MAX))) {
                    for _ in 0..4 {
                        if self
                            .deadline(k.saturating_add(1))
                            .is_some_and(|t| t <= now_mono_ns)
                        {
                            k = k.saturating_add(1);
                        }
                    }
                    let mut ok = true;
                    while self.deadline(k).is_some_and(|t| t > now_mono_ns) {
                        if k == 0 {
                            ok = false;
                            break;
                        }
                        k -= 1;
                    }
                    if ok && self.deadline(k).is_some() {
                        horizon = Some(horizon.map_or(k, |h| h.max(k)));
                    }
                }
            }
        }
        horizon
    }

    /// Skips a long run of due steps that no frame falls in, so that a gap in the data (a
    /// clock jump, a sensor back after a long silence, a stall) costs O(1) work instead of one
    /// step per Δ. Only jumps when more than `min_steps` steps would be skipped; the step at
    /// the end of the run (the first one holding a pending frame, or the last due one) is left
    /// to [`Self::poll`]. Returns how many steps were skipped (counted in
    /// [`SchedulerStats::skipped_steps`]).
    ///
    /// The caller decides whether skipping is harmless: the tracker node skips only while the
    /// tracker holds no track, because an empty step on an empty tracker changes nothing but
    /// its stamp, so the track log is the same as if every step had fired.
    pub fn skip_idle_steps(&mut self, now_mono_ns: i64, deadline_ok: bool, min_steps: u64) -> u64 {
        if self.current.is_some() {
            return 0;
        }
        self.update_presence(now_mono_ns);
        if self.is_done() {
            return 0;
        }
        self.fix_t0_replay();
        let Some(t0) = self.t0_ns else {
            return 0;
        };
        let Some(horizon) = self.due_horizon(now_mono_ns, deadline_ok) else {
            return 0;
        };
        let d = i128::from(self.cfg.step_ns);
        // The step whose window holds the oldest pending frame: smallest k with t_k ≥ stamp.
        let first_pending = self
            .slots
            .iter()
            .filter(|s| s.in_use && s.kept.is_none())
            .map(|s| s.header.stamp_ns)
            .min()
            .map(|s| {
                let off = i128::from(s) - i128::from(t0);
                let k = -((-off).div_euclid(d));
                u64::try_from(k.max(0)).unwrap_or(u64::MAX)
            });
        let target = first_pending.map_or(horizon, |k| k.min(horizon));
        if target == u64::MAX || target <= self.next_k.saturating_add(min_steps) {
            return 0;
        }
        let n = target - self.next_k;
        self.next_k = target;
        // Nothing before the gap can be re-run: the steps in it did not fire.
        self.release_all_kept(target);
        self.closed_ns = Some(
            self.t_of(target - 1)
                .max(self.closed_ns.unwrap_or(i64::MIN)),
        );
        self.stats.skipped_steps += n;
        n
    }

    /// Restarts the step grid: every pending frame is dropped (counted in
    /// [`SchedulerStats::rebase_dropped`]), and `t_0` (and in real-time mode the wall anchor)
    /// is fixed again from the next frames, as at construction. Sensors keep their
    /// end-of-stream and absence state and their counters.
    ///
    /// For a time base that went back for good (see the input boundary's clock resync): the
    /// frames on the new time base would all be late for the old grid. The caller must also
    /// restart its tracker (its tracks live on the old time base).
    pub fn rebase(&mut self) {
        self.release_all_kept(0);
        for slot in &mut self.slots {
            if slot.in_use {
                slot.in_use = false;
                self.stats.rebase_dropped += 1;
            }
        }
        for s in &mut self.sensors {
            s.pending = 0;
            s.first_stamp_ns = None;
            s.watermark_ns = None;
        }
        self.picks.clear();
        self.current = None;
        self.t0_ns = None;
        self.next_k = 0;
        self.closed_ns = None;
        self.anchor = None;
        self.stats.rebases += 1;
    }

    /// The sample time every step up to which has been closed (`None` before `t_0`).
    pub fn closed_ns(&self) -> Option<i64> {
        self.closed_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    #[test]
    fn ceil_grid_rounds_up_to_multiples() {
        let d = 100 * MS;
        assert_eq!(ceil_grid(0, d), 0);
        assert_eq!(ceil_grid(1, d), d);
        assert_eq!(ceil_grid(d, d), d);
        assert_eq!(ceil_grid(d + 1, d), 2 * d);
        assert_eq!(ceil_grid(-1, d), 0);
        assert_eq!(ceil_grid(-d, d), -d);
        assert_eq!(ceil_grid(-d - 1, d), -d);
        assert_eq!(ceil_grid(i64::MAX, d), i64::MAX);
        assert_eq!(ceil_grid(i64::MIN, 3), i64::MIN + 2);
    }
}
