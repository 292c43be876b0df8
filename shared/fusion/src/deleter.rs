//! The deleter: a track's lifecycle, the evidence it gathers and the rule that confirms and
//! deletes it (paper, Methods, "Track Management"; the rules beyond the paper are issue 15's),
//! selected by `[confirmation] rule` ([`ConfirmationRule`]).
//!
//! Under every rule each track keeps its counters (also on the wire): `hits`, the steps with at
//! least one associated detection (the birth step counts), and `misses`, the consecutive steps
//! without one; and, on the [`Track`] only, `hit_bits` (bit k: the step k steps ago had an
//! associated detection), `age_steps` (steps lived, the birth step included) and `last_hit_ns`
//! (the time of estimate of its last update, or its birth). A confirmed track stays confirmed
//! until it is deleted. Decisions are taken once per step, after the step's updates (the manage
//! pass): first confirmation, then deletion.
//!
//! - **`hits`** (the paper's, the default): a tentative track is confirmed once its hits reach
//!   `[limits] confirm_hits` (paper: 1, "confirmed immediately after a valid measurement"); a
//!   track whose consecutive misses exceed `[limits] max_misses` is deleted (paper: more than
//!   50, about 5 s).
//! - **`m_of_n`** (the "M-out-of-N" history logic, Blackman & Popoli, *Design and Analysis of
//!   Modern Tracking Systems*, 1999, §6.2): a tentative track is confirmed when at least
//!   `m_hits` of its last `n_steps` steps (N ≤ 64, the low bits of `hit_bits`) had an associated
//!   detection; one that has lived `n_steps` steps without being confirmed is deleted; a
//!   confirmed track is deleted as under `hits` (misses > `max_misses`).
//! - **`score`** (the sequential probability ratio test on the track's log-likelihood ratio,
//!   Blackman & Popoli §6.2; S. Blackman, "Multiple hypothesis tracking for multiple target
//!   tracking", IEEE AES Magazine 19(1), 2004; Bar-Shalom, Willett, Tian, *Tracking and Data
//!   Fusion*, 2011). Each sensor declares its detection probability `P_D`, its clutter density
//!   `β_FA` (false detections per m² per frame) and, for a fixed sensor, its coverage
//!   (`config/sensors.toml`). The score `L` of a track:
//!   - at birth from a detection of sensor s: `L = ln(P_D,s · β_NT / β_FA,s)` (β_NT:
//!     `new_target_per_m2`), or `initial_score` when configured; the frame that started the
//!     track adds nothing more;
//!   - per frame (batch) of a sensor the method uses, in the order the tracker applies them, for
//!     each track that existed before the frame: with an associated detection,
//!     `ΔL = ln P_D − ln β_FA − ln(2π √det S) − d²/2`, with `d²` and `S = HPHᵀ + R` of the pair as
//!     the association saw them (SEKF: the estimate after the earlier frames' updates; AEKF: the
//!     prediction); without one, when the track's position lies inside the sensor's coverage,
//!     `ΔL = ln(1 − P_D)`; a sensor that declares no coverage (one on a moving platform, whose
//!     view the tracker does not know) never counts a miss, only its detections;
//!   - confirmed once `L ≥ ln((1 − β)/α)` (α: `false_confirm_prob`, β: `true_delete_prob`);
//!   - a tentative track is deleted once `L ≤ ln(β/(1 − α))`; a confirmed one once `L` has
//!     fallen more than `confirmed_drop` below its running maximum (the maximum over the ends
//!     of its steps, since birth);
//!   - any track is deleted once the step stamp lies more than `max_coast_s` (confirmed) or
//!     `tentative_max_coast_s` (tentative) after its `last_hit_ns`; a confirmed track outside
//!     the coverage of every sensor that declares one, more than `outside_max_coast_s` (when
//!     set) after it: it has left the fixed sensors' view (a vehicle gone past the radar's
//!     field of view), and only a moving sensor's chance detection could still update it.
//!
//! Under every rule, a confirmed track whose position standard deviation along its most
//! uncertain axis exceeds `[confirmation] max_position_sd_m` (when set) is deleted: coasted that
//! long, its gate spans lanes and it follows whatever falls into it. (A tentative track is
//! spared: one born without a speed is that uncertain until its second detection.)
//!
//! Everything is a function of the tracker's inputs in their applied order: deterministic, and
//! kept on the [`Track`] (which is `Copy`), so a tracker snapshot restores it exactly.

use roadfuse_wire::TrackStatus;

use crate::config::{
    ConfirmationRule, Coverage, MotionClass, MotionDetect, Occlusion, RangeFalloff, SensorConfig,
    TrackerConfig,
};
use crate::motion::{PX, PY, V, YAW};
use crate::track::Track;

/// The rule in force, with its thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// The paper's hit count.
    Hits {
        /// Hits at which a tentative track is confirmed.
        confirm_hits: u32,
        /// A track is deleted once its consecutive misses exceed this.
        max_misses: u32,
    },
    /// M of the last N steps.
    MOfN {
        /// Steps with a detection that confirm (M).
        m_hits: u32,
        /// The window, steps (N ≤ 64).
        n_steps: u32,
        /// A confirmed track is deleted once its consecutive misses exceed this.
        max_misses: u32,
    },
    /// The SPRT track score.
    Score(ScoreRule),
}

