//! MCAP recordings of a roadfuse run: this crate owns the on-disk layout of a recording, the
//! [`Recorder`] that writes it, the validating [`Reader`] that reads it back, so that
//! `roadfuse record` and `roadfuse replay --mcap` agree on one format, and the [`export`] of a
//! recording to the dataset format (`roadfuse export`).
//!
//! # What a recording holds
//!
//! Every detection frame of every sensor, every track frame, snapshots of the health counters
//! and, when the recorder knows it (a replayed dataset run), the target vehicle's reference
//! track, each with its **arrival time**: the CLOCK_MONOTONIC ns at which the recording
//! process received it, as given by the caller. A replay feeds the detection frames in file
//! order with these arrival times; the frames themselves round-trip bit for bit (NaN payloads
//! included), so the same configuration reproduces the recorded tracks.
//!
//! # File layout
//!
//! A standard MCAP file (profile `roadfuse`), uncompressed, chunked (≈1 MiB chunks, CRCs on
//! chunks, data and summary), with message indexes, chunk indexes and a summary section with
//! statistics, so any MCAP reader can list the channels and count their messages without
//! reading the data.
//!
//! | channel topic | message encoding | schema (name, encoding) | payload |
//! |---|---|---|---|
//! | `/detections/<sensor name>`, one per sensor | `roadfuse.detection_frame.v1` | `roadfuse.DetectionFrame`, `roadfuse-layout` | binary, below |
//! | `/tracks` | `roadfuse.track_frame.v1` | `roadfuse.TrackFrame`, `roadfuse-layout` | binary, below |
//! | `/health` | `json` | `roadfuse.HealthCounters`, `jsonschema` | JSON object of counter name → non-negative integer |
//! | `/reference` | `roadfuse.reference.v1` | `roadfuse.Reference`, `roadfuse-layout` | binary, below: one reference point ([`ReferencePoint`]) |
//!
//! A detection channel's metadata holds `sensor_id` (decimal `u16`) and `sensor_name`; the
//! reader checks every frame's `header.sensor_id` against it. Sensor names follow the wire's
//! service-name rule (1–64 of `[A-Za-z0-9_-]`). Every channel exists in every file, with
//! messages or not.
//!
//! `/reference` carries the target vehicle's reference position (a dataset's `target_gnss.csv`
//! in the site ENU frame): one message per sample, its sample time in the payload
//! (`stamp_ns`, common time base). The recorder of a replayed run writes the whole track when
//! it starts, so the messages' log times are the recorder's start, not the samples' times.
//! Trackers never read it; [`export`] writes it back as `target_gnss.csv`.
//!
//! ## The metadata record
//!
//! Each file has one MCAP metadata record named `roadfuse.recording` ([`recording_info`] reads
//! it back as a [`RecordingInfo`]):
//!
//! | key | value |
//! |---|---|
//! | `file_index` | 0, 1, … within the rotation set |
//! | `wire_schema_version` | the wire's `SCHEMA_VERSION` |
//! | `site.name` | optional: free-text site name |
//! | `site.origin_lat_deg`, `site.origin_lon_deg`, `site.origin_alt_m` | optional, all three or none: the WGS84 origin of the site ENU frame every position is in (decimal text, shortest round-trip form) |
//! | `site.boresight_deg` | optional: compass direction the (first) radar faces |
//! | `run.name` | optional: the dataset run the recording replayed |
//! | `run.segments` | optional: that run's segments, a JSON array of `{"kind": "approach"\|"depart", "start_ns", "end_ns"}` |
//!
//! The recorder refuses info the reader would refuse (origin out of range, a run name outside
//! `[A-Za-z0-9_-]`, a segment with `end_ns <= start_ns`).
//!
//! For each message: `log_time` = arrival time (ns, CLOCK_MONOTONIC of the recorder);
//! `publish_time` = the frame's `publish_mono_ns` (0 if negative; the exact value is in the
//! payload), for health and reference points the arrival time; `sequence` counts per channel from 0 across the
//! whole recording (it does not restart in a rotation file, so a missing file shows as a gap).
//!
//! ## The binary layouts
//!
//! Schema encoding `roadfuse-layout` means: the schema data is a short UTF-8 text describing
//! the layout for people and tools that display schemas; no program parses it (the text is
//! [`encoding::DETECTION_SCHEMA_TEXT`], [`encoding::TRACK_SCHEMA_TEXT`] and
//! [`encoding::REFERENCE_SCHEMA_TEXT`]). The layouts are little-endian, with no padding, floats
//! as IEEE-754 bit patterns, and for frames only the `count` used entries after the header;
//! the payload length must be exactly header + count × entry.
//!
//! `roadfuse.detection_frame.v1` — 40-byte header then `count` (≤ 128) 64-byte detections:
//!
//! ```text
//! u32 schema_version | u16 sensor_id | u16 flags | u64 sequence | i64 stamp_ns
//! | i64 publish_mono_ns | u32 count | u32 reserved
//! detection: f64 x_m, y_m, speed_mps, heading_rad, cov_xx_m2, cov_xy_m2, cov_yy_m2
//!            | f32 confidence | u32 object_id
//! ```
//!
//! `roadfuse.track_frame.v1` — 48-byte header then `count` (≤ 256) 184-byte tracks:
//!
//! ```text
//! u32 schema_version | u32 count | u64 step | i64 stamp_ns | i64 publish_mono_ns
//! | i64 newest_input_mono_ns | u32 truncated | u32 revision
//! track: u64 id | u32 status | u32 hits | u32 misses | u32 reserved | f64 x[5] | f64 p_upper[15]
//! ```
//!
//! `roadfuse.reference.v1` — exactly 48 bytes; NaN = absent (the velocity's two components
//! together); the position must be finite:
//!
//! ```text
//! i64 stamp_ns | f64 x_m | f64 y_m | f64 up_m | f64 vel_east_mps | f64 vel_north_mps
//! ```
//!
//! The field order and sizes of the frames are those of the wire structs ([`roadfuse_wire::FrameHeader`],
//! [`roadfuse_wire::Detection`], [`roadfuse_wire::TrackFrameHeader`],
//! [`roadfuse_wire::TrackState`]). A decoded frame's unused entries are zero. A change to
//! either layout gets a new `.vN` encoding name; the reader refuses encodings it does not
//! know.
//!
//! # Rotation
//!
//! With [`RecorderOptions::max_bytes`] and/or [`RecorderOptions::max_duration_ns`] the
//! recorder closes the file (summary and all) and continues in the next one. File `N` of the
//! recording `F.mcap` is `F.N.mcap`: `F.mcap`, `F.1.mcap`, `F.2.mcap`, … ([`rotation_path`];
//! a name without an extension gets `.N` appended). Every file is self-contained: it repeats
//! the header, the schemas, every channel (all registered sensors, `/tracks`, `/health`,
//! `/reference`) and the metadata record, so each one opens on its own. The recorder refuses to start when `F.mcap` or `F.1.mcap`
//! already exists; [`recording_files`] finds the set again (`F.mcap`, then `F.N.mcap` while
//! they exist) and [`read_recording`] reads all of it in order.
//!
//! # Reading untrusted files
//!
//! The [`Reader`] streams (memory is bounded by one chunk, at most
//! [`READ_RECORD_LIMIT_BYTES`]), checks CRCs before yielding a chunk's messages, decodes each
//! payload only after checking its exact length, validates each frame as the wire does
//! ([`roadfuse_wire::DetectionFrame::validate`], and the same checks for track frames), and
//! stops at the first problem with a [`RecordError`] naming the file and, for a message, its
//! channel, sequence and log time. It never panics on bad input.
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! use roadfuse_record::{Recorded, Recorder, RecorderOptions, read_recording, summary};
//! use roadfuse_wire::{Detection, DetectionFrame};
//!
//! let dir = std::env::temp_dir().join(format!("roadfuse-record-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir)?;
//! let path = dir.join("run.mcap");
//! # let _ = std::fs::remove_file(&path);
//! let mut recorder = Recorder::create(&path, RecorderOptions::default())?;
//! recorder.add_sensor(1, "radar")?;
//! let mut frame = DetectionFrame::boxed(1, 0, 1_000);
//! frame.push(Detection::at(12.5, -3.0))?;
//! recorder.write_detection(5_000, &frame)?;
//! recorder.finish()?;
//!
//! assert_eq!(summary(&path)?.channels["/detections/radar"].message_count, 1);
//! let back: Vec<Recorded> = read_recording(&path).collect::<Result<_, _>>()?;
//! assert!(matches!(&back[0], Recorded::Detection { arrival_ns: 5_000, frame: f, .. } if *f.detections() == *frame.detections()));
//! # std::fs::remove_dir_all(&dir)?;
//! # Ok(())
//! # }
//! ```

