//! The simulator writes what it is configured to write: measured from the generated files
//! (not from the simulator's internals), the radar and LiDAR noise, the detection rates, the
//! share of low-confidence false positives and the motion-bin proportions are within 10 % of
//! their targets. Also: the same seed gives byte-identical files, and the dataset reads back
//! through the documented format.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use roadfuse_data::csvio::Mode;
use roadfuse_data::geodesy::{EnuFrame, Geodetic};
use roadfuse_data::manifest::{Manifest, Split, load_run};
use roadfuse_data::records::{LidarDetection, RadarObject};
use roadfuse_data::sim::{
    LidarLabel, OpportunityRow, RadarLabel, SimConfig, SimOptions, TruthRow, generate,
    generated_with,
};
use roadfuse_data::transform::{CalibrationFile, Pose2, body_to_enu};

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("roadfuse-sim-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn read_plain<T: for<'de> serde::Deserialize<'de>>(path: &Path) -> Vec<T> {
    let mut r = csv::Reader::from_path(path).expect("truth file");
    r.deserialize().map(|x| x.expect("truth row")).collect()
}

fn within(measured: f64, target: f64, what: &str) {
    let rel = (measured - target).abs() / target;
    eprintln!(
        "{what}: measured {measured:.4}, target {target:.4} ({:+.1} %)",
        (measured / target - 1.0) * 100.0
    );
    assert!(
        rel <= 0.10,
        "{what}: measured {measured:.4}, target {target:.4} ({:.1} % off)",
        rel * 100.0
    );
}

/// Per-axis standard deviation of a set of 2-D errors.
fn sigma(errors: &[(f64, f64)]) -> f64 {
    let n = errors.len() as f64;
    (errors.iter().map(|(x, y)| x * x + y * y).sum::<f64>() / (2.0 * n)).sqrt()
}

#[test]
fn generated_data_matches_the_configured_models() {
    let cfg = SimConfig::default();
    let opts = SimOptions::default(); // 15 runs, 5 calibration, seed 1
    let dir = temp_dir("stats");
    let summary = generate(&cfg, &dir, &opts, 2, &mut |_, _| {}).expect("generate");
    assert_eq!(summary.runs, 15);
    assert_eq!(
        summary.segments, 30,
        "an approach and a depart segment per run"
    );

    let manifest = Manifest::load(&dir).expect("dataset.toml");
    assert_eq!(manifest.runs.len(), 15);
    let cal = manifest
        .runs
        .iter()
        .filter(|r| r.split == Split::Calibration)
        .count();
    assert_eq!(cal, 5);
    let site = &manifest.site;
    let frame = EnuFrame::new(Geodetic {
        lat_deg: site.origin_lat_deg,
        lon_deg: site.origin_lon_deg,
        alt_m: site.origin_alt_m,
    });
    let truth_cal = CalibrationFile::from_toml(
        &std::fs::read_to_string(dir.join("truth/calibration.toml")).expect("calibration"),
        "truth/calibration.toml",
    )
    .expect("calibration toml");
    assert_eq!(truth_cal.radar, cfg.true_calibration);

    let (mut radar_err, mut lidar_err) = (Vec::new(), Vec::new());
    let (mut radar_opp, mut lidar_opp) =
        (Vec::<OpportunityRow>::new(), Vec::<OpportunityRow>::new());
    let (mut fp, mut fp_low) = (0usize, 0usize);
    for run in &manifest.runs {
        let data = load_run(&dir, run, Mode::Strict).expect("run reads back strictly");
        let truth_dir = dir.join("truth").join(&run.name);
        // Radar: WGS84 → ENU → true θ, against the labelled reflection point.
        let labels: Vec<RadarLabel> = read_plain(&truth_dir.join("radar_labels.csv"));
        let radar: &[RadarObject] = data.radar.as_deref().expect("radar recorded");
        assert_eq!(labels.len(), radar.len());
        for (o, l) in radar.iter().zip(&labels) {
            if l.vehicle_id == 0 {
                continue;
            }
            let enu = frame.to_enu(Geodetic {
                lat_deg: o.lat_deg,
                lon_deg: o.lon_deg,
                alt_m: site.origin_alt_m - 6.0,
            });
            let (t, e, n) = truth_cal.radar.apply(o.t_radar_ns, enu[0], enu[1]);
            assert_eq!(t, l.t_ns, "clock offset recovers the scan time");
            radar_err.push((e - l.ref_east_m, n - l.ref_north_m));
        }
        // LiDAR: body → ENU with the true CV pose, against the labelled centre.
        let labels: Vec<LidarLabel> = read_plain(&truth_dir.join("lidar_labels.csv"));
        let lidar: &[LidarDetection] = &data.lidar;
        assert_eq!(labels.len(), lidar.len());
        let truth: Vec<TruthRow> = read_plain(&truth_dir.join("vehicles.csv"));
        let cv_at: BTreeMap<i64, TruthRow> = truth
            .iter()
            .filter(|r| r.role == 2)
            .map(|r| (r.t_ns, *r))
            .collect();
        for (d, l) in lidar.iter().zip(&labels) {
            if l.vehicle_id == 0 {
                fp += 1;
                fp_low += usize::from(d.confidence < 0.2);
                continue;
            }
            let cv = cv_at[&d.t_ns];
            let pose = Pose2 {
                t_ns: d.t_ns,
                east_m: cv.east_m,
                north_m: cv.north_m,
                yaw_rad: cv.heading_rad,
            };
            let (e, n) = body_to_enu(&pose, d.x_m, d.y_m);
            // Unit line of sight from the vehicle to the CV, along which the centre bias lies.
            let (ux, uy) = (cv.east_m - l.true_east_m, cv.north_m - l.true_north_m);
            let r = ux.hypot(uy);
            lidar_err.push((e - l.true_east_m, n - l.true_north_m, ux / r, uy / r));
        }
        radar_opp.extend(read_plain::<OpportunityRow>(
            &truth_dir.join("radar_opportunities.csv"),
        ));
        lidar_opp.extend(read_plain::<OpportunityRow>(
            &truth_dir.join("lidar_opportunities.csv"),
        ));
    }

    within(
        sigma(&radar_err),
        cfg.radar.sigma_m,
        "radar position noise σ [m]",
    );
    // LiDAR: the mean error along the line of sight is the centre bias; without it, the noise σ.
    let n_l = lidar_err.len() as f64;
    let bias = lidar_err
        .iter()
        .map(|(ex, ey, ux, uy)| ex * ux + ey * uy)
        .sum::<f64>()
        / n_l;
    within(bias, cfg.lidar.centre_bias_m, "LiDAR centre bias [m]");
    let unbiased: Vec<(f64, f64)> = lidar_err
        .iter()
        .map(|(ex, ey, ux, uy)| (ex - bias * ux, ey - bias * uy))
        .collect();
    within(
        sigma(&unbiased),
        cfg.lidar.sigma_m,
        "LiDAR position noise σ [m]",
    );
    for (name, opp) in [("radar", &radar_opp), ("LiDAR", &lidar_opp)] {
        let n = opp.len() as f64;
        let measured = opp.iter().map(|o| f64::from(o.detected)).sum::<f64>() / n;
        let modelled = opp.iter().map(|o| o.p_detect).sum::<f64>() / n;
        within(measured, modelled, &format!("{name} detection rate"));
        let clear: Vec<_> = opp.iter().filter(|o| o.occluded == 0).collect();
        let m = clear.iter().map(|o| f64::from(o.detected)).sum::<f64>() / clear.len() as f64;
        let p = clear.iter().map(|o| o.p_detect).sum::<f64>() / clear.len() as f64;
        within(
            m,
            p,
            &format!("{name} detection rate with a clear line of sight"),
        );
    }
    // Occlusion is real and matters: a sizeable share of radar opportunities are blocked.
    let occluded =
        radar_opp.iter().filter(|o| o.occluded == 1).count() as f64 / radar_opp.len() as f64;
    assert!(occluded > 0.1, "radar occlusion share {occluded}");
    within(
        fp_low as f64 / fp as f64,
        cfg.lidar.false_positive_low_conf_fraction,
        "share of LiDAR false positives below 0.2",
    );
    // Motion bins of the reference samples inside segments, against the paper's Table
    // "Distribution of reference samples across motion bins": 27845 / 5163 / 27815 of 60823.
    let bins = summary.motion_bins;
    let total = bins.iter().sum::<u64>() as f64;
    for (i, (name, paper)) in [
        ("stationary", 27845.0),
        ("slow", 5163.0),
        ("moving", 27815.0),
    ]
    .into_iter()
    .enumerate()
    {
        within(
            bins[i] as f64 / total,
            paper / 60823.0,
            &format!("{name} share"),
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn tree_bytes(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).expect("inside").to_path_buf();
                out.insert(rel, std::fs::read(&p).expect("file"));
            }
        }
    }
    out
}

