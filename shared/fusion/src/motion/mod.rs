//! Motion models: the state layout every model shares, the [`MotionModel`] trait a model
//! implements (transition `f`, Jacobian `F`, process noise `Q`; paper, Methods, "State
//! Estimation and Motion Model"), and the registry that makes a model selectable by method
//! configuration (`motion = "ctrv" | "cv" | "stationary"` in a `[tune.<tune>.<method>]` block).
//!
//! State `x = [px, py, v, ψ, ψ̇]` in the radar-centric ENU frame: metres, metres, m/s, radians
//! (0 = east, counter-clockwise), rad/s. Every model uses this one layout, so the estimate, the
//! gate, the track table and the wire format (`roadfuse_wire::TrackState`) do not depend on the
//! model; a model that has no use for a component carries it unchanged.
//!
//! # Adding a model
//! Write one file next to [`ctrv`] and [`cv`] with a type implementing [`MotionModel`] and a
//! `new(ProcessNoise)` constructor, declare it below (`pub mod …;`), and add one line to the
//! `motion_models!` registry at the end of this file: that gives the configuration name, the
//! [`MotionKind`] variant that method tables select, and the [`Motion`] variant the tracker
//! dispatches to (statically, by `match`; no `dyn`, no allocation).

use nalgebra::{Matrix2, Matrix5, Vector5};
use serde::{Deserialize, Serialize};

pub mod ctrv;
pub mod cv;
pub mod stationary;

/// State vector `[px, py, v, ψ, ψ̇]`.
pub type State = Vector5<f64>;
/// 5×5 matrix (covariance, Jacobian, process noise).
pub type Mat5 = Matrix5<f64>;

/// Index of px in the state.
pub const PX: usize = 0;
/// Index of py.
pub const PY: usize = 1;
/// Index of speed v.
pub const V: usize = 2;
/// Index of heading ψ.
pub const YAW: usize = 3;
/// Index of yaw rate ψ̇.
pub const YAW_RATE: usize = 4;

/// Process-noise intensities (paper Tables "Final parameter values", σ_a and σ_ψ̇); how each
/// enters `Q` is the model's business (see [`ctrv`] and [`cv`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// Longitudinal acceleration standard deviation σ_a, m/s².
    pub sigma_a_mps2: f64,
    /// Yaw-rate noise σ_ψ̇ (the models' docs say how it enters Q).
    pub sigma_yaw_rate_radps: f64,
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use core::f64::consts::{PI, TAU};
    if a > -PI && a <= PI {
        return a;
    }
    let r = a.rem_euclid(TAU); // [0, 2π)
    if r > PI { r - TAU } else { r }
}

/// The position block `H P Hᵀ` of a covariance (H selects px, py; paper eq.
/// `measurement_matrix_H`).
pub fn position_block(p: &Mat5) -> Matrix2<f64> {
    p.fixed_view::<2, 2>(0, 0).into_owned()
}

/// A discrete-time motion model on [`State`]: what an EKF prediction needs.
///
/// `transition` must keep ψ in (−π, π], and the model must be invariant under
/// `(v, ψ) → (−v, ψ + π)` (the EKF keeps the speed non-negative by that swap, see
/// [`crate::ekf::canonicalize`]).
pub trait MotionModel {
    /// The transition `x' = f(x, T)` over `dt_s` seconds.
    fn transition(&self, x: &State, dt_s: f64) -> State;
    /// The Jacobian `F = ∂f/∂x` at `x` over `dt_s`.
    fn jacobian(&self, x: &State, dt_s: f64) -> Mat5;
    /// The process noise `Q` of a step of `dt_s` from `x`.
    fn process_noise(&self, x: &State, dt_s: f64) -> Mat5;
}

