//! Late frames folded in (issue 14): the frames the [`Scheduler`] keeps after their step fired,
//! for as long as the horizon ([`SchedulerConfig::horizon_ns`], in whole steps `H`) lasts; a
//! late frame within it; the re-run it asks for ([`Scheduler::take_rewind`]); and the frames of
//! a past step handed out again in contract order ([`Scheduler::with_kept_batches`]).
//!
//! # Contract
//! - With `H` > 0, a fired step's frames are kept (not freed) until the step leaves the
//!   horizon: after step `n − 1` finished, steps `n − H .. n − 1` are *revisable*.
//! - A frame whose window `j` is closed is **folded** when `j` is revisable, no re-run may be
//!   blocked from it (see below), and step `j` holds fewer than
//!   [`SchedulerConfig::max_batches_per_step`] frames: it is kept with step `j`
//!   ([`Offer::Folded`]), counted in [`SensorCounters::folded`], and the scheduler asks for a
//!   re-run from `j` (the earliest such step until the caller takes it). Otherwise it is late:
//!   counted in [`SensorCounters::late`] (or `overflow` for a full step) and dropped.
//! - A re-run of step `k` gets exactly the frames a replay gives step `k` (those with
//!   `t_{k−1} < stamp ≤ t_k`, whenever they arrived, in the order stamp, configured sensor
//!   order, arrival), as long as each sensor's own frames arrive in stamp order. So a caller
//!   that restores its tracker to the state before `j` and re-runs `j ..` gets, for every
//!   step, a last revision bit-identical to the replay of the same frames.
//! - Bounded memory: at most [`SchedulerConfig::max_kept_per_sensor`] kept frames per sensor.
//!   When a sensor needs more, its oldest kept frame is let go (counted in
//!   [`SchedulerStats::kept_evicted`]) and no re-run may start at or before that frame's step
//!   any more. Skipped idle steps ([`Scheduler::skip_idle_steps`]) and a rebase let every
//!   kept frame go likewise.

use super::{FrameMeta, Offer, Scheduler};
#[cfg(doc)]
use super::{SchedulerConfig, SchedulerStats, SensorCounters};
use roadfuse_fusion::SensorBatch;
use roadfuse_wire::{Detection, DetectionFrame};

impl Scheduler {
    /// The step a frame stamped `stamp_ns` belongs to: the smallest `k` with `t_k ≥ stamp`;
    /// `None` before `t_0`'s window or without a grid.
    pub(super) fn step_of(&self, stamp_ns: i64) -> Option<u64> {
        let t0 = i128::from(self.t0_ns?);
        let d = i128::from(self.cfg.step_ns);
        let off = i128::from(stamp_ns) - t0;
        let k = -((-off).div_euclid(d));
        u64::try_from(k).ok()
    }

    /// A frame for a closed window, sensor `i`: folded in when the horizon allows, else late.
    pub(super) fn fold(
        &mut self,
        i: usize,
        frame: &DetectionFrame,
        recv_mono_ns: i64,
        keep: impl Fn(usize, &Detection) -> bool,
    ) -> Offer {
        let Some(j) = self.foldable_step(frame.header.stamp_ns) else {
            self.stats.sensors[i].late += 1;
            return Offer::Late;
        };
        let in_step = self
            .slots
            .iter()
            .filter(|s| s.in_use && s.kept == Some(j))
            .count();
        if in_step >= self.cfg.max_batches_per_step {
            self.stats.sensors[i].overflow += 1;
            return Offer::Overflow;
        }
        if self.sensors[i].kept >= self.cfg.max_kept_per_sensor {
            // Let the sensor's oldest kept frame go, unless the new one is older still.
            match self.oldest_kept(i) {
                Some((k, slot)) if k < j => self.evict_kept(i, slot, k),
                _ => {
                    self.stats.sensors[i].late += 1;
                    return Offer::Late;
                }
            }
        }
        self.store(i, frame, recv_mono_ns, Some(j), keep);
        self.sensors[i].kept += 1;
        self.stats.sensors[i].accepted += 1;
        self.stats.sensors[i].folded += 1;
        if self.rewind.is_none() {
            self.stats.rewinds += 1;
        }
        self.rewind = Some(self.rewind.map_or(j, |w| w.min(j)));
        Offer::Folded { k: j }
    }

    /// The revisable step a late frame stamped `stamp_ns` belongs to, if it may be folded in.
    fn foldable_step(&self, stamp_ns: i64) -> Option<u64> {
        if self.horizon_steps == 0 {
            return None;
        }
        let j = self.step_of(stamp_ns)?;
        let revisable = j < self.next_k
            && j.saturating_add(self.horizon_steps) >= self.next_k
            && j >= self.min_rewind_k;
        revisable.then_some(j)
    }

