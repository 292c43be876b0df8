//! [`Reader`]: reads a recording back, file after file, message by message, validating
//! everything (container, channels, payloads) and stopping at the first error;
//! [`recording_info`], the recording metadata of a file; and [`summary`], the per-channel
//! counts from a file's MCAP summary.

use std::{
    collections::{BTreeMap, HashMap, VecDeque},
    fs::File,
    io::{BufReader, Read, Seek, SeekFrom},
    path::{Path, PathBuf},
};

use mcap::{
    Channel,
    io::MessageReader,
    records::{Record, op},
    sans_io::{
        LinearReadEvent, LinearReader, LinearReaderOptions,
        summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions},
    },
};
use roadfuse_wire::{DetectionFrame, TrackFrame};

use crate::{
    METADATA_SENSOR_ID, METADATA_SENSOR_NAME, RECORDING_METADATA_NAME,
    encoding::{
        DETECTION_ENCODING, HEALTH_ENCODING, REFERENCE_ENCODING, TRACK_ENCODING,
        decode_detection_frame, decode_health, decode_reference, decode_track_frame,
        encode_detection_frame, encode_track_frame,
    },
    error::{DecodeError, RecordError},
    info::{RecordingInfo, ReferencePoint},
    writer::rotation_path,
};

/// The largest record (or chunk) the reader accepts, so a hostile length cannot make it
/// allocate more. The recorder's chunks are about [`crate::writer::CHUNK_BYTES`].
pub const READ_RECORD_LIMIT_BYTES: usize = 16 * 1024 * 1024;

/// One recorded message, decoded and validated.
///
/// Equality is bitwise on what a recording keeps: the frame headers and the used entries
/// (floats by bit pattern, so equal NaNs are equal and `-0.0 != 0.0`), the counters, the
/// sensor name, the reference points and the arrival time.
#[derive(Debug, Clone)]
pub enum Recorded {
    /// A detection frame of the sensor registered as `sensor` (its channel's name).
    Detection {
        /// The sensor's name (the channel is `/detections/<sensor>`).
        sensor: String,
        /// When the frame arrived, CLOCK_MONOTONIC ns (the message's log time).
        arrival_ns: i64,
        /// The frame; its header carries the sensor id.
        frame: Box<DetectionFrame>,
    },
    /// A track frame.
    Track {
        /// When the frame arrived, CLOCK_MONOTONIC ns.
        arrival_ns: i64,
        /// The frame.
        frame: Box<TrackFrame>,
    },
    /// A snapshot of health counters.
    Health {
        /// When the snapshot was taken, CLOCK_MONOTONIC ns.
        arrival_ns: i64,
        /// Counter name → value.
        counters: BTreeMap<String, u64>,
    },
    /// The target vehicle's reference position at one sample time (`/reference`).
    Reference {
        /// When the point was recorded, CLOCK_MONOTONIC ns (not its sample time, which is
        /// `point.stamp_ns`).
        arrival_ns: i64,
        /// The point, in the site ENU frame.
        point: ReferencePoint,
    },
}

impl Recorded {
    /// The message's arrival time, ns.
    pub fn arrival_ns(&self) -> i64 {
        match self {
            Self::Detection { arrival_ns, .. }
            | Self::Track { arrival_ns, .. }
            | Self::Health { arrival_ns, .. }
            | Self::Reference { arrival_ns, .. } => *arrival_ns,
        }
    }
}

