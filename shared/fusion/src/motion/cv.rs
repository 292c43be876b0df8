//! The constant velocity (CV) motion model: straight-line motion at constant speed and heading,
//! the usual baseline against which the paper's CTRV model (Methods, "State Estimation and Motion
//! Model") is the refinement for turning vehicles. Selected by `motion = "cv"` in a method table.
//!
//! It uses the shared state `x = [px, py, v, ψ, ψ̇]` (see [`crate::motion`]) in polar form, which
//! is the Cartesian CV model `[px, py, vx, vy]` with `vx = v cos ψ`, `vy = v sin ψ`.
//!
//! # Transition
//! ```text
//! px' = px + vT cos ψ,   py' = py + vT sin ψ,   v' = v,   ψ' = ψ,   ψ̇' = ψ̇
//! ```
//! The CTRV step with ψ̇ = 0. The yaw rate is carried but takes no part: nothing in `f`, `F` or
//! `Q` couples it to the other components, so a track keeps its initial ψ̇ = 0 and its prior
//! variance. `f` is invariant under `(v, ψ) → (−v, ψ + π)`, as the EKF's canonical form needs.
//!
//! # Jacobian
//! ```text
//! ∂px'/∂v = T cos ψ    ∂px'/∂ψ = −vT sin ψ
//! ∂py'/∂v = T sin ψ    ∂py'/∂ψ =  vT cos ψ      diagonal 1, every other term 0.
//! ```
//!
//! # Process noise
//! Two independent white disturbances, held constant over the step: longitudinal acceleration
//! `a ~ N(0, σ_a²)` and a yaw rate `ω ~ N(0, σ_ψ̇²)` (so σ_ψ̇ is a yaw rate in rad/s, as the
//! paper's tables label it). Over `T`, to second order, the speed changes by `aT`, the heading by
//! `ωT`, and the position by `aT²/2` along the heading and `vωT²/2` across it: `Δx = G w` with
//! `w = [a, ω]` and
//!
//! ```text
//!     ⎡ T²/2 cos ψ   −vT²/2 sin ψ ⎤
//!     ⎢ T²/2 sin ψ    vT²/2 cos ψ ⎥
//! G = ⎢ T             0           ⎥ ,   Q = G diag(σ_a², σ_ψ̇²) Gᵀ,
//!     ⎢ 0             T           ⎥
//!     ⎣ 0             0           ⎦
//! ```
//!
//! symmetric and positive semi-definite by construction (rank 2), at the prior's `v` and `ψ`.

use super::{Mat5, MotionModel, PX, PY, ProcessNoise, State, V, YAW};

/// The CV model with its process-noise intensities (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cv {
    /// σ_a and σ_ψ̇.
    pub noise: ProcessNoise,
}

impl Cv {
    /// The model with process noise `noise`.
    pub fn new(noise: ProcessNoise) -> Self {
        Self { noise }
    }
}

impl MotionModel for Cv {
    fn transition(&self, x: &State, dt_s: f64) -> State {
        let (sin_y, cos_y) = x[YAW].sin_cos();
        let d = x[V] * dt_s;
        let mut y = *x;
        y[PX] += d * cos_y;
        y[PY] += d * sin_y;
        y
    }

    fn jacobian(&self, x: &State, dt_s: f64) -> Mat5 {
        let (sin_y, cos_y) = x[YAW].sin_cos();
        let (t, vt) = (dt_s, x[V] * dt_s);
        let mut f = Mat5::identity();
        f[(PX, V)] = t * cos_y;
        f[(PX, YAW)] = -vt * sin_y;
        f[(PY, V)] = t * sin_y;
        f[(PY, YAW)] = vt * cos_y;
        f
    }

