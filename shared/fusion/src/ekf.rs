//! The extended Kalman filter, the paper's estimator and the [`Estimator`] the tracker uses:
//! prediction through a [`MotionModel`] (`x ← f(x)`, `P ← F P Fᵀ + Q`), the position-only update
//! in Joseph form, and the innovation statistics used by the gate (paper, Methods, "State
//! Estimation and Motion Model", "Measurement Model", "Sequential EKF Update", and
//! "Measurement-to-Track Association" for `ν`, `S`, `d²`).

use nalgebra::{Matrix2, Matrix2x5, Matrix5x2, Vector2};
use roadfuse_wire::TrackState;

use crate::estimator::{Estimator, UpdateError};
use crate::motion::ctrv::Ctrv;
use crate::motion::{Mat5, MotionModel, ProcessNoise, State, V, YAW, position_block, wrap_angle};

/// A Gaussian estimate of the state `[px, py, v, ψ, ψ̇]` (see [`crate::motion`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// State mean `[px, py, v, ψ, ψ̇]`.
    pub x: State,
    /// State covariance.
    pub p: Mat5,
}

/// Innovation of a position measurement against an estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// `ν = z − Hx`.
    pub nu: Vector2<f64>,
    /// `S = HPHᵀ + R`.
    pub s: Matrix2<f64>,
    /// `S⁻¹`.
    pub s_inv: Matrix2<f64>,
}

impl Innovation {
    /// Squared Mahalanobis distance `d² = νᵀ S⁻¹ ν`.
    pub fn d2(&self) -> f64 {
        (self.nu.transpose() * self.s_inv * self.nu)[(0, 0)]
    }
}

/// `H` of the paper's measurement model: selects (px, py).
pub fn h() -> Matrix2x5<f64> {
    Matrix2x5::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
}

/// Makes a matrix exactly symmetric by averaging it with its transpose.
pub fn symmetrize(p: &mut Mat5) {
    for r in 0..5 {
        for c in (r + 1)..5 {
            let m = 0.5 * (p[(r, c)] + p[(c, r)]);
            p[(r, c)] = m;
            p[(c, r)] = m;
        }
    }
}

/// Keeps the speed non-negative. A track started without a known heading (ψ = 0) that drives
/// west converges to v < 0 rather than turning ψ by π; `(v, ψ)` and `(−v, ψ + π)` give the same
/// motion under every registered model (f is invariant under the swap, see
/// [`crate::motion::MotionModel`]), so the swap is exact. Its
/// Jacobian `J = diag(1, 1, −1, 1, 1)` is constant, so `P ← J P J` transforms the covariance
/// exactly: the sign of every cross term with v flips.
pub fn canonicalize(x: &mut State, p: &mut Mat5) {
    if x[V] >= 0.0 {
        return;
    }
    x[V] = -x[V];
    x[YAW] = wrap_angle(x[YAW] + core::f64::consts::PI);
    for i in 0..5 {
        if i != V {
            p[(i, V)] = -p[(i, V)];
            p[(V, i)] = -p[(V, i)];
        }
    }
}

impl Estimate {
    /// Propagates the estimate by `dt_s` with the paper's CTRV model and process noise `noise`
    /// (shorthand for [`Estimator::predict_by`] with [`Ctrv`]).
    pub fn predict(&mut self, dt_s: f64, noise: ProcessNoise) {
        self.predict_by(&Ctrv::new(noise), dt_s);
    }

    /// The innovation of position measurement `z` with covariance `r`.
    pub fn innovation(
        &self,
        z: &Vector2<f64>,
        r: &Matrix2<f64>,
    ) -> Result<Innovation, UpdateError> {
        let nu = z - self.x.fixed_rows::<2>(0);
        let s = position_block(&self.p) + r;
        let s_inv = s.try_inverse().ok_or(UpdateError::SingularInnovation)?;
        Ok(Innovation { nu, s, s_inv })
    }

    /// The EKF correction with a position measurement (`EKFUpdate(x, P, z, R)` in the paper),
    /// covariance in Joseph form `P ← (I−KH) P (I−KH)ᵀ + K R Kᵀ`, kept exactly symmetric; ψ
    /// wrapped to (−π, π]. On error the estimate is unchanged.
    pub fn update(&mut self, z: &Vector2<f64>, r: &Matrix2<f64>) -> Result<(), UpdateError> {
        let inn = self.innovation(z, r)?;
        self.update_with(&inn, r)
    }

