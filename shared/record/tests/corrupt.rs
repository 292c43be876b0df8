//! Untrusted input: truncated, corrupted and hand-crafted hostile files give errors naming
//! the file (and the channel, for a bad message), never panics or huge allocations.

mod common;

use std::{
    collections::BTreeMap,
    io::BufWriter,
    path::{Path, PathBuf},
};

use common::{XorShift, detection_frame, scratch, track_frame};
use roadfuse_record::{
    DecodeError, RecordError, Recorded, Recorder, RecorderOptions, RecordingInfo, ReferenceError,
    ReferencePoint, SiteInfo, encoding, read_recording, recording_info, summary,
};
use roadfuse_wire::{MAX_DETECTIONS, WireError};

/// A small finished recording and its decoded messages.
fn good_recording(dir: &Path) -> (PathBuf, Vec<Recorded>) {
    let path = dir.join("good.mcap");
    let info = RecordingInfo {
        site: Some(SiteInfo {
            name: None,
            origin_lat_deg: 61.5,
            origin_lon_deg: 23.75,
            origin_alt_m: 150.0,
            boresight_deg: None,
        }),
        ..RecordingInfo::default()
    };
    let mut rec = Recorder::create_with(&path, RecorderOptions::default(), &info).expect("create");
    rec.add_sensor(1, "radar").expect("sensor");
    rec.write_reference(0, &ReferencePoint::at(-1, 2.0, 3.0))
        .expect("reference");
    for i in 0..6u64 {
        rec.write_detection(100 * i as i64, &detection_frame(1, i, 3, i))
            .expect("detection");
        rec.write_track(100 * i as i64 + 50, &track_frame(i, 2))
            .expect("track");
    }
    rec.write_health(1_000, &BTreeMap::from([("n".to_owned(), 12)]))
        .expect("health");
    rec.finish().expect("finish");
    let messages = read_recording(&path)
        .collect::<Result<Vec<_>, _>>()
        .expect("good file reads");
    assert_eq!(messages.len(), 14);
    (path, messages)
}

/// Reads everything; returns the messages before the error and the error, if any.
fn read_all(path: &Path) -> (Vec<Recorded>, Option<RecordError>) {
    let mut ok = Vec::new();
    for item in read_recording(path) {
        match item {
            Ok(m) => ok.push(m),
            Err(e) => return (ok, Some(e)),
        }
    }
    (ok, None)
}

fn assert_names_file(e: &RecordError, path: &Path) {
    let name = path
        .file_name()
        .expect("name")
        .to_string_lossy()
        .into_owned();
    assert!(
        e.to_string().contains(&name),
        "error does not name {name}: {e}"
    );
}

