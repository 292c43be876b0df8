//! `roadfuse tune`: the paper's grid-based fine-tuning of one method on the calibration split
//! (the engine is [`roadfuse_experiment::tune`]), by a declared objective and search; prints
//! what was optimised and how, the best five points (with their
//! pooled RMSE and whole-scene metrics beside the criterion's figures) and writes or prints the
//! winner's method table in the format of `config/methods.toml`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use roadfuse_data::manifest::Split;
use roadfuse_experiment::tune::{
    Grid, Objective, Search, TuneOptions, compare, method_table, search,
};
use roadfuse_fusion::config::Method;
use roadfuse_runtime::config_set::ConfigSet;

use crate::experiment::{SCENE_HEADER, scene_cells, scene_legend, with_hooks};

/// Options of `roadfuse tune`.
#[derive(clap::Args, Debug, Clone)]
pub struct TuneArgs {
    /// The dataset, θ and the evaluator settings.
    #[command(flatten)]
    pub data: crate::experiment::DatasetArgs,
    /// Method to tune.
    #[arg(long, value_parser = crate::experiment::method_parser())]
    pub method: String,
    /// Tune with LiDAR decimated to this rate (the paper's 1 Hz tune).
    #[arg(long)]
    pub lidar_rate: Option<f64>,
    /// Grid file (TOML with any of `gate`, `sigma_a_mps2`, `sigma_yaw_rate_radps`,
    /// `sigma_radar_m`, `sigma_lidar_m` as arrays); default: the built-in grid.
    #[arg(long)]
    pub grid: Option<PathBuf>,
    /// What is optimised: `rmse` (segment-averaged target RMSE among the points within the
    /// grid's `match_tolerance` of the best match rate), `rmse_pooled` (pooled, same floor),
    /// `mota`, `idf1` (highest) or `gospa` (lowest; these three need the scene's ground truth).
    #[arg(
        long,
        default_value = "rmse",
        value_parser = clap::builder::PossibleValuesParser::new(Objective::ALL.map(Objective::name))
    )]
    pub objective: String,
    /// How the grid is searched: every point (`grid`, the paper's), coordinate descent from the
    /// middle of every axis (`coordinate`), or `--samples` points drawn at random (`random`).
    #[arg(long, default_value = "grid", value_parser = ["grid", "coordinate", "random"])]
    pub search: String,
    /// Points the random search scores.
    #[arg(long, default_value_t = 40)]
    pub samples: usize,
    /// Seed of the random search.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also score the full grid and report where the cheaper search's winner ranks in it.
    #[arg(long)]
    pub compare_grid: bool,
    /// Take motion, estimator, noise groups and per-group σ from this tune's entry for the
    /// method (e.g. a tune with `estimator = "imm"`); default: the paper's CTRV EKF.
    #[arg(long)]
    pub base_tune: Option<String>,
    /// Name of the tune written (`[tune.<name>.<method>]`); default `tuned`, or `tuned_<rate>hz`.
    #[arg(long)]
    pub name: Option<String>,
    /// Write the method table to this file (default: print it).
    #[arg(long, conflicts_with = "into")]
    pub out: Option<PathBuf>,
    /// Add the method table to this configuration folder's methods.toml, ready for
    /// `--config-dir DIR --tune NAME` (refused if that tune already has the method).
    #[arg(long, value_name = "DIR")]
    pub into: Option<PathBuf>,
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
    let objective = Objective::parse(&args.objective)
        .with_context(|| format!("--objective: unknown objective {:?}", args.objective))?;
    let search_kind = match args.search.as_str() {
        "grid" => Search::Grid,
        "coordinate" => Search::Coordinate,
        "random" => {
            if args.samples == 0 {
                bail!("--samples: must be at least 1");
            }
            Search::Random {
                samples: args.samples,
                seed: args.seed,
            }
        }
        other => bail!("--search: unknown search {other:?}; expected grid, coordinate or random"),
    };
    if args.compare_grid && search_kind == Search::Grid {
        bail!(
            "--compare-grid: compares a cheaper search with the grid; pass --search coordinate or random"
        );
    }
    let exp = args.data.open(config_dir, &[Split::Calibration])?;
    let base = match &args.base_tune {
        None => None,
        Some(t) => {
            let tunes = &exp.loaded.methods.tune;
            let Some(p) = tunes.get(t).and_then(|m| m.get(method.name())) else {
                let with: Vec<&str> = tunes
                    .iter()
                    .filter(|(_, m)| m.contains_key(method.name()))
                    .map(|(n, _)| n.as_str())
                    .collect();
                bail!(
                    "--base-tune: tune {t:?} has no entry for {method}; tunes with one: {}",
                    with.join(", ")
                );
            };
            Some(p.clone())
        }
    };
    let opts = TuneOptions {
        objective,
        search: search_kind,
        lidar_rate_hz: args.lidar_rate,
        base,
    };
    let mut result = with_hooks(|hooks| search(&exp, method, &grid, &opts, hooks))?;
    if args.compare_grid {
        let full = TuneOptions {
            search: Search::Grid,
            ..opts.clone()
        };
        let g = with_hooks(|hooks| search(&exp, method, &grid, &full, hooks))?;
        result.comparison = Some(compare(&result, &g)?);
    }
    if args.json {
        return crate::experiment::print_json(&roadfuse_experiment::provenance::of(&exp)?, &result);
    }
    let name = args.name.clone().unwrap_or_else(|| match args.lidar_rate {
        Some(hz) => format!("tuned_{}hz", format!("{hz}").replace('.', "p")),
        None => "tuned".into(),
    });
    let table = method_table(&result, &name, &args.data.dataset)?;
    let mut top = String::new();
    let _ = writeln!(top, "({})", scene_legend(&exp));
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
        "objective: {}\nsearch: {}, {} of {} grid points × {} calibration runs; best five:\n{top}",
        result.criterion,
        result.search.name(),
        result.scored.len(),
        result.grid_points,
        result.runs
    );
    if let Some(c) = &result.comparison {
        eprintln!(
            "against the full grid ({} points): the {} winner ranks {} of {} (objective {:.4} against the grid's best {:.4}; lower is better) after {} evaluations",
            c.grid_evaluations,
            c.search.name(),
            c.grid_rank,
            c.grid_evaluations,
            c.loss,
            c.grid_loss,
            c.evaluations
        );
        if !c.eligible_in_grid {
            eprintln!(
                "(its match rate is below the full grid's floor: its lower figure is not comparable with the grid winner's)"
            );
        }
    }
    match (&args.out, &args.into) {
        (Some(p), _) => {
            std::fs::write(p, &table).with_context(|| format!("writing {}", p.display()))?;
            eprintln!(
                "wrote [tune.{name}.{}] to {}; to use it, add it to a configuration folder's \
                 methods.toml (or tune with --into DIR) and pass --tune {name}",
                result.method,
                p.display()
            );
        }
        (None, Some(dir)) => add_into(dir, &table, &name, method)?,
        (None, None) => print!("{table}"),
    }
    Ok(())
}

