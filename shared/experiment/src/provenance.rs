//! What an experiment's result was computed from, recorded with every JSON result and report
//! (issue 16): the build and the run ([`Provenance`]: version, commit, command line, date,
//! machine), the dataset (path, manifest hash, the simulator options it was generated with),
//! the radar θ in use, the evaluator settings, and every parameter of every method — the
//! configuration documents as parsed, defaults filled in, which is what the methods were
//! resolved from.

use std::path::{Path, PathBuf};

use serde::Serialize;

use roadfuse_data::manifest::MANIFEST_FILE;
use roadfuse_data::sim::SimOptions;
use roadfuse_data::transform::{CalibrationSet, RadarCalibration};
use roadfuse_eval::{EvalConfig, SceneConfig};
use roadfuse_fusion::config::{MethodsFile, SensorsFile, TrackerFile};
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::provenance::Provenance;

use crate::error::Context as _;
use crate::{Experiment, Result};

/// The provenance block of a result.
#[derive(Debug, Clone, Serialize)]
pub struct ResultProvenance {
    /// The build and the run.
    pub build: Provenance,
    /// The dataset.
    pub dataset: DatasetProvenance,
    /// The radar calibration in use.
    pub calibration: CalibrationProvenance,
    /// The evaluator's settings (`None`: the result is not scored).
    pub scoring: Option<ScoringProvenance>,
    /// The configuration the methods were resolved from.
    pub config: ConfigProvenance,
}

/// Which dataset, exactly.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetProvenance {
    /// The folder as given.
    pub path: PathBuf,
    /// 64-bit FNV-1a of `dataset.toml`, 16 hex digits.
    pub manifest_fnv1a64: String,
    /// The simulator's runs, split and seed when `roadfuse sim` made it; `None` for a recorded
    /// dataset.
    pub generated_with: Option<SimOptions>,
}

impl DatasetProvenance {
    /// `dataset`'s path, manifest hash and generator options.
    pub fn of(dataset: &Path) -> Result<Self> {
        let manifest = dataset.join(MANIFEST_FILE);
        let bytes =
            std::fs::read(&manifest).context_with(|| format!("reading {}", manifest.display()))?;
        Ok(Self {
            path: dataset.to_path_buf(),
            manifest_fnv1a64: format!("{:016x}", roadfuse_data::fnv1a64(&bytes)),
            generated_with: roadfuse_data::sim::generated_with(dataset),
        })
    }
}

/// The θ per radar and where it came from.
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationProvenance {
    /// The file; `None`: none found, identity for every radar.
    pub path: Option<PathBuf>,
    /// θ per radar name.
    pub radars: std::collections::BTreeMap<String, RadarCalibration>,
}

/// The evaluator's settings.
#[derive(Debug, Clone, Serialize)]
pub struct ScoringProvenance {
    /// Target scoring.
    pub target: EvalConfig,
    /// Whole-scene scoring.
    pub scene: SceneConfig,
    /// The "seen within" rule of the whole-scene score, ns (`None`: every covered vehicle).
    pub scene_seen_within_ns: Option<i64>,
}

/// The configuration documents, as parsed (every default filled in).
#[derive(Debug, Clone, Serialize)]
pub struct ConfigProvenance {
    /// The folder; `None`: the compiled-in configuration.
    pub dir: Option<PathBuf>,
    /// `sensors.toml`.
    pub sensors: SensorsFile,
    /// `tracker.toml`.
    pub tracker: TrackerFile,
    /// `methods.toml`: every tune of every method.
    pub methods: MethodsFile,
}

/// The provenance of `exp`'s results, the build's taken now.
pub fn of(exp: &Experiment) -> Result<ResultProvenance> {
    of_parts(
        &exp.dataset,
        &exp.loaded,
        &exp.theta,
        Some(ScoringProvenance {
            target: exp.eval,
            scene: exp.scene,
            scene_seen_within_ns: exp.scene_seen_within_ns,
        }),
    )
}

/// The provenance of results computed on `dataset` with `loaded` and `theta` (and scored with
/// `scoring`, when they were), the build's taken now.
pub fn of_parts(
    dataset: &Path,
    loaded: &ConfigSet,
    theta: &(CalibrationSet, Option<PathBuf>),
    scoring: Option<ScoringProvenance>,
) -> Result<ResultProvenance> {
    Ok(ResultProvenance {
        build: Provenance::now(),
        dataset: DatasetProvenance::of(dataset)?,
        calibration: CalibrationProvenance {
            path: theta.1.clone(),
            radars: theta
                .0
                .iter()
                .map(|(name, c)| (name.to_owned(), c))
                .collect(),
        },
        scoring,
        config: ConfigProvenance {
            dir: loaded.dir.clone(),
            sensors: loaded.sensors.clone(),
            tracker: loaded.tracker,
            methods: loaded.methods.clone(),
        },
    })
}

/// `result` under the key `results`, beside its `provenance`: the document every experiment
/// command's `--json` prints.
pub fn document(
    provenance: &ResultProvenance,
    result: &impl Serialize,
) -> Result<serde_json::Value> {
    let mut doc = serde_json::Map::new();
    doc.insert("provenance".into(), serde_json::to_value(provenance)?);
    doc.insert("results".into(), serde_json::to_value(result)?);
    Ok(serde_json::Value::Object(doc))
}
