//! `roadfuse tune`: the paper's grid-based fine-tuning of one method on the calibration split
//! (the engine is [`roadfuse_experiment::tune`]); prints the best five grid points (with their
//! pooled RMSE and whole-scene metrics beside the criterion's figures) and writes or prints the
//! winner's method table in the format of `config/methods.toml`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use roadfuse_data::manifest::Split;
use roadfuse_experiment::tune::{Grid, grid_search, method_table};
use roadfuse_fusion::config::Method;

use crate::experiment::{SCENE_HEADER, scene_cells, scene_legend, with_hooks};

/// Options of `roadfuse tune`.
#[derive(clap::Args, Debug, Clone)]
pub struct TuneArgs {
    /// The dataset, θ and the evaluator settings.
    #[command(flatten)]
    pub data: crate::experiment::DatasetArgs,
    /// Method to tune.
    #[arg(long)]
    pub method: String,
    /// Tune with LiDAR decimated to this rate (the paper's 1 Hz tune).
    #[arg(long)]
    pub lidar_rate: Option<f64>,
    /// Grid file (TOML with any of `gate`, `sigma_a_mps2`, `sigma_yaw_rate_radps`,
    /// `sigma_radar_m`, `sigma_lidar_m` as arrays); default: the built-in grid.
    #[arg(long)]
    pub grid: Option<PathBuf>,
    /// Name of the tune written (`[tune.<name>.<method>]`); default `tuned`, or `tuned_<rate>hz`.
    #[arg(long)]
    pub name: Option<String>,
    /// Write the method table to this file (default: print it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print every grid point's result as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `roadfuse tune`.
pub fn tune(config_dir: &Path, args: &TuneArgs) -> Result<()> {
    let method = Method::parse(&args.method).with_context(|| {
        format!(
            "--method: unknown method {:?}; expected {}",
            args.method,
            Method::NAMES
        )
    })?;
    if let Some(hz) = args.lidar_rate
        && !(hz.is_finite() && hz > 0.0 && hz <= 10.0)
    {
        bail!("--lidar-rate: must be in (0, 10] Hz, got {hz}");
    }
    let grid = match &args.grid {
        Some(p) => Grid::load(p)?,
        None => Grid::default(),
    };
    let exp = args.data.open(config_dir, &[Split::Calibration])?;
    let result = with_hooks(|hooks| grid_search(&exp, method, &grid, args.lidar_rate, hooks))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
        return Ok(());
    }
    let name = args.name.clone().unwrap_or_else(|| match args.lidar_rate {
        Some(hz) => format!("tuned_{}hz", format!("{hz}").replace('.', "p")),
        None => "tuned".into(),
    });
    let table = method_table(&result, &name, &args.data.dataset)?;
    let mut top = String::new();
    let _ = writeln!(
        top,
        "({})",
        scene_legend(exp.scene.match_threshold_m, exp.scene.gospa_cutoff_m)
    );
    let _ = writeln!(
        top,
        "{:>6} {:>7} {:>7} {:>7} {:>7} {:>9} {:>7} {:>11}{SCENE_HEADER}",
        "gate", "σ_a", "σ_ψ̇", "σ_r", "σ_l", "RMSE [m]", "match", "pooled [m]"
    );
    let opt = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v}"));
    for s in result.scored.iter().take(5) {
        let p = &s.params;
        let _ = writeln!(
            top,
            "{:>6} {:>7} {:>7} {:>7} {:>7} {:>9.3} {:>7.3} {:>11.3} {}",
            p.gate,
            p.sigma_a_mps2,
            p.sigma_yaw_rate_radps,
            opt(p.sigma_radar_m),
            opt(p.sigma_lidar_m),
            s.rmse_m,
            s.match_rate,
            s.rmse_pooled_m,
            scene_cells(s.scene.as_ref())
        );
    }
    eprintln!(
        "{} grid points × {} calibration runs; best five:\n{top}",
        result.scored.len(),
        result.runs
    );
    match &args.out {
        Some(p) => {
            std::fs::write(p, &table).with_context(|| format!("writing {}", p.display()))?;
            eprintln!("wrote [tune.{name}.{}] to {}", result.method, p.display());
        }
        None => print!("{table}"),
    }
    Ok(())
}
