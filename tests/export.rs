//! `roadfuse export` (issue 17, point 3): a recording becomes a dataset in the documented format
//! again. Recordings are built in-process with `roadfuse_record::Recorder`: one from a
//! simulated dataset run's own sensor frames (what the radar driver and the cv-bridge publish,
//! `roadfuse_data::recording`) with the run's reference and site, and one of hand-built frames
//! (two radars with other names, a LiDAR under another name, no reference). Each is exported
//! with the `roadfuse` binary; the exported dataset must pass the dataset checker, and reading it
//! back with the same loaders must give the source frames (stamps, counts per frame, positions
//! within 1 mm), the source reference and the documented arrival times. Expectations come from
//! the source frames and the documented rules, never from the exporter's output.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use roadfuse_data::convert::{SensorFrame, reference_track};
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::manifest::{Manifest, Split};
use roadfuse_data::recording::{CvOptions, cv_frames, radar_frames_of};
use roadfuse_data::records::{CvPose, LidarDetection, TargetFix};
use roadfuse_data::transform::{CalibrationSet, RadarCalibration};
use roadfuse_record::{
    Recorder, RecorderOptions, RecordingInfo, ReferencePoint, SiteInfo, dataset_run,
};
use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG};
use roadfuse_wire::{Detection, DetectionFrame, FLAG_HEARTBEAT};

/// Recorder clock (CLOCK_MONOTONIC) at the first published frame.
const MONO_BASE_NS: i64 = 7_000_000_000;
/// Publish → recorder delay of every recorded frame.
const TRANSPORT_NS: i64 = 250_000;

fn dataset() -> PathBuf {
    roadfuse_testkit::dataset::shared(
        Path::new(env!("CARGO_TARGET_TMPDIR")),
        roadfuse_testkit::dataset::Spec::new(2, 1, 4),
    )
}

fn scratch(tag: &str) -> PathBuf {
    let d =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("export-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

/// Runs `roadfuse args` under the watchdog: (success, stdout + stderr).
fn roadfuse(args: &[&str]) -> (bool, String) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_roadfuse"));
    cmd.arg("--config-dir")
        .arg(config)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let out = ChildGuard::spawn(&mut cmd).output_with_deadline("roadfuse", WATCHDOG * 4);
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        !text.contains("panicked"),
        "roadfuse {args:?} panicked:\n{text}"
    );
    (out.status.success(), text)
}

fn roadfuse_ok(args: &[&str]) -> String {
    let (ok, text) = roadfuse(args);
    assert!(ok, "roadfuse {args:?} failed:\n{text}");
    text
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

/// One frame as recorded: sensor name and id, when it was published and recorded
/// (recorder clock), its stamp, flags and detections.
#[derive(Debug, Clone)]
struct Sent {
    sensor: &'static str,
    sensor_id: u16,
    publish_mono_ns: i64,
    stamp_ns: i64,
    flags: u16,
    detections: Vec<Detection>,
}

/// Writes `frames` (in the given order, which is arrival order) and `reference` to `path`.
fn record(path: &Path, info: &RecordingInfo, frames: &[Sent], reference: &[ReferencePoint]) {
    let mut rec = Recorder::create_with(path, RecorderOptions::default(), info).expect("create");
    let mut sequence: BTreeMap<u16, u64> = BTreeMap::new();
    for f in frames {
        rec.add_sensor(f.sensor_id, f.sensor).expect("sensor");
    }
    for p in reference {
        rec.write_reference(MONO_BASE_NS - 1_000, p)
            .expect("reference");
    }
    for f in frames {
        let seq = sequence.entry(f.sensor_id).or_default();
        let mut frame = DetectionFrame::boxed(f.sensor_id, *seq, f.stamp_ns);
        *seq += 1;
        frame.header.publish_mono_ns = f.publish_mono_ns;
        frame.header.flags = f.flags;
        for d in &f.detections {
            frame.push(*d).expect("valid detection");
        }
        rec.write_detection(f.publish_mono_ns + TRANSPORT_NS, &frame)
            .expect("detection");
    }
    rec.finish().expect("finish");
}

/// The documented arrivals of one sensor's exported frames (sorted by stamp): the recorder's
/// arrival plus the one offset that puts the first recorded frame at its stamp plus its
/// delay, never before the stamp, never before the previous frame's.
fn expected_arrivals(frames: &[&Sent], first: &Sent) -> Vec<i64> {
    let first_arrival = first.publish_mono_ns + TRANSPORT_NS;
    let offset = first.stamp_ns + TRANSPORT_NS - first_arrival;
    let mut previous = i64::MIN;
    frames
        .iter()
        .map(|f| {
            let a = (f.publish_mono_ns + TRANSPORT_NS + offset)
                .max(f.stamp_ns)
                .max(previous);
            previous = a;
            a
        })
        .collect()
}

/// The first frame in recording order that is exported (has detections): it anchors the
/// arrivals.
fn first_exported(sent: &[Sent]) -> &Sent {
    sent.iter()
        .find(|s| !s.detections.is_empty())
        .expect("a frame with detections")
}

/// The overall table's RMSE per method (`method segs rmse (std) ...` rows).
fn overall_rmse(text: &str) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    let rows = text
        .lines()
        .skip_while(|l| !l.starts_with("Overall"))
        .skip_while(|l| !l.starts_with("method"))
        .skip(1);
    for line in rows {
        let cells: Vec<&str> = line.split_whitespace().collect();
        if cells.len() < 3 {
            break;
        }
        out.insert(cells[0].to_owned(), cells[2].parse().unwrap_or(f64::NAN));
    }
    out
}

