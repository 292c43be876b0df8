//! The calibration objective on hand-built scenes, where every residual is known: exact pairs
//! score only the prior, the objective grows away from the true θ, the gate drops far pairs,
//! RMSE₉₀ trims the largest 10 %, the temporal matching resolves Δt between scans, and the
//! per-run averaging of eq. calibration_objective.

use roadfuse_calib::options::TemporalMatching;
use roadfuse_calib::{
    CalibError, CalibrationData, CalibrationOptions, Progress, RunFrames, calibrate, evaluate,
    objective,
};
use roadfuse_data::convert::SensorFrame;
use roadfuse_data::manifest::{Segment, SegmentKind};
use roadfuse_data::transform::RadarCalibration;
use roadfuse_wire::Detection;

const TRUTH: RadarCalibration = RadarCalibration {
    dx_m: 1.8,
    dy_m: -1.2,
    yaw_rad: 0.026_179_938_779_914_945, // 1.5°
    dt_ns: 250_000_000,
};

/// A vehicle moving at constant velocity (ENU, true frame).
#[derive(Clone, Copy)]
struct Vehicle {
    x0_m: f64,
    y0_m: f64,
    vx_mps: f64,
    vy_mps: f64,
}

impl Vehicle {
    fn at(&self, t_ns: i64) -> (f64, f64) {
        let t = t_ns as f64 * 1e-9;
        (self.x0_m + self.vx_mps * t, self.y0_m + self.vy_mps * t)
    }
}

fn vehicles() -> Vec<Vehicle> {
    // Spread over ±80 m so that the rotation is observable, all moving, in different
    // directions, so that Δt is; never closer than the gate to each other. (A stationary
    // vehicle would match perfectly at any Δt: with exact data, a Δt that gates out every
    // moving vehicle would then score as well as the truth.)
    let mut out = Vec::new();
    for i in 0..8 {
        let a = f64::from(i) * 0.785;
        let r = 15.0 + 9.0 * f64::from(i);
        let speed = 6.0 + f64::from(i);
        out.push(Vehicle {
            x0_m: r * a.cos() - 40.0,
            y0_m: r * a.sin(),
            vx_mps: speed * (a + 1.3).cos(),
            vy_mps: speed * (a + 1.3).sin(),
        });
    }
    out
}

/// Radar scans every 100 ms at phase 40 ms on the true time base, reported on the radar clock
/// in the radar frame (`truth.invert`); LiDAR frames every 100 ms at the true positions. One
/// depart segment over `[0, duration)`.
fn scene(truth: RadarCalibration, duration_s: i64, name: &str) -> RunFrames {
    let vs = vehicles();
    let mut radar = Vec::new();
    let mut lidar = Vec::new();
    for k in 0..duration_s * 10 {
        let t_ns = k * 100_000_000;
        lidar.push(SensorFrame {
            sensor_id: 1,
            stamp_ns: t_ns,
            arrival_ns: t_ns,
            detections: vs
                .iter()
                .map(|v| {
                    let (x, y) = v.at(t_ns);
                    Detection::at(x, y)
                })
                .collect(),
        });
        let t_scan = t_ns + 40_000_000;
        let mut dets = Vec::new();
        for (id, v) in vs.iter().enumerate() {
            let (x, y) = v.at(t_scan);
            let (t_radar, xr, yr) = truth.invert(t_scan, x, y);
            let speed = v.vx_mps.hypot(v.vy_mps);
            let heading = v.vy_mps.atan2(v.vx_mps) - truth.yaw_rad;
            dets.push(
                Detection::at(xr, yr)
                    .with_motion(speed, heading)
                    .with_object_id(id as u32 + 1),
            );
            let _ = t_radar;
        }
        let (t_radar, _, _) = truth.invert(t_scan, 0.0, 0.0);
        radar.push(SensorFrame {
            sensor_id: 0,
            stamp_ns: t_radar,
            arrival_ns: t_radar,
            detections: dets,
        });
    }
    RunFrames {
        name: name.to_owned(),
        radar,
        lidar,
        segments: vec![Segment {
            kind: SegmentKind::Depart,
            start_ns: 1_000_000_000,
            end_ns: (duration_s - 1) * 1_000_000_000,
        }],
    }
}

