//! What the experiment commands (`eval`, `ablate`, `tune`, `report`, `calibrate`, `replay`)
//! share on the command line: the dataset options, the Ctrl-C stop flag, the progress bars
//! the engine's hooks ([`roadfuse_experiment::Hooks`]) draw, and the columns of the
//! whole-scene metrics their tables end with.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Mutex, PoisonError};

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use roadfuse_data::manifest::Split;
use roadfuse_eval::SceneMetrics;
use roadfuse_experiment::{DatasetOptions, Experiment, Hooks, Progress, ScoringOptions};

/// Prints a command's `--json` document: `results` beside their `provenance` (the build, the
/// dataset, θ, the scoring and every method's parameters; [`roadfuse_experiment::provenance`]).
pub fn print_json(
    provenance: &roadfuse_experiment::provenance::ResultProvenance,
    results: &impl serde::Serialize,
) -> Result<()> {
    let doc = roadfuse_experiment::provenance::document(provenance, results)?;
    println!("{}", serde_json::to_string_pretty(&doc)?);
    Ok(())
}

/// The dataset options every experiment command takes.
#[derive(clap::Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Dataset folder.
    #[arg(long)]
    pub dataset: std::path::PathBuf,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else `truth/calibration.toml`).
    #[arg(long)]
    pub calibration: Option<std::path::PathBuf>,
    /// Evaluator settings.
    #[command(flatten)]
    pub scoring: ScoringArgs,
}

/// The evaluator's settings on the command line (paper values by default).
#[derive(clap::Args, Debug, Clone)]
pub struct ScoringArgs {
    /// Evaluation gate g_eval, m.
    #[arg(long, default_value_t = 5.0)]
    pub eval_gate_m: f64,
    /// Consecutive missed samples after which the evaluator may acquire another track.
    #[arg(long, default_value_t = 10)]
    pub reacquire_after: u32,
    /// Motion-bin edges on the reference speed, m/s (stationary < a ≤ slow < b ≤ moving).
    #[arg(long, value_delimiter = ',', default_values_t = [0.3, 2.0])]
    pub bin_edges_mps: Vec<f64>,
    /// Whole-scene scoring (datasets with ground truth): CLEAR-MOT and IDF1 match threshold on
    /// the centre distance, m.
    #[arg(long, default_value_t = 2.0)]
    pub scene_threshold_m: f64,
    /// Whole-scene scoring: GOSPA cut-off c, m (α = 2, p = 2).
    #[arg(long, default_value_t = 2.0)]
    pub gospa_cutoff_m: f64,
    /// Whole-scene scoring: count a vehicle in coverage only when some sensor detected it in the
    /// last S seconds (nuScenes-style "trackable" ground truth); default: every vehicle in
    /// coverage, seen or not.
    #[arg(long, value_name = "S")]
    pub scene_seen_within_s: Option<f64>,
}

impl DatasetArgs {
    /// The library's options.
    pub fn options(&self) -> DatasetOptions {
        DatasetOptions {
            dataset: self.dataset.clone(),
            calibration: self.calibration.clone(),
            scoring: ScoringOptions {
                eval_gate_m: self.scoring.eval_gate_m,
                reacquire_after: self.scoring.reacquire_after,
                bin_edges_mps: self.scoring.bin_edges_mps.clone(),
                scene_threshold_m: self.scoring.scene_threshold_m,
                gospa_cutoff_m: self.scoring.gospa_cutoff_m,
                scene_seen_within_s: self.scoring.scene_seen_within_s,
            },
        }
    }

    /// Loads the configuration, the runs of `splits` and θ, with the evaluator settings.
    pub fn open(&self, config_dir: &Path, splits: &[Split]) -> Result<Experiment> {
        let loaded = crate::load(config_dir)?;
        Ok(self.options().open(loaded, splits)?)
    }
}

/// The header of the whole-scene columns ([`scene_cells`]).
pub const SCENE_HEADER: &str = "    MOTA MOTP [m]   IDF1 GOSPA [m]   IDSW";

