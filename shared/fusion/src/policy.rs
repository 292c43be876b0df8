//! Multi-sensor fusion policies: sequential (SEKF) and averaged (AEKF) updates (paper, Methods,
//! "Sequential EKF Update", "Averaged EKF Update", "Handling of Partial and Missing
//! Observations"), generalised from two sensors to any number.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::estimator::UpdateError;

/// How the measurements assigned to one track in one step are combined.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FusionPolicy {
    /// SEKF: one EKF update per measurement, in the configured sensor order (paper eq.
    /// `sekf_update`). Each sensor's association sees the estimate left by the sensors before it.
    Sequential,
    /// AEKF: the measurements assigned to a track are merged into one information-weighted
    /// measurement, then one update (paper eqs. `aekf_average_covariance`,
    /// `aekf_average_measurement`, `aekf_update`). Every sensor associates against the predicted
    /// estimate.
    Averaged,
}

/// A position measurement `(z, R)`: metres and m².
pub type PositionMeasurement = (Vector2<f64>, Matrix2<f64>);

/// Running information sums for the AEKF average of one track:
/// `R̄ = (Σ R_s⁻¹)⁻¹`, `z̄ = R̄ Σ R_s⁻¹ z_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InfoSum {
    info: Matrix2<f64>,
    info_z: Vector2<f64>,
    first: PositionMeasurement,
    n: u32,
}

impl Default for InfoSum {
    fn default() -> Self {
        Self {
            info: Matrix2::zeros(),
            info_z: Vector2::zeros(),
            first: (Vector2::zeros(), Matrix2::zeros()),
            n: 0,
        }
    }
}

impl InfoSum {
    /// Number of measurements added.
    pub fn len(&self) -> u32 {
        self.n
    }

    /// Whether nothing was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Adds measurement `z` with covariance `r`.
    pub fn add(&mut self, z: &Vector2<f64>, r: &Matrix2<f64>) -> Result<(), UpdateError> {
        let r_inv = r.try_inverse().ok_or(UpdateError::SingularInnovation)?;
        if self.n == 0 {
            self.first = (*z, *r);
        }
        self.info += r_inv;
        self.info_z += r_inv * z;
        self.n += 1;
        Ok(())
    }

    /// The equivalent single measurement `(z̄, R̄)`. With one measurement it is that measurement
    /// exactly (the paper's single-sensor case); `None` when empty.
    pub fn fused(&self) -> Option<Result<PositionMeasurement, UpdateError>> {
        match self.n {
            0 => None,
            1 => Some(Ok(self.first)),
            _ => Some(match self.info.try_inverse() {
                Some(mut r_bar) => {
                    let off = 0.5 * (r_bar[(0, 1)] + r_bar[(1, 0)]);
                    r_bar[(0, 1)] = off;
                    r_bar[(1, 0)] = off;
                    Ok((r_bar * self.info_z, r_bar))
                }
                None => Err(UpdateError::SingularInnovation),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn average_of_two_isotropic_measurements() {
        // R_r = 9 I (σ_r = 3), R_l = 0.25 I (σ_l = 0.5):
        // R̄ = (1/9 + 4)⁻¹ I = (37/9)⁻¹ I = 9/37 I
        // z̄ = 9/37 (z_r/9 + 4 z_l) = (z_r + 36 z_l)/37
        let zr = Vector2::new(10.0, -3.0);
        let zl = Vector2::new(11.0, -2.0);
        let mut s = InfoSum::default();
        s.add(&zr, &(Matrix2::identity() * 9.0)).expect("regular");
        s.add(&zl, &(Matrix2::identity() * 0.25)).expect("regular");
        let (z, r) = s.fused().expect("two").expect("regular");
        let want_z = (zr + zl * 36.0) / 37.0;
        assert!((z - want_z).norm() < 1e-12, "{z} vs {want_z}");
        assert!((r - Matrix2::identity() * (9.0 / 37.0)).norm() < 1e-12);
    }

    #[test]
    fn average_with_full_covariances_matches_formula() {
        // R_1 = [[2, 1], [1, 2]] ⇒ R_1⁻¹ = 1/3 [[2, −1], [−1, 2]]; R_2 = I.
        // Σ R⁻¹ = [[5/3, −1/3], [−1/3, 5/3]], det = 24/9 = 8/3 ⇒ R̄ = 3/8 [[5/3, 1/3], [1/3, 5/3]]
        //       = [[5/8, 1/8], [1/8, 5/8]].
        // z_1 = [3, 0], z_2 = [0, 3]: Σ R⁻¹ z = [2, −1] + [0, 3] = [2, 2]
        // z̄ = R̄ [2, 2] = [12/8, 12/8] = [1.5, 1.5].
        let mut s = InfoSum::default();
        s.add(&Vector2::new(3.0, 0.0), &Matrix2::new(2.0, 1.0, 1.0, 2.0))
            .expect("regular");
        s.add(&Vector2::new(0.0, 3.0), &Matrix2::identity())
            .expect("regular");
        let (z, r) = s.fused().expect("two").expect("regular");
        assert!((z - Vector2::new(1.5, 1.5)).norm() < 1e-12);
        assert!((r - Matrix2::new(0.625, 0.125, 0.125, 0.625)).norm() < 1e-12);
    }

    #[test]
    fn single_measurement_is_passed_through_exactly() {
        let z = Vector2::new(0.1, 0.7);
        let r = Matrix2::new(0.3, 0.01, 0.01, 0.2);
        let mut s = InfoSum::default();
        assert!(s.fused().is_none());
        s.add(&z, &r).expect("regular");
        assert_eq!(s.fused(), Some(Ok((z, r))));
    }
}
