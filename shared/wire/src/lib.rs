//! The wire contract between roadfuse processes (DESIGN §4).
//!
//! This crate owns the fixed-size `#[repr(C)]` samples that travel zero-copy over iceoryx2
//! publish/subscribe ([`DetectionFrame`], [`TrackFrame`]), their validation, the hierarchical
//! service names, and the service settings. Both ends of a service call the same
//! [`services`] functions, because iceoryx2 refuses to open a service whose settings differ from
//! the ones it was created with: defining them once here is what keeps publisher and subscriber
//! in agreement.
//!
//! The iceoryx2 side (the zero-copy derives and opening services) is behind the `ipc` feature,
//! which the runtime turns on; offline users (datasets, the estimator, calibration) get the
//! plain sample types and names without iceoryx2.
//!
//! Samples hold no pointers and no heap data; every field is plain old data for which the
//! all-zero bit pattern is valid, which is what makes [`DetectionFrame::init_in_place`] sound.
//!
//! ```
//! use roadfuse_wire::{Detection, DetectionFrame, WireError};
//!
//! let mut frame = DetectionFrame::boxed(1, 0, 1_000_000);
//! frame.push(Detection::at(12.5, -3.0).with_motion(8.0, 1.2))?;
//! assert!(matches!(
//!     frame.push(Detection::at(f64::NAN, 0.0)),
//!     Err(WireError::NonFinite { field: "x_m", .. })
//! ));
//! assert_eq!(frame.detections().len(), 1);
//! # Ok::<(), WireError>(())
//! ```

pub mod datagram;
pub mod detection;
pub mod error;
pub mod services;
pub mod track;

pub use datagram::{DatagramError, DatagramHeader, FrameKind, PlatformPose};
pub use detection::{Detection, DetectionFrame, FrameHeader, MAX_DETECTIONS};
pub use error::WireError;
pub use track::{
    MAX_TRACKS, TrackFrame, TrackFrameError, TrackFrameHeader, TrackState, TrackStatus,
};

/// Layout version of every sample in this crate. Bumped together with the `type_name` suffix
/// whenever a field changes, so that a process built against another layout fails loudly when
/// it opens the service instead of misreading bytes.
pub const SCHEMA_VERSION: u32 = 1;

/// Frame flag: the sensor has published its last frame (replay end-of-stream).
pub const FLAG_END_OF_STREAM: u16 = 1 << 0;
/// Frame flag: the driver detected a gap in its input (dropped scans) before this frame.
pub const FLAG_INPUT_GAP: u16 = 1 << 1;
/// Frame flag: a heartbeat, no observation: the sensor is alive but the driver has nothing new
/// and no newer time to report (its stamp is the last frame's). The tracker notes the sensor
/// heard and nothing else: no watermark, no step, not late.
pub const FLAG_HEARTBEAT: u16 = 1 << 2;
