//! A track: identity, lifecycle counters and its CTRV estimate, plus the track initiator
//! (paper, Methods, "Track Management").

use nalgebra::Matrix2;
use roadfuse_wire::{Detection, TrackState, TrackStatus};

use crate::config::{InitPriors, SensorConfig};
use crate::ctrv::{Mat5, State, wrap_angle};
use crate::ekf::Estimate;

/// One vehicle hypothesis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Track {
    /// Unique id for the tracker's lifetime, from 1.
    pub id: u64,
    /// Tentative until `confirm_hits` is reached.
    pub status: TrackStatus,
    /// Steps with at least one associated detection (the birth step counts).
    pub hits: u32,
    /// Consecutive steps without an associated detection.
    pub misses: u32,
    /// The CTRV estimate at the last step's stamp.
    pub estimate: Estimate,
    /// Id of the sensor whose detection started the track.
    pub born_sensor: u16,
    /// Step stamp of the birth, ns.
    pub born_ns: i64,
}

impl Track {
    /// The wire form (upper triangle of P, row-major).
    pub fn to_wire(&self) -> TrackState {
        let mut p_upper = [0.0; 15];
        let mut k = 0;
        for r in 0..5 {
            for c in r..5 {
                p_upper[k] = self.estimate.p[(r, c)];
                k += 1;
            }
        }
        TrackState {
            id: self.id,
            status: self.status as u32,
            hits: self.hits,
            misses: self.misses,
            reserved: 0,
            x: self.estimate.x.into(),
            p_upper,
        }
    }
}

/// The measurement covariance of a detection: its own covariance when it carries one, else
/// `σ_s² I` (paper eq. `R_s`).
pub fn measurement_cov(det: &Detection, sigma_m: f64) -> Matrix2<f64> {
    match det.covariance() {
        Some([xx, xy, yy]) => Matrix2::new(xx, xy, xy, yy),
        None => Matrix2::identity() * (sigma_m * sigma_m),
    }
}

/// The initial estimate of a track born from `det` of `sensor`: position from the detection;
/// speed and heading from the detection when the sensor is configured to provide them and the
/// reported speed lies in its valid range, else zero with the "unknown" variances.
pub fn initial_estimate(det: &Detection, sensor: &SensorConfig, priors: &InitPriors) -> Estimate {
    let r = measurement_cov(det, sensor.sigma_m);
    let kinematics = match (sensor.valid_speed_mps, det.motion()) {
        (Some([lo, hi]), Some((speed, heading))) if (lo..=hi).contains(&speed) => {
            Some((speed, wrap_angle(heading)))
        }
        _ => None,
    };
    let (v, yaw, var_v, var_yaw) = match kinematics {
        Some((v, yaw)) => (v, yaw, priors.speed_var_m2ps2, priors.yaw_var_rad2),
        None => (
            0.0,
            0.0,
            priors.unknown_speed_var_m2ps2,
            priors.unknown_yaw_var_rad2,
        ),
    };
    let mut p = Mat5::zeros();
    match priors.position_var_m2 {
        Some(var) => {
            p[(0, 0)] = var;
            p[(1, 1)] = var;
        }
        None => p.fixed_view_mut::<2, 2>(0, 0).copy_from(&r),
    }
    p[(2, 2)] = var_v;
    p[(3, 3)] = var_yaw;
    p[(4, 4)] = priors.yaw_rate_var_rad2ps2;
    Estimate {
        x: State::new(det.x_m, det.y_m, v, yaw, 0.0),
        p,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SensorKind;

    fn radar() -> SensorConfig {
        SensorConfig {
            name: "radar".into(),
            id: 1,
            kind: SensorKind::Radar,
            sigma_m: 2.0,
            can_start_tracks: true,
            valid_speed_mps: Some([0.5, 30.0]),
            enabled: true,
        }
    }

    #[test]
    fn radar_born_kinematics_only_inside_the_valid_range() {
        let priors = InitPriors::default();
        for (speed, used) in [
            (0.4, false),
            (0.5, true),
            (12.0, true),
            (30.0, true),
            (30.1, false),
        ] {
            let d = Detection::at(3.0, 4.0).with_motion(speed, 4.0);
            let e = initial_estimate(&d, &radar(), &priors);
            assert_eq!((e.x[0], e.x[1]), (3.0, 4.0));
            if used {
                assert_eq!(e.x[2], speed, "speed {speed}");
                assert!((e.x[3] - (4.0 - core::f64::consts::TAU)).abs() < 1e-15);
                assert_eq!(e.p[(2, 2)], priors.speed_var_m2ps2);
            } else {
                assert_eq!((e.x[2], e.x[3]), (0.0, 0.0), "speed {speed}");
                assert_eq!(e.p[(2, 2)], priors.unknown_speed_var_m2ps2);
                assert_eq!(e.p[(3, 3)], priors.unknown_yaw_var_rad2);
            }
            // Position prior defaults to R = σ² I = 4 I.
            assert_eq!((e.p[(0, 0)], e.p[(1, 1)], e.p[(0, 1)]), (4.0, 4.0, 0.0));
        }
    }

    #[test]
    fn sensors_without_a_speed_range_never_give_kinematics() {
        let mut lidar = radar();
        lidar.valid_speed_mps = None;
        let d = Detection::at(0.0, 0.0).with_motion(10.0, 1.0);
        let e = initial_estimate(&d, &lidar, &InitPriors::default());
        assert_eq!((e.x[2], e.x[3]), (0.0, 0.0));
    }

    #[test]
    fn own_covariance_wins_over_sigma() {
        let d = Detection::at(0.0, 0.0).with_covariance(0.3, 0.1, 0.2);
        assert_eq!(measurement_cov(&d, 5.0), Matrix2::new(0.3, 0.1, 0.1, 0.2));
        assert_eq!(
            measurement_cov(&Detection::at(0.0, 0.0), 0.5),
            Matrix2::identity() * 0.25
        );
    }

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
        };
        let w = t.to_wire();
        for r in 0..5 {
            for c in 0..5 {
                assert_eq!(w.p(r, c), p[(r, c)]);
            }
        }
        assert_eq!(w.x, [1.0, 2.0, 3.0, 0.1, 0.01]);
        assert_eq!((w.id, w.status, w.hits, w.misses), (9, 1, 3, 1));
    }
}