/// The thresholds of the `score` rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreRule {
    /// Confirmation threshold `ln((1 − β)/α)`.
    pub confirm_at: f64,
    /// Tentative deletion threshold `ln(β/(1 − α))`.
    pub delete_at: f64,
    /// A confirmed track is deleted once its score is more than this below its maximum.
    pub drop: f64,
    /// Longest time without an associated detection for a confirmed track, ns.
    pub max_coast_ns: i64,
    /// Longest time without an associated detection for a tentative track, ns.
    pub tentative_max_coast_ns: i64,
    /// Longest for a confirmed track outside every declared coverage, ns (`max_coast_ns` when
    /// unset).
    pub outside_max_coast_ns: i64,
}

/// A sensor's evidence terms for the `score` rule, precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorEvidence {
    /// `ln P_D − ln β_FA − ln 2π`: the detection term without `S` and `d²`.
    pub hit_const: f64,
    /// `ln(1 − P_D)`: a miss inside the coverage.
    pub miss: f64,
    /// The score of a track born from this sensor's detection.
    pub birth: f64,
    /// Where the sensor sees; `None`: its misses are not counted.
    pub coverage: Option<Coverage>,
    /// The terms for standing and receding tracks, when the sensor's P_D depends on motion.
    pub by_motion: Option<MotionTerms>,
    /// P_D that depends on where the track is (occlusion, range), when the sensor declares it.
    pub situated: Option<Situated>,
}

/// [`SensorEvidence`]'s terms for a sensor whose P_D depends on where the track is
/// (`occlusion`, `p_detect_falloff`): computed per track and frame from these.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Situated {
    /// The sensor's position (its coverage's): where lines of sight and ranges start.
    pub from: (f64, f64),
    /// P_D of a track in plain view at zero range, moving otherwise, standing, receding (the
    /// P_D of its motion when the sensor declares one).
    pub p_class: [f64; 3],
    /// `ln β_FA + ln 2π`.
    pub ln_clutter_2pi: f64,
    /// The occlusion declaration.
    pub occlusion: Option<Occlusion>,
    /// The fall with range.
    pub falloff: Option<RangeFalloff>,
}

/// Smallest P_D a situated term is computed with (a hidden vehicle at the end of the range is
/// still detected now and then; `ln 0` would not be a score).
const MIN_SITUATED_P: f64 = 1e-4;

/// Index of a class in [`Situated::p_class`].
fn class_index(c: MotionClass) -> usize {
    match c {
        MotionClass::Other => 0,
        MotionClass::Standing => 1,
        MotionClass::Receding => 2,
    }
}

/// [`SensorEvidence`]'s terms for a sensor with `p_detect_by_motion`: the detection and miss
/// terms of each P_D, and what decides which applies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionTerms {
    /// The declaration.
    pub detect: MotionDetect,
    /// The sensor's position (its coverage's), for "away from it".
    pub from: (f64, f64),
    /// `(hit_const, miss)` for a standing track.
    pub standing: (f64, f64),
    /// `(hit_const, miss)` for a receding track.
    pub receding: (f64, f64),
}

/// `(ln P_D − ln β_FA − ln 2π, ln(1 − P_D))`.
fn terms_of(p_detect: f64, clutter_per_m2: f64) -> (f64, f64) {
    (
        p_detect.ln() - clutter_per_m2.ln() - core::f64::consts::TAU.ln(),
        (1.0 - p_detect).ln(),
    )
}

impl SensorEvidence {
    /// The terms of a sensor with detection probability `p_detect` and clutter density
    /// `clutter_per_m2` (false detections per m² per frame), whose tracks start at `birth`.
    pub fn new(p_detect: f64, clutter_per_m2: f64, coverage: Option<Coverage>, birth: f64) -> Self {
        let (hit_const, miss) = terms_of(p_detect, clutter_per_m2);
        Self {
            hit_const,
            miss,
            birth,
            coverage,
            by_motion: None,
            situated: None,
        }
    }

    /// With a P_D that depends on where the track is: lower behind another track
    /// ([`Occlusion`]) and falling with range ([`RangeFalloff`]); after [`Self::with_motion`]
    /// when that is declared too (the situated P_D is the motion's times the factors). Nothing
    /// changes when both are `None`.
    pub fn situated(
        mut self,
        occlusion: Option<Occlusion>,
        falloff: Option<RangeFalloff>,
        p_detect: f64,
        clutter_per_m2: f64,
    ) -> Self {
        if occlusion.is_none() && falloff.is_none() {
            return self;
        }
        let p = |class| {
            self.by_motion
                .map_or(p_detect, |m| m.detect.p_of(class, p_detect))
        };
        self.situated = Some(Situated {
            from: self.coverage.map_or((0.0, 0.0), |c| (c.east_m, c.north_m)),
            p_class: [
                MotionClass::Other,
                MotionClass::Standing,
                MotionClass::Receding,
            ]
            .map(p),
            ln_clutter_2pi: clutter_per_m2.ln() + core::f64::consts::TAU.ln(),
            occlusion,
            falloff,
        });
        self
    }

    /// The situated P_D of a track with state `x` (`hidden`: behind another track).
    #[inline]
    fn p_situated(&self, s: &Situated, x: &[f64], hidden: bool) -> f64 {
        let mut p = s.p_class[class_index(self.class_of(x))];
        if let Some(f) = &s.falloff {
            p *= f.factor((x[PX] - s.from.0).hypot(x[PY] - s.from.1));
        }
        if hidden && let Some(o) = &s.occlusion {
            p *= o.factor;
        }
        p.max(MIN_SITUATED_P)
    }