    /// Lets sensor `i`'s oldest kept frames go while it keeps more than
    /// `max_kept_per_sensor` (after a step handed it more); no re-run may start at or before
    /// the step of a frame let go.
    pub(super) fn enforce_kept_limit(&mut self, i: usize) {
        while self.sensors[i].kept > self.cfg.max_kept_per_sensor {
            let Some((k, slot)) = self.oldest_kept(i) else {
                // The count and the slots disagree: trust the slots.
                self.sensors[i].kept = 0;
                return;
            };
            self.evict_kept(i, slot, k);
        }
    }

    /// Sensor `i`'s kept frame of the earliest step: (its step, its slot index).
    fn oldest_kept(&self, i: usize) -> Option<(u64, usize)> {
        let r = self.region;
        (i * r..(i + 1) * r)
            .filter_map(|n| {
                let s = &self.slots[n];
                s.kept.filter(|_| s.in_use).map(|k| (k, n))
            })
            .min()
    }

    /// Lets go sensor `i`'s kept frame in `slot` (of step `k`): no re-run may start at or
    /// before `k` any more.
    fn evict_kept(&mut self, i: usize, slot: usize, k: u64) {
        self.slots[slot].in_use = false;
        self.slots[slot].kept = None;
        self.sensors[i].kept -= 1;
        self.min_rewind_k = self.min_rewind_k.max(k + 1);
        self.stats.kept_evicted += 1;
    }

    /// Lets go every kept frame of a step before `first_k` and forbids re-runs before it.
    pub(super) fn release_kept(&mut self, first_k: u64) {
        let r = self.region;
        for (n, slot) in self.slots.iter_mut().enumerate() {
            if slot.in_use && slot.kept.is_some_and(|k| k < first_k) {
                slot.in_use = false;
                slot.kept = None;
                self.sensors[n / r].kept -= 1;
            }
        }
        self.min_rewind_k = self.min_rewind_k.max(first_k);
        if self.rewind.is_some_and(|w| w < first_k) {
            self.rewind = Some(first_k).filter(|&k| k < self.next_k);
        }
    }

    /// The earliest step the frames folded in since the last call ask to re-run from, and
    /// clears the request. The caller restores its tracker to the state before that step and
    /// re-runs it and every later fired step, in order, with [`Self::with_kept_batches`].
    pub fn take_rewind(&mut self) -> Option<u64> {
        self.rewind.take()
    }

    /// Whether a folded frame asks for a re-run not yet taken.
    pub fn rewind_pending(&self) -> bool {
        self.rewind.is_some()
    }

    /// The horizon in whole steps `H` (0: late frames are dropped): after step `n − 1`
    /// fired, steps `n − H .. n − 1` may still be re-run.
    pub fn horizon_steps(&self) -> u64 {
        self.horizon_steps
    }

    /// The index of the next step to fire (the number of steps fired or skipped since the
    /// grid was fixed).
    pub fn next_step_index(&self) -> u64 {
        self.next_k
    }

    /// `t_k` of step `k`, once the grid is fixed.
    pub fn step_stamp_ns(&self, k: u64) -> Option<i64> {
        self.t0_ns.map(|_| self.t_of(k))
    }

    /// No re-run may start before this step (see the module documentation).
    pub fn min_rewind_step(&self) -> u64 {
        self.min_rewind_k
    }