/// Re-read frames equal the sent ones: same stamps, counts per frame, positions within 1 mm,
/// and the expected arrivals.
fn assert_same_frames(what: &str, back: &[SensorFrame], sent: &[&Sent], arrivals: &[i64]) {
    assert_eq!(back.len(), sent.len(), "{what}: frame count");
    for (i, (b, s)) in back.iter().zip(sent).enumerate() {
        assert_eq!(b.stamp_ns, s.stamp_ns, "{what} frame {i}: stamp");
        assert_eq!(
            b.detections.len(),
            s.detections.len(),
            "{what} frame {i}: count"
        );
        assert_eq!(b.arrival_ns, arrivals[i], "{what} frame {i}: arrival");
        for (j, (db, ds)) in b.detections.iter().zip(&s.detections).enumerate() {
            let err_m = (db.x_m - ds.x_m).hypot(db.y_m - ds.y_m);
            assert!(
                err_m < 1e-3,
                "{what} frame {i} detection {j}: {err_m} m apart ({db:?} vs {ds:?})"
            );
        }
    }
}

/// Radar detections also keep their speed, heading and object id.
fn assert_same_motion(what: &str, back: &[SensorFrame], sent: &[&Sent]) {
    for (b, s) in back.iter().zip(sent) {
        for (db, ds) in b.detections.iter().zip(&s.detections) {
            assert_eq!(db.object_id, ds.object_id, "{what}");
            match ds.motion() {
                Some((speed, heading)) => {
                    let (sb, hb) = db.motion().expect("motion kept");
                    assert!((sb - speed).abs() < 1e-9, "{what}: speed {sb} vs {speed}");
                    let dh = (hb - heading).sin().atan2((hb - heading).cos());
                    assert!(dh.abs() < 1e-9, "{what}: heading {hb} vs {heading}");
                }
                // No missing value in the format: speed 0, heading 0 (north).
                None => {
                    let (sb, hb) = db.motion().expect("written as zero");
                    assert_eq!(sb, 0.0);
                    assert!((hb - std::f64::consts::FRAC_PI_2).abs() < 1e-12, "{hb}");
                }
            }
        }
    }
}

/// The dataset checker finds nothing wrong, and the run has the expected files.
fn assert_checks(out: &Path) -> roadfuse_data::check::DatasetCheck {
    let check = roadfuse_data::check::check(out).expect("manifest valid");
    assert!(check.problems().is_empty(), "{:?}", check.problems());
    let text = roadfuse_ok(&["dataset", "check", path_str(out)]);
    assert!(text.contains("the dataset is valid"), "{text}");
    check
}