#[test]
fn truncated_files_are_errors() {
    let dir = scratch("truncated");
    let (path, _) = good_recording(&dir);
    let bytes = std::fs::read(&path).expect("read");
    let cut_path = dir.join("cut.mcap");
    let mut offsets: Vec<usize> = vec![0, 1, 7, 8, 9, 20, bytes.len() / 4, bytes.len() / 2];
    offsets.extend((1..=40).map(|back| bytes.len() - back));
    offsets.extend((0..bytes.len()).step_by(97));
    for cut in offsets {
        std::fs::write(&cut_path, &bytes[..cut]).expect("write");
        let (_, err) = read_all(&cut_path);
        let err = err.unwrap_or_else(|| panic!("cut at {cut} of {} read cleanly", bytes.len()));
        assert_names_file(&err, &cut_path);
        let err = summary(&cut_path).expect_err("no summary in a truncated file");
        assert_names_file(&err, &cut_path);
        // The metadata is near the start: a cut after it still gives it, one before it an
        // error naming the file, never a panic or a wrong origin.
        match recording_info(&cut_path) {
            Ok(info) => assert!(
                info == RecordingInfo::default()
                    || info.site.as_ref().map(|s| s.origin_lat_deg) == Some(61.5),
                "cut at {cut}: {info:?}"
            ),
            Err(e) => assert_names_file(&e, &cut_path),
        }
    }
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn a_flipped_byte_in_a_message_body_is_an_error() {
    let dir = scratch("flip-body");
    let (path, _) = good_recording(&dir);
    let mut bytes = std::fs::read(&path).expect("read");
    // object_id 0xA1B2_0001 of a detection, little-endian, inside a chunk.
    let needle = 0xA1B2_0001u32.to_le_bytes();
    let at = bytes
        .windows(4)
        .position(|w| w == needle)
        .expect("payload present");
    bytes[at] ^= 0x40;
    let bad = dir.join("flipped.mcap");
    std::fs::write(&bad, &bytes).expect("write");
    let (ok, err) = read_all(&bad);
    let err = err.expect("flip detected");
    assert!(matches!(err, RecordError::Mcap { .. }), "{err}");
    assert_names_file(&err, &bad);
    // The chunk is checked before any of its messages is handed out.
    assert!(ok.is_empty(), "{} messages from a corrupt chunk", ok.len());
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn random_byte_flips_never_panic_and_never_pass_as_different_data() {
    let dir = scratch("flip-random");
    let (path, good) = good_recording(&dir);
    let bytes = std::fs::read(&path).expect("read");
    let bad = dir.join("random.mcap");
    let mut rng = XorShift(0x9e37_79b9_7f4a_7c15);
    let mut errors = 0;
    for _ in 0..300 {
        let mut b = bytes.clone();
        for _ in 0..1 + rng.below(4) {
            let i = rng.below(b.len());
            b[i] ^= 1 << rng.below(8);
        }
        std::fs::write(&bad, &b).expect("write");
        let (ok, err) = read_all(&bad);
        // What was read before any error is a prefix of the real data.
        assert_eq!(ok[..], good[..ok.len()]);
        match err {
            Some(e) => {
                assert_names_file(&e, &bad);
                errors += 1;
            }
            // A flip that goes unnoticed must not have changed the data.
            None => assert_eq!(ok, good),
        }
        let _ = summary(&bad);
    }
    // Chunks, the data section and the summary are under CRCs: flips are noticed.
    assert!(
        errors >= 290,
        "only {errors} of 300 corrupted files refused"
    );
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// Writes one message with the `mcap` crate directly, on a channel of the given encoding
/// and metadata.
fn craft(path: &Path, encoding: &str, metadata: &[(&str, &str)], payload: &[u8]) {
    let file = std::fs::File::create(path).expect("create");
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(BufWriter::new(file))
        .expect("writer");
    let schema = w
        .add_schema("x", "roadfuse-layout", b"crafted")
        .expect("schema");
    let metadata: BTreeMap<String, String> = metadata
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let channel = w
        .add_channel(schema, "/detections/evil", encoding, &metadata)
        .expect("channel");
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 4,
            log_time: 77,
            publish_time: 0,
        },
        payload,
    )
    .expect("message");
    w.finish().expect("finish");
}

const SENSOR_1: &[(&str, &str)] = &[("sensor_id", "1"), ("sensor_name", "evil")];

fn encoded_detections(count: usize) -> Vec<u8> {
    let mut out = Vec::new();
    encoding::encode_detection_frame(&detection_frame(1, 0, count, 0), &mut out);
    out
}

/// The message error of a crafted file, checked to name file, channel and sequence.
fn message_error(path: &Path) -> DecodeError {
    let (ok, err) = read_all(path);
    assert!(ok.is_empty());
    let err = err.expect("an error");
    assert_names_file(&err, path);
    let text = err.to_string();
    assert!(
        text.contains("/detections/evil") && text.contains("message 4"),
        "{text}"
    );
    match err {
        RecordError::Message { error, .. } => error,
        other => panic!("expected a message error, got {other}"),
    }
}

#[test]
fn count_over_capacity_is_refused_whatever_the_length() {
    let dir = scratch("count");
    let path = dir.join("count.mcap");
    let mut payload = encoded_detections(0);
    // Claims 129 entries and carries them all: the length is consistent, the count is not.
    payload[32..36].copy_from_slice(&(MAX_DETECTIONS as u32 + 1).to_le_bytes());
    payload.resize(40 + 64 * (MAX_DETECTIONS + 1), 0);
    craft(&path, "roadfuse.detection_frame.v1", SENSOR_1, &payload);
    assert!(matches!(
        message_error(&path),
        DecodeError::Invalid {
            error: WireError::CountOverCapacity { count: 129, .. },
            ..
        }
    ));
    // A huge claimed count with a short payload.
    payload.truncate(40);
    payload[32..36].copy_from_slice(&u32::MAX.to_le_bytes());
    craft(&path, "roadfuse.detection_frame.v1", SENSOR_1, &payload);
    assert!(matches!(
        message_error(&path),
        DecodeError::Invalid {
            error: WireError::CountOverCapacity { .. },
            ..
        }
    ));
    // Track frames too.
    let mut t = Vec::new();
    encoding::encode_track_frame(&track_frame(0, 0), &mut t);
    t[4..8].copy_from_slice(&257u32.to_le_bytes());
    craft(&path, "roadfuse.track_frame.v1", &[], &t);
    assert!(matches!(
        message_error(&path),
        DecodeError::Invalid {
            error: WireError::CountOverCapacity { count: 257, .. },
            ..
        }
    ));
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn wrong_lengths_invalid_values_and_bad_channels_are_refused() {
    let dir = scratch("crafted");
    let path = dir.join("crafted.mcap");
    let det = "roadfuse.detection_frame.v1";

    // Count 2 but one entry's bytes.
    let mut payload = encoded_detections(2);
    payload.truncate(40 + 64);
    craft(&path, det, SENSOR_1, &payload);
    assert_eq!(
        message_error(&path),
        DecodeError::Length {
            expected: 40 + 128,
            found: 104
        }
    );
    // A header cut short.
    craft(&path, det, SENSOR_1, &payload[..20]);
    assert!(matches!(message_error(&path), DecodeError::Length { .. }));
    // Trailing garbage.
    let mut long = encoded_detections(1);
    long.push(0);
    craft(&path, det, SENSOR_1, &long);
    assert!(matches!(message_error(&path), DecodeError::Length { .. }));
    // An entry that fails the wire's validation (x_m = +inf), named by index.
    let mut inf = encoded_detections(2);
    inf[40 + 64..40 + 72].copy_from_slice(&f64::INFINITY.to_bits().to_le_bytes());
    craft(&path, det, SENSOR_1, &inf);
    assert!(matches!(
        message_error(&path),
        DecodeError::Invalid {
            index: Some(1),
            error: WireError::NonFinite { field: "x_m", .. }
        }
    ));
    // Another schema version.
    let mut version = encoded_detections(1);
    version[0..4].copy_from_slice(&99u32.to_le_bytes());
    craft(&path, det, SENSOR_1, &version);
    assert!(matches!(
        message_error(&path),
        DecodeError::Invalid {
            error: WireError::SchemaVersion { found: 99, .. },
            ..
        }
    ));
    // An unknown message encoding.
    craft(
        &path,
        "roadfuse.detection_frame.v9",
        SENSOR_1,
        &encoded_detections(1),
    );
    assert_eq!(
        message_error(&path),
        DecodeError::UnknownEncoding("roadfuse.detection_frame.v9".to_owned())
    );
    // The frame's sensor is not the channel's.
    craft(
        &path,
        det,
        &[("sensor_id", "2"), ("sensor_name", "evil")],
        &encoded_detections(1),
    );
    assert_eq!(
        message_error(&path),
        DecodeError::SensorMismatch {
            channel: 2,
            found: 1
        }
    );
    // Missing or unparsable metadata.
    craft(
        &path,
        det,
        &[("sensor_name", "evil")],
        &encoded_detections(1),
    );
    assert!(matches!(message_error(&path), DecodeError::Metadata(_)));
    craft(
        &path,
        det,
        &[("sensor_id", "70000"), ("sensor_name", "evil")],
        &encoded_detections(1),
    );
    assert!(matches!(message_error(&path), DecodeError::Metadata(_)));
    // Health that is not a map of non-negative integers.
    for bad in [&b"[1,2]"[..], b"{\"a\":-1}", b"{\"a\":1.5}", b"{", b""] {
        craft(&path, "json", &[], bad);
        assert!(matches!(message_error(&path), DecodeError::Json(_)));
    }
    // Reference points: wrong lengths, a non-finite position, half a velocity.
    let reference = "roadfuse.reference.v1";
    let mut point = Vec::new();
    encoding::encode_reference(&ReferencePoint::at(5, 1.0, 2.0), &mut point);
    for cut in [0, 8, 47] {
        craft(&path, reference, &[], &point[..cut]);
        assert_eq!(
            message_error(&path),
            DecodeError::Length {
                expected: 48,
                found: cut
            }
        );
    }
    let mut long = point.clone();
    long.push(0);
    craft(&path, reference, &[], &long);
    assert!(matches!(message_error(&path), DecodeError::Length { .. }));
    let mut inf = point.clone();
    inf[16..24].copy_from_slice(&f64::NEG_INFINITY.to_bits().to_le_bytes());
    craft(&path, reference, &[], &inf);
    assert!(matches!(
        message_error(&path),
        DecodeError::Reference(ReferenceError::NonFinite { field: "y_m", .. })
    ));
    let mut half = point.clone();
    half[32..40].copy_from_slice(&1.5f64.to_bits().to_le_bytes());
    craft(&path, reference, &[], &half);
    assert_eq!(
        message_error(&path),
        DecodeError::Reference(ReferenceError::HalfVelocity)
    );
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn huge_claimed_record_lengths_are_refused_without_allocating_them() {
    let dir = scratch("huge");
    let path = dir.join("huge.mcap");
    for len in [u64::MAX, 1 << 40, 64 << 20] {
        let mut bytes = mcap::MAGIC.to_vec();
        bytes.push(0x01); // header record
        bytes.extend_from_slice(&len.to_le_bytes());
        bytes.extend_from_slice(&[0; 32]);
        bytes.extend_from_slice(mcap::MAGIC);
        std::fs::write(&path, &bytes).expect("write");
        let (ok, err) = read_all(&path);
        assert!(ok.is_empty());
        let err = err.expect("refused");
        assert_names_file(&err, &path);
        assert!(summary(&path).is_err());
    }
    // Not an MCAP file at all, and a missing file.
    std::fs::write(&path, b"hello, world").expect("write");
    assert!(read_all(&path).1.is_some());
    assert!(summary(&path).is_err());
    let missing = dir.join("missing.mcap");
    let (_, err) = read_all(&missing);
    assert_names_file(&err.expect("missing file"), &missing);
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// A file with a hand-written `roadfuse.recording` metadata record.
fn craft_metadata(path: &Path, entries: &[(&str, &str)]) {
    let file = std::fs::File::create(path).expect("create");
    let mut w = mcap::WriteOptions::new()
        .compression(None)
        .create(BufWriter::new(file))
        .expect("writer");
    w.write_metadata(&mcap::records::Metadata {
        name: "roadfuse.recording".to_owned(),
        metadata: entries
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
    })
    .expect("metadata");
    w.finish().expect("finish");
}

#[test]
fn bad_metadata_is_refused_naming_the_file_and_every_key() {
    let dir = scratch("metadata");
    let path = dir.join("meta.mcap");
    craft_metadata(
        &path,
        &[
            ("file_index", "0"),
            ("site.origin_lat_deg", "61.5"),
            ("site.origin_lon_deg", "east"),
            ("site.origin_alt_m", "1e400"),
            (
                "run.segments",
                "[{\"kind\":\"approach\",\"start_ns\":5,\"end_ns\":5}]",
            ),
        ],
    );
    let e = recording_info(&path).expect_err("refused");
    assert_names_file(&e, &path);
    let RecordError::Metadata { problems, .. } = &e else {
        panic!("a metadata error, got {e}")
    };
    for key in [
        "site.origin_lon_deg",
        "site.origin_alt_m",
        "run.segments[0]",
    ] {
        assert!(
            problems.iter().any(|p| p.starts_with(key)),
            "{key}: {problems:?}"
        );
    }
    // Half an origin is refused too; unknown keys and other records are not a problem.
    craft_metadata(&path, &[("site.origin_lat_deg", "61.5"), ("x", "y")]);
    let e = recording_info(&path).expect_err("refused");
    assert!(e.to_string().contains("needs all three"), "{e}");
    craft_metadata(&path, &[("x", "y")]);
    assert_eq!(
        recording_info(&path).expect("info"),
        RecordingInfo::default()
    );
    // Not an MCAP file, a missing file.
    std::fs::write(&path, b"hello, world").expect("write");
    assert_names_file(&recording_info(&path).expect_err("not MCAP"), &path);
    let missing = dir.join("missing.mcap");
    assert_names_file(&recording_info(&missing).expect_err("missing"), &missing);
    std::fs::remove_dir_all(&dir).expect("clean up");
}
