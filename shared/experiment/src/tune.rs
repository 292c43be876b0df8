//! The paper's grid-based fine-tuning (Methods, "Evaluation Procedure": "grid-based
//! fine-tuning on a separately reserved calibration dataset") of (γ, σ_a, σ_ψ̇, σ_r, σ_l) for one
//! method, on the calibration split only, parallel over the cores, writing a method table in the
//! format of `config/methods.toml`.
//!
//! Selection: the paper does not state its criterion, so the objective is declared
//! ([`Objective`], issue 15): by default the lowest segment-averaged target RMSE among the
//! configurations whose mean match rate is within `match_tolerance` of the best match rate of
//! those scored (a configuration that loses the target is not a better localiser even when the
//! samples it keeps are accurate); or the pooled target RMSE under the same floor; or the
//! whole-scene MOTA, IDF1 (highest) or mean GOSPA (lowest) when the dataset has ground truth.
//! Every figure of every point scored is reported whatever the objective.
//!
//! Search ([`Search`]): the full grid (the paper's), coordinate descent over the grid's axes
//! (from the middle value of each, one axis at a time until a whole cycle changes nothing), or a
//! seeded random sample of grid points. The cheaper searches score a subset of the same grid, so
//! their winner is directly comparable with the grid's ([`compare`]).

use std::collections::HashMap;
use std::path::Path;

use roadfuse_data::manifest::Split;
use roadfuse_eval::SceneMetrics;
use roadfuse_fusion::config::{Method, MethodParams, MethodsFile, TrackerConfig};
use roadfuse_fusion::synthetic::SplitMix64;
use serde::{Deserialize, Serialize};

use crate::error::Context as _;
use crate::eval::summarize;
use crate::{Experiment, ExperimentError, Hooks, Job, Result, Variant};

/// The values tried per parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Grid {
    /// Association gate γ on d².
    pub gate: Vec<f64>,
    /// Process noise σ_a, m/s².
    pub sigma_a_mps2: Vec<f64>,
    /// Yaw-rate noise σ_ψ̇, rad/s.
    pub sigma_yaw_rate_radps: Vec<f64>,
    /// Radar position noise σ_r, m.
    pub sigma_radar_m: Vec<f64>,
    /// LiDAR position noise σ_l, m.
    pub sigma_lidar_m: Vec<f64>,
    /// Configurations whose match rate is within this of the best are eligible.
    pub match_tolerance: f64,
}

impl Default for Grid {
    fn default() -> Self {
        // Brackets around the paper's tables (tab:final_tuned_parameters and
        // tab:final_tuned_1hz_parameters).
        Self {
            gate: vec![16.0, 28.0, 44.0],
            sigma_a_mps2: vec![2.5, 4.5, 8.0],
            sigma_yaw_rate_radps: vec![0.25, 0.45, 0.8],
            sigma_radar_m: vec![1.5, 4.0, 9.0],
            sigma_lidar_m: vec![0.5, 0.8, 1.2],
            match_tolerance: 0.01,
        }
    }
}

