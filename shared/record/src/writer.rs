//! [`Recorder`]: writes detection frames, track frames, health counters and reference points
//! to MCAP, one self-contained file at a time, each with the recording metadata
//! ([`RecordingInfo`]), rotating by size or arrival time ([`RecorderOptions`],
//! [`rotation_path`]).

use std::{
    collections::BTreeMap,
    ffi::OsString,
    fs::{File, OpenOptions},
    io::BufWriter,
    path::{Path, PathBuf},
};

use mcap::{WriteOptions, Writer, records::MessageHeader, records::Metadata};
use roadfuse_wire::{DetectionFrame, SCHEMA_VERSION, TrackFrame, services::check_segment};

use crate::{
    HEALTH_TOPIC, METADATA_SENSOR_ID, METADATA_SENSOR_NAME, RECORDING_METADATA_NAME,
    REFERENCE_TOPIC, TRACKS_TOPIC, detection_topic,
    encoding::{
        DETECTION_ENCODING, DETECTION_SCHEMA_NAME, DETECTION_SCHEMA_TEXT, HEALTH_ENCODING,
        HEALTH_SCHEMA_ENCODING, HEALTH_SCHEMA_NAME, HEALTH_SCHEMA_TEXT, LAYOUT_SCHEMA_ENCODING,
        REFERENCE_ENCODING, REFERENCE_SCHEMA_NAME, REFERENCE_SCHEMA_TEXT, TRACK_ENCODING,
        TRACK_SCHEMA_NAME, TRACK_SCHEMA_TEXT, encode_detection_frame, encode_health,
        encode_reference, encode_track_frame, validate_track_frame,
    },
    error::{DecodeError, RecordError},
    info::{RecordingInfo, ReferencePoint},
};

/// Target size of one MCAP chunk before it is closed (uncompressed). The reader's record
/// limit ([`crate::READ_RECORD_LIMIT_BYTES`]) is well above it.
pub const CHUNK_BYTES: u64 = 1024 * 1024;

/// Bytes a message record takes in the file besides its payload (opcode, record length,
/// channel id, sequence, log time, publish time).
pub const MESSAGE_RECORD_OVERHEAD_BYTES: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// When the recorder closes a file and continues in the next one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderOptions {
    /// Rotate before a message whose record would take the file's message records
    /// (payload + [`MESSAGE_RECORD_OVERHEAD_BYTES`] each) past this many bytes. The file on
    /// disk is larger by its header, schemas, channels, chunk and message indexes and summary
    /// (a few KiB). A file always holds at least one message, so a single message larger than
    /// the limit gets a file of its own.
    pub max_bytes: Option<u64>,
    /// Rotate before a message that arrives this many ns or more after the file's first
    /// message: a file spans at most `[t0, t0 + max_duration_ns)` of arrival time.
    pub max_duration_ns: Option<u64>,
}

/// The name of file `index` of a recording whose first file is `base`: `base` itself for 0,
/// else the index inserted before the extension (`run.mcap` → `run.1.mcap`, `run.2.mcap`, …),
/// or appended when there is none (`run` → `run.1`).
pub fn rotation_path(base: &Path, index: usize) -> PathBuf {
    if index == 0 {
        return base.to_path_buf();
    }
    match (base.file_stem(), base.extension()) {
        (Some(stem), Some(ext)) => {
            let mut name = OsString::from(stem);
            name.push(format!(".{index}."));
            name.push(ext);
            base.with_file_name(name)
        }
        _ => {
            let mut name = base.as_os_str().to_os_string();
            name.push(format!(".{index}"));
            PathBuf::from(name)
        }
    }
}

type McapWriter = Writer<BufWriter<File>>;

/// Which channel a message goes to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Topic {
    Detections(u16),
    Tracks,
    Health,
    Reference,
}

/// The file being written and its channel ids.
struct OpenFile {
    path: PathBuf,
    writer: McapWriter,
    detection_schema: u16,
    channels: BTreeMap<Topic, u16>,
    message_bytes: u64,
    first_log_ns: Option<u64>,
}

/// Writes a recording. See the crate documentation for the file layout.
///
/// Every method returns an error instead of panicking. An I/O or MCAP failure stops the
/// recorder: later writes return [`RecordError::Stopped`]. A refused input (an invalid frame,
/// an unregistered sensor, a negative time) writes nothing and the recorder goes on.
/// Dropping the recorder without [`Recorder::finish`] still closes the current file with its
/// summary, but ignores errors doing so.
pub struct Recorder {
    base: PathBuf,
    options: RecorderOptions,
    sensors: BTreeMap<u16, String>,
    current: Option<OpenFile>,
    files: Vec<PathBuf>,
    sequences: BTreeMap<Topic, u32>,
    buf: Vec<u8>,
    info: BTreeMap<String, String>,
}

