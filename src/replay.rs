//! `roadfuse replay`: the default job. Replays a dataset's evaluation runs through the drivers'
//! conversions and the tracker in-process, for every method, and scores the confirmed tracks
//! against the target vehicle's reference. With no `--dataset` it uses the bundled default
//! scenario, generated on first use into the cache folder.
//!
//! The score is a plain nearest-track score (nearest confirmed track within 5 m of the
//! interpolated reference at every step inside a segment); the paper's sticky evaluator and its
//! tables come with `roadfuse eval`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use roadfuse_data::csvio::Mode;
use roadfuse_data::manifest::{Manifest, Run, Split, load_run};
use roadfuse_data::replay::{
    CvConverter, DEFAULT_MIN_CONFIDENCE, RadarConverter, SensorFrame, reference_at, reference_track,
};
use roadfuse_data::sim::ensure_default_scenario;
use roadfuse_data::transform::RadarCalibration;
use roadfuse_fusion::config::{Method, SensorKind};
use roadfuse_fusion::{SensorBatch, Tracker};

use crate::{Loaded, load, print_sim_summary};

/// Options of `roadfuse replay`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ReplayArgs {
    /// Dataset folder (default: the bundled default scenario).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Only this run (default: every evaluation run).
    #[arg(long)]
    pub run: Option<String>,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Radar calibration θ (TOML with a `[radar]` table: dx_m, dy_m, yaw_rad, dt_ns). Default:
    /// `<dataset>/calibration.toml`, else the simulator's `truth/calibration.toml`.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
}

/// Step of the replay, ns (the radar rate, DESIGN §5).
const STEP_NS: i64 = 100_000_000;
/// Evaluation gate, m (paper: g_eval = 5.0 m).
const GATE_M: f64 = 5.0;
/// Reference fixes further apart than this are not interpolated across, ns.
const MAX_REFERENCE_GAP_NS: i64 = 100_000_000;
/// CV poses further apart than this are not interpolated across, ns.
const MAX_POSE_GAP_NS: i64 = 100_000_000;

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

