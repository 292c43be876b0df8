//! The in-process replay score behind `roadfuse replay`: a dataset's evaluation runs through
//! the drivers' conversions and the tracker in-process, for every method, the confirmed tracks
//! scored against the target vehicle's reference; and the cache folder of the bundled default
//! scenario (generated on first use).
//!
//! The score is a plain nearest-track score (nearest confirmed track within [`GATE_M`] of the
//! interpolated reference at every step inside a segment); the paper's sticky evaluator and
//! its tables are in [`crate::eval`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use hdrhistogram::Histogram;
use roadfuse_data::convert::{SensorFrame, reference_at, reference_track};
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::manifest::{Manifest, Run, Split};
use roadfuse_data::records::TargetFix;
use roadfuse_data::sim::{Summary, ensure_default_scenario};
use roadfuse_data::transform::CalibrationSet;
use roadfuse_fusion::config::{Method, SensorSpec};
use roadfuse_fusion::{SensorBatch, Tracker};
use roadfuse_runtime::config_set::ConfigSet;

use crate::dataset::load_streams;
use crate::error::Context as _;
use crate::{ExperimentError, Hooks, Result, StreamSource, find_calibration, read_calibration_set};

/// Step of the replay, ns (the radar rate, DESIGN §5).
const STEP_NS: i64 = 100_000_000;
/// Evaluation gate, m (paper: g_eval = 5.0 m).
pub const GATE_M: f64 = 5.0;
/// Reference fixes further apart than this are not interpolated across, ns.
const MAX_REFERENCE_GAP_NS: i64 = 100_000_000;

/// The cache folder of the default scenario: `$ROADFUSE_CACHE_DIR`, else
/// `$XDG_CACHE_HOME/roadfuse`, else `~/.cache/roadfuse`, else `./.roadfuse-cache`.
pub fn cache_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("ROADFUSE_CACHE_DIR") {
        return PathBuf::from(d);
    }
    if let Some(d) = std::env::var_os("XDG_CACHE_HOME") {
        return PathBuf::from(d).join("roadfuse");
    }
    if let Some(h) = std::env::var_os("HOME") {
        return PathBuf::from(h).join(".cache").join("roadfuse");
    }
    PathBuf::from(".roadfuse-cache")
}

/// The default scenario in [`cache_dir`], generated with `threads` workers on first use: its
/// folder, and the generation summary when it was generated now.
pub fn default_scenario(threads: usize) -> Result<(PathBuf, Option<Summary>)> {
    let cache = cache_dir();
    ensure_default_scenario(&cache, threads)
        .context_with(|| format!("preparing the default scenario in {}", cache.display()))
}

/// Where θ comes from, and every radar's θ.
fn calibration(
    dataset: &Path,
    explicit: Option<&Path>,
) -> Result<(String, (CalibrationSet, Option<PathBuf>))> {
    match find_calibration(dataset, explicit) {
        Some(p) => Ok((
            p.display().to_string(),
            (read_calibration_set(&p)?, Some(p)),
        )),
        None => {
            tracing::warn!("no radar calibration found; using the identity");
            Ok(("none: identity".into(), (CalibrationSet::default(), None)))
        }
    }
}

#[derive(Default, Clone)]
struct SegmentScore {
    sq: f64,
    abs: f64,
    matched: usize,
    samples: usize,
}

/// Step times of `Tracker::step`: a fixed-size histogram (ns, 3 significant digits), so a run
/// of any length (a far-future row makes billions of steps) costs the same memory.
struct StepTimes(Histogram<u64>);

/// Largest step time recorded, ns (longer ones are recorded as this): one hour.
const STEP_TIME_MAX_NS: u64 = 3_600_000_000_000;

impl StepTimes {
    fn new() -> Self {
        let mut h = Histogram::new_with_bounds(1, STEP_TIME_MAX_NS, 3)
            .expect("constant histogram bounds are valid");
        h.auto(false);
        Self(h)
    }

