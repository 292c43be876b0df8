//! The tracker: one scheduler step of the paper's framework (Methods, "Tracking and Fusion
//! Framework", figure "Proposed tracking and fusion framework"), composed of the parts, each
//! chosen statically (no `dyn`, no allocation): the estimator ([`crate::ekf`]) predicted with
//! the configured motion model ([`crate::motion`]), the [`Hypothesiser`] (gate and cost), the
//! [`Associator`] (one-to-one assignment), the fusion policy ([`crate::policy`]), the
//! [`Initiator`] (births) and the [`Deleter`] (confirmation and deletion). It owns the order of
//! the step and the per-step buffers.
//!
//! A step, at stamp t_k, with the configured timing ([`Timing`], `[fusion] timing`):
//!
//! **Quantised** (the paper's, the default): all detections of a step are treated as observed
//! at t_k (the paper predicts to the radar time step and associates there).
//! 1. **predict** every track to t_k with the motion model (paper: CTRV) and count a miss;
//! 2. **associate and update**, per the fusion policy, batches in the order (configured sensor
//!    order, batch stamp, position in the input slice), never in arrival order:
//!    - *sequential* (SEKF, and the single-sensor EKFs): each batch is gated and assigned
//!      against the current estimates, assigned tracks get one EKF update each, and the batch's
//!      unassigned detections start tentative tracks that later batches of the same step can
//!      already update;
//!    - *averaged* (AEKF): every batch is gated and assigned against the *predicted* estimates;
//!      each track's assigned measurements are merged (`R̄`, `z̄`) and applied as one update (a
//!      single measurement is applied as it is). Unassigned detections are then taken batch by
//!      batch in sensor order: those that gate with a track born earlier in this step update it,
//!      the rest start tracks;
//! 3. **manage**: an updated track gets hits+1 and misses = 0; the confirmation rule
//!    (`[confirmation] rule`, [`Deleter`]) confirms and deletes: with the paper's `hits`, a track
//!    is confirmed once hits ≥ `confirm_hits` and deleted once its misses exceed `max_misses`;
//! 4. **output** the confirmed tracks, in id order.
//!
//! **Exact**: every batch is fused at its own stamp `s` (a stamp after t_k is taken as t_k).
//! Each track keeps its own time of estimate ([`Track::estimate_ns`]).
//! 1. count a miss for every track;
//! 2. take the batches in the order (stamp, configured sensor order, position in the input
//!    slice). Before a batch at `s`, every track whose estimate is older than `s` is predicted
//!    to `s` (a track already past `s`, after a batch of a previous step stamped later, is
//!    updated where it is: no retrodiction). Then:
//!    - *sequential*: the batch is gated, assigned and applied as above, at `s`;
//!    - *averaged*: consecutive batches whose stamps are within `same_instant_ns` of the first
//!      of them are one instant: the tracks are predicted to the instant's latest stamp, and
//!      the instant is fused as a quantised AEKF step fuses all its batches. Batches further
//!      apart are separate instants, i.e. sequential updates in stamp order (paper, "Handling
//!      of Partial and Missing Observations"). A one-batch instant is exactly the SEKF update.
//!
//!    Births take their detection's batch stamp as born and estimate time;
//! 3. **manage** as above, once per step;
//! 4. **output** the confirmed tracks, each *predicted* from its time of estimate to t_k in a
//!    copy: the report is a prediction, the track state stays at its last update.
//!
//! With the `score` confirmation rule each frame (batch) also scores the tracks as it is
//! associated: a track assigned a detection gains the detection's log-likelihood ratio, from
//! the assignment's `d²` and `ln det S` of the pair (`S` from the estimate the association used
//! and the detection's `R`), and every other track that existed before the frame and lies inside
//! the sensor's coverage loses `ln(1 − P_D)` ([`crate::deleter`]); births take the birth score.
//!
//! Options beyond the paper (issue 15; off unless configured): a track that has missed
//! `[coast] after_misses` steps has its speed and yaw rate relaxed toward zero at each
//! prediction ([`crate::config::CoastOptions`]); a sensor with `huber_k` applies a detection
//! farther than that Mahalanobis distance with its covariance inflated by `d/k`.
//!
//! With every batch stamped at t_k the two timings give bit-identical outputs (as long as each
//! step has a batch of a sensor the method uses: an empty exact step predicts nothing).
//!
//! [`Tracker::new`] allocates every buffer; [`Tracker::step`] allocates nothing once the
//! association pair buffer has reached its peak (see [`crate::associator`]).

