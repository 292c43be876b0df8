//! The scaling benchmark (`roadfuse bench scaling`): `Tracker::step` cost against the number of
//! tracks and detections.
//!
//! For every method (SEKF, AEKF by default), every sensor count (2 and 4 by default) and every
//! size `n` doubling from `--min-tracks` to `--max-tracks` (8, 16, …, 2048), a tracker is warmed
//! up on the shared synthetic scene ([`roadfuse_fusion::synthetic`]) with `n` targets, each seen
//! by every sensor in every frame (detection probability 1, no clutter), so that a step has `n`
//! live tracks and `n` detections per sensor; that is checked, before and after the timed steps.
//! Then each of `--steps` steps is timed on its own with [`Instant`] (scene generation is not
//! timed), and the median, p99, mean and maximum are reported with the ratio of the median to the
//! previous doubling's (≈ 2 when the cost grows linearly) and the cost per track.
//!
//! The sensors are the bench's own: `N` sensors are ⌈N/2⌉ radars and ⌊N/2⌋ LiDARs (ids 1, 2, …
//! alternating radar, LiDAR; radars first in the SEKF order, as the paper updates radar before
//! LiDAR). Limits, priors, association options and the method tables come from `tracker.toml`
//! and `methods.toml` in `--config-dir`; the track and detection capacities are raised to fit
//! `n` (`max_tracks` at least `4n`).
//!
//! Output ([`run`]): the [`Report`], its text tables ([`tables`]: one per (method, sensors) and
//! the summary ratio of the step cost at 1024 tracks to that at 32 tracks (≤ 40 is near-linear; exact
//! linear growth gives 32), and `scaling.png` with `scaling.svg` next to it (log-log, one line
//! per method and sensor count) and `scaling.json` (every row) in [`Options::out`].

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use roadfuse_fusion::config::{
    self, CoordinateFrame, Coverage, DriverSpec, Method, SensorSpec, SensorsFile, TrackerConfig,
};
use roadfuse_fusion::synthetic::{Scene, SceneConfig, SensorModel};
use roadfuse_fusion::{SensorBatch, Tracker};
use roadfuse_plot::{LineChart, Series, line_chart};
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_wire::Detection;
use serde::{Deserialize, Serialize};

/// Largest `--max-tracks`: the detections-per-batch limit of `tracker.toml` (2^16).
const MAX_SIZE: usize = 1 << 16;
/// Most sensors per step.
const MAX_SENSORS: usize = 16;
/// The sizes of the summary ratio: step cost at `SUMMARY_HI` tracks over that at `SUMMARY_LO`.
const SUMMARY_LO: usize = 32;
/// See [`SUMMARY_LO`].
const SUMMARY_HI: usize = 1024;
/// Summary ratios up to this count as near-linear (exactly linear is `SUMMARY_HI / SUMMARY_LO`).
const NEAR_LINEAR_MAX: f64 = 40.0;

/// Options of the scaling benchmark (the defaults are `roadfuse bench scaling`'s); the messages
/// of a bad option name its command-line flag.
#[derive(Debug, Clone)]
pub struct Options {
    /// Smallest size: tracks = targets = detections per sensor. Sizes double from here.
    pub min_tracks: usize,
    /// Largest size (inclusive; at most 65536).
    pub max_tracks: usize,
    /// Sensor counts (1 to 16). N sensors are ⌈N/2⌉ radars and ⌊N/2⌋ LiDARs.
    pub sensors: Vec<usize>,
    /// Methods: sekf, aekf (the single-sensor presets lidar and radar also run).
    pub methods: Vec<String>,
    /// Timed steps per configuration; each step is timed on its own.
    pub steps: usize,
    /// Untimed steps before timing, from an empty tracker.
    pub warmup: usize,
    /// Parameter tune from methods.toml.
    pub tune: String,
    /// Seed of the synthetic scene.
    pub seed: u64,
    /// Output folder for scaling.png and scaling.json (created).
    pub out: PathBuf,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            min_tracks: 8,
            max_tracks: 2048,
            sensors: vec![2, 4],
            methods: vec!["sekf".into(), "aekf".into()],
            steps: 200,
            warmup: 30,
            tune: "full".into(),
            seed: 2026,
            out: PathBuf::from("out/bench-scaling"),
        }
    }
}

