//! `DetectionFrame`: one sensor scan of object-level detections in the radar-centric ENU frame.

use core::mem::{MaybeUninit, align_of, size_of};

#[cfg(feature = "ipc")]
use iceoryx2::prelude::ZeroCopySend;

use crate::{SCHEMA_VERSION, WireError};

/// Capacity of one [`DetectionFrame`]. A scan with more objects is split by the driver or
/// truncated with a count of what was cut; the radar in the paper reports far fewer.
pub const MAX_DETECTIONS: usize = 128;

/// One detected object, position-only as the paper's measurement model (Methods, "Measurement
/// Model", eq. `z = Hx + v`), with the optional extras a sensor may report.
///
/// Absent optional values are NaN. Positions are metres in the radar-centric ENU frame.
/// Equality is bitwise, so two absent (NaN) values compare equal: "same bits" is what the
/// determinism contract promises.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
pub struct Detection {
    /// East position, metres.
    pub x_m: f64,
    /// North position, metres.
    pub y_m: f64,
    /// Reported ground speed, m/s; NaN when the sensor does not report it.
    pub speed_mps: f64,
    /// Reported heading in ENU (0 = east, counter-clockwise), radians; NaN when absent.
    pub heading_rad: f64,
    /// Position covariance, east-east, m²; NaN (all three) when the sensor's configured σ applies.
    pub cov_xx_m2: f64,
    /// Position covariance, east-north, m².
    pub cov_xy_m2: f64,
    /// Position covariance, north-north, m².
    pub cov_yy_m2: f64,
    /// Detector confidence in [0, 1] (1 when the sensor has none).
    pub confidence: f32,
    /// The sensor's own object id (0 when it has none).
    pub object_id: u32,
}

const _: () = assert!(size_of::<Detection>() == 64);

impl PartialEq for Detection {
    fn eq(&self, other: &Self) -> bool {
        let f = |a: f64, b: f64| a.to_bits() == b.to_bits();
        f(self.x_m, other.x_m)
            && f(self.y_m, other.y_m)
            && f(self.speed_mps, other.speed_mps)
            && f(self.heading_rad, other.heading_rad)
            && f(self.cov_xx_m2, other.cov_xx_m2)
            && f(self.cov_xy_m2, other.cov_xy_m2)
            && f(self.cov_yy_m2, other.cov_yy_m2)
            && self.confidence.to_bits() == other.confidence.to_bits()
            && self.object_id == other.object_id
    }
}
const _: () = assert!(align_of::<Detection>() == 8);

impl Detection {
    /// A position-only detection with no speed, heading or covariance, confidence 1.
    pub const fn at(x_m: f64, y_m: f64) -> Self {
        Self {
            x_m,
            y_m,
            speed_mps: f64::NAN,
            heading_rad: f64::NAN,
            cov_xx_m2: f64::NAN,
            cov_xy_m2: f64::NAN,
            cov_yy_m2: f64::NAN,
            confidence: 1.0,
            object_id: 0,
        }
    }

    /// With the sensor's reported speed (m/s) and heading (rad, ENU).
    pub const fn with_motion(mut self, speed_mps: f64, heading_rad: f64) -> Self {
        self.speed_mps = speed_mps;
        self.heading_rad = heading_rad;
        self
    }

    /// With a full 2×2 position covariance (m²).
    pub const fn with_covariance(mut self, xx_m2: f64, xy_m2: f64, yy_m2: f64) -> Self {
        self.cov_xx_m2 = xx_m2;
        self.cov_xy_m2 = xy_m2;
        self.cov_yy_m2 = yy_m2;
        self
    }

    /// With a detector confidence.
    pub const fn with_confidence(mut self, confidence: f32) -> Self {
        self.confidence = confidence;
        self
    }

    /// With the sensor's object id.
    pub const fn with_object_id(mut self, object_id: u32) -> Self {
        self.object_id = object_id;
        self
    }

    /// Speed and heading when both are reported.
    pub fn motion(&self) -> Option<(f64, f64)> {
        (self.speed_mps.is_finite() && self.heading_rad.is_finite())
            .then_some((self.speed_mps, self.heading_rad))
    }