impl Recorder {
    /// Creates `base` (which must not exist, nor its first rotation file) and writes its
    /// header, schemas, the `/tracks`, `/health` and `/reference` channels and the recording
    /// metadata without any [`RecordingInfo`].
    pub fn create(base: impl Into<PathBuf>, options: RecorderOptions) -> Result<Self, RecordError> {
        Self::create_with(base, options, &RecordingInfo::default())
    }

    /// [`Recorder::create`] with `info` (site origin, run, segments) in the metadata record of
    /// every file. Invalid info is refused before anything is created
    /// ([`RecordError::Metadata`], every problem listed).
    pub fn create_with(
        base: impl Into<PathBuf>,
        options: RecorderOptions,
        info: &RecordingInfo,
    ) -> Result<Self, RecordError> {
        let base = base.into();
        let problems = info.problems();
        if !problems.is_empty() {
            return Err(RecordError::Metadata {
                path: base,
                problems,
            });
        }
        let next = rotation_path(&base, 1);
        if next.exists() {
            return Err(RecordError::Io {
                path: next,
                what: "refusing to start a recording beside a stale rotation file",
                source: std::io::Error::from(std::io::ErrorKind::AlreadyExists),
            });
        }
        let mut recorder = Self {
            base,
            options,
            sensors: BTreeMap::new(),
            current: None,
            files: Vec::new(),
            sequences: BTreeMap::new(),
            buf: Vec::new(),
            info: info.to_metadata(),
        };
        recorder.current = Some(recorder.open_file(0)?);
        Ok(recorder)
    }

    /// The files written so far, in order (the current one last).
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The file being written, for error messages.
    fn path(&self) -> PathBuf {
        self.files
            .last()
            .cloned()
            .unwrap_or_else(|| self.base.clone())
    }

    /// Registers a sensor: its frames go to `/detections/<name>`, a channel whose metadata
    /// carries the id and the name. Names follow the wire's service-name rule
    /// (1–64 of `[A-Za-z0-9_-]`). Registering the same id with the same name again is a no-op.
    pub fn add_sensor(&mut self, sensor_id: u16, name: &str) -> Result<(), RecordError> {
        let bad = |reason: String| RecordError::BadSensor {
            path: self.path(),
            sensor_id,
            name: name.to_owned(),
            reason,
        };
        check_segment("sensor", name).map_err(|e| bad(e.to_string()))?;
        if let Some(existing) = self.sensors.get(&sensor_id) {
            if existing == name {
                return Ok(());
            }
            return Err(bad(format!("the id is already registered as {existing:?}")));
        }
        if let Some((id, _)) = self.sensors.iter().find(|(_, n)| *n == name) {
            return Err(bad(format!(
                "the name is already registered for sensor {id}"
            )));
        }
        self.sensors.insert(sensor_id, name.to_owned());
        let result = match self.current.as_mut() {
            Some(file) => add_detection_channel(file, sensor_id, name),
            None => return Err(RecordError::Stopped { path: self.path() }),
        };
        self.stop_on_error(result)
    }

    /// Records one detection frame that arrived at `arrival_ns` (CLOCK_MONOTONIC). The frame
    /// is validated first and its sensor must be registered.
    pub fn write_detection(
        &mut self,
        arrival_ns: i64,
        frame: &DetectionFrame,
    ) -> Result<(), RecordError> {
        frame.validate().map_err(|e| RecordError::InvalidFrame {
            path: self.path(),
            kind: "detection",
            error: DecodeError::Invalid {
                index: e.index,
                error: e.error,
            },
        })?;
        let sensor_id = frame.header.sensor_id;
        if !self.sensors.contains_key(&sensor_id) {
            return Err(RecordError::UnknownSensor {
                path: self.path(),
                sensor_id,
            });
        }
        let mut buf = std::mem::take(&mut self.buf);
        encode_detection_frame(frame, &mut buf);
        let result = self.write(
            Topic::Detections(sensor_id),
            arrival_ns,
            frame.header.publish_mono_ns,
            &buf,
        );
        self.buf = buf;
        result
    }