/// What [`run`] reports while it runs.
#[derive(Debug)]
pub enum Progress<'a> {
    /// The plan: configurations, sizes, steps of each.
    Plan {
        /// Configurations to measure.
        configs: usize,
        /// Smallest size.
        min: usize,
        /// Largest size.
        max: usize,
        /// Steps in all (warm-up and timed, every configuration).
        total_steps: usize,
    },
    /// A configuration starts.
    Measuring {
        /// The method.
        method: Method,
        /// Sensors.
        sensors: usize,
        /// Tracks.
        tracks: usize,
    },
    /// One step is done.
    Step,
    /// A configuration is measured.
    Measured(&'a Row),
}

/// One measured configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Method preset.
    pub method: String,
    /// Sensors per step.
    pub sensors: usize,
    /// Live (confirmed) tracks during the timed steps.
    pub tracks: usize,
    /// Detections per sensor per step.
    pub detections_per_sensor: usize,
    /// Timed steps.
    pub steps: usize,
    /// Median step cost, µs.
    pub median_us: f64,
    /// 99th percentile (nearest rank) of the step cost, µs.
    pub p99_us: f64,
    /// Mean step cost, µs.
    pub mean_us: f64,
    /// Largest step cost, µs.
    pub max_us: f64,
    /// Median over the previous doubling's median (`None` for the first size); ≈ 2 is linear.
    pub ratio_per_doubling: Option<f64>,
    /// Median step cost per track, µs.
    pub us_per_track: f64,
}

/// The summary of one (method, sensors) series.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Method preset.
    pub method: String,
    /// Sensors per step.
    pub sensors: usize,
    /// The smaller size of the ratio.
    pub tracks_lo: usize,
    /// The larger size of the ratio.
    pub tracks_hi: usize,
    /// Median step cost at `tracks_hi` over that at `tracks_lo`.
    pub ratio: f64,
    /// Whether `ratio` is at most the near-linear bound.
    pub near_linear: bool,
}

/// The whole result (`scaling.json`, and stdout with `--json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Parameter tune.
    pub tune: String,
    /// Scene seed.
    pub seed: u64,
    /// Untimed steps per configuration.
    pub warmup_steps: usize,
    /// Timed steps per configuration.
    pub timed_steps: usize,
    /// Near-linear bound on the summary ratio.
    pub near_linear_max: f64,
    /// Every measured configuration, series by series, sizes ascending.
    pub rows: Vec<Row>,
    /// One per series where both summary sizes were measured.
    pub summaries: Vec<Summary>,
}

/// Statistics of one configuration's step costs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepStats {
    /// Median, µs (the mean of the two middle samples for an even count).
    pub median_us: f64,
    /// 99th percentile by nearest rank (the ⌈0.99·N⌉-th smallest sample), µs.
    pub p99_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
}

/// Median, p99, mean and maximum of step costs in ns (sorted in place); `None` when empty.
pub fn step_stats(samples_ns: &mut [u64]) -> Option<StepStats> {
    let n = samples_ns.len();
    if n == 0 {
        return None;
    }
    samples_ns.sort_unstable();
    let us = |ns: u64| ns as f64 * 1e-3;
    let median_us = if !n.is_multiple_of(2) {
        us(samples_ns[n / 2])
    } else {
        0.5 * (us(samples_ns[n / 2 - 1]) + us(samples_ns[n / 2]))
    };
    // Nearest rank: the smallest sample with at least 99 % of the samples at or below it.
    let rank = (99 * n).div_ceil(100).max(1);
    let total_ns: u128 = samples_ns.iter().map(|&v| u128::from(v)).sum();
    Some(StepStats {
        median_us,
        p99_us: us(samples_ns[rank - 1]),
        mean_us: total_ns as f64 * 1e-3 / n as f64,
        max_us: us(samples_ns[n - 1]),
    })
}

/// The sizes from `min` doubling while at most `max`.
pub fn doublings(min: usize, max: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut n = min;
    while n >= 1 && n <= max {
        out.push(n);
        match n.checked_mul(2) {
            Some(next) => n = next,
            None => break,
        }
    }
    out
}

