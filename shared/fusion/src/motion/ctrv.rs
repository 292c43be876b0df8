//! The constant turn rate and velocity (CTRV) motion model, the paper's: exact transition, its
//! Jacobian, and the process noise (paper, Methods, "State Estimation and Motion Model"), as free
//! functions and as [`Ctrv`], the [`MotionModel`] the tracker uses by default.
//!
//! State `x = [px, py, v, ψ, ψ̇]` (see [`crate::motion`]).
//!
//! # Transition
//! The textbook CTRV step over `T` is
//!
//! ```text
//! px' = px + v/ψ̇ · (sin(ψ + ψ̇T) − sin ψ)
//! py' = py + v/ψ̇ · (cos ψ − cos(ψ + ψ̇T))
//! v' = v,  ψ' = ψ + ψ̇T,  ψ̇' = ψ̇
//! ```
//!
//! which divides by ψ̇. With the sum-to-product identities `sin B − sin A = 2 cos((A+B)/2)
//! sin((B−A)/2)` and `cos A − cos B = 2 sin((A+B)/2) sin((B−A)/2)`, and writing `u = ψ̇T/2`,
//! `α = ψ + u`, `s(u) = sin(u)/u`, the same step is
//!
//! ```text
//! px' = px + vT · cos α · s(u)
//! py' = py + vT · sin α · s(u)
//! ```
//!
//! which has no division and is the straight-line motion `px + vT cos ψ` exactly when ψ̇ = 0.
//! The paper's "straight-motion approximation when |ψ̇| ≈ 0" is this limit: below
//! [`SERIES_THRESHOLD`] in `|u|`, `s(u)` and its derivative are evaluated by their Taylor series
//! (truncation error below 1e-18), so the model and its Jacobian are continuous, in fact smooth,
//! across the switch, and no branch causes a jump.
//!
//! # Jacobian
//! With `s' = ds/du = (u cos u − sin u)/u²`:
//!
//! ```text
//! ∂px'/∂v = T cos α s        ∂px'/∂ψ = −vT sin α s     ∂px'/∂ψ̇ = (vT²/2)(cos α s' − sin α s)
//! ∂py'/∂v = T sin α s        ∂py'/∂ψ =  vT cos α s     ∂py'/∂ψ̇ = (vT²/2)(sin α s' + cos α s)
//! ∂ψ'/∂ψ̇ = T,  all other off-diagonal terms 0, diagonal 1.
//! ```
//!
//! # Process noise
//! Two independent white disturbances, held constant over the step: longitudinal acceleration
//! `a ~ N(0, σ_a²)` and yaw acceleration `ψ̈ ~ N(0, σ_ψ̇²)`. Their effect over `T`, to second
//! order, is `Δx = G w` with `w = [a, ψ̈]` and
//!
//! ```text
//!     ⎡ T²/2 cos ψ   0    ⎤
//!     ⎢ T²/2 sin ψ   0    ⎥
//! G = ⎢ T            0    ⎥ ,   Q = G diag(σ_a², σ_ψ̇²) Gᵀ.
//!     ⎢ 0            T²/2 ⎥
//!     ⎣ 0            T    ⎦
//! ```
//!
//! The paper's table labels σ_ψ̇ "yaw-rate noise [rad/s]"; in this construction it is the
//! standard deviation of the yaw-rate change accumulated over one second (rad/s per second), so
//! the tuned values are used as they are printed.

use super::{Mat5, MotionModel, PX, PY, ProcessNoise, State, V, YAW, YAW_RATE, wrap_angle};

/// Below this `|u| = |ψ̇T/2|`, `s(u)` and `s'(u)` come from their Taylor series.
pub const SERIES_THRESHOLD: f64 = 1e-2;

/// `s(u) = sin(u)/u` and `s'(u)`.
fn sinc_and_derivative(u: f64) -> (f64, f64) {
    if u.abs() < SERIES_THRESHOLD {
        let u2 = u * u;
        // sin u / u = 1 − u²/6 + u⁴/120 − u⁶/5040 + …
        let s = 1.0 - u2 / 6.0 * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0));
        // d/du: −u/3 + u³/30 − u⁵/840 + …
        let ds = -u / 3.0 * (1.0 - u2 / 10.0 * (1.0 - u2 / 28.0));
        (s, ds)
    } else {
        let (sin_u, cos_u) = u.sin_cos();
        (sin_u / u, (u * cos_u - sin_u) / (u * u))
    }
}

