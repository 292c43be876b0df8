//! The fusion engine: the deterministic [`Scheduler`] driving a [`Tracker`], and, with a
//! late-frame horizon, the rollback that folds a late frame in (issue 14, point 2). It owns
//! the order of what the tracker node does with a step — re-runs before new steps, the ring of
//! tracker snapshots, each step's revision, and when a step's output is final — and is a pure
//! library like the scheduler: the caller passes the monotonic "now".
//!
//! # Contract
//! - Without a horizon ([`SchedulerConfig::horizon_ns`] = 0) a step is computed once, when
//!   the scheduler fires it, and its output is final at once: [`Engine::step`] then
//!   [`Engine::next_final`] give exactly what `Scheduler::poll` + `Tracker::step` gave.
//! - With a horizon of `H` steps, before each step `k` runs the tracker's state is saved in a
//!   ring of `H + 1` preallocated [`TrackerSnapshot`]s. A frame the scheduler folds into a
//!   past step `j` ([`Scheduler::take_rewind`]) makes the next [`Engine::step`] calls restore
//!   the state saved before `j` and re-run `j, j + 1, …` up to the newest fired step, each with
//!   all of its frames, before any new step fires; each re-run is a new *revision* of its step
//!   (0 for the first computation). A fold into an earlier step during a re-run restarts it
//!   there.
//! - A step's output becomes final once the step has left the horizon (`k + H` < the next step
//!   to fire), once a skip or a rebase made re-runs before it impossible, or at
//!   [`Engine::finish`]; [`Engine::next_final`] hands out the final outputs in step order,
//!   each once, with its last revision. Whatever the arrival order and delays of the frames
//!   (within the horizon, each sensor's own frames in stamp order), the final outputs are
//!   bit-identical to those of a replay of the same frames.
//! - Bounded work: one [`Engine::step`] call runs one tracker step (a re-run or a new one).
//!
//! # Allocation
//! [`Engine::new`] allocates the scheduler, the tracker and the two rings (`H + 1` snapshots
//! and `H + 1` output buffers of `max_tracks` tracks each). [`Engine::offer_with`],
//! [`Engine::step`], [`Engine::next_final`] and a rollback allocate nothing (the tracker's
//! association buffer aside, see [`Tracker::step`]).

use roadfuse_fusion::{StepError, Track, Tracker, TrackerConfig, TrackerSnapshot};
use roadfuse_wire::{Detection, DetectionFrame};
use thiserror::Error;

use crate::scheduler::{FrameMeta, Offer, Scheduler, SchedulerConfig, SchedulerError, Trigger};

/// A configuration the engine refused.
#[derive(Debug, Error)]
pub enum EngineError {
    /// The scheduler settings.
    #[error(transparent)]
    Scheduler(#[from] SchedulerError),
    /// The tracker settings.
    #[error("invalid tracker config: {0}")]
    Tracker(String),
}

/// One tracker step the engine ran: a new step or a re-run of a past one.
#[derive(Debug, Clone, PartialEq)]
pub struct Fired {
    /// Step index `k`.
    pub k: u64,
    /// `t_k`, ns.
    pub t_k_ns: i64,
    /// 0 the first time the step is computed, +1 at each re-run.
    pub revision: u32,
    /// Why a new step fired; `None` for a re-run.
    pub trigger: Option<Trigger>,
    /// Frames fused in the step.
    pub n_frames: usize,
    /// Newest receive time of the frames the output depends on, CLOCK_MONOTONIC ns: the
    /// step's own frames; for a re-run, those of every step re-run since the restore too
    /// (the late frame that caused it among them).
    pub newest_recv_mono_ns: Option<i64>,
    /// Newest publish time of the same frames, CLOCK_MONOTONIC ns (the end-to-end latency of
    /// the revision).
    pub newest_publish_mono_ns: Option<i64>,
    /// Set when the tracker refused the step (its state is then unchanged, and the step has
    /// no output).
    pub error: Option<StepError>,
}

/// A step whose output is final.
#[derive(Debug, Clone, Copy)]
pub struct FinalStep<'a> {
    /// Step index `k`.
    pub k: u64,
    /// `t_k`, ns.
    pub t_k_ns: i64,
    /// The revision that is final.
    pub revision: u32,
    /// The confirmed tracks of that revision, in id order.
    pub tracks: &'a [Track],
}