/// For `(size, median)` points in ascending size order: each median over the previous one when
/// the previous size is exactly half, else `None` (and `None` for the first point).
pub fn ratios_per_doubling(points: &[(usize, f64)]) -> Vec<Option<f64>> {
    points
        .iter()
        .enumerate()
        .map(|(i, &(n, median))| {
            let &(prev_n, prev_median) = points.get(i.checked_sub(1)?)?;
            (prev_n.checked_mul(2) == Some(n) && prev_median > 0.0).then(|| median / prev_median)
        })
        .collect()
}

/// The median at size `hi` over the median at size `lo`, when both were measured.
pub fn cost_ratio(points: &[(usize, f64)], lo: usize, hi: usize) -> Option<f64> {
    let at = |n: usize| points.iter().find(|p| p.0 == n).map(|p| p.1);
    let (a, b) = (at(lo)?, at(hi)?);
    (a > 0.0).then(|| b / a)
}

/// Fills in `ratio_per_doubling` and `us_per_track` of one series' rows (ascending sizes) and
/// returns its summary when both summary sizes are present.
pub fn finish_series(rows: &mut [Row]) -> Option<Summary> {
    let points: Vec<(usize, f64)> = rows.iter().map(|r| (r.tracks, r.median_us)).collect();
    for (row, ratio) in rows.iter_mut().zip(ratios_per_doubling(&points)) {
        row.ratio_per_doubling = ratio;
        row.us_per_track = row.median_us / row.tracks.max(1) as f64;
    }
    let first = rows.first()?;
    let ratio = cost_ratio(&points, SUMMARY_LO, SUMMARY_HI)?;
    Some(Summary {
        method: first.method.clone(),
        sensors: first.sensors,
        tracks_lo: SUMMARY_LO,
        tracks_hi: SUMMARY_HI,
        ratio,
        near_linear: ratio <= NEAR_LINEAR_MAX,
    })
}

/// The checked options.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    sizes: Vec<usize>,
    sensors: Vec<usize>,
    methods: Vec<Method>,
}

fn plan(args: &Options) -> Result<Plan> {
    ensure!(
        args.min_tracks >= 1,
        "--min-tracks must be at least 1, got {}",
        args.min_tracks
    );
    ensure!(
        args.max_tracks >= args.min_tracks,
        "--max-tracks {} is below --min-tracks {}",
        args.max_tracks,
        args.min_tracks
    );
    ensure!(
        args.max_tracks <= MAX_SIZE,
        "--max-tracks must be at most {MAX_SIZE} (the detections-per-batch limit), got {}",
        args.max_tracks
    );
    ensure!(
        args.steps >= 1,
        "--steps must be at least 1, got {}",
        args.steps
    );
    ensure!(
        args.warmup >= 1,
        "--warmup must be at least 1, got {}",
        args.warmup
    );
    ensure!(
        !args.sensors.is_empty(),
        "--sensors needs at least one count"
    );
    for (i, &s) in args.sensors.iter().enumerate() {
        ensure!(
            (1..=MAX_SENSORS).contains(&s),
            "--sensors: {s} sensors are not supported; use 1 to {MAX_SENSORS}"
        );
        ensure!(
            !args.sensors[..i].contains(&s),
            "--sensors: {s} is listed twice"
        );
    }
    ensure!(
        !args.methods.is_empty(),
        "--methods needs at least one method"
    );
    let mut methods = Vec::with_capacity(args.methods.len());
    for name in &args.methods {
        let Some(m) = Method::parse(name.trim()) else {
            bail!(
                "--methods: unknown method {name:?}; expected one of {}",
                Method::NAMES
            );
        };
        ensure!(!methods.contains(&m), "--methods: {m} is listed twice");
        methods.push(m);
    }
    Ok(Plan {
        sizes: doublings(args.min_tracks, args.max_tracks),
        sensors: args.sensors.clone(),
        methods,
    })
}

/// Noise group of the bench's sensor `i` (0-based; id `i + 1`): radar, LiDAR, radar, …
fn kind_of(i: usize) -> &'static str {
    if i.is_multiple_of(2) {
        "radar"
    } else {
        "lidar"
    }
}