    fn record_ns(&mut self, ns: u64) {
        self.0.saturating_record(ns.clamp(1, STEP_TIME_MAX_NS));
    }

    fn merge(&mut self, other: &Self) {
        // Same bounds on both sides: adding cannot fail.
        let _ = self.0.add(&other.0);
    }

    /// The `q` quantile in µs (0 without samples).
    fn quantile_us(&self, q: f64) -> f64 {
        if self.0.is_empty() {
            return 0.0;
        }
        self.0.value_at_quantile(q) as f64 * 1e-3
    }
}

/// A jump over more than this many empty steps is taken in one go while the tracker has no
/// track (an empty step on an empty tracker changes nothing but its stamp).
const MAX_EMPTY_STEPS: i64 = 32;

struct MethodScore {
    segments: Vec<SegmentScore>,
    step_times: StepTimes,
    confirmed_max: usize,
}

#[allow(clippy::too_many_arguments)]
fn run_method(
    loaded: &ConfigSet,
    method: Method,
    tune: &str,
    frames: &[SensorFrame],
    order: &[u16],
    run: &Run,
    reference: &[(i64, f64, f64)],
    stop: &dyn Fn() -> bool,
) -> Result<MethodScore> {
    let mut tracker = Tracker::new(loaded.resolve(method, tune)?)?;
    let mut out = MethodScore {
        segments: vec![SegmentScore::default(); run.segments.len()],
        step_times: StepTimes::new(),
        confirmed_max: 0,
    };
    let mut batches: Vec<SensorBatch<'_>> = Vec::with_capacity(32);
    // Steps t_k = t0 + kΔ on the Δ grid from the first frame: step k takes the frames with
    // t_{k−1} < stamp ≤ t_k in (stamp, sensor order, position) order — the scheduler contract,
    // computed lazily so that a gap in the data costs no memory.
    let rank = |id: u16| order.iter().position(|s| *s == id).unwrap_or(usize::MAX);
    let mut idx: Vec<usize> = (0..frames.len()).collect();
    idx.sort_by_key(|&i| (frames[i].stamp_ns, rank(frames[i].sensor_id), i));
    let Some(&first) = idx.first() else {
        return Ok(out);
    };
    let grid = |t: i64| {
        let c = t.div_euclid(STEP_NS) * STEP_NS;
        if c < t { c.saturating_add(STEP_NS) } else { c }
    };
    let mut t_k = grid(frames[first].stamp_ns);
    let mut p = 0;
    while p < idx.len() {
        if stop() {
            return Err(ExperimentError::Interrupted);
        }
        let target = grid(frames[idx[p]].stamp_ns);
        if tracker.all_tracks().is_empty() && target.saturating_sub(t_k) > MAX_EMPTY_STEPS * STEP_NS
        {
            t_k = target;
        }
        let start_p = p;
        while p < idx.len() && frames[idx[p]].stamp_ns <= t_k {
            p += 1;
        }
        batches.clear();
        batches.extend(idx[start_p..p].iter().map(|&i| SensorBatch {
            sensor_id: frames[i].sensor_id,
            stamp_ns: frames[i].stamp_ns,
            detections: &frames[i].detections,
        }));
        let start = Instant::now();
        let tracks = tracker.step(t_k, &batches)?;
        out.step_times
            .record_ns(u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX));
        out.confirmed_max = out.confirmed_max.max(tracks.len());
        let t_step = t_k;
        t_k = t_k.saturating_add(STEP_NS);
        let t_k = t_step;
        let Some(seg) = run
            .segments
            .iter()
            .position(|s| (s.start_ns..=s.end_ns).contains(&t_k))
        else {
            continue;
        };
        let Some((re, rn)) = reference_at(reference, t_k, MAX_REFERENCE_GAP_NS) else {
            continue;
        };
        let s = &mut out.segments[seg];
        s.samples += 1;
        let best = tracks
            .iter()
            .map(|k| (k.estimate.x[0] - re).hypot(k.estimate.x[1] - rn))
            .fold(f64::INFINITY, f64::min);
        if best <= GATE_M {
            s.matched += 1;
            s.sq += best * best;
            s.abs += best;
        }
    }
    Ok(out)
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len().max(1) as f64;
    let m = xs.iter().sum::<f64>() / n;
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, v.sqrt())
}

