//! A track: identity, lifecycle counters and evidence (hits, misses, the score and hit history of
//! the confirmation rules), its state estimate, and its wire form (paper, Methods, "Track
//! Management"; the wire carries the paper's counters only). Births are the
//! [`crate::initiator`]'s, the counters' rules the [`crate::deleter`]'s.

use roadfuse_wire::{TrackState, TrackStatus};

use crate::ekf::Estimate;
use crate::estimator::Estimator;
use crate::imm::ImmState;

/// One vehicle hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Unique id for the tracker's lifetime, from 1.
    pub id: u64,
    /// Tentative until the confirmation rule confirms it ([`crate::deleter`]); then confirmed
    /// until deleted.
    pub status: TrackStatus,
    /// Steps with at least one associated detection (the birth step counts).
    pub hits: u32,
    /// Consecutive steps without an associated detection.
    pub misses: u32,
    /// The estimate, at `estimate_ns`.
    pub estimate: Estimate,
    /// Id of the sensor whose detection started the track.
    pub born_sensor: u16,
    /// Stamp of the birth, ns: the step stamp with quantised timing, the birth detection's own
    /// stamp with exact timing.
    pub born_ns: i64,
    /// The time the estimate refers to, ns (its time of estimate). Quantised timing: the last
    /// step's stamp. Exact timing: the stamp of the last batch the track was predicted to (its
    /// last update, or a later batch it was gated against); a reported track is predicted to
    /// the step stamp and carries that stamp here.
    pub estimate_ns: i64,
    /// The IMM's modes and probabilities, for a method with `estimator = "imm"` (then
    /// `estimate` is their combination); `None` for the single EKF.
    pub modes: Option<ImmState>,
    /// The `score` rule's log-likelihood ratio ([`crate::deleter`]); 0 under the other rules.
    pub score: f64,
    /// The largest `score` at the end of a step since birth.
    pub score_max: f64,
    /// Bit k: the step k steps ago had an associated detection (bit 0: the last step).
    pub hit_bits: u64,
    /// Steps lived, the birth step included.
    pub age_steps: u32,
    /// The time of estimate of the last update (or of the birth), ns: the coasting time of the
    /// `score` rule is the step stamp minus this.
    pub last_hit_ns: i64,
}

impl Track {
    /// The wire form (upper triangle of P, row-major).
    pub fn to_wire(&self) -> TrackState {
        let (x, p_upper) = self.estimate.to_wire();
        TrackState {
            id: self.id,
            status: self.status as u32,
            hits: self.hits,
            misses: self.misses,
            reserved: 0,
            x,
            p_upper,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{Mat5, State};

    #[test]
    fn wire_form_holds_the_upper_triangle() {
        let mut p = Mat5::zeros();
        for r in 0..5 {
            for c in 0..5 {
                p[(r, c)] = (10 * r.min(c) + r.max(c)) as f64;
            }
        }
        let t = Track {
            id: 9,
            status: TrackStatus::Confirmed,
            hits: 3,
            misses: 1,
            estimate: Estimate {
                x: State::new(1.0, 2.0, 3.0, 0.1, 0.01),
                p,
            },
            born_sensor: 2,
            born_ns: 0,
            estimate_ns: 0,
            modes: None,
            score: 4.5,
            score_max: 6.0,
            hit_bits: 0b1011,
            age_steps: 4,
            last_hit_ns: 0,
        };
        let w = t.to_wire();
        for r in 0..5 {
            for c in 0..5 {
                assert_eq!(w.p(r, c), p[(r, c)]);
            }
        }
        assert_eq!(w.x, [1.0, 2.0, 3.0, 0.1, 0.01]);
        assert_eq!((w.id, w.status, w.hits, w.misses), (9, 1, 3, 1));
        assert_eq!(Estimate::from_wire(&w), t.estimate);
    }
}