fn data(runs: Vec<RunFrames>) -> CalibrationData {
    match CalibrationData::from_frames(runs) {
        Ok(d) => d,
        Err(e) => panic!("hand-built data refused: {e}"),
    }
}

/// Options for exact hand-built points: no face offset.
fn exact_opts() -> CalibrationOptions {
    CalibrationOptions {
        radar_face_offset_m: Some(0.0),
        ..CalibrationOptions::default()
    }
}

#[test]
fn exact_pairs_score_only_the_prior_at_the_true_theta() {
    let d = data(vec![scene(TRUTH, 12, "r1")]);
    let opts = exact_opts();
    let e = evaluate(&d, &opts, &TRUTH);
    let prior = opts.prior.value(&TRUTH);
    assert!(prior > 0.0 && prior < 0.01, "prior {prior}");
    assert!(
        (e.objective - prior).abs() < 1e-6,
        "J {} prior {prior}",
        e.objective
    );
    assert!((objective(&d, &opts, &TRUTH) - e.objective).abs() < 1e-12);
    // Every LiDAR frame in the segment has all 8 vehicles associated.
    let seg = &e.runs[0].segments[0];
    assert_eq!(seg.frames, 100);
    assert_eq!(seg.residuals.pairs, 800);
    assert!(seg.residuals.rmse_m < 1e-6 && seg.residuals.p90_m < 1e-6);
    assert_eq!(seg.short, 0.0);
    // Identity is far worse.
    assert!(objective(&d, &opts, &RadarCalibration::default()) > e.objective + 0.5);
}

#[test]
fn the_objective_rises_away_from_the_true_theta() {
    for mode in [
        TemporalMatching::NearestExtrapolated,
        TemporalMatching::Interpolated,
    ] {
        let d = data(vec![scene(TRUTH, 12, "r1")]);
        let opts = CalibrationOptions {
            temporal: mode,
            ..exact_opts()
        };
        let j0 = objective(&d, &opts, &TRUTH);
        let moves = [
            RadarCalibration {
                dx_m: TRUTH.dx_m + 0.3,
                ..TRUTH
            },
            RadarCalibration {
                dx_m: TRUTH.dx_m - 0.3,
                ..TRUTH
            },
            RadarCalibration {
                dy_m: TRUTH.dy_m + 0.3,
                ..TRUTH
            },
            RadarCalibration {
                dy_m: TRUTH.dy_m - 0.3,
                ..TRUTH
            },
            RadarCalibration {
                yaw_rad: TRUTH.yaw_rad + 0.3_f64.to_radians(),
                ..TRUTH
            },
            RadarCalibration {
                yaw_rad: TRUTH.yaw_rad - 0.3_f64.to_radians(),
                ..TRUTH
            },
            // Δt finer than the 100 ms scan period.
            RadarCalibration {
                dt_ns: TRUTH.dt_ns + 20_000_000,
                ..TRUTH
            },
            RadarCalibration {
                dt_ns: TRUTH.dt_ns - 20_000_000,
                ..TRUTH
            },
        ];
        let mut last = Vec::new();
        for m in moves {
            let j = objective(&d, &opts, &m);
            assert!(j > j0 + 0.02, "{mode:?}: J {j} at {m:?} vs {j0}");
            last.push(j);
        }
        // Further is worse still.
        let far = RadarCalibration {
            dx_m: TRUTH.dx_m + 1.0,
            ..TRUTH
        };
        assert!(objective(&d, &opts, &far) > last[0], "{mode:?}");
    }
}

/// One pair per LiDAR frame with a chosen residual: a single static vehicle seen by the radar
/// at the true θ = identity, and by the LiDAR `offsets[k]` metres east of it in frame k. Each
/// LiDAR frame also has a far detection 30 m west that nothing matches, so that the radar
/// object always lies inside the frame's bounding box (capacity 1 per frame).
fn offset_run(offsets: &[f64]) -> RunFrames {
    let mut radar = Vec::new();
    let mut lidar = Vec::new();
    for (k, off) in offsets.iter().enumerate() {
        let t = k as i64 * 100_000_000;
        radar.push(SensorFrame {
            sensor_id: 0,
            stamp_ns: t,
            arrival_ns: t,
            detections: vec![Detection::at(10.0, 5.0).with_object_id(7)],
        });
        lidar.push(SensorFrame {
            sensor_id: 1,
            stamp_ns: t,
            arrival_ns: t,
            detections: vec![Detection::at(10.0 + off, 5.0), Detection::at(-20.0, 5.0)],
        });
    }
    RunFrames {
        name: "offsets".to_owned(),
        radar,
        lidar,
        segments: vec![Segment {
            kind: SegmentKind::Approach,
            start_ns: 0,
            end_ns: offsets.len() as i64 * 100_000_000,
        }],
    }
}