/// Appends `table` (`[tune.<name>.<method>]`) to `dir/methods.toml`: refused when the folder
/// does not load or already has that entry; put back as it was when the result would not load
/// or the new tune would not resolve.
fn add_into(dir: &Path, table: &str, name: &str, method: Method) -> Result<()> {
    let path = dir.join("methods.toml");
    let loaded = ConfigSet::load(Some(dir)).with_context(|| {
        format!(
            "--into: {} is not a valid configuration folder",
            dir.display()
        )
    })?;
    if loaded
        .methods
        .tune
        .get(name)
        .is_some_and(|m| m.contains_key(method.name()))
    {
        bail!(
            "--into: {} already has [tune.{name}.{method}]; pick another --name or remove that table",
            path.display()
        );
    }
    let before =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let after = format!("{}\n\n{table}", before.trim_end());
    std::fs::write(&path, &after).with_context(|| format!("writing {}", path.display()))?;
    let check = ConfigSet::load(Some(dir))
        .map_err(anyhow::Error::from)
        .and_then(|l| {
            l.resolve(method, name)
                .map(|_| ())
                .map_err(anyhow::Error::from)
        });
    if let Err(e) = check {
        std::fs::write(&path, &before).with_context(|| format!("restoring {}", path.display()))?;
        return Err(e.context(format!(
            "--into: the tune would not load from {}; the file is unchanged",
            path.display()
        )));
    }
    eprintln!(
        "added [tune.{name}.{method}] to {}; use it with: roadfuse --config-dir {} eval --tune {name}",
        path.display(),
        dir.display()
    );
    Ok(())
}
