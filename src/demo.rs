//! `roadfuse demo`: every method in-process on a seeded synthetic lane scene (a load generator,
//! no dataset; the score is [`roadfuse_experiment::demo`]'s), printed as one row per method and
//! SEKF's confirmed tracks after the last step.

use std::path::Path;

use anyhow::Result;
use roadfuse_experiment::demo::{DemoOptions, run, scene};
use roadfuse_fusion::config::Method;

use crate::load;

/// Options of `roadfuse demo`.
#[derive(clap::Args, Debug, Clone)]
pub struct DemoArgs {
    /// Number of synthetic targets.
    #[arg(long, default_value_t = 16)]
    pub targets: usize,
    /// Steps of 100 ms to run.
    #[arg(long, default_value_t = 600)]
    pub steps: usize,
    /// Seed of the scene.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
}

/// Runs `roadfuse demo`.
pub fn demo(dir: &Path, args: &DemoArgs) -> Result<()> {
    let loaded = load(dir)?;
    let opts = DemoOptions {
        targets: args.targets,
        steps: args.steps,
        seed: args.seed,
        tune: args.tune.clone(),
    };
    let scene_cfg = scene(&opts);
    println!(
        "roadfuse demo: synthetic scene, {} targets, {} steps at 10 Hz, seed {}",
        args.targets, args.steps, args.seed
    );
    println!(
        "  radar σ {} m, detection {:.0} %, {} clutter/frame; LiDAR σ {} m, detection {:.0} %",
        scene_cfg.radar.sigma_m,
        scene_cfg.radar.detection_prob * 100.0,
        scene_cfg.radar.clutter_per_frame,
        scene_cfg.lidar.sigma_m,
        scene_cfg.lidar.detection_prob * 100.0
    );
    println!(
        "  the fusion core runs in-process with {} (a load generator: `roadfuse run` is the process pipeline)\n",
        dir.join("methods.toml").display()
    );
    println!(
        "{:<6} {:<5} {:>9} {:>7} {:>8} {:>10} {:>8} {:>11}",
        "method", "tune", "confirmed", "births", "deleted", "RMSE [m]", "matched", "step [µs]"
    );
    let mut last_tracks = Vec::new();
    run(&loaded, &opts, &mut |method, row| {
        let Some(r) = row else {
            println!(
                "{:<6} {:<5} (no parameters in this tune)",
                method.name(),
                args.tune
            );
            return;
        };
        println!(
            "{:<6} {:<5} {:>9} {:>7} {:>8} {:>10.3} {:>7.1}% {:>11.1}",
            method.name(),
            args.tune,
            r.confirmed,
            r.births,
            r.deletions,
            r.score.rmse_m(),
            100.0 * r.score.matched as f64 / r.score.samples.max(1) as f64,
            r.step_us,
        );
        if method == Method::Sekf {
            last_tracks = r.tracks.clone();
        }
    })?;
    println!("\nRMSE and matched: each target against its nearest confirmed track within 5 m,");
    println!(
        "steps 20 and later (a demo score; the paper's evaluator comes with `roadfuse eval`)."
    );
    if !last_tracks.is_empty() {
        println!("\nSEKF confirmed tracks after the last step (first 10):");
        println!(
            "{:>5} {:>10} {:>10} {:>7} {:>8} {:>7} {:>7} {:>5} {:>6}",
            "id", "x [m]", "y [m]", "v [m/s]", "ψ [rad]", "σx [m]", "σy [m]", "hits", "misses"
        );
        for t in last_tracks.iter().take(10) {
            let (x, p) = (&t.estimate.x, &t.estimate.p);
            println!(
                "{:>5} {:>10.2} {:>10.2} {:>7.2} {:>8.3} {:>7.2} {:>7.2} {:>5} {:>6}",
                t.id,
                x[0],
                x[1],
                x[2],
                x[3],
                p[(0, 0)].sqrt(),
                p[(1, 1)].sqrt(),
                t.hits,
                t.misses
            );
        }
    }
    Ok(())
}