/// The bench's `count` sensors: ids 1..=count alternating radar and LiDAR, radars first in the
/// update order; the first two are the shipped `radar` (id 1) and `lidar` (id 2).
fn sensors_file(count: usize) -> SensorsFile {
    let radars = count.div_ceil(2);
    let sensor = (0..count)
        .map(|i| {
            let kind = kind_of(i);
            let k = i / 2; // index among the sensors of its kind
            let radar = kind == "radar";
            let (order, sigma_m, valid_speed_mps) = match radar {
                true => (k, 1.0, Some([0.5, 30.0])),
                false => (radars + k, 0.5, None),
            };
            SensorSpec {
                name: if k == 0 {
                    kind.to_owned()
                } else {
                    format!("{kind}-{}", k + 1)
                },
                id: (i + 1) as u16,
                group: kind.to_owned(),
                order: order as u32,
                sigma_m,
                noise: Default::default(),
                huber_k: None,
                can_start_tracks: true,
                // The shipped pair's evidence for the score rule (unused by the hits rule).
                p_detect: Some(if radar { 0.6 } else { 0.9 }),
                p_detect_by_motion: None,
                occlusion: None,
                p_detect_falloff: None,
                clutter_per_m2: Some(if radar { 2.65e-5 } else { 4.5e-5 }),
                coverage: radar.then_some(Coverage {
                    range_m: 180.0,
                    half_fov_deg: 40.0,
                    boresight_deg: 270.0,
                    east_m: 0.0,
                    north_m: 0.0,
                }),
                valid_speed_mps,
                // As the shipped pair declares them (the bench publishes synthetic frames).
                frame: if radar {
                    CoordinateFrame::Wgs84
                } else {
                    CoordinateFrame::Body
                },
                pose_source: (!radar).then(|| "cv_gnss".to_owned()),
                to_centre: false,
                rate_hz: 10.0,
                liveness_timeout_ms: None,
                driver: Some(DriverSpec {
                    command: if radar { "radar-driver" } else { "cv-bridge" }.to_owned(),
                    args: Vec::new(),
                }),
            }
        })
        .collect();
    SensorsFile { site: None, sensor }
}

/// The tracker configuration of one measurement, capacities raised to fit `n` targets.
fn tracker_config(
    files: &ConfigSet,
    method: Method,
    tune: &str,
    sensors: usize,
    n: usize,
) -> Result<TrackerConfig> {
    let mut cfg = config::resolve(
        &sensors_file(sensors),
        &files.tracker,
        &files.methods,
        &files.methods_origin,
        method,
        tune,
    )
    .with_context(|| format!("resolving method {method} with --tune {tune}"))?;
    let l = &mut cfg.limits;
    l.max_tracks = l.max_tracks.max(4 * n);
    l.max_detections_per_batch = l.max_detections_per_batch.max(n);
    l.max_batches_per_step = l.max_batches_per_step.max(sensors);
    Ok(cfg)
}

/// The synthetic scene and its sensors for one measurement.
struct Load {
    scene: Scene,
    /// Models of the sensors beyond the scene's own radar (id 1) and LiDAR (id 2).
    extra: Vec<SensorModel>,
    /// Detections of sensor id `i + 1` in `dets[i]`; at least two (the scene's own).
    dets: Vec<Vec<Detection>>,
    sensors: usize,
}

impl Load {
    fn new(n: usize, sensors: usize, seed: u64) -> Self {
        let mut cfg = SceneConfig::paper_like(n, seed);
        for m in [&mut cfg.radar, &mut cfg.lidar] {
            m.detection_prob = 1.0;
            m.clutter_per_frame = 0;
        }
        let extra = (2..sensors)
            .map(|i| SensorModel {
                sensor_id: (i + 1) as u16,
                ..match kind_of(i) {
                    "radar" => cfg.radar,
                    _ => cfg.lidar,
                }
            })
            .collect();
        Self {
            scene: Scene::new(cfg),
            extra,
            dets: (0..sensors.max(2)).map(|_| Vec::with_capacity(n)).collect(),
            sensors,
        }
    }

    /// The next frame of every sensor; returns its stamp.
    fn next_frame(&mut self) -> i64 {
        for (model, out) in self.extra.iter().zip(&mut self.dets[2..]) {
            self.scene.observe_with(model, out);
        }
        let (radar, rest) = self.dets.split_at_mut(1);
        self.scene.observe_and_advance(&mut radar[0], &mut rest[0])
    }

