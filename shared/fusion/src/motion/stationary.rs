//! The stationary motion model: a vehicle standing still (queued at a light, parked), the first
//! mode of the interacting multiple model ([`crate::imm`]; issue 15, not in the paper, whose
//! CTRV track of a stopped vehicle keeps its last speed and turn rate). Selected alone by
//! `motion = "stationary"` in a method table (of little use alone), or inside the IMM.
//!
//! State `x = [px, py, v, ψ, ψ̇]` (see [`crate::motion`]).
//!
//! # Transition
//! ```text
//! px' = px,   py' = py,   v' = 0,   ψ' = ψ,   ψ̇' = 0
//! ```
//! The position and heading are kept; the speed and the yaw rate are zero after any step
//! (`F = diag(1, 1, 0, 1, 0)`). `f` is invariant under `(v, ψ) → (−v, ψ + π)` in its motion
//! (the position does not move either way).
//!
//! # Process noise
//! A small white acceleration `a ~ N(0, σ_a²)` in each horizontal axis (a vehicle creeping, the
//! detector's centre wandering over the box), held over the step: the position moves by
//! `aT²/2` per axis, and the speed and yaw rate the mode hands to the moving modes at the next
//! mixing have the spread the same disturbance gives them:
//!
//! ```text
//! Q = diag(σ_a² T⁴/4, σ_a² T⁴/4, σ_a² T², 0, σ_ψ̇² T²)
//! ```
//!
//! Without the speed and yaw-rate terms the mode's covariance would be singular in those
//! components, and the mixing would give a moving mode no room to pick up a start.

use super::{Mat5, MotionModel, PX, PY, ProcessNoise, State, V, YAW_RATE};

/// The stationary model with its disturbance intensities (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stationary {
    /// σ_a (the creep acceleration per axis) and σ_ψ̇.
    pub noise: ProcessNoise,
}

impl Stationary {
    /// The model with disturbance `noise`.
    pub fn new(noise: ProcessNoise) -> Self {
        Self { noise }
    }
}

impl MotionModel for Stationary {
    fn transition(&self, x: &State, dt_s: f64) -> State {
        let mut y = *x;
        if dt_s != 0.0 {
            y[V] = 0.0;
            y[YAW_RATE] = 0.0;
        }
        y
    }

    fn jacobian(&self, _x: &State, dt_s: f64) -> Mat5 {
        let mut f = Mat5::identity();
        if dt_s != 0.0 {
            f[(V, V)] = 0.0;
            f[(YAW_RATE, YAW_RATE)] = 0.0;
        }
        f
    }

    fn process_noise(&self, _x: &State, dt_s: f64) -> Mat5 {
        let t = dt_s;
        let qa = self.noise.sigma_a_mps2 * self.noise.sigma_a_mps2;
        let qw = self.noise.sigma_yaw_rate_radps * self.noise.sigma_yaw_rate_radps;
        let mut q = Mat5::zeros();
        let pos = qa * t.powi(4) / 4.0;
        q[(PX, PX)] = pos;
        q[(PY, PY)] = pos;
        q[(V, V)] = qa * t * t;
        q[(YAW_RATE, YAW_RATE)] = qw * t * t;
        q
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::YAW;

    fn model() -> Stationary {
        Stationary::new(ProcessNoise {
            sigma_a_mps2: 0.2,
            sigma_yaw_rate_radps: 0.1,
        })
    }

    #[test]
    fn the_vehicle_stays_and_stops() {
        let x = State::new(4.0, -2.0, 7.5, 1.25, 0.3);
        let y = model().transition(&x, 0.5);
        assert_eq!(
            (y[PX], y[PY], y[V], y[YAW], y[YAW_RATE]),
            (4.0, -2.0, 0.0, 1.25, 0.0)
        );
        assert_eq!(model().transition(&x, 0.0), x, "no time, no change");
        let f = model().jacobian(&x, 0.5);
        assert_eq!(
            f.diagonal(),
            nalgebra::Vector5::new(1.0, 1.0, 0.0, 1.0, 0.0)
        );
        assert_eq!(f.sum(), 3.0, "no coupling");
    }

    #[test]
    fn process_noise_by_hand() {
        // σ_a = 0.2, σ_ψ̇ = 0.1, T = 2: position 0.04·16/4 = 0.16, speed 0.04·4 = 0.16,
        // yaw rate 0.01·4 = 0.04, heading 0.
        let q = model().process_noise(&State::zeros(), 2.0);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-15;
        assert!(close(q[(PX, PX)], 0.16) && close(q[(PY, PY)], 0.16));
        assert!(close(q[(V, V)], 0.16) && close(q[(YAW_RATE, YAW_RATE)], 0.04));
        assert_eq!(q[(YAW, YAW)], 0.0);
        assert_eq!(q, q.transpose());
    }
}
