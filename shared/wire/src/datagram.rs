//! The UDP datagram format of detection frames (version [`DATAGRAM_VERSION`]): how any sensor,
//! inside or outside roadfuse, sends one scan to `roadfuse udp-ingest`. The byte layout, the
//! versioning rule and examples are in `docs/datagram-format.md` (its example is checked by a
//! test here); this module is the codec.
//!
//! A datagram is a 64-byte header followed by `count` fixed-size 64-byte detection records,
//! little-endian throughout, nothing else: its length is exactly
//! `HEADER_LEN + count · RECORD_LEN`. The detections are in one of three frames
//! ([`FrameKind`]): the site ENU frame, WGS84, or a moving platform's body frame with the
//! platform's pose ([`PlatformPose`]) in the header. Converting to the site ENU frame is the
//! receiver's job (it knows the site origin); this module only moves bytes and checks them.
//!
//! Decoding is an input boundary: the sender is assumed hostile. [`decode`] never panics and
//! never allocates; it writes the records into the caller's buffer and refuses, with a typed
//! [`DatagramError`] naming the field, a wrong magic or version, a truncated or oversized
//! datagram, a count beyond [`MAX_DETECTIONS`] or not matching the length, unknown flag bits,
//! an unknown frame or pose kind, non-zero reserved bytes, and non-finite or out-of-range
//! values. What the values mean for tracking ([`Detection::validate`], the site radius, …) is
//! checked after conversion, by the receiver.
//!
//! ```
//! use roadfuse_wire::Detection;
//! use roadfuse_wire::datagram::{self, DatagramHeader, FrameKind, MAX_DATAGRAM_LEN};
//!
//! let header = DatagramHeader::new(2, 7, 1_500_000_000, FrameKind::Enu);
//! let mut bytes = [0u8; MAX_DATAGRAM_LEN];
//! let n = datagram::encode(&header, &[Detection::at(12.5, -3.0)], &mut bytes)?;
//! assert_eq!(n, datagram::datagram_len(1));
//!
//! let mut out = [Detection::at(0.0, 0.0); 4];
//! let (got, count) = datagram::decode(&bytes[..n], &mut out)?;
//! assert_eq!((got, count), (header, 1));
//! assert_eq!(out[0], Detection::at(12.5, -3.0));
//! assert!(datagram::decode(&bytes[..n - 1], &mut out).is_err());
//! # Ok::<(), datagram::DatagramError>(())
//! ```

use crate::{Detection, MAX_DETECTIONS};

/// The first four bytes of every datagram.
pub const MAGIC: [u8; 4] = *b"RFDG";
/// The layout version this build writes and reads. A change of the layout or of a field's
/// meaning bumps it; a receiver refuses every other version.
pub const DATAGRAM_VERSION: u16 = 1;
/// Bytes of the header.
pub const HEADER_LEN: usize = 64;
/// Bytes of one detection record.
pub const RECORD_LEN: usize = 64;
/// The longest valid datagram: a header and [`MAX_DETECTIONS`] records (8256 bytes).
pub const MAX_DATAGRAM_LEN: usize = HEADER_LEN + RECORD_LEN * MAX_DETECTIONS;

/// Datagram flag: the sender's last frame of this stream (it may carry detections).
pub const DG_FLAG_END_OF_STREAM: u16 = 1 << 0;
/// Datagram flag: an empty frame saying "alive, nothing detected" (`count` must be 0).
pub const DG_FLAG_HEARTBEAT: u16 = 1 << 1;
/// Every flag bit version 1 defines; others are refused.
pub const DG_KNOWN_FLAGS: u16 = DG_FLAG_END_OF_STREAM | DG_FLAG_HEARTBEAT;

/// Length of a datagram of `count` detections.
pub const fn datagram_len(count: usize) -> usize {
    HEADER_LEN + RECORD_LEN * count
}

/// The frame the detections of a datagram are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameKind {
    /// Site ENU: `x` east, `y` north, metres; heading ENU yaw (0 = east, counter-clockwise),
    /// radians; covariance in ENU, m².
    Enu,
    /// WGS84: `x` latitude, `y` longitude, degrees; heading compass degrees (0 = north,
    /// clockwise); covariance in the local ENU tangent plane, m².
    Wgs84,
    /// A moving platform's body frame: `x` forward, `y` left, metres; heading radians
    /// counter-clockwise from the platform's forward axis; covariance in the body frame, m².
    /// The platform's pose is in the header.
    Body,
}

impl FrameKind {
    /// Every kind, in code order.
    pub const ALL: [Self; 3] = [Self::Enu, Self::Wgs84, Self::Body];

    /// The byte on the wire.
    pub const fn code(self) -> u8 {
        match self {
            Self::Enu => 1,
            Self::Wgs84 => 2,
            Self::Body => 3,
        }
    }

