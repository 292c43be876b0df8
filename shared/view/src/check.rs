//! The viewer's checks of a received frame before anything of it is shown: a detection frame
//! through the wire's own [`DetectionFrame::validate`] plus its sensor id, a track frame through
//! [`TrackFrame::validate`]. A frame that fails is counted and dropped, never shown and never a panic.

use roadfuse_wire::{DetectionFrame, TrackFrame, WireError, detection::FrameError};
use thiserror::Error;

/// Why a received frame is not shown.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum FrameProblem {
    /// The wire's validation failed (the index names the detection or track at fault).
    #[error("{}{error}", index.map(|i| format!("entry {i}: ")).unwrap_or_default())]
    Wire {
        /// Index of the offending detection or track, if one is at fault.
        index: Option<usize>,
        /// What is wrong.
        error: WireError,
    },
    /// A frame on a sensor's service carries another sensor's id.
    #[error("sensor id {found} on the service of sensor id {expected}")]
    SensorId {
        /// The id in the header.
        found: u16,
        /// The configured id of the service's sensor.
        expected: u16,
    },
}

impl From<FrameError> for FrameProblem {
    fn from(e: FrameError) -> Self {
        Self::Wire {
            index: e.index,
            error: e.error,
        }
    }
}

/// Checks a detection frame received on the service of the sensor with id `sensor_id`.
pub fn check_detection_frame(frame: &DetectionFrame, sensor_id: u16) -> Result<(), FrameProblem> {
    frame.validate()?;
    if frame.header.sensor_id != sensor_id {
        return Err(FrameProblem::SensorId {
            found: frame.header.sensor_id,
            expected: sensor_id,
        });
    }
    Ok(())
}

/// Checks a received track frame: schema version, count within capacity, `truncated` 0 or 1,
/// every track valid (finite state and covariance, a known status).
pub fn check_track_frame(frame: &TrackFrame) -> Result<(), FrameProblem> {
    frame.validate().map_err(|e| FrameProblem::Wire {
        index: e.index,
        error: e.error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_wire::{Detection, MAX_TRACKS, TrackState, TrackStatus};

    #[test]
    fn detection_frames_are_checked_by_the_wire_and_their_sensor_id() {
        let mut f = DetectionFrame::boxed(3, 0, 0);
        f.push(Detection::at(1.0, 2.0)).expect("valid");
        assert_eq!(check_detection_frame(&f, 3), Ok(()));
        assert_eq!(
            check_detection_frame(&f, 4),
            Err(FrameProblem::SensorId {
                found: 3,
                expected: 4
            })
        );
        f.detections[0].y_m = f64::INFINITY;
        let e = check_detection_frame(&f, 3).expect_err("non-finite");
        assert!(e.to_string().starts_with("entry 0: "), "{e}");
        f.detections[0].y_m = 0.0;
        f.header.count = 500;
        assert!(matches!(
            check_detection_frame(&f, 3),
            Err(FrameProblem::Wire {
                index: None,
                error: WireError::CountOverCapacity { count: 500, .. }
            })
        ));
    }

    #[test]
    fn track_frames_are_checked_header_and_tracks() {
        let t = TrackState {
            id: 1,
            status: TrackStatus::Confirmed as u32,
            hits: 1,
            misses: 0,
            reserved: 0,
            x: [1.0, 2.0, 3.0, 0.0, 0.0],
            p_upper: [0.0; 15],
        };
        let mut f = TrackFrame::boxed(0, 0);
        f.push(t).expect("valid");
        assert_eq!(check_track_frame(&f), Ok(()));
        f.tracks[0].x[1] = f64::NAN;
        assert!(matches!(
            check_track_frame(&f),
            Err(FrameProblem::Wire { index: Some(0), .. })
        ));
        f.tracks[0].x[1] = 0.0;
        f.tracks[0].status = 5;
        assert!(check_track_frame(&f).is_err());
        f.tracks[0].status = 1;
        f.header.truncated = 2;
        assert!(check_track_frame(&f).is_err());
        f.header.truncated = 0;
        f.header.count = MAX_TRACKS as u32 + 1;
        assert!(check_track_frame(&f).is_err());
        f.header.count = 1;
        f.header.schema_version = 0;
        assert!(matches!(
            check_track_frame(&f),
            Err(FrameProblem::Wire {
                error: WireError::SchemaVersion { found: 0, .. },
                ..
            })
        ));
    }
}