impl Grid {
    /// Reads and checks a grid file (TOML with any of the parameters as arrays).
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).context_with(|| format!("reading {}", path.display()))?;
        let g: Grid = toml::from_str(&text).context_with(|| format!("{}", path.display()))?;
        g.validate(&path.display().to_string())?;
        Ok(g)
    }

    /// Every problem at once.
    pub fn validate(&self, origin: &str) -> Result<()> {
        let mut p = Vec::new();
        for (k, v) in [
            ("gate", &self.gate),
            ("sigma_a_mps2", &self.sigma_a_mps2),
            ("sigma_yaw_rate_radps", &self.sigma_yaw_rate_radps),
            ("sigma_radar_m", &self.sigma_radar_m),
            ("sigma_lidar_m", &self.sigma_lidar_m),
        ] {
            if v.is_empty() {
                p.push(format!("{origin}: {k}: needs at least one value"));
            }
            if let Some(x) = v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                p.push(format!("{origin}: {k}: values must be > 0, got {x}"));
            }
        }
        if !(0.0..=1.0).contains(&self.match_tolerance) {
            p.push(format!(
                "{origin}: match_tolerance: must be in [0, 1], got {}",
                self.match_tolerance
            ));
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(ExperimentError::Invalid(p.join("\n")))
        }
    }

    /// The values of each axis the method uses, in the order gate, σ_a, σ_ψ̇, σ_r, σ_l (σ of a
    /// sensor the method does not use is a single `None`).
    fn axes(&self, method: Method) -> [Vec<Option<f64>>; 5] {
        let all = |v: &[f64]| v.iter().map(|x| Some(*x)).collect::<Vec<_>>();
        let if_used = |sensor: &str, v: &[f64]| {
            if method.uses(sensor) {
                all(v)
            } else {
                vec![None]
            }
        };
        [
            all(&self.gate),
            all(&self.sigma_a_mps2),
            all(&self.sigma_yaw_rate_radps),
            if_used("radar", &self.sigma_radar_m),
            if_used("lidar", &self.sigma_lidar_m),
        ]
    }

    /// The grid point at one index per axis, the rest of its parameters (motion, estimator,
    /// per-group σ) from `base`.
    fn point(axes: &[Vec<Option<f64>>; 5], at: &[usize; 5], base: &MethodParams) -> MethodParams {
        let v = |k: usize| axes[k][at[k]];
        MethodParams {
            gate: v(0).unwrap_or(base.gate),
            sigma_a_mps2: v(1).unwrap_or(base.sigma_a_mps2),
            sigma_yaw_rate_radps: v(2).unwrap_or(base.sigma_yaw_rate_radps),
            sigma_radar_m: v(3),
            sigma_lidar_m: v(4),
            source: None,
            ..base.clone()
        }
    }

    /// Every parameter combination the method uses (σ of a sensor it does not use is omitted),
    /// with motion and estimator the defaults.
    pub fn points(&self, method: Method) -> Vec<MethodParams> {
        let base = plain_params();
        let axes = self.axes(method);
        grid_indices(&axes)
            .iter()
            .map(|at| Self::point(&axes, at, &base))
            .collect()
    }
}

/// The base of a grid point without one: the default motion and estimator, no per-group σ
/// (the grid sets gate, σ_a, σ_ψ̇, σ_r and σ_l).
fn plain_params() -> MethodParams {
    MethodParams {
        gate: 1.0,
        sigma_a_mps2: 1.0,
        sigma_yaw_rate_radps: 1.0,
        sigma_radar_m: None,
        sigma_lidar_m: None,
        sigma_m: Default::default(),
        groups: None,
        source: None,
        motion: Default::default(),
        estimator: Default::default(),
    }
}

/// Every index tuple of the axes, the last axis fastest.
fn grid_indices(axes: &[Vec<Option<f64>>; 5]) -> Vec<[usize; 5]> {
    let mut out = vec![[0usize; 5]];
    for (k, axis) in axes.iter().enumerate() {
        out = out
            .into_iter()
            .flat_map(|at| {
                (0..axis.len()).map(move |i| {
                    let mut a = at;
                    a[k] = i;
                    a
                })
            })
            .collect();
    }
    out
}

/// What `tune` optimises (issue 15: the paper does not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Objective {
    /// Lowest segment-averaged target RMSE among the points within `match_tolerance` of the
    /// best match rate scored.
    #[default]
    Rmse,
    /// Lowest target RMSE pooled over every sample, under the same match-rate floor.
    RmsePooled,
    /// Highest whole-scene MOTA (needs ground truth).
    Mota,
    /// Highest whole-scene IDF1 (needs ground truth).
    Idf1,
    /// Lowest whole-scene mean GOSPA (needs ground truth).
    Gospa,
}