/// One method's replay score over every run replayed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ReplayRow {
    /// The method.
    pub method: Method,
    /// Segments scored.
    pub segments: usize,
    /// Mean over segments (with a match) of the segment RMSE, m.
    pub rmse_mean_m: f64,
    /// Standard deviation of the segment RMSE, m.
    pub rmse_std_m: f64,
    /// Mean over segments (with a match) of the segment MAE, m.
    pub mae_mean_m: f64,
    /// Mean over segments of the match rate.
    pub match_rate_mean: f64,
    /// Most confirmed tracks after one step.
    pub confirmed_max: usize,
    /// Median wall time of `Tracker::step`, µs.
    pub step_p50_us: f64,
    /// 99th percentile of it, µs.
    pub step_p99_us: f64,
}

/// A dataset ready to replay: its runs, θ and the sensors' ids and order.
#[derive(Debug)]
pub struct Replay {
    /// The dataset folder.
    pub dataset: PathBuf,
    /// Where θ came from (a path, or `none: identity`).
    pub calibration_origin: String,
    manifest: Manifest,
    theta: (CalibrationSet, Option<PathBuf>),
    sensors: Vec<SensorSpec>,
    order: Vec<u16>,
    runs: Vec<Run>,
}

impl Replay {
    /// The provenance of this replay's results with `loaded` (the configuration it runs).
    pub fn provenance(&self, loaded: &ConfigSet) -> Result<crate::provenance::ResultProvenance> {
        crate::provenance::of_parts(&self.dataset, loaded, &self.theta, None)
    }

    /// Loads the manifest and θ (`calibration`, else the dataset's file, else the identity) and
    /// selects `run`, else every evaluation run.
    pub fn prepare(
        loaded: &ConfigSet,
        dataset: &Path,
        run: Option<&str>,
        calibration_file: Option<&Path>,
    ) -> Result<Self> {
        let manifest = Manifest::load(dataset)
            .context_with(|| format!("loading dataset {}", dataset.display()))?;
        let (calibration_origin, theta) = calibration(dataset, calibration_file)?;
        // Every configured sensor whose driver reads recordings.
        let sensors: Vec<SensorSpec> = loaded
            .sensors
            .sensor
            .iter()
            .filter(|s| StreamSource::of(s).is_some())
            .cloned()
            .collect();
        if sensors.is_empty() {
            return Err(ExperimentError::Invalid(
                "no configured sensor's driver reads recordings (radar-driver, cv-bridge)".into(),
            ));
        }
        let mut order: Vec<_> = loaded.sensors.sensor.iter().collect();
        order.sort_by_key(|s| s.order);
        let order: Vec<u16> = order.iter().map(|s| s.id).collect();
        let runs: Vec<Run> = match run {
            Some(name) => vec![
                manifest
                    .runs
                    .iter()
                    .find(|r| r.name == name)
                    .cloned()
                    .ok_or_else(|| {
                        ExperimentError::Invalid(format!(
                            "no run {name:?} in {}",
                            dataset.display()
                        ))
                    })?,
            ],
            None => manifest
                .runs
                .iter()
                .filter(|r| r.split == Split::Evaluation)
                .cloned()
                .collect(),
        };
        if runs.is_empty() {
            return Err(ExperimentError::Invalid(format!(
                "{} has no evaluation runs",
                dataset.display()
            )));
        }
        Ok(Self {
            dataset: dataset.to_path_buf(),
            calibration_origin,
            manifest,
            theta,
            sensors,
            order,
            runs,
        })
    }

    /// Runs selected.
    pub fn runs(&self) -> usize {
        self.runs.len()
    }

