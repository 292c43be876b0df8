//! A dataset loaded once for the experiments (every run's radar and CV-bridge frames at full
//! rate, the target reference), jobs of (run, tracker configuration, LiDAR variant) run in
//! parallel over the cores through the in-process pipeline (the driver and tracker code of the
//! processes over crossbeam channels; the root `tests/pipeline.rs` proves the track logs
//! identical to the processes'), and the sticky evaluator of `roadfuse-eval` applied to every
//! segment.
//!
//! When the dataset has ground truth of the scene (`truth/<run>/vehicles.csv`,
//! [`roadfuse_data::truth`]), every segment is also scored as a whole scene
//! ([`roadfuse_eval::scene`]: CLEAR-MOT, IDF1, GOSPA): every confirmed track against every
//! vehicle that some sensor had in its coverage during the step, on exactly the steps the target
//! metric scores (the segment's step times at which the target reference exists). Each segment
//! is one sequence: identities (ID switches, the IDF1 matching) do not link segments, and the
//! segments' sums pool exactly. Outside the segments nothing is scored, as for the target.
//!
//! LiDAR variants reproduce the paper's ablations on the CV bridge's output: decimation to a
//! refresh rate ("LiDAR Sparsity Analysis") and target-specific occlusion windows ("Simulated
//! LiDAR Occlusions"), with the same functions the `cv-bridge` process applies for `--rate-hz`
//! and `--occlude`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use rayon::prelude::*;
use roadfuse_data::convert::{SensorFrame, decimate, reference_at, reference_track};
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::manifest::{Manifest, Segment, SegmentKind, Split};
use roadfuse_data::recording::{CvOptions, Occlusion, cv_frames, occlude, radar_frames_with};
use roadfuse_data::records::TargetFix;
use roadfuse_data::transform::{CalibrationFile, CalibrationSet, RadarCalibration};
use roadfuse_data::truth::SceneTruth;
use roadfuse_eval::{
    EvalConfig, Match, RefSample, SceneConfig, SceneCounts, SceneScorer, TrackPoint, TruthPoint,
    match_segment,
};
use roadfuse_fusion::config::{Method, SensorSpec, Timing, TrackerConfig};
use roadfuse_pipeline::{PublishOptions, SensorStream, run_in_process, run_simulated_live};
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::scheduler::{Mode as SchedMode, SchedulerConfig};

use crate::error::Context as _;
use crate::track_log::tracks_by_step;
use crate::{ExperimentError, Hooks, Progress, Result};

/// The LiDAR frame period of the recordings the decimation assumes, ns (10 Hz).
const LIDAR_PERIOD_NS: i64 = 100_000_000;
/// Largest GNSS gap the reference is interpolated across, ns.
const REFERENCE_MAX_GAP_NS: i64 = 100_000_000;

/// One run of the dataset, loaded once.
#[derive(Debug)]
pub struct RunData {
    /// Run name.
    pub name: String,
    /// Its split.
    pub split: Split,
    /// Its segments.
    pub segments: Vec<Segment>,
    /// Every configured sensor's frames that the dataset records, in sensors.toml order: what
    /// its driver would publish (radars calibrated with the experiment's θ, CV-bridge LiDARs at
    /// full rate).
    pub streams: Vec<Stream>,
    /// The target's GNSS fixes.
    pub fixes: Vec<TargetFix>,
    /// The target reference in the ENU frame, `(t_ns, east_m, north_m)`.
    pub reference: Vec<(i64, f64, f64)>,
    /// The ground truth of the scene, when the dataset has it (`truth/<run>/vehicles.csv`).
    pub truth: Option<SceneTruth>,
}

/// How a configured sensor's frames are read from a dataset: as its built-in driver reads them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamSource {
    /// A radar recording (`radar-driver`): WGS84 → ENU with the radar's θ.
    Radar,
    /// The CV LiDAR (`cv-bridge`): body → ENU with the CV pose; the LiDAR variants apply.
    CvLidar,
}

impl StreamSource {
    /// How the driver of `sensor` reads the dataset; `None` for a driver that does not read
    /// recordings (a live input, an integrator's executable): such a sensor has no frames
    /// offline.
    pub fn of(sensor: &SensorSpec) -> Option<Self> {
        match sensor.driver()?.command.as_str() {
            "radar-driver" => Some(Self::Radar),
            "cv-bridge" => Some(Self::CvLidar),
            _ => None,
        }
    }
}

