//! The errors of recording and reading: [`RecordError`] always names the file, and for a
//! message also its channel, sequence and log time; [`DecodeError`] says what is wrong with
//! one message's bytes.

use std::path::PathBuf;

use roadfuse_wire::WireError;
use thiserror::Error;

use crate::info::ReferenceError;

/// What is wrong with one message's payload.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DecodeError {
    /// The payload length does not match the layout (for frames: the length the count implies).
    #[error("payload is {found} bytes, the layout needs {expected}")]
    Length {
        /// Bytes the layout needs.
        expected: usize,
        /// Bytes present.
        found: usize,
    },
    /// The decoded frame fails the wire's validation.
    #[error("invalid frame: {}{error}", index.map(|i| format!("entry {i}: ")).unwrap_or_default())]
    Invalid {
        /// Index of the offending entry, if the fault is in one.
        index: Option<usize>,
        /// What the wire's validation says.
        error: WireError,
    },
    /// The health counters are not a JSON object of non-negative integers.
    #[error("health counters are not a JSON object of non-negative integers: {0}")]
    Json(String),
    /// The channel's `message_encoding` is not one this reader knows.
    #[error("unknown message encoding {0:?}")]
    UnknownEncoding(String),
    /// A detection channel lacks usable `sensor_id` / `sensor_name` metadata.
    #[error("detection channel metadata: {0}")]
    Metadata(String),
    /// A log time past `i64::MAX` ns cannot be a CLOCK_MONOTONIC arrival time.
    #[error("log time {0} ns is past i64::MAX")]
    LogTime(u64),
    /// The reference point fails validation.
    #[error("invalid {0}")]
    Reference(ReferenceError),
    /// The frame's sensor id is not the one its channel was registered with.
    #[error("frame sensor_id {found} on a channel registered for sensor_id {channel}")]
    SensorMismatch {
        /// The channel's sensor id.
        channel: u16,
        /// The frame header's sensor id.
        found: u16,
    },
}

/// A recording or reading failure. Every variant names the file.
#[derive(Debug, Error)]
pub enum RecordError {
    /// Opening, creating, reading or writing the file failed.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The MCAP container is malformed (truncated, bad CRC, bad record) or could not be
    /// written.
    #[error("{}: MCAP {what}: {source}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The `mcap` crate's error.
        source: mcap::McapError,
    },
    /// One message could not be decoded or is invalid.
    #[error(
        "{}: message {sequence} on channel {topic:?} (log time {log_time_ns} ns): {error}",
        path.display()
    )]
    Message {
        /// The file.
        path: PathBuf,
        /// The message's channel topic.
        topic: String,
        /// The message's sequence number on its channel.
        sequence: u32,
        /// The message's log (arrival) time, ns.
        log_time_ns: u64,
        /// What is wrong.
        error: DecodeError,
    },
    /// A frame handed to the recorder fails validation; nothing was written.
    #[error("{}: refusing to record an invalid {kind} frame: {error}", path.display())]
    InvalidFrame {
        /// The file being written.
        path: PathBuf,
        /// `detection` or `track`.
        kind: &'static str,
        /// What is wrong.
        error: DecodeError,
    },
    /// A reference point handed to the recorder fails validation; nothing was written.
    #[error("{}: refusing to record an invalid {error}", path.display())]
    InvalidReference {
        /// The file being written.
        path: PathBuf,
        /// What is wrong.
        error: ReferenceError,
    },
    /// The recording metadata ([`crate::RecordingInfo`]) is invalid: refused by the recorder,
    /// or unreadable in a file. Every problem names its metadata key.
    #[error("{}: recording metadata {:?}: {}", path.display(), crate::RECORDING_METADATA_NAME, problems.join("; "))]
    Metadata {
        /// The file.
        path: PathBuf,
        /// Every problem, each `key: message`.
        problems: Vec<String>,
    },
    /// A detection frame from a sensor id that was not registered with
    /// [`crate::Recorder::add_sensor`].
    #[error("{}: sensor_id {sensor_id} was not registered", path.display())]
    UnknownSensor {
        /// The file being written.
        path: PathBuf,
        /// The frame's sensor id.
        sensor_id: u16,
    },
    /// A sensor registration conflicts with an earlier one or has an unusable name.
    #[error("{}: cannot register sensor {sensor_id} {name:?}: {reason}", path.display())]
    BadSensor {
        /// The file being written.
        path: PathBuf,
        /// The sensor id.
        sensor_id: u16,
        /// The sensor name.
        name: String,
        /// Why.
        reason: String,
    },
    /// An arrival time before the clock's epoch: MCAP log times are unsigned.
    #[error("{}: arrival time {arrival_ns} ns is negative", path.display())]
    NegativeTime {
        /// The file being written.
        path: PathBuf,
        /// The refused time.
        arrival_ns: i64,
    },
    /// The recorder failed earlier (or was finished) and writes no more.
    #[error("{}: the recorder stopped after an earlier error", path.display())]
    Stopped {
        /// The file that was being written.
        path: PathBuf,
    },
    /// The file has no summary section or no statistics record (not finished properly).
    #[error("{}: no MCAP summary with statistics (was the recording finished?)", path.display())]
    NoSummary {
        /// The file.
        path: PathBuf,
    },
}
