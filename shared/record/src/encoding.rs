//! The message encodings of a recording: the little-endian binary layouts of detection and
//! track frames (`roadfuse.detection_frame.v1`, `roadfuse.track_frame.v1`) and of reference
//! points (`roadfuse.reference.v1`), the JSON of the health counters, and the schema texts that
//! describe them inside the file.
//!
//! Encoding writes the header fields and the first `count` entries, field by field, in
//! declaration order, with no padding; decoding checks the exact length against the claimed
//! count *before* reading any entry, so a hostile length or count cannot make it allocate or
//! read past the message. Floats travel as their bit patterns, so NaN payloads survive.

use std::collections::BTreeMap;

use roadfuse_wire::{
    Detection, DetectionFrame, FrameHeader, MAX_DETECTIONS, MAX_TRACKS, TrackFrame,
    TrackFrameHeader, TrackState, WireError,
};

use crate::error::DecodeError;
use crate::info::ReferencePoint;

/// `message_encoding` of the detection channels.
pub const DETECTION_ENCODING: &str = "roadfuse.detection_frame.v1";
/// `message_encoding` of the `/tracks` channel.
pub const TRACK_ENCODING: &str = "roadfuse.track_frame.v1";
/// `message_encoding` of the `/health` channel.
pub const HEALTH_ENCODING: &str = "json";
/// `message_encoding` of the `/reference` channel.
pub const REFERENCE_ENCODING: &str = "roadfuse.reference.v1";

/// Schema encoding of the two binary layouts: the schema data is a UTF-8 text that describes
/// the layout for a person (and for tools that show it); no machine parses it.
pub const LAYOUT_SCHEMA_ENCODING: &str = "roadfuse-layout";
/// Schema encoding of the health counters.
pub const HEALTH_SCHEMA_ENCODING: &str = "jsonschema";

/// Schema name of the detection layout.
pub const DETECTION_SCHEMA_NAME: &str = "roadfuse.DetectionFrame";
/// Schema name of the track layout.
pub const TRACK_SCHEMA_NAME: &str = "roadfuse.TrackFrame";
/// Schema name of the health counters.
pub const HEALTH_SCHEMA_NAME: &str = "roadfuse.HealthCounters";
/// Schema name of the reference layout.
pub const REFERENCE_SCHEMA_NAME: &str = "roadfuse.Reference";

/// Bytes of the encoded detection-frame header.
pub const DETECTION_HEADER_BYTES: usize = 40;
/// Bytes of one encoded detection.
pub const DETECTION_BYTES: usize = 64;
/// Bytes of the encoded track-frame header.
pub const TRACK_HEADER_BYTES: usize = 48;
/// Bytes of one encoded track.
pub const TRACK_BYTES: usize = 184;
/// Bytes of one encoded reference point.
pub const REFERENCE_BYTES: usize = 48;

/// Schema data of [`DETECTION_SCHEMA_NAME`].
pub const DETECTION_SCHEMA_TEXT: &str = "\
roadfuse.detection_frame.v1: little-endian, no padding, floats as IEEE-754 bit patterns
(NaN = absent, payload kept). Length = 40 + 64 * count exactly.
header (40 bytes):
  u32 schema_version   (wire SCHEMA_VERSION)
  u16 sensor_id
  u16 flags            (bit 0 end-of-stream, bit 1 input gap, bit 2 heartbeat)
  u64 sequence
  i64 stamp_ns         (common time base)
  i64 publish_mono_ns  (CLOCK_MONOTONIC of the publisher)
  u32 count            (<= 128)
  u32 reserved
count x detection (64 bytes each):
  f64 x_m, f64 y_m, f64 speed_mps, f64 heading_rad,
  f64 cov_xx_m2, f64 cov_xy_m2, f64 cov_yy_m2,
  f32 confidence, u32 object_id
";

/// Schema data of [`TRACK_SCHEMA_NAME`].
pub const TRACK_SCHEMA_TEXT: &str = "\
roadfuse.track_frame.v1: little-endian, no padding, floats as IEEE-754 bit patterns.
Length = 48 + 184 * count exactly.
header (48 bytes):
  u32 schema_version   (wire SCHEMA_VERSION)
  u32 count            (<= 256)
  u64 step
  i64 stamp_ns         (step time on the common time base)
  i64 publish_mono_ns
  i64 newest_input_mono_ns
  u32 truncated        (0 or 1)
  u32 revision
