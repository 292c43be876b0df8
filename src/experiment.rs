//! The experiment engine behind `eval`, `ablate`, `tune` and `report`: a dataset loaded once
//! (every run's radar and CV-bridge frames at full rate, the target reference), jobs of (run,
//! tracker configuration, LiDAR variant) run in parallel over the cores through the in-process
//! pipeline (the driver and tracker code of the processes over crossbeam channels;
//! `tests/pipeline.rs` proves the track logs identical to the processes'), and the sticky
//! evaluator of `roadfuse-eval` applied to every segment.
//!
//! LiDAR variants reproduce the paper's ablations on the CV bridge's output: decimation to a
//! refresh rate ("LiDAR Sparsity Analysis") and target-specific occlusion windows ("Simulated
//! LiDAR Occlusions"), with the same functions the `cv-bridge` process applies for `--rate-hz`
//! and `--occlude`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::manifest::{Manifest, Segment, SegmentKind, Split};
use roadfuse_data::records::TargetFix;
use roadfuse_data::replay::{SensorFrame, decimate, reference_at, reference_track};
use roadfuse_data::transform::{CalibrationFile, RadarCalibration};
use roadfuse_eval::{EvalConfig, Match, RefSample, TrackPoint, match_segment};
use roadfuse_fusion::config::{Method, SensorKind, SensorSpec, TrackerConfig};
use roadfuse_pipeline::driver::{CvOptions, Occlusion, cv_frames, occlude, radar_frames};
use roadfuse_pipeline::{PublishOptions, SensorStream, run_in_process};
use roadfuse_runtime::scheduler::SchedulerConfig;

use crate::Loaded;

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
    /// The radar driver's frames (calibrated with the experiment's θ).
    pub radar: Vec<SensorFrame>,
    /// The CV bridge's frames at full rate.
    pub lidar: Vec<SensorFrame>,
    /// The target's GNSS fixes.
    pub fixes: Vec<TargetFix>,
    /// The target reference in the ENU frame, `(t_ns, east_m, north_m)`.
    pub reference: Vec<(i64, f64, f64)>,
}

/// How the LiDAR stream of a job is altered.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Variant {
    /// Keep one LiDAR frame per `1/rate_hz`.
    pub rate_hz: Option<f64>,
    /// Occlusion windows around the target.
    pub occlusions: Vec<Occlusion>,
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
    pub loaded: Loaded,
    /// The radar θ in use, and where it came from (`None`: identity).
    pub theta: (RadarCalibration, Option<PathBuf>),
    /// Evaluator settings.
    pub eval: EvalConfig,
    /// The runs loaded (the selected splits only).
    pub runs: Vec<RunData>,
    radar: SensorSpec,
    lidar: SensorSpec,
}

/// `run/kind` label of a segment.
pub fn kind_name(k: SegmentKind) -> &'static str {
    match k {
        SegmentKind::Approach => "approach",
        SegmentKind::Depart => "depart",
    }
}

/// The dataset options every experiment command takes.
#[derive(clap::Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else `truth/calibration.toml`).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Evaluator settings.
    #[command(flatten)]
    pub scoring: ScoringArgs,
}

impl DatasetArgs {
    /// Loads the configuration, the runs of `splits` and θ, with the evaluator settings.
    pub fn open(&self, config_dir: &Path, splits: &[Split]) -> Result<Experiment> {
        let loaded = crate::load(config_dir)?;
        let theta_path = find_calibration(&self.dataset, self.calibration.as_deref());
        let theta = match &theta_path {
            Some(p) => read_calibration(p)?,
            None => Default::default(),
        };
        let mut exp = Experiment::load(&self.dataset, loaded, splits, (theta, theta_path))?;
        exp.eval = self.scoring.config()?;
        Ok(exp)
    }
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
}