fn no_prior_no_short() -> CalibrationOptions {
    let mut o = exact_opts();
    o.prior.weight_m = 0.0;
    o.short.weight_m = 0.0;
    o
}

#[test]
fn the_gate_drops_pairs_further_apart() {
    // Residuals 1, 2, 3, 3.99 are kept; 4.01 and 6 are beyond the 4 m gate.
    let d = data(vec![offset_run(&[1.0, 2.0, 3.0, 3.99, 4.01, 6.0])]);
    let opts = no_prior_no_short();
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    let seg = &e.runs[0].segments[0];
    assert_eq!(seg.frames, 6);
    assert_eq!(seg.residuals.pairs, 4);
    assert!(
        (seg.residuals.p90_m - (3.0 + 0.7 * 0.99)).abs() < 1e-9,
        "{:?}",
        seg.residuals
    );
    // A wider gate keeps them all.
    let wide = CalibrationOptions {
        gate_m: 6.5,
        ..opts.clone()
    };
    assert_eq!(
        evaluate(&d, &wide, &RadarCalibration::default())
            .residuals
            .pairs,
        6
    );
    // A segment whose pairs are all gated out scores the gate in every statistic plus the full
    // shortage penalty.
    let none = data(vec![offset_run(&[5.0; 12])]);
    let with_short = exact_opts();
    let j = evaluate(&none, &with_short, &RadarCalibration::default());
    let want = 4.0 * (1.0 + 0.10 + 0.05) + with_short.short.weight_m;
    assert!(
        (j.objective - want).abs() < 1e-12,
        "{} vs {want}",
        j.objective
    );
}

#[test]
fn rmse90_trims_the_largest_ten_percent() {
    // 20 residuals 0.1, 0.2, ..., 1.9 and one 3.9 and one 3.95: the two largest are removed.
    let mut offs: Vec<f64> = (1..=18).map(|k| f64::from(k) * 0.1).collect();
    offs.extend([3.9, 3.95]);
    let d = data(vec![offset_run(&offs)]);
    let opts = no_prior_no_short();
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    let s = e.runs[0].segments[0].residuals;
    assert_eq!(s.pairs, 20);
    let kept: Vec<f64> = (1..=18).map(|k| f64::from(k) * 0.1).collect();
    let want = (kept.iter().map(|v| v * v).sum::<f64>() / 18.0).sqrt();
    assert!(
        (s.rmse_trimmed_m - want).abs() < 1e-9,
        "{} vs {want}",
        s.rmse_trimmed_m
    );
    assert!(s.rmse_m > s.rmse_trimmed_m + 0.3);
    // J_s = RMSE₉₀ + 0.10 median + 0.05 P₉₀ (eq. segment_calibration_objective).
    let j = want + 0.10 * s.median_m + 0.05 * s.p90_m;
    assert!((e.objective - j).abs() < 1e-9);
    assert!((s.median_m - 1.05).abs() < 1e-9);
}

#[test]
fn the_shortage_penalty_grows_as_pairs_vanish() {
    // 20 frames, each with one radar object inside the LiDAR bounding box (capacity 20);
    // 10 pairs inside the gate.
    let mut offs = vec![0.5; 10];
    offs.extend([4.5; 10]);
    let d = data(vec![offset_run(&offs)]);
    let mut opts = exact_opts();
    opts.prior.weight_m = 0.0;
    opts.short.min_pairs = 0;
    opts.short.min_fraction = 1.0;
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    let seg = &e.runs[0].segments[0];
    assert_eq!((seg.capacity, seg.residuals.pairs), (20, 10));
    // n = 10 of n_min = 20: (1 − 1/2)² · weight.
    assert!(
        (seg.short - 0.25 * opts.short.weight_m).abs() < 1e-12,
        "{}",
        seg.short
    );
    opts.short.min_fraction = 0.5;
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    assert_eq!(e.runs[0].segments[0].short, 0.0);
    // min_pairs raises the floor, but never above the capacity.
    opts.short.min_pairs = 15;
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    let want = (1.0 - 10.0 / 15.0_f64).powi(2);
    assert!((e.runs[0].segments[0].short - want).abs() < 1e-12);
    opts.short.min_pairs = 1000;
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    assert!((e.runs[0].segments[0].short - 0.25).abs() < 1e-12);
}

