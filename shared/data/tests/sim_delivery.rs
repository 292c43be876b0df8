//! The simulator's delivery models (delay and loss per sensor, FIFO per link) and the dataset's
//! arrival times: the default draws nothing and writes today's files byte for byte; delays and
//! losses follow the configured distribution within bounds set by the sample size; they are
//! drawn from their own streams, so that without loss every sensor file stays identical; a lost
//! frame is absent from its sensor's file and labels; arrivals are FIFO and the recordings carry
//! them; an invalid arrivals file is refused with every problem; the LiDAR has its own phase.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use roadfuse_data::arrivals::ArrivalError;
use roadfuse_data::convert::SensorFrame;
use roadfuse_data::recording::{CvOptions, RecordingError, cv_frames, radar_frames};
use roadfuse_data::sim::config::{DelayMs, DeliveryModel, JitterShape, SecondRadarConfig};
use roadfuse_data::sim::{DeliveryRow, SimConfig, SimOptions, generate};

fn simulate(tag: &str, cfg: &SimConfig, opts: &SimOptions) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "roadfuse-sim-delivery-{tag}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    if let Err(e) = generate(cfg, &d, opts, 2, &mut |_, _| {}) {
        panic!("simulation failed: {e}");
    }
    d
}

const SEED_1: SimOptions = SimOptions {
    runs: 1,
    calibration_runs: 1,
    seed: 1,
};

const THREE_RUNS: SimOptions = SimOptions {
    runs: 3,
    calibration_runs: 1,
    seed: 5,
};