impl PartialEq for Recorded {
    fn eq(&self, other: &Self) -> bool {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        match (self, other) {
            (
                Self::Detection {
                    sensor,
                    arrival_ns,
                    frame,
                },
                Self::Detection {
                    sensor: sensor_b,
                    arrival_ns: arrival_b,
                    frame: frame_b,
                },
            ) => {
                encode_detection_frame(frame, &mut a);
                encode_detection_frame(frame_b, &mut b);
                sensor == sensor_b && arrival_ns == arrival_b && a == b
            }
            (
                Self::Track { arrival_ns, frame },
                Self::Track {
                    arrival_ns: arrival_b,
                    frame: frame_b,
                },
            ) => {
                encode_track_frame(frame, &mut a);
                encode_track_frame(frame_b, &mut b);
                arrival_ns == arrival_b && a == b
            }
            (
                Self::Health {
                    arrival_ns,
                    counters,
                },
                Self::Health {
                    arrival_ns: arrival_b,
                    counters: counters_b,
                },
            ) => arrival_ns == arrival_b && counters == counters_b,
            (
                Self::Reference { arrival_ns, point },
                Self::Reference {
                    arrival_ns: arrival_b,
                    point: point_b,
                },
            ) => arrival_ns == arrival_b && point == point_b,
            _ => false,
        }
    }
}

/// The files of the recording whose first file is `base`: `base`, then `base`'s rotation
/// files ([`rotation_path`]) while they exist.
pub fn recording_files(base: &Path) -> Vec<PathBuf> {
    let mut files = vec![base.to_path_buf()];
    for index in 1.. {
        let next = rotation_path(base, index);
        if !next.exists() {
            break;
        }
        files.push(next);
    }
    files
}

/// Reads the whole recording whose first file is `base` (with its rotation files).
pub fn read_recording(base: impl AsRef<Path>) -> Reader {
    Reader::new(recording_files(base.as_ref()))
}

/// What a channel carries, worked out once per channel and file.
#[derive(Debug, Clone)]
enum Kind {
    Detection { sensor_id: u16, sensor: String },
    Track,
    Health,
    Reference,
}

struct OpenReader {
    path: PathBuf,
    messages: MessageReader<BufReader<File>>,
    kinds: HashMap<u16, Kind>,
}

/// Iterates the messages of a list of files in order; within a file in file order (the order
/// written, which is arrival order for a live recording). Yields nothing after the first
/// error.
pub struct Reader {
    files: VecDeque<PathBuf>,
    current: Option<OpenReader>,
    done: bool,
}

impl Reader {
    /// A reader over `files`, read one after the other.
    pub fn new(files: impl IntoIterator<Item = impl Into<PathBuf>>) -> Self {
        Self {
            files: files.into_iter().map(Into::into).collect(),
            current: None,
            done: false,
        }
    }

    fn next_item(&mut self) -> Option<Result<Recorded, RecordError>> {
        loop {
            if self.current.is_none() {
                let path = self.files.pop_front()?;
                let file = match File::open(&path) {
                    Ok(f) => f,
                    Err(source) => {
                        return Some(Err(RecordError::Io {
                            path,
                            what: "opening the recording",
                            source,
                        }));
                    }
                };
                let options = LinearReaderOptions::default()
                    .with_prevalidate_chunk_crcs(true)
                    .with_validate_chunk_crcs(true)
                    .with_validate_data_section_crc(true)
                    .with_validate_summary_section_crc(true)
                    .with_check_finishes_after_end_magic(true)
                    .with_record_length_limit(READ_RECORD_LIMIT_BYTES);
                self.current = Some(OpenReader {
                    path,
                    messages: MessageReader::new_with_options(BufReader::new(file), options),
                    kinds: HashMap::new(),
                });
            }
            let open = self.current.as_mut()?;
            match open.messages.next() {
                None => {
                    self.current = None;
                }
                Some(Err(source)) => {
                    return Some(Err(RecordError::Mcap {
                        path: open.path.clone(),
                        what: "reading",
                        source,
                    }));
                }
                Some(Ok(message)) => return Some(decode(open, &message)),
            }
        }
    }
}

impl Iterator for Reader {
    type Item = Result<Recorded, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let item = self.next_item();
        if !matches!(item, Some(Ok(_))) {
            self.done = true;
            self.current = None;
        }
        item
    }
}