#[test]
fn runs_are_averaged_not_pooled() {
    // A long exact run and a short run with 1 m residuals: the joint objective is the mean of
    // the two run objectives, whatever their sample counts (eq. calibration_objective).
    let exact = offset_run(&[0.0; 200]);
    let mut off = offset_run(&[1.0; 20]);
    off.name = "short".to_owned();
    let d = data(vec![exact, off]);
    let opts = no_prior_no_short();
    let e = evaluate(&d, &opts, &RadarCalibration::default());
    assert_eq!(e.runs.len(), 2);
    assert!(e.runs[0].objective.abs() < 1e-12);
    assert!((e.runs[1].objective - 1.15).abs() < 1e-12);
    assert!((e.objective - 0.575).abs() < 1e-12, "{}", e.objective);
}

#[test]
fn frames_outside_segments_do_not_count() {
    let mut run = offset_run(&[0.0, 0.0, 0.0, 0.0, 3.0, 3.0]);
    run.segments = vec![Segment {
        kind: SegmentKind::Approach,
        start_ns: 0,
        end_ns: 400_000_000,
    }];
    let d = data(vec![run]);
    let e = evaluate(&d, &no_prior_no_short(), &RadarCalibration::default());
    assert_eq!(e.runs[0].segments[0].frames, 4);
    assert!(e.objective.abs() < 1e-12);
    assert_eq!(d.summary()[0].lidar_frames, 4);
}

#[test]
fn the_temporal_window_limits_single_scan_objects() {
    // A radar object seen in a single scan only (id 0 never links): it is used when the LiDAR
    // time is within the window of the scan, and not beyond.
    let mut run = offset_run(&[0.0]);
    run.radar[0].detections[0].object_id = 0;
    run.segments[0].end_ns = 1;
    let d = data(vec![run]);
    let opts = no_prior_no_short();
    let at = |dt_ms: i64| {
        let th = RadarCalibration {
            dt_ns: dt_ms * 1_000_000,
            ..RadarCalibration::default()
        };
        evaluate(&d, &opts, &th).residuals.pairs
    };
    assert_eq!(at(0), 1);
    assert_eq!(at(60), 1);
    assert_eq!(at(-60), 1);
    assert_eq!(at(61), 0);
    assert_eq!(at(-61), 0);
}

#[test]
fn bad_frames_are_refused_with_the_run_named() {
    let mut run = offset_run(&[0.0, 0.0]);
    run.name = "run07".to_owned();
    run.segments[0] = Segment {
        kind: SegmentKind::Depart,
        start_ns: 5,
        end_ns: 5,
    };
    let err = CalibrationData::from_frames(vec![run]).err();
    assert!(
        matches!(&err, Some(CalibError::Run { run, .. }) if run == "run07"),
        "{err:?}"
    );
    // A run with LiDAR frames outside its segment only is skipped; none left is an error.
    let mut outside = offset_run(&[0.0, 0.0]);
    outside.segments[0].start_ns = 10_000_000_000;
    outside.segments[0].end_ns = 11_000_000_000;
    let err = CalibrationData::from_frames(vec![outside.clone()]).err();
    assert!(
        matches!(&err, Some(CalibError::NoUsableRuns { reasons, .. }) if reasons.len() == 1),
        "{err:?}"
    );
    let ok = CalibrationData::from_frames(vec![outside, offset_run(&[0.0])]);
    assert!(ok.as_ref().is_ok_and(|d| d.skipped().len() == 1), "{ok:?}");
    // Non-finite detections are dropped, not trusted.
    let mut nan = offset_run(&[0.0, 0.0]);
    nan.lidar[0].detections[0].x_m = f64::NAN;
    nan.radar[1].detections[0].y_m = f64::INFINITY;
    let d = data(vec![nan]);
    assert!(objective(&d, &no_prior_no_short(), &RadarCalibration::default()).is_finite());
}