/// Where θ comes from, and θ.
fn calibration(dataset: &Path, explicit: Option<&Path>) -> Result<(String, RadarCalibration)> {
    match crate::experiment::find_calibration(dataset, explicit) {
        Some(p) => Ok((
            p.display().to_string(),
            crate::experiment::read_calibration(&p)?,
        )),
        None => {
            tracing::warn!("no radar calibration found; using the identity");
            Ok(("none: identity".into(), RadarCalibration::default()))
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

struct MethodResult {
    segments: Vec<SegmentScore>,
    step_times: StepTimes,
    confirmed_max: usize,
}

fn run_method(
    loaded: &Loaded,
    method: Method,
    tune: &str,
    frames: &[SensorFrame],
    order: &[u16],
    run: &Run,
    reference: &[(i64, f64, f64)],
) -> Result<MethodResult> {
    let mut tracker = Tracker::new(loaded.resolve(method, tune)?)?;
    let mut out = MethodResult {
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
        if crate::experiment::stop_requested() {
            bail!("interrupted");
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

/// Runs the replay job.
pub fn replay(config_dir: &Path, args: &ReplayArgs) -> Result<()> {
    // Ctrl-C/SIGTERM ends the replay between two steps.
    crate::experiment::stop_flag();
    let loaded = load(config_dir)?;
    let dataset = match &args.dataset {
        Some(d) => d.clone(),
        None => {
            let cache = cache_dir();
            let threads = std::thread::available_parallelism().map_or(1, usize::from);
            let start = Instant::now();
            let (dir, generated) = ensure_default_scenario(&cache, threads).with_context(|| {
                format!("preparing the default scenario in {}", cache.display())
            })?;
            match generated {
                Some(summary) => {
                    println!("default scenario generated (first use):");
                    print_sim_summary(&dir, &summary, start.elapsed().as_secs_f64());
                }
                None => println!("default scenario: {} (cached)", dir.display()),
            }
            dir
        }
    };
    let manifest = Manifest::load(&dataset)
        .with_context(|| format!("loading dataset {}", dataset.display()))?;
    let (cal_origin, theta) = calibration(&dataset, args.calibration.as_deref())?;
    let sensor_id = |kind: SensorKind| {
        loaded
            .sensors
            .sensor
            .iter()
            .find(|s| s.kind == kind)
            .map(|s| s.id)
    };
    let (Some(radar_id), Some(lidar_id)) =
        (sensor_id(SensorKind::Radar), sensor_id(SensorKind::Lidar))
    else {
        bail!("the sensors configuration needs a radar and a lidar sensor for replay");
    };
    let mut order: Vec<_> = loaded.sensors.sensor.iter().collect();
    order.sort_by_key(|s| s.order);
    let order: Vec<u16> = order.iter().map(|s| s.id).collect();
    let runs: Vec<&Run> = match &args.run {
        Some(name) => vec![
            manifest
                .runs
                .iter()
                .find(|r| &r.name == name)
                .with_context(|| format!("no run {name:?} in {}", dataset.display()))?,
        ],
        None => manifest
            .runs
            .iter()
            .filter(|r| r.split == Split::Evaluation)
            .collect(),
    };
    if runs.is_empty() {
        bail!("{} has no evaluation runs", dataset.display());
    }
    let site = &manifest.site;
    println!(
        "\nreplaying {} run(s) of {} in-process; radar calibration: {cal_origin}",
        runs.len(),
        dataset.display()
    );
    let mut per_method: Vec<(Method, Vec<SegmentScore>, StepTimes, usize)> = Vec::new();
    for run in &runs {
        let data = load_run(&dataset, run, Mode::Strict)?;
        let mut stats = Default::default();
        let mut frames = match &data.radar {
            Some(objects) => RadarConverter::new(site, theta, radar_id).frames(objects, &mut stats),
            None => Vec::new(),
        };
        let cv = CvConverter::new(
            site,
            &data.cv_gnss,
            DEFAULT_MIN_CONFIDENCE,
            MAX_POSE_GAP_NS,
            lidar_id,
        )
        .with_context(|| format!("run {}: CV GNSS", run.name))?;
        frames.extend(cv.frames(&data.lidar, &mut stats));
        tracing::debug!(run = %run.name, ?stats, "converted");
        let reference = reference_track(site, &data.target_gnss);
        for method in Method::ALL {
            if !loaded
                .methods
                .tune
                .get(&args.tune)
                .is_some_and(|t| t.contains_key(method.name()))
            {
                continue;
            }
            let r = run_method(
                &loaded, method, &args.tune, &frames, &order, run, &reference,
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
    println!(
        "\n{:<6} {:>4} {:>14} {:>8} {:>7} {:>9} {:>10} {:>10}",
        "method", "segs", "RMSE [m] (std)", "MAE [m]", "match", "max conf", "step p50", "step p99"
    );
    for (method, segs, step_times, confirmed_max) in per_method {
        let rmse: Vec<f64> = segs
            .iter()
            .filter(|s| s.matched > 0)
            .map(|s| (s.sq / s.matched as f64).sqrt())
            .collect();
        let mae: Vec<f64> = segs
            .iter()
            .filter(|s| s.matched > 0)
            .map(|s| s.abs / s.matched as f64)
            .collect();
        let rate: Vec<f64> = segs
            .iter()
            .map(|s| s.matched as f64 / s.samples.max(1) as f64)
            .collect();
        let (rmse_m, rmse_s) = mean_std(&rmse);
        let pct = |q: f64| step_times.quantile_us(q);
        println!(
            "{:<6} {:>4} {:>7.2} ({:>4.2}) {:>8.2} {:>7.3} {:>9} {:>7.1} µs {:>7.1} µs",
            method.name(),
            segs.len(),
            rmse_m,
            rmse_s,
            mean_std(&mae).0,
            mean_std(&rate).0,
            confirmed_max,
            pct(0.5),
            pct(0.99)
        );
    }
    println!(
        "\nRMSE, MAE and match rate: averaged over segments; each step inside a segment, the nearest"
    );
    println!(
        "confirmed track within {GATE_M} m of the interpolated target reference (not the paper's sticky"
    );
    println!(
        "evaluator, which comes with `roadfuse eval`). Step times are wall clock of Tracker::step."
    );
    Ok(())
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