fn channel_kind(channel: &Channel<'_>) -> Result<Kind, DecodeError> {
    match channel.message_encoding.as_str() {
        DETECTION_ENCODING => {
            let meta = |key: &str| {
                channel
                    .metadata
                    .get(key)
                    .ok_or_else(|| DecodeError::Metadata(format!("no {key:?}")))
            };
            let id = meta(METADATA_SENSOR_ID)?;
            let sensor_id = id
                .parse::<u16>()
                .map_err(|_| DecodeError::Metadata(format!("{METADATA_SENSOR_ID:?} = {id:?}")))?;
            let sensor = meta(METADATA_SENSOR_NAME)?.clone();
            Ok(Kind::Detection { sensor_id, sensor })
        }
        TRACK_ENCODING => Ok(Kind::Track),
        HEALTH_ENCODING => Ok(Kind::Health),
        REFERENCE_ENCODING => Ok(Kind::Reference),
        other => Err(DecodeError::UnknownEncoding(other.to_owned())),
    }
}

fn decode(open: &mut OpenReader, message: &mcap::Message<'_>) -> Result<Recorded, RecordError> {
    let channel = &message.channel;
    let fail = |error: DecodeError| RecordError::Message {
        path: open.path.clone(),
        topic: channel.topic.clone(),
        sequence: message.sequence,
        log_time_ns: message.log_time,
        error,
    };
    let kind = match open.kinds.get(&channel.id) {
        Some(kind) => kind.clone(),
        None => {
            let kind = channel_kind(channel).map_err(fail)?;
            open.kinds.insert(channel.id, kind.clone());
            kind
        }
    };
    let arrival_ns = i64::try_from(message.log_time)
        .map_err(|_| fail(DecodeError::LogTime(message.log_time)))?;
    let data: &[u8] = &message.data;
    match kind {
        Kind::Detection { sensor_id, sensor } => {
            let frame = decode_detection_frame(data).map_err(fail)?;
            if frame.header.sensor_id != sensor_id {
                return Err(fail(DecodeError::SensorMismatch {
                    channel: sensor_id,
                    found: frame.header.sensor_id,
                }));
            }
            Ok(Recorded::Detection {
                sensor,
                arrival_ns,
                frame,
            })
        }
        Kind::Track => Ok(Recorded::Track {
            arrival_ns,
            frame: decode_track_frame(data).map_err(fail)?,
        }),
        Kind::Health => Ok(Recorded::Health {
            arrival_ns,
            counters: decode_health(data).map_err(fail)?,
        }),
        Kind::Reference => Ok(Recorded::Reference {
            arrival_ns,
            point: decode_reference(data).map_err(fail)?,
        }),
    }
}

/// The recording metadata ([`RecordingInfo`]: site origin, run, segments) of the file `path`
/// (any file of a recording: each repeats it), from its `roadfuse.recording` metadata record.
///
/// The recorder writes that record before any message, so only the records before the first
/// message are read (memory bounded by [`READ_RECORD_LIMIT_BYTES`]); a file without one has no
/// info ([`RecordingInfo::default`]). This does not check the rest of the file: the
/// [`Reader`] does. Errors name the file: unreadable, not MCAP, or a record whose entries are
/// invalid ([`RecordError::Metadata`], each problem naming its key).
pub fn recording_info(path: impl AsRef<Path>) -> Result<RecordingInfo, RecordError> {
    let path = path.as_ref();
    let mcap_err = |source| RecordError::Mcap {
        path: path.to_path_buf(),
        what: "reading the metadata",
        source,
    };
    let mut file = File::open(path).map_err(|source| RecordError::Io {
        path: path.to_path_buf(),
        what: "opening the recording",
        source,
    })?;
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default().with_record_length_limit(READ_RECORD_LIMIT_BYTES),
    );
    while let Some(event) = reader.next_event() {
        match event.map_err(mcap_err)? {
            LinearReadEvent::ReadRequest(n) => {
                let read = loop {
                    match file.read(reader.insert(n)) {
                        Ok(read) => break read,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(source) => {
                            return Err(RecordError::Io {
                                path: path.to_path_buf(),
                                what: "reading",
                                source,
                            });
                        }
                    }
                };
                reader.notify_read(read);
            }
            LinearReadEvent::Record { opcode, .. } if opcode == op::MESSAGE => break,
            LinearReadEvent::Record { opcode, data } if opcode == op::METADATA => {
                let Record::Metadata(m) = mcap::parse_record(opcode, data).map_err(mcap_err)?
                else {
                    continue;
                };
                if m.name != RECORDING_METADATA_NAME {
                    continue;
                }
                return RecordingInfo::from_metadata(&m.metadata).map_err(|problems| {
                    RecordError::Metadata {
                        path: path.to_path_buf(),
                        problems,
                    }
                });
            }
            LinearReadEvent::Record { .. } => {}
        }
    }
    Ok(RecordingInfo::default())
}