#[test]
fn options_validation_lists_every_problem() {
    let mut o = CalibrationOptions::default();
    assert_eq!(o.validate(), Ok(()));
    o.gate_m = -1.0;
    o.frame_stride = 0;
    o.bounds.dx_m = [3.0, -3.0];
    o.bounds.dt_ns = [0, 0];
    o.residuals.trim_fraction = 1.0;
    o.de.population = 1;
    o.powell.xtol = 0.0;
    let Err(errors) = o.validate() else {
        panic!("bad options accepted")
    };
    for key in [
        "gate_m",
        "frame_stride",
        "bounds.dx_m",
        "bounds.dt_ns",
        "residuals.trim_fraction",
        "de.population",
        "powell.xtol",
    ] {
        assert!(
            errors.iter().any(|e| e.starts_with(key)),
            "{key} missing: {errors:?}"
        );
    }
    assert_eq!(errors.len(), 7, "{errors:?}");
    let Some(d) = CalibrationData::from_frames(vec![offset_run(&[0.0])]).ok() else {
        panic!("refused")
    };
    let err = calibrate(&d, &o, &|_| {}, &|| false).err();
    assert!(matches!(err, Some(CalibError::Options(e)) if e.len() == 7));
}

/// Options small enough for a quick search. The box is narrower than the default Ω: with
/// exact, sparse hand-built data (8 vehicles) the landscape outside the truth's basin is a
/// plateau with chance alignments; the global search over the full Ω is exercised on simulated
/// data in `tests/recovery.rs`.
fn quick_opts() -> CalibrationOptions {
    let mut o = exact_opts();
    o.bounds.dx_m = [-1.0, 4.0];
    o.bounds.dy_m = [-3.5, 1.5];
    o.bounds.yaw_deg = [-1.0, 4.0];
    o.bounds.dt_ns = [100_000_000, 400_000_000];
    o.de.population = 24;
    o.de.generations = 60;
    o.threads = 2;
    o
}

#[test]
fn calibrate_recovers_theta_on_an_exact_scene() {
    let d = data(vec![scene(TRUTH, 10, "a"), scene(TRUTH, 8, "b")]);
    let opts = quick_opts();
    let reports = std::cell::RefCell::new(Vec::new());
    let r = match calibrate(&d, &opts, &|p| reports.borrow_mut().push(p), &|| false) {
        Ok(r) => r,
        Err(e) => panic!("calibrate failed: {e}"),
    };
    let th = r.theta;
    assert!((th.dx_m - TRUTH.dx_m).abs() < 0.02, "{th:?}");
    assert!((th.dy_m - TRUTH.dy_m).abs() < 0.02, "{th:?}");
    assert!(
        (th.yaw_rad - TRUTH.yaw_rad).abs() < 0.02_f64.to_radians(),
        "{th:?}"
    );
    assert!((th.dt_ns - TRUTH.dt_ns).abs() < 2_000_000, "{th:?}");
    assert!(!r.interrupted);
    assert!(r.objective <= r.de_objective + 1e-12);
    assert!(r.powell_objective.is_some());
    assert_eq!(r.evaluation.runs.len(), 2);
    assert!(r.evaluations >= 24 * (r.de_generations as u64 + 1));
    let reports = reports.into_inner();
    assert!(matches!(reports.first(), Some(Progress::De(g)) if g.generation == 0));
    assert!(reports.iter().any(|p| matches!(p, Progress::Powell(_))));
    // Deterministic, whatever the thread count.
    let one = CalibrationOptions {
        threads: 1,
        ..opts.clone()
    };
    let again = calibrate(&d, &one, &|_| {}, &|| false).ok();
    assert_eq!(
        again.map(|a| (a.theta, a.evaluations)),
        Some((r.theta, r.evaluations))
    );
}

#[test]
fn stop_returns_the_best_so_far_marked_interrupted() {
    let d = data(vec![scene(TRUTH, 6, "a")]);
    let calls = std::cell::Cell::new(0);
    let stop = || {
        calls.set(calls.get() + 1);
        calls.get() > 2
    };
    let r = match calibrate(&d, &quick_opts(), &|_| {}, &stop) {
        Ok(r) => r,
        Err(e) => panic!("calibrate failed: {e}"),
    };
    assert!(r.interrupted);
    assert_eq!(r.de_generations, 2);
    assert_eq!(r.powell_theta, None);
    assert_eq!(r.theta, r.de_theta);
    assert!(r.objective.is_finite());
}
