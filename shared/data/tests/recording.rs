//! A simulated run read through `roadfuse_data::recording`: the frames are the converters' frames
//! of the run's rows (read independently with `load_run`), decimation and occlusion act as the
//! options say, and a missing run or file is an error naming it.

use std::path::PathBuf;

use roadfuse_data::convert::{
    ConversionStats, CvConverter, RadarConverter, decimate, reference_at, reference_track,
};
use roadfuse_data::csvio::Mode;
use roadfuse_data::manifest::{Manifest, load_run};
use roadfuse_data::recording::{
    CvOptions, Occlusion, RecordingError, cv_frames, find_run, radar_frames,
};
use roadfuse_data::sim::{SimConfig, SimOptions, generate};
use roadfuse_data::transform::RadarCalibration;

fn dataset(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("roadfuse-recording-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = SimOptions {
        runs: 1,
        calibration_runs: 0,
        seed: 9,
    };
    generate(&SimConfig::default(), &dir, &opts, 1, &mut |_, _| {}).expect("generate");
    dir
}

#[test]
fn frames_are_the_converters_frames_of_the_run_s_rows() {
    let dir = dataset("frames");
    let m = Manifest::load(&dir).expect("manifest");
    let run = find_run(&m, &m.runs[0].name).expect("run");
    let rows = load_run(&dir, run, Mode::Strict).expect("rows");
    let theta = SimConfig::default().true_calibration;

    let (radar, radar_stats) = radar_frames(&dir, &run.name, theta, 4).expect("radar");
    let mut expected_stats = ConversionStats::default();
    let expected = RadarConverter::new(&m.site, theta, 4).frames(
        rows.radar.as_deref().expect("radar rows"),
        &mut expected_stats,
    );
    assert!(!radar.is_empty());
    assert_eq!(radar, expected);
    assert_eq!(radar_stats, expected_stats);

    let opts = CvOptions::default();
    let (lidar, lidar_stats) = cv_frames(&dir, &run.name, &opts, 5).expect("lidar");
    let mut expected_stats = ConversionStats::default();
    let cv = CvConverter::new(
        &m.site,
        &rows.cv_gnss,
        opts.min_confidence,
        opts.max_pose_gap_ns,
        5,
    )
    .expect("poses");
    let expected = cv.frames(&rows.lidar, &mut expected_stats);
    assert_eq!(lidar, expected);
    assert_eq!(lidar_stats, expected_stats);

    // Decimated to 2 Hz: the 10 Hz frames `decimate` keeps.
    let slow = CvOptions {
        rate_hz: Some(2.0),
        ..CvOptions::default()
    };
    let (decimated, _) = cv_frames(&dir, &run.name, &slow, 5).expect("lidar");
    assert_eq!(decimated, decimate(expected.clone(), 2.0, 100_000_000));
    assert!(decimated.len() * 4 < expected.len());

    // Occluded over the middle third with a 2.5 m radius: inside the window, no detection is
    // within the radius of the reference; outside it nothing changed.
    let (t0, t1) = (expected[0].stamp_ns, expected[expected.len() - 1].stamp_ns);
    let window = Occlusion {
        start_ns: t0 + (t1 - t0) / 3,
        end_ns: t0 + 2 * (t1 - t0) / 3,
        radius_m: 2.5,
    };
    let occluded_opts = CvOptions {
        occlusions: vec![window],
        ..CvOptions::default()
    };
    let (occluded, _) = cv_frames(&dir, &run.name, &occluded_opts, 5).expect("lidar");
    let reference = reference_track(&m.site, &rows.target_gnss);
    assert_eq!(occluded.len(), expected.len());
    let mut removed = 0;
    for (o, e) in occluded.iter().zip(&expected) {
        let inside = (window.start_ns..=window.end_ns).contains(&e.stamp_ns);
        match reference_at(&reference, e.stamp_ns, 100_000_000) {
            Some((re, rn)) if inside => {
                let near = |d: &roadfuse_wire::Detection| (d.x_m - re).hypot(d.y_m - rn) <= 2.5;
                assert!(!o.detections.iter().any(near));
                let kept: Vec<_> = e.detections.iter().filter(|d| !near(d)).copied().collect();
                assert_eq!(o.detections, kept);
                removed += e.detections.len() - kept.len();
            }
            _ => assert_eq!(o, e),
        }
    }
    assert!(removed > 0, "the target was seen inside the window");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_run_or_file_is_an_error_naming_it() {
    let dir = dataset("errors");
    let err = radar_frames(&dir, "no-such-run", RadarCalibration::default(), 1)
        .expect_err("found a run that is not there");
    assert!(matches!(err, RecordingError::NoRun(ref n) if n == "no-such-run"));
    assert_eq!(err.to_string(), "no run \"no-such-run\" in the dataset");

    let m = Manifest::load(&dir).expect("manifest");
    let run = &m.runs[0];
    let lidar = dir.join(run.lidar_path());
    std::fs::remove_file(&lidar).expect("remove");
    let err =
        cv_frames(&dir, &run.name, &CvOptions::default(), 2).expect_err("read a removed file");
    assert!(matches!(err, RecordingError::Csv(_)), "{err:?}");
    assert!(err.to_string().contains("lidar.csv"), "{err}");

    let err = cv_frames(&dir.join("nowhere"), &run.name, &CvOptions::default(), 2)
        .expect_err("read a missing dataset");
    assert!(matches!(err, RecordingError::Manifest(_)), "{err:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