    /// The kind of a wire byte.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(Self::Enu),
            2 => Some(Self::Wgs84),
            3 => Some(Self::Body),
            _ => None,
        }
    }

    /// The name used in configuration and on command lines (`enu`, `wgs84`, `body`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Enu => "enu",
            Self::Wgs84 => "wgs84",
            Self::Body => "body",
        }
    }

    /// The kind of a name ([`Self::name`]).
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The names of the record's position fields in this frame (for error messages).
    const fn position_fields(self) -> (&'static str, &'static str) {
        match self {
            Self::Enu => ("x_m", "y_m"),
            Self::Wgs84 => ("lat_deg", "lon_deg"),
            Self::Body => ("forward_m", "left_m"),
        }
    }
}

/// The pose of a moving platform at the datagram's stamp (frame [`FrameKind::Body`] only).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlatformPose {
    /// In the site ENU frame: position, metres, and the ENU yaw of the forward axis, radians.
    Enu {
        /// East, metres.
        east_m: f64,
        /// North, metres.
        north_m: f64,
        /// ENU yaw of the forward axis (0 = east, counter-clockwise), radians.
        yaw_rad: f64,
    },
    /// In WGS84: position, degrees, and the compass heading of the forward axis, degrees.
    Wgs84 {
        /// Latitude, degrees.
        lat_deg: f64,
        /// Longitude, degrees.
        lon_deg: f64,
        /// Compass heading of the forward axis (0 = north, clockwise), degrees.
        heading_deg: f64,
    },
}

impl PlatformPose {
    fn code(self) -> u8 {
        match self {
            Self::Enu { .. } => 1,
            Self::Wgs84 { .. } => 2,
        }
    }

    fn values(self) -> [f64; 3] {
        match self {
            Self::Enu {
                east_m,
                north_m,
                yaw_rad,
            } => [east_m, north_m, yaw_rad],
            Self::Wgs84 {
                lat_deg,
                lon_deg,
                heading_deg,
            } => [lat_deg, lon_deg, heading_deg],
        }
    }
}

/// Everything a datagram says besides its detections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DatagramHeader {
    /// The sending sensor's configured id (`[[sensor]] id` of sensors.toml).
    pub sensor_id: u16,
    /// [`DG_FLAG_END_OF_STREAM`], [`DG_FLAG_HEARTBEAT`].
    pub flags: u16,
    /// The sender's datagram counter: 0 for its first, +1 per datagram (gaps are losses).
    pub sequence: u64,
    /// Sample time of the scan on the common time base, ns.
    pub stamp_ns: i64,
    /// The frame of the detections.
    pub frame: FrameKind,
    /// The platform pose: `Some` exactly when `frame` is [`FrameKind::Body`].
    pub pose: Option<PlatformPose>,
}

impl DatagramHeader {
    /// A header without flags or pose.
    pub const fn new(sensor_id: u16, sequence: u64, stamp_ns: i64, frame: FrameKind) -> Self {
        Self {
            sensor_id,
            flags: 0,
            sequence,
            stamp_ns,
            frame,
            pose: None,
        }
    }

    /// With these flags.
    pub const fn with_flags(mut self, flags: u16) -> Self {
        self.flags = flags;
        self
    }

    /// With the platform pose (frame [`FrameKind::Body`]).
    pub const fn with_pose(mut self, pose: PlatformPose) -> Self {
        self.pose = Some(pose);
        self
    }

    /// Whether the end-of-stream flag is set.
    pub const fn is_end_of_stream(&self) -> bool {
        self.flags & DG_FLAG_END_OF_STREAM != 0
    }

    /// Whether the heartbeat flag is set.
    pub const fn is_heartbeat(&self) -> bool {
        self.flags & DG_FLAG_HEARTBEAT != 0
    }
}