    fn process_noise(&self, x: &State, dt_s: f64) -> Mat5 {
        let t = dt_s;
        let half_t2 = 0.5 * t * t;
        let half_vt2 = half_t2 * x[V];
        let (sin_y, cos_y) = x[YAW].sin_cos();
        let qa = self.noise.sigma_a_mps2 * self.noise.sigma_a_mps2;
        let qw = self.noise.sigma_yaw_rate_radps * self.noise.sigma_yaw_rate_radps;
        // Columns of G for `a` and for `ω`.
        let ga = [half_t2 * cos_y, half_t2 * sin_y, t, 0.0, 0.0];
        let gw = [-half_vt2 * sin_y, half_vt2 * cos_y, 0.0, t, 0.0];
        Mat5::from_fn(|r, c| qa * ga[r] * ga[c] + qw * gw[r] * gw[c])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{YAW_RATE, ctrv, wrap_angle};
    use core::f64::consts::PI;

    fn model() -> Cv {
        Cv::new(ProcessNoise {
            sigma_a_mps2: 2.0,
            sigma_yaw_rate_radps: 0.5,
        })
    }

    #[test]
    fn straight_line_motion_matches_hand_calculation() {
        // v = 12 m/s, ψ = π/6, T = 0.1 s: px = 1 + 1.2 cos(π/6) = 1 + 1.2·0.8660254037844386
        // = 2.0392304845413265, py = 2 + 1.2·0.5 = 2.6; v, ψ unchanged; ψ̇ carried as it is.
        let x = State::new(1.0, 2.0, 12.0, PI / 6.0, 0.7);
        let y = model().transition(&x, 0.1);
        assert!((y[PX] - 2.039_230_484_541_326_5).abs() < 1e-12, "{}", y[PX]);
        assert!((y[PY] - 2.6).abs() < 1e-12, "{}", y[PY]);
        assert_eq!((y[V], y[YAW], y[YAW_RATE]), (12.0, PI / 6.0, 0.7));
        // x + v·cos ψ·T exactly (the same two roundings), for any T and heading.
        for (t, yaw) in [(0.05, -2.9), (1.0, 0.0), (3.7, 1.2)] {
            let x = State::new(-4.0, 8.5, 9.25, yaw, 0.0);
            let y = model().transition(&x, t);
            assert_eq!(y[PX], -4.0 + 9.25 * t * yaw.cos());
            assert_eq!(y[PY], 8.5 + 9.25 * t * yaw.sin());
        }
    }

    #[test]
    fn the_ctrv_step_without_yaw_rate_is_the_same_straight_line() {
        let x = State::new(3.0, -1.0, 14.0, 2.2, 0.0);
        let (cv, ctrv) = (model().transition(&x, 0.4), ctrv::predict_state(&x, 0.4));
        assert!((cv - ctrv).norm() < 1e-12, "{cv} vs {ctrv}");
    }

    #[test]
    fn the_opposite_speed_and_heading_give_the_same_motion() {
        let a = State::new(1.0, 2.0, -5.0, 0.3, 0.0);
        let b = State::new(1.0, 2.0, 5.0, wrap_angle(0.3 + PI), 0.0);
        let (ya, yb) = (model().transition(&a, 1.3), model().transition(&b, 1.3));
        assert!((ya[PX] - yb[PX]).abs() < 1e-12 && (ya[PY] - yb[PY]).abs() < 1e-12);
    }

    fn finite_difference_jacobian(x: &State, t: f64) -> Mat5 {
        let h = 1e-6;
        let mut j = Mat5::zeros();
        for c in 0..5 {
            let (mut xp, mut xm) = (*x, *x);
            xp[c] += h;
            xm[c] -= h;
            let d = model().transition(&xp, t) - model().transition(&xm, t);
            j.set_column(c, &(d / (2.0 * h)));
        }
        j
    }

    #[test]
    fn jacobian_matches_central_differences() {
        for x in [
            State::new(1.0, 2.0, 10.0, 0.3, 0.5),
            State::new(-5.0, 8.0, 3.0, -2.5, -1.2),
            State::new(0.0, 0.0, 0.0, 3.1, 0.0),
        ] {
            for t in [0.1, 1.0] {
                let err = (model().jacobian(&x, t) - finite_difference_jacobian(&x, t))
                    .abs()
                    .max();
                assert!(err <= 1e-6, "x={x:?} t={t} err={err}");
            }
        }
    }

    #[test]
    fn process_noise_matches_its_construction_and_is_symmetric_psd() {
        // ψ = 0, v = 10, T = 0.1, σ_a = 2, σ_ψ̇ = 0.5: G_a = [0.005, 0, 0.1, 0, 0],
        // G_ω = [0, 10·0.005 = 0.05, 0, 0.1, 0].
        let x = State::new(0.0, 0.0, 10.0, 0.0, 0.0);
        let q = model().process_noise(&x, 0.1);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-15;
        assert!(close(q[(0, 0)], 4.0 * 0.005 * 0.005));
        assert!(close(q[(0, 2)], 4.0 * 0.005 * 0.1));
        assert!(close(q[(2, 2)], 4.0 * 0.01));
        assert!(close(q[(1, 1)], 0.25 * 0.05 * 0.05));
        assert!(close(q[(1, 3)], 0.25 * 0.05 * 0.1));
        assert!(close(q[(3, 3)], 0.25 * 0.01));
        assert_eq!((q[(0, 1)], q[(0, 3)], q[(2, 3)]), (0.0, 0.0, 0.0));
        assert!((0..5).all(|k| q[(4, k)] == 0.0), "no yaw-rate noise");
        for (x, t) in [
            (State::new(3.0, 1.0, 14.0, 2.4, 0.0), 0.1),
            (State::new(0.0, 0.0, 0.0, -1.0, 0.3), 1.0),
            (State::new(-8.0, 5.0, 25.0, -3.0, 0.0), 2.5),
        ] {
            let q = model().process_noise(&x, t);
            assert_eq!(q, q.transpose(), "exactly symmetric");
            let eig = q.symmetric_eigenvalues();
            let scale = q.abs().max().max(1e-300);
            assert!(eig.iter().all(|&l| l >= -1e-12 * scale), "PSD: {eig}");
        }
    }
}
