//! Renders one example of every figure from synthetic data, to eyeball the house style; each
//! figure is written as PNG and SVG side by side.
//!
//! `cargo run -p roadfuse-plot --example gallery [-- OUT_DIR]` (default `/tmp/plot-examples`).

use std::path::PathBuf;

use roadfuse_plot::{
    BirdsEye, ErrorCloud, LineChart, PercentileChart, Series, birdseye, error_clouds, line_chart,
    percentile_plot,
};

/// Tiny deterministic normal generator (xorshift64* + Box–Muller), so the example needs no
/// extra dependencies.
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
        ((v >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn rmse(points: &[(f64, f64)]) -> f64 {
    (points.iter().map(|(e, n)| e * e + n * n).sum::<f64>() / points.len() as f64).sqrt()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp/plot-examples"));
    std::fs::create_dir_all(&dir)?;
    let mut noise = Noise(0x9e37_79b9_7f4a_7c15);

    // 1. Error clouds: four methods, 20 000 samples each.
    let methods = [
        ("radar only", 1.6, 0.7, 0.3),
        ("EKF", 0.8, 0.5, 0.1),
        ("SEKF", 0.6, 0.45, 0.05),
        ("AEKF", 0.5, 0.4, 0.0),
    ];
    let panels: Vec<ErrorCloud> = methods
        .iter()
        .map(|(name, sx, sy, bias)| {
            let points_m: Vec<(f64, f64)> = (0..20_000)
                .map(|_| {
                    let heavy = if noise.uniform() < 0.02 { 3.0 } else { 1.0 };
                    (
                        bias + sx * heavy * noise.normal(),
                        sy * heavy * noise.normal(),
                    )
                })
                .collect();
            ErrorCloud {
                title: format!(
                    "{name} — RMSE {:.2} m, n = {}",
                    rmse(&points_m),
                    points_m.len()
                ),
                points_m,
            }
        })
        .collect();
    error_clouds(dir.join("error_clouds.png"), &panels)?;

    // 2a. RMSE against LiDAR rate (log x).
    let rates = [10.0, 5.0, 2.0, 1.0, 0.5];
    let curves = [
        ("radar only", 2.1, 0.0),
        ("EKF", 0.9, 0.35),
        ("SEKF", 0.8, 0.25),
        ("AEKF", 0.7, 0.2),
    ];
    let chart = LineChart {
        title: "Position RMSE against LiDAR rate".into(),
        x_label: "LiDAR rate (Hz)".into(),
        y_label: "position RMSE (m)".into(),
        log_x: true,
        log_y: false,
        series: curves
            .iter()
            .map(|(name, base, slope)| Series {
                name: (*name).into(),
                points: rates
                    .iter()
                    .map(|r: &f64| (*r, base + slope * (10.0f64 / r).ln()))
                    .collect(),
                // Per-segment spread grows as the LiDAR gets rarer.
                errors: rates
                    .iter()
                    .map(|r: &f64| 0.1 * base + 0.05 * (10.0f64 / r).ln())
                    .collect(),
            })
            .collect(),
    };
    line_chart(dir.join("line_rmse_vs_rate.png"), &chart)?;

    // 2b. Tracker step cost against tracks (log-log).
    let tracks = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0];
    let cost = LineChart {
        title: "Tracker step cost".into(),
        x_label: "tracks".into(),
        y_label: "step time (µs)".into(),
        log_x: true,
        log_y: true,
        series: vec![
            Series {
                name: "associate + update".into(),
                points: tracks.iter().map(|n| (*n, 0.8 * n * n + 3.0 * n)).collect(),
                errors: Vec::new(),
            },
            Series {
                name: "predict".into(),
                points: tracks.iter().map(|n| (*n, 0.4 * n)).collect(),
                errors: Vec::new(),
            },
        ],
    };
    line_chart(dir.join("line_step_cost.png"), &cost)?;

    // 3. Bird's-eye view: a gently curving two-lane road, two vehicles, radar + LiDAR.
    let lane = |s: f64, offset: f64| {
        let (u, n) = ((0.8f64, 0.6f64), (-0.6f64, 0.8f64));
        let lateral = offset + 2.5 * (s / 18.0).sin();
        (s * u.0 + lateral * n.0, s * u.1 + lateral * n.1)
    };
    let reference: Vec<(f64, f64)> = (0..=80).map(|i| lane(f64::from(i), 0.0)).collect();
    let (mut radar, mut lidar, mut a, mut b, mut ghost) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    // The target's track is lost for a while and re-acquired under the same id: two stretches.
    let mut a2 = Vec::new();
    for i in 0..=80 {
        let s = f64::from(i);
        for (truth, track) in [(lane(s, 0.0), &mut a), (lane(s * 0.9 + 4.0, 3.5), &mut b)] {
            radar.push((
                truth.0 + 0.8 * noise.normal(),
                truth.1 + 0.8 * noise.normal(),
            ));
            if i % 5 == 0 {
                lidar.push((
                    truth.0 + 0.15 * noise.normal(),
                    truth.1 + 0.15 * noise.normal(),
                ));
            }
            track.push((
                truth.0 + 0.25 * noise.normal(),
                truth.1 + 0.25 * noise.normal(),
            ));
        }
        if i > 55 {
            a2.push(a.pop().unwrap_or_default());
        }
        if (40..52).contains(&i) {
            let p = lane(s, -4.0);
            ghost.push((p.0 + 0.4 * noise.normal(), p.1 + 0.4 * noise.normal()));
        }
    }
    let view = BirdsEye {
        title: "Segment 3 — bird's-eye view (local ENU)".into(),
        reference,
        detections: vec![("radar".into(), radar), ("LiDAR (CV)".into(), lidar)],
        tracks: vec![(3, a.drain(..50).collect()), (7, b), (12, ghost), (3, a2)],
        highlight: Some(3),
    };
    birdseye(dir.join("birdseye.png"), &view)?;

    // 4. Latency percentiles: log-normal-ish bodies with tails.
    let mut series = Vec::new();
    for (name, median, tail) in [
        ("iceoryx2", 4.0, 1.3),
        ("channel", 9.0, 1.6),
        ("UDP", 35.0, 2.2),
    ] {
        let mut samples: Vec<f64> = (0..200_000)
            .map(|_| {
                median
                    * (0.35 * noise.normal()).exp()
                    * if noise.uniform() < 0.001 {
                        4.0 * tail
                    } else {
                        1.0
                    }
            })
            .collect();
        samples.sort_by(f64::total_cmp);
        let n = samples.len();
        // 200 000 samples resolve percentiles up to 1 − 1/n ≈ 99.9995 %: stop at 5 nines.
        let pts: Vec<(f64, f64)> = (0..=500)
            .map(|i| {
                let t = 5.0 * f64::from(i) / 500.0;
                let p = 100.0 * (1.0 - 10f64.powf(-t));
                let idx = ((p / 100.0) * (n - 1) as f64).round() as usize;
                (p, samples[idx.min(n - 1)])
            })
            .collect();
        series.push((name.to_string(), pts));
    }
    let chart = PercentileChart {
        title: "Transport latency distribution".into(),
        y_label: "latency (µs)".into(),
        series,
    };
    percentile_plot(dir.join("latency_percentiles.png"), &chart)?;

    println!("wrote figures to {}", dir.display());
    Ok(())
}