fn source_frames(ds: &Path, run: &str) -> (Vec<SensorFrame>, Vec<SensorFrame>) {
    let theta = std::fs::read_to_string(ds.join("truth/calibration.toml"))
        .ok()
        .and_then(|t| CalibrationSet::from_toml(&t, "truth").ok())
        .and_then(|s| s.theta_of("radar"))
        .unwrap_or_default();
    let (radar, _) = radar_frames_of(ds, run, "radar", theta, 1).expect("radar frames");
    let (lidar, _) = cv_frames(ds, run, &CvOptions::default(), 2).expect("lidar frames");
    (radar, lidar)
}

#[test]
fn a_recorded_dataset_run_exports_to_a_dataset_that_reads_back_the_same_and_evaluates() {
    let ds = dataset();
    let manifest = Manifest::load(&ds).expect("manifest");
    let run = manifest
        .runs
        .iter()
        .find(|r| r.split == Split::Evaluation)
        .expect("an evaluation run")
        .clone();
    let (radar, lidar) = source_frames(&ds, &run.name);
    assert!(radar.len() > 50 && lidar.len() > 50, "a real run");

    // Published in dataset arrival order on a recorder clock with another epoch.
    let t0 = radar
        .iter()
        .chain(&lidar)
        .map(|f| f.arrival_ns)
        .min()
        .expect("frames");
    let mut sent: Vec<Sent> = radar
        .iter()
        .map(|f| ("radar", f))
        .chain(lidar.iter().map(|f| ("lidar", f)))
        .map(|(sensor, f)| Sent {
            sensor,
            sensor_id: f.sensor_id,
            publish_mono_ns: f.arrival_ns - t0 + MONO_BASE_NS,
            stamp_ns: f.stamp_ns,
            flags: 0,
            detections: f.detections.clone(),
        })
        .collect();
    sent.sort_by_key(|s| (s.publish_mono_ns, s.sensor_id));
    let context = dataset_run(&ds, &run.name).expect("the run's reference");
    let dir = scratch("sim");
    let mcap = dir.join("drive.mcap");
    record(&mcap, &context.info, &sent, &context.reference);

    let out = dir.join("exported");
    let text = roadfuse_ok(&["export", "--mcap", path_str(&mcap), "--out", path_str(&out)]);
    assert!(text.contains("dataset written to"), "{text}");

    let check = assert_checks(&out);
    assert_eq!(check.runs.len(), 1);
    let exported = Manifest::load(&out).expect("exported manifest");
    let er = &exported.runs[0];
    assert_eq!(er.name, "drive", "the file stem");
    assert_eq!(er.split, Split::Evaluation);
    assert_eq!(er.segments, run.segments, "the recorded run's segments");
    assert_eq!(exported.site.origin_lat_deg, manifest.site.origin_lat_deg);
    assert_eq!(exported.site.origin_lon_deg, manifest.site.origin_lon_deg);
    assert_eq!(exported.site.origin_alt_m, manifest.site.origin_alt_m);
    assert_eq!(exported.site.boresight_deg, manifest.site.boresight_deg);

    // Read back with the drivers' own loaders, identity θ: the recorded frames, less the
    // empty ones (the format has no row for them).
    let first = first_exported(&sent);
    let of = |name: &str| -> Vec<&Sent> {
        let mut v: Vec<&Sent> = sent
            .iter()
            .filter(|s| s.sensor == name && !s.detections.is_empty())
            .collect();
        v.sort_by_key(|s| s.stamp_ns);
        v
    };
    let (radar_sent, lidar_sent) = (of("radar"), of("lidar"));
    let (radar_back, _) =
        radar_frames_of(&out, "drive", "radar", RadarCalibration::default(), 1).expect("radar");
    assert_same_frames(
        "radar",
        &radar_back,
        &radar_sent,
        &expected_arrivals(&radar_sent, first),
    );
    assert_same_motion("radar", &radar_back, &radar_sent);
    let (lidar_back, _) = cv_frames(&out, "drive", &CvOptions::default(), 2).expect("lidar");
    assert_same_frames(
        "lidar",
        &lidar_back,
        &lidar_sent,
        &expected_arrivals(&lidar_sent, first),
    );

    // The reference: the source run's, sample for sample.
    let fixes = |dir: &Path, path: String| {
        read_records::<TargetFix>(&dir.join(path), Mode::Strict)
            .expect("target GNSS")
            .0
    };
    let src_fixes = fixes(&ds, run.target_gnss_path());
    let back_fixes = fixes(&out, er.target_gnss_path());
    let src = reference_track(&manifest.site, &src_fixes);
    let back = reference_track(&exported.site, &back_fixes);
    assert_eq!(src.len(), back.len());
    for (i, ((ts, xs, ys), (tb, xb, yb))) in src.iter().zip(&back).enumerate() {
        assert_eq!(ts, tb, "sample {i}");
        assert!((xs - xb).hypot(ys - yb) < 1e-3, "sample {i}");
    }
    for (s, b) in src_fixes.iter().zip(&back_fixes) {
        assert_eq!(
            (s.vel_east_mps, s.vel_north_mps),
            (b.vel_east_mps, b.vel_north_mps)
        );
        assert!((s.alt_m - b.alt_m).abs() < 1e-3);
    }

    // The evaluation runs on it (identity θ from the exported calibration.toml). The LiDAR
    // round trip is bit-exact (a CV at the origin facing east is the identity), so the
    // LiDAR-only figures are the source run's exactly. The radar's goes through WGS84 and
    // comes back within nanometres, and the radar-fed trackers are not stable to that
    // (`eval --perturb-m 1e-9` on the source moves their RMSE by tenths of a metre), so
    // theirs are only required to be there.
    let exported_eval = overall_rmse(&roadfuse_ok(&["eval", "--dataset", path_str(&out)]));
    let source_eval = overall_rmse(&roadfuse_ok(&["eval", "--dataset", path_str(&ds)]));
    assert_eq!(
        exported_eval.keys().collect::<Vec<_>>(),
        ["aekf", "lidar", "radar", "sekf"],
        "{exported_eval:?}"
    );
    assert!(
        exported_eval.values().all(|r| r.is_finite() && *r > 0.0),
        "{exported_eval:?}"
    );
    assert_eq!(exported_eval["lidar"], source_eval["lidar"]);
    std::fs::remove_dir_all(&dir).expect("clean up");
}