/// Counters of the rollback since construction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EngineStats {
    /// Rollbacks: the tracker restored to the state before a past step.
    pub rollbacks: u64,
    /// Steps re-run by rollbacks.
    pub rerun_steps: u64,
    /// The most steps one rollback re-ran (from its restore to the newest fired step).
    pub deepest_rollback_steps: u64,
    /// Re-runs the scheduler asked for that could not be done because the state before the
    /// step was no longer kept (cannot happen while the scheduler's horizon and the ring
    /// agree; counted, never fatal).
    pub rewinds_without_snapshot: u64,
    /// Times the tracker and the grid were restarted ([`Engine::rebase`]).
    pub resets: u64,
}

/// The output of one step, as last computed (with a horizon).
#[derive(Debug)]
struct Output {
    k: Option<u64>,
    t_k_ns: i64,
    revision: u32,
    ok: bool,
    tracks: Vec<Track>,
}

/// The scheduler, the tracker and the rollback; see the [module documentation](self).
pub struct Engine {
    tracker_cfg: TrackerConfig,
    scheduler: Scheduler,
    tracker: Tracker,
    /// Ring of `H + 1`: the tracker's state before step `k`, tagged `k`.
    before: Vec<(Option<u64>, TrackerSnapshot)>,
    /// Ring of `H + 1`: the output of step `k` (with a horizon).
    outputs: Vec<Output>,
    /// The re-run in progress: (next step to re-run, end exclusive).
    rerun: Option<(u64, u64)>,
    /// Newest receive and publish times of the frames of the re-run so far: a re-run step's
    /// output depends on every frame from the restored step on, the late one included.
    chain_newest: (Option<i64>, Option<i64>),
    /// The first step not yet handed out as final.
    final_next: u64,
    /// Every output before this step is final (a skip, or `finish` with `u64::MAX`).
    final_before: u64,
    /// Without a horizon: the step just computed, not yet handed out.
    unlogged: Option<(u64, i64, bool)>,
    stats: EngineStats,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("scheduler", &self.scheduler)
            .field("rerun", &self.rerun)
            .field("final_next", &self.final_next)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Engine {
    /// Validates both configurations and preallocates everything.
    pub fn new(
        tracker_cfg: TrackerConfig,
        sched_cfg: SchedulerConfig,
        sensor_ids: &[u16],
    ) -> Result<Self, EngineError> {
        let scheduler = Scheduler::new(sched_cfg, sensor_ids)?;
        let tracker =
            Tracker::new(tracker_cfg.clone()).map_err(|e| EngineError::Tracker(e.to_string()))?;
        let h = scheduler.horizon_steps();
        let n = if h > 0 { h as usize + 1 } else { 0 };
        let cap = tracker_cfg.limits.max_tracks;
        let before = (0..n).map(|_| (None, tracker.new_snapshot())).collect();
        let outputs = (0..n)
            .map(|_| Output {
                k: None,
                t_k_ns: 0,
                revision: 0,
                ok: false,
                tracks: Vec::with_capacity(cap),
            })
            .collect();
        Ok(Self {
            tracker_cfg,
            scheduler,
            tracker,
            before,
            outputs,
            rerun: None,
            chain_newest: (None, None),
            final_next: 0,
            final_before: 0,
            unlogged: None,
            stats: EngineStats::default(),
        })
    }

    /// The scheduler (counters, sensor views, deadlines).
    pub fn scheduler(&self) -> &Scheduler {
        &self.scheduler
    }

    /// The tracker (its state after the last step run).
    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// Rollback counters.
    pub fn stats(&self) -> EngineStats {
        self.stats
    }

    /// The confirmed tracks of the step [`Self::step`] just returned.
    pub fn tracks(&self) -> &[Track] {
        self.tracker.confirmed()
    }

    /// See [`Scheduler::can_accept`].
    pub fn can_accept(&self, sensor_index: usize) -> bool {
        self.scheduler.can_accept(sensor_index)
    }

    /// See [`Scheduler::offer_with`]; a folded frame makes the next [`Self::step`] roll back.
    pub fn offer_with(
        &mut self,
        frame: &DetectionFrame,
        recv_mono_ns: i64,
        keep: impl Fn(usize, &Detection) -> bool,
    ) -> Offer {
        self.scheduler.offer_with(frame, recv_mono_ns, keep)
    }

    /// See [`Scheduler::offer`].
    pub fn offer(&mut self, frame: &DetectionFrame, recv_mono_ns: i64) -> Offer {
        self.scheduler.offer(frame, recv_mono_ns)
    }

    /// See [`Scheduler::skip_idle_steps`]; the outputs before the gap become final.
    pub fn skip_idle_steps(&mut self, now_mono_ns: i64, deadline_ok: bool, min_steps: u64) -> u64 {
        if self.rerun.is_some() {
            return 0;
        }
        let n = self
            .scheduler
            .skip_idle_steps(now_mono_ns, deadline_ok, min_steps);
        if n > 0 {
            self.final_before = self.final_before.max(self.scheduler.next_step_index());
        }
        n
    }

    /// Whether the run is over: the scheduler is done and no re-run is left.
    pub fn is_done(&self) -> bool {
        self.rerun.is_none() && !self.scheduler.rewind_pending() && self.scheduler.is_done()
    }

    /// Whether a re-run is in progress (more [`Self::step`] calls will re-run past steps).
    pub fn is_rerunning(&self) -> bool {
        self.rerun.is_some()
    }

    /// Runs the next tracker step: the next re-run if a folded frame asked for one, else the
    /// next step due at `now_mono_ns` (see [`Scheduler::poll_due`]). `None` when nothing is
    /// to be done, and also, with a horizon, while the oldest kept output is final but not
    /// handed out yet (its slot in the ring is the new step's): call [`Self::next_final`]
    /// until `None` after each step. The step's confirmed tracks are then in
    /// [`Self::tracks`].
    pub fn step(&mut self, now_mono_ns: i64, deadline_ok: bool) -> Option<Fired> {
        if let Some(j) = self.scheduler.take_rewind() {
            self.rewind(j);
        }
        if let Some((c, end)) = self.rerun {
            self.rerun = (c + 1 < end).then_some((c + 1, end));
            return Some(self.rerun_step(c));
        }
        if self.scheduler.horizon_steps() > 0 {
            // The output this step would overwrite must have been handed out.
            let next = self.scheduler.next_step_index();
            let n = self.outputs.len() as u64;
            if self.outputs[(next % n) as usize]
                .k
                .is_some_and(|old| old >= self.final_next)
            {
                return None;
            }
        }
        let step = self.scheduler.poll_due(now_mono_ns, deadline_ok)?;
        self.save_before(step.k);
        let Self {
            scheduler, tracker, ..
        } = self;
        let (newest_recv, newest_pub, error) = scheduler.with_batches(|batches, metas| {
            let (r, p) = newest(metas);
            (r, p, tracker.step(step.t_k_ns, batches).err())
        });
        self.scheduler.finish_step();
        self.record_output(step.k, step.t_k_ns, 0, error.is_none());
        Some(Fired {
            k: step.k,
            t_k_ns: step.t_k_ns,
            revision: 0,
            trigger: Some(step.trigger),
            n_frames: step.n_frames,
            newest_recv_mono_ns: newest_recv,
            newest_publish_mono_ns: newest_pub,
            error,
        })
    }

    /// Starts (or restarts) a re-run from step `j`, if the state before it is kept.
    fn rewind(&mut self, j: u64) {
        if self.rerun.is_some_and(|(c, _)| c <= j) {
            // The re-run in progress has not reached `j` yet: it will take the new frame.
            return;
        }
        let end = self.scheduler.next_step_index();
        let n = self.before.len() as u64;
        let slot = (j % n.max(1)) as usize;
        match self.before.get(slot) {
            Some((Some(tag), snapshot)) if *tag == j && j < end => {
                self.tracker.restore(snapshot);
                self.rerun = Some((j, end));
                self.chain_newest = (None, None);
                self.stats.rollbacks += 1;
                self.stats.deepest_rollback_steps = self.stats.deepest_rollback_steps.max(end - j);
            }
            _ => self.stats.rewinds_without_snapshot += 1,
        }
    }

    /// Re-runs the fired step `k` with all its kept frames.
    fn rerun_step(&mut self, k: u64) -> Fired {
        self.save_before(k);
        let t_k = self.scheduler.step_stamp_ns(k).unwrap_or(0);
        let Self {
            scheduler, tracker, ..
        } = self;
        let (n_frames, step_recv, step_pub, error) =
            scheduler.with_kept_batches(k, |batches, metas| {
                let (r, p) = newest(metas);
                (batches.len(), r, p, tracker.step(t_k, batches).err())
            });
        let (chain_recv, chain_pub) = self.chain_newest;
        let newest_recv = chain_recv.max(step_recv);
        let newest_pub = chain_pub.max(step_pub);
        self.chain_newest = (newest_recv, newest_pub);
        let slot = (k % self.outputs.len() as u64) as usize;
        let revision = match self.outputs.get(slot) {
            Some(o) if o.k == Some(k) => o.revision + 1,
            _ => 1,
        };
        self.stats.rerun_steps += 1;
        self.record_output(k, t_k, revision, error.is_none());
        Fired {
            k,
            t_k_ns: t_k,
            revision,
            trigger: None,
            n_frames,
            newest_recv_mono_ns: newest_recv,
            newest_publish_mono_ns: newest_pub,
            error,
        }
    }

    /// Saves the tracker's state as the state before step `k` (with a horizon).
    fn save_before(&mut self, k: u64) {
        let n = self.before.len() as u64;
        if n == 0 {
            return;
        }
        let (tag, snapshot) = &mut self.before[(k % n) as usize];
        self.tracker.save(snapshot);
        *tag = Some(k);
    }

    /// Records the output of step `k` just computed.
    fn record_output(&mut self, k: u64, t_k_ns: i64, revision: u32, ok: bool) {
        if self.scheduler.horizon_steps() == 0 {
            self.unlogged = Some((k, t_k_ns, ok));
            return;
        }
        let n = self.outputs.len() as u64;
        let o = &mut self.outputs[(k % n) as usize];
        o.k = Some(k);
        o.t_k_ns = t_k_ns;
        o.revision = revision;
        o.ok = ok;
        o.tracks.clear();
        if ok {
            o.tracks.extend_from_slice(self.tracker.confirmed());
        }
    }

    /// The next step whose output is final, in step order; each step once. Steps the tracker
    /// refused have no output and are passed over.
    pub fn next_final(&mut self) -> Option<FinalStep<'_>> {
        if self.scheduler.horizon_steps() == 0 {
            let (k, t_k_ns, ok) = self.unlogged.take()?;
            return ok.then(|| FinalStep {
                k,
                t_k_ns,
                revision: 0,
                tracks: self.tracker.confirmed(),
            });
        }
        let next = self.scheduler.next_step_index();
        let limit = next
            .saturating_sub(self.scheduler.horizon_steps())
            .max(self.final_before);
        loop {
            if self.final_next >= limit {
                return None;
            }
            // The oldest output not yet handed out.
            let (slot, k) = self
                .outputs
                .iter()
                .enumerate()
                .filter_map(|(i, o)| o.k.filter(|&k| k >= self.final_next).map(|k| (i, k)))
                .min_by_key(|&(_, k)| k)?;
            if k >= limit {
                return None;
            }
            self.final_next = k + 1;
            let o = &self.outputs[slot];
            if o.ok {
                return Some(FinalStep {
                    k,
                    t_k_ns: o.t_k_ns,
                    revision: o.revision,
                    tracks: &o.tracks,
                });
            }
        }
    }

