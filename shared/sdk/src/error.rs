//! The SDK's typed errors: what a driver is refused at the source ([`SdkError`], with the
//! detection-level [`DetectionProblem`]) and why a driver could not start or publish.
//!
//! The checks mirror the tracker's input boundary (`roadfuse_runtime::boundary`, checks 2, 4
//! and 6–8): a frame the SDK lets through is one the boundary accepts whole, so a driver learns
//! about a bad value where it was made, with the field and the value, instead of as a counter on
//! the tracker's side.

use roadfuse_runtime::boundary::DropReason;
use roadfuse_runtime::transport::TransportError;
use roadfuse_wire::WireError;
use thiserror::Error;

/// What is wrong with one detection (the boundary would drop it).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DetectionProblem {
    /// [`roadfuse_wire::Detection::validate`] refused it (a non-finite position, a speed without
    /// a heading, a covariance that is not positive-definite, a confidence outside [0, 1], …);
    /// the wire error names the field and the value.
    #[error(transparent)]
    Invalid(#[from] WireError),
    /// The position lies beyond the site radius around the origin (the radar).
    #[error(
        "x_m, y_m = ({x_m}, {y_m}) is {distance_m} m from the origin (the radar), beyond the site radius {site_radius_m} m"
    )]
    OutOfSite {
        /// East position, m.
        x_m: f64,
        /// North position, m.
        y_m: f64,
        /// Distance from the origin, m.
        distance_m: f64,
        /// The site radius in force, m.
        site_radius_m: f64,
    },
    /// A valid but implausible value: a speed above the plausible maximum, or a position
    /// variance above the site radius squared.
    #[error("{field} = {value} is implausible: at most {limit}")]
    Implausible {
        /// `speed_mps`, `cov_xx_m2` or `cov_yy_m2`.
        field: &'static str,
        /// The value found.
        value: f64,
        /// The largest value accepted.
        limit: f64,
    },
}

impl DetectionProblem {
    /// The offending field (`x_m`, `speed_mps`, `cov_xx_m2`, …; `x_m,y_m` for a position
    /// outside the site).
    pub fn field(&self) -> &'static str {
        match self {
            Self::Invalid(WireError::NonFinite { field, .. })
            | Self::Invalid(WireError::OutOfRange { field, .. }) => field,
            Self::Invalid(_) => "detection",
            Self::OutOfSite { .. } => "x_m,y_m",
            Self::Implausible { field, .. } => field,
        }
    }

    /// The offending value (the distance from the origin for a position outside the site).
    pub fn value(&self) -> f64 {
        match self {
            Self::Invalid(WireError::NonFinite { value, .. })
            | Self::Invalid(WireError::OutOfRange { value, .. }) => *value,
            Self::Invalid(_) => f64::NAN,
            Self::OutOfSite { distance_m, .. } => *distance_m,
            Self::Implausible { value, .. } => *value,
        }
    }

    /// The reason the tracker's input boundary would drop the detection for.
    pub fn drop_reason(&self) -> DropReason {
        match self {
            Self::Invalid(_) => DropReason::DetectionInvalid,
            Self::OutOfSite { .. } => DropReason::OutOfSite,
            Self::Implausible { .. } => DropReason::Implausible,
        }
    }
}

/// Why the SDK refused a frame or could not start or publish. A refused frame was not sent:
/// nothing of it left the process, and the driver may go on with its next frame.
#[derive(Debug, Error)]
pub enum SdkError {
    /// A detection of the frame failed the boundary's checks.
    #[error("detection {index} refused: {problem}")]
    Detection {
        /// Index of the detection in its frame (0-based).
        index: usize,
        /// What is wrong with it.
        problem: DetectionProblem,
    },
    /// More detections than a frame holds ([`roadfuse_wire::MAX_DETECTIONS`]); split the scan
    /// into several frames with the same stamp.
    #[error("count = {count}: a frame holds at most {capacity} detections")]
    Count {
        /// Detections the driver tried to put into the frame.
        count: usize,
        /// The frame's capacity.
        capacity: usize,
    },
    /// The frame's stamp is before the previous frame's: a sensor's stamps never go backwards
    /// (equal stamps are allowed).
    #[error("stamp_ns = {stamp_ns} is before the previous frame's stamp_ns = {previous_ns}")]
    StampBackwards {
        /// The refused stamp, ns.
        stamp_ns: i64,
        /// The stamp of the last frame sent, ns.
        previous_ns: i64,
    },
    /// The driver already sent its end-of-stream frame: nothing may follow.
    #[error("the sensor's end-of-stream was already sent")]
    Ended,
    /// The transport failed (the tracker's side disconnected, iceoryx2 refused a send).
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The driver could not start: its configuration, the sensor, the real-time options or its
    /// iceoryx2 node and publisher (the message holds the whole chain of causes).
    #[error("{what}: {message}")]
    Setup {
        /// What was being set up.
        what: String,
        /// Why it failed.
        message: String,
    },
}

impl SdkError {
    /// A set-up error from any error chain (`anyhow` or std).
    pub(crate) fn setup(what: impl Into<String>, e: impl std::fmt::Display) -> Self {
        Self::Setup {
            what: what.into(),
            message: format!("{e:#}"),
        }
    }

    /// Whether the frame was refused by a check (nothing was sent, the driver may go on),
    /// rather than the transport or the set-up failing.
    pub fn is_refusal(&self) -> bool {
        matches!(
            self,
            Self::Detection { .. } | Self::Count { .. } | Self::StampBackwards { .. }
        )
    }
}
