//! The tracker: one scheduler step of the paper's framework (Methods, "Tracking and Fusion
//! Framework", figure "Proposed tracking and fusion framework").
//!
//! A step, at stamp t_k:
//! 1. **predict** every track to t_k with the CTRV EKF and count a miss;
//! 2. **associate and update**, per the fusion policy:
//!    - *sequential* (SEKF, and the single-sensor EKFs): batches in configured sensor order; each
//!      batch is gated and assigned against the current estimates, assigned tracks get one EKF
//!      update each, and the batch's unassigned detections start tentative tracks that later
//!      batches of the same step can already update;
//!    - *averaged* (AEKF): every batch is gated and assigned against the *predicted* estimates;
//!      each track's assigned measurements are merged (`R̄`, `z̄`) and applied as one update (a
//!      single measurement is applied as it is). Unassigned detections are then taken batch by
//!      batch in sensor order: those that gate with a track born earlier in this step update it,
//!      the rest start tracks;
//! 3. **manage**: an updated track gets hits+1 and misses = 0, and is confirmed once hits ≥
//!    `confirm_hits`; a track whose misses exceed `max_misses` is deleted;
//! 4. **output** the confirmed tracks, in id order.
//!
//! All detections of a step are treated as observed at t_k (the paper predicts to the radar
//! time step and associates there). Batches are taken in the order (configured sensor order,
//! batch stamp, position in the input slice), never in arrival order.
//!
//! [`Tracker::new`] allocates every buffer; [`Tracker::step`] allocates nothing once the
//! association pair buffer has reached its peak (see [`crate::association`]).

use nalgebra::{Matrix2, Vector2};
use roadfuse_wire::{Detection, TrackStatus};
use thiserror::Error;

use crate::association::Associator;
use crate::config::{AssociationCost, ConfigErrors, TrackerConfig};
use crate::ekf::Estimate;
use crate::policy::{FusionPolicy, InfoSum};
use crate::track::{Track, initial_estimate, measurement_cov};

/// The detections of one sensor frame handed to a step.
#[derive(Debug, Clone, Copy)]
pub struct SensorBatch<'a> {
    /// Configured id of the sensor.
    pub sensor_id: u16,
    /// The frame's sample time, ns (orders batches of one sensor within a step).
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
    /// Tracks deleted after too many misses.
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
    /// (sensor rank, stamp, slice index) of the batches of this step.
    order: Vec<(usize, i64, usize)>,
    /// AEKF: unassigned (position in `order`, candidate) pairs awaiting the birth pass.
    pending: Vec<(usize, Candidate)>,
    /// The usable detections of the batch being processed.
    cand: Vec<Candidate>,
    assoc: Associator,
    next_id: u64,
    last_stamp_ns: Option<i64>,
    stats: TrackerStats,
}

impl Tracker {
    /// Validates `cfg` and allocates every buffer the steps will use.
    pub fn new(cfg: TrackerConfig) -> Result<Self, ConfigErrors> {
        cfg.validate()?;
        let l = cfg.limits;
        let max_dets = l.max_detections_per_batch;
        Ok(Self {
            tracks: Vec::with_capacity(l.max_tracks),
            output: Vec::with_capacity(l.max_tracks),
            output_is_all: false,
            slots: vec![Slot::default(); l.max_tracks],
            order: Vec::with_capacity(l.max_batches_per_step),
            pending: Vec::with_capacity(l.max_batches_per_step * max_dets),
            cand: Vec::with_capacity(max_dets),
            assoc: Associator::with_capacity(l.max_tracks, max_dets),
            next_id: 1,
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
                self.order.push((rank, b.stamp_ns, index));
            } else {
                self.stats.batches_ignored += 1;
            }
        }
        self.order.sort_unstable();

        // 1. Predict (paper: "all existing tracks are first propagated ... and their
        //    missed-observation counters are incremented").
        let dt_s = self
            .last_stamp_ns
            .map_or(0.0, |last| (stamp_ns - last) as f64 * 1e-9);
        for t in &mut self.tracks {
            t.estimate.predict(dt_s, self.cfg.noise);
            t.misses = t.misses.saturating_add(1);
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
            FusionPolicy::Averaged => self.averaged(stamp_ns, batches),
        }

        // 3. Manage.
        let confirm = self.cfg.limits.confirm_hits;
        for (t, slot) in self.tracks.iter_mut().zip(&self.slots) {
            if slot.updated {
                t.hits = t.hits.saturating_add(1);
                t.misses = 0;
                if t.hits >= confirm {
                    t.status = TrackStatus::Confirmed;
                }
            }
        }
        let max_misses = self.cfg.limits.max_misses;
        let before = self.tracks.len();
        self.tracks.retain(|t| t.misses <= max_misses);
        self.stats.deletions += (before - self.tracks.len()) as u64;

        // 4. Output. When every track is confirmed (always, with the paper's `confirm_hits` = 1)
        //    the output is the track table itself, and nothing is copied.
        self.output.clear();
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
        self.last_stamp_ns = Some(stamp_ns);
        self.stats.steps += 1;
        Ok(self.confirmed())
    }

