//! The hypothesiser: which (track, detection) pairs are plausible and what each costs (paper,
//! Methods, "Measurement-to-Track Association": `ν = z − Hx̂⁻`, `S = HP⁻Hᵀ + R_s`,
//! `d² = νᵀS⁻¹ν`, gate `d² ≤ γ`), for the [`Associator`] to assign. It owns the detection's
//! measurement (`z`, and `R_s` of eq. `measurement_covariance_Rs`, [`measurement_cov`]), the
//! gate cost in closed form with its per-track memo ([`GateMemo`]), and the choice between
//! brute-force and spatial gating (identical pairs, see [`crate::associator`]).

use nalgebra::{Matrix2, Vector2};
use roadfuse_wire::Detection;

use crate::associator::{Assignment, Associator};
use crate::config::{AssociationCost, AssociationOptions};
use crate::estimator::Estimator;
use crate::track::Track;

/// The measurement covariance of a detection: its own covariance when it carries one, else
/// `σ_s² I` (paper eq. `R_s`).
pub fn measurement_cov(det: &Detection, sigma_m: f64) -> Matrix2<f64> {
    match det.covariance() {
        Some([xx, xy, yy]) => Matrix2::new(xx, xy, xy, yy),
        None => Matrix2::identity() * (sigma_m * sigma_m),
    }
}

/// A usable detection with its measurement.
#[derive(Debug, Clone, Copy)]
pub struct Candidate {
    /// The detection.
    pub det: Detection,
    /// Its position `z`, metres.
    pub z: Vector2<f64>,
    /// Its measurement covariance `R`, m².
    pub r: Matrix2<f64>,
}

impl Candidate {
    /// The detection with its position and the covariance of a sensor with noise `sigma_m`.
    pub fn new(det: Detection, sigma_m: f64) -> Self {
        Self {
            z: Vector2::new(det.x_m, det.y_m),
            r: measurement_cov(&det, sigma_m),
            det,
        }
    }

    /// The detection with `R = σ² I` whatever covariance it carries (a sensor whose noise model
    /// is `sigma`).
    pub fn with_sigma(det: Detection, sigma_m: f64) -> Self {
        Self {
            z: Vector2::new(det.x_m, det.y_m),
            r: Matrix2::identity() * (sigma_m * sigma_m),
            det,
        }
    }
}

/// The gate `γ` and the cost of a method, and when spatial gating takes over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hypothesiser {
    /// Association gate γ on `d²`.
    pub gate: f64,
    /// Assignment cost and spatial-gating threshold.
    pub options: AssociationOptions,
}

impl Hypothesiser {
    /// The hypothesiser of gate `gate` with `options`.
    pub fn new(gate: f64, options: AssociationOptions) -> Self {
        Self { gate, options }
    }

    /// Gates `cand` against `tracks` and has `assoc` assign them one to one, greedily or
    /// optimally as `options.assignment` says: by brute force for small problems, with spatial
    /// gating (identical gated pairs, so identical assignments) once tracks × detections
    /// reaches `spatial_min_pairs`. Assignments index `tracks` and `cand`.
    pub fn assign<'a>(
        &self,
        assoc: &'a mut Associator,
        tracks: &[Track],
        cand: &[Candidate],
    ) -> &'a [Assignment] {
        // Usually every detection of a batch has the sensor's R; then S depends on the track only.
        if cand.windows(2).all(|w| same_bits(&w[0].r, &w[1].r)) {
            self.assign_with::<true>(assoc, tracks, cand)
        } else {
            self.assign_with::<false>(assoc, tracks, cand)
        }
    }

    /// [`Self::assign`], with `SHARED_R` telling whether all of `cand` have the same `R`, bit for
    /// bit.
    fn assign_with<'a, const SHARED_R: bool>(
        &self,
        assoc: &'a mut Associator,
        tracks: &[Track],
        cand: &[Candidate],
    ) -> &'a [Assignment] {
        let cost = self.options.cost;
        let method = self.options.assignment;
        let gate = self.gate;
        let mut memo = GateMemo::<SHARED_R>::new();
        let d2 = |i: usize, j: usize| memo.cost(i, &tracks[i].estimate, &cand[j], cost);
        if tracks.len().saturating_mul(cand.len()) < self.options.spatial_min_pairs {
            return assoc.assign(method, tracks.len(), |i| tracks[i].id, cand.len(), gate, d2);
        }
        let r_max = cand
            .iter()
            .map(|c| lambda_max_2x2(c.r[(0, 0)], c.r[(0, 1)], c.r[(1, 1)]))
            .fold(0.0, f64::max);
        assoc.assign_spatial(
            method,
            tracks.len(),
            |i| tracks[i].id,
            |i| {
                let e = &tracks[i].estimate;
                let (z, p) = (e.position(), e.position_cov());
                (z[0], z[1], lambda_max_2x2(p[(0, 0)], p[(0, 1)], p[(1, 1)]))
            },
            cand.len(),
            |j| (cand[j].z[0], cand[j].z[1]),
            r_max,
            gate,
            d2,
        )
    }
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
pub fn gate_d2_det<E: Estimator>(e: &E, c: &Candidate) -> Option<(f64, f64)> {
    let (x, p) = (e.position(), e.position_cov());
    let (nx, ny) = (c.z[0] - x[0], c.z[1] - x[1]);
    let a = p[(0, 0)] + c.r[(0, 0)];
    let b = p[(0, 1)] + c.r[(0, 1)];
    let d = p[(1, 1)] + c.r[(1, 1)];
    let det = a * d - b * b;
    (det > 0.0 && a > 0.0).then(|| ((d * nx * nx - 2.0 * b * nx * ny + a * ny * ny) / det, det))
}

