//! Typed errors for building, validating and opening wire samples and services.

use thiserror::Error;

/// Why a sample could not be built, accepted, or a service opened.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum WireError {
    /// A frame is at capacity; the value was not added.
    #[error("frame is full: capacity is {capacity} entries")]
    Full {
        /// The fixed capacity of the frame.
        capacity: usize,
    },
    /// A received frame claims more entries than it can hold.
    #[error("frame count {count} exceeds capacity {capacity}")]
    CountOverCapacity {
        /// The count found in the header.
        count: u32,
        /// The fixed capacity of the frame.
        capacity: usize,
    },
    /// A field that must be a finite number is not.
    #[error("field `{field}` must be finite, got {value}")]
    NonFinite {
        /// Name of the offending field.
        field: &'static str,
        /// The value found.
        value: f64,
    },
    /// A field is finite but outside its allowed range.
    #[error("field `{field}` = {value} is out of range: {allowed}")]
    OutOfRange {
        /// Name of the offending field.
        field: &'static str,
        /// The value found.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// A frame was written with another layout version.
    #[error("schema version {found} does not match this build's version {expected}")]
    SchemaVersion {
        /// Version in the header.
        found: u32,
        /// Version this build understands.
        expected: u32,
    },
    /// A name segment (site or sensor) is not usable inside a service name.
    #[error("invalid {what} name {name:?}: use 1-64 characters of [A-Za-z0-9_-]")]
    BadName {
        /// What was being named (`site`, `sensor`).
        what: &'static str,
        /// The rejected name.
        name: String,
    },
    /// iceoryx2 refused to create or open a service.
    #[error("iceoryx2 service `{service}`: {reason}")]
    Service {
        /// The full service name.
        service: String,
        /// iceoryx2's own error, rendered.
        reason: String,
    },
}
