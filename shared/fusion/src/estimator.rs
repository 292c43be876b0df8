//! The estimator trait: what the tracker, the hypothesiser and the wire need of a track's state
//! estimate (Stone Soup's predictor and updater on a Gaussian state). Prediction goes through a
//! [`MotionModel`]; the update is the paper's position-only `EKFUpdate(x, P, z, R)` (Methods,
//! "Measurement Model", "Sequential EKF Update"). [`crate::ekf::Estimate`] is the paper's EKF.

use nalgebra::{Matrix2, Vector2};
use roadfuse_wire::TrackState;

use crate::motion::MotionModel;

/// Why an update was not applied; the estimate is left as it was.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UpdateError {
    /// The innovation covariance `S = HPHᵀ + R` could not be inverted.
    #[error("innovation covariance is singular")]
    SingularInnovation,
    /// The update produced a non-finite state or covariance.
    #[error("update produced a non-finite estimate")]
    NonFinite,
}

/// A state estimate that can be predicted with a motion model and corrected with a position
/// measurement.
pub trait Estimator: Sized {
    /// Propagates the estimate by `dt_s` seconds with `model`; `dt_s = 0` leaves it unchanged.
    fn predict_by<M: MotionModel>(&mut self, model: &M, dt_s: f64);

    /// Propagates the estimate from stamp `from_ns` to `to_ns` with `model`.
    fn predict_to<M: MotionModel>(&mut self, model: &M, from_ns: i64, to_ns: i64) {
        self.predict_by(model, (to_ns - from_ns) as f64 * 1e-9);
    }

    /// The position mean `H x`, metres.
    fn position(&self) -> Vector2<f64>;

    /// The position covariance `H P Hᵀ`, m².
    fn position_cov(&self) -> Matrix2<f64>;

    /// Corrects the estimate with position measurement `z` of covariance `r`; on error the
    /// estimate is unchanged.
    fn update(&mut self, z: &Vector2<f64>, r: &Matrix2<f64>) -> Result<(), UpdateError>;

    /// The wire form: the state mean and the upper triangle of its covariance, row-major.
    fn to_wire(&self) -> ([f64; 5], [f64; 15]);

    /// The estimate a wire track state carries.
    fn from_wire(state: &TrackState) -> Self;
}