/// One channel of a file, from its summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSummary {
    /// Channel topic (`/detections/<sensor>`, `/tracks`, `/health`, `/reference`).
    pub topic: String,
    /// The channel's message encoding.
    pub message_encoding: String,
    /// The channel's metadata (sensor id and name on detection channels).
    pub metadata: BTreeMap<String, String>,
    /// Messages on the channel in this file.
    pub message_count: u64,
}

/// A file's MCAP summary: its channels with their message counts, and its time span.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileSummary {
    /// The channels, by topic.
    pub channels: BTreeMap<String, ChannelSummary>,
    /// All messages in the file.
    pub message_count: u64,
    /// Earliest log (arrival) time, ns (0 when the file holds no message).
    pub start_ns: u64,
    /// Latest log time, ns.
    pub end_ns: u64,
}

/// Reads the summary section of one file (seeking to its footer, not reading the data).
pub fn summary(path: impl AsRef<Path>) -> Result<FileSummary, RecordError> {
    let path = path.as_ref();
    let io = |what: &'static str| {
        move |source| RecordError::Io {
            path: path.to_path_buf(),
            what,
            source,
        }
    };
    let mut file = File::open(path).map_err(io("opening the recording"))?;
    let size = file.metadata().map_err(io("reading its size"))?.len();
    let mut reader = SummaryReader::new_with_options(
        SummaryReaderOptions::default()
            .with_file_size(size)
            .with_record_length_limit(READ_RECORD_LIMIT_BYTES),
    );
    while let Some(event) = reader.next_event() {
        let event = event.map_err(|source| RecordError::Mcap {
            path: path.to_path_buf(),
            what: "reading the summary",
            source,
        })?;
        match event {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n)).map_err(io("reading"))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let to = match to {
                    // Resolve against the known size so a hostile offset cannot seek before 0.
                    SeekFrom::End(back) => SeekFrom::Start(size.saturating_add_signed(back)),
                    other => other,
                };
                let pos = file.seek(to).map_err(io("seeking"))?;
                reader.notify_seeked(pos);
            }
        }
    }
    let no_summary = || RecordError::NoSummary {
        path: path.to_path_buf(),
    };
    let summary = reader.finish().ok_or_else(no_summary)?;
    let stats = summary.stats.as_ref().ok_or_else(no_summary)?;
    let channels = summary
        .channels
        .values()
        .map(|c| {
            let count = stats
                .channel_message_counts
                .get(&c.id)
                .copied()
                .unwrap_or(0);
            (
                c.topic.clone(),
                ChannelSummary {
                    topic: c.topic.clone(),
                    message_encoding: c.message_encoding.clone(),
                    metadata: c.metadata.clone(),
                    message_count: count,
                },
            )
        })
        .collect();
    Ok(FileSummary {
        channels,
        message_count: stats.message_count,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
    })
}