    /// Replays every selected run with every method that has a table in `tune`, in
    /// [`Method::ALL`] order; the stop hook ends it between two steps.
    pub fn run(&self, loaded: &ConfigSet, tune: &str, hooks: &Hooks<'_>) -> Result<Vec<ReplayRow>> {
        let site = &self.manifest.site;
        let mut per_method: Vec<(Method, Vec<SegmentScore>, StepTimes, usize)> = Vec::new();
        for run in &self.runs {
            let sensors: Vec<&SensorSpec> = self.sensors.iter().collect();
            let streams = load_streams(
                &self.dataset,
                &self.manifest,
                &run.name,
                &sensors,
                &self.theta,
            )?;
            let frames: Vec<SensorFrame> = streams.into_iter().flat_map(|s| s.frames).collect();
            let path = self.dataset.join(run.target_gnss_path());
            let (fixes, _) = read_records::<TargetFix>(&path, Mode::Strict)
                .context_with(|| format!("run {}: target GNSS", run.name))?;
            let reference = reference_track(site, &fixes);
            for method in Method::ALL {
                if !loaded
                    .methods
                    .tune
                    .get(tune)
                    .is_some_and(|t| t.contains_key(method.name()))
                {
                    continue;
                }
                let r = run_method(
                    loaded,
                    method,
                    tune,
                    &frames,
                    &self.order,
                    run,
                    &reference,
                    hooks.stop,
                )?;
                match per_method.iter_mut().find(|m| m.0 == method) {
                    Some(m) => {
                        m.1.extend(r.segments);
                        m.2.merge(&r.step_times);
                        m.3 = m.3.max(r.confirmed_max);
                    }
                    None => per_method.push((method, r.segments, r.step_times, r.confirmed_max)),
                }
            }
        }
        Ok(per_method
            .into_iter()
            .map(|(method, segs, step_times, confirmed_max)| {
                let matched = || segs.iter().filter(|s| s.matched > 0);
                let rmse: Vec<f64> = matched()
                    .map(|s| (s.sq / s.matched as f64).sqrt())
                    .collect();
                let mae: Vec<f64> = matched().map(|s| s.abs / s.matched as f64).collect();
                let rate: Vec<f64> = segs
                    .iter()
                    .map(|s| s.matched as f64 / s.samples.max(1) as f64)
                    .collect();
                let (rmse_mean_m, rmse_std_m) = mean_std(&rmse);
                ReplayRow {
                    method,
                    segments: segs.len(),
                    rmse_mean_m,
                    rmse_std_m,
                    mae_mean_m: mean_std(&mae).0,
                    match_rate_mean: mean_std(&rate).0,
                    confirmed_max,
                    step_p50_us: step_times.quantile_us(0.5),
                    step_p99_us: step_times.quantile_us(0.99),
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_times_are_bounded_and_keep_the_percentiles() {
        let mut t = StepTimes::new();
        let size = t.0.distinct_values();
        // One million steps of 1..=1000 µs, and a few absurd values.
        for i in 0..1_000_000u64 {
            t.record_ns((i % 1000 + 1) * 1_000);
        }
        t.record_ns(0);
        t.record_ns(u64::MAX);
        assert_eq!(
            t.0.distinct_values(),
            size,
            "fixed-size: no growth per sample"
        );
        assert_eq!(t.0.len(), 1_000_002);
        // Exact p50 and p99 of the uniform 1..=1000 µs are 500 and 990 µs; the histogram keeps
        // 3 significant digits (the printed figures have 0.1 µs resolution at most).
        assert!(
            (t.quantile_us(0.5) - 500.0).abs() <= 500.0 * 2e-3,
            "{}",
            t.quantile_us(0.5)
        );
        assert!(
            (t.quantile_us(0.99) - 990.0).abs() <= 990.0 * 2e-3,
            "{}",
            t.quantile_us(0.99)
        );
        let mut m = StepTimes::new();
        m.merge(&t);
        assert_eq!(m.0.len(), t.0.len());
        assert_eq!(StepTimes::new().quantile_us(0.5), 0.0);
    }
}