    /// The motion class of a track with state `x` (always `Other` without `p_detect_by_motion`).
    #[inline]
    fn class_of(&self, x: &[f64]) -> MotionClass {
        match &self.by_motion {
            Some(m) => m.detect.class(m.from, x[PX], x[PY], x[V], x[YAW]),
            None => MotionClass::Other,
        }
    }

    /// The price of leaving a track without this sensor's detection under
    /// [`crate::config::AssignmentMethod::Gnn`]: `K = 2 ln(P_D / ((1 − P_D) 2π β_FA))` =
    /// `2 (hit_const − miss)`, the cost `d² + ln det S` at which a pair's likelihood ratio
    /// against "missed, and the detection is clutter" is 1.
    pub fn miss_price(&self) -> f64 {
        2.0 * (self.hit_const - self.miss)
    }

    /// With a P_D that depends on the track's motion (see [`MotionDetect`]).
    pub fn with_motion(mut self, detect: MotionDetect, p_detect: f64, clutter_per_m2: f64) -> Self {
        let of = |class| terms_of(detect.p_of(class, p_detect), clutter_per_m2);
        self.by_motion = Some(MotionTerms {
            detect,
            from: self.coverage.map_or((0.0, 0.0), |c| (c.east_m, c.north_m)),
            standing: of(MotionClass::Standing),
            receding: of(MotionClass::Receding),
        });
        self
    }

    /// `(hit_const, miss)` for a track with state `x` (east, north, speed, heading first).
    #[inline]
    fn terms_for(&self, x: &[f64]) -> (f64, f64) {
        let Some(m) = &self.by_motion else {
            return (self.hit_const, self.miss);
        };
        match m.detect.class(m.from, x[PX], x[PY], x[V], x[YAW]) {
            MotionClass::Standing => m.standing,
            MotionClass::Receding => m.receding,
            MotionClass::Other => (self.hit_const, self.miss),
        }
    }

    /// [`Self::hit`] for a track with state `x`: with the P_D of its motion and, with a range
    /// falloff, of its range (a detection is not asked whether it was hidden: it was not).
    #[inline]
    pub fn hit_for(&self, x: &[f64], d2: f64, ln_det_s: f64) -> f64 {
        let hit_const = match &self.situated {
            Some(s) if s.falloff.is_some() => self.p_situated(s, x, false).ln() - s.ln_clutter_2pi,
            _ => self.terms_for(x).0,
        };
        hit_const - 0.5 * ln_det_s - 0.5 * d2
    }

    /// [`Self::missed_at`] for a track with state `x`: with the P_D of its motion, and when it
    /// is `hidden` behind another track and the sensor declares its occlusion, that P_D times
    /// the occlusion factor.
    #[inline]
    pub fn missed_for(&self, x: &[f64], hidden: bool) -> f64 {
        match (&self.coverage, &self.situated) {
            (Some(c), _) if !c.contains(x[PX], x[PY]) => 0.0,
            (Some(_), Some(s)) => (1.0 - self.p_situated(s, x, hidden)).ln(),
            (Some(_), None) => self.terms_for(x).1,
            (None, _) => 0.0,
        }
    }

    /// Whether the track `tracks[i]` is hidden from this sensor behind another confirmed track
    /// of `tracks` (false for a sensor without `occlusion`, and outside its coverage).
    pub fn hidden(&self, tracks: &[Track], i: usize) -> bool {
        let (Some(s), Some(c), Some(t)) = (&self.situated, &self.coverage, tracks.get(i)) else {
            return false;
        };
        let Some(o) = &s.occlusion else {
            return false;
        };
        let p = (t.estimate.x[PX], t.estimate.x[PY]);
        c.contains(p.0, p.1)
            && tracks.iter().enumerate().any(|(j, u)| {
                j != i
                    && u.status == TrackStatus::Confirmed
                    && o.hides(s.from, p, (u.estimate.x[PX], u.estimate.x[PY]))
            })
    }

    /// `ΔL` of an associated detection with squared Mahalanobis distance `d2` and innovation
    /// covariance of log-determinant `ln_det_s`: `ln P_D − ln β_FA − ln(2π √det S) − d²/2`.
    #[inline]
    pub fn hit(&self, d2: f64, ln_det_s: f64) -> f64 {
        self.hit_const - 0.5 * ln_det_s - 0.5 * d2
    }

    /// `ΔL` of a frame without a detection for a track at (`east_m`, `north_m`): `ln(1 − P_D)`
    /// inside the coverage, else (and for a sensor without one) 0.
    #[inline]
    pub fn missed_at(&self, east_m: f64, north_m: f64) -> f64 {
        match &self.coverage {
            Some(c) if c.contains(east_m, north_m) => self.miss,
            _ => 0.0,
        }
    }
}

/// The birth score of a track from `sensor` under `cfg`: `initial_score`, else
/// `ln(P_D β_NT / β_FA)`; 0 for a sensor without evidence parameters (unused then).
fn birth_score(cfg: &TrackerConfig, sensor: &SensorConfig) -> f64 {
    let c = &cfg.confirmation;
    match (c.initial_score, sensor.p_detect, sensor.clutter_per_m2) {
        (Some(l), _, _) => l,
        (None, Some(p), Some(b)) => (p * c.new_target_per_m2 / b).ln(),
        _ => 0.0,
    }
}

/// Confirmation and deletion: the rule and, for the `score` rule, each sensor's evidence terms
/// in the tracker's sensor order.
#[derive(Debug, Clone, PartialEq)]
pub struct Deleter {
    rule: Rule,
    sensors: Vec<SensorEvidence>,
    /// A track whose position variance along its most uncertain axis exceeds this is deleted,
    /// m² (`max_position_sd_m` squared; infinite when unset).
    max_position_var_m2: f64,
}