impl Objective {
    /// Every objective.
    pub const ALL: [Objective; 5] = [
        Objective::Rmse,
        Objective::RmsePooled,
        Objective::Mota,
        Objective::Idf1,
        Objective::Gospa,
    ];

    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            Objective::Rmse => "rmse",
            Objective::RmsePooled => "rmse_pooled",
            Objective::Mota => "mota",
            Objective::Idf1 => "idf1",
            Objective::Gospa => "gospa",
        }
    }

    /// The objective called `name`.
    pub fn parse(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.name() == name)
    }

    /// One sentence saying what is optimised, for outputs.
    pub fn describe(self, match_tolerance: f64) -> String {
        match self {
            Objective::Rmse => format!(
                "lowest segment-averaged target RMSE among points within {match_tolerance} of the best match rate"
            ),
            Objective::RmsePooled => format!(
                "lowest pooled target RMSE among points within {match_tolerance} of the best match rate"
            ),
            Objective::Mota => "highest whole-scene MOTA".into(),
            Objective::Idf1 => "highest whole-scene IDF1".into(),
            Objective::Gospa => "lowest whole-scene mean GOSPA".into(),
        }
    }

    /// Whether the objective is a whole-scene metric (the dataset needs ground truth).
    pub fn needs_truth(self) -> bool {
        matches!(self, Objective::Mota | Objective::Idf1 | Objective::Gospa)
    }

    /// Whether the match-rate floor applies.
    fn floored(self) -> bool {
        matches!(self, Objective::Rmse | Objective::RmsePooled)
    }

    /// The point's loss, lower better (MOTA and IDF1 negated); `+∞` when it has none.
    pub fn loss(self, s: &Scored) -> f64 {
        let scene = |f: fn(&SceneMetrics) -> f64| s.scene.as_ref().map_or(f64::NAN, f);
        let v = match self {
            Objective::Rmse => s.rmse_m,
            Objective::RmsePooled => s.rmse_pooled_m,
            Objective::Mota => -scene(|m| m.mota),
            Objective::Idf1 => -scene(|m| m.idf1),
            Objective::Gospa => scene(|m| m.gospa_mean_m),
        };
        if v.is_nan() { f64::INFINITY } else { v }
    }
}

/// How the grid is searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Search {
    /// Every grid point (the paper's).
    #[default]
    Grid,
    /// Coordinate descent over the grid's axes from the middle value of each.
    Coordinate,
    /// `samples` distinct grid points drawn with `seed`.
    Random {
        /// Points scored (at most the grid's size).
        samples: usize,
        /// The generator's seed.
        seed: u64,
    },
}

impl Search {
    /// A short name for outputs.
    pub fn name(self) -> String {
        match self {
            Search::Grid => "grid".into(),
            Search::Coordinate => "coordinate descent".into(),
            Search::Random { samples, seed } => format!("random ({samples} points, seed {seed})"),
        }
    }
}

/// How one tune is run.
#[derive(Debug, Clone, Default)]
pub struct TuneOptions {
    /// What is optimised.
    pub objective: Objective,
    /// How the grid is searched.
    pub search: Search,
    /// Tune with LiDAR decimated to this rate (the paper's 1 Hz tune).
    pub lidar_rate_hz: Option<f64>,
    /// Motion, estimator and per-group σ of every point (default: the defaults).
    pub base: Option<MethodParams>,
}

/// One grid point's score on the calibration split.
#[derive(Debug, Clone, Serialize)]
pub struct Scored {
    /// The parameters.
    pub params: MethodParams,
    /// Segment-averaged RMSE, m.
    pub rmse_m: f64,
    /// Segment-averaged MAE, m.
    pub mae_m: f64,
    /// Segment-averaged match rate.
    pub match_rate: f64,
    /// RMSE pooled over every sample, m.
    pub rmse_pooled_m: f64,
    /// Whole-scene metrics (`None`: no ground truth).
    pub scene: Option<SceneMetrics>,
}