/// One configured sensor's frames in a run.
#[derive(Debug, Clone)]
pub struct Stream {
    /// The sensor, as sensors.toml declares it.
    pub sensor: SensorSpec,
    /// How its frames were read.
    pub source: StreamSource,
    /// Its frames in time order.
    pub frames: Vec<SensorFrame>,
}

/// How a job's frames reach the tracker (issue 14).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub enum Delivery {
    /// Replay: every frame in, whenever it arrived (the paper's evaluation; the default).
    #[default]
    Replay,
    /// What a live run would have computed: the tracker in real-time mode on a simulated
    /// clock, every frame delivered at its arrival time (the dataset's arrival times; its
    /// stamp without them) ([`roadfuse_pipeline::run_simulated_live`]).
    Live {
        /// How long past a step's time the deadline waits, ns (the tracker's `--slack-ms`).
        slack_ns: i64,
        /// Late frames within this are folded in by re-running; 0 drops them, ns.
        horizon_ns: i64,
        /// Steps fire at their first frame.
        eager: bool,
    },
}

impl Delivery {
    /// A short name: `replay`, `drop` (live, late frames dropped) or `fold` (live, folded in;
    /// `fold+eager` with eager firing).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Replay => "replay",
            Self::Live { horizon_ns: 0, .. } => "drop",
            Self::Live { eager: true, .. } => "fold+eager",
            Self::Live { .. } => "fold",
        }
    }
}

/// How a job's streams and tracker are altered.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Variant {
    /// Keep one LiDAR frame per `1/rate_hz`.
    pub rate_hz: Option<f64>,
    /// Occlusion windows around the target.
    pub occlusions: Vec<Occlusion>,
    /// How the frames reach the tracker.
    pub delivery: Delivery,
    /// The fusion timing instead of the configuration's (`[fusion] timing`).
    pub timing: Option<Timing>,
    /// Every detection of every sensor moved by a small random offset (the stability check of
    /// issue 15).
    pub perturb: Option<Perturb>,
}

/// Moves every detection's east and north by independent uniform offsets in
/// `[-amplitude_m, amplitude_m]`, drawn from `seed` (per stream, in frame and detection order,
/// so the same seed moves the same detection the same way in every job).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Perturb {
    /// Largest offset per axis, m.
    pub amplitude_m: f64,
    /// The generator's seed.
    pub seed: u64,
}