fn bytes(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// FNV-1a over `bytes`, continuing from `h`.
fn fnv(mut h: u64, bytes: &[u8]) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// The files of a folder (recursively), relative, sorted.
fn files(dir: &Path) -> Vec<String> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<String>) {
        let entries = std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else if let Ok(rel) = p.strip_prefix(root) {
                out.push(rel.to_string_lossy().replace('\\', "/"));
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

fn delivery(dir: &Path, run: &str, sensor: &str) -> Vec<DeliveryRow> {
    let path = dir
        .join("truth")
        .join(run)
        .join(format!("{sensor}_delivery.csv"));
    let mut r = csv::Reader::from_path(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    r.deserialize()
        .map(|row| row.unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .collect()
}

/// Distinct values of the first CSV column (a sensor file's frame times), in order.
fn frame_times(path: &Path) -> Vec<i64> {
    let text = String::from_utf8_lossy(&bytes(path)).into_owned();
    let mut out: Vec<i64> = Vec::new();
    for line in text.lines().skip(1) {
        let t: i64 = line
            .split(',')
            .next()
            .and_then(|f| f.parse().ok())
            .unwrap_or_else(|| panic!("{}: bad line {line}", path.display()));
        if out.last() != Some(&t) {
            out.push(t);
        }
    }
    out
}

fn data_rows(path: &Path) -> usize {
    String::from_utf8_lossy(&bytes(path)).lines().count() - 1
}

/// Mean and (unbiased) variance.
fn moments(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var)
}

#[test]
fn the_default_draws_nothing_and_writes_todays_files() {
    let dir = simulate("default", &SimConfig::default(), &SEED_1);
    let all = files(&dir);
    assert!(
        !all.iter()
            .any(|f| f.contains("arrivals") || f.contains("delivery")),
        "no delivery files without delivery models: {all:?}"
    );
    // The run's files hashed as written before delivery models existed (seed 1, run01): name,
    // NUL, bytes, file after file in name order.
    let mut h = FNV_START;
    for f in all
        .iter()
        .filter(|f| f.starts_with("run01/") || f.starts_with("truth/run01/"))
    {
        h = fnv(fnv(h, f.as_bytes()), &[0]);
        h = fnv(h, &bytes(&dir.join(f)));
    }
    assert_eq!(h, 0xab99_66ed_f17a_6482, "run01's files changed");
    // The configuration written to the truth keeps today's keys (its comment line names the
    // run count).
    let sim = bytes(&dir.join("truth").join("sim.toml"));
    let body = sim
        .iter()
        .position(|b| *b == b'\n')
        .map_or(&sim[..], |i| &sim[i + 1..]);
    assert_eq!(
        fnv(FNV_START, body),
        0x85f0_8d9c_a684_f110,
        "truth/sim.toml changed"
    );
    // Old datasets: every frame arrives at its stamp.
    let (radar, _) = radar_frames(&dir, "run01", Default::default(), 1).expect("radar");
    let (lidar, _) = cv_frames(&dir, "run01", &CvOptions::default(), 2).expect("lidar");
    assert!(!radar.is_empty() && !lidar.is_empty());
    assert!(
        radar
            .iter()
            .chain(&lidar)
            .all(|f| f.arrival_ns == f.stamp_ns)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn zero_tables_are_the_default_and_delays_without_loss_leave_every_sensor_file_unchanged() {
    let base = SimConfig {
        second_radar: Some(SecondRadarConfig::default()),
        ..SimConfig::default()
    };
    let plain = simulate("plain", &base, &SEED_1);
    // Explicit zero tables are the default: the same files, byte for byte.
    let zero_text = "[second_radar]\n\
                     [radar.delivery]\nloss_prob = 0.0\n\
                     [radar.delivery.delay_ms]\nmean = 0.0\njitter = 0.0\n\
                     [lidar]\nphase_ns = 0\n\
                     [lidar.delivery.delay_ms]\nshape = \"uniform\"\n";
    let zero_cfg = SimConfig::from_toml(zero_text, "zero.toml").expect("zero config");
    let zero = simulate("zero", &zero_cfg, &SEED_1);
    let all = files(&plain);
    assert_eq!(files(&zero), all);
    for f in &all {
        assert!(bytes(&plain.join(f)) == bytes(&zero.join(f)), "{f} differs");
    }
    // Delays on every sensor, no loss: the delays come from their own streams, so every file
    // of the dataset without delays is unchanged; the arrivals and deliveries are added.
    let mut delayed = base.clone();
    let delay = |mean: f64, jitter: f64| DeliveryModel {
        delay_ms: DelayMs {
            mean,
            jitter,
            ..DelayMs::default()
        },
        loss_prob: 0.0,
    };
    delayed.radar.delivery = delay(30.0, 5.0);
    delayed.lidar.delivery = DeliveryModel::v2x(150.0, 0.0);
    if let Some(r2) = &mut delayed.second_radar {
        r2.model.delivery = delay(20.0, 2.0);
    }
    let late = simulate("late", &delayed, &SEED_1);
    let late_files = files(&late);
    for f in &all {
        if f == "truth/sim.toml" {
            continue;
        }
        assert!(bytes(&plain.join(f)) == bytes(&late.join(f)), "{f} differs");
    }
    let added: Vec<&String> = late_files.iter().filter(|f| !all.contains(f)).collect();
    assert_eq!(
        added,
        vec![
            "run01/lidar_arrivals.csv",
            "run01/radar2_arrivals.csv",
            "run01/radar_arrivals.csv",
            "truth/run01/lidar_delivery.csv",
            "truth/run01/radar2_delivery.csv",
            "truth/run01/radar_delivery.csv",
        ]
    );
    for d in [&plain, &zero, &late] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// LiDAR over V2X: uniform 150 ± 100 ms (never clamped), 5 % loss; radar: normal 30 ms, σ 5 ms,
/// 2 % loss.
fn lossy() -> SimConfig {
    let mut cfg = SimConfig::default();
    cfg.lidar.delivery = DeliveryModel {
        delay_ms: DelayMs {
            mean: 150.0,
            jitter: 100.0,
            shape: JitterShape::Uniform,
            min: 0.0,
            max: None,
        },
        loss_prob: 0.05,
    };
    cfg.radar.delivery = DeliveryModel {
        delay_ms: DelayMs {
            mean: 30.0,
            jitter: 5.0,
            shape: JitterShape::Normal,
            min: 0.0,
            max: Some(1000.0),
        },
        loss_prob: 0.02,
    };
    cfg
}

#[test]
fn delays_and_losses_follow_the_configured_distribution() {
    let dir = simulate("stats", &lossy(), &THREE_RUNS);
    let all = |sensor: &str| -> Vec<DeliveryRow> {
        (1..=3)
            .flat_map(|i| delivery(&dir, &format!("run{i:02}"), sensor))
            .collect()
    };
    // Bounds: 5 standard errors of the statistic for the sample size.
    let check = |sensor: &str, mean_ms: f64, var_ms2: f64, fourth_ms4: f64, loss: f64| {
        let rows = all(sensor);
        let n = rows.len() as f64;
        assert!(n > 1000.0, "{sensor}: {n} frames");
        let d: Vec<f64> = rows.iter().map(|r| r.delay_ns as f64 * 1e-6).collect();
        let (m, v) = moments(&d);
        let se_mean = (var_ms2 / n).sqrt();
        assert!((m - mean_ms).abs() < 5.0 * se_mean, "{sensor}: mean {m} ms");
        // Var(s²) ≈ (μ₄ − σ⁴)/n.
        let se_var = ((fourth_ms4 - var_ms2 * var_ms2) / n).sqrt();
        assert!(
            (v - var_ms2).abs() < 5.0 * se_var,
            "{sensor}: variance {v} ms²"
        );
        let lost = rows.iter().filter(|r| r.lost == 1).count() as f64;
        let se_loss = (loss * (1.0 - loss) / n).sqrt();
        assert!(
            (lost / n - loss).abs() < 5.0 * se_loss,
            "{sensor}: loss {lost} of {n}"
        );
        d
    };
    // Uniform of half-width a = 100: σ² = a²/3, μ₄ = a⁴/5.
    let a: f64 = 100.0;
    let lidar = check("lidar", 150.0, a * a / 3.0, a.powi(4) / 5.0, 0.05);
    assert!(
        lidar.iter().all(|d| (50.0..=250.0).contains(d)),
        "uniform delays stay in 150 ± 100 ms"
    );
    // Normal: μ₄ = 3σ⁴.
    let s2: f64 = 25.0;
    check("radar", 30.0, s2, 3.0 * s2 * s2, 0.02);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lost_frames_are_absent_arrivals_are_fifo_and_the_recordings_carry_them() {
    let dir = simulate("lossy", &lossy(), &SEED_1);
    let run = dir.join("run01");
    let truth = dir.join("truth").join("run01");

    // LiDAR: its file has exactly the delivered frames with rows; labels stay row-aligned.
    let rows = delivery(&dir, "run01", "lidar");
    assert!(rows.iter().any(|r| r.lost == 1), "some frames are lost");
    let delivered: Vec<i64> = rows
        .iter()
        .filter(|r| r.lost == 0 && r.rows > 0)
        .map(|r| r.t_ns)
        .collect();
    let lost: BTreeSet<i64> = rows
        .iter()
        .filter(|r| r.lost == 1)
        .map(|r| r.t_ns)
        .collect();
    assert_eq!(frame_times(&run.join("lidar.csv")), delivered);
    assert_eq!(
        data_rows(&run.join("lidar.csv")),
        data_rows(&truth.join("lidar_labels.csv"))
    );
    assert!(
        frame_times(&truth.join("lidar_opportunities.csv"))
            .iter()
            .all(|t| !lost.contains(t))
    );
    // FIFO: arrival = max(stamp + delay, previous arrival) over the delivered frames.
    let mut prev = i64::MIN;
    let mut want = Vec::new();
    let mut held_back = 0;
    for r in rows.iter().filter(|r| r.lost == 0) {
        let a = (r.t_ns + r.delay_ns).max(prev);
        held_back += usize::from(a > r.t_ns + r.delay_ns);
        assert_eq!(r.arrival_ns, a, "frame {}", r.t_ns);
        prev = a;
        if r.rows > 0 {
            want.push((r.t_ns, a));
        }
    }
    assert!(
        held_back > 0,
        "uniform jitter of ±100 ms at 10 Hz holds frames back"
    );
    let (lidar, _) = cv_frames(&dir, "run01", &CvOptions::default(), 2).expect("lidar");
    let got: Vec<(i64, i64)> = lidar.iter().map(|f| (f.stamp_ns, f.arrival_ns)).collect();
    assert_eq!(got, want);

    // Radar: keyed by its own clock; with the true θ its stamps are the true scan times.
    let rows = delivery(&dir, "run01", "radar");
    let theta = SimConfig::default().true_calibration;
    let want: Vec<(i64, i64)> = rows
        .iter()
        .filter(|r| r.lost == 0 && r.rows > 0)
        .map(|r| (r.t_ns, r.arrival_ns))
        .collect();
    let (radar, _) = radar_frames(&dir, "run01", theta, 1).expect("radar");
    let got: Vec<(i64, i64)> = radar.iter().map(|f| (f.stamp_ns, f.arrival_ns)).collect();
    assert_eq!(got, want);
    // A wrong clock offset puts some stamps after their arrivals: those frames arrive at their
    // stamps, and arrivals stay in order.
    let mut skewed = theta;
    skewed.dt_ns += 40_000_000;
    let (radar, _) = radar_frames(&dir, "run01", skewed, 1).expect("radar");
    assert!(radar.iter().any(|f| f.arrival_ns == f.stamp_ns));
    assert!(radar.iter().all(|f| f.arrival_ns >= f.stamp_ns));
    assert!(radar.windows(2).all(|w| w[0].arrival_ns <= w[1].arrival_ns));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_invalid_arrivals_file_is_refused_with_every_problem() {
    let dir = simulate("invalid", &lossy(), &SEED_1);
    let path = dir.join("run01").join("lidar_arrivals.csv");
    let text = String::from_utf8_lossy(&bytes(&path)).into_owned();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let field = |line: &str, i: usize| -> i64 {
        line.split(',')
            .nth(i)
            .and_then(|f| f.parse().ok())
            .unwrap_or_else(|| panic!("bad line {line}"))
    };
    // Line 2: an arrival before its stamp; lines 5 and 6 swapped (unsorted); line 8 names a
    // frame the LiDAR file does not have.
    let t2 = field(&lines[1], 0);
    lines[1] = format!("{t2},{}", t2 - 1);
    let (t5, t6) = (field(&lines[4], 0), field(&lines[5], 0));
    lines.swap(4, 5);
    let t8 = field(&lines[7], 0);
    lines[7] = format!("{},{}", t8 + 1, field(&lines[7], 1));
    std::fs::write(&path, lines.join("\n") + "\n").expect("write");
    let err = cv_frames(&dir, "run01", &CvOptions::default(), 2).expect_err("refused");
    let RecordingError::Arrivals(ArrivalError::Invalid { path: p, problems }) = &err else {
        panic!("{err:?}");
    };
    assert!(p.ends_with("lidar_arrivals.csv"), "{p}");
    assert_eq!(
        problems,
        &vec![
            format!(
                "line 2: field `arrival_ns`: {} is before the frame's stamp {t2}",
                t2 - 1
            ),
            format!(
                "line 6: field `frame_t_ns`: {t5} is not after the previous row's {t6} (one row \
                 per frame, in frame order)"
            ),
            format!(
                "line 8: field `frame_t_ns`: run01/lidar.csv has no frame at {}",
                t8 + 1
            ),
            // The swapped-out frame and the renamed one have no row.
            format!(
                "2 frame(s) of run01/lidar.csv have no row (the first at {t5}); a lost frame is \
                 absent from both files"
            ),
        ]
    );
    let message = err.to_string();
    assert!(
        message.contains("lidar_arrivals.csv") && message.contains("4 problem(s)"),
        "{message}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_lidar_has_its_own_phase_out_of_step_with_the_radar() {
    let period = 100_000_000;
    let cfg = SimConfig::default();
    assert_ne!(cfg.lidar.phase_ns % period, cfg.radar.phase_ns % period);
    let mut shifted = cfg.clone();
    shifted.lidar.phase_ns = 20_000_000;
    let dir = simulate("phase", &shifted, &SEED_1);
    let (lidar, _) = cv_frames(&dir, "run01", &CvOptions::default(), 2).expect("lidar");
    let (radar, _) = radar_frames(&dir, "run01", cfg.true_calibration, 1).expect("radar");
    let phases = |frames: &[SensorFrame]| -> BTreeSet<i64> {
        frames
            .iter()
            .map(|f| f.stamp_ns.rem_euclid(period))
            .collect()
    };
    assert_eq!(phases(&lidar), BTreeSet::from([20_000_000]));
    assert_eq!(phases(&radar), BTreeSet::from([40_000_000]));
    // The ground truth is sampled at the LiDAR frames.
    let truth = frame_times(&dir.join("truth").join("run01").join("vehicles.csv"));
    assert!(truth.iter().all(|t| t.rem_euclid(period) == 20_000_000));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_delivery_problem_of_a_configuration_is_listed() {
    let text = "[radar.delivery]\nloss_prob = 1.0\n\
                [radar.delivery.delay_ms]\nmean = -1.0\n\
                [lidar]\nphase_ns = 5\n\
                [lidar.delivery.delay_ms]\nmin = 50.0\nmax = 20.0\njitter = nan\n\
                [second_radar.model.delivery]\nloss_prob = -0.1\n";
    let err = SimConfig::from_toml(text, "bad.toml").expect_err("invalid");
    for key in [
        "radar.delivery.loss_prob",
        "radar.delivery.delay_ms.mean",
        "lidar.phase_ns",
        "lidar.delivery.delay_ms.max",
        "lidar.delivery.delay_ms.jitter",
        "second_radar.model.delivery.loss_prob",
    ] {
        assert!(err.contains(&format!("{key}:")), "{key} missing from {err}");
    }
    assert!(err.contains("6 problem(s)"), "{err}");
    let unknown = SimConfig::from_toml("[lidar.delivery]\nloss = 0.1\n", "typo.toml");
    assert!(unknown.is_err_and(|e| e.contains("loss")));
}

#[test]
fn the_v2x_convenience_model_is_documented_and_bounded() {
    let m = DeliveryModel::v2x(200.0, DeliveryModel::V2X_LOSS_PROB);
    assert_eq!(m.loss_prob, 0.01);
    assert_eq!(m.delay_ms.shape, JitterShape::Normal);
    assert_eq!(
        (m.delay_ms.jitter, m.delay_ms.min, m.delay_ms.max),
        (50.0, 100.0, Some(400.0))
    );
    // Clamped to [mean/2, 2·mean].
    assert_eq!(m.delay_ns(-10.0), 100_000_000);
    assert_eq!(m.delay_ns(10.0), 400_000_000);
    assert_eq!(m.delay_ns(1.0), 250_000_000);
    assert!(!m.is_none());
    assert!(DeliveryModel::default().is_none());
}

#[test]
fn the_documented_delivery_example_parses() {
    let text = "[lidar.delivery]\nloss_prob = 0.01\n\
                delay_ms = { mean = 150.0, jitter = 50.0, shape = \"normal\", min = 50.0, max = 300.0 }\n\
                [radar.delivery]\ndelay_ms = { mean = 30.0, jitter = 5.0 }\n";
    let cfg = SimConfig::from_toml(text, "docs").expect("the docs' example");
    assert_eq!(cfg.lidar.delivery.delay_ms.max, Some(300.0));
    assert_eq!(cfg.radar.delivery.delay_ms.shape, JitterShape::Normal);
    assert_eq!(cfg.radar.delivery.loss_prob, 0.0);
    // truth/sim.toml of a delayed dataset reads back as the same configuration.
    let written = toml::to_string(&cfg).expect("serialise");
    assert_eq!(
        SimConfig::from_toml(&written, "sim.toml").expect("read back"),
        cfg
    );
}