fn secs_to_ns(s: f64) -> i64 {
    // Validated to at most an hour: the product fits.
    (s * 1e9).round() as i64
}

impl Deleter {
    /// The rule of `cfg` (allocates the per-sensor table once).
    pub fn new(cfg: &TrackerConfig) -> Self {
        let c = &cfg.confirmation;
        let l = &cfg.limits;
        let rule = match c.rule {
            ConfirmationRule::Hits => Rule::Hits {
                confirm_hits: l.confirm_hits,
                max_misses: l.max_misses,
            },
            ConfirmationRule::MOfN => Rule::MOfN {
                m_hits: c.m_hits,
                n_steps: c.n_steps,
                max_misses: l.max_misses,
            },
            ConfirmationRule::Score => Rule::Score(ScoreRule {
                confirm_at: c.confirm_threshold(),
                delete_at: c.delete_threshold(),
                drop: c.confirmed_drop,
                max_coast_ns: secs_to_ns(c.max_coast_s),
                tentative_max_coast_ns: secs_to_ns(c.tentative_max_coast_s),
                outside_max_coast_ns: secs_to_ns(c.outside_max_coast_s.unwrap_or(c.max_coast_s)),
            }),
        };
        let sensors = cfg
            .sensors
            .iter()
            .map(|s| match (s.p_detect, s.clutter_per_m2) {
                (Some(p), Some(b)) => {
                    let mut e = SensorEvidence::new(p, b, s.coverage, birth_score(cfg, s));
                    if let Some(m) = s.p_detect_by_motion {
                        e = e.with_motion(m, p, b);
                    }
                    e.situated(s.occlusion, s.p_detect_falloff, p, b)
                }
                _ => SensorEvidence {
                    hit_const: 0.0,
                    miss: 0.0,
                    birth: birth_score(cfg, s),
                    coverage: None,
                    by_motion: None,
                    situated: None,
                },
            })
            .collect();
        let max_position_var_m2 = c.max_position_sd_m.map_or(f64::INFINITY, |m| m * m);
        Self {
            rule,
            sensors,
            max_position_var_m2,
        }
    }

    /// The paper's rule with these thresholds (no sensor evidence).
    pub fn hits(confirm_hits: u32, max_misses: u32) -> Self {
        Self {
            rule: Rule::Hits {
                confirm_hits,
                max_misses,
            },
            sensors: Vec::new(),
            max_position_var_m2: f64::INFINITY,
        }
    }

    /// The rule in force.
    pub fn rule(&self) -> &Rule {
        &self.rule
    }

    /// Whether the rule scores frames (then the tracker reports each frame's evidence).
    #[inline]
    pub fn scores(&self) -> bool {
        matches!(self.rule, Rule::Score(_))
    }

    /// The evidence terms of the sensor at `rank` in the tracker's order (score rule).
    pub fn sensor(&self, rank: usize) -> Option<&SensorEvidence> {
        self.sensors.get(rank)
    }

    /// Starts the lifecycle of a track just born from a detection of the sensor at `rank`: its
    /// score and running maximum (score rule; 0 otherwise).
    pub fn born(&self, t: &mut Track, rank: usize) {
        let l = match self.rule {
            Rule::Score(_) => self.sensors.get(rank).map_or(0.0, |s| s.birth),
            _ => 0.0,
        };
        t.score = l;
        t.score_max = l;
    }

    /// A frame of the sensor at `rank` associated a detection with `t` (score rule): adds
    /// `ΔL` of the pair's `d2` and `ln det S`. A non-finite term (impossible for a gated pair)
    /// leaves the score alone.
    #[inline]
    pub fn frame_hit(&self, t: &mut Track, rank: usize, d2: f64, ln_det_s: f64) {
        if let (Rule::Score(_), Some(s)) = (self.rule, self.sensors.get(rank)) {
            let dl = s.hit_for(t.estimate.x.as_slice(), d2, ln_det_s);
            if dl.is_finite() {
                t.score += dl;
            }
        }
    }

    /// A frame of the sensor at `rank` associated nothing with `t` (score rule): `ln(1 − P_D)`
    /// when the track lies inside the sensor's coverage, with the hidden P_D when it is
    /// `hidden` ([`Self::hidden`]).
    #[inline]
    pub fn frame_miss(&self, t: &mut Track, rank: usize, hidden: bool) {
        if let (Rule::Score(_), Some(s)) = (self.rule, self.sensors.get(rank)) {
            t.score += s.missed_for(t.estimate.x.as_slice(), hidden);
        }
    }

    /// Whether the sensor at `rank` sees `tracks[i]` hidden behind another confirmed track
    /// (score rule, a sensor that declares its occlusion).
    pub fn hidden(&self, rank: usize, tracks: &[Track], i: usize) -> bool {
        matches!(self.rule, Rule::Score(_))
            && self.sensors.get(rank).is_some_and(|s| s.hidden(tracks, i))
    }

    /// A prediction without (yet) an observation: one more miss.
    #[inline]
    pub fn missed(&self, t: &mut Track) {
        t.misses = t.misses.saturating_add(1);
    }