impl Perturb {
    /// Applies the offsets to the frames of stream number `stream`.
    pub fn apply(&self, frames: &mut [SensorFrame], stream: usize) {
        let mut rng = roadfuse_fusion::synthetic::SplitMix64::new(
            self.seed ^ (stream as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        for f in frames {
            for d in &mut f.detections {
                d.x_m += self.amplitude_m * (2.0 * rng.uniform() - 1.0);
                d.y_m += self.amplitude_m * (2.0 * rng.uniform() - 1.0);
            }
        }
    }
}

/// One pipeline run to score.
#[derive(Debug, Clone)]
pub struct Job {
    /// Index into [`Experiment::runs`].
    pub run: usize,
    /// The tracker configuration.
    pub cfg: TrackerConfig,
    /// The LiDAR variant.
    pub variant: Variant,
}

/// One segment's matches.
#[derive(Debug, Clone)]
pub struct SegmentResult {
    /// Run name.
    pub run: String,
    /// `run/kind`.
    pub label: String,
    /// Approach or depart.
    pub kind: SegmentKind,
    /// The segment.
    pub segment: Segment,
    /// Per reference sample.
    pub matches: Vec<Match>,
    /// The whole-scene sums over the same steps (`None`: the run has no ground truth).
    pub scene: Option<SceneCounts>,
}

/// What one job produced.
#[derive(Debug, Clone)]
pub struct JobOutput {
    /// Per segment of the run.
    pub segments: Vec<SegmentResult>,
    /// Confirmed tracks per step stamp (kept only when asked for).
    pub tracks: Option<BTreeMap<i64, Vec<TrackPoint>>>,
}

/// A loaded dataset with its configuration.
pub struct Experiment {
    /// The dataset folder.
    pub dataset: PathBuf,
    /// The configuration.
    pub loaded: ConfigSet,
    /// Every radar's θ in use, and where it came from (`None`: no file, identity for all).
    pub theta: (CalibrationSet, Option<PathBuf>),
    /// Evaluator settings.
    pub eval: EvalConfig,
    /// Whole-scene evaluator settings.
    pub scene: SceneConfig,
    /// Whole-scene scoring counts a covered vehicle only when some sensor detected it within
    /// this long, ns (`None`: every vehicle in coverage; [`ScoringOptions::scene_seen_within_s`]).
    pub scene_seen_within_ns: Option<i64>,
    /// The runs loaded (the selected splits only).
    pub runs: Vec<RunData>,
    /// Configured sensors whose drivers do not read recordings (no frames offline).
    pub offline_less: Vec<String>,
}

/// Every stream of `run` for `sensors` (each with a driver that reads recordings): what each
/// driver publishes, radars with their own θ from `theta`.
pub fn load_streams(
    dataset: &Path,
    manifest: &Manifest,
    run: &str,
    sensors: &[&SensorSpec],
    theta: &(CalibrationSet, Option<PathBuf>),
) -> Result<Vec<Stream>> {
    let mut streams = Vec::with_capacity(sensors.len());
    for sensor in sensors {
        let Some(source) = StreamSource::of(sensor) else {
            continue;
        };
        let frames = match source {
            StreamSource::Radar => {
                let radar = radar_of(sensor, manifest);
                let t = theta_for(theta, &radar);
                radar_frames_with(dataset, run, &radar, t, sensor.id, sensor.to_centre)
                    .context_with(|| format!("run {run}: {}", sensor.name))?
                    .0
            }
            StreamSource::CvLidar => {
                cv_frames(dataset, run, &CvOptions::default(), sensor.id)
                    .context_with(|| format!("run {run}: {}", sensor.name))?
                    .0
            }
        };
        streams.push(Stream {
            sensor: (*sensor).clone(),
            source,
            frames,
        });
    }
    Ok(streams)
}

/// θ of radar `name` in `set`: the identity when a file was given without one for it (warned).
fn theta_for(set: &(CalibrationSet, Option<PathBuf>), name: &str) -> RadarCalibration {
    match (set.0.theta_of(name), &set.1) {
        (Some(t), _) => t,
        (None, Some(path)) => {
            tracing::warn!(radar = name, file = %path.display(), "no θ for this radar in the calibration file: identity");
            RadarCalibration::default()
        }
        (None, None) => RadarCalibration::default(),
    }
}

/// `run/kind` label of a segment.
pub fn kind_name(k: SegmentKind) -> &'static str {
    match k {
        SegmentKind::Approach => "approach",
        SegmentKind::Depart => "depart",
    }
}

/// The dataset every experiment works on.
#[derive(Debug, Clone)]
pub struct DatasetOptions {
    /// Dataset folder.
    pub dataset: PathBuf,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else `truth/calibration.toml`).
    pub calibration: Option<PathBuf>,
    /// Evaluator settings.
    pub scoring: ScoringOptions,
}

impl DatasetOptions {
    /// Loads the runs of `splits` and θ with the configuration `loaded`, and the evaluator
    /// settings.
    pub fn open(&self, loaded: ConfigSet, splits: &[Split]) -> Result<Experiment> {
        let theta_path = find_calibration(&self.dataset, self.calibration.as_deref());
        let theta = match &theta_path {
            Some(p) => read_calibration_set(p)?,
            None => CalibrationSet::default(),
        };
        let mut exp = Experiment::load(&self.dataset, loaded, splits, (theta, theta_path))?;
        exp.eval = self.scoring.config()?;
        exp.scene = self.scoring.scene_config()?;
        exp.scene_seen_within_ns = self.scoring.scene_seen_within_ns()?;
        Ok(exp)
    }
}