    /// The usable detections of a batch: capped at the limit, invalid ones skipped, each with
    /// its measurement `(z, R)` for the sensor at `rank`. Fills `self.cand`.
    fn candidates(&mut self, rank: usize, dets: &[Detection]) {
        let cap = self.cfg.limits.max_detections_per_batch;
        if dets.len() > cap {
            self.stats.detections_over_capacity += (dets.len() - cap) as u64;
        }
        let sigma_m = self.cfg.sensors[rank].sigma_m;
        self.cand.clear();
        for d in dets.iter().take(cap) {
            if d.validate().is_ok() {
                self.cand.push(Candidate::new(*d, sigma_m));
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
            cfg,
            tracks,
            slots,
            cand,
            assoc,
            stats,
            ..
        } = self;
        let live = &tracks[first_track..];
        let assigned = gated_assign(assoc, live, cand, cfg);
        for a in assigned {
            let ti = first_track + a.track as usize;
            let c = &cand[a.det as usize];
            match tracks[ti].estimate.update(&c.z, &c.r) {
                Ok(()) => {
                    slots[ti].updated = true;
                    stats.updates += 1;
                }
                Err(_) => stats.update_failures += 1,
            }
        }
        for k in 0..self.cand.len() {
            if !self.assoc.det_assigned(k) {
                let det = self.cand[k].det;
                self.birth(stamp_ns, rank, &det);
            }
        }
    }

    /// The AEKF step: associate all batches against the predicted estimates, merge and update,
    /// then the birth pass.
    fn averaged(&mut self, stamp_ns: i64, batches: &[SensorBatch<'_>]) {
        let n_existing = self.tracks.len();
        self.pending.clear();
        for k in 0..self.order.len() {
            let (rank, _, index) = self.order[k];
            self.candidates(rank, batches[index].detections);
            let Self {
                cfg,
                tracks,
                slots,
                cand,
                assoc,
                pending,
                stats,
                ..
            } = self;
            let assigned = gated_assign(assoc, &tracks[..n_existing], cand, cfg);
            for a in assigned {
                let c = &cand[a.det as usize];
                if slots[a.track as usize].info.add(&c.z, &c.r).is_err() {
                    stats.update_failures += 1;
                }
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
            match fused.and_then(|(z, r)| t.estimate.update(&z, &r)) {
                Ok(()) => {
                    slot.updated = true;
                    self.stats.updates += 1;
                }
                Err(_) => self.stats.update_failures += 1,
            }
        }
        // Birth pass: per batch in order, the unassigned detections meet the tracks born so far.
        let mut p = 0;
        while p < self.pending.len() {
            let k = self.pending[p].0;
            self.cand.clear();
            while p < self.pending.len() && self.pending[p].0 == k {
                self.cand.push(self.pending[p].1);
                p += 1;
            }
            self.sequential_pass(stamp_ns, self.order[k].0, n_existing);
        }
    }

    /// Starts a tentative track from `det` if the sensor may and the table has room.
    fn birth(&mut self, stamp_ns: i64, rank: usize, det: &Detection) {
        let sensor = &self.cfg.sensors[rank];
        if !sensor.can_start_tracks {
            return;
        }
        if self.tracks.len() >= self.cfg.limits.max_tracks {
            self.stats.births_dropped += 1;
            return;
        }
        let i = self.tracks.len();
        self.tracks.push(Track {
            id: self.next_id,
            status: TrackStatus::Tentative,
            hits: 0,
            misses: 0,
            estimate: initial_estimate(det, sensor, &self.cfg.init),
            born_sensor: sensor.id,
            born_ns: stamp_ns,
        });
        // The birth detection is this step's association: hits becomes 1 in the manage phase.
        self.slots[i] = Slot {
            updated: true,
            info: InfoSum::default(),
        };
        self.next_id += 1;
        self.stats.births += 1;
    }
}

/// A usable detection with its measurement.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    det: Detection,
    z: Vector2<f64>,
    r: Matrix2<f64>,
}

impl Candidate {
    fn new(det: Detection, sigma_m: f64) -> Self {
        Self {
            z: Vector2::new(det.x_m, det.y_m),
            r: measurement_cov(&det, sigma_m),
            det,
        }
    }
}

/// Gates and assigns `cand` against `tracks` (paper, "Measurement-to-Track Association"): by
/// brute force for small problems, with spatial gating (identical assignments, see
/// [`crate::association`]) once tracks × detections reaches `association.spatial_min_pairs`.
fn gated_assign<'a>(
    assoc: &'a mut Associator,
    tracks: &[Track],
    cand: &[Candidate],
    cfg: &TrackerConfig,
) -> &'a [crate::association::Assignment] {
    // Usually every detection of a batch has the sensor's R; then S depends on the track only.
    if cand.windows(2).all(|w| same_bits(&w[0].r, &w[1].r)) {
        gated_assign_with::<true>(assoc, tracks, cand, cfg)
    } else {
        gated_assign_with::<false>(assoc, tracks, cand, cfg)
    }
}