    /// The end of a step (the manage pass): the counters (`updated`: the track had an
    /// associated detection this step, or was born in it), the score's running maximum, and
    /// confirmation.
    #[inline]
    pub fn end_step(&self, t: &mut Track, updated: bool) {
        t.age_steps = t.age_steps.saturating_add(1);
        t.hit_bits = (t.hit_bits << 1) | u64::from(updated);
        if updated {
            t.hits = t.hits.saturating_add(1);
            t.misses = 0;
        }
        t.score_max = t.score_max.max(t.score);
        if t.status != TrackStatus::Confirmed && self.confirms(t) {
            t.status = TrackStatus::Confirmed;
        }
    }

    /// Whether the rule confirms `t` as its counters and score stand.
    fn confirms(&self, t: &Track) -> bool {
        match self.rule {
            Rule::Hits { confirm_hits, .. } => t.hits >= confirm_hits,
            Rule::MOfN {
                m_hits, n_steps, ..
            } => (t.hit_bits & window(n_steps)).count_ones() >= m_hits,
            Rule::Score(s) => t.score >= s.confirm_at,
        }
    }

    /// Whether `t` is to be deleted at the end of the step at `stamp_ns`.
    #[inline]
    pub fn expired(&self, t: &Track, stamp_ns: i64) -> bool {
        let confirmed = t.status == TrackStatus::Confirmed;
        if confirmed
            && self.max_position_var_m2.is_finite()
            && largest_position_variance(&t.estimate.p) > self.max_position_var_m2
        {
            return true;
        }
        match self.rule {
            Rule::Hits { max_misses, .. } => t.misses > max_misses,
            Rule::MOfN {
                n_steps,
                max_misses,
                ..
            } => t.misses > max_misses || (!confirmed && t.age_steps >= n_steps),
            Rule::Score(s) => {
                let coast_ns = stamp_ns.saturating_sub(t.last_hit_ns);
                if confirmed {
                    let max_coast_ns = if coast_ns > s.outside_max_coast_ns && self.outside(t) {
                        s.outside_max_coast_ns
                    } else {
                        s.max_coast_ns
                    };
                    t.score < t.score_max - s.drop || coast_ns > max_coast_ns
                } else {
                    t.score <= s.delete_at || coast_ns > s.tentative_max_coast_ns
                }
            }
        }
    }

    /// Whether `t` lies outside the coverage of every sensor that declares one (false when
    /// none does).
    fn outside(&self, t: &Track) -> bool {
        let (e, n) = (t.estimate.x[PX], t.estimate.x[PY]);
        let mut declared = self.sensors.iter().filter_map(|s| s.coverage).peekable();
        declared.peek().is_some() && declared.all(|c| !c.contains(e, n))
    }

    /// Deletes the expired tracks at the end of the step at `stamp_ns`, keeping the order of
    /// the others; returns how many went.
    pub fn sweep(&self, tracks: &mut Vec<Track>, stamp_ns: i64) -> usize {
        let before = tracks.len();
        tracks.retain(|t| !self.expired(t, stamp_ns));
        before - tracks.len()
    }
}

/// The larger eigenvalue of the position block of `p` (m²): `(a + d)/2 + √(((a − d)/2)² + b²)`
/// for the block `[[a, b], [b, d]]`.
fn largest_position_variance(p: &crate::motion::Mat5) -> f64 {
    let (a, b, d) = (p[(PX, PX)], 0.5 * (p[(PX, PY)] + p[(PY, PX)]), p[(PY, PY)]);
    0.5 * (a + d) + (0.25 * (a - d) * (a - d) + b * b).sqrt()
}