    fn batches(&self, stamp_ns: i64) -> Vec<SensorBatch<'_>> {
        self.dets[..self.sensors]
            .iter()
            .enumerate()
            .map(|(i, d)| SensorBatch {
                sensor_id: (i + 1) as u16,
                stamp_ns,
                detections: d,
            })
            .collect()
    }
}

/// Warms up and times one configuration; `tick` is called once per step.
fn measure(
    cfg: TrackerConfig,
    method: Method,
    sensors: usize,
    n: usize,
    args: &Options,
    stop: &dyn Fn() -> bool,
    mut tick: impl FnMut(),
) -> Result<Row> {
    let what = format!("{method}, {sensors} sensors, {n} targets");
    let mut tracker =
        Tracker::new(cfg).with_context(|| format!("{what}: tracker configuration"))?;
    let mut load = Load::new(n, sensors, args.seed);
    let mut samples_ns = Vec::with_capacity(args.steps);
    for k in 0..args.warmup + args.steps {
        ensure!(!stop(), "{what}: stopped");
        let stamp_ns = load.next_frame();
        let batches = load.batches(stamp_ns);
        let start = Instant::now();
        let out = tracker.step(stamp_ns, &batches);
        let elapsed = start.elapsed();
        let confirmed = black_box(out.with_context(|| format!("{what}: step {k}"))?.len());
        if k >= args.warmup {
            samples_ns.push(u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX));
        }
        if k + 1 == args.warmup && confirmed != n {
            bail!(
                "{what}: {confirmed} confirmed tracks after {} warm-up steps, expected one per \
                 target ({n}); try a larger --warmup",
                args.warmup
            );
        }
        tick();
    }
    let confirmed = tracker.confirmed().len();
    ensure!(
        confirmed == n,
        "{what}: {confirmed} confirmed tracks after the timed steps, expected one per target ({n})"
    );
    let s = step_stats(&mut samples_ns).context("no timed steps")?;
    Ok(Row {
        method: method.name().to_owned(),
        sensors,
        tracks: n,
        detections_per_sensor: n,
        steps: args.steps,
        median_us: s.median_us,
        p99_us: s.p99_us,
        mean_us: s.mean_us,
        max_us: s.max_us,
        ratio_per_doubling: None,
        us_per_track: 0.0,
    })
}

/// What [`run`] returns.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The report (also in `scaling.json`).
    pub report: Report,
    /// `scaling.json`'s text (without its final newline).
    pub json: String,
    /// Where it was written.
    pub json_path: PathBuf,
    /// The figure.
    pub png_path: PathBuf,
}