/// The evaluator's settings (paper values by default).
#[derive(Debug, Clone, PartialEq)]
pub struct ScoringOptions {
    /// Evaluation gate g_eval, m.
    pub eval_gate_m: f64,
    /// Consecutive missed samples after which the evaluator may acquire another track.
    pub reacquire_after: u32,
    /// Motion-bin edges on the reference speed, m/s (stationary < a ≤ slow < b ≤ moving).
    pub bin_edges_mps: Vec<f64>,
    /// Whole-scene CLEAR-MOT and IDF1 match threshold, m.
    pub scene_threshold_m: f64,
    /// Whole-scene GOSPA cut-off c, m.
    pub gospa_cutoff_m: f64,
    /// Whole-scene scoring: count a vehicle in coverage only when some sensor detected it within
    /// this many seconds (the ground truth's `detected` column), s; `None`: every vehicle in
    /// coverage, seen or not.
    pub scene_seen_within_s: Option<f64>,
}

impl Default for ScoringOptions {
    fn default() -> Self {
        let scene = SceneConfig::default();
        Self {
            eval_gate_m: 5.0,
            reacquire_after: 10,
            bin_edges_mps: vec![0.3, 2.0],
            scene_threshold_m: scene.match_threshold_m,
            gospa_cutoff_m: scene.gospa_cutoff_m,
            scene_seen_within_s: None,
        }
    }
}

impl ScoringOptions {
    /// The evaluator configuration, every problem listed at once.
    pub fn config(&self) -> Result<EvalConfig> {
        if self.bin_edges_mps.len() != 2 {
            return Err(ExperimentError::Invalid(format!(
                "--bin-edges-mps: expected two edges (e.g. 0.3,2.0), got {}",
                self.bin_edges_mps.len()
            )));
        }
        let cfg = EvalConfig {
            gate_m: self.eval_gate_m,
            reacquire_after: self.reacquire_after,
            bin_edges_mps: [
                self.bin_edges_mps.first().copied().unwrap_or(f64::NAN),
                self.bin_edges_mps.get(1).copied().unwrap_or(f64::NAN),
            ],
        };
        cfg.validate().map_err(|e| {
            ExperimentError::Invalid(format!("evaluator options: {}", e.join("; ")))
        })?;
        Ok(cfg)
    }

    /// The "seen within" rule in ns, or what is wrong with it.
    pub fn scene_seen_within_ns(&self) -> Result<Option<i64>> {
        match self.scene_seen_within_s {
            None => Ok(None),
            Some(s) if s.is_finite() && s > 0.0 && s <= 3600.0 => Ok(Some((s * 1e9) as i64)),
            Some(s) => Err(ExperimentError::Invalid(format!(
                "scene evaluator options: seen within: must be in (0, 3600] s, got {s}"
            ))),
        }
    }

    /// The whole-scene evaluator configuration, every problem listed at once.
    pub fn scene_config(&self) -> Result<SceneConfig> {
        let cfg = SceneConfig {
            match_threshold_m: self.scene_threshold_m,
            gospa_cutoff_m: self.gospa_cutoff_m,
        };
        cfg.validate().map_err(|e| {
            ExperimentError::Invalid(format!("scene evaluator options: {}", e.join("; ")))
        })?;
        Ok(cfg)
    }
}

/// The calibration file to use: the explicit one, else `<dataset>/calibration.toml`, else the
/// simulator's `truth/calibration.toml`.
pub fn find_calibration(dataset: &Path, explicit: Option<&Path>) -> Option<PathBuf> {
    explicit.map(Path::to_path_buf).or_else(|| {
        [
            dataset.join("calibration.toml"),
            dataset.join("truth").join("calibration.toml"),
        ]
        .into_iter()
        .find(|p| p.is_file())
    })
}

/// Reads every radar's θ from a calibration file (either shape, docs/dataset-format.md).
pub fn read_calibration_set(path: &Path) -> Result<CalibrationSet> {
    let text =
        std::fs::read_to_string(path).context_with(|| format!("reading {}", path.display()))?;
    CalibrationSet::from_toml(&text, &path.display().to_string()).map_err(ExperimentError::Invalid)
}

pub use roadfuse_pipeline::nodes::radar_driver::radar_of;

/// Reads θ of the primary radar (the one named `radar`) from a calibration file.
pub fn read_calibration(path: &Path) -> Result<RadarCalibration> {
    let text =
        std::fs::read_to_string(path).context_with(|| format!("reading {}", path.display()))?;
    Ok(
        CalibrationFile::from_toml(&text, &path.display().to_string())
            .map_err(ExperimentError::Invalid)?
            .radar,
    )
}