    /// Records one track frame that arrived (or was published, for the tracker's own
    /// recorder) at `arrival_ns`. The frame is validated first.
    pub fn write_track(&mut self, arrival_ns: i64, frame: &TrackFrame) -> Result<(), RecordError> {
        validate_track_frame(frame).map_err(|error| RecordError::InvalidFrame {
            path: self.path(),
            kind: "track",
            error,
        })?;
        let mut buf = std::mem::take(&mut self.buf);
        encode_track_frame(frame, &mut buf);
        let result = self.write(
            Topic::Tracks,
            arrival_ns,
            frame.header.publish_mono_ns,
            &buf,
        );
        self.buf = buf;
        result
    }

    /// Records a snapshot of health counters taken at `arrival_ns`.
    pub fn write_health(
        &mut self,
        arrival_ns: i64,
        counters: &BTreeMap<String, u64>,
    ) -> Result<(), RecordError> {
        let data = encode_health(counters);
        self.write(Topic::Health, arrival_ns, arrival_ns, &data)
    }

    /// Records the target vehicle's reference position at one sample time (`point.stamp_ns`),
    /// received at `arrival_ns`, on `/reference`. The point is validated first
    /// ([`ReferencePoint::validate`]).
    pub fn write_reference(
        &mut self,
        arrival_ns: i64,
        point: &ReferencePoint,
    ) -> Result<(), RecordError> {
        point
            .validate()
            .map_err(|error| RecordError::InvalidReference {
                path: self.path(),
                error,
            })?;
        let mut buf = std::mem::take(&mut self.buf);
        encode_reference(point, &mut buf);
        let result = self.write(Topic::Reference, arrival_ns, arrival_ns, &buf);
        self.buf = buf;
        result
    }

    /// Closes the current file with its summary and returns every file of the recording.
    pub fn finish(mut self) -> Result<Vec<PathBuf>, RecordError> {
        match self.current.take() {
            Some(file) => close(file)?,
            None => return Err(RecordError::Stopped { path: self.path() }),
        }
        Ok(std::mem::take(&mut self.files))
    }

    fn write(
        &mut self,
        topic: Topic,
        arrival_ns: i64,
        publish_mono_ns: i64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let Ok(log_time) = u64::try_from(arrival_ns) else {
            return Err(RecordError::NegativeTime {
                path: self.path(),
                arrival_ns,
            });
        };
        // The exact publish time is in the payload; MCAP's field is unsigned.
        let publish_time = u64::try_from(publish_mono_ns).unwrap_or(0);
        let record_bytes = MESSAGE_RECORD_OVERHEAD_BYTES + data.len() as u64;
        let Some(file) = self.current.as_ref() else {
            return Err(RecordError::Stopped { path: self.path() });
        };
        if self.must_rotate(file, log_time, record_bytes) {
            let Some(file) = self.current.take() else {
                return Err(RecordError::Stopped { path: self.path() });
            };
            close(file)?;
            self.current = Some(self.open_file(self.files.len())?);
        }
        let sequence = self.sequences.entry(topic).or_insert(0);
        let seq = *sequence;
        let Some(file) = self.current.as_mut() else {
            return Err(RecordError::Stopped { path: self.path() });
        };
        let Some(&channel_id) = file.channels.get(&topic) else {
            // Unreachable: every topic written has its channel in every file.
            return Err(RecordError::Stopped {
                path: file.path.clone(),
            });
        };
        let header = MessageHeader {
            channel_id,
            sequence: seq,
            log_time,
            publish_time,
        };
        let result = file
            .writer
            .write_to_known_channel(&header, data)
            .map_err(|source| RecordError::Mcap {
                path: file.path.clone(),
                what: "writing a message",
                source,
            });
        if result.is_ok() {
            *sequence = seq.wrapping_add(1);
            file.message_bytes += record_bytes;
            file.first_log_ns.get_or_insert(log_time);
        }
        self.stop_on_error(result)
    }

    fn must_rotate(&self, file: &OpenFile, log_time: u64, record_bytes: u64) -> bool {
        let Some(first) = file.first_log_ns else {
            return false; // an empty file takes any message
        };
        let by_bytes = self
            .options
            .max_bytes
            .is_some_and(|max| file.message_bytes.saturating_add(record_bytes) > max);
        let by_time = self
            .options
            .max_duration_ns
            .is_some_and(|max| log_time.saturating_sub(first) >= max);
        by_bytes || by_time
    }

    /// After an I/O or MCAP failure the current file is dropped (closed as far as possible)
    /// and the recorder writes no more.
    fn stop_on_error<T>(&mut self, result: Result<T, RecordError>) -> Result<T, RecordError> {
        if matches!(
            result,
            Err(RecordError::Mcap { .. } | RecordError::Io { .. })
        ) {
            self.current = None;
        }
        result
    }