/// The CTRV transition `f(x, T)`; heading wrapped to (−π, π].
pub fn predict_state(x: &State, dt_s: f64) -> State {
    let (v, yaw, w) = (x[V], x[YAW], x[YAW_RATE]);
    let u = 0.5 * w * dt_s;
    let (s, _) = sinc_and_derivative(u);
    let (sin_a, cos_a) = (yaw + u).sin_cos();
    let d = v * dt_s * s;
    State::new(
        x[PX] + d * cos_a,
        x[PY] + d * sin_a,
        v,
        wrap_angle(yaw + w * dt_s),
        w,
    )
}

/// The Jacobian `F = ∂f/∂x` at `x` over `T` (formulas in the module docs).
pub fn jacobian(x: &State, dt_s: f64) -> Mat5 {
    let (v, yaw, w) = (x[V], x[YAW], x[YAW_RATE]);
    let t = dt_s;
    let u = 0.5 * w * t;
    let (s, ds) = sinc_and_derivative(u);
    let (sin_a, cos_a) = (yaw + u).sin_cos();
    let half_vt2 = 0.5 * v * t * t;
    let mut f = Mat5::identity();
    f[(PX, V)] = t * cos_a * s;
    f[(PX, YAW)] = -v * t * sin_a * s;
    f[(PX, YAW_RATE)] = half_vt2 * (cos_a * ds - sin_a * s);
    f[(PY, V)] = t * sin_a * s;
    f[(PY, YAW)] = v * t * cos_a * s;
    f[(PY, YAW_RATE)] = half_vt2 * (sin_a * ds + cos_a * s);
    f[(YAW, YAW_RATE)] = t;
    f
}

/// The process noise `Q = G diag(σ_a², σ_ψ̇²) Gᵀ` (module docs), at heading `ψ` of the prior.
pub fn process_noise(x: &State, dt_s: f64, noise: ProcessNoise) -> Mat5 {
    let t = dt_s;
    let half_t2 = 0.5 * t * t;
    let (sin_y, cos_y) = x[YAW].sin_cos();
    let qa = noise.sigma_a_mps2 * noise.sigma_a_mps2;
    let qw = noise.sigma_yaw_rate_radps * noise.sigma_yaw_rate_radps;
    // Column of G for `a` and for `ψ̈`.
    let ga = [half_t2 * cos_y, half_t2 * sin_y, t, 0.0, 0.0];
    let gw = [0.0, 0.0, 0.0, half_t2, t];
    Mat5::from_fn(|r, c| qa * ga[r] * ga[c] + qw * gw[r] * gw[c])
}

/// The CTRV model with its process-noise intensities (σ_ψ̇ as yaw acceleration, module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ctrv {
    /// σ_a and σ_ψ̇.
    pub noise: ProcessNoise,
}

impl Ctrv {
    /// The model with process noise `noise`.
    pub fn new(noise: ProcessNoise) -> Self {
        Self { noise }
    }
}