/// Parses a method list.
pub fn parse_methods(names: &[String]) -> Result<Vec<Method>> {
    names
        .iter()
        .map(|m| {
            Method::parse(m).ok_or_else(|| {
                ExperimentError::Invalid(format!(
                    "--methods: unknown method {m:?}; expected {}",
                    Method::NAMES
                ))
            })
        })
        .collect()
}

fn split_name(split: Split) -> &'static str {
    match split {
        Split::Evaluation => "evaluation",
        Split::Calibration => "calibration",
    }
}

/// Whether `manifest` (of `dataset`) has runs of `split` with segments to score; the error of
/// [`Experiment::scored_runs`] if not, for commands that check before they load the runs.
pub(crate) fn require_scored(dataset: &Path, manifest: &Manifest, split: Split) -> Result<()> {
    let of_split = manifest.runs.iter().filter(|r| r.split == split);
    require_segments(dataset, split, of_split.map(|r| r.segments.len()))
}

/// `Ok` when some run of `split` has a segment (`segments`: the segment counts of the split's
/// runs); else the error for a split without runs, or for one whose runs have no segment.
fn require_segments(
    dataset: &Path,
    split: Split,
    segments: impl IntoIterator<Item = usize>,
) -> Result<()> {
    let mut any_run = false;
    for n in segments {
        if n > 0 {
            return Ok(());
        }
        any_run = true;
    }
    Err(if any_run {
        no_segments(dataset, split)
    } else {
        missing_split(dataset, split)
    })
}

fn no_segments(dataset: &Path, split: Split) -> ExperimentError {
    ExperimentError::Invalid(format!(
        "the {} runs of {} have no segments (dataset.toml, [[run.segment]]): nothing to score",
        split_name(split),
        dataset.display()
    ))
}

/// The error for a dataset without runs of `split`, with how to make some.
fn missing_split(dataset: &Path, split: Split) -> ExperimentError {
    let fix = match split {
        Split::Evaluation => {
            "every run is in the calibration split; simulate with `roadfuse sim --runs N \
             --calibration-runs K` and K < N, or set some runs' `split = \"evaluation\"` in \
             dataset.toml"
        }
        Split::Calibration => {
            "simulate with `roadfuse sim --calibration-runs K` and K > 0, or set some runs' \
             `split = \"calibration\"` in dataset.toml"
        }
    };
    ExperimentError::Invalid(format!(
        "{} has no {} runs: {fix}",
        dataset.display(),
        split_name(split)
    ))
}

/// The split of that name (`evaluation` or `calibration`).
pub fn parse_split(name: &str) -> Result<Split> {
    match name {
        "evaluation" => Ok(Split::Evaluation),
        "calibration" => Ok(Split::Calibration),
        other => Err(ExperimentError::Invalid(format!(
            "unknown split {other:?}; expected evaluation or calibration"
        ))),
    }
}

