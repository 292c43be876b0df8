//! The initiator: new tentative tracks from detections no track took (paper, Methods, "Track
//! Management": "Measurements that remain unassigned after association are used to initialize
//! new tentative tracks"). It owns who may start a track (the sensor's `can_start_tracks`, the
//! table's room), the track ids, and the initial estimate: position from the detection; speed and
//! heading from a sensor configured to report them when the speed lies in its valid range;
//! covariance from the configured priors ([`InitPriors`]). A new track's score is the
//! [`crate::deleter`]'s to set.

use roadfuse_wire::{Detection, TrackStatus};

use crate::config::{InitPriors, SensorConfig};
use crate::ekf::Estimate;
use crate::hypothesiser::measurement_cov;
use crate::motion::{Mat5, State, wrap_angle};
use crate::track::Track;

/// The initial estimate of a track born from `det` of `sensor`: position from the detection;
/// speed and heading from the detection when the sensor is configured to provide them and the
/// reported speed lies in its valid range, else zero with the "unknown" variances.
pub fn initial_estimate(det: &Detection, sensor: &SensorConfig, priors: &InitPriors) -> Estimate {
    let r = if sensor.detection_covariance {
        measurement_cov(det, sensor.sigma_m)
    } else {
        nalgebra::Matrix2::identity() * (sensor.sigma_m * sensor.sigma_m)
    };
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

/// Why a detection offered for a birth started no track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refused {
    /// Its sensor does not start tracks.
    NotAllowed,
    /// The track table is full (the tracker counts these).
    TableFull,
}

/// Starts tracks: the priors, the table capacity and the id counter.
#[derive(Debug, Clone, PartialEq)]
pub struct Initiator {
    priors: InitPriors,
    max_tracks: usize,
    next_id: u64,
}

impl Initiator {
    /// An initiator for a table of `max_tracks` tracks; ids start at 1.
    pub fn new(priors: InitPriors, max_tracks: usize) -> Self {
        Self {
            priors,
            max_tracks,
            next_id: 1,
        }
    }

    /// The id the next track will get (saved and restored with a tracker snapshot).
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    /// Sets the id the next track will get (restoring a tracker snapshot).
    pub fn set_next_id(&mut self, next_id: u64) {
        self.next_id = next_id;
    }

    /// A new tentative track, with the next id, from `det` of `sensor` at step `stamp_ns`, given
    /// `live` tracks in the table. The
    /// track has no hits yet: the tracker counts the birth detection as the step's association.
    pub fn initiate(
        &mut self,
        stamp_ns: i64,
        sensor: &SensorConfig,
        det: &Detection,
        live: usize,
    ) -> Result<Track, Refused> {
        if !sensor.can_start_tracks {
            return Err(Refused::NotAllowed);
        }
        if live >= self.max_tracks {
            return Err(Refused::TableFull);
        }
        let track = Track {
            id: self.next_id,
            status: TrackStatus::Tentative,
            hits: 0,
            misses: 0,
            estimate: initial_estimate(det, sensor, &self.priors),
            born_sensor: sensor.id,
            born_ns: stamp_ns,
            estimate_ns: stamp_ns,
            modes: None,
            score: 0.0,
            score_max: 0.0,
            hit_bits: 0,
            age_steps: 0,
            last_hit_ns: stamp_ns,
        };
        self.next_id += 1;
        Ok(track)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radar() -> SensorConfig {
        SensorConfig {
            name: "radar".into(),
            id: 1,
            group: "radar".into(),
            sigma_m: 2.0,
            detection_covariance: true,
            can_start_tracks: true,
            valid_speed_mps: Some([0.5, 30.0]),
            huber_k: None,
            enabled: true,
            p_detect: None,
            p_detect_by_motion: None,
            occlusion: None,
            p_detect_falloff: None,
            clutter_per_m2: None,
            coverage: None,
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
    fn births_take_consecutive_ids_and_respect_sensor_and_capacity() {
        let mut init = Initiator::new(InitPriors::default(), 2);
        let d = Detection::at(1.0, 2.0);
        let a = init.initiate(7, &radar(), &d, 0).expect("first birth");
        assert_eq!(
            (a.id, a.status, a.hits, a.misses),
            (1, TrackStatus::Tentative, 0, 0)
        );
        assert_eq!((a.born_sensor, a.born_ns), (1, 7));
        assert_eq!(
            a.estimate,
            initial_estimate(&d, &radar(), &InitPriors::default())
        );
        let mut mute = radar();
        mute.can_start_tracks = false;
        assert_eq!(init.initiate(7, &mute, &d, 1), Err(Refused::NotAllowed));
        assert_eq!(init.initiate(7, &radar(), &d, 2), Err(Refused::TableFull));
        // Refusals use no id.
        let b = init.initiate(8, &radar(), &d, 1).expect("second birth");
        assert_eq!(b.id, 2);
    }
}