/// The low `n` bits (n ≤ 64).
fn window(n: u32) -> u64 {
    if n >= 64 { u64::MAX } else { (1u64 << n) - 1 }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::bundled;
    use crate::config::{ConfirmationOptions, Method};
    use crate::ekf::Estimate;
    use crate::motion::{Mat5, State};

    fn track(id: u64, hits: u32, misses: u32) -> Track {
        Track {
            id,
            status: TrackStatus::Tentative,
            hits,
            misses,
            estimate: Estimate {
                x: State::zeros(),
                p: Mat5::identity(),
            },
            born_sensor: 1,
            born_ns: 0,
            estimate_ns: 0,
            modes: None,
            score: 0.0,
            score_max: 0.0,
            hit_bits: 0,
            age_steps: 0,
            last_hit_ns: 0,
        }
    }

    /// A step: the miss counted at prediction, then the manage pass.
    fn step(d: &Deleter, t: &mut Track, updated: bool) {
        d.missed(t);
        d.end_step(t, updated);
    }

    #[test]
    fn confirmation_after_confirm_hits_and_deletion_after_max_misses() {
        let d = Deleter::hits(3, 2);
        let mut t = track(1, 0, 0);
        for k in 1..=3 {
            d.missed(&mut t);
            assert_eq!(t.misses, 1);
            d.end_step(&mut t, true);
            assert_eq!((t.hits, t.misses), (k, 0));
            let want = if k >= 3 {
                TrackStatus::Confirmed
            } else {
                TrackStatus::Tentative
            };
            assert_eq!(t.status, want, "after {k} hits");
        }
        // Two misses are kept, the third deletes.
        let mut tracks = vec![
            track(1, 1, 2),
            track(2, 1, 3),
            track(3, 4, 0),
            track(4, 1, 9),
        ];
        assert_eq!(d.sweep(&mut tracks, 0), 2);
        let ids: Vec<_> = tracks.iter().map(|t| t.id).collect();
        assert_eq!(ids, [1, 3], "order kept");
        let mut u = track(5, u32::MAX, u32::MAX);
        d.missed(&mut u);
        d.end_step(&mut u, true);
        assert_eq!((u.hits, u.misses), (u32::MAX, 0), "counters saturate");
    }

    #[test]
    fn paper_limits() {
        let cfg = bundled::tracker_config(Method::Sekf, "full").expect("valid");
        let d = Deleter::new(&cfg);
        assert_eq!(
            *d.rule(),
            Rule::Hits {
                confirm_hits: 1,
                max_misses: 50
            }
        );
        assert!(!d.scores());
        assert!(!d.expired(&track(1, 1, 50), 0) && d.expired(&track(1, 1, 51), 0));
    }

    #[test]
    fn m_of_n_confirms_on_the_window_and_drops_stale_tentatives() {
        let d = Deleter {
            rule: Rule::MOfN {
                m_hits: 2,
                n_steps: 3,
                max_misses: 4,
            },
            sensors: Vec::new(),
            max_position_var_m2: f64::INFINITY,
        };
        // Hit (birth), miss, hit: 2 of the last 3 at the third step.
        let mut t = track(1, 0, 0);
        for (k, hit) in [true, false].into_iter().enumerate() {
            step(&d, &mut t, hit);
            assert_eq!(t.status, TrackStatus::Tentative, "step {k}");
            assert!(!d.expired(&t, 0), "step {k}");
        }
        step(&d, &mut t, true);
        assert_eq!(
            (t.status, t.hit_bits, t.age_steps),
            (TrackStatus::Confirmed, 0b101, 3)
        );
        // Confirmed: only max_misses deletes (the fifth consecutive miss).
        for m in 1..=5 {
            step(&d, &mut t, false);
            assert_eq!(t.status, TrackStatus::Confirmed);
            assert_eq!(d.expired(&t, 0), m == 5, "{m} misses");
        }
        // Hit, miss, miss: one of three, and three steps old: deleted.
        let mut u = track(2, 0, 0);
        step(&d, &mut u, true);
        step(&d, &mut u, false);
        assert!(!d.expired(&u, 0));
        step(&d, &mut u, false);
        assert_eq!((u.status, u.hit_bits), (TrackStatus::Tentative, 0b100));
        assert!(d.expired(&u, 0));
        // Hits older than the window do not count: 1 0 0 1 has one hit in its last three.
        let mut w = track(3, 0, 0);
        w.hit_bits = 0b100;
        w.age_steps = 1; // (not yet stale, for this check)
        d.end_step(&mut w, true);
        assert_eq!(w.status, TrackStatus::Tentative);
        assert_eq!(window(3), 0b111);
        assert_eq!(window(64), u64::MAX);
    }

    #[test]
    fn score_terms_by_hand() {
        // P_D = 0.9, β_FA = 1e-4 /m², d² = 2, det S = 4:
        // ΔL = ln 0.9 − ln 1e-4 − ln(2π·√4) − 2/2
        //    = −0.105360516 + 9.210340372 − 2.531024247 − 1 = 5.573955609.
        let s = SensorEvidence::new(0.9, 1e-4, None, 0.0);
        assert!((s.hit(2.0, 4.0_f64.ln()) - 5.573_955_609_349).abs() < 1e-9);
        // A miss: ln(1 − 0.9) = −ln 10 = −2.302585093; none without coverage.
        assert!((s.miss + core::f64::consts::LN_10).abs() < 1e-12);
        assert_eq!(s.missed_at(0.0, 0.0), 0.0);
        let cov = Coverage {
            range_m: 50.0,
            half_fov_deg: 30.0,
            boresight_deg: 90.0, // facing east
            east_m: 0.0,
            north_m: 0.0,
        };
        let s = SensorEvidence::new(0.9, 1e-4, Some(cov), 0.0);
        assert_eq!(s.missed_at(40.0, 0.0), s.miss, "on the boresight");
        assert_eq!(s.missed_at(40.0, 23.0), s.miss, "29.9° off");
        assert_eq!(s.missed_at(40.0, 23.2), 0.0, "30.1° off");
        assert_eq!(s.missed_at(51.0, 0.0), 0.0, "beyond range");
        assert_eq!(s.missed_at(-40.0, 0.0), 0.0, "behind");
        // SPRT thresholds with α = 1e-6, β = 0.1: ln(0.9e6) = 13.710150042,
        // ln(0.1/0.999999) = −2.302584093.
        let c = ConfirmationOptions::default();
        assert!((c.confirm_threshold() - 13.710_150_042_306).abs() < 1e-9);
        assert!((c.delete_threshold() - (-2.302_584_092_994)).abs() < 1e-9);
    }

    #[test]
    fn a_motion_dependent_p_d_scores_standing_and_receding_tracks_with_their_own_terms() {
        // A radar at (10, 0) facing east, P_D 0.6, 0.03 standing, 0.09 receding, β_FA 1e-4.
        let cov = Coverage {
            range_m: 100.0,
            half_fov_deg: 60.0,
            boresight_deg: 90.0,
            east_m: 10.0,
            north_m: 0.0,
        };
        let detect = MotionDetect {
            standing: Some(0.03),
            standing_below_mps: 0.5,
            receding: Some(0.09),
        };
        let s = SensorEvidence::new(0.6, 1e-4, Some(cov), 0.0).with_motion(detect, 0.6, 1e-4);
        // State: east, north, speed, heading (from east), yaw rate.
        let approaching = [50.0, 0.0, 10.0, std::f64::consts::PI, 0.0];
        let receding = [50.0, 0.0, 10.0, 0.0, 0.0];
        let reversing_toward = [50.0, 0.0, -3.0, 0.0, 0.0];
        let standing = [50.0, 0.0, 0.2, 0.0, 0.0];
        let outside = [-50.0, 0.0, 0.2, 0.0, 0.0];
        // Misses: ln(1 − P_D) of the track's class; nothing outside the coverage.
        assert_eq!(s.missed_for(&approaching, false), 0.4f64.ln());
        assert_eq!(s.missed_for(&reversing_toward, false), 0.4f64.ln());
        assert_eq!(s.missed_for(&receding, false), 0.91f64.ln());
        assert_eq!(s.missed_for(&standing, false), 0.97f64.ln());
        assert_eq!(s.missed_for(&outside, false), 0.0);
        // Hits: ln P_D − ln β_FA − ln 2π − ½ ln det S − ½ d², with the class's P_D.
        let hit = |p: f64| p.ln() - 1e-4f64.ln() - std::f64::consts::TAU.ln() - 0.5 - 1.0;
        assert!((s.hit_for(&approaching, 2.0, 1.0) - hit(0.6)).abs() < 1e-12);
        assert!((s.hit_for(&receding, 2.0, 1.0) - hit(0.09)).abs() < 1e-12);
        assert!((s.hit_for(&standing, 2.0, 1.0) - hit(0.03)).abs() < 1e-12);
        // Without the declaration every class has the base terms.
        let plain = SensorEvidence::new(0.6, 1e-4, Some(cov), 0.0);
        assert_eq!(plain.missed_for(&standing, false), 0.4f64.ln());
        assert_eq!(plain.hit_for(&receding, 2.0, 1.0), plain.hit(2.0, 1.0));
    }

    #[test]
    fn score_rule_confirms_drops_and_times_out() {
        let s = SensorEvidence::new(0.9, 1e-4, None, 1.0);
        let d = Deleter {
            rule: Rule::Score(ScoreRule {
                confirm_at: 10.0,
                delete_at: -2.0,
                drop: 5.0,
                max_coast_ns: 3_000,
                tentative_max_coast_ns: 1_000,
                outside_max_coast_ns: 3_000,
            }),
            sensors: vec![s],
            max_position_var_m2: f64::INFINITY,
        };
        let mut t = track(1, 0, 0);
        d.born(&mut t, 0);
        assert_eq!((t.score, t.score_max), (1.0, 1.0));
        // d² = 0, det S = 1: ΔL = hit_const = ln 0.9 + ln 1e4 − ln 2π = 7.267 per hit.
        d.frame_hit(&mut t, 0, 0.0, 0.0);
        d.end_step(&mut t, true);
        assert_eq!(t.status, TrackStatus::Tentative, "8.27 < 10");
        d.frame_hit(&mut t, 0, 0.0, 0.0);
        d.end_step(&mut t, true);
        assert_eq!(t.status, TrackStatus::Confirmed, "15.53 ≥ 10");
        assert!((t.score_max - (1.0 + 2.0 * s.hit_const)).abs() < 1e-12);
        let top = t.score_max;
        // Falling 5 below the maximum deletes a confirmed track; exactly 5 does not.
        t.score = top - 5.0;
        assert!(!d.expired(&t, 0));
        t.score = top - 5.001;
        assert!(d.expired(&t, 0));
        // Stays confirmed however low the score goes, until deleted.
        d.end_step(&mut t, false);
        assert_eq!(t.status, TrackStatus::Confirmed);
        // Coasting: more than 3 µs since the last hit (at 0) deletes a confirmed track.
        t.score = t.score_max;
        assert!(!d.expired(&t, 3_000) && d.expired(&t, 3_001));
        // A tentative track: at or below −2, or more than 1 µs without a hit.
        let mut u = track(2, 0, 0);
        d.born(&mut u, 0);
        assert!(!d.expired(&u, 1_000) && d.expired(&u, 1_001));
        u.score = -2.0;
        assert!(d.expired(&u, 0));
        u.score = -1.999;
        assert!(!d.expired(&u, 0));
    }

    #[test]
    fn a_hidden_or_distant_track_misses_at_its_situated_p_d() {
        // Radar at the origin facing west (compass 270°), 180 m, ±40°; P_D 0.6 head-on at zero
        // range, 0.09 receding, hidden x0.1, falling as 1 − (r/180)².
        let cov = Coverage {
            range_m: 180.0,
            half_fov_deg: 40.0,
            boresight_deg: 270.0,
            east_m: 0.0,
            north_m: 0.0,
        };
        let detect = MotionDetect {
            standing: None,
            standing_below_mps: 0.5,
            receding: Some(0.09),
        };
        let occ = Occlusion {
            factor: 0.1,
            half_width_m: 1.0,
        };
        let fall = RangeFalloff {
            range_m: 180.0,
            exponent: 2.0,
        };
        let beta = 1e-4;
        let s = SensorEvidence::new(0.6, beta, Some(cov), 0.0)
            .with_motion(detect, 0.6, beta)
            .situated(Some(occ), Some(fall), 0.6, beta);
        // Approaching (heading east, toward the radar) at 90 m: P_D = 0.6 · 0.75 = 0.45.
        let approaching = [-90.0, 0.0, 10.0, 0.0, 0.0];
        let receding = [-90.0, 0.0, 10.0, std::f64::consts::PI, 0.0];
        assert!((s.missed_for(&approaching, false) - 0.55f64.ln()).abs() < 1e-12);
        assert!((s.missed_for(&approaching, true) - 0.955f64.ln()).abs() < 1e-12);
        assert!((s.missed_for(&receding, false) - (1.0 - 0.09 * 0.75f64).ln()).abs() < 1e-12);
        // A detection: ln P_D(r) − ln β − ln 2π − ½ ln det S − ½ d².
        let hit = 0.45f64.ln() - beta.ln() - std::f64::consts::TAU.ln() - 0.5 - 1.0;
        assert!((s.hit_for(&approaching, 2.0, 1.0) - hit).abs() < 1e-12);
        // Outside the coverage nothing; without either declaration the plain terms, unchanged.
        assert_eq!(s.missed_for(&[90.0, 0.0, 10.0, 0.0, 0.0], true), 0.0);
        let plain = SensorEvidence::new(0.6, beta, Some(cov), 0.0).situated(None, None, 0.6, beta);
        assert_eq!(plain, SensorEvidence::new(0.6, beta, Some(cov), 0.0));

        // Who hides whom: three confirmed tracks in one lane toward the radar, and a tentative
        // one in front of the third in the next lane.
        let at = |east_m: f64, north_m: f64, confirmed: bool| {
            let mut t = track(1, 1, 0);
            t.estimate.x[PX] = east_m;
            t.estimate.x[PY] = north_m;
            if confirmed {
                t.status = TrackStatus::Confirmed;
            }
            t
        };
        let tracks = [
            at(-30.0, -2.0, true),
            at(-37.0, -2.0, true),
            at(-44.0, -5.25, true),
            at(-40.0, -4.8, false),
        ];
        assert!(!s.hidden(&tracks, 0), "the first in the queue");
        assert!(s.hidden(&tracks, 1), "behind the first");
        assert!(!s.hidden(&tracks, 2), "only a tentative track before it");
        let d = Deleter {
            rule: Rule::Score(ScoreRule {
                confirm_at: 10.0,
                delete_at: -2.0,
                drop: 5.0,
                max_coast_ns: 1,
                tentative_max_coast_ns: 1,
                outside_max_coast_ns: 1,
            }),
            sensors: vec![s],
            max_position_var_m2: f64::INFINITY,
        };
        assert!(d.hidden(0, &tracks, 1) && !d.hidden(1, &tracks, 1));
    }

    #[test]
    fn a_confirmed_track_too_uncertain_to_say_where_a_vehicle_is_is_deleted() {
        let d = Deleter {
            rule: Rule::Hits {
                confirm_hits: 1,
                max_misses: 50,
            },
            sensors: Vec::new(),
            max_position_var_m2: 25.0,
        };
        let mut t = track(1, 3, 0);
        t.status = TrackStatus::Confirmed;
        // Position block [[16, 8], [8, 16]]: eigenvalues 24 and 8: kept; [[16, 9.5], ...]: 25.5.
        t.estimate.p[(PX, PX)] = 16.0;
        t.estimate.p[(PY, PY)] = 16.0;
        t.estimate.p[(PX, PY)] = 8.0;
        t.estimate.p[(PY, PX)] = 8.0;
        assert!(!d.expired(&t, 0));
        t.estimate.p[(PX, PY)] = 9.5;
        t.estimate.p[(PY, PX)] = 9.5;
        assert!(d.expired(&t, 0));
        // A tentative track is spared (one born without a speed is that uncertain at first).
        t.status = TrackStatus::Tentative;
        assert!(!d.expired(&t, 0));
    }

    #[test]
    fn a_confirmed_track_outside_every_declared_coverage_coasts_less_long() {
        // A radar at the origin looking east (compass 90°), 100 m, ±45°, and a sensor without
        // coverage (a CV's LiDAR): 5 s of coasting inside, 1 s outside.
        let cov = Coverage {
            range_m: 100.0,
            half_fov_deg: 45.0,
            boresight_deg: 90.0,
            east_m: 0.0,
            north_m: 0.0,
        };
        let radar = SensorEvidence::new(0.6, 1e-4, Some(cov), 0.0);
        let lidar = SensorEvidence::new(0.9, 1e-4, None, 0.0);
        let rule = |outside_ns| {
            Rule::Score(ScoreRule {
                confirm_at: 10.0,
                delete_at: -2.0,
                drop: 5.0,
                max_coast_ns: 5_000_000_000,
                tentative_max_coast_ns: 1_000_000_000,
                outside_max_coast_ns: outside_ns,
            })
        };
        let d = Deleter {
            rule: rule(1_000_000_000),
            sensors: vec![radar, lidar],
            max_position_var_m2: f64::INFINITY,
        };
        let at = |east_m: f64, north_m: f64| {
            let mut t = track(1, 5, 0);
            t.status = TrackStatus::Confirmed;
            t.estimate.x[PX] = east_m;
            t.estimate.x[PY] = north_m;
            t
        };
        let (inside, behind, beyond) = (at(50.0, 10.0), at(-20.0, 0.0), at(150.0, 0.0));
        for (t, name) in [(&behind, "behind the radar"), (&beyond, "past its range")] {
            assert!(!d.expired(t, 1_000_000_000), "{name}: 1 s");
            assert!(d.expired(t, 1_000_000_001), "{name}: just over 1 s");
        }
        assert!(!d.expired(&inside, 5_000_000_000) && d.expired(&inside, 5_000_000_001));
        // Without any declared coverage nowhere is "outside": 5 s everywhere.
        let d = Deleter {
            rule: rule(1_000_000_000),
            sensors: vec![lidar],
            max_position_var_m2: f64::INFINITY,
        };
        assert!(!d.expired(&behind, 5_000_000_000) && d.expired(&behind, 5_000_000_001));
    }
}