count x track (184 bytes each):
  u64 id, u32 status (0 tentative, 1 confirmed), u32 hits, u32 misses, u32 reserved,
  f64 x[5] (px m, py m, v m/s, yaw rad, yaw_rate rad/s),
  f64 p_upper[15] (covariance upper triangle, row-major)
";

/// Schema data of [`REFERENCE_SCHEMA_NAME`].
pub const REFERENCE_SCHEMA_TEXT: &str = "\
roadfuse.reference.v1: the target vehicle's reference position at one sample time, in the
site ENU frame. Little-endian, no padding, floats as IEEE-754 bit patterns (NaN = absent).
Length = 48 exactly.
  i64 stamp_ns         (sample time, common time base)
  f64 x_m              (east of the site origin, finite)
  f64 y_m              (north of the site origin, finite)
  f64 up_m             (up from the origin's tangent plane, or NaN)
  f64 vel_east_mps     (or NaN; NaN together with vel_north_mps)
  f64 vel_north_mps    (or NaN)
";

/// Schema data of [`HEALTH_SCHEMA_NAME`]: a JSON object of counter name to non-negative
/// integer.
pub const HEALTH_SCHEMA_TEXT: &str = r#"{"$schema":"https://json-schema.org/draft/2020-12/schema","title":"roadfuse health counters","type":"object","additionalProperties":{"type":"integer","minimum":0}}"#;

/// Encodes the header and the valid detections of `frame`. `count` is clamped to capacity
/// (the caller validates first).
pub fn encode_detection_frame(frame: &DetectionFrame, out: &mut Vec<u8>) {
    let h = &frame.header;
    let detections = frame.detections();
    out.clear();
    out.reserve(DETECTION_HEADER_BYTES + DETECTION_BYTES * detections.len());
    out.extend_from_slice(&h.schema_version.to_le_bytes());
    out.extend_from_slice(&h.sensor_id.to_le_bytes());
    out.extend_from_slice(&h.flags.to_le_bytes());
    out.extend_from_slice(&h.sequence.to_le_bytes());
    out.extend_from_slice(&h.stamp_ns.to_le_bytes());
    out.extend_from_slice(&h.publish_mono_ns.to_le_bytes());
    // The count written is the number of entries that follow, whatever the header claimed.
    out.extend_from_slice(&(detections.len() as u32).to_le_bytes());
    out.extend_from_slice(&h.reserved.to_le_bytes());
    for d in detections {
        for v in [
            d.x_m,
            d.y_m,
            d.speed_mps,
            d.heading_rad,
            d.cov_xx_m2,
            d.cov_xy_m2,
            d.cov_yy_m2,
        ] {
            out.extend_from_slice(&v.to_bits().to_le_bytes());
        }
        out.extend_from_slice(&d.confidence.to_bits().to_le_bytes());
        out.extend_from_slice(&d.object_id.to_le_bytes());
    }
}

/// Encodes the header and the valid tracks of `frame`.
pub fn encode_track_frame(frame: &TrackFrame, out: &mut Vec<u8>) {
    let h = &frame.header;
    let tracks = frame.tracks();
    out.clear();
    out.reserve(TRACK_HEADER_BYTES + TRACK_BYTES * tracks.len());
    out.extend_from_slice(&h.schema_version.to_le_bytes());
    out.extend_from_slice(&(tracks.len() as u32).to_le_bytes());
    out.extend_from_slice(&h.step.to_le_bytes());
    out.extend_from_slice(&h.stamp_ns.to_le_bytes());
    out.extend_from_slice(&h.publish_mono_ns.to_le_bytes());
    out.extend_from_slice(&h.newest_input_mono_ns.to_le_bytes());
    out.extend_from_slice(&h.truncated.to_le_bytes());
    out.extend_from_slice(&h.revision.to_le_bytes());
    for t in tracks {
        out.extend_from_slice(&t.id.to_le_bytes());
        for v in [t.status, t.hits, t.misses, t.reserved] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in t.x.iter().chain(&t.p_upper) {
            out.extend_from_slice(&v.to_bits().to_le_bytes());
        }
    }
}

/// Encodes health counters as a JSON object.
pub fn encode_health(counters: &BTreeMap<String, u64>) -> Vec<u8> {
    // A map of strings to integers always serialises; the fallback is never taken.
    serde_json::to_vec(counters).unwrap_or_else(|_| b"{}".to_vec())
}

/// A bounds-checked little-endian cursor. The callers check the total length first, so a
/// short read here means a bug, reported as an error rather than a panic all the same.
struct Cursor<'a> {
    bytes: &'a [u8],
}