/// ENU → a detection with motion (heading ENU rad).
fn moving(x_m: f64, y_m: f64, speed_mps: f64, heading_rad: f64, id: u32) -> Detection {
    Detection::at(x_m, y_m)
        .with_motion(speed_mps, heading_rad)
        .with_object_id(id)
}

#[test]
fn hand_built_frames_of_other_sensors_export_and_read_back() {
    let dir = scratch("hand");
    let mcap = dir.join("night shift.mcap");
    // No site in the metadata: --origin gives it.
    let info = RecordingInfo::default();
    let mut sent = Vec::new();
    for k in 0..30i64 {
        let t = 5_000_000_000 + 100_000_000 * k;
        // Two radars on other poles (ids 3 and 7), far and near, with and without motion.
        sent.push(Sent {
            sensor: "south_pole",
            sensor_id: 7,
            publish_mono_ns: MONO_BASE_NS + 100_000_000 * k + 40_000_000,
            stamp_ns: t,
            flags: 0,
            detections: vec![
                moving(-250.0 + 2.0 * k as f64, 310.5, 8.0, 2.9, 11),
                Detection::at(60.25, -41.0).with_object_id(12),
            ],
        });
        sent.push(Sent {
            sensor: "north-pole",
            sensor_id: 3,
            publish_mono_ns: MONO_BASE_NS + 100_000_000 * k + 55_000_000,
            stamp_ns: t + 37_000_000,
            flags: 0,
            detections: if k % 10 == 4 {
                Vec::new() // nothing seen: not exported
            } else {
                vec![moving(12.0, 1_200.0 - k as f64, 0.0, -3.1, 900 + k as u32)]
            },
        });
        // The CV LiDAR, named `cv`, a frame delayed by its V2X link.
        sent.push(Sent {
            sensor: "cv",
            sensor_id: 4,
            publish_mono_ns: MONO_BASE_NS + 100_000_000 * k + 80_000_000,
            stamp_ns: t + 5_000_000,
            flags: 0,
            detections: vec![
                Detection::at(30.0 - 0.5 * k as f64, -4.0)
                    .with_confidence(0.75)
                    .with_motion(6.0, 1.25),
                Detection::at(-15.5, 22.0 + k as f64 * 0.1).with_confidence(0.5),
            ],
        });
        if k % 7 == 3 {
            sent.push(Sent {
                sensor: "cv",
                sensor_id: 4,
                publish_mono_ns: MONO_BASE_NS + 100_000_000 * k + 81_000_000,
                stamp_ns: t + 5_000_000,
                flags: FLAG_HEARTBEAT,
                detections: Vec::new(),
            });
        }
    }
    record(&mcap, &info, &sent, &[]);

    // Without a site origin the export is refused, naming the recording and the way out.
    let out = dir.join("exported");
    let (ok, text) = roadfuse(&[
        "export",
        "--mcap",
        path_str(&mcap),
        "--out",
        path_str(&out),
        "--run",
        "night-01",
        "--lidar",
        "cv",
    ]);
    assert!(!ok, "{text}");
    assert!(
        text.contains("night shift.mcap") && text.contains("--origin"),
        "{text}"
    );
    assert!(!out.join("dataset.toml").exists());
    // The default LiDAR name is not in this recording: every sensor would be a radar, and an
    // explicitly named LiDAR must exist.
    let (ok, text) = roadfuse(&[
        "export",
        "--mcap",
        path_str(&mcap),
        "--out",
        path_str(&out),
        "--run",
        "night-01",
        "--lidar",
        "front",
        "--origin",
        "61.4491234,23.8569876,152.3",
    ]);
    assert!(
        !ok && text.contains("\"front\"") && text.contains("north-pole"),
        "{text}"
    );

    let text = roadfuse_ok(&[
        "export",
        "--mcap",
        path_str(&mcap),
        "--out",
        path_str(&out),
        "--run",
        "night-01",
        "--lidar",
        "cv",
        "--origin",
        "61.4491234,23.8569876,152.3",
    ]);
    assert!(
        text.contains("target_gnss.csv has only its header"),
        "{text}"
    );
    assert!(text.contains("heartbeat"), "{text}");
    assert_checks(&out);
    let exported = Manifest::load(&out).expect("manifest");
    assert_eq!(exported.site.origin_lat_deg, 61.4491234);
    assert_eq!(exported.site.origin_alt_m, 152.3);
    let radars: Vec<&str> = exported.radars.iter().map(|r| r.name.as_str()).collect();
    assert_eq!(radars, ["north-pole", "south_pole"], "in sensor-id order");
    let run = &exported.runs[0];
    assert_eq!(run.name, "night-01");
    // No reference: one segment over the detections, end exclusive.
    let stamps: Vec<i64> = sent
        .iter()
        .filter(|s| !s.detections.is_empty())
        .map(|s| s.stamp_ns)
        .collect();
    let (lo, hi) = (
        *stamps.iter().min().expect("stamps"),
        *stamps.iter().max().expect("stamps"),
    );
    assert_eq!(run.segments.len(), 1);
    assert_eq!(
        (run.segments[0].start_ns, run.segments[0].end_ns),
        (lo, hi + 1)
    );

    let first = first_exported(&sent);
    let of = |name: &str| -> Vec<&Sent> {
        let mut v: Vec<&Sent> = sent
            .iter()
            .filter(|s| s.sensor == name && !s.detections.is_empty())
            .collect();
        v.sort_by_key(|s| s.stamp_ns);
        v
    };
    for (name, id) in [("north-pole", 3), ("south_pole", 7)] {
        let want = of(name);
        let (back, _) = radar_frames_of(&out, "night-01", name, RadarCalibration::default(), id)
            .expect("radar");
        assert_same_frames(name, &back, &want, &expected_arrivals(&want, first));
        assert_same_motion(name, &back, &want);
    }
    let want = of("cv");
    let (back, _) = cv_frames(&out, "night-01", &CvOptions::default(), 4).expect("lidar");
    assert_same_frames("cv", &back, &want, &expected_arrivals(&want, first));
    for (b, s) in back.iter().zip(&want) {
        for (db, ds) in b.detections.iter().zip(&s.detections) {
            assert_eq!(db.confidence, ds.confidence);
        }
    }
    // The CV faces east at the origin: body x is east, y north, and the body yaw is the
    // detection's ENU heading.
    let rows = read_records::<LidarDetection>(&out.join("night-01/lidar.csv"), Mode::Strict)
        .expect("lidar.csv")
        .0;
    assert_eq!(rows.len(), 60);
    assert!((rows[0].x_m - 30.0).abs() < 1e-6 && (rows[0].y_m + 4.0).abs() < 1e-6);
    assert!(
        (rows[0].yaw_rad - 1.25).abs() < 1e-12,
        "{}",
        rows[0].yaw_rad
    );
    assert_eq!(rows[1].yaw_rad, 0.0, "no heading recorded");
    let poses = read_records::<CvPose>(&out.join("night-01/cv_gnss.csv"), Mode::Strict)
        .expect("cv_gnss.csv")
        .0;
    assert!(
        poses
            .iter()
            .all(|p| p.heading_deg == 90.0 && p.speed_mps == 0.0)
    );
    assert!(
        poses
            .windows(2)
            .all(|w| w[1].t_ns - w[0].t_ns == 20_000_000)
    );
    assert!(poses[0].t_ns <= lo && poses[poses.len() - 1].t_ns >= hi);
    let target = read_records::<TargetFix>(&out.join("night-01/target_gnss.csv"), Mode::Strict)
        .expect("target_gnss.csv")
        .0;
    assert!(target.is_empty());
    std::fs::remove_dir_all(&dir).expect("clean up");
}