/// `(d², assignment cost)` of a candidate against a track estimate (the reference for
/// [`GateMemo`]).
pub fn gate_cost<E: Estimator>(e: &E, c: &Candidate, cost: AssociationCost) -> Option<(f64, f64)> {
    gate_d2_det(e, c).map(|(d2, det)| match cost {
        AssociationCost::Mahalanobis => (d2, d2),
        AssociationCost::Likelihood => (d2, d2 + det.ln()),
    })
}

/// `(d², assignment cost)` for the association loop, which visits the detections of one track
/// in turn. `S = HP⁻Hᵀ + R`, its determinant and `ln det S` depend only on the track's `P` and
/// the detection's `R`, and one sensor's detections share `R` unless they carry their own
/// covariance, so they are computed once per track (and per `R`, compared bit for bit, unless
/// `SHARED_R` says the whole batch has one `R`) instead of once per pair: the same operations on
/// the same values as [`gate_d2_det`] (the tests' reference), so the same results, bit for bit.
/// Per pair only `ν` and `νᵀS⁻¹ν` remain. This is the innermost loop of the association.
#[derive(Debug, Clone)]
pub struct GateMemo<const SHARED_R: bool> {
    /// The track (and, per-detection `R`, the `R`) the memo holds.
    track: usize,
    r: Matrix2<f64>,
    /// `(a, b, d, det S)` of `S = [[a, b], [b, d]]`, or `None` if `S` is not positive-definite
    /// (with `SHARED_R` only).
    s: Option<(f64, f64, f64, f64)>,
    /// `ln det S` (for the likelihood cost).
    ln_det: f64,
}

impl<const SHARED_R: bool> Default for GateMemo<SHARED_R> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const SHARED_R: bool> GateMemo<SHARED_R> {
    /// An empty memo.
    pub fn new() -> Self {
        Self {
            track: usize::MAX,
            r: Matrix2::zeros(),
            s: None,
            ln_det: 0.0,
        }
    }

    /// `(d², cost)` of candidate `c` against estimate `e` of track index `track`, or `None` if
    /// `S` is not positive-definite.
    #[inline(always)]
    pub fn cost<E: Estimator>(
        &mut self,
        track: usize,
        e: &E,
        c: &Candidate,
        cost: AssociationCost,
    ) -> Option<(f64, f64)> {
        let likelihood = cost == AssociationCost::Likelihood;
        let s_of = |e: &E| {
            let p = e.position_cov();
            let a = p[(0, 0)] + c.r[(0, 0)];
            let b = p[(0, 1)] + c.r[(0, 1)];
            let d = p[(1, 1)] + c.r[(1, 1)];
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
        let x = e.position();
        let (nx, ny) = (c.z[0] - x[0], c.z[1] - x[1]);
        let d2 = (d * nx * nx - 2.0 * b * nx * ny + a * ny * ny) / det;
        Some(if likelihood {
            (d2, d2 + self.ln_det)
        } else {
            (d2, d2)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ekf::Estimate;
    use crate::motion::{Mat5, State};

    #[test]
    fn own_covariance_wins_over_sigma() {
        let d = Detection::at(0.0, 0.0).with_covariance(0.3, 0.1, 0.2);
        assert_eq!(measurement_cov(&d, 5.0), Matrix2::new(0.3, 0.1, 0.1, 0.2));
        assert_eq!(
            measurement_cov(&Detection::at(0.0, 0.0), 0.5),
            Matrix2::identity() * 0.25
        );
        // A sensor whose noise model is `sigma` ignores the detection's own covariance.
        assert_eq!(Candidate::new(d, 5.0).r, Matrix2::new(0.3, 0.1, 0.1, 0.2));
        assert_eq!(Candidate::with_sigma(d, 5.0).r, Matrix2::identity() * 25.0);
        assert_eq!(Candidate::with_sigma(d, 5.0).z, Candidate::new(d, 5.0).z);
    }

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