impl Experiment {
    /// Loads the runs of `splits` with each radar calibrated by its θ in `theta` (identity for
    /// a radar the set has none for, with a warning).
    pub fn load(
        dataset: &Path,
        loaded: ConfigSet,
        splits: &[Split],
        theta: (CalibrationSet, Option<PathBuf>),
    ) -> Result<Self> {
        let manifest =
            Manifest::load(dataset).context_with(|| format!("loading {}", dataset.display()))?;
        let (readable, offline_less): (Vec<_>, Vec<_>) = loaded
            .sensors
            .sensor
            .iter()
            .partition(|s| StreamSource::of(s).is_some());
        let offline_less: Vec<String> = offline_less.iter().map(|s| s.name.clone()).collect();
        if !offline_less.is_empty() {
            tracing::warn!(
                sensors = ?offline_less,
                "these sensors' drivers do not read recordings: the offline experiments run without them"
            );
        }
        if readable.is_empty() {
            return Err(ExperimentError::Invalid(
                "no configured sensor's driver reads recordings (radar-driver, cv-bridge)".into(),
            ));
        }
        let selected: Vec<_> = manifest
            .runs
            .iter()
            .filter(|r| splits.contains(&r.split))
            .collect();
        if selected.is_empty() {
            return Err(match splits {
                [one] => missing_split(dataset, *one),
                _ => ExperimentError::Invalid(format!("{} has no runs", dataset.display())),
            });
        }
        let runs = selected
            .par_iter()
            .map(|run| -> Result<RunData> {
                let streams = load_streams(dataset, &manifest, &run.name, &readable, &theta)?;
                let path = dataset.join(run.target_gnss_path());
                let (fixes, _) = read_records::<TargetFix>(&path, Mode::Strict)
                    .context_with(|| format!("run {}: target GNSS", run.name))?;
                let reference = reference_track(&manifest.site, &fixes);
                let truth = SceneTruth::load(dataset, &run.name)
                    .context_with(|| format!("run {}: ground truth", run.name))?;
                Ok(RunData {
                    name: run.name.clone(),
                    split: run.split,
                    segments: run.segments.clone(),
                    streams,
                    fixes,
                    reference,
                    truth,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            dataset: dataset.to_path_buf(),
            loaded,
            theta,
            eval: EvalConfig::default(),
            scene: SceneConfig::default(),
            scene_seen_within_ns: None,
            runs,
            offline_less,
        })
    }

    /// Indices of the runs of `split`.
    pub fn runs_of(&self, split: Split) -> Vec<usize> {
        (0..self.runs.len())
            .filter(|&i| self.runs[i].split == split)
            .collect()
    }

    /// Indices of the runs of `split` that a score can be drawn from, or an error naming the
    /// dataset when the split has no runs or none of them has a segment (a table of "–" would
    /// otherwise be reported as a result).
    pub fn scored_runs(&self, split: Split) -> Result<Vec<usize>> {
        let runs = self.runs_of(split);
        let segments = runs.iter().map(|&r| self.runs[r].segments.len());
        require_segments(&self.dataset, split, segments)?;
        Ok(runs)
    }

    /// The tracker configuration of a method and tune.
    pub fn config(&self, method: Method, tune: &str) -> Result<TrackerConfig> {
        Ok(self.loaded.resolve(method, tune)?)
    }

    /// Runs one job and scores every segment of its run; `stop` is checked between steps.
    pub fn run_job(
        &self,
        job: &Job,
        keep_tracks: bool,
        stop: &(dyn Fn() -> bool + Sync),
    ) -> Result<JobOutput> {
        let run = &self.runs[job.run];
        let streams = run
            .streams
            .iter()
            // Every stream, as before sensors were configurable: the tracker ignores the
            // batches of sensors the method does not use, and the step grid stays the same.
            .enumerate()
            .map(|(k, s)| {
                let mut frames = s.frames.clone();
                if let Some(p) = &job.variant.perturb {
                    p.apply(&mut frames, k);
                }
                if s.source == StreamSource::CvLidar {
                    if let Some(hz) = job.variant.rate_hz {
                        frames = decimate(frames, hz, LIDAR_PERIOD_NS);
                    }
                    if !job.variant.occlusions.is_empty() {
                        occlude(&mut frames, &job.variant.occlusions, &run.reference);
                    }
                }
                SensorStream {
                    sensor_id: s.sensor.id,
                    name: s.sensor.name.clone(),
                    frames,
                }
            })
            .collect();
        let mut cfg = job.cfg.clone();
        if let Some(t) = job.variant.timing {
            cfg.fusion.timing = t;
        }
        let mut log = Vec::new();
        let (sched, report) = match job.variant.delivery {
            Delivery::Replay => {
                let sched = SchedulerConfig::default();
                let (report, _) = run_in_process(
                    cfg,
                    sched.clone(),
                    streams,
                    PublishOptions::default(),
                    &mut log,
                    stop,
                )
                .context_with(|| format!("run {}", run.name))?;
                (sched, report)
            }
            Delivery::Live {
                slack_ns,
                horizon_ns,
                eager,
            } => {
                let sched = SchedulerConfig {
                    mode: SchedMode::RealTime {
                        speed: 1.0,
                        slack_ns,
                    },
                    horizon_ns,
                    eager,
                    ..SchedulerConfig::default()
                };
                let report = run_simulated_live(cfg, sched.clone(), streams, &mut log, stop)
                    .context_with(|| format!("run {} (simulated live)", run.name))?;
                (sched, report)
            }
        };
        if report.interrupted {
            return Err(ExperimentError::Interrupted);
        }
        self.score_log(job.run, &log, sched.step_ns, keep_tracks, stop)
    }

    /// Scores a track log (the CSV a tracker writes, with steps `step_ns` apart) of run `run`
    /// segment by segment: the target with the sticky evaluator and, where there is ground
    /// truth, the scene. `stop` is checked between samples.
    pub fn score_log(
        &self,
        run: usize,
        log: &[u8],
        step_ns: i64,
        keep_tracks: bool,
        stop: &(dyn Fn() -> bool + Sync),
    ) -> Result<JobOutput> {
        let run = &self.runs[run];
        let tracks = tracks_by_step(log)?;
        let first = tracks.keys().next().copied().unwrap_or(0);
        let mut segments = Vec::with_capacity(run.segments.len());
        let empty: Vec<TrackPoint> = Vec::new();
        let (mut objects, mut truth_points) = (Vec::new(), Vec::new());
        let (mut uncounted, mut dont_care) = (Vec::new(), Vec::new());
        for seg in &run.segments {
            // Every step time inside the segment (steps with no confirmed track included).
            let mut t = first + (seg.start_ns - first).div_euclid(step_ns) * step_ns;
            if t < seg.start_ns {
                t += step_ns;
            }
            let mut samples = Vec::new();
            while t < seg.end_ns {
                if stop() {
                    return Err(ExperimentError::Interrupted);
                }
                if let Some((x, y)) = reference_at(&run.reference, t, REFERENCE_MAX_GAP_NS) {
                    samples.push(RefSample {
                        t_ns: t,
                        x_m: x,
                        y_m: y,
                        speed_mps: speed_at(&run.fixes, t),
                    });
                }
                t += step_ns;
            }
            let at = |t_ns: i64| tracks.get(&t_ns).map_or(empty.as_slice(), Vec::as_slice);
            let matches = match_segment(&self.eval, samples.iter().map(|r| (*r, at(r.t_ns))));
            let scene = run.truth.as_ref().map(|truth| {
                let mut scorer = SceneScorer::new(self.scene);
                for r in &samples {
                    truth.objects_at(
                        r.t_ns,
                        step_ns,
                        self.scene_seen_within_ns,
                        &mut objects,
                        &mut uncounted,
                    );
                    let point = |&(id, x_m, y_m): &(u64, f64, f64)| TruthPoint { id, x_m, y_m };
                    truth_points.clear();
                    truth_points.extend(objects.iter().map(point));
                    dont_care.clear();
                    dont_care.extend(uncounted.iter().map(point));
                    scorer.frame_ignoring(&truth_points, &dont_care, at(r.t_ns));
                }
                scorer.finish()
            });
            segments.push(SegmentResult {
                run: run.name.clone(),
                label: format!("{}/{}", run.name, kind_name(seg.kind)),
                kind: seg.kind,
                segment: *seg,
                matches,
                scene,
            });
        }
        Ok(JobOutput {
            segments,
            tracks: keep_tracks.then_some(tracks),
        })
    }

    /// Runs jobs in parallel, results in the order of the input, reporting
    /// [`Progress::Jobs`] labelled `what`. Ends early with [`ExperimentError::Interrupted`] once
    /// the stop hook is raised (jobs in flight end at their next step).
    pub fn run_jobs(&self, what: &str, jobs: &[Job], hooks: &Hooks<'_>) -> Result<Vec<JobOutput>> {
        let total = jobs.len();
        (hooks.progress)(Progress::Jobs {
            what,
            done: 0,
            total,
        });
        // The count and the call under one lock: the hook sees the counts in order.
        let done = Mutex::new(0usize);
        let stop = hooks.stop;
        let progress = hooks.progress;
        jobs.par_iter()
            .map(|job| {
                if stop() {
                    return Err(ExperimentError::Interrupted);
                }
                let r = self.run_job(job, false, stop);
                let mut d = done
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                *d += 1;
                progress(Progress::Jobs {
                    what,
                    done: *d,
                    total,
                });
                r
            })
            .collect()
    }
}

/// The target's speed at `t_ns` from the nearest GNSS fix at or after it.
fn speed_at(fixes: &[TargetFix], t_ns: i64) -> f64 {
    let i = fixes
        .partition_point(|f| f.t_ns < t_ns)
        .min(fixes.len().saturating_sub(1));
    fixes
        .get(i)
        .map_or(0.0, |f| f.vel_east_mps.hypot(f.vel_north_mps))
}