    /// The correction with an innovation already computed (by the gate) for the same estimate.
    pub fn update_with(&mut self, inn: &Innovation, r: &Matrix2<f64>) -> Result<(), UpdateError> {
        // K = P Hᵀ S⁻¹; P Hᵀ is the first two columns of P.
        let pht: Matrix5x2<f64> = self.p.fixed_columns::<2>(0).into_owned();
        let k = pht * inn.s_inv;
        let mut x = self.x + k * inn.nu;
        x[YAW] = wrap_angle(x[YAW]);
        let i_kh = Mat5::identity() - k * h();
        let mut p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        symmetrize(&mut p);
        canonicalize(&mut x, &mut p);
        if !(x.iter().all(|v| v.is_finite()) && p.iter().all(|v| v.is_finite())) {
            return Err(UpdateError::NonFinite);
        }
        self.x = x;
        self.p = p;
        Ok(())
    }
}

impl Estimator for Estimate {
    /// `x ← f(x)`, `P ← F P Fᵀ + Q` (`F`, `Q` at the prior), `P` kept exactly symmetric.
    fn predict_by<M: MotionModel>(&mut self, model: &M, dt_s: f64) {
        if dt_s == 0.0 {
            return;
        }
        let f = model.jacobian(&self.x, dt_s);
        let q = model.process_noise(&self.x, dt_s);
        self.x = model.transition(&self.x, dt_s);
        self.p = f * self.p * f.transpose() + q;
        symmetrize(&mut self.p);
    }

    #[inline]
    fn position(&self) -> Vector2<f64> {
        self.x.fixed_rows::<2>(0).into_owned()
    }

    #[inline]
    fn position_cov(&self) -> Matrix2<f64> {
        position_block(&self.p)
    }

    fn update(&mut self, z: &Vector2<f64>, r: &Matrix2<f64>) -> Result<(), UpdateError> {
        Estimate::update(self, z, r)
    }

    fn to_wire(&self) -> ([f64; 5], [f64; 15]) {
        let mut p_upper = [0.0; 15];
        let mut k = 0;
        for r in 0..5 {
            for c in r..5 {
                p_upper[k] = self.p[(r, c)];
                k += 1;
            }
        }
        (self.x.into(), p_upper)
    }

