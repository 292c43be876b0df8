//! Temporary probe: calibrate.
#![allow(missing_docs, clippy::unwrap_used)]
use roadfuse_calib::*;
use std::time::Instant;

fn main() {
    let dir = std::env::args().nth(1).unwrap_or("/tmp/sim15".into());
    let face: f64 = std::env::args().nth(2).map(|s| s.parse().unwrap()).unwrap_or(2.3);
    let mode = std::env::args().nth(3).unwrap_or("ne".into());
    let t0 = Instant::now();
    let data = load_calibration_data(dir.as_ref(), &LoadOptions::default()).unwrap();
    let tl = t0.elapsed().as_secs_f64();
    let mut opts = CalibrationOptions { radar_face_offset_m: face, ..Default::default() };
    if mode == "int" { opts.temporal = options::TemporalMatching::Interpolated; }
    if let Some(s) = std::env::args().nth(4) { opts.de.strategy = if s == "rand" { de::Strategy::Rand1Bin } else { de::Strategy::CurrentToBest1Bin }; }
    if let Some(s) = std::env::args().nth(5) { opts.de.seed = s.parse().unwrap(); }
    let t1 = Instant::now();
    let r = calibrate(&data, &opts, &|p| if let Progress::De(g) = p { if g.generation % 10 == 0 { eprintln!("gen {} best {:.5}", g.generation, g.best_f) } }, &|| false).unwrap();
    let tc = t1.elapsed().as_secs_f64();
    let th = r.theta;
    println!("load {tl:.2}s calibrate {tc:.2}s evals {} gens {} conv {} winner {:?} J {:.5} de {:.5} powell {:?} it {}", r.evaluations, r.de_generations, r.de_converged, r.winner, r.objective, r.de_objective, r.powell_objective, r.powell_iterations);
    println!("theta dx {:.3} dy {:.3} yaw {:.3}° dt {:.1} ms", th.dx_m, th.dy_m, th.yaw_rad.to_degrees(), th.dt_ns as f64 / 1e6);
    println!("err dx {:+.3} dy {:+.3} yaw {:+.3}° dt {:+.1} ms", th.dx_m - 1.8, th.dy_m + 1.2, th.yaw_rad.to_degrees() - 1.5, th.dt_ns as f64 / 1e6 - 250.0);
    let de = r.de_theta;
    println!("de err dx {:+.3} dy {:+.3} yaw {:+.3}° dt {:+.1} ms", de.dx_m - 1.8, de.dy_m + 1.2, de.yaw_rad.to_degrees() - 1.5, de.dt_ns as f64 / 1e6 - 250.0);
}
