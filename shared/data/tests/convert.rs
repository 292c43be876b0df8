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

/// The truth centre of vehicle `id` at `t_ns`, linear between the `vehicles.csv` rows around it.
fn centre_at(rows: &[roadfuse_data::sim::TruthRow], id: u32, t_ns: i64) -> Option<(f64, f64)> {
    let mine: Vec<_> = rows.iter().filter(|r| r.vehicle_id == id).collect();
    let k = mine.partition_point(|r| r.t_ns <= t_ns);
    let (a, b) = (mine.get(k.checked_sub(1)?)?, mine.get(k)?);
    if b.t_ns - a.t_ns > 100_000_000 {
        return None;
    }
    let w = (t_ns - a.t_ns) as f64 / (b.t_ns - a.t_ns) as f64;
    Some((
        a.east_m + w * (b.east_m - a.east_m),
        a.north_m + w * (b.north_m - a.north_m),
    ))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn a_near_face_radar_moved_to_the_centre_lands_on_the_truth_centre() {
    // The simulator's radar reports the face toward it, half a vehicle length (≈ 2.25 m) from
    // the centre. Moved by the declared offset along the reported heading, the detections'
    // distance to the true centre is the radar noise alone: for Gaussian noise of σ per axis the
    // median distance is σ·√(2 ln 2) ≈ 1.18 σ (Rayleigh); the raw distance is about the offset.
    let cfg = SimConfig::default();
    let dir = std::env::temp_dir().join(format!("roadfuse-centre-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = SimOptions {
        runs: 1,
        calibration_runs: 0,
        seed: 9,
    };
    generate(&cfg, &dir, &opts, 1, &mut |_, _| {}).expect("generate");
    let m = Manifest::load(&dir).expect("manifest");
    let decl = m.primary_radar();
    let offset_m = decl.reference().offset_m();
    assert!(
        offset_m > 1.0,
        "the simulator's radar is declared near_face"
    );
    let data = load_run(&dir, &m.runs[0], Mode::Strict).expect("run");
    let objects = data.radar.as_deref().expect("radar");
    let mut stats = ConversionStats::default();
    let raw = RadarConverter::new(&m.site, cfg.true_calibration, 1).frames(objects, &mut stats);
    let centred = RadarConverter::new(&m.site, cfg.true_calibration, 1)
        .to_centre(decl.reference(), decl.position_m())
        .frames(objects, &mut stats);
    let labels: Vec<RadarLabel> = read_plain(&dir.join("truth/run01/radar_labels.csv"));
    let truth: Vec<roadfuse_data::sim::TruthRow> =
        read_plain(&dir.join("truth/run01/vehicles.csv"));
    let dist = |frames: &[roadfuse_data::convert::SensorFrame]| -> Vec<f64> {
        let dets = frames
            .iter()
            .flat_map(|f| f.detections.iter().map(move |d| (f.stamp_ns, *d)));
        dets.zip(&labels)
            .filter(|(_, l)| l.vehicle_id != 0)
            .filter_map(|((t, d), l)| {
                let (e, n) = centre_at(&truth, l.vehicle_id, t)?;
                Some((d.x_m - e).hypot(d.y_m - n))
            })
            .collect()
    };
    let (raw_d, centred_d) = (dist(&raw), dist(&centred));
    assert!(raw_d.len() > 200, "{} labelled detections", raw_d.len());
    let sigma = cfg.radar.sigma_m;
    let (raw_med, centred_med) = (median(raw_d), median(centred_d));
    assert!(
        centred_med < 1.18 * sigma * 1.25,
        "centred median {centred_med} m (σ {sigma})"
    );
    assert!(
        raw_med > 0.8 * offset_m,
        "raw median {raw_med} m, offset {offset_m}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