use roadfuse_wire::{Detection, TrackStatus};
use thiserror::Error;

use crate::associator::Associator;
use crate::config::{
    AssignmentMethod, CoastOptions, ConfigErrors, EstimatorKind, Timing, TrackerConfig,
};
use crate::deleter::{Deleter, SensorEvidence};
use crate::estimator::Estimator;
use crate::hypothesiser::{Candidate, Hypothesiser};
use crate::imm::Imm;
use crate::initiator::{Initiator, Refused};
use crate::motion::{Motion, V, YAW_RATE};
use crate::policy::{FusionPolicy, InfoSum};
use crate::track::Track;

/// `ln det S`, `S = HPHᵀ + R`, of a detection with covariance `r` against estimate `e`: the
/// `score` rule's term of an associated pair (the gate has checked `det S > 0`).
fn ln_det_s(e: &crate::ekf::Estimate, r: &nalgebra::Matrix2<f64>) -> f64 {
    (e.position_cov() + r).determinant().ln()
}

/// The detections of one sensor frame handed to a step.
#[derive(Debug, Clone, Copy)]
pub struct SensorBatch<'a> {
    /// Configured id of the sensor.
    pub sensor_id: u16,
    /// The frame's sample time, ns. Quantised timing: orders batches of one sensor within a
    /// step. Exact timing: the time the batch is fused at (at most the step stamp).
    pub stamp_ns: i64,
    /// The detections, in the radar-centric ENU frame.
    pub detections: &'a [Detection],
}

/// A step the tracker refused; its state is unchanged.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum StepError {
    /// The step stamp is earlier than the previous one.
    #[error("step stamp {stamp_ns} ns is before the previous step at {last_ns} ns")]
    StampRegressed {
        /// Refused stamp.
        stamp_ns: i64,
        /// Previous step's stamp.
        last_ns: i64,
    },
    /// A batch names a sensor that is not configured.
    #[error("batch {index} is from sensor id {sensor_id}, which is not configured")]
    UnknownSensor {
        /// Position of the batch in the input slice.
        index: usize,
        /// Its sensor id.
        sensor_id: u16,
    },
    /// More batches than `max_batches_per_step`.
    #[error("{count} batches in one step exceed the limit of {max}")]
    TooManyBatches {
        /// Batches given.
        count: usize,
        /// The configured limit.
        max: usize,
    },
}

/// Counters since construction (for operators and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerStats {
    /// Steps completed.
    pub steps: u64,
    /// Tracks started.
    pub births: u64,
    /// Births refused because the track table was full.
    pub births_dropped: u64,
    /// Tracks deleted by the confirmation rule (misses, score or coasting time).
    pub deletions: u64,
    /// EKF updates applied.
    pub updates: u64,
    /// Updates skipped because the algebra failed (singular or non-finite).
    pub update_failures: u64,
    /// Detections skipped because a field was invalid (see `Detection::validate`).
    pub detections_invalid: u64,
    /// Detections beyond `max_detections_per_batch`, dropped.
    pub detections_over_capacity: u64,
    /// Batches of sensors the method does not use, ignored.
    pub batches_ignored: u64,
}

/// Per-track scratch of one step.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    updated: bool,
    info: InfoSum,
    /// Score rule: the frame being applied associated a detection with the track.
    frame_hit: bool,
}