/// Why a datagram was refused (decoding) or could not be written (encoding).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DatagramError {
    /// Shorter than the header.
    #[error("datagram of {len} bytes is shorter than the {HEADER_LEN}-byte header")]
    Truncated {
        /// Bytes received.
        len: usize,
    },
    /// Longer than [`MAX_DATAGRAM_LEN`].
    #[error("datagram of {len} bytes or more exceeds the maximum of {MAX_DATAGRAM_LEN}")]
    Oversized {
        /// Bytes received (at least).
        len: usize,
    },
    /// The first four bytes are not [`MAGIC`].
    #[error("field `magic` is {found:02x?}, expected \"RFDG\"")]
    Magic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// Another layout version.
    #[error("field `version` is {found}, this build reads version {expected}")]
    Version {
        /// Version in the datagram.
        found: u16,
        /// Version this build understands.
        expected: u16,
    },
    /// `count` beyond [`MAX_DETECTIONS`].
    #[error("field `count` is {count}, beyond the maximum of {max}")]
    Count {
        /// The count found.
        count: usize,
        /// [`MAX_DETECTIONS`].
        max: usize,
    },
    /// The length is not `HEADER_LEN + count · RECORD_LEN`.
    #[error("field `count` is {count}, which needs {expected} bytes, but the datagram has {len}")]
    Length {
        /// The count found.
        count: usize,
        /// Bytes received.
        len: usize,
        /// Bytes `count` needs.
        expected: usize,
    },
    /// Flag bits this version does not define.
    #[error("field `flags` is {flags:#06x}: unknown bits {unknown:#06x}")]
    Flags {
        /// The flags found.
        flags: u16,
        /// The undefined bits among them.
        unknown: u16,
    },
    /// A heartbeat that carries detections.
    #[error("field `count` is {count} in a heartbeat, which must be empty")]
    HeartbeatNotEmpty {
        /// The count found.
        count: usize,
    },
    /// A frame kind code this version does not define.
    #[error("field `frame_kind` is {code}, expected 1 (enu), 2 (wgs84) or 3 (body)")]
    FrameKind {
        /// The code found.
        code: u8,
    },
    /// A pose kind that is unknown or does not fit the frame (a body frame needs a pose, the
    /// others must have none).
    #[error("field `pose_kind` is {code} with frame {frame}: {expected}")]
    PoseKind {
        /// The code found.
        code: u8,
        /// The datagram's frame kind.
        frame: &'static str,
        /// What the frame needs.
        expected: &'static str,
    },
    /// A reserved field is not zero.
    #[error("reserved field `{field}` is {value:#x}, must be 0")]
    Reserved {
        /// Which reserved field.
        field: &'static str,
        /// Its value.
        value: u64,
    },
    /// A value that must be finite (or, for optional record fields, finite or NaN) is not.
    #[error("{}field `{field}` must be finite, got {value}", record_prefix(*index))]
    NonFinite {
        /// The record index, `None` for a header field.
        index: Option<usize>,
        /// The field.
        field: &'static str,
        /// The value found.
        value: f64,
    },
    /// A finite value outside its range (latitude, longitude).
    #[error("{}field `{field}` = {value} is out of range: {allowed}", record_prefix(*index))]
    OutOfRange {
        /// The record index, `None` for a header field.
        index: Option<usize>,
        /// The field.
        field: &'static str,
        /// The value found.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// The caller's buffer is too small (bytes when encoding, detections when decoding).
    #[error("buffer holds {capacity} but {needed} are needed")]
    Buffer {
        /// What the buffer holds.
        capacity: usize,
        /// What was needed.
        needed: usize,
    },
}

fn record_prefix(index: Option<usize>) -> String {
    index.map(|i| format!("record {i}: ")).unwrap_or_default()
}

impl DatagramError {
    /// A short stable name of the error's kind (counter and log keys).
    pub const fn reason(&self) -> &'static str {
        match self {
            Self::Truncated { .. } => "truncated",
            Self::Oversized { .. } => "oversized",
            Self::Magic { .. } => "magic",
            Self::Version { .. } => "version",
            Self::Count { .. } => "count",
            Self::Length { .. } => "length",
            Self::Flags { .. } => "flags",
            Self::HeartbeatNotEmpty { .. } => "heartbeat_not_empty",
            Self::FrameKind { .. } => "frame_kind",
            Self::PoseKind { .. } => "pose_kind",
            Self::Reserved { .. } => "reserved",
            Self::NonFinite { .. } => "non_finite",
            Self::OutOfRange { .. } => "out_of_range",
            Self::Buffer { .. } => "buffer",
        }
    }

    /// Every [`Self::reason`], in declaration order.
    pub const REASONS: [&'static str; 14] = [
        "truncated",
        "oversized",
        "magic",
        "version",
        "count",
        "length",
        "flags",
        "heartbeat_not_empty",
        "frame_kind",
        "pose_kind",
        "reserved",
        "non_finite",
        "out_of_range",
        "buffer",
    ];
}

// Byte offsets of the header fields.
const OFF_VERSION: usize = 4;
const OFF_FLAGS: usize = 6;
const OFF_SENSOR: usize = 8;
const OFF_FRAME: usize = 10;
const OFF_POSE_KIND: usize = 11;
const OFF_COUNT: usize = 12;
const OFF_RESERVED0: usize = 14;
const OFF_SEQUENCE: usize = 16;
const OFF_STAMP: usize = 24;
const OFF_POSE: usize = 32;
const OFF_RESERVED1: usize = 56;