impl ScoringArgs {
    /// The evaluator configuration, every problem listed at once.
    pub fn config(&self) -> Result<EvalConfig> {
        if self.bin_edges_mps.len() != 2 {
            bail!(
                "--bin-edges-mps: expected two edges (e.g. 0.3,2.0), got {}",
                self.bin_edges_mps.len()
            );
        }
        let cfg = EvalConfig {
            gate_m: self.eval_gate_m,
            reacquire_after: self.reacquire_after,
            bin_edges_mps: [
                self.bin_edges_mps.first().copied().unwrap_or(f64::NAN),
                self.bin_edges_mps.get(1).copied().unwrap_or(f64::NAN),
            ],
        };
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("evaluator options: {}", e.join("; ")))?;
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

/// Reads θ from a calibration file.
pub fn read_calibration(path: &Path) -> Result<RadarCalibration> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(
        CalibrationFile::from_toml(&text, &path.display().to_string())
            .map_err(anyhow::Error::msg)?
            .radar,
    )
}

/// Parses a comma-separated method list.
pub fn parse_methods(names: &[String]) -> Result<Vec<Method>> {
    names
        .iter()
        .map(|m| {
            Method::parse(m).with_context(|| {
                format!(
                    "--methods: unknown method {m:?}; expected {}",
                    Method::NAMES
                )
            })
        })
        .collect()
}

/// The split named on the command line.
pub fn parse_split(name: &str) -> Result<Split> {
    match name {
        "evaluation" => Ok(Split::Evaluation),
        "calibration" => Ok(Split::Calibration),
        other => bail!("unknown split {other:?}; expected evaluation or calibration"),
    }
}

