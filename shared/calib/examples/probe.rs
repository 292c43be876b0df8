//! Temporary probe.
#![allow(missing_docs, clippy::unwrap_used)]
use roadfuse_calib::*;
use roadfuse_data::transform::RadarCalibration;
use std::time::Instant;

fn main() {
    let dir = std::env::args().nth(1).unwrap_or("/tmp/sim15".into());
    let data = load_calibration_data(dir.as_ref(), &LoadOptions::default()).unwrap();
    let truth = RadarCalibration { dx_m: 1.8, dy_m: -1.2, yaw_rad: 1.5f64.to_radians(), dt_ns: 250_000_000 };
    for (window, temporal) in [(60_000_000, options::TemporalMatching::NearestExtrapolated), (60_000_000, options::TemporalMatching::Interpolated)] {
        let opts = CalibrationOptions { radar_face_offset_m: 2.3, window_ns: window, temporal, ..Default::default() };
        let t = Instant::now();
        for _ in 0..50 { std::hint::black_box(objective(&data, &opts, &truth)); }
        let per = t.elapsed().as_secs_f64() * 1e3 / 50.0;
        let e = evaluate(&data, &opts, &truth);
        let cap: usize = e.runs.iter().flat_map(|r| &r.segments).map(|s| s.capacity).sum(); println!("cap {cap} ratio {:.3}", e.residuals.pairs as f64 / cap as f64);
        println!("window {window}: {:.2} ms; truth J {:.4} pairs {} {:?}", per, e.objective, e.residuals.pairs, e.residuals);
        let mut line = String::new();
        for ddt in (-150..=150).step_by(10) {
            let th = RadarCalibration { dt_ns: truth.dt_ns + ddt * 1_000_000, ..truth };
            line += &format!("{ddt}:{:.4} ", objective(&data, &opts, &th));
        }
        println!("  dt {line}");
        let mut line = String::new();
        for k in -6..=6 {
            let th = RadarCalibration { dx_m: truth.dx_m + 0.1 * k as f64, ..truth };
            line += &format!("{:.1}:{:.4} ", 0.1 * k as f64, objective(&data, &opts, &th));
        }
        println!("  dx {line}");
        let mut line = String::new();
        for k in -6..=6 {
            let th = RadarCalibration { dy_m: truth.dy_m + 0.1 * k as f64, ..truth };
            line += &format!("{:.1}:{:.4} ", 0.1 * k as f64, objective(&data, &opts, &th));
        }
        println!("  dy {line}");
        let mut line = String::new();
        for k in -6..=6 {
            let th = RadarCalibration { yaw_rad: truth.yaw_rad + (0.25 * k as f64).to_radians(), ..truth };
            line += &format!("{:.2}:{:.4} ", 0.25 * k as f64, objective(&data, &opts, &th));
        }
        println!("  yaw {line}");
    }
}