impl Cursor<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let (head, rest) = self
            .bytes
            .split_first_chunk::<N>()
            .ok_or(DecodeError::Length {
                expected: N,
                found: self.bytes.len(),
            })?;
        self.bytes = rest;
        Ok(*head)
    }
    fn u16(&mut self) -> Result<u16, DecodeError> {
        self.take().map(u16::from_le_bytes)
    }
    fn u32(&mut self) -> Result<u32, DecodeError> {
        self.take().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Result<u64, DecodeError> {
        self.take().map(u64::from_le_bytes)
    }
    fn i64(&mut self) -> Result<i64, DecodeError> {
        self.take().map(i64::from_le_bytes)
    }
    fn f64(&mut self) -> Result<f64, DecodeError> {
        self.u64().map(f64::from_bits)
    }
    fn f32(&mut self) -> Result<f32, DecodeError> {
        self.u32().map(f32::from_bits)
    }
}

/// The count field and the exact length it implies, checked before anything else is read.
fn checked_count(
    data: &[u8],
    count_offset: usize,
    header_bytes: usize,
    entry_bytes: usize,
    capacity: usize,
) -> Result<usize, DecodeError> {
    if data.len() < header_bytes {
        return Err(DecodeError::Length {
            expected: header_bytes,
            found: data.len(),
        });
    }
    let mut c = Cursor {
        bytes: &data[count_offset..],
    };
    let count = c.u32()?;
    if count as usize > capacity {
        return Err(DecodeError::Invalid {
            index: None,
            error: WireError::CountOverCapacity { count, capacity },
        });
    }
    let expected = header_bytes + entry_bytes * count as usize;
    if data.len() != expected {
        return Err(DecodeError::Length {
            expected,
            found: data.len(),
        });
    }
    Ok(count as usize)
}

/// Decodes and validates one detection frame. Entries past `count` are zero.
pub fn decode_detection_frame(data: &[u8]) -> Result<Box<DetectionFrame>, DecodeError> {
    let count = checked_count(
        data,
        32,
        DETECTION_HEADER_BYTES,
        DETECTION_BYTES,
        MAX_DETECTIONS,
    )?;
    let mut c = Cursor { bytes: data };
    let header = FrameHeader {
        schema_version: c.u32()?,
        sensor_id: c.u16()?,
        flags: c.u16()?,
        sequence: c.u64()?,
        stamp_ns: c.i64()?,
        publish_mono_ns: c.i64()?,
        count: c.u32()?,
        reserved: c.u32()?,
    };
    let mut frame = DetectionFrame::boxed(0, 0, 0);
    frame.header = header;
    for slot in frame.detections.iter_mut().take(count) {
        *slot = Detection {
            x_m: c.f64()?,
            y_m: c.f64()?,
            speed_mps: c.f64()?,
            heading_rad: c.f64()?,
            cov_xx_m2: c.f64()?,
            cov_xy_m2: c.f64()?,
            cov_yy_m2: c.f64()?,
            confidence: c.f32()?,
            object_id: c.u32()?,
        };
    }
    frame.validate().map_err(|e| DecodeError::Invalid {
        index: e.index,
        error: e.error,
    })?;
    Ok(frame)
}

/// Decodes and validates one track frame. Entries past `count` are zero.
pub fn decode_track_frame(data: &[u8]) -> Result<Box<TrackFrame>, DecodeError> {
    let count = checked_count(data, 4, TRACK_HEADER_BYTES, TRACK_BYTES, MAX_TRACKS)?;
    let mut c = Cursor { bytes: data };
    let header = TrackFrameHeader {
        schema_version: c.u32()?,
        count: c.u32()?,
        step: c.u64()?,
        stamp_ns: c.i64()?,
        publish_mono_ns: c.i64()?,
        newest_input_mono_ns: c.i64()?,
        truncated: c.u32()?,
        revision: c.u32()?,
    };
    let mut frame = TrackFrame::boxed(0, 0);
    frame.header = header;
    for slot in frame.tracks.iter_mut().take(count) {
        let mut t = TrackState {
            id: c.u64()?,
            status: c.u32()?,
            hits: c.u32()?,
            misses: c.u32()?,
            reserved: c.u32()?,
            x: [0.0; 5],
            p_upper: [0.0; 15],
        };
        for v in t.x.iter_mut().chain(t.p_upper.iter_mut()) {
            *v = c.f64()?;
        }
        *slot = t;
    }
    validate_track_frame(&frame)?;
    Ok(frame)
}