impl Experiment {
    /// Loads the runs of `splits` with the radar calibrated by `theta`.
    pub fn load(
        dataset: &Path,
        loaded: Loaded,
        splits: &[Split],
        theta: (RadarCalibration, Option<PathBuf>),
    ) -> Result<Self> {
        let manifest =
            Manifest::load(dataset).with_context(|| format!("loading {}", dataset.display()))?;
        let sensor = |kind: SensorKind| loaded.sensors.sensor.iter().find(|s| s.kind == kind);
        let (Some(radar), Some(lidar)) = (sensor(SensorKind::Radar), sensor(SensorKind::Lidar))
        else {
            bail!("the sensors configuration needs a radar and a lidar sensor");
        };
        let (radar, lidar) = (radar.clone(), lidar.clone());
        let selected: Vec<_> = manifest
            .runs
            .iter()
            .filter(|r| splits.contains(&r.split))
            .collect();
        if selected.is_empty() {
            bail!("{} has no runs in the selected split", dataset.display());
        }
        let runs = selected
            .par_iter()
            .map(|run| -> Result<RunData> {
                let (radar_f, _) = radar_frames(dataset, &run.name, theta.0, radar.id)
                    .with_context(|| format!("run {}: radar", run.name))?;
                let (lidar_f, _) = cv_frames(dataset, &run.name, &CvOptions::default(), lidar.id)
                    .with_context(|| format!("run {}: CV bridge", run.name))?;
                let path = dataset.join(run.target_gnss_path());
                let (fixes, _) = read_records::<TargetFix>(&path, Mode::Strict)
                    .with_context(|| format!("run {}: target GNSS", run.name))?;
                let reference = reference_track(&manifest.site, &fixes);
                Ok(RunData {
                    name: run.name.clone(),
                    split: run.split,
                    segments: run.segments.clone(),
                    radar: radar_f,
                    lidar: lidar_f,
                    fixes,
                    reference,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            dataset: dataset.to_path_buf(),
            loaded,
            theta,
            eval: EvalConfig::default(),
            runs,
            radar,
            lidar,
        })
    }

    /// The configured name of the radar or LiDAR sensor.
    pub fn sensor_name(&self, kind: SensorKind) -> String {
        if kind == SensorKind::Radar {
            self.radar.name.clone()
        } else {
            self.lidar.name.clone()
        }
    }

    /// Indices of the runs of `split`.
    pub fn runs_of(&self, split: Split) -> Vec<usize> {
        (0..self.runs.len())
            .filter(|&i| self.runs[i].split == split)
            .collect()
    }

    /// The tracker configuration of a method and tune.
    pub fn config(&self, method: Method, tune: &str) -> Result<TrackerConfig> {
        Ok(self.loaded.resolve(method, tune)?)
    }

    /// Runs one job and scores every segment of its run.
    pub fn run_job(&self, job: &Job, keep_tracks: bool) -> Result<JobOutput> {
        let run = &self.runs[job.run];
        let mut lidar = run.lidar.clone();
        if let Some(hz) = job.variant.rate_hz {
            lidar = decimate(lidar, hz, LIDAR_PERIOD_NS);
        }
        if !job.variant.occlusions.is_empty() {
            occlude(&mut lidar, &job.variant.occlusions, &run.reference);
        }
        let streams = vec![
            SensorStream {
                sensor_id: self.radar.id,
                name: self.radar.name.clone(),
                frames: run.radar.clone(),
            },
            SensorStream {
                sensor_id: self.lidar.id,
                name: self.lidar.name.clone(),
                frames: lidar,
            },
        ];
        let sched = SchedulerConfig::default();
        let mut log = Vec::new();
        let (report, _) = run_in_process(
            job.cfg.clone(),
            sched.clone(),
            streams,
            PublishOptions::default(),
            &mut log,
            &stop_requested,
        )
        .with_context(|| format!("run {}", run.name))?;
        if report.interrupted {
            bail!("interrupted");
        }
        let tracks = tracks_by_step(&log)?;
        let first = tracks.keys().next().copied().unwrap_or(0);
        let step_ns = sched.step_ns;
        let mut segments = Vec::with_capacity(run.segments.len());
        let empty: Vec<TrackPoint> = Vec::new();
        for seg in &run.segments {
            // Every step time inside the segment (steps with no confirmed track included).
            let mut t = first + (seg.start_ns - first).div_euclid(step_ns) * step_ns;
            if t < seg.start_ns {
                t += step_ns;
            }
            let mut samples = Vec::new();
            while t <= seg.end_ns {
                if stop_requested() {
                    bail!("interrupted");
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
            let matches = match_segment(
                &self.eval,
                samples.iter().map(|r| {
                    (
                        *r,
                        tracks.get(&r.t_ns).map_or(empty.as_slice(), Vec::as_slice),
                    )
                }),
            );
            segments.push(SegmentResult {
                run: run.name.clone(),
                label: format!("{}/{}", run.name, kind_name(seg.kind)),
                kind: seg.kind,
                segment: *seg,
                matches,
            });
        }
        Ok(JobOutput {
            segments,
            tracks: keep_tracks.then_some(tracks),
        })
    }

    /// Runs jobs in parallel, in order of the input, drawing a progress bar labelled `what`.
    /// Stops early with an error when `stop` is raised (Ctrl-C).
    pub fn run_jobs(&self, what: &str, jobs: &[Job], stop: &AtomicBool) -> Result<Vec<JobOutput>> {
        let bar = progress_bar(what, jobs.len() as u64);
        let out = jobs
            .par_iter()
            .map(|job| {
                if stop.load(Ordering::Relaxed) {
                    bail!("interrupted");
                }
                let r = self.run_job(job, false);
                bar.inc(1);
                r
            })
            .collect::<Result<Vec<_>>>();
        bar.finish_and_clear();
        out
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

/// Whether a stop was requested (Ctrl-C or SIGTERM, once [`stop_flag`] installed the handler);
/// the stop hook of the in-process pipeline runs.
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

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

/// Confirmed tracks per step stamp, parsed back from a track log.
pub fn tracks_by_step(log: &[u8]) -> Result<BTreeMap<i64, Vec<TrackPoint>>> {
    let text = std::str::from_utf8(log).context("track log is not UTF-8")?;
    let mut out: BTreeMap<i64, Vec<TrackPoint>> = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let field = |k: usize| {
            f.get(k)
                .copied()
                .with_context(|| format!("track log line {}: field {k} missing", i + 1))
        };
        let bad = || format!("track log line {}", i + 1);
        let stamp: i64 = field(1)?.parse().with_context(bad)?;
        let id: u64 = field(2)?.parse().with_context(bad)?;
        let x: f64 = field(3)?.parse().with_context(bad)?;
        let y: f64 = field(4)?.parse().with_context(bad)?;
        out.entry(stamp)
            .or_default()
            .push(TrackPoint { id, x_m: x, y_m: y });
    }
    Ok(out)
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
