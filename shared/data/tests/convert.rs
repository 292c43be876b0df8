//! The drivers' conversions on simulated data: with the true θ the radar converter puts every
//! object back on the common time base at its true reflection point (up to the radar noise), and
//! the CV converter puts LiDAR detections at their true centres (up to LiDAR and GNSS noise).

use std::path::Path;

use roadfuse_data::convert::{
    ConversionStats, CvConverter, DEFAULT_MIN_CONFIDENCE, RadarConverter, steps,
};
use roadfuse_data::csvio::Mode;
use roadfuse_data::manifest::{Manifest, load_run};
use roadfuse_data::sim::{LidarLabel, RadarLabel, SimConfig, SimOptions, generate};
use roadfuse_data::transform::RadarCalibration;

fn read_plain<T: for<'de> serde::Deserialize<'de>>(path: &Path) -> Vec<T> {
    let mut r = csv::Reader::from_path(path).expect("truth file");
    r.deserialize().map(|x| x.expect("truth row")).collect()
}

#[test]
fn conversions_recover_the_truth() {
    let cfg = SimConfig::default();
    let dir = std::env::temp_dir().join(format!("roadfuse-convert-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = SimOptions {
        runs: 1,
        calibration_runs: 0,
        seed: 5,
    };
    generate(&cfg, &dir, &opts, 1, &mut |_, _| {}).expect("generate");
    let m = Manifest::load(&dir).expect("manifest");
    let run = &m.runs[0];
    let data = load_run(&dir, run, Mode::Strict).expect("run");

    // Radar, true θ: stamps equal the true scan times, positions within the noise.
    let mut stats = ConversionStats::default();
    let radar = RadarConverter::new(&m.site, cfg.true_calibration, 1)
        .frames(data.radar.as_deref().expect("radar"), &mut stats);
    let labels: Vec<RadarLabel> = read_plain(&dir.join("truth/run01/radar_labels.csv"));
    let dets: Vec<_> = radar
        .iter()
        .flat_map(|f| f.detections.iter().map(move |d| (f.stamp_ns, *d)))
        .collect();
    assert_eq!(dets.len(), labels.len());
    let mut sq = 0.0;
    let mut n = 0;
    for ((stamp, d), l) in dets.iter().zip(&labels) {
        assert_eq!(*stamp, l.t_ns);
        if l.vehicle_id != 0 {
            sq += (d.x_m - l.ref_east_m).powi(2) + (d.y_m - l.ref_north_m).powi(2);
            n += 1;
            assert!(
                d.motion().is_some(),
                "radar objects carry speed and heading"
            );
        }
    }
    let sigma = (sq / (2 * n) as f64).sqrt();
    assert!(
        (sigma - cfg.radar.sigma_m).abs() < 0.15 * cfg.radar.sigma_m,
        "radar σ {sigma}"
    );
    // With the identity instead of θ the stamps are off by the clock offset.
    let raw = RadarConverter::new(&m.site, RadarCalibration::default(), 1)
        .frames(data.radar.as_deref().expect("radar"), &mut stats);
    assert_eq!(
        radar[0].stamp_ns - raw[0].stamp_ns,
        cfg.true_calibration.dt_ns
    );

    // LiDAR: confidence filter and body → ENU with the interpolated GNSS pose.
    let mut stats = ConversionStats::default();
    let cv = CvConverter::new(
        &m.site,
        &data.cv_gnss,
        DEFAULT_MIN_CONFIDENCE,
        100_000_000,
        2,
    )
    .expect("poses");
    let lidar = cv.frames(&data.lidar, &mut stats);
    let labels: Vec<LidarLabel> = read_plain(&dir.join("truth/run01/lidar_labels.csv"));
    let below = data
        .lidar
        .iter()
        .filter(|d| d.confidence < DEFAULT_MIN_CONFIDENCE)
        .count() as u64;
    assert_eq!(stats.low_confidence, below);
    assert_eq!(
        stats.converted + stats.low_confidence + stats.no_pose,
        data.lidar.len() as u64
    );
    let kept: Vec<_> = data
        .lidar
        .iter()
        .zip(&labels)
        .filter(|(d, _)| d.confidence >= DEFAULT_MIN_CONFIDENCE)
        .map(|(_, l)| l)
        .collect();
    let dets: Vec<_> = lidar.iter().flat_map(|f| f.detections.iter()).collect();
    assert_eq!(dets.len(), kept.len());
    let (mut sq, mut n) = (0.0, 0);
    for (d, l) in dets.iter().zip(&kept) {
        if l.vehicle_id != 0 {
            sq += (d.x_m - l.true_east_m).powi(2) + (d.y_m - l.true_north_m).powi(2);
            n += 1;
        }
    }
    let sigma = (sq / (2 * n) as f64).sqrt();
    // Per axis: the noise σ and the centre bias b along the line of sight (b²/2 per axis), plus
    // GNSS 0.02 m and the heading error times range: a little above sqrt(σ² + b²/2).
    let (s, b) = (cfg.lidar.sigma_m, cfg.lidar.centre_bias_m);
    let expected = (s * s + b * b / 2.0).sqrt();
    assert!(
        sigma > 0.95 * expected && sigma < 1.2 * expected,
        "LiDAR σ through the bridge {sigma}, expected a little above {expected}"
    );

    // Steps: every frame lands in exactly one step, in time order.
    let mut frames = radar;
    frames.extend(lidar);
    let s = steps(&frames, &[1, 2], 100_000_000);
    let mut seen: Vec<usize> = s.iter().flat_map(|(_, m)| m.iter().copied()).collect();
    seen.sort_unstable();
    assert_eq!(seen, (0..frames.len()).collect::<Vec<_>>());
    for (t_k, members) in &s {
        for &i in members {
            assert!(frames[i].stamp_ns <= *t_k && frames[i].stamp_ns > t_k - 100_000_000);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