/// The outcome of a search.
#[derive(Debug, Clone, Serialize)]
pub struct TuneResult {
    /// The method.
    pub method: String,
    /// LiDAR rate tuned for.
    pub lidar_rate_hz: Option<f64>,
    /// Runs used.
    pub runs: usize,
    /// What was optimised.
    pub objective: Objective,
    /// The objective in words.
    pub criterion: String,
    /// The match-rate floor's tolerance (floored objectives).
    pub match_tolerance: f64,
    /// How the grid was searched.
    pub search: Search,
    /// Points of the full grid (`scored.len()` of them were scored).
    pub grid_points: usize,
    /// Every point scored, best first.
    pub scored: Vec<Scored>,
    /// Index of the winner in `scored` (always 0).
    pub best: usize,
    /// A cheaper search's winner ranked in the full grid (`tune --compare-grid`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub comparison: Option<Comparison>,
}

/// A cheaper search's winner against the full grid's, on the same objective.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The cheaper search.
    pub search: Search,
    /// Points it scored.
    pub evaluations: usize,
    /// Points the grid scored.
    pub grid_evaluations: usize,
    /// The cheaper search's winner.
    pub winner: MethodParams,
    /// Its loss under the objective (lower better; MOTA and IDF1 negated).
    pub loss: f64,
    /// The grid winner's loss.
    pub grid_loss: f64,
    /// Where the cheaper winner ranks in the grid's order (1: it is the grid's winner).
    pub grid_rank: usize,
    /// Whether the cheaper winner passes the full grid's match-rate floor (a floored objective
    /// sets the floor from the best match rate among the points scored, so a sample that misses
    /// the grid's best match rate has a lower floor).
    pub eligible_in_grid: bool,
}

/// Ranks `cheap`'s winner in `grid` (both on the same grid, objective and data).
pub fn compare(cheap: &TuneResult, grid: &TuneResult) -> Result<Comparison> {
    let (Some(w), Some(g)) = (cheap.scored.first(), grid.scored.first()) else {
        return Err(ExperimentError::Invalid("an empty search".into()));
    };
    let grid_rank = grid
        .scored
        .iter()
        .position(|s| s.params == w.params)
        .ok_or_else(|| {
            ExperimentError::Invalid("the cheaper search's winner is not a grid point".into())
        })?
        + 1;
    let eligible_in_grid = Eligibility::over(&grid.scored, grid.objective, grid.match_tolerance)
        .floor
        .is_none_or(|f| w.match_rate >= f);
    Ok(Comparison {
        eligible_in_grid,
        search: cheap.search,
        evaluations: cheap.scored.len(),
        grid_evaluations: grid.scored.len(),
        winner: w.params.clone(),
        loss: cheap.objective.loss(w),
        grid_loss: grid.objective.loss(g),
        grid_rank,
    })
}

/// Which points an objective lets win: with a floored objective, those within
/// `match_tolerance` of the best match rate among the points ranked; always, a finite loss.
struct Eligibility {
    objective: Objective,
    /// The lowest match rate eligible (`None`: no floor).
    floor: Option<f64>,
}

impl Eligibility {
    fn over<'a>(
        scored: impl IntoIterator<Item = &'a Scored>,
        objective: Objective,
        match_tolerance: f64,
    ) -> Self {
        let best_match = scored
            .into_iter()
            .map(|s| s.match_rate)
            .filter(|m| m.is_finite())
            .fold(0.0, f64::max);
        Self {
            objective,
            floor: objective.floored().then_some(best_match - match_tolerance),
        }
    }

    fn eligible(&self, s: &Scored) -> bool {
        self.objective.loss(s).is_finite() && self.floor.is_none_or(|f| s.match_rate >= f)
    }
}

/// Sorts `items` best first by their points (`point`) under `objective`: the eligible ones
/// ([`Eligibility`]) first, then by loss; ties keep their order.
fn rank_by<T>(
    items: &mut [T],
    point: impl Fn(&T) -> &Scored,
    objective: Objective,
    match_tolerance: f64,
) {
    let e = Eligibility::over(items.iter().map(&point), objective, match_tolerance);
    items.sort_by(|a, b| {
        let (a, b) = (point(a), point(b));
        e.eligible(b)
            .cmp(&e.eligible(a))
            .then(objective.loss(a).total_cmp(&objective.loss(b)))
    });
}