#[test]
fn bad_recordings_and_folders_are_refused_naming_the_file() {
    let dir = scratch("bad");
    let mcap = dir.join("short.mcap");
    let info = RecordingInfo {
        site: Some(SiteInfo {
            name: None,
            origin_lat_deg: 61.5,
            origin_lon_deg: 23.75,
            origin_alt_m: 0.0,
            boresight_deg: None,
        }),
        ..RecordingInfo::default()
    };
    let sent: Vec<Sent> = (0..200)
        .map(|k| Sent {
            sensor: "radar",
            sensor_id: 1,
            publish_mono_ns: MONO_BASE_NS + k,
            stamp_ns: 1_000 * k,
            flags: 0,
            detections: vec![Detection::at(k as f64, 1.0); 20],
        })
        .collect();
    record(&mcap, &info, &sent, &[ReferencePoint::at(0, 1.0, 2.0)]);
    let bytes = std::fs::read(&mcap).expect("read");
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).expect("write");
    let out = dir.join("out");
    let (ok, text) = roadfuse(&["export", "--mcap", path_str(&cut), "--out", path_str(&out)]);
    assert!(!ok && text.contains("cut.mcap"), "{text}");
    assert!(!out.join("dataset.toml").exists(), "nothing written");
    // Garbage.
    std::fs::write(&cut, b"not a recording").expect("write");
    let (ok, text) = roadfuse(&["export", "--mcap", path_str(&cut), "--out", path_str(&out)]);
    assert!(!ok && text.contains("cut.mcap"), "{text}");
    // A folder that is not empty is never written into.
    std::fs::create_dir_all(&out).expect("out");
    std::fs::write(out.join("keep.txt"), b"mine").expect("write");
    let (ok, text) = roadfuse(&["export", "--mcap", path_str(&mcap), "--out", path_str(&out)]);
    assert!(
        !ok && text.contains("not empty") && text.contains(path_str(&out)),
        "{text}"
    );
    assert!(!out.join("dataset.toml").exists());
    // A file stem that cannot name a run needs --run.
    let odd = dir.join("odd.name.mcap");
    std::fs::copy(&mcap, &odd).expect("copy");
    let fresh = dir.join("fresh");
    let (ok, text) = roadfuse(&[
        "export",
        "--mcap",
        path_str(&odd),
        "--out",
        path_str(&fresh),
    ]);
    assert!(!ok && text.contains("odd.name"), "{text}");
    roadfuse_ok(&[
        "export",
        "--mcap",
        path_str(&odd),
        "--out",
        path_str(&fresh),
        "--run",
        "odd",
    ]);
    assert_checks(&fresh);
    std::fs::remove_dir_all(&dir).expect("clean up");
}