/// Declares the registered motion models: for each, the [`MotionKind`] variant (its
/// configuration name is the variant name in lower case) and the [`Motion`] variant holding the
/// model, with `MotionModel` for [`Motion`] dispatching by `match`.
macro_rules! motion_models {
    ($( $(#[$doc:meta])* $variant:ident => $model:ty, $name:literal; )+) => {
        /// Which motion model a method uses (`motion` in a `[tune.<tune>.<method>]` block).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "lowercase")]
        pub enum MotionKind {
            $( $(#[$doc])* $variant, )+
        }

        impl MotionKind {
            /// Every registered model.
            pub const ALL: &'static [MotionKind] = &[$( MotionKind::$variant, )+];

            /// The configuration name.
            pub fn name(self) -> &'static str {
                match self {
                    $( MotionKind::$variant => $name, )+
                }
            }
        }

        /// A configured motion model: the tracker's static dispatch over the registered models.
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub enum Motion {
            $( $(#[$doc])* $variant($model), )+
        }

        impl Motion {
            /// The model of `kind` with process noise `noise`.
            pub fn new(kind: MotionKind, noise: ProcessNoise) -> Self {
                match kind {
                    $( MotionKind::$variant => Motion::$variant(<$model>::new(noise)), )+
                }
            }

            /// Which model this is.
            pub fn kind(&self) -> MotionKind {
                match self {
                    $( Motion::$variant(_) => MotionKind::$variant, )+
                }
            }
        }

        impl MotionModel for Motion {
            #[inline]
            fn transition(&self, x: &State, dt_s: f64) -> State {
                match self {
                    $( Motion::$variant(m) => m.transition(x, dt_s), )+
                }
            }
            #[inline]
            fn jacobian(&self, x: &State, dt_s: f64) -> Mat5 {
                match self {
                    $( Motion::$variant(m) => m.jacobian(x, dt_s), )+
                }
            }
            #[inline]
            fn process_noise(&self, x: &State, dt_s: f64) -> Mat5 {
                match self {
                    $( Motion::$variant(m) => m.process_noise(x, dt_s), )+
                }
            }
        }
    };
}

motion_models! {
    /// Constant turn rate and velocity, the paper's model (the default).
    Ctrv => ctrv::Ctrv, "ctrv";
    /// Constant velocity: straight-line motion at constant speed and heading.
    Cv => cv::Cv, "cv";
    /// Standing still: position and heading kept, speed and yaw rate zero (the IMM's first mode).
    Stationary => stationary::Stationary, "stationary";
}

/// The paper's model.
impl Default for MotionKind {
    fn default() -> Self {
        Self::Ctrv
    }
}

impl MotionKind {
    /// The registered names, for messages.
    pub fn names() -> String {
        let names: Vec<_> = Self::ALL.iter().map(|k| k.name()).collect();
        names.join(", ")
    }

    /// Whether this is the default model (then method tables written by `roadfuse tune` omit
    /// the field, as they did before models were selectable).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

impl core::fmt::Display for MotionKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::PI;

    #[test]
    fn wrap_angle_range() {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-15;
        assert_eq!(wrap_angle(PI), PI);
        assert!(close(wrap_angle(-PI), PI));
        assert!(close(wrap_angle(3.0 * PI / 2.0), -PI / 2.0));
        assert!(close(wrap_angle(-7.0), -7.0 + 2.0 * PI));
        assert_eq!(wrap_angle(0.25), 0.25);
    }

    #[test]
    fn registry_names_parse_back_and_dispatch_to_the_model() {
        let noise = ProcessNoise {
            sigma_a_mps2: 2.0,
            sigma_yaw_rate_radps: 0.5,
        };
        for &kind in MotionKind::ALL {
            #[derive(Deserialize)]
            struct Doc {
                motion: MotionKind,
            }
            let doc: Doc =
                toml::from_str(&format!("motion = {:?}", kind.name())).expect("registered name");
            assert_eq!(doc.motion, kind);
            assert_eq!(Motion::new(kind, noise).kind(), kind);
        }
        assert_eq!(MotionKind::default(), MotionKind::Ctrv);
        assert_eq!(MotionKind::names(), "ctrv, cv, stationary");
        // The enum forwards to the model it holds, bit for bit.
        let x = State::new(1.0, 2.0, 10.0, 0.3, 0.5);
        let (ctrv, cv) = (ctrv::Ctrv::new(noise), cv::Cv::new(noise));
        let (a, b) = (
            Motion::new(MotionKind::Ctrv, noise),
            Motion::new(MotionKind::Cv, noise),
        );
        assert_eq!(a.transition(&x, 0.1), ctrv.transition(&x, 0.1));
        assert_eq!(a.jacobian(&x, 0.1), ctrv.jacobian(&x, 0.1));
        assert_eq!(a.process_noise(&x, 0.1), ctrv.process_noise(&x, 0.1));
        assert_eq!(b.transition(&x, 0.1), cv.transition(&x, 0.1));
        assert_eq!(b.jacobian(&x, 0.1), cv.jacobian(&x, 0.1));
        assert_eq!(b.process_noise(&x, 0.1), cv.process_noise(&x, 0.1));
        assert_ne!(a.transition(&x, 0.1), b.transition(&x, 0.1));
    }
}