/// Scores every grid point on the calibration runs of `exp` by the default objective.
pub fn grid_search(
    exp: &Experiment,
    method: Method,
    grid: &Grid,
    lidar_rate_hz: Option<f64>,
    hooks: &Hooks<'_>,
) -> Result<TuneResult> {
    let opts = TuneOptions {
        lidar_rate_hz,
        ..TuneOptions::default()
    };
    search(exp, method, grid, &opts, hooks)
}

/// Scores grid points on the calibration runs of `exp` as `opts` says and ranks them by its
/// objective.
pub fn search(
    exp: &Experiment,
    method: Method,
    grid: &Grid,
    opts: &TuneOptions,
    hooks: &Hooks<'_>,
) -> Result<TuneResult> {
    let runs = exp.scored_runs(Split::Calibration)?;
    if opts.objective.needs_truth() && runs.iter().any(|&r| exp.runs[r].truth.is_none()) {
        return Err(ExperimentError::Invalid(format!(
            "objective {}: a whole-scene metric needs the ground truth of every calibration run (truth/<run>/vehicles.csv), and {} has none for some",
            opts.objective.name(),
            exp.dataset.display()
        )));
    }
    let base = opts.base.clone().unwrap_or_else(plain_params);
    let axes = grid.axes(method);
    let all = grid_indices(&axes);
    let mut scorer = PointScorer {
        exp,
        method,
        runs: &runs,
        variant: Variant {
            rate_hz: opts.lidar_rate_hz,
            ..Variant::default()
        },
        hooks,
        axes: &axes,
        base: &base,
        done: HashMap::new(),
        order: Vec::new(),
    };
    match opts.search {
        Search::Grid => scorer.score(&all)?,
        Search::Random { samples, seed } => {
            if samples == 0 {
                return Err(ExperimentError::Invalid(
                    "random search: samples must be at least 1".into(),
                ));
            }
            // A partial Fisher–Yates shuffle of the grid's indices.
            let mut idx: Vec<usize> = (0..all.len()).collect();
            let mut rng = SplitMix64::new(seed);
            let n = samples.min(all.len());
            for i in 0..n {
                let j = i + (rng.next_u64() % (all.len() - i) as u64) as usize;
                idx.swap(i, j);
            }
            let pick: Vec<[usize; 5]> = idx[..n].iter().map(|&i| all[i]).collect();
            scorer.score(&pick)?;
        }
        Search::Coordinate => {
            let mut at = [0usize; 5];
            for (k, axis) in axes.iter().enumerate() {
                at[k] = axis.len() / 2;
            }
            scorer.score(&[at])?;
            loop {
                let before = at;
                for k in 0..axes.len() {
                    if axes[k].len() < 2 {
                        continue;
                    }
                    let line: Vec<[usize; 5]> = (0..axes[k].len())
                        .map(|i| {
                            let mut a = at;
                            a[k] = i;
                            a
                        })
                        .collect();
                    scorer.score(&line)?;
                    at = scorer.best(opts.objective, grid.match_tolerance);
                }
                if at == before {
                    break;
                }
            }
        }
    }
    let mut scored: Vec<Scored> = scorer
        .order
        .iter()
        .map(|at| scorer.done[at].clone())
        .collect();
    rank_by(&mut scored, |s| s, opts.objective, grid.match_tolerance);
    Ok(TuneResult {
        method: method.name().to_owned(),
        lidar_rate_hz: opts.lidar_rate_hz,
        runs: runs.len(),
        objective: opts.objective,
        criterion: opts.objective.describe(grid.match_tolerance),
        match_tolerance: grid.match_tolerance,
        search: opts.search,
        grid_points: all.len(),
        scored,
        best: 0,
        comparison: None,
    })
}

/// Scores grid points once each (a point asked for again is not run again).
struct PointScorer<'a> {
    exp: &'a Experiment,
    method: Method,
    runs: &'a [usize],
    variant: Variant,
    hooks: &'a Hooks<'a>,
    axes: &'a [Vec<Option<f64>>; 5],
    base: &'a MethodParams,
    done: HashMap<[usize; 5], Scored>,
    /// The points in the order first scored.
    order: Vec<[usize; 5]>,
}