/// Everything a [`Tracker`]'s future steps depend on, copied out of it: its tracks, its last
/// output, the next track id, the stamp of its last step and its counters. The configuration
/// and the per-step scratch buffers are not part of it. [`Tracker::new_snapshot`] allocates one
/// with the tracker's capacity; [`Tracker::save`] and [`Tracker::restore`] then copy into
/// existing buffers and allocate nothing, so a real-time node can keep a ring of them and roll
/// back to the state before any recent step (late frames folded in, issue 14).
#[derive(Debug, Clone)]
pub struct TrackerSnapshot {
    tracks: Vec<Track>,
    output: Vec<Track>,
    output_is_all: bool,
    next_id: u64,
    last_stamp_ns: Option<i64>,
    stats: TrackerStats,
}

impl TrackerSnapshot {
    /// The stamp of the last step taken before the snapshot.
    pub fn last_stamp_ns(&self) -> Option<i64> {
        self.last_stamp_ns
    }

    /// The live tracks at the snapshot, tentative ones included.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }
}

/// The multi-sensor tracker.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    tracks: Vec<Track>,
    /// The confirmed tracks, unless `output_is_all`.
    output: Vec<Track>,
    /// Every track in `tracks` was confirmed after the last step (then `output` is empty).
    output_is_all: bool,
    slots: Vec<Slot>,
    /// (sensor rank, stamp, slice index) of the batches of this step, sorted by (rank, stamp,
    /// index) with quantised timing, by (stamp, rank, index) with exact timing (whose stamps
    /// are capped at the step stamp).
    order: Vec<(usize, i64, usize)>,
    /// AEKF: unassigned (position in `order`, candidate) pairs awaiting the birth pass.
    pending: Vec<(usize, Candidate)>,
    /// The usable detections of the batch being processed.
    cand: Vec<Candidate>,
    motion: Motion,
    /// The IMM, for a method with `estimator = "imm"` (then every track carries its modes).
    imm: Option<Imm>,
    hypothesiser: Hypothesiser,
    assoc: Associator,
    initiator: Initiator,
    deleter: Deleter,
    /// Per sensor rank: the `gnn` price of a miss ([`crate::deleter::SensorEvidence::miss_price`];
    /// `None` under another assignment or without the sensor's P_D and β_FA).
    gnn_price: Vec<Option<f64>>,
    last_stamp_ns: Option<i64>,
    stats: TrackerStats,
}