    /// The detection's own covariance `[xx, xy, yy]` when it carries one.
    pub fn covariance(&self) -> Option<[f64; 3]> {
        (!self.cov_xx_m2.is_nan()).then_some([self.cov_xx_m2, self.cov_xy_m2, self.cov_yy_m2])
    }

    /// Checks every field: finite position, optional values either absent (NaN) or finite,
    /// a covariance that is symmetric positive-definite, a confidence in [0, 1].
    pub fn validate(&self) -> Result<(), WireError> {
        finite("x_m", self.x_m)?;
        finite("y_m", self.y_m)?;
        optional("speed_mps", self.speed_mps)?;
        optional("heading_rad", self.heading_rad)?;
        if self.speed_mps.is_nan() != self.heading_rad.is_nan() {
            return Err(WireError::OutOfRange {
                field: "speed_mps",
                value: self.speed_mps,
                allowed: "speed and heading are reported together or both NaN",
            });
        }
        if self.speed_mps < 0.0 {
            return Err(WireError::OutOfRange {
                field: "speed_mps",
                value: self.speed_mps,
                allowed: ">= 0",
            });
        }
        let cov = [self.cov_xx_m2, self.cov_xy_m2, self.cov_yy_m2];
        if !cov.iter().all(|c| c.is_nan()) {
            finite("cov_xx_m2", self.cov_xx_m2)?;
            finite("cov_xy_m2", self.cov_xy_m2)?;
            finite("cov_yy_m2", self.cov_yy_m2)?;
            let det = self.cov_xx_m2 * self.cov_yy_m2 - self.cov_xy_m2 * self.cov_xy_m2;
            if self.cov_xx_m2 <= 0.0 || self.cov_yy_m2 <= 0.0 || det <= 0.0 {
                return Err(WireError::OutOfRange {
                    field: "cov_xx_m2",
                    value: det,
                    allowed: "covariance must be positive-definite (xx > 0, yy > 0, det > 0)",
                });
            }
        }
        let c = f64::from(self.confidence);
        finite("confidence", c)?;
        if !(0.0..=1.0).contains(&c) {
            return Err(WireError::OutOfRange {
                field: "confidence",
                value: c,
                allowed: "[0, 1]",
            });
        }
        Ok(())
    }
}

pub(crate) fn finite(field: &'static str, value: f64) -> Result<(), WireError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(WireError::NonFinite { field, value })
    }
}

fn optional(field: &'static str, value: f64) -> Result<(), WireError> {
    if value.is_nan() {
        Ok(())
    } else {
        finite(field, value)
    }
}

/// Header of a [`DetectionFrame`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "ipc", derive(ZeroCopySend))]
pub struct FrameHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Configured id of the publishing sensor.
    pub sensor_id: u16,
    /// [`crate::FLAG_END_OF_STREAM`], [`crate::FLAG_INPUT_GAP`].
    pub flags: u16,
    /// Per-sensor frame counter, starting at 0, +1 per published frame.
    pub sequence: u64,
    /// Sample time of the scan on the common time base, ns.
    pub stamp_ns: i64,
    /// CLOCK_MONOTONIC when the frame was sent, ns (for latency only).
    pub publish_mono_ns: i64,
    /// Number of valid entries in `detections`.
    pub count: u32,
    /// Padding, always 0.
    pub reserved: u32,
}

const _: () = assert!(size_of::<FrameHeader>() == 40);

/// One scan of one sensor: a header and up to [`MAX_DETECTIONS`] detections.
#[repr(C)]
#[derive(Debug, Clone)]
#[cfg_attr(
    feature = "ipc",
    derive(ZeroCopySend),
    type_name("roadfuse.DetectionFrame.v1")
)]
pub struct DetectionFrame {
    /// Who, when, how many.
    pub header: FrameHeader,
    /// The first `header.count` entries are valid; the rest are zero.
    pub detections: [Detection; MAX_DETECTIONS],
}

