//! Round trips through the recorder and the reader, the file checked independently with the
//! `mcap` crate's own readers, rotation by size and by time, and the recording metadata (site,
//! run, segments) in every file.

mod common;

use std::collections::BTreeMap;

use common::{detection_frame, edge_detection_frames, nan_with_payload, scratch, track_frame};
use roadfuse_data::manifest::{Segment, SegmentKind};
use roadfuse_record::{
    RecordError, Recorded, Recorder, RecorderOptions, RecordingInfo, ReferenceError,
    ReferencePoint, SiteInfo, read_recording, recording_files, recording_info, rotation_path,
    summary,
};
use roadfuse_wire::{DetectionFrame, MAX_DETECTIONS, MAX_TRACKS};

fn counters(n: u64) -> BTreeMap<String, u64> {
    BTreeMap::from([
        ("frames_in".to_owned(), n),
        ("frames_late".to_owned(), n / 3),
        ("u64_max".to_owned(), u64::MAX),
    ])
}

/// Writes `messages` in order and returns what was written.
fn record(
    path: &std::path::Path,
    options: RecorderOptions,
    messages: &[Recorded],
) -> Vec<std::path::PathBuf> {
    let mut rec = Recorder::create(path, options).expect("create");
    rec.add_sensor(1, "radar").expect("radar");
    rec.add_sensor(2, "cv-lidar_7").expect("lidar");
    for m in messages {
        match m {
            Recorded::Detection {
                arrival_ns, frame, ..
            } => rec.write_detection(*arrival_ns, frame),
            Recorded::Track { arrival_ns, frame } => rec.write_track(*arrival_ns, frame),
            Recorded::Health {
                arrival_ns,
                counters,
            } => rec.write_health(*arrival_ns, counters),
            Recorded::Reference { arrival_ns, point } => rec.write_reference(*arrival_ns, point),
        }
        .expect("write");
    }
    rec.finish().expect("finish")
}

fn sensor_name(id: u16) -> String {
    if id == 1 { "radar" } else { "cv-lidar_7" }.to_owned()
}

fn detection(arrival_ns: i64, frame: Box<DetectionFrame>) -> Recorded {
    Recorded::Detection {
        sensor: sensor_name(frame.header.sensor_id),
        arrival_ns,
        frame,
    }
}

/// A run with every edge case: both sensors, empty and full frames, end of stream, tracks
/// from none to capacity (truncated), health snapshots; arrival times not equal to stamps.
fn edge_run() -> Vec<Recorded> {
    let mut out = Vec::new();
    let mut t = 1_000;
    for (a, b) in edge_detection_frames(1)
        .into_iter()
        .zip(edge_detection_frames(2))
    {
        out.push(detection(t, a));
        out.push(detection(t + 3, b));
        t += 50_000_000;
    }
    for (i, n) in [0, 1, 17, MAX_TRACKS].into_iter().enumerate() {
        out.push(Recorded::Track {
            arrival_ns: t + i as i64,
            frame: track_frame(i as u64, n),
        });
    }
    out.push(Recorded::Health {
        arrival_ns: t + 10,
        counters: counters(5),
    });
    out.push(Recorded::Health {
        arrival_ns: t + 11,
        counters: BTreeMap::new(),
    });
    out.extend(
        reference_points()
            .into_iter()
            .map(|point| Recorded::Reference {
                arrival_ns: t + 12,
                point,
            }),
    );
    out
}

/// Reference points with every edge: a negative stamp, -0.0, a NaN height with a payload,
/// a full velocity, equal stamps.
fn reference_points() -> Vec<ReferencePoint> {
    let mut full = ReferencePoint::at(40_000_000, 1e-300, -123.456_789);
    full.up_m = -0.25;
    full.vel_east_mps = -7.31;
    full.vel_north_mps = 0.0;
    let mut nan = ReferencePoint::at(40_000_000, -0.0, 5.0);
    nan.up_m = nan_with_payload(77);
    vec![ReferencePoint::at(-20_000_000, 0.5, 0.25), full, nan]
}