impl Tracker {
    /// Validates `cfg` and allocates every buffer the steps will use.
    pub fn new(cfg: TrackerConfig) -> Result<Self, ConfigErrors> {
        cfg.validate()?;
        let l = cfg.limits;
        let max_dets = l.max_detections_per_batch;
        let deleter = Deleter::new(&cfg);
        let gnn_price = (0..cfg.sensors.len())
            .map(|rank| {
                let s = &cfg.sensors[rank];
                let declared = s.p_detect.is_some() && s.clutter_per_m2.is_some();
                let gnn = cfg.association.assignment == AssignmentMethod::Gnn;
                (gnn && declared)
                    .then(|| deleter.sensor(rank).map(SensorEvidence::miss_price))
                    .flatten()
            })
            .collect();
        Ok(Self {
            tracks: Vec::with_capacity(l.max_tracks),
            output: Vec::with_capacity(l.max_tracks),
            output_is_all: false,
            slots: vec![Slot::default(); l.max_tracks],
            order: Vec::with_capacity(l.max_batches_per_step),
            pending: Vec::with_capacity(l.max_batches_per_step * max_dets),
            cand: Vec::with_capacity(max_dets),
            motion: Motion::new(cfg.motion, cfg.noise),
            imm: (cfg.estimator == EstimatorKind::Imm).then(|| Imm::new(cfg.noise, cfg.imm)),
            hypothesiser: Hypothesiser::new(cfg.gate, cfg.association),
            assoc: Associator::with_capacity(l.max_tracks, max_dets),
            initiator: Initiator::new(cfg.init, l.max_tracks),
            deleter,
            gnn_price,
            last_stamp_ns: None,
            stats: TrackerStats::default(),
            cfg,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// Counters since construction.
    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Every live track, tentative ones included, in id order.
    pub fn all_tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The confirmed tracks after the last step, in id order.
    pub fn confirmed(&self) -> &[Track] {
        if self.output_is_all {
            &self.tracks
        } else {
            &self.output
        }
    }

    /// Stamp of the last completed step.
    pub fn last_stamp_ns(&self) -> Option<i64> {
        self.last_stamp_ns
    }

    /// A snapshot buffer sized for this tracker (allocates; do it once, up front), holding the
    /// current state.
    pub fn new_snapshot(&self) -> TrackerSnapshot {
        let cap = self.cfg.limits.max_tracks;
        let mut s = TrackerSnapshot {
            tracks: Vec::with_capacity(cap),
            output: Vec::with_capacity(cap),
            output_is_all: false,
            next_id: 1,
            last_stamp_ns: None,
            stats: TrackerStats::default(),
        };
        self.save(&mut s);
        s
    }

    /// Copies the state into `snapshot` (allocation-free for a snapshot from
    /// [`Self::new_snapshot`] of a tracker with the same limits).
    pub fn save(&self, snapshot: &mut TrackerSnapshot) {
        snapshot.tracks.clear();
        snapshot.tracks.extend_from_slice(&self.tracks);
        snapshot.output.clear();
        snapshot.output.extend_from_slice(&self.output);
        snapshot.output_is_all = self.output_is_all;
        snapshot.next_id = self.initiator.next_id();
        snapshot.last_stamp_ns = self.last_stamp_ns;
        snapshot.stats = self.stats;
    }

    /// Puts the tracker back in the state `snapshot` was saved in: the steps that follow give
    /// bit-identical outputs to the ones that followed the save. Allocation-free (the track
    /// table has the capacity of `max_tracks`). A snapshot holding more tracks than this
    /// tracker's `max_tracks` (one saved from a tracker with other limits) is cut to it.
    pub fn restore(&mut self, snapshot: &TrackerSnapshot) {
        let cap = self.cfg.limits.max_tracks;
        self.tracks.clear();
        self.tracks
            .extend_from_slice(&snapshot.tracks[..snapshot.tracks.len().min(cap)]);
        self.output.clear();
        self.output
            .extend_from_slice(&snapshot.output[..snapshot.output.len().min(cap)]);
        self.output_is_all = snapshot.output_is_all;
        self.initiator.set_next_id(snapshot.next_id);
        self.last_stamp_ns = snapshot.last_stamp_ns;
        self.stats = snapshot.stats;
    }

    /// Runs one step at `stamp_ns` with the given batches and returns the confirmed tracks.
    /// Same inputs in the same state give bit-identical outputs. On error nothing changes.
    pub fn step(
        &mut self,
        stamp_ns: i64,
        batches: &[SensorBatch<'_>],
    ) -> Result<&[Track], StepError> {
        if let Some(last_ns) = self.last_stamp_ns
            && stamp_ns < last_ns
        {
            return Err(StepError::StampRegressed { stamp_ns, last_ns });
        }
        let max = self.cfg.limits.max_batches_per_step;
        if batches.len() > max {
            return Err(StepError::TooManyBatches {
                count: batches.len(),
                max,
            });
        }
        let exact = self.cfg.fusion.timing == Timing::Exact;
        self.order.clear();
        for (index, b) in batches.iter().enumerate() {
            let Some(rank) = self.cfg.sensors.iter().position(|s| s.id == b.sensor_id) else {
                self.order.clear();
                return Err(StepError::UnknownSensor {
                    index,
                    sensor_id: b.sensor_id,
                });
            };
            if self.cfg.sensors[rank].enabled {
                let s = if exact {
                    b.stamp_ns.min(stamp_ns)
                } else {
                    b.stamp_ns
                };
                self.order.push((rank, s, index));
            } else {
                self.stats.batches_ignored += 1;
            }
        }
        if exact {
            self.order
                .sort_unstable_by_key(|&(rank, s, index)| (s, rank, index));
            self.exact(batches);
        } else {
            self.order.sort_unstable();
            self.quantised(stamp_ns, batches);
        }

        // 3. Manage.
        for (t, slot) in self.tracks.iter_mut().zip(&self.slots) {
            self.deleter.end_step(t, slot.updated);
        }
        self.stats.deletions += self.deleter.sweep(&mut self.tracks, stamp_ns) as u64;

        // 4. Output.
        self.output.clear();
        if exact {
            // The report is a prediction to t_k of a copy; the tracks stay where they are.
            self.output_is_all = false;
            for t in &self.tracks {
                if t.status == TrackStatus::Confirmed {
                    let mut r = *t;
                    // After the manage pass: this step's miss is counted.
                    let after = self.cfg.coast.after_misses;
                    predict_track_to(
                        &mut r,
                        &self.motion,
                        self.imm.as_ref(),
                        stamp_ns,
                        &self.cfg.coast,
                        after,
                    );
                    self.output.push(r);
                }
            }
        } else {
            // When every track is confirmed (always, with the paper's `confirm_hits` = 1) the
            // output is the track table itself, and nothing is copied.
            self.output_is_all = self
                .tracks
                .iter()
                .all(|t| t.status == TrackStatus::Confirmed);
            if !self.output_is_all {
                self.output.extend(
                    self.tracks
                        .iter()
                        .filter(|t| t.status == TrackStatus::Confirmed)
                        .copied(),
                );
            }
        }
        self.last_stamp_ns = Some(stamp_ns);
        self.stats.steps += 1;
        Ok(self.confirmed())
    }

    /// Steps 1–2 with quantised timing: everything at `stamp_ns`.
    fn quantised(&mut self, stamp_ns: i64, batches: &[SensorBatch<'_>]) {
        // 1. Predict (paper: "all existing tracks are first propagated ... and their
        //    missed-observation counters are incremented").
        let dt_s = self
            .last_stamp_ns
            .map_or(0.0, |last| (stamp_ns - last) as f64 * 1e-9);
        for t in &mut self.tracks {
            predict_by(t, &self.motion, self.imm.as_ref(), dt_s);
            if t.misses >= self.cfg.coast.after_misses && t.modes.is_none() {
                // Not updated in the last `after_misses` steps: coasting.
                coast(t, dt_s, &self.cfg.coast);
            }
            t.estimate_ns = stamp_ns;
            self.deleter.missed(t);
        }
        self.slots[..self.tracks.len()].fill(Slot::default());

        // 2. Associate and update.
        match self.cfg.policy {
            FusionPolicy::Sequential => {
                for k in 0..self.order.len() {
                    let b = batches[self.order[k].2];
                    let rank = self.order[k].0;
                    self.candidates(rank, b.detections);
                    self.sequential_pass(stamp_ns, rank, 0);
                }
            }
            FusionPolicy::Averaged => {
                self.averaged(0..self.order.len(), Some(stamp_ns), batches);
            }
        }
    }

    /// Steps 1–2 with exact timing: every batch at its own stamp, in stamp order.
    fn exact(&mut self, batches: &[SensorBatch<'_>]) {
        for t in &mut self.tracks {
            self.deleter.missed(t);
        }
        self.slots[..self.tracks.len()].fill(Slot::default());
        match self.cfg.policy {
            FusionPolicy::Sequential => {
                for k in 0..self.order.len() {
                    let (rank, s, index) = self.order[k];
                    self.predict_all_to(s);
                    self.candidates(rank, batches[index].detections);
                    self.sequential_pass(s, rank, 0);
                }
            }
            FusionPolicy::Averaged => {
                let tol = i64::try_from(self.cfg.fusion.same_instant_ns).unwrap_or(i64::MAX);
                let mut first = 0;
                while first < self.order.len() {
                    let s0 = self.order[first].1;
                    let mut end = first + 1;
                    while end < self.order.len() && self.order[end].1.saturating_sub(s0) <= tol {
                        end += 1;
                    }
                    self.predict_all_to(self.order[end - 1].1);
                    self.averaged(first..end, None, batches);
                    first = end;
                }
            }
        }
    }

    /// Exact timing: predicts every track whose estimate is older than `s` to `s`.
    fn predict_all_to(&mut self, s: i64) {
        for t in &mut self.tracks {
            // This step's miss is already counted here: one more than at a quantised predict.
            let after = self.cfg.coast.after_misses.saturating_add(1);
            predict_track_to(
                t,
                &self.motion,
                self.imm.as_ref(),
                s,
                &self.cfg.coast,
                after,
            );
        }
    }

    /// The usable detections of a batch: capped at the limit, invalid ones skipped, each with
    /// its measurement `(z, R)` for the sensor at `rank`. Fills `self.cand`.
    fn candidates(&mut self, rank: usize, dets: &[Detection]) {
        let cap = self.cfg.limits.max_detections_per_batch;
        if dets.len() > cap {
            self.stats.detections_over_capacity += (dets.len() - cap) as u64;
        }
        let (sigma_m, own_cov) = {
            let s = &self.cfg.sensors[rank];
            (s.sigma_m, s.detection_covariance)
        };
        self.cand.clear();
        for d in dets.iter().take(cap) {
            if d.validate().is_ok() {
                self.cand.push(if own_cov {
                    Candidate::new(*d, sigma_m)
                } else {
                    Candidate::with_sigma(*d, sigma_m)
                });
            } else {
                self.stats.detections_invalid += 1;
            }
        }
    }

    /// Gates, assigns and updates the candidates in `self.cand` (one batch of the sensor at
    /// `rank`) against the tracks from `first_track` on (all tracks for SEKF; the newborn ones
    /// for the AEKF birth pass), then starts tracks from the unassigned candidates.
    fn sequential_pass(&mut self, stamp_ns: i64, rank: usize, first_track: usize) {
        let Self {
            tracks,
            slots,
            cand,
            hypothesiser,
            assoc,
            stats,
            deleter,
            gnn_price,
            ..
        } = self;
        let live = &tracks[first_track..];
        assoc.set_miss_cost(gnn_price[rank]);
        let assigned = hypothesiser.assign(assoc, live, cand);
        let huber_k = self.cfg.sensors[rank].huber_k;
        let scores = deleter.scores();
        // The tracks this frame scores: those that existed before it (births come after).
        let scored = first_track..tracks.len();
        for a in assigned {
            let ti = first_track + a.track as usize;
            let c = &cand[a.det as usize];
            if scores {
                let t = &mut tracks[ti];
                deleter.frame_hit(t, rank, a.d2, ln_det_s(&t.estimate, &c.r));
                slots[ti].frame_hit = true;
            }
            let r = robust_r(&tracks[ti].estimate, &c.z, &c.r, huber_k);
            match update(&mut tracks[ti], self.imm.as_ref(), &c.z, &r) {
                Ok(()) => {
                    slots[ti].updated = true;
                    tracks[ti].last_hit_ns = tracks[ti].estimate_ns;
                    stats.updates += 1;
                }
                Err(_) => stats.update_failures += 1,
            }
        }
        if scores {
            frame_misses(deleter, tracks, slots, scored, rank);
        }
        for k in 0..self.cand.len() {
            if !self.assoc.det_assigned(k) {
                let det = self.cand[k].det;
                self.birth(stamp_ns, rank, &det);
            }
        }
    }

    /// The AEKF over the batches `order[range]` (a whole quantised step, or one instant of an
    /// exact one): associate them all against the estimates as they are, merge and update, then
    /// the birth pass. Births are stamped `birth_ns`, or (exact timing, `None`) their batch's
    /// stamp.
    fn averaged(
        &mut self,
        range: std::ops::Range<usize>,
        birth_ns: Option<i64>,
        batches: &[SensorBatch<'_>],
    ) {
        let n_existing = self.tracks.len();
        self.pending.clear();
        for k in range.clone() {
            let (rank, _, index) = self.order[k];
            self.candidates(rank, batches[index].detections);
            let Self {
                tracks,
                slots,
                cand,
                hypothesiser,
                assoc,
                pending,
                stats,
                deleter,
                gnn_price,
                ..
            } = self;
            assoc.set_miss_cost(gnn_price[rank]);
            let assigned = hypothesiser.assign(assoc, &tracks[..n_existing], cand);
            let huber_k = self.cfg.sensors[rank].huber_k;
            let scores = deleter.scores();
            for a in assigned {
                let c = &cand[a.det as usize];
                let i = a.track as usize;
                if scores {
                    let t = &mut tracks[i];
                    deleter.frame_hit(t, rank, a.d2, ln_det_s(&t.estimate, &c.r));
                    slots[i].frame_hit = true;
                }
                let t = &tracks[i];
                let r = robust_r(&t.estimate, &c.z, &c.r, huber_k);
                if slots[i].info.add(&c.z, &r).is_err() {
                    stats.update_failures += 1;
                }
            }
            if scores {
                frame_misses(deleter, tracks, slots, 0..n_existing, rank);
            }
            for (j, c) in cand.iter().enumerate() {
                if !assoc.det_assigned(j) {
                    pending.push((k, *c));
                }
            }
        }
        for (t, slot) in self.tracks.iter_mut().zip(self.slots.iter_mut()) {
            let Some(fused) = slot.info.fused() else {
                continue;
            };
            // Consumed: the next instant of an exact step starts a new average.
            slot.info = InfoSum::default();
            match fused.and_then(|(z, r)| update(t, self.imm.as_ref(), &z, &r)) {
                Ok(()) => {
                    slot.updated = true;
                    t.last_hit_ns = t.estimate_ns;
                    self.stats.updates += 1;
                }
                Err(_) => self.stats.update_failures += 1,
            }
        }
        // Birth pass: per batch in order, the unassigned detections meet the tracks born so far.
        // (Score rule: a batch without unassigned detections still scores those tracks' misses.)
        let mut p = 0;
        for k in range {
            self.cand.clear();
            while p < self.pending.len() && self.pending[p].0 == k {
                self.cand.push(self.pending[p].1);
                p += 1;
            }
            let (rank, s, _) = self.order[k];
            if !self.cand.is_empty() {
                self.sequential_pass(birth_ns.unwrap_or(s), rank, n_existing);
            } else if self.deleter.scores() {
                let Self {
                    tracks,
                    slots,
                    deleter,
                    ..
                } = self;
                let n = tracks.len();
                frame_misses(deleter, tracks, slots, n_existing..n, rank);
            }
        }
    }

    /// Starts a tentative track from `det` if the sensor may and the table has room.
    fn birth(&mut self, stamp_ns: i64, rank: usize, det: &Detection) {
        let sensor = &self.cfg.sensors[rank];
        match self
            .initiator
            .initiate(stamp_ns, sensor, det, self.tracks.len())
        {
            Ok(mut track) => {
                if let Some(imm) = &self.imm {
                    track.modes = Some(imm.start(&track.estimate));
                }
                self.deleter.born(&mut track, rank);
                let i = self.tracks.len();
                self.tracks.push(track);
                // The birth detection is this step's association: hits becomes 1 in the manage
                // phase.
                self.slots[i] = Slot {
                    updated: true,
                    ..Slot::default()
                };
                self.stats.births += 1;
            }
            Err(Refused::TableFull) => self.stats.births_dropped += 1,
            Err(Refused::NotAllowed) => {}
        }
    }
}

/// The end of a frame of the sensor at `rank` (score rule): each track of `scored` not marked in
/// its slot as hit by the frame scores a miss (inside the sensor's coverage; with the hidden P_D
/// when another track of `tracks` hides it from the sensor); the marks are cleared.
fn frame_misses(
    deleter: &Deleter,
    tracks: &mut [Track],
    slots: &mut [Slot],
    scored: std::ops::Range<usize>,
    rank: usize,
) {
    // A miss changes only the track's score, not what hides it (positions and statuses).
    for i in scored {
        if !core::mem::take(&mut slots[i].frame_hit) {
            let hidden = deleter.hidden(rank, tracks, i);
            deleter.frame_miss(&mut tracks[i], rank, hidden);
        }
    }
}

/// Predicts `t` from its time of estimate to `to_ns` if that is later (no retrodiction), and
/// moves its time of estimate there.
fn predict_track_to(
    t: &mut Track,
    motion: &Motion,
    imm: Option<&Imm>,
    to_ns: i64,
    c: &CoastOptions,
    coasting_from_misses: u32,
) {
    if to_ns > t.estimate_ns {
        let dt_s = (to_ns - t.estimate_ns) as f64 * 1e-9;
        predict_by(t, motion, imm, dt_s);
        if t.misses >= coasting_from_misses && t.modes.is_none() {
            coast(t, dt_s, c);
        }
        t.estimate_ns = to_ns;
    }
}

/// Predicts `t` by `dt_s`: its IMM modes when it has them (the estimate becomes their
/// combination), else its EKF with `motion`.
fn predict_by(t: &mut Track, motion: &Motion, imm: Option<&Imm>, dt_s: f64) {
    match (imm, t.modes.as_mut()) {
        (Some(imm), Some(modes)) => t.estimate = imm.predict(modes, dt_s),
        _ => t.estimate.predict_by(motion, dt_s),
    }
}

/// Updates `t` with `z`, `r`: every IMM mode when it has them, else its EKF. On error the
/// track is unchanged.
fn update(
    t: &mut Track,
    imm: Option<&Imm>,
    z: &nalgebra::Vector2<f64>,
    r: &nalgebra::Matrix2<f64>,
) -> Result<(), crate::estimator::UpdateError> {
    match (imm, t.modes.as_mut()) {
        (Some(imm), Some(modes)) => {
            let mut m = *modes;
            let combined = imm.update(&mut m, z, r)?;
            *modes = m;
            t.estimate = combined;
            Ok(())
        }
        _ => t.estimate.update(z, r),
    }
}

/// The measurement covariance a detection is applied with: `r`, or with the Huber weight of
/// a heavy-tailed sensor (`huber_k` = k; issue 15, not in the paper) `r · d/k` when its
/// Mahalanobis distance `d` to the estimate exceeds k: the update then pulls as a residual of
/// size k would, instead of quadratically more.
fn robust_r(
    e: &crate::ekf::Estimate,
    z: &nalgebra::Vector2<f64>,
    r: &nalgebra::Matrix2<f64>,
    huber_k: Option<f64>,
) -> nalgebra::Matrix2<f64> {
    let Some(k) = huber_k else {
        return *r;
    };
    match e.innovation(z, r) {
        Ok(inn) => {
            let d = inn.d2().max(0.0).sqrt();
            if d > k { r * (d / k) } else { *r }
        }
        Err(_) => *r,
    }
}

/// A coasting track's speed and yaw rate relax toward zero over `dt_s` (`[coast]`, issue 15;
/// not in the paper): `v ← a·v`, `ψ̇ ← b·ψ̇` with `a = e^(−Δt/τ_v)`, `b = e^(−Δt/τ_ψ̇)`, and
/// `P ← J P J` with `J = diag(1, 1, a, 1, b)`. A time constant of 0 leaves its component alone.
fn coast(t: &mut Track, dt_s: f64, c: &CoastOptions) {
    let factor = |tau_s: f64| {
        if tau_s > 0.0 && dt_s > 0.0 {
            (-dt_s / tau_s).exp()
        } else {
            1.0
        }
    };
    let (a, b) = (
        factor(c.speed_time_constant_s),
        factor(c.yaw_rate_time_constant_s),
    );
    if a == 1.0 && b == 1.0 {
        return;
    }
    let j = |i: usize| match i {
        V => a,
        YAW_RATE => b,
        _ => 1.0,
    };
    let e = &mut t.estimate;
    e.x[V] *= a;
    e.x[YAW_RATE] *= b;
    for r in 0..5 {
        for col in 0..5 {
            e.p[(r, col)] *= j(r) * j(col);
        }
    }
}