const _: () = assert!(size_of::<DetectionFrame>() == 40 + 64 * MAX_DETECTIONS);
const _: () = assert!(align_of::<DetectionFrame>() == 8);

impl DetectionFrame {
    /// Zero-fills a frame in place (e.g. in a loaned shared-memory slot) and starts it with the
    /// given identity; no copy of the 8 KiB frame passes through the stack.
    pub fn init_in_place(
        slot: &mut MaybeUninit<Self>,
        sensor_id: u16,
        sequence: u64,
        stamp_ns: i64,
    ) -> &mut Self {
        // SAFETY: every field of `DetectionFrame` is an integer or a float, for which the
        // all-zero bit pattern is a valid value, so a zero-filled slot is initialised.
        let frame = unsafe {
            slot.as_mut_ptr().write_bytes(0, 1);
            slot.assume_init_mut()
        };
        frame.header.schema_version = SCHEMA_VERSION;
        frame.header.sensor_id = sensor_id;
        frame.header.sequence = sequence;
        frame.header.stamp_ns = stamp_ns;
        frame
    }

    /// A boxed empty frame (for tests and in-process transports; the hot path uses
    /// [`Self::init_in_place`] on a loaned slot).
    pub fn boxed(sensor_id: u16, sequence: u64, stamp_ns: i64) -> Box<Self> {
        let mut slot = Box::<Self>::new_uninit();
        Self::init_in_place(&mut slot, sensor_id, sequence, stamp_ns);
        // SAFETY: `init_in_place` initialised every byte.
        unsafe { slot.assume_init() }
    }

    /// Empties the frame and gives it a new identity, keeping the storage.
    pub fn reset(&mut self, sensor_id: u16, sequence: u64, stamp_ns: i64) {
        self.header = FrameHeader {
            schema_version: SCHEMA_VERSION,
            sensor_id,
            flags: 0,
            sequence,
            stamp_ns,
            publish_mono_ns: 0,
            count: 0,
            reserved: 0,
        };
    }

    /// Validates and appends one detection. Refuses invalid values and a full frame; on error
    /// the frame is unchanged.
    pub fn push(&mut self, detection: Detection) -> Result<(), WireError> {
        let n = self.header.count as usize;
        if n >= MAX_DETECTIONS {
            return Err(WireError::Full {
                capacity: MAX_DETECTIONS,
            });
        }
        detection.validate()?;
        self.detections[n] = detection;
        self.header.count += 1;
        Ok(())
    }

    /// Whether the frame carries the end-of-stream flag.
    pub fn is_end_of_stream(&self) -> bool {
        self.header.flags & crate::FLAG_END_OF_STREAM != 0
    }

    /// The valid detections. A corrupt count is clamped here; [`Self::validate`] reports it.
    pub fn detections(&self) -> &[Detection] {
        let n = (self.header.count as usize).min(MAX_DETECTIONS);
        &self.detections[..n]
    }

    /// Checks a received frame: schema version, count within capacity, every detection valid.
    /// The error names the first offending detection index via [`FrameError`].
    pub fn validate(&self) -> Result<(), FrameError> {
        if self.header.schema_version != SCHEMA_VERSION {
            return Err(FrameError {
                index: None,
                error: WireError::SchemaVersion {
                    found: self.header.schema_version,
                    expected: SCHEMA_VERSION,
                },
            });
        }
        if self.header.count as usize > MAX_DETECTIONS {
            return Err(FrameError {
                index: None,
                error: WireError::CountOverCapacity {
                    count: self.header.count,
                    capacity: MAX_DETECTIONS,
                },
            });
        }
        for (i, d) in self.detections().iter().enumerate() {
            d.validate().map_err(|error| FrameError {
                index: Some(i),
                error,
            })?;
        }
        Ok(())
    }
}