#[test]
fn frames_round_trip_bit_for_bit() {
    let dir = scratch("round-trip");
    let path = dir.join("run.mcap");
    let written = edge_run();
    let files = record(&path, RecorderOptions::default(), &written);
    assert_eq!(files, vec![path.clone()]);
    let read: Vec<Recorded> = read_recording(&path)
        .collect::<Result<_, _>>()
        .expect("reads back");
    assert_eq!(read.len(), written.len());
    for (i, (r, w)) in read.iter().zip(&written).enumerate() {
        assert_eq!(r, w, "message {i}");
    }
    // Spot-check the bits directly, not only through `Recorded`'s equality.
    let Recorded::Detection { frame, .. } = &read[2] else {
        panic!("detection expected")
    };
    assert_eq!(frame.header.count, 1);
    let d = frame.detections()[0];
    assert_eq!(d.x_m.to_bits(), (-0.0f64).to_bits());
    assert_eq!(d.cov_yy_m2.to_bits(), nan_with_payload(0x5_5555).to_bits());
    assert!(d.heading_rad.is_sign_negative() && d.heading_rad.is_nan());
    let Recorded::Detection { frame, .. } = &read[4] else {
        panic!("detection expected")
    };
    assert_eq!(frame.detections().len(), MAX_DETECTIONS);
    let Recorded::Detection { frame, .. } = &read[8] else {
        panic!("detection expected")
    };
    assert!(frame.is_end_of_stream());
    let Some(Recorded::Track { frame, .. }) = read.iter().find(
        |m| matches!(m, Recorded::Track { frame, .. } if frame.header.count as usize == MAX_TRACKS),
    ) else {
        panic!("full track frame expected")
    };
    assert_eq!(frame.header.truncated, 1);
    assert_eq!(frame.tracks()[3].x[4].to_bits(), (-0.0f64).to_bits());
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn the_mcap_crate_reads_channels_schemas_and_counts() {
    let dir = scratch("mcap-crate");
    let path = dir.join("run.mcap");
    let written = edge_run();
    record(&path, RecorderOptions::default(), &written);
    let bytes = std::fs::read(&path).expect("read file");

    let mut expected: BTreeMap<String, u64> = BTreeMap::new();
    for m in &written {
        let topic = match m {
            Recorded::Detection { sensor, .. } => format!("/detections/{sensor}"),
            Recorded::Track { .. } => "/tracks".to_owned(),
            Recorded::Health { .. } => "/health".to_owned(),
            Recorded::Reference { .. } => "/reference".to_owned(),
        };
        *expected.entry(topic).or_default() += 1;
    }

    // The mcap crate's in-memory summary reader.
    let s = mcap::Summary::read(&bytes)
        .expect("summary parses")
        .expect("has a summary");
    let stats = s.stats.as_ref().expect("statistics");
    assert_eq!(stats.message_count, written.len() as u64);
    let by_topic: BTreeMap<String, u64> = s
        .channels
        .values()
        .map(|c| {
            (
                c.topic.clone(),
                stats
                    .channel_message_counts
                    .get(&c.id)
                    .copied()
                    .unwrap_or(0),
            )
        })
        .collect();
    assert_eq!(by_topic, expected);
    let radar = s
        .channels
        .values()
        .find(|c| c.topic == "/detections/radar")
        .expect("radar channel");
    assert_eq!(radar.message_encoding, "roadfuse.detection_frame.v1");
    assert_eq!(radar.metadata["sensor_id"], "1");
    assert_eq!(radar.metadata["sensor_name"], "radar");
    let schema = radar.schema.as_ref().expect("schema");
    assert_eq!(
        (schema.name.as_str(), schema.encoding.as_str()),
        ("roadfuse.DetectionFrame", "roadfuse-layout")
    );
    let health = s
        .channels
        .values()
        .find(|c| c.topic == "/health")
        .expect("health channel");
    assert_eq!(health.message_encoding, "json");
    assert_eq!(
        health.schema.as_ref().expect("schema").encoding,
        "jsonschema"
    );
    assert_eq!(
        s.channels
            .values()
            .find(|c| c.topic == "/tracks")
            .expect("tracks")
            .message_encoding,
        "roadfuse.track_frame.v1"
    );
    let reference = s
        .channels
        .values()
        .find(|c| c.topic == "/reference")
        .expect("reference channel");
    assert_eq!(reference.message_encoding, "roadfuse.reference.v1");
    let schema = reference.schema.as_ref().expect("schema");
    assert_eq!(
        (schema.name.as_str(), schema.encoding.as_str()),
        ("roadfuse.Reference", "roadfuse-layout")
    );

    // The mcap crate's message stream: times, sequences, order.
    let messages: Vec<mcap::Message> = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .collect::<Result<_, _>>()
        .expect("messages");
    assert_eq!(messages.len(), written.len());
    let mut seq: BTreeMap<String, u32> = BTreeMap::new();
    for (m, w) in messages.iter().zip(&written) {
        assert_eq!(m.log_time, w.arrival_ns() as u64);
        let next = seq.entry(m.channel.topic.clone()).or_default();
        assert_eq!(
            m.sequence, *next,
            "per-channel sequence on {}",
            m.channel.topic
        );
        *next += 1;
        match w {
            Recorded::Detection { frame, .. } => {
                assert_eq!(m.publish_time, frame.header.publish_mono_ns as u64);
                assert_eq!(m.data.len(), 40 + 64 * frame.detections().len());
            }
            Recorded::Track { frame, .. } => {
                assert_eq!(m.publish_time, frame.header.publish_mono_ns as u64);
                assert_eq!(m.data.len(), 48 + 184 * frame.tracks().len());
            }
            Recorded::Health { counters, .. } => {
                let back: BTreeMap<String, u64> =
                    serde_json::from_slice(&m.data).expect("plain JSON");
                assert_eq!(&back, counters);
            }
            Recorded::Reference { arrival_ns, point } => {
                assert_eq!(m.publish_time, *arrival_ns as u64);
                // The documented layout, field by field.
                assert_eq!(m.data.len(), 48);
                let f = |i: usize| {
                    let mut b = [0; 8];
                    b.copy_from_slice(&m.data[i..i + 8]);
                    b
                };
                assert_eq!(i64::from_le_bytes(f(0)), point.stamp_ns);
                for (i, v) in [
                    point.x_m,
                    point.y_m,
                    point.up_m,
                    point.vel_east_mps,
                    point.vel_north_mps,
                ]
                .into_iter()
                .enumerate()
                {
                    assert_eq!(u64::from_le_bytes(f(8 + 8 * i)), v.to_bits());
                }
            }
        }
    }

    // This crate's own summary agrees.
    let ours = summary(&path).expect("summary");
    let ours_counts: BTreeMap<String, u64> = ours
        .channels
        .iter()
        .map(|(t, c)| (t.clone(), c.message_count))
        .collect();
    assert_eq!(ours_counts, expected);
    assert_eq!(ours.message_count, written.len() as u64);
    assert_eq!(ours.start_ns, written[0].arrival_ns() as u64);
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// Per-file message counts from the mcap crate's summary reader, each file on its own.
fn per_file_counts(files: &[std::path::PathBuf]) -> Vec<u64> {
    files
        .iter()
        .map(|f| {
            let bytes = std::fs::read(f).expect("read");
            let s = mcap::Summary::read(&bytes)
                .expect("parses")
                .expect("summary");
            // Self-contained: every file has all channels and schemas.
            let mut topics: Vec<&str> = s.channels.values().map(|c| c.topic.as_str()).collect();
            topics.sort_unstable();
            assert_eq!(
                topics,
                [
                    "/detections/cv-lidar_7",
                    "/detections/radar",
                    "/health",
                    "/reference",
                    "/tracks"
                ],
                "{}",
                f.display()
            );
            assert_eq!(s.schemas.len(), 4);
            s.stats.expect("stats").message_count
        })
        .collect()
}

#[test]
fn rotation_by_bytes_splits_into_numbered_self_contained_files() {
    let dir = scratch("rotate-bytes");
    let path = dir.join("run.mcap");
    // Ten frames of 5 detections: each record is 31 + 40 + 5 * 64 = 391 bytes.
    let written: Vec<Recorded> = (0..10)
        .map(|i| {
            detection(
                10 * i,
                detection_frame(1 + (i % 2) as u16, i as u64, 5, i as u64),
            )
        })
        .collect();
    let options = RecorderOptions {
        max_bytes: Some(3 * 391),
        max_duration_ns: None,
    };
    let files = record(&path, options, &written);
    let expected_files: Vec<_> = (0..4).map(|i| rotation_path(&path, i)).collect();
    assert_eq!(files, expected_files);
    assert_eq!(files[1], dir.join("run.1.mcap"));
    assert_eq!(recording_files(&path), expected_files);
    assert_eq!(per_file_counts(&files), [3, 3, 3, 1]);
    let read: Vec<Recorded> = read_recording(&path)
        .collect::<Result<_, _>>()
        .expect("reads back");
    assert_eq!(read, written);

    // Sequence numbers go on across files.
    let bytes = std::fs::read(&files[1]).expect("read");
    let first = mcap::MessageStream::new(&bytes)
        .expect("stream")
        .next()
        .expect("one message")
        .expect("valid");
    assert_eq!(
        (first.channel.topic.as_str(), first.sequence),
        ("/detections/cv-lidar_7", 1)
    );
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn rotation_by_time_cuts_at_the_duration_of_arrival_time() {
    let dir = scratch("rotate-time");
    let path = dir.join("run.mcap");
    // Twelve messages 250 ns apart; files span [t0, t0 + 1000): four messages each.
    let written: Vec<Recorded> = (0..12)
        .map(|i| {
            let t = 5_000 + 250 * i;
            match i % 3 {
                0 => detection(t, detection_frame(1, i as u64, 2, 9)),
                1 => Recorded::Track {
                    arrival_ns: t,
                    frame: track_frame(i as u64, 3),
                },
                _ => Recorded::Health {
                    arrival_ns: t,
                    counters: counters(i as u64),
                },
            }
        })
        .collect();
    let options = RecorderOptions {
        max_bytes: None,
        max_duration_ns: Some(1_000),
    };
    let files = record(&path, options, &written);
    assert_eq!(
        files,
        (0..3).map(|i| rotation_path(&path, i)).collect::<Vec<_>>()
    );
    assert_eq!(per_file_counts(&files), [4, 4, 4]);
    for (i, f) in files.iter().enumerate() {
        let s = summary(f).expect("summary");
        assert_eq!(s.start_ns, 5_000 + 1_000 * i as u64);
        assert_eq!(s.end_ns, 5_750 + 1_000 * i as u64);
    }
    let read: Vec<Recorded> = read_recording(&path)
        .collect::<Result<_, _>>()
        .expect("reads back");
    assert_eq!(read, written);
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn rotation_names() {
    let p = std::path::Path::new("/data/run.mcap");
    assert_eq!(rotation_path(p, 0), p);
    assert_eq!(
        rotation_path(p, 2),
        std::path::Path::new("/data/run.2.mcap")
    );
    assert_eq!(
        rotation_path(std::path::Path::new("rec"), 3),
        std::path::Path::new("rec.3")
    );
}

#[test]
fn refused_input_writes_nothing_and_the_recorder_goes_on() {
    let dir = scratch("refused");
    let path = dir.join("run.mcap");
    let mut rec = Recorder::create(&path, RecorderOptions::default()).expect("create");
    rec.add_sensor(1, "radar").expect("radar");
    rec.add_sensor(1, "radar").expect("same registration again");
    assert!(matches!(
        rec.add_sensor(1, "other"),
        Err(RecordError::BadSensor { .. })
    ));
    assert!(matches!(
        rec.add_sensor(2, "radar"),
        Err(RecordError::BadSensor { .. })
    ));
    assert!(matches!(
        rec.add_sensor(3, "no/slash"),
        Err(RecordError::BadSensor { .. })
    ));
    let e = rec
        .write_detection(1, &detection_frame(9, 0, 1, 0))
        .unwrap_err();
    assert!(
        matches!(e, RecordError::UnknownSensor { sensor_id: 9, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("run.mcap"), "{e}");
    let mut bad = detection_frame(1, 0, 1, 0);
    bad.header.count = MAX_DETECTIONS as u32 + 1;
    assert!(matches!(
        rec.write_detection(1, &bad),
        Err(RecordError::InvalidFrame {
            kind: "detection",
            ..
        })
    ));
    let mut bad_track = track_frame(0, 1);
    bad_track.tracks[0].x[0] = f64::NAN;
    assert!(matches!(
        rec.write_track(1, &bad_track),
        Err(RecordError::InvalidFrame { kind: "track", .. })
    ));
    assert!(matches!(
        rec.write_health(-1, &counters(1)),
        Err(RecordError::NegativeTime { arrival_ns: -1, .. })
    ));
    for bad in [
        ReferencePoint::at(0, f64::INFINITY, 0.0),
        ReferencePoint::at(0, 0.0, f64::NAN),
        ReferencePoint {
            vel_east_mps: 1.0,
            ..ReferencePoint::at(0, 0.0, 0.0)
        },
    ] {
        let e = rec.write_reference(1, &bad).unwrap_err();
        assert!(matches!(e, RecordError::InvalidReference { .. }), "{e}");
        assert!(e.to_string().contains("run.mcap"), "{e}");
    }
    assert!(matches!(
        rec.write_reference(-1, &ReferencePoint::at(0, 0.0, 0.0)),
        Err(RecordError::NegativeTime { arrival_ns: -1, .. })
    ));
    assert!(matches!(
        ReferencePoint {
            vel_north_mps: 1.0,
            ..ReferencePoint::at(0, 0.0, 0.0)
        }
        .validate(),
        Err(ReferenceError::HalfVelocity)
    ));
    rec.write_detection(2, &detection_frame(1, 0, 1, 0))
        .expect("still records");
    rec.finish().expect("finish");
    assert_eq!(summary(&path).expect("summary").message_count, 1);

    let e = Recorder::create(&path, RecorderOptions::default())
        .err()
        .expect("an existing recording is not overwritten");
    assert!(e.to_string().contains("run.mcap"), "{e}");
    std::fs::remove_dir_all(&dir).expect("clean up");
}

fn site_info() -> RecordingInfo {
    RecordingInfo {
        site: Some(SiteInfo {
            name: Some("Hervanta, \"north\" pole".to_owned()),
            origin_lat_deg: 61.449_123_4,
            origin_lon_deg: 23.856_987_6,
            origin_alt_m: -0.0,
            boresight_deg: Some(247.5),
        }),
        run: Some("eval-01".to_owned()),
        segments: vec![
            Segment {
                kind: SegmentKind::Approach,
                start_ns: 12_000_000_000,
                end_ns: 41_500_000_000,
            },
            Segment {
                kind: SegmentKind::Depart,
                start_ns: 41_500_000_000,
                end_ns: 70_000_000_000,
            },
        ],
    }
}

#[test]
fn the_recording_info_is_in_every_file_and_reads_back_exactly() {
    let dir = scratch("info");
    let path = dir.join("run.mcap");
    let info = site_info();
    let mut rec = Recorder::create_with(
        &path,
        RecorderOptions {
            max_bytes: Some(1_000),
            max_duration_ns: None,
        },
        &info,
    )
    .expect("create");
    rec.add_sensor(1, "radar").expect("radar");
    let points = reference_points();
    for p in &points {
        rec.write_reference(10, p).expect("reference");
    }
    for i in 0..6u64 {
        rec.write_detection(100 + i as i64, &detection_frame(1, i, 4, i))
            .expect("detection");
    }
    let files = rec.finish().expect("finish");
    assert!(files.len() > 2, "rotated: {files:?}");
    for f in &files {
        let back = recording_info(f).expect("info");
        assert_eq!(back, info, "{}", f.display());
        assert_eq!(
            back.site.as_ref().map(|s| s.origin_alt_m.to_bits()),
            Some((-0.0f64).to_bits())
        );
        // Beside the file bookkeeping, as the mcap crate sees it.
        let bytes = std::fs::read(f).expect("read");
        let summary = mcap::Summary::read(&bytes)
            .expect("parses")
            .expect("summary");
        assert_eq!(summary.metadata_indexes.len(), 1);
    }
    let read: Vec<ReferencePoint> = read_recording(&path)
        .filter_map(|m| match m.expect("reads") {
            Recorded::Reference { arrival_ns, point } => {
                assert_eq!(arrival_ns, 10);
                Some(point)
            }
            _ => None,
        })
        .collect();
    assert_eq!(read, points);
    assert!(read[2].up_m.is_nan() && read[2].up_m.to_bits() == nan_with_payload(77).to_bits());

    // Without info: nothing but the bookkeeping, and the reader says so.
    let plain = dir.join("plain.mcap");
    Recorder::create(&plain, RecorderOptions::default())
        .expect("create")
        .finish()
        .expect("finish");
    assert_eq!(
        recording_info(&plain).expect("info"),
        RecordingInfo::default()
    );
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn invalid_info_is_refused_before_any_file_is_created() {
    let dir = scratch("bad-info");
    let path = dir.join("run.mcap");
    let mut info = site_info();
    if let Some(site) = info.site.as_mut() {
        site.origin_lat_deg = 91.0;
        site.boresight_deg = Some(f64::NAN);
    }
    info.run = Some("eval 01".to_owned());
    info.segments[1].end_ns = info.segments[1].start_ns;
    let e = Recorder::create_with(&path, RecorderOptions::default(), &info)
        .err()
        .expect("refused");
    let text = e.to_string();
    for key in [
        "site.origin_lat_deg",
        "site.boresight_deg",
        "run.name",
        "run.segments[1]",
        "run.mcap",
    ] {
        assert!(text.contains(key), "{key}: {text}");
    }
    assert!(!path.exists());
    std::fs::remove_dir_all(&dir).expect("clean up");
}