/// The whole-scene columns of a table row: MOTA, MOTP, IDF1, mean GOSPA, ID switches; `—`
/// without ground truth.
pub fn scene_cells(scene: Option<&SceneMetrics>) -> String {
    match scene {
        Some(s) => format!(
            "{:>8.3} {:>8.2} {:>6.3} {:>9.2} {:>6}",
            s.mota, s.motp_m, s.idf1, s.gospa_mean_m, s.counts.id_switches
        ),
        None => format!("{:>8} {:>8} {:>6} {:>9} {:>6}", "—", "—", "—", "—", "—"),
    }
}

/// What the whole-scene columns score, for a table's title.
pub fn scene_legend(exp: &roadfuse_experiment::Experiment) -> String {
    let counted = match exp.scene_seen_within_ns {
        None => "every vehicle in a sensor's coverage".to_owned(),
        Some(ns) => format!(
            "every vehicle in a sensor's coverage that some sensor detected in the last {} s",
            ns as f64 / 1e9
        ),
    };
    format!(
        "scene: every confirmed track against {counted}, match threshold {} m, GOSPA c = {} m; — without ground truth",
        exp.scene.match_threshold_m, exp.scene.gospa_cutoff_m
    )
}

/// Runs `f` with the process's hooks: the Ctrl-C stop flag and progress bars on stderr
/// (cleared when `f` returns).
pub fn with_hooks<T>(f: impl FnOnce(&Hooks<'_>) -> T) -> T {
    let bars = Bars::default();
    let stop = stop_flag();
    let hooks = Hooks {
        stop: &|| stop.load(Ordering::Relaxed),
        progress: &|p| bars.show(p),
    };
    let out = f(&hooks);
    bars.clear();
    out
}

/// The progress bar of the engine's current batch of jobs or calibration search.
#[derive(Default)]
struct Bars(Mutex<Option<ProgressBar>>);

impl Bars {
    fn show(&self, p: Progress<'_>) {
        let mut bar = self.0.lock().unwrap_or_else(PoisonError::into_inner);
        match p {
            Progress::Jobs { what, done, total } => {
                if done == 0 {
                    if let Some(b) = bar.take() {
                        b.finish_and_clear();
                    }
                    *bar = Some(progress_bar(what, total as u64));
                } else if let Some(b) = bar.as_ref() {
                    b.set_position(done as u64);
                }
                if done == total
                    && let Some(b) = bar.take()
                {
                    b.finish_and_clear();
                }
            }
            Progress::Calibration(roadfuse_calib::Progress::De(g)) => {
                let b = bar.get_or_insert_with(|| progress_bar("calibrate", g.generations as u64));
                b.set_position(g.generation as u64);
                b.set_message(format!("DE J={:.3}", g.best_f));
            }
            Progress::Calibration(roadfuse_calib::Progress::Powell(it)) => {
                if let Some(b) = bar.as_ref() {
                    b.set_message(format!("Powell J={:.3}", it.best_f));
                }
            }
            Progress::Stage { name, wall_s } => eprintln!("{name}: {wall_s:.1} s"),
        }
    }

    fn clear(&self) {
        if let Some(b) = self.0.lock().unwrap_or_else(PoisonError::into_inner).take() {
            b.finish_and_clear();
        }
    }
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress_bar(what: &str, len: u64) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if let Ok(style) =
        ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_owned());
    bar
}

/// The process-wide stop flag raised by the Ctrl-C/SIGTERM handler of [`stop_flag`].
static STOP: AtomicBool = AtomicBool::new(false);

/// Installs a Ctrl-C/SIGTERM handler raising the returned flag (once per process; later calls
/// return the same flag).
pub fn stop_flag() -> &'static AtomicBool {
    static INSTALLED: std::sync::Once = std::sync::Once::new();
    INSTALLED.call_once(|| {
        if let Err(e) = ctrlc::set_handler(|| {
            if STOP.swap(true, Ordering::Relaxed) {
                // A second Ctrl-C: leave now.
                std::process::exit(130);
            }
            eprintln!("\ninterrupt: finishing the jobs in flight (Ctrl-C again to abort)");
        }) {
            tracing::warn!("cannot install the Ctrl-C handler: {e}");
        }
    });
    &STOP
}

/// clap's parser for a method name: the four presets, which `--help` then lists.
pub(crate) fn method_parser() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(roadfuse_fusion::config::Method::ALL.map(|m| m.name()))
}