/// The frame-level check the wire has for detection frames, for track frames: schema
/// version, count within capacity, `truncated` 0 or 1, every track valid.
pub fn validate_track_frame(frame: &TrackFrame) -> Result<(), DecodeError> {
    frame.validate().map_err(|e| DecodeError::Invalid {
        index: e.index,
        error: e.error,
    })
}

/// Encodes one reference point (the caller validates first).
pub fn encode_reference(point: &ReferencePoint, out: &mut Vec<u8>) {
    out.clear();
    out.reserve(REFERENCE_BYTES);
    out.extend_from_slice(&point.stamp_ns.to_le_bytes());
    for v in [
        point.x_m,
        point.y_m,
        point.up_m,
        point.vel_east_mps,
        point.vel_north_mps,
    ] {
        out.extend_from_slice(&v.to_bits().to_le_bytes());
    }
}

/// Decodes and validates one reference point.
pub fn decode_reference(data: &[u8]) -> Result<ReferencePoint, DecodeError> {
    if data.len() != REFERENCE_BYTES {
        return Err(DecodeError::Length {
            expected: REFERENCE_BYTES,
            found: data.len(),
        });
    }
    let mut c = Cursor { bytes: data };
    let point = ReferencePoint {
        stamp_ns: c.i64()?,
        x_m: c.f64()?,
        y_m: c.f64()?,
        up_m: c.f64()?,
        vel_east_mps: c.f64()?,
        vel_north_mps: c.f64()?,
    };
    point.validate().map_err(DecodeError::Reference)?;
    Ok(point)
}

/// Decodes health counters: a JSON object of non-negative integers.
pub fn decode_health(data: &[u8]) -> Result<BTreeMap<String, u64>, DecodeError> {
    serde_json::from_slice(data).map_err(|e| DecodeError::Json(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_sizes_match_the_wire_structs() {
        // Same field sizes as the repr(C) structs, which have no interior padding.
        assert_eq!(DETECTION_HEADER_BYTES, core::mem::size_of::<FrameHeader>());
        assert_eq!(DETECTION_BYTES, core::mem::size_of::<Detection>());
        assert_eq!(TRACK_HEADER_BYTES, core::mem::size_of::<TrackFrameHeader>());
        assert_eq!(TRACK_BYTES, core::mem::size_of::<TrackState>());
    }

    #[test]
    fn empty_frames_encode_to_their_headers() {
        let mut out = Vec::new();
        encode_detection_frame(&DetectionFrame::boxed(3, 9, -7), &mut out);
        assert_eq!(out.len(), DETECTION_HEADER_BYTES);
        let back = decode_detection_frame(&out).expect("decodes");
        assert_eq!(back.header, DetectionFrame::boxed(3, 9, -7).header);
        encode_track_frame(&TrackFrame::boxed(4, 5), &mut out);
        assert_eq!(out.len(), TRACK_HEADER_BYTES);
        assert_eq!(
            decode_track_frame(&out).expect("decodes").header,
            TrackFrame::boxed(4, 5).header
        );
    }

    #[test]
    fn short_and_long_messages_are_refused() {
        let mut out = Vec::new();
        encode_detection_frame(&DetectionFrame::boxed(3, 9, -7), &mut out);
        for cut in 0..out.len() {
            assert!(decode_detection_frame(&out[..cut]).is_err());
        }
        out.push(0);
        assert!(matches!(
            decode_detection_frame(&out),
            Err(DecodeError::Length { .. })
        ));
    }

    #[test]
    fn reference_points_round_trip_bit_for_bit_and_bad_ones_are_refused() {
        let mut p = ReferencePoint::at(-3, -0.0, 1e-300);
        p.vel_east_mps = 2.5;
        p.vel_north_mps = -7.25;
        let mut out = Vec::new();
        encode_reference(&p, &mut out);
        assert_eq!(out.len(), REFERENCE_BYTES);
        assert_eq!(decode_reference(&out).expect("decodes"), p);
        for cut in 0..out.len() {
            assert!(decode_reference(&out[..cut]).is_err());
        }
        // x_m = +inf.
        out[8..16].copy_from_slice(&f64::INFINITY.to_bits().to_le_bytes());
        assert!(matches!(
            decode_reference(&out),
            Err(DecodeError::Reference(_))
        ));
    }
}