#[test]
fn same_seed_gives_byte_identical_files_whatever_the_threads() {
    let cfg = SimConfig::default();
    let opts = SimOptions {
        runs: 3,
        calibration_runs: 1,
        seed: 42,
    };
    let (a, b) = (temp_dir("det-a"), temp_dir("det-b"));
    generate(&cfg, &a, &opts, 1, &mut |_, _| {}).expect("one thread");
    generate(&cfg, &b, &opts, 3, &mut |_, _| {}).expect("three threads");
    let (ta, tb) = (tree_bytes(&a), tree_bytes(&b));
    assert_eq!(
        ta.len(),
        3 * 9 + 3, // per run 4 CSV + 5 truth files; dataset.toml, truth/calibration.toml, truth/sim.toml
        "files: {:?}",
        ta.keys().collect::<Vec<_>>()
    );
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        assert!(v == &tb[k], "{} differs", k.display());
    }
    let c = temp_dir("det-c");
    generate(
        &cfg,
        &c,
        &SimOptions { seed: 43, ..opts },
        2,
        &mut |_, _| {},
    )
    .expect("other seed");
    let tc = tree_bytes(&c);
    let radar = PathBuf::from("run01/radar.csv");
    assert_ne!(ta[&radar], tc[&radar], "another seed, other data");
    // The options read back from the dataset (what a report's provenance records).
    assert_eq!(generated_with(&a), Some(opts));
    assert_eq!(generated_with(&c), Some(SimOptions { seed: 43, ..opts }));
    // A dataset without the file, or with another first line, is not called simulated.
    let sim = c.join(roadfuse_data::sim::SIM_FILE);
    let text = std::fs::read_to_string(&sim).expect("sim.toml");
    std::fs::write(&sim, text.replacen("seed 43", "seed 43x", 1)).expect("edit");
    assert_eq!(generated_with(&c), None);
    std::fs::remove_file(&sim).expect("remove");
    assert_eq!(generated_with(&c), None);
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}