    /// Calls `f` with the kept frames of the fired step `k` as fusion batches, in contract
    /// order, and their metadata: what a re-run of step `k` passes to the tracker. Both slices
    /// are empty when a step is pending (between [`Self::poll`] and [`Self::finish_step`]) or
    /// step `k` holds no kept frame. Allocates nothing.
    pub fn with_kept_batches<R>(
        &mut self,
        k: u64,
        f: impl FnOnce(&[SensorBatch<'_>], &[FrameMeta]) -> R,
    ) -> R {
        if self.current.is_some() {
            return self.batches_of_picks(0, f);
        }
        self.pick(|slot| slot.kept == Some(k));
        let n = self.picks.len();
        let out = self.batches_of_picks(n, f);
        self.picks.clear();
        out
    }

    /// Lets go every kept frame (a skip or a rebase: no re-run may reach back past it).
    pub(super) fn release_all_kept(&mut self, min_rewind_k: u64) {
        for slot in &mut self.slots {
            if slot.kept.is_some() {
                slot.in_use = false;
                slot.kept = None;
            }
        }
        for s in &mut self.sensors {
            s.kept = 0;
        }
        self.min_rewind_k = min_rewind_k;
        self.rewind = None;
    }
}

#[cfg(test)]
mod tests {
    use crate::scheduler::{Mode, Offer, Scheduler, SchedulerConfig};
    use roadfuse_wire::{Detection, DetectionFrame};

    const MS: i64 = 1_000_000;

    fn frame(sensor_id: u16, seq: u64, stamp_ns: i64) -> Box<DetectionFrame> {
        let mut f = DetectionFrame::boxed(sensor_id, seq, stamp_ns);
        f.push(Detection::at(seq as f64, 0.0)).expect("valid");
        f
    }

    fn sched(horizon_steps: i64, kept: usize) -> Scheduler {
        let cfg = SchedulerConfig {
            mode: Mode::RealTime {
                speed: 1.0,
                slack_ns: 0,
            },
            horizon_ns: horizon_steps * 100 * MS,
            max_kept_per_sensor: kept,
            ..SchedulerConfig::default()
        };
        Scheduler::new(cfg, &[1, 2]).expect("valid")
    }

    /// Fires every step due at `now`, returning their indices.
    fn fire(s: &mut Scheduler, now: i64) -> Vec<u64> {
        let mut ks = Vec::new();
        while let Some(step) = s.poll(now) {
            ks.push(step.k);
            s.finish_step();
        }
        ks
    }

    #[test]
    fn a_late_frame_within_the_horizon_is_folded_into_its_step_and_rerun_in_order() {
        let mut s = sched(3, 64);
        // Sensor 1 anchors the grid at 100 ms (wall = sample time); steps fire by deadline.
        s.offer(&frame(1, 0, 100 * MS), 100 * MS);
        s.offer(&frame(1, 1, 200 * MS), 200 * MS);
        s.offer(&frame(1, 2, 300 * MS), 300 * MS);
        assert_eq!(fire(&mut s, 300 * MS), [0, 1, 2]);
        // Sensor 2's frame of step 1 (150 ms) comes 150 ms late: kept with step 1.
        assert_eq!(
            s.offer(&frame(2, 0, 150 * MS), 300 * MS),
            Offer::Folded { k: 1 }
        );
        assert!(s.rewind_pending());
        assert_eq!(s.take_rewind(), Some(1));
        assert_eq!(s.take_rewind(), None, "taken once");
        let got = s.with_kept_batches(1, |b, _| {
            b.iter()
                .map(|b| (b.sensor_id, b.stamp_ns))
                .collect::<Vec<_>>()
        });
        assert_eq!(got, [(2, 150 * MS), (1, 200 * MS)], "stamp order");
        // A frame for step 0 once steps 0..=3 fired: 4 − 3 = 1 is the oldest revisable step.
        s.offer(&frame(1, 3, 400 * MS), 400 * MS);
        assert_eq!(fire(&mut s, 400 * MS), [3]);
        assert_eq!(s.offer(&frame(2, 1, 100 * MS), 400 * MS), Offer::Late);
        let c = &s.stats().sensors[1];
        assert_eq!((c.folded, c.late), (1, 1));
        assert_eq!(s.min_rewind_step(), 1);
    }

    #[test]
    fn a_sensor_over_its_kept_limit_lets_its_oldest_frame_go_and_no_rerun_reaches_it() {
        let mut s = sched(5, 2);
        for k in 0..4u64 {
            let t = (k as i64 + 1) * 100 * MS;
            s.offer(&frame(1, k, t), t);
            fire(&mut s, t);
        }
        // Four fired frames of sensor 1, two kept: steps 0 and 1 let go.
        assert_eq!(s.stats().kept_evicted, 2);
        assert_eq!(s.min_rewind_step(), 2);
        assert!(s.with_kept_batches(1, |b, _| b.is_empty()));
        assert_eq!(s.with_kept_batches(3, |b, _| b.len()), 1);
        // Sensor 2's frame of step 1 can no longer be folded in; one of step 2 can.
        assert_eq!(s.offer(&frame(2, 0, 150 * MS), 400 * MS), Offer::Late);
        assert_eq!(
            s.offer(&frame(2, 1, 250 * MS), 400 * MS),
            Offer::Folded { k: 2 }
        );
    }

    #[test]
    fn more_frames_of_one_sensor_in_one_step_than_it_may_keep_leave_consistent_counts() {
        // One kept frame per sensor; three frames of sensor 1 in step 0.
        let mut s = sched(5, 1);
        for (n, t) in [10, 50, 90].into_iter().enumerate() {
            s.offer(&frame(1, n as u64, t * MS), 100 * MS);
        }
        // The anchor is (10 ms, 100 ms): step 0 (t = 100 ms) is due at 190 ms.
        assert_eq!(fire(&mut s, 200 * MS), [0]);
        assert_eq!(s.stats().kept_evicted, 2);
        assert_eq!(s.with_kept_batches(0, |b, _| b.len()), 1, "one kept");
        assert_eq!(s.sensor_view(0).map(|v| v.kept), Some(1));
        // Step 0 lost frames: no re-run reaches it; later steps fold as usual.
        assert_eq!(s.min_rewind_step(), 1);
        s.offer(&frame(1, 3, 200 * MS), 300 * MS);
        assert_eq!(fire(&mut s, 300 * MS), [1]);
        assert_eq!(
            s.offer(&frame(2, 0, 150 * MS), 300 * MS),
            Offer::Folded { k: 1 }
        );
        assert_eq!(s.offer(&frame(2, 1, 50 * MS), 300 * MS), Offer::Late);
    }
}