/// Runs the benchmark with the limits, priors and method tables of `files` (the sensors are
/// the bench's own); writes `scaling.json`, `scaling.png` and `scaling.svg` into
/// [`Options::out`]. `stop` is
/// asked before every step.
pub fn run(
    files: &ConfigSet,
    args: &Options,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Outcome> {
    let plan = plan(args)?;
    // Resolve every configuration before measuring anything, so a bad tune fails at once.
    for &method in &plan.methods {
        for &sensors in &plan.sensors {
            tracker_config(files, method, &args.tune, sensors, 1)?;
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the output folder {}", args.out.display()))?;

    let configs = plan.methods.len() * plan.sensors.len() * plan.sizes.len();
    progress(Progress::Plan {
        configs,
        min: plan.sizes.first().copied().unwrap_or(0),
        max: plan.sizes.last().copied().unwrap_or(0),
        total_steps: configs * (args.warmup + args.steps),
    });
    let mut rows = Vec::with_capacity(configs);
    let mut summaries = Vec::new();
    for &method in &plan.methods {
        for &sensors in &plan.sensors {
            let first = rows.len();
            for &n in &plan.sizes {
                progress(Progress::Measuring {
                    method,
                    sensors,
                    tracks: n,
                });
                let cfg = tracker_config(files, method, &args.tune, sensors, n)?;
                let row = measure(cfg, method, sensors, n, args, stop, || {
                    progress(Progress::Step)
                })?;
                progress(Progress::Measured(&row));
                rows.push(row);
            }
            summaries.extend(finish_series(&mut rows[first..]));
        }
    }
    let report = Report {
        tune: args.tune.clone(),
        seed: args.seed,
        warmup_steps: args.warmup,
        timed_steps: args.steps,
        near_linear_max: NEAR_LINEAR_MAX,
        rows,
        summaries,
    };
    let json = crate::json_with_provenance(&report).context("serialising the results")?;
    let json_path = args.out.join("scaling.json");
    std::fs::write(&json_path, format!("{json}\n"))
        .with_context(|| format!("writing {}", json_path.display()))?;
    let png_path = args.out.join("scaling.png");
    line_chart(&png_path, &chart(&report))
        .with_context(|| format!("writing {}", png_path.display()))?;
    Ok(Outcome {
        report,
        json,
        json_path,
        png_path,
    })
}

/// Rows grouped by (method, sensors), in measurement order.
fn series(rows: &[Row]) -> Vec<&[Row]> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..=rows.len() {
        if i == rows.len()
            || (rows[i].method.as_str(), rows[i].sensors)
                != (rows[start].method.as_str(), rows[start].sensors)
        {
            out.push(&rows[start..i]);
            start = i;
        }
    }
    out
}

/// The log-log figure: median step cost against tracks, one line per (method, sensors).
fn chart(report: &Report) -> LineChart {
    LineChart {
        title: format!(
            "Tracker::step cost (median of {} steps), tune {}",
            report.timed_steps, report.tune
        ),
        x_label: "tracks = detections per sensor".into(),
        y_label: "median step cost (µs)".into(),
        log_x: true,
        log_y: true,
        series: series(&report.rows)
            .into_iter()
            .map(|s| Series {
                name: format!("{}, {} sensors", s[0].method.to_uppercase(), s[0].sensors),
                points: s.iter().map(|r| (r.tracks as f64, r.median_us)).collect(),
                errors: Vec::new(),
            })
            .collect(),
    }
}

/// The text tables and summary lines.
pub fn tables(report: &Report) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    for s in series(&report.rows) {
        let _ = writeln!(
            out,
            "\n{}, {} sensors (tune {}; {} timed steps after {} warm-up steps)",
            s[0].method, s[0].sensors, report.tune, report.timed_steps, report.warmup_steps
        );
        let _ = writeln!(
            out,
            "{:>7} {:>11} {:>11} {:>11} {:>12} {:>10}",
            "tracks", "median µs", "p99 µs", "mean µs", "×/doubling", "µs/track"
        );
        for r in s {
            let ratio = r
                .ratio_per_doubling
                .map_or_else(|| "-".to_owned(), |v| format!("{v:.2}"));
            let _ = writeln!(
                out,
                "{:>7} {:>11.1} {:>11.1} {:>11.1} {:>12} {:>10.3}",
                r.tracks, r.median_us, r.p99_us, r.mean_us, ratio, r.us_per_track
            );
        }
    }
    if !report.summaries.is_empty() {
        out.push('\n');
    }
    for s in &report.summaries {
        let _ = writeln!(
            out,
            "{}, {} sensors: step cost at {} tracks / at {} tracks = {:.1} (≤ {} is near-linear): {}",
            s.method,
            s.sensors,
            s.tracks_hi,
            s.tracks_lo,
            s.ratio,
            report.near_linear_max,
            if s.near_linear {
                "near-linear"
            } else {
                "superlinear"
            }
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(method: &str, sensors: usize, tracks: usize, median_us: f64) -> Row {
        Row {
            method: method.into(),
            sensors,
            tracks,
            detections_per_sensor: tracks,
            steps: 1,
            median_us,
            p99_us: median_us,
            mean_us: median_us,
            max_us: median_us,
            ratio_per_doubling: None,
            us_per_track: 0.0,
        }
    }

    fn args() -> Options {
        Options {
            seed: 1,
            out: PathBuf::from("unused"),
            ..Options::default()
        }
    }

    #[test]
    fn doublings_from_min_to_max_inclusive() {
        assert_eq!(
            doublings(8, 2048),
            [8, 16, 32, 64, 128, 256, 512, 1024, 2048]
        );
        assert_eq!(doublings(3, 20), [3, 6, 12]);
        assert_eq!(doublings(5, 5), [5]);
        assert_eq!(doublings(8, 4), Vec::<usize>::new());
        assert_eq!(doublings(0, 4), Vec::<usize>::new(), "0 never doubles");
        assert_eq!(doublings(usize::MAX / 2 + 1, usize::MAX).len(), 1);
    }

    #[test]
    fn stats_of_hand_computed_samples() {
        // 1..=200 µs shuffled: median (100 + 101) / 2 = 100.5; nearest-rank p99 is the
        // ⌈0.99 · 200⌉ = 198th smallest = 198; mean 100.5; max 200.
        let mut ns: Vec<u64> = (1..=200u64).rev().map(|v| v * 1000).collect();
        ns.swap(3, 150);
        let s = step_stats(&mut ns).expect("not empty");
        assert_eq!(s.median_us, 100.5);
        assert_eq!(s.p99_us, 198.0);
        assert_eq!(s.mean_us, 100.5);
        assert_eq!(s.max_us, 200.0);
        // Odd count: 3, 1, 2 µs → median 2, p99 rank ⌈2.97⌉ = 3 → 3, mean 2.
        let s = step_stats(&mut [3000, 1000, 2000]).expect("not empty");
        assert_eq!(
            (s.median_us, s.p99_us, s.mean_us, s.max_us),
            (2.0, 3.0, 2.0, 3.0)
        );
        // One sample is every statistic.
        let s = step_stats(&mut [1500]).expect("not empty");
        assert_eq!((s.median_us, s.p99_us, s.mean_us), (1.5, 1.5, 1.5));
        assert_eq!(step_stats(&mut []), None);
    }

    #[test]
    fn ratio_to_the_previous_doubling() {
        let pts = [(8, 10.0), (16, 25.0), (32, 40.0), (100, 90.0), (200, 45.0)];
        assert_eq!(
            ratios_per_doubling(&pts),
            [None, Some(2.5), Some(1.6), None, Some(0.5)],
            "100 is not twice 32"
        );
        assert_eq!(ratios_per_doubling(&[]), Vec::<Option<f64>>::new());
        assert_eq!(ratios_per_doubling(&[(4, 0.0), (8, 1.0)]), [None, None]);
    }

    #[test]
    fn summary_ratio_needs_both_sizes() {
        let pts = [(32, 50.0), (64, 100.0), (1024, 1750.0)];
        assert_eq!(cost_ratio(&pts, 32, 1024), Some(35.0));
        assert_eq!(cost_ratio(&pts, 16, 1024), None);
        assert_eq!(cost_ratio(&pts[..2], 32, 1024), None);
    }

    #[test]
    fn a_series_gets_ratios_per_track_costs_and_its_summary() {
        // Medians 16, 40, 100, …: ratios 2.5 each; per track 16/16 = 1, 40/32 = 1.25, ….
        let mut rows: Vec<Row> = [16, 32, 64, 128, 256, 512, 1024]
            .iter()
            .zip([16.0, 40.0, 100.0, 250.0, 625.0, 1562.5, 3906.25])
            .map(|(&n, m)| row("aekf", 4, n, m))
            .collect();
        let s = finish_series(&mut rows).expect("32 and 1024 measured");
        assert_eq!(rows[0].ratio_per_doubling, None);
        assert!(rows[1..].iter().all(|r| r.ratio_per_doubling == Some(2.5)));
        assert_eq!(rows[0].us_per_track, 1.0);
        assert_eq!(rows[1].us_per_track, 1.25);
        assert_eq!(rows[6].us_per_track, 3906.25 / 1024.0);
        // 3906.25 / 40 = 97.65625: far from linear.
        assert_eq!(s.ratio, 97.65625);
        assert!(!s.near_linear);
        assert_eq!((s.method.as_str(), s.sensors), ("aekf", 4));
        assert_eq!((s.tracks_lo, s.tracks_hi), (32, 1024));
        let mut linear = vec![row("sekf", 2, 32, 64.0), row("sekf", 2, 1024, 2048.0)];
        let s = finish_series(&mut linear).expect("both sizes");
        assert_eq!(s.ratio, 32.0);
        assert!(s.near_linear);
        let mut small = vec![row("sekf", 2, 8, 1.0), row("sekf", 2, 16, 2.0)];
        assert_eq!(finish_series(&mut small), None);
        assert_eq!(small[1].ratio_per_doubling, Some(2.0));
    }

    #[test]
    fn tables_show_every_row_and_the_summary_line() {
        let mut rows = vec![row("sekf", 2, 32, 50.0), row("sekf", 2, 1024, 2250.0)];
        let summaries = finish_series(&mut rows).into_iter().collect();
        let report = Report {
            tune: "full".into(),
            seed: 1,
            warmup_steps: 30,
            timed_steps: 200,
            near_linear_max: NEAR_LINEAR_MAX,
            rows,
            summaries,
        };
        let text = tables(&report);
        assert!(text.contains("\nsekf, 2 sensors (tune full; 200 timed steps after 30"));
        // 2250 / 50 = 45 > 40; 1024 is not a doubling of 32, so no ratio; 2250 / 1024 µs/track.
        assert!(
            text.contains(
                "sekf, 2 sensors: step cost at 1024 tracks / at 32 tracks = 45.0 \
                 (≤ 40 is near-linear): superlinear"
            ),
            "{text}"
        );
        let last = text
            .lines()
            .find(|l| l.trim_start().starts_with("1024"))
            .expect("row");
        let cols: Vec<&str> = last.split_whitespace().collect();
        assert_eq!(cols, ["1024", "2250.0", "2250.0", "2250.0", "-", "2.197"]);
        assert_eq!(chart(&report).series.len(), 1);
        assert_eq!(chart(&report).series[0].name, "SEKF, 2 sensors");
    }

    #[test]
    fn rows_are_grouped_by_method_and_sensors() {
        let rows = [
            row("sekf", 2, 8, 1.0),
            row("sekf", 2, 16, 2.0),
            row("sekf", 4, 8, 1.0),
            row("aekf", 4, 8, 1.0),
        ];
        let lens: Vec<usize> = series(&rows).iter().map(|s| s.len()).collect();
        assert_eq!(lens, [2, 1, 1]);
        assert!(series(&[]).is_empty());
    }

    #[test]
    fn bad_options_name_the_option() {
        let err = |f: &dyn Fn(&mut Options)| {
            let mut a = args();
            f(&mut a);
            plan(&a).expect_err("refused").to_string()
        };
        assert!(err(&|a| a.min_tracks = 0).contains("--min-tracks"));
        let e = err(&|a| a.max_tracks = 4);
        assert!(
            e.contains("--max-tracks 4") && e.contains("--min-tracks 8"),
            "{e}"
        );
        assert!(err(&|a| a.max_tracks = MAX_SIZE + 1).contains("--max-tracks"));
        assert!(err(&|a| a.steps = 0).contains("--steps"));
        assert!(err(&|a| a.warmup = 0).contains("--warmup"));
        assert!(err(&|a| a.sensors = vec![0]).contains("--sensors"));
        assert!(err(&|a| a.sensors = vec![2, 2]).contains("--sensors"));
        let e = err(&|a| a.methods = vec!["sekf".into(), "ukf".into()]);
        assert!(e.contains("--methods") && e.contains("\"ukf\""), "{e}");
        let p = plan(&args()).expect("defaults are valid");
        assert_eq!(p.sizes.len(), 9);
        assert_eq!(p.methods, [Method::Sekf, Method::Aekf]);
    }

    #[test]
    fn four_sensors_are_two_radars_then_two_lidars() {
        let f = sensors_file(4);
        f.validate("bench").expect("valid sensors");
        let got: Vec<_> = f
            .sensor
            .iter()
            .map(|s| (s.name.as_str(), s.id, s.group.as_str(), s.order))
            .collect();
        assert_eq!(
            got,
            [
                ("radar", 1, "radar", 0),
                ("lidar", 2, "lidar", 2),
                ("radar-2", 3, "radar", 1),
                ("lidar-2", 4, "lidar", 3),
            ]
        );
        // Two sensors are the shipped pair.
        let shipped =
            SensorsFile::from_toml(config::bundled::SENSORS_TOML, "sensors.toml").expect("valid");
        assert_eq!(sensors_file(2), shipped);
    }

    #[test]
    fn every_sensor_sees_every_target() {
        let mut load = Load::new(10, 4, 3);
        let stamp_ns = load.next_frame();
        let batches = load.batches(stamp_ns);
        let ids: Vec<u16> = batches.iter().map(|b| b.sensor_id).collect();
        assert_eq!(ids, [1, 2, 3, 4]);
        assert!(batches.iter().all(|b| b.detections.len() == 10));
        assert!(batches[2].detections.iter().all(|d| d.motion().is_some()));
        assert!(batches[3].detections.iter().all(|d| d.motion().is_none()));
    }
}