/// [`gated_assign`], with `SHARED_R` telling whether all of `cand` have the same `R`, bit for bit.
fn gated_assign_with<'a, const SHARED_R: bool>(
    assoc: &'a mut Associator,
    tracks: &[Track],
    cand: &[Candidate],
    cfg: &TrackerConfig,
) -> &'a [crate::association::Assignment] {
    let cost = cfg.association.cost;
    let mut memo = GateMemo::<SHARED_R>::new();
    let d2 = |i: usize, j: usize| memo.cost(i, &tracks[i].estimate, &cand[j], cost);
    if tracks.len().saturating_mul(cand.len()) < cfg.association.spatial_min_pairs {
        return assoc.assign(tracks.len(), |i| tracks[i].id, cand.len(), cfg.gate, d2);
    }
    let r_max = cand
        .iter()
        .map(|c| lambda_max_2x2(c.r[(0, 0)], c.r[(0, 1)], c.r[(1, 1)]))
        .fold(0.0, f64::max);
    assoc.assign_spatial(
        tracks.len(),
        |i| tracks[i].id,
        |i| {
            let e = &tracks[i].estimate;
            (
                e.x[0],
                e.x[1],
                lambda_max_2x2(e.p[(0, 0)], e.p[(0, 1)], e.p[(1, 1)]),
            )
        },
        cand.len(),
        |j| (cand[j].z[0], cand[j].z[1]),
        r_max,
        cfg.gate,
        d2,
    )
}