    fn open_file(&mut self, index: usize) -> Result<OpenFile, RecordError> {
        let path = rotation_path(&self.base, index);
        let handle = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(|source| RecordError::Io {
                path: path.clone(),
                what: "creating the recording file",
                source,
            })?;
        self.files.push(path.clone());
        let mcap_err = |what: &'static str| {
            let path = path.clone();
            move |source| RecordError::Mcap { path, what, source }
        };
        let options = WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_BYTES))
            .profile("roadfuse")
            .library(concat!("roadfuse-record/", env!("CARGO_PKG_VERSION")));
        let mut writer = options
            .create(BufWriter::new(handle))
            .map_err(mcap_err("writing the header"))?;
        let detection_schema = writer
            .add_schema(
                DETECTION_SCHEMA_NAME,
                LAYOUT_SCHEMA_ENCODING,
                DETECTION_SCHEMA_TEXT.as_bytes(),
            )
            .map_err(mcap_err("writing a schema"))?;
        let track_schema = writer
            .add_schema(
                TRACK_SCHEMA_NAME,
                LAYOUT_SCHEMA_ENCODING,
                TRACK_SCHEMA_TEXT.as_bytes(),
            )
            .map_err(mcap_err("writing a schema"))?;
        let health_schema = writer
            .add_schema(
                HEALTH_SCHEMA_NAME,
                HEALTH_SCHEMA_ENCODING,
                HEALTH_SCHEMA_TEXT.as_bytes(),
            )
            .map_err(mcap_err("writing a schema"))?;
        let reference_schema = writer
            .add_schema(
                REFERENCE_SCHEMA_NAME,
                LAYOUT_SCHEMA_ENCODING,
                REFERENCE_SCHEMA_TEXT.as_bytes(),
            )
            .map_err(mcap_err("writing a schema"))?;
        let mut channels = BTreeMap::new();
        let none = BTreeMap::new();
        let id = writer
            .add_channel(track_schema, TRACKS_TOPIC, TRACK_ENCODING, &none)
            .map_err(mcap_err("writing a channel"))?;
        channels.insert(Topic::Tracks, id);
        let id = writer
            .add_channel(health_schema, HEALTH_TOPIC, HEALTH_ENCODING, &none)
            .map_err(mcap_err("writing a channel"))?;
        channels.insert(Topic::Health, id);
        let id = writer
            .add_channel(reference_schema, REFERENCE_TOPIC, REFERENCE_ENCODING, &none)
            .map_err(mcap_err("writing a channel"))?;
        channels.insert(Topic::Reference, id);
        let mut metadata = self.info.clone();
        metadata.insert("file_index".to_owned(), index.to_string());
        metadata.insert("wire_schema_version".to_owned(), SCHEMA_VERSION.to_string());
        writer
            .write_metadata(&Metadata {
                name: RECORDING_METADATA_NAME.to_owned(),
                metadata,
            })
            .map_err(mcap_err("writing the recording metadata"))?;
        let mut file = OpenFile {
            path,
            writer,
            detection_schema,
            channels,
            message_bytes: 0,
            first_log_ns: None,
        };
        for (&id, name) in &self.sensors {
            add_detection_channel(&mut file, id, name)?;
        }
        Ok(file)
    }
}

fn add_detection_channel(
    file: &mut OpenFile,
    sensor_id: u16,
    name: &str,
) -> Result<(), RecordError> {
    let metadata = BTreeMap::from([
        (METADATA_SENSOR_ID.to_owned(), sensor_id.to_string()),
        (METADATA_SENSOR_NAME.to_owned(), name.to_owned()),
    ]);
    let id = file
        .writer
        .add_channel(
            file.detection_schema,
            &detection_topic(name),
            DETECTION_ENCODING,
            &metadata,
        )
        .map_err(|source| RecordError::Mcap {
            path: file.path.clone(),
            what: "writing a channel",
            source,
        })?;
    file.channels.insert(Topic::Detections(sensor_id), id);
    Ok(())
}

fn close(mut file: OpenFile) -> Result<(), RecordError> {
    file.writer.finish().map_err(|source| RecordError::Mcap {
        path: file.path.clone(),
        what: "writing the summary",
        source,
    })?;
    let inner = file.writer.into_inner();
    let handle = inner.into_inner().map_err(|e| RecordError::Io {
        path: file.path.clone(),
        what: "flushing",
        source: e.into_error(),
    })?;
    handle.sync_all().map_err(|source| RecordError::Io {
        path: file.path.clone(),
        what: "syncing to disk",
        source,
    })
}