impl PointScorer<'_> {
    /// Scores the points of `at` not yet scored, in one parallel batch.
    fn score(&mut self, at: &[[usize; 5]]) -> Result<()> {
        let mut todo: Vec<[usize; 5]> = Vec::new();
        for a in at {
            if !self.done.contains_key(a) && !todo.contains(a) {
                todo.push(*a);
            }
        }
        if todo.is_empty() {
            return Ok(());
        }
        let points: Vec<MethodParams> = todo
            .iter()
            .map(|a| Grid::point(self.axes, a, self.base))
            .collect();
        let mut jobs = Vec::with_capacity(points.len() * self.runs.len());
        for p in &points {
            let cfg = self.config(p)?;
            for &run in self.runs {
                jobs.push(Job {
                    run,
                    cfg: cfg.clone(),
                    variant: self.variant.clone(),
                });
            }
        }
        let out = self
            .exp
            .run_jobs(&format!("tune {}", self.method), &jobs, self.hooks)?;
        for ((a, p), chunk) in todo.iter().zip(points).zip(out.chunks(self.runs.len())) {
            let segs: Vec<_> = chunk.iter().flat_map(|o| o.segments.clone()).collect();
            let r = summarize(self.method, "grid", &segs);
            self.done.insert(
                *a,
                Scored {
                    params: p,
                    rmse_m: r.overall.rmse_mean_m,
                    mae_m: r.overall.mae_mean_m,
                    match_rate: r.overall.match_rate_mean,
                    rmse_pooled_m: r.overall.pooled.rmse_m,
                    scene: r.scene,
                },
            );
            self.order.push(*a);
        }
        Ok(())
    }

    /// The point as a one-method tune, resolved like the shipped tables.
    fn config(&self, p: &MethodParams) -> Result<TrackerConfig> {
        let mut methods = self.exp.loaded.methods.clone();
        methods
            .tune
            .entry("grid".into())
            .or_default()
            .insert(self.method.name().to_owned(), p.clone());
        Ok(roadfuse_fusion::config::resolve(
            &self.exp.loaded.sensors,
            &self.exp.loaded.tracker,
            &methods,
            "tune grid",
            self.method,
            "grid",
        )?)
    }

    /// The best point scored so far under `objective`.
    fn best(&self, objective: Objective, match_tolerance: f64) -> [usize; 5] {
        let mut scored: Vec<(&[usize; 5], &Scored)> =
            self.order.iter().map(|a| (a, &self.done[a])).collect();
        rank_by(&mut scored, |p| p.1, objective, match_tolerance);
        *scored[0].0
    }
}

/// The `[tune.<name>.<method>]` table of a result.
pub fn method_table(result: &TuneResult, name: &str, dataset: &Path) -> Result<String> {
    let Some(best) = result.scored.get(result.best) else {
        return Err(ExperimentError::Invalid("the grid was empty".into()));
    };
    let mut p = best.params.clone();
    p.source = Some(format!(
        "roadfuse tune on {} (calibration split, {} runs{}; {}; {}, {} of {} grid points): RMSE {:.3} m, match {:.3}",
        dataset.display(),
        result.runs,
        result
            .lidar_rate_hz
            .map_or(String::new(), |hz| format!(", LiDAR at {hz} Hz")),
        result.criterion,
        result.search.name(),
        result.scored.len(),
        result.grid_points,
        best.rmse_m,
        best.match_rate,
    ));
    let mut file = MethodsFile::default();
    file.tune
        .entry(name.to_owned())
        .or_default()
        .insert(result.method.clone(), p);
    let body = toml::to_string(&file).context_with(|| "serialising the method table".into())?;
    // Round-trip through the real parser: what we write must load.
    MethodsFile::from_toml(&body, "the written table")
        .map_err(|e| ExperimentError::Invalid(e.to_string()))?;
    Ok(body)
}