/// A frame-level validation failure, with the detection index when one entry is at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{error}", index.map(|i| format!("detection {i}: ")).unwrap_or_default())]
pub struct FrameError {
    /// Index of the offending detection, if the fault is in one.
    pub index: Option<usize>,
    /// What is wrong.
    pub error: WireError,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(feature = "ipc")]
    #[test]
    fn type_name_is_versioned() {
        // SAFETY: `type_name` is only unsafe because implementors must keep it unique.
        let name = unsafe { <DetectionFrame as ZeroCopySend>::type_name() };
        assert_eq!(name, "roadfuse.DetectionFrame.v1");
    }

    #[test]
    fn init_in_place_zeroes_and_stamps() {
        let f = DetectionFrame::boxed(7, 42, -5);
        assert_eq!(f.header.schema_version, SCHEMA_VERSION);
        assert_eq!((f.header.sensor_id, f.header.sequence), (7, 42));
        assert_eq!(f.header.stamp_ns, -5);
        assert_eq!(f.header.count, 0);
        assert!(
            f.detections
                .iter()
                .all(|d| d.x_m == 0.0 && d.object_id == 0)
        );
        assert!(f.validate().is_ok());
    }

    #[test]
    fn push_refuses_non_finite_and_keeps_frame() {
        let mut f = DetectionFrame::boxed(1, 0, 0);
        f.push(Detection::at(1.0, 2.0)).expect("valid");
        let err = f.push(Detection::at(f64::INFINITY, 0.0)).unwrap_err();
        assert_eq!(
            err,
            WireError::NonFinite {
                field: "x_m",
                value: f64::INFINITY
            }
        );
        let err = f.push(Detection::at(0.0, f64::NAN)).unwrap_err();
        assert!(matches!(err, WireError::NonFinite { field: "y_m", .. }));
        assert_eq!(f.header.count, 1);
        assert_eq!(f.detections(), &[Detection::at(1.0, 2.0)]);
    }

    #[test]
    fn push_refuses_over_capacity() {
        let mut f = DetectionFrame::boxed(1, 0, 0);
        for i in 0..MAX_DETECTIONS {
            f.push(Detection::at(i as f64, 0.0)).expect("room");
        }
        assert_eq!(
            f.push(Detection::at(0.0, 0.0)),
            Err(WireError::Full {
                capacity: MAX_DETECTIONS
            })
        );
        assert_eq!(f.detections().len(), MAX_DETECTIONS);
    }

    #[test]
    fn optional_fields_are_checked() {
        assert!(
            Detection::at(0.0, 0.0)
                .with_motion(3.0, 0.1)
                .validate()
                .is_ok()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_motion(3.0, f64::NAN)
                .validate()
                .is_err()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_motion(-1.0, 0.0)
                .validate()
                .is_err()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_motion(f64::INFINITY, 0.0)
                .validate()
                .is_err()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_covariance(1.0, 0.5, 1.0)
                .validate()
                .is_ok()
        );
        // det = 1·1 − 1.5² < 0: not positive-definite.
        assert!(
            Detection::at(0.0, 0.0)
                .with_covariance(1.0, 1.5, 1.0)
                .validate()
                .is_err()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_covariance(1.0, f64::NAN, 1.0)
                .validate()
                .is_err()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_confidence(1.5)
                .validate()
                .is_err()
        );
        assert!(
            Detection::at(0.0, 0.0)
                .with_confidence(f32::NAN)
                .validate()
                .is_err()
        );
    }

    #[test]
    fn received_frame_with_corrupt_count_is_refused() {
        let mut f = DetectionFrame::boxed(1, 0, 0);
        f.header.count = MAX_DETECTIONS as u32 + 1;
        assert_eq!(f.detections().len(), MAX_DETECTIONS);
        let e = f.validate().unwrap_err();
        assert!(matches!(
            e.error,
            WireError::CountOverCapacity { count: 129, .. }
        ));
        f.header.count = 1;
        f.detections[0].x_m = f64::NAN;
        let e = f.validate().unwrap_err();
        assert_eq!(e.index, Some(0));
        assert!(e.to_string().starts_with("detection 0: "), "{e}");
        f.detections[0].x_m = 0.0;
        f.header.schema_version = 99;
        assert!(matches!(
            f.validate().unwrap_err().error,
            WireError::SchemaVersion { found: 99, .. }
        ));
    }
}