/// Whether two matrices are equal bit for bit.
fn same_bits(a: &Matrix2<f64>, b: &Matrix2<f64>) -> bool {
    a.iter()
        .zip(b.iter())
        .all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Largest eigenvalue of the symmetric 2×2 matrix `[[a, b], [b, d]]`.
fn lambda_max_2x2(a: f64, b: f64, d: f64) -> f64 {
    0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt()
}

/// `d² = νᵀS⁻¹ν` of a candidate against a track estimate, with the 2×2 inverse written out
/// (`S = [[a, b], [b, d]]`, `S⁻¹ = [[d, −b], [−b, a]] / det`), and `det S`; `None` if `S` is
/// not positive-definite. The reference for [`GateMemo`].
#[cfg(test)]
fn gate_d2_det(e: &Estimate, c: &Candidate) -> Option<(f64, f64)> {
    let (nx, ny) = (c.z[0] - e.x[0], c.z[1] - e.x[1]);
    let a = e.p[(0, 0)] + c.r[(0, 0)];
    let b = e.p[(0, 1)] + c.r[(0, 1)];
    let d = e.p[(1, 1)] + c.r[(1, 1)];
    let det = a * d - b * b;
    (det > 0.0 && a > 0.0).then(|| ((d * nx * nx - 2.0 * b * nx * ny + a * ny * ny) / det, det))
}

/// `(d², assignment cost)` for the association loop, which visits the detections of one track
/// in turn. `S = HP⁻Hᵀ + R`, its determinant and `ln det S` depend only on the track's `P` and
/// the detection's `R`, and one sensor's detections share `R` unless they carry their own
/// covariance, so they are computed once per track (and per `R`, compared bit for bit, unless
/// `SHARED_R` says the whole batch has one `R`) instead of once per pair: the same operations on
/// the same values as `gate_d2_det` (the tests' reference), so the same results, bit for bit. Per pair only `ν` and
/// `νᵀS⁻¹ν` remain. This is the innermost loop of the association.
struct GateMemo<const SHARED_R: bool> {
    /// The track (and, per-detection `R`, the `R`) the memo holds.
    track: usize,
    r: Matrix2<f64>,
    /// `(a, b, d, det S)` of `S = [[a, b], [b, d]]`, or `None` if `S` is not positive-definite
    /// (with `SHARED_R` only).
    s: Option<(f64, f64, f64, f64)>,
    /// `ln det S` (for the likelihood cost).
    ln_det: f64,
}

impl<const SHARED_R: bool> GateMemo<SHARED_R> {
    fn new() -> Self {
        Self {
            track: usize::MAX,
            r: Matrix2::zeros(),
            s: None,
            ln_det: 0.0,
        }
    }

    #[inline(always)]
    fn cost(
        &mut self,
        track: usize,
        e: &Estimate,
        c: &Candidate,
        cost: AssociationCost,
    ) -> Option<(f64, f64)> {
        let likelihood = cost == AssociationCost::Likelihood;
        let s_of = |e: &Estimate| {
            let a = e.p[(0, 0)] + c.r[(0, 0)];
            let b = e.p[(0, 1)] + c.r[(0, 1)];
            let d = e.p[(1, 1)] + c.r[(1, 1)];
            let det = a * d - b * b;
            (det > 0.0 && a > 0.0).then_some((a, b, d, det))
        };
        let (a, b, d, det) = if SHARED_R {
            // One R for the whole batch: S once per track.
            if self.track != track {
                self.track = track;
                self.s = s_of(e);
                if let (Some((_, _, _, det)), true) = (self.s, likelihood) {
                    self.ln_det = det.ln();
                }
            }
            self.s?
        } else {
            // Per-detection R: S per pair, the logarithm once per track and R.
            let s = s_of(e)?;
            if likelihood && (self.track != track || self.r != c.r) {
                self.track = track;
                self.r = c.r;
                self.ln_det = s.3.ln();
            }
            s
        };
        let (nx, ny) = (c.z[0] - e.x[0], c.z[1] - e.x[1]);
        let d2 = (d * nx * nx - 2.0 * b * nx * ny + a * ny * ny) / det;
        Some(if likelihood {
            (d2, d2 + self.ln_det)
        } else {
            (d2, d2)
        })
    }
}

/// `(d², assignment cost)` of a candidate against a track estimate (the reference for
/// [`GateMemo`]).
#[cfg(test)]
fn gate_cost(e: &Estimate, c: &Candidate, cost: AssociationCost) -> Option<(f64, f64)> {
    gate_d2_det(e, c).map(|(d2, det)| match cost {
        AssociationCost::Mahalanobis => (d2, d2),
        AssociationCost::Likelihood => (d2, d2 + det.ln()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ctrv::{Mat5, State};

    #[test]
    fn closed_form_gate_matches_the_ekf_innovation() {
        let mut p = Mat5::identity();
        p[(0, 0)] = 2.0;
        p[(1, 1)] = 0.7;
        p[(0, 1)] = 0.3;
        p[(1, 0)] = 0.3;
        let e = Estimate {
            x: State::new(1.0, -2.0, 3.0, 0.2, 0.0),
            p,
        };
        for det in [
            Detection::at(2.5, -1.0),
            Detection::at(-4.0, 3.0).with_covariance(0.5, -0.2, 0.9),
        ] {
            let c = Candidate::new(det, 0.8);
            let inn = e.innovation(&c.z, &c.r).expect("regular");
            let (d2, det) = gate_d2_det(&e, &c).expect("regular");
            assert!(
                (d2 - inn.d2()).abs() < 1e-12 * inn.d2().max(1.0),
                "{d2} vs {}",
                inn.d2()
            );
            let s = e.p.fixed_view::<2, 2>(0, 0) + c.r;
            assert!((det - s.determinant()).abs() < 1e-12 * det.abs());
            let (_, mahalanobis) =
                gate_cost(&e, &c, AssociationCost::Mahalanobis).expect("regular");
            let (_, likelihood) = gate_cost(&e, &c, AssociationCost::Likelihood).expect("regular");
            assert_eq!(mahalanobis, d2);
            assert!((likelihood - (d2 + s.determinant().ln())).abs() < 1e-12);
            // The memo gives the same values, bit for bit, however it is reused.
            let mut memo = GateMemo::<false>::new();
            for _ in 0..2 {
                assert_eq!(
                    memo.cost(3, &e, &c, AssociationCost::Likelihood),
                    Some((d2, likelihood))
                );
            }
            assert_eq!(
                memo.cost(4, &e, &c, AssociationCost::Mahalanobis),
                Some((d2, d2))
            );
        }
        let singular = Estimate {
            x: e.x,
            p: Mat5::zeros(),
        };
        let c = Candidate {
            r: Matrix2::zeros(),
            ..Candidate::new(Detection::at(0.0, 0.0), 1.0)
        };
        assert_eq!(gate_d2_det(&singular, &c), None);
    }

    /// The memo, as the association loop drives it (the detections of one track after another),
    /// gives the reference values bit for bit: with one R for the batch, and with per-detection
    /// R, some shared, for both costs; and `None` for a track whose S is singular.
    #[test]
    fn gate_memo_is_bit_identical_to_the_reference() {
        let mut rng = crate::synthetic::SplitMix64::new(17);
        let mut estimates = Vec::new();
        for k in 0..6 {
            let mut p = Mat5::identity() * (0.1 + 5.0 * rng.uniform());
            p[(0, 1)] = 0.3 * rng.uniform();
            p[(1, 0)] = p[(0, 1)];
            if k == 4 {
                // Not positive-definite with a zero R.
                p = Mat5::zeros();
            }
            let x = State::new(10.0 * rng.uniform(), 10.0 * rng.uniform(), 3.0, 0.2, 0.0);
            estimates.push(Estimate { x, p });
        }
        let at = |rng: &mut crate::synthetic::SplitMix64| {
            Detection::at(10.0 * rng.uniform(), 10.0 * rng.uniform())
        };
        let shared: Vec<_> = (0..8)
            .map(|_| Candidate {
                r: Matrix2::zeros(),
                ..Candidate::new(at(&mut rng), 1.0)
            })
            .collect();
        let own: Vec<_> = (0..8)
            .map(|k| {
                let d = at(&mut rng);
                let d = if k % 3 == 0 {
                    d
                } else {
                    d.with_covariance(0.2 + (k % 2) as f64, 0.05, 0.4)
                };
                Candidate::new(d, 0.7)
            })
            .collect();
        for cost in [AssociationCost::Likelihood, AssociationCost::Mahalanobis] {
            let mut memo_shared = GateMemo::<true>::new();
            let mut memo_own = GateMemo::<false>::new();
            for (i, e) in estimates.iter().enumerate() {
                for c in &shared {
                    let (got, want) = (memo_shared.cost(i, e, c, cost), gate_cost(e, c, cost));
                    assert_eq!(got.map(bits), want.map(bits), "{cost:?} track {i}");
                    assert_eq!(got.is_none(), i == 4);
                }
                for c in &own {
                    let (got, want) = (memo_own.cost(i, e, c, cost), gate_cost(e, c, cost));
                    assert_eq!(got.map(bits), want.map(bits), "{cost:?} track {i}");
                }
            }
        }
    }

    fn bits((a, b): (f64, f64)) -> (u64, u64) {
        (a.to_bits(), b.to_bits())
    }
}