    fn from_wire(state: &TrackState) -> Self {
        Self {
            x: State::from(state.x),
            p: Mat5::from_fn(|r, c| state.p(r, c)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn update_matches_worked_example_with_correlation() {
        // Prior: x = [10, 20, 5, 0, 0], P with px–v covariance 1 (var px 4, var v 2), py var 4.
        // z = [12, 19], R = I.
        // S = [[5, 0], [0, 5]], K = P Hᵀ S⁻¹: column px = P[:,0]/5 = [0.8, 0, 0.2, 0, 0],
        //                                     column py = P[:,1]/5 = [0, 0.8, 0, 0, 0].
        // ν = [2, −1] ⇒ x⁺ = [10 + 1.6, 20 − 0.8, 5 + 0.4, 0, 0] = [11.6, 19.2, 5.4, 0, 0].
        // P⁺ = P − K S Kᵀ (Joseph equals it for the optimal K):
        //   px: 4 − 0.8·5·0.8 = 0.8; py: 0.8; px–v: 1 − 0.8·5·0.2 = 0.2; v: 2 − 0.2·5·0.2 = 1.8.
        let mut p = Mat5::identity();
        p[(0, 0)] = 4.0;
        p[(1, 1)] = 4.0;
        p[(2, 2)] = 2.0;
        p[(0, 2)] = 1.0;
        p[(2, 0)] = 1.0;
        let mut e = Estimate {
            x: State::new(10.0, 20.0, 5.0, 0.0, 0.0),
            p,
        };
        e.update(&Vector2::new(12.0, 19.0), &Matrix2::identity())
            .expect("regular");
        let want = [11.6, 19.2, 5.4, 0.0, 0.0];
        for (i, w) in want.iter().enumerate() {
            assert!(close(e.x[i], *w), "x[{i}] = {} want {w}", e.x[i]);
        }
        assert!(close(e.p[(0, 0)], 0.8));
        assert!(close(e.p[(1, 1)], 0.8));
        assert!(close(e.p[(0, 2)], 0.2) && close(e.p[(2, 0)], 0.2));
        assert!(close(e.p[(2, 2)], 1.8));
        assert!(close(e.p[(3, 3)], 1.0) && close(e.p[(4, 4)], 1.0));
    }

    #[test]
    fn innovation_and_mahalanobis() {
        // P position block diag(3, 1), R = I ⇒ S = diag(4, 2); ν = [2, 2] ⇒ d² = 4/4 + 4/2 = 3.
        let mut p = Mat5::identity();
        p[(0, 0)] = 3.0;
        let e = Estimate {
            x: State::new(1.0, 1.0, 0.0, 0.0, 0.0),
            p,
        };
        let inn = e
            .innovation(&Vector2::new(3.0, 3.0), &Matrix2::identity())
            .expect("regular");
        assert!(close(inn.d2(), 3.0));
        assert_eq!(inn.s, Matrix2::new(4.0, 0.0, 0.0, 2.0));
    }

    #[test]
    fn yaw_is_wrapped_after_update() {
        // A heading near π correlated with py gets pushed past π by the update.
        let mut p = Mat5::identity();
        p[(1, 3)] = 0.9;
        p[(3, 1)] = 0.9;
        let mut e = Estimate {
            x: State::new(0.0, 0.0, 1.0, 3.1, 0.0),
            p,
        };
        e.update(&Vector2::new(0.0, 1.0), &Matrix2::identity())
            .expect("regular");
        // ψ⁺ = 3.1 + 0.9/2 · 1 = 3.55 ⇒ wrapped 3.55 − 2π.
        assert!(close(e.x[3], 3.55 - core::f64::consts::TAU), "{}", e.x[3]);
    }

    #[test]
    fn negative_speed_is_swapped_for_the_opposite_heading() {
        use crate::motion::ctrv::predict_state;
        let mut x = State::new(1.0, 2.0, -5.0, 0.3, 0.1);
        let mut p = Mat5::identity();
        p[(0, 2)] = 0.4;
        p[(2, 0)] = 0.4;
        p[(2, 3)] = -0.2;
        p[(3, 2)] = -0.2;
        let before = x;
        canonicalize(&mut x, &mut p);
        assert_eq!(x[2], 5.0);
        assert!(close(
            x[3],
            0.3 + core::f64::consts::PI - core::f64::consts::TAU
        ));
        assert_eq!(
            (p[(0, 2)], p[(2, 3)], p[(2, 2)], p[(0, 0)]),
            (-0.4, 0.2, 1.0, 1.0)
        );
        // Same motion either way.
        let (a, b) = (predict_state(&before, 1.3), predict_state(&x, 1.3));
        assert!(close(a[0], b[0]) && close(a[1], b[1]));
    }

    #[test]
    fn singular_innovation_leaves_estimate_untouched() {
        let before = Estimate {
            x: State::new(1.0, 2.0, 3.0, 0.0, 0.0),
            p: Mat5::zeros(),
        };
        let mut e = before;
        assert_eq!(
            e.update(&Vector2::new(0.0, 0.0), &Matrix2::zeros()),
            Err(UpdateError::SingularInnovation)
        );
        assert_eq!(e, before);
    }

    #[test]
    fn wire_form_round_trips_bit_for_bit() {
        let mut p = Mat5::zeros();
        for r in 0..5 {
            for c in 0..5 {
                p[(r, c)] = 0.1 * (1 + r.min(c)) as f64 + 0.01 * r.max(c) as f64;
            }
        }
        let e = Estimate {
            x: State::new(1.5, -2.25, 8.0, 0.4, -0.03),
            p,
        };
        let (x, p_upper) = e.to_wire();
        let wire = TrackState {
            id: 1,
            status: 1,
            hits: 1,
            misses: 0,
            reserved: 0,
            x,
            p_upper,
        };
        assert_eq!(Estimate::from_wire(&wire), e);
        let want_cov = Matrix2::new(p[(0, 0)], p[(0, 1)], p[(1, 0)], p[(1, 1)]);
        assert_eq!(
            (e.position(), e.position_cov()),
            (Vector2::new(1.5, -2.25), want_cov)
        );
    }

    #[test]
    fn predict_through_the_model_matches_the_ctrv_functions() {
        use crate::motion::ctrv;
        let noise = ProcessNoise {
            sigma_a_mps2: 3.0,
            sigma_yaw_rate_radps: 0.7,
        };
        let before = Estimate {
            x: State::new(1.0, 2.0, 9.0, 0.5, 0.2),
            p: Mat5::identity() * 0.5,
        };
        let mut e = before;
        e.predict(0.1, noise);
        let f = ctrv::jacobian(&before.x, 0.1);
        let mut p = f * before.p * f.transpose() + ctrv::process_noise(&before.x, 0.1, noise);
        symmetrize(&mut p);
        assert_eq!(e.x, ctrv::predict_state(&before.x, 0.1));
        assert_eq!(e.p, p);
        let mut g = before;
        g.predict_to(&Ctrv::new(noise), 200_000_000, 300_000_000);
        let mut h = before;
        h.predict_by(
            &Ctrv::new(noise),
            (300_000_000_i64 - 200_000_000) as f64 * 1e-9,
        );
        assert_eq!(g, h);
    }
}