impl MotionModel for Ctrv {
    #[inline]
    fn transition(&self, x: &State, dt_s: f64) -> State {
        predict_state(x, dt_s)
    }
    #[inline]
    fn jacobian(&self, x: &State, dt_s: f64) -> Mat5 {
        jacobian(x, dt_s)
    }
    #[inline]
    fn process_noise(&self, x: &State, dt_s: f64) -> Mat5 {
        process_noise(x, dt_s, self.noise)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    /// The textbook division form, written independently of the `sinc` form above.
    fn textbook(x: &State, t: f64) -> State {
        let (px, py, v, yaw, w) = (x[0], x[1], x[2], x[3], x[4]);
        State::new(
            px + v / w * ((yaw + w * t).sin() - yaw.sin()),
            py + v / w * (yaw.cos() - (yaw + w * t).cos()),
            v,
            yaw + w * t,
            w,
        )
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn turning_case_matches_hand_calculation() {
        // v = 10 m/s, ψ = 0, ψ̇ = 0.5 rad/s, T = 1 s:
        // px = 10/0.5 · sin 0.5 = 20 · 0.479425538604203 = 9.58851077208406
        // py = 20 · (1 − cos 0.5) = 20 · 0.12241743810962724 = 2.448348762192545
        let x = State::new(0.0, 0.0, 10.0, 0.0, 0.5);
        let y = predict_state(&x, 1.0);
        assert!(close(y[0], 9.588_510_772_084_06, 1e-12), "{}", y[0]);
        assert!(close(y[1], 2.448_348_762_192_545, 1e-12), "{}", y[1]);
        assert_eq!((y[2], y[3], y[4]), (10.0, 0.5, 0.5));
    }

    #[test]
    fn turning_case_agrees_with_the_textbook_form() {
        let x = State::new(3.0, -2.0, 7.5, 2.9, -0.8);
        for t in [0.05, 0.1, 0.5, 2.0] {
            let ours = predict_state(&x, t);
            let theirs = textbook(&x, t);
            assert!(close(ours[0], theirs[0], 1e-12));
            assert!(close(ours[1], theirs[1], 1e-12));
            assert!(close(ours[3], wrap_angle(theirs[3]), 1e-12));
        }
    }

    #[test]
    fn straight_case_matches_hand_calculation() {
        // ψ̇ = 0: px = 1 + 12·0.1·cos(π/6) = 1 + 1.2·0.8660254037844386 = 2.0392304845413265
        //         py = 2 + 1.2·0.5 = 2.6
        let x = State::new(1.0, 2.0, 12.0, PI / 6.0, 0.0);
        let y = predict_state(&x, 0.1);
        assert!(close(y[0], 2.039_230_484_541_326_5, 1e-12));
        assert!(close(y[1], 2.6, 1e-12));
        assert_eq!(y[3], PI / 6.0);
    }

    #[test]
    fn continuous_across_the_series_threshold() {
        let t = 0.1;
        let w_switch = 2.0 * SERIES_THRESHOLD / t;
        let below = State::new(0.0, 0.0, 15.0, 0.7, w_switch * (1.0 - 1e-12));
        let above = State::new(0.0, 0.0, 15.0, 0.7, w_switch * (1.0 + 1e-12));
        let (a, b) = (predict_state(&below, t), predict_state(&above, t));
        assert!((a - b).norm() < 1e-12, "jump {}", (a - b).norm());
        let (fa, fb) = (jacobian(&below, t), jacobian(&above, t));
        assert!(
            (fa - fb).norm() < 1e-12,
            "jacobian jump {}",
            (fa - fb).norm()
        );
        // And the textbook form agrees on both sides, where it is still well conditioned.
        let tb = textbook(&above, t);
        assert!(close(b[0], tb[0], 1e-9) && close(b[1], tb[1], 1e-9));
        // Approaching zero converges to the straight line.
        let tiny = State::new(0.0, 0.0, 15.0, 0.7, 1e-12);
        let straight = State::new(0.0, 0.0, 15.0, 0.7, 0.0);
        let (p, q) = (predict_state(&tiny, t), predict_state(&straight, t));
        // The true offset is v·T²·ψ̇/2 ≈ 7.5e-14 m.
        assert!((p[0] - q[0]).abs() < 1e-12 && (p[1] - q[1]).abs() < 1e-12);
    }

    fn finite_difference_jacobian(x: &State, t: f64) -> Mat5 {
        let h = 1e-6;
        let mut j = Mat5::zeros();
        for c in 0..5 {
            let mut xp = *x;
            let mut xm = *x;
            xp[c] += h;
            xm[c] -= h;
            let mut d = predict_state(&xp, t) - predict_state(&xm, t);
            d[YAW] = wrap_angle(d[YAW]);
            j.set_column(c, &(d / (2.0 * h)));
        }
        j
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let cases = [
            State::new(1.0, 2.0, 10.0, 0.3, 0.5),
            State::new(-5.0, 8.0, 3.0, -2.5, -1.2),
            State::new(0.0, 0.0, 14.0, 1.0, 0.0),
            State::new(0.0, 0.0, 14.0, 1.0, 1e-4), // inside the series region
            State::new(0.0, 0.0, 0.0, 3.1, 0.2),   // standing still
        ];
        for x in cases {
            for t in [0.1, 1.0] {
                let err = (jacobian(&x, t) - finite_difference_jacobian(&x, t))
                    .abs()
                    .max();
                assert!(err <= 1e-6, "x={x:?} t={t} err={err}");
            }
        }
    }

    #[test]
    fn process_noise_matches_its_construction() {
        // ψ = 0, T = 0.1, σ_a = 2, σ_ψ̇ = 0.5: G_a = [0.005, 0, 0.1, 0, 0], G_w = [0,0,0,0.005,0.1]
        let x = State::new(0.0, 0.0, 5.0, 0.0, 0.0);
        let q = process_noise(
            &x,
            0.1,
            ProcessNoise {
                sigma_a_mps2: 2.0,
                sigma_yaw_rate_radps: 0.5,
            },
        );
        assert!(close(q[(0, 0)], 4.0 * 0.005 * 0.005, 1e-15));
        assert!(close(q[(0, 2)], 4.0 * 0.005 * 0.1, 1e-15));
        assert!(close(q[(2, 2)], 4.0 * 0.01, 1e-15));
        assert!(close(q[(3, 4)], 0.25 * 0.005 * 0.1, 1e-15));
        assert!(close(q[(4, 4)], 0.25 * 0.01, 1e-15));
        assert_eq!(q[(1, 1)], 0.0);
        assert_eq!(q, q.transpose());
    }
}