/// Little-endian readers over a slice known to be long enough (checked by the caller); a short
/// slice reads as zeros rather than panicking.
fn rd<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut out = [0u8; N];
    if let Some(src) = b.get(at..at + N) {
        out.copy_from_slice(src);
    }
    out
}
fn rd_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(rd(b, at))
}
fn rd_u64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(rd(b, at))
}
fn rd_f64(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(rd(b, at))
}
fn wr(b: &mut [u8], at: usize, bytes: &[u8]) {
    if let Some(dst) = b.get_mut(at..at + bytes.len()) {
        dst.copy_from_slice(bytes);
    }
}

fn finite(index: Option<usize>, field: &'static str, value: f64) -> Result<(), DatagramError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(DatagramError::NonFinite {
            index,
            field,
            value,
        })
    }
}

/// Finite or NaN (absent): infinities are refused.
fn optional(index: Option<usize>, field: &'static str, value: f64) -> Result<(), DatagramError> {
    if value.is_nan() {
        Ok(())
    } else {
        finite(index, field, value)
    }
}

fn in_range(
    index: Option<usize>,
    field: &'static str,
    value: f64,
    limit: f64,
    allowed: &'static str,
) -> Result<(), DatagramError> {
    finite(index, field, value)?;
    if value.abs() <= limit {
        Ok(())
    } else {
        Err(DatagramError::OutOfRange {
            index,
            field,
            value,
            allowed,
        })
    }
}

fn check_pose(frame: FrameKind, pose: Option<PlatformPose>) -> Result<(), DatagramError> {
    match (frame, pose) {
        (FrameKind::Body, None) => Err(DatagramError::PoseKind {
            code: 0,
            frame: frame.name(),
            expected: "a body frame needs pose kind 1 (enu) or 2 (wgs84)",
        }),
        (FrameKind::Body, Some(p)) => match p {
            PlatformPose::Enu {
                east_m,
                north_m,
                yaw_rad,
            } => {
                finite(None, "pose_east_m", east_m)?;
                finite(None, "pose_north_m", north_m)?;
                finite(None, "pose_yaw_rad", yaw_rad)
            }
            PlatformPose::Wgs84 {
                lat_deg,
                lon_deg,
                heading_deg,
            } => {
                in_range(None, "pose_lat_deg", lat_deg, 90.0, "[-90, 90]")?;
                in_range(None, "pose_lon_deg", lon_deg, 180.0, "[-180, 180]")?;
                finite(None, "pose_heading_deg", heading_deg)
            }
        },
        (_, Some(p)) => Err(DatagramError::PoseKind {
            code: p.code(),
            frame: frame.name(),
            expected: "only a body frame carries a pose (pose kind 0)",
        }),
        (_, None) => Ok(()),
    }
}

fn check_record(frame: FrameKind, i: usize, d: &Detection) -> Result<(), DatagramError> {
    let at = Some(i);
    let (fx, fy) = frame.position_fields();
    match frame {
        FrameKind::Wgs84 => {
            in_range(at, fx, d.x_m, 90.0, "[-90, 90]")?;
            in_range(at, fy, d.y_m, 180.0, "[-180, 180]")?;
        }
        FrameKind::Enu | FrameKind::Body => {
            finite(at, fx, d.x_m)?;
            finite(at, fy, d.y_m)?;
        }
    }
    optional(at, "speed_mps", d.speed_mps)?;
    optional(
        at,
        if frame == FrameKind::Wgs84 {
            "heading_deg"
        } else {
            "heading_rad"
        },
        d.heading_rad,
    )?;
    optional(at, "cov_xx_m2", d.cov_xx_m2)?;
    optional(at, "cov_xy_m2", d.cov_xy_m2)?;
    optional(at, "cov_yy_m2", d.cov_yy_m2)?;
    finite(at, "confidence", f64::from(d.confidence))
}

fn check_header(h: &DatagramHeader, count: usize) -> Result<(), DatagramError> {
    if h.flags & !DG_KNOWN_FLAGS != 0 {
        return Err(DatagramError::Flags {
            flags: h.flags,
            unknown: h.flags & !DG_KNOWN_FLAGS,
        });
    }
    if h.is_heartbeat() && count != 0 {
        return Err(DatagramError::HeartbeatNotEmpty { count });
    }
    check_pose(h.frame, h.pose)
}