pub mod encoding;
pub mod error;
pub mod export;
pub mod info;
pub mod reader;
pub mod writer;

pub use error::{DecodeError, RecordError};
pub use info::{DatasetRun, RecordingInfo, ReferenceError, ReferencePoint, SiteInfo, dataset_run};
pub use reader::{
    ChannelSummary, FileSummary, READ_RECORD_LIMIT_BYTES, Reader, Recorded, read_recording,
    recording_files, recording_info, summary,
};
pub use writer::{Recorder, RecorderOptions, rotation_path};

/// Topic of the track frames.
pub const TRACKS_TOPIC: &str = "/tracks";
/// Topic of the health counters.
pub const HEALTH_TOPIC: &str = "/health";
/// Topic of the target vehicle's reference points.
pub const REFERENCE_TOPIC: &str = "/reference";
/// Prefix of the detection topics, followed by the sensor name.
pub const DETECTIONS_TOPIC_PREFIX: &str = "/detections/";
/// Detection-channel metadata key of the sensor id (decimal).
pub const METADATA_SENSOR_ID: &str = "sensor_id";
/// Detection-channel metadata key of the sensor name.
pub const METADATA_SENSOR_NAME: &str = "sensor_name";
/// Name of the MCAP metadata record every file carries.
pub const RECORDING_METADATA_NAME: &str = "roadfuse.recording";

/// The topic of a sensor's detection frames: `/detections/<name>`.
pub fn detection_topic(sensor_name: &str) -> String {
    format!("{DETECTIONS_TOPIC_PREFIX}{sensor_name}")
}