    /// Makes every output computed so far final (the end of a run, or before a rebase): the
    /// following [`Self::next_final`] calls hand them all out. Late frames that would have
    /// changed them can no longer do so.
    pub fn finish(&mut self) {
        self.final_before = u64::MAX;
        self.rerun = None;
    }

    /// Restarts the step grid and the tracker for a time base that went back for good (see
    /// [`Scheduler::rebase`]); its tracks are dropped. Call [`Self::finish`] and hand out the
    /// final outputs first: the outputs not yet handed out are dropped here.
    pub fn rebase(&mut self) -> Result<(), EngineError> {
        self.scheduler.rebase();
        self.tracker = Tracker::new(self.tracker_cfg.clone())
            .map_err(|e| EngineError::Tracker(e.to_string()))?;
        for (tag, _) in &mut self.before {
            *tag = None;
        }
        for o in &mut self.outputs {
            o.k = None;
        }
        self.rerun = None;
        self.final_next = 0;
        self.final_before = 0;
        self.unlogged = None;
        self.stats.resets += 1;
        Ok(())
    }
}

/// The newest receive and publish times of a step's frames.
fn newest(metas: &[FrameMeta]) -> (Option<i64>, Option<i64>) {
    (
        metas.iter().map(|m| m.recv_mono_ns).max(),
        metas.iter().map(|m| m.publish_mono_ns).max(),
    )
}