/// Writes the datagram of `header` and `detections` into `out` and returns its length
/// ([`datagram_len`]). Refuses what [`decode`] would refuse (so a sender finds its own faults),
/// and an `out` shorter than the datagram.
pub fn encode(
    header: &DatagramHeader,
    detections: &[Detection],
    out: &mut [u8],
) -> Result<usize, DatagramError> {
    let count = detections.len();
    if count > MAX_DETECTIONS {
        return Err(DatagramError::Count {
            count,
            max: MAX_DETECTIONS,
        });
    }
    let len = datagram_len(count);
    if out.len() < len {
        return Err(DatagramError::Buffer {
            capacity: out.len(),
            needed: len,
        });
    }
    check_header(header, count)?;
    for (i, d) in detections.iter().enumerate() {
        check_record(header.frame, i, d)?;
    }
    let b = &mut out[..len];
    b[..HEADER_LEN].fill(0);
    wr(b, 0, &MAGIC);
    wr(b, OFF_VERSION, &DATAGRAM_VERSION.to_le_bytes());
    wr(b, OFF_FLAGS, &header.flags.to_le_bytes());
    wr(b, OFF_SENSOR, &header.sensor_id.to_le_bytes());
    b[OFF_FRAME] = header.frame.code();
    b[OFF_POSE_KIND] = header.pose.map_or(0, PlatformPose::code);
    // `count` ≤ MAX_DETECTIONS (128) fits a u16.
    wr(b, OFF_COUNT, &(count as u16).to_le_bytes());
    wr(b, OFF_SEQUENCE, &header.sequence.to_le_bytes());
    wr(b, OFF_STAMP, &header.stamp_ns.to_le_bytes());
    if let Some(p) = header.pose {
        for (k, v) in p.values().into_iter().enumerate() {
            wr(b, OFF_POSE + 8 * k, &v.to_le_bytes());
        }
    }
    for (i, d) in detections.iter().enumerate() {
        let r = HEADER_LEN + RECORD_LEN * i;
        let fields = [
            d.x_m,
            d.y_m,
            d.speed_mps,
            d.heading_rad,
            d.cov_xx_m2,
            d.cov_xy_m2,
            d.cov_yy_m2,
        ];
        for (k, v) in fields.into_iter().enumerate() {
            wr(b, r + 8 * k, &v.to_le_bytes());
        }
        wr(b, r + 56, &d.confidence.to_le_bytes());
        wr(b, r + 60, &d.object_id.to_le_bytes());
    }
    Ok(len)
}

/// Reads a datagram: its header, and its records into `out[..count]` (bit for bit, NaN payloads
/// included). Returns the header and `count`. Never panics, never allocates; on error the
/// contents of `out` are unspecified.
pub fn decode(
    bytes: &[u8],
    out: &mut [Detection],
) -> Result<(DatagramHeader, usize), DatagramError> {
    let len = bytes.len();
    if len < HEADER_LEN {
        return Err(DatagramError::Truncated { len });
    }
    if len > MAX_DATAGRAM_LEN {
        return Err(DatagramError::Oversized { len });
    }
    let magic: [u8; 4] = rd(bytes, 0);
    if magic != MAGIC {
        return Err(DatagramError::Magic { found: magic });
    }
    let version = rd_u16(bytes, OFF_VERSION);
    if version != DATAGRAM_VERSION {
        return Err(DatagramError::Version {
            found: version,
            expected: DATAGRAM_VERSION,
        });
    }
    let count = usize::from(rd_u16(bytes, OFF_COUNT));
    if count > MAX_DETECTIONS {
        return Err(DatagramError::Count {
            count,
            max: MAX_DETECTIONS,
        });
    }
    let expected = datagram_len(count);
    if len != expected {
        return Err(DatagramError::Length {
            count,
            len,
            expected,
        });
    }
    let reserved0 = rd_u16(bytes, OFF_RESERVED0);
    if reserved0 != 0 {
        return Err(DatagramError::Reserved {
            field: "reserved0",
            value: u64::from(reserved0),
        });
    }
    let reserved1 = rd_u64(bytes, OFF_RESERVED1);
    if reserved1 != 0 {
        return Err(DatagramError::Reserved {
            field: "reserved1",
            value: reserved1,
        });
    }
    let code = bytes[OFF_FRAME];
    let frame = FrameKind::from_code(code).ok_or(DatagramError::FrameKind { code })?;
    let pose_code = bytes[OFF_POSE_KIND];
    let [a, b, c] = [0, 1, 2].map(|k| rd_f64(bytes, OFF_POSE + 8 * k));
    let pose = match pose_code {
        0 => {
            // No pose: the pose bytes are reserved.
            let raw = [0, 1, 2].map(|k| rd_u64(bytes, OFF_POSE + 8 * k));
            if let Some(&v) = raw.iter().find(|&&v| v != 0) {
                return Err(DatagramError::Reserved {
                    field: "pose",
                    value: v,
                });
            }
            None
        }
        1 => Some(PlatformPose::Enu {
            east_m: a,
            north_m: b,
            yaw_rad: c,
        }),
        2 => Some(PlatformPose::Wgs84 {
            lat_deg: a,
            lon_deg: b,
            heading_deg: c,
        }),
        code => {
            return Err(DatagramError::PoseKind {
                code,
                frame: frame.name(),
                expected: "pose kind 0 (none), 1 (enu) or 2 (wgs84)",
            });
        }
    };
    let header = DatagramHeader {
        sensor_id: rd_u16(bytes, OFF_SENSOR),
        flags: rd_u16(bytes, OFF_FLAGS),
        sequence: rd_u64(bytes, OFF_SEQUENCE),
        stamp_ns: i64::from_le_bytes(rd(bytes, OFF_STAMP)),
        frame,
        pose,
    };
    check_header(&header, count)?;
    if out.len() < count {
        return Err(DatagramError::Buffer {
            capacity: out.len(),
            needed: count,
        });
    }
    for (i, slot) in out[..count].iter_mut().enumerate() {
        let r = HEADER_LEN + RECORD_LEN * i;
        let f = |k: usize| rd_f64(bytes, r + 8 * k);
        let d = Detection {
            x_m: f(0),
            y_m: f(1),
            speed_mps: f(2),
            heading_rad: f(3),
            cov_xx_m2: f(4),
            cov_xy_m2: f(5),
            cov_yy_m2: f(6),
            confidence: f32::from_le_bytes(rd(bytes, r + 56)),
            object_id: u32::from_le_bytes(rd(bytes, r + 60)),
        };
        check_record(frame, i, &d)?;
        *slot = d;
    }
    Ok((header, count))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample() -> (DatagramHeader, Vec<Detection>) {
        let h = DatagramHeader::new(2, 41, -7, FrameKind::Body)
            .with_flags(DG_FLAG_END_OF_STREAM)
            .with_pose(PlatformPose::Wgs84 {
                lat_deg: 42.3,
                lon_deg: -83.7,
                heading_deg: 271.5,
            });
        let d = vec![
            Detection::at(1.0, -2.0),
            Detection::at(3.5, 4.0)
                .with_motion(7.0, 0.25)
                .with_covariance(0.5, 0.1, 0.4)
                .with_confidence(0.75)
                .with_object_id(99),
        ];
        (h, d)
    }

    fn encoded(h: &DatagramHeader, d: &[Detection]) -> Vec<u8> {
        let mut b = vec![0u8; MAX_DATAGRAM_LEN];
        let n = encode(h, d, &mut b).expect("encodes");
        b.truncate(n);
        b
    }

    #[test]
    fn layout_is_the_documented_one() {
        let (h, d) = sample();
        let b = encoded(&h, &d);
        assert_eq!(b.len(), 64 + 2 * 64);
        assert_eq!(&b[0..4], b"RFDG");
        assert_eq!(&b[4..6], &[1, 0], "version 1, little-endian");
        assert_eq!(&b[6..8], &[1, 0], "end-of-stream flag");
        assert_eq!(&b[8..10], &[2, 0], "sensor id");
        assert_eq!((b[10], b[11]), (3, 2), "body frame, WGS84 pose");
        assert_eq!(&b[12..14], &[2, 0], "count");
        assert_eq!(&b[16..24], &41u64.to_le_bytes());
        assert_eq!(&b[24..32], &(-7i64).to_le_bytes());
        assert_eq!(&b[32..40], &42.3f64.to_le_bytes());
        assert_eq!(&b[48..56], &271.5f64.to_le_bytes());
        let r1 = &b[128..192];
        assert_eq!(&r1[0..8], &3.5f64.to_le_bytes());
        assert_eq!(&r1[16..24], &7.0f64.to_le_bytes());
        assert_eq!(&r1[56..60], &0.75f32.to_le_bytes());
        assert_eq!(&r1[60..64], &99u32.to_le_bytes());
    }

    /// The example of `docs/datagram-format.md`, byte for byte.
    #[test]
    fn the_documented_example_is_what_encode_writes() {
        let doc = "
            52 46 44 47 01 00 00 00 02 00 01 00 01 00 00 00
            07 00 00 00 00 00 00 00 00 2f 68 59 00 00 00 00
            00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
            00 00 00 00 00 00 00 00 00 00 00 00 00 00 00 00
            00 00 00 00 00 00 29 40 00 00 00 00 00 00 08 c0
            00 00 00 00 00 00 20 40 33 33 33 33 33 33 f3 3f
            00 00 00 00 00 00 f8 7f 00 00 00 00 00 00 f8 7f
            00 00 00 00 00 00 f8 7f 00 00 80 3f 00 00 00 00";
        let want: Vec<u8> = doc
            .split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).expect("hex"))
            .collect();
        let h = DatagramHeader::new(2, 7, 1_500_000_000, FrameKind::Enu);
        let got = encoded(&h, &[Detection::at(12.5, -3.0).with_motion(8.0, 1.2)]);
        assert_eq!(got, want);
    }

    #[test]
    fn every_fault_is_a_typed_error_naming_the_field() {
        let (h, d) = sample();
        let good = encoded(&h, &d);
        let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
        let mut dec = |b: &[u8]| decode(b, &mut out).expect_err("refused");

        assert_eq!(dec(&good[..10]), DatagramError::Truncated { len: 10 });
        assert_eq!(
            dec(&vec![0u8; MAX_DATAGRAM_LEN + 1]),
            DatagramError::Oversized {
                len: MAX_DATAGRAM_LEN + 1
            }
        );
        let mut b = good.clone();
        b[0] = b'X';
        assert!(matches!(dec(&b), DatagramError::Magic { .. }));
        let mut b = good.clone();
        b[4] = 2;
        assert_eq!(
            dec(&b),
            DatagramError::Version {
                found: 2,
                expected: 1
            }
        );
        assert_eq!(
            dec(&good[..good.len() - 1]),
            DatagramError::Length {
                count: 2,
                len: 191,
                expected: 192
            }
        );
        let mut b = good.clone();
        b[12] = 200;
        assert_eq!(
            dec(&b),
            DatagramError::Count {
                count: 200,
                max: 128
            }
        );
        let mut b = good.clone();
        b[7] = 0x80;
        assert!(matches!(
            dec(&b),
            DatagramError::Flags {
                unknown: 0x8000,
                ..
            }
        ));
        let mut b = good.clone();
        b[10] = 9;
        assert_eq!(dec(&b), DatagramError::FrameKind { code: 9 });
        let mut b = good.clone();
        b[11] = 0;
        assert!(matches!(
            dec(&b),
            DatagramError::Reserved { field: "pose", .. }
        ));
        let mut b = good.clone();
        b[11] = 7;
        assert!(matches!(dec(&b), DatagramError::PoseKind { code: 7, .. }));
        let mut b = good.clone();
        b[15] = 1;
        assert!(matches!(
            dec(&b),
            DatagramError::Reserved {
                field: "reserved0",
                ..
            }
        ));
        let mut b = good.clone();
        b[32..40].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(
            dec(&b),
            DatagramError::NonFinite {
                index: None,
                field: "pose_lat_deg",
                ..
            }
        ));
        let mut b = good.clone();
        b[32..40].copy_from_slice(&91.0f64.to_le_bytes());
        assert!(matches!(
            dec(&b),
            DatagramError::OutOfRange {
                field: "pose_lat_deg",
                ..
            }
        ));
        let mut b = good.clone();
        b[64 + 64 + 8..64 + 64 + 16].copy_from_slice(&f64::INFINITY.to_le_bytes());
        let e = dec(&b);
        assert_eq!(
            e,
            DatagramError::NonFinite {
                index: Some(1),
                field: "left_m",
                value: f64::INFINITY
            }
        );
        assert_eq!(
            e.to_string(),
            "record 1: field `left_m` must be finite, got inf"
        );
        let mut b = good.clone();
        b[64 + 16..64 + 24].copy_from_slice(&f64::NEG_INFINITY.to_le_bytes());
        assert!(matches!(
            dec(&b),
            DatagramError::NonFinite {
                index: Some(0),
                field: "speed_mps",
                ..
            }
        ));
        // A heartbeat must be empty.
        let mut b = good.clone();
        b[6] = 2;
        assert_eq!(dec(&b), DatagramError::HeartbeatNotEmpty { count: 2 });
        // The caller's buffer must hold the count.
        let mut small = [Detection::at(0.0, 0.0); 1];
        assert_eq!(
            decode(&good, &mut small),
            Err(DatagramError::Buffer {
                capacity: 1,
                needed: 2
            })
        );
        // WGS84 positions are range-checked.
        let h = DatagramHeader::new(1, 0, 0, FrameKind::Wgs84);
        let mut raw = vec![0u8; MAX_DATAGRAM_LEN];
        assert!(matches!(
            encode(&h, &[Detection::at(0.0, 181.0)], &mut raw),
            Err(DatagramError::OutOfRange {
                index: Some(0),
                field: "lon_deg",
                ..
            })
        ));
        // Non-body frames carry no pose; a body frame needs one.
        let with_pose = DatagramHeader::new(1, 0, 0, FrameKind::Enu).with_pose(PlatformPose::Enu {
            east_m: 0.0,
            north_m: 0.0,
            yaw_rad: 0.0,
        });
        assert!(matches!(
            encode(&with_pose, &[], &mut raw),
            Err(DatagramError::PoseKind { code: 1, .. })
        ));
        assert!(matches!(
            encode(
                &DatagramHeader::new(1, 0, 0, FrameKind::Body),
                &[],
                &mut raw
            ),
            Err(DatagramError::PoseKind { code: 0, .. })
        ));
    }

    #[test]
    fn reasons_list_every_kind() {
        for r in DatagramError::REASONS {
            assert_eq!(
                DatagramError::REASONS.iter().filter(|x| **x == r).count(),
                1,
                "{r}"
            );
        }
        assert_eq!(
            DatagramError::Truncated { len: 0 }.reason(),
            DatagramError::REASONS[0]
        );
        assert_eq!(
            DatagramError::Buffer {
                capacity: 0,
                needed: 0
            }
            .reason(),
            DatagramError::REASONS[13]
        );
    }

    /// Any f64 bit pattern that a record's optional field may carry: finite or a NaN with any
    /// payload.
    fn optional_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            -1e6f64..1e6,
            any::<u64>().prop_map(|bits| f64::from_bits(bits | 0x7ff0_0000_0000_0001)),
        ]
    }

    fn detection(frame: FrameKind) -> impl Strategy<Value = Detection> {
        let (xr, yr) = match frame {
            FrameKind::Wgs84 => (90.0, 180.0),
            _ => (1e6, 1e6),
        };
        (
            (-xr..=xr, -yr..=yr, optional_f64(), optional_f64()),
            (optional_f64(), optional_f64(), optional_f64()),
            (-10f32..10.0, any::<u32>()),
        )
            .prop_map(|((x, y, s, h), (cxx, cxy, cyy), (c, id))| Detection {
                x_m: x,
                y_m: y,
                speed_mps: s,
                heading_rad: h,
                cov_xx_m2: cxx,
                cov_xy_m2: cxy,
                cov_yy_m2: cyy,
                confidence: c,
                object_id: id,
            })
    }

    fn datagram() -> impl Strategy<Value = (DatagramHeader, Vec<Detection>)> {
        (0usize..3).prop_flat_map(|k| {
            let frame = FrameKind::ALL[k];
            let pose = prop_oneof![
                (-1e5f64..1e5, -1e5f64..1e5, -10f64..10.0).prop_map(|(e, n, y)| {
                    PlatformPose::Enu {
                        east_m: e,
                        north_m: n,
                        yaw_rad: y,
                    }
                }),
                (-90f64..=90.0, -180f64..=180.0, -720f64..720.0).prop_map(|(a, o, h)| {
                    PlatformPose::Wgs84 {
                        lat_deg: a,
                        lon_deg: o,
                        heading_deg: h,
                    }
                }),
            ];
            (
                any::<(u16, u64, i64)>(),
                0u16..2,
                pose,
                prop::collection::vec(detection(frame), 0..=MAX_DETECTIONS),
            )
                .prop_map(move |((id, seq, stamp), eos, pose, dets)| {
                    let mut h = DatagramHeader::new(id, seq, stamp, frame).with_flags(eos);
                    if frame == FrameKind::Body {
                        h = h.with_pose(pose);
                    }
                    (h, dets)
                })
        })
    }

    proptest! {
        #[test]
        fn encode_then_decode_is_bit_for_bit((h, dets) in datagram()) {
            let b = encoded(&h, &dets);
            prop_assert_eq!(b.len(), datagram_len(dets.len()));
            let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
            let (got, n) = decode(&b, &mut out).expect("decodes");
            prop_assert_eq!(n, dets.len());
            // Detection equality is bitwise (NaN payloads included); pose values are finite.
            prop_assert_eq!(&out[..n], &dets[..]);
            prop_assert_eq!(got, h);
            // And the bytes of a re-encode are the same.
            prop_assert_eq!(encoded(&got, &out[..n]), b);
        }

        #[test]
        fn any_bytes_decode_to_ok_or_err_never_a_panic(
            bytes in prop::collection::vec(any::<u8>(), 0..MAX_DATAGRAM_LEN + 80)
        ) {
            let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
            let _ = decode(&bytes, &mut out);
        }

        #[test]
        fn a_valid_header_with_random_records_never_panics(
            (h, dets) in datagram(),
            noise in prop::collection::vec(any::<u8>(), 0..MAX_DATAGRAM_LEN),
            cut in any::<prop::sample::Index>(),
        ) {
            // A well-formed header followed by random bytes, cut anywhere: the deeper checks
            // (length, records) are reached and must not panic either.
            let mut b = encoded(&h, &dets);
            let end = b.len();
            for (x, n) in b[HEADER_LEN..end].iter_mut().zip(&noise) {
                *x ^= *n;
            }
            let cut = cut.index(end + 1);
            let mut out = [Detection::at(0.0, 0.0); MAX_DETECTIONS];
            let _ = decode(&b[..cut], &mut out);
            let _ = decode(&b, &mut out);
        }
    }
}
