//! roadfuse calibration: each radar's spatial and temporal θ = (Δx, Δy, ψ, Δt) estimated from
//! radar–LiDAR pairs of the calibration runs (paper, Methods, "Temporal and Spatial
//! Calibration", eqs. calibration_parameter_vector, calibration_residual,
//! segment_calibration_objective, calibration_objective, calibration_optimization).
//!
//! This crate owns the whole estimation; the command line only loads, calls and prints:
//!
//! ```no_run
//! use roadfuse_calib::{CalibrationOptions, LoadOptions, calibrate, load_calibration_data};
//! # fn main() -> Result<(), roadfuse_calib::CalibError> {
//! let data = load_calibration_data("data/sim15".as_ref(), &LoadOptions::default())?;
//! let result = calibrate(&data, &CalibrationOptions::default(), &|_progress| {}, &|| false)?;
//! println!("{:?} J = {:.4}", result.theta, result.objective);
//! # Ok(()) }
//! ```
//!
//! - [`data`]: loading through the drivers' conversions, θ-independent indexing.
//! - temporal matching (`temporal.rs`, see below): the radar objects at a LiDAR time under Δt.
//! - spatial association (`assign.rs`): gated Hungarian assignment per frame pair.
//! - [`objective()`]: `J_joint(θ)`; [`evaluate`] for the per-run, per-segment breakdown;
//!   [`pairs`] for every associated pair (plots, diagnostics).
//! - [`de`], [`powell`]: the optimisers, generic and reusable.
//! - [`calibrate`]: differential evolution over Ω, then Powell from its best; the lower wins.
//! - [`estimate`]: every radar of a dataset in turn ([`estimate_radars`]), with the truth when
//!   the simulator left one, and the calibration file of the estimates ([`calibration_set`]).
//!
//! # Temporal matching
//! For a LiDAR frame at `t_l` the radar is looked up at `t_r = t_l − Δt` on its own clock. By
//! default ([`TemporalMatching::NearestExtrapolated`](options::TemporalMatching)) the scan
//! nearest to `t_r` (within `window_ns`, 60 ms) is taken and each of its objects is moved to
//! `t_r` with the velocity the radar reports for it; this resolves Δt continuously, far below
//! the 100 ms scan period, and every object keeps the noise of one measurement whatever Δt is.
//! Interpolating between the two bracketing scans (`Interpolated`) averages two noisy
//! measurements near mid-interval and one at a scan, so the objective gets a 100 ms ripple in
//! Δt (measured on the simulator: local minima at ±100 ms nearly as deep as the true one); it
//! is kept as an option.
//!
//! # Reflection point
//! The LiDAR reports the box centre; where a radar reports a vehicle is a declared property of
//! that radar in the dataset (`[[radar]] reports = "centre" | "near_face"`, with
//! `face_offset_m` for a near face; an undeclared radar is taken at face value: centres). For a
//! near-face radar each object is moved `face_offset_m` away from the radar's pole along its
//! reported heading before θ is applied; without it the optimum absorbs the offset into Δx
//! (measured on the simulator's near-face radar: −2.3 m). `CalibrationOptions::
//! radar_face_offset_m` overrides the declaration.

pub mod data;
pub mod de;
mod error;
pub mod estimate;
pub mod objective;
pub mod options;
pub mod powell;

mod assign;
mod temporal;

use std::sync::atomic::{AtomicU64, Ordering};

use roadfuse_data::transform::RadarCalibration;
use serde::Serialize;

pub use data::{
    CalibrationData, LoadOptions, RadarInfo, RunFrames, RunSummary, load_calibration_data,
};
pub use error::CalibError;
pub use estimate::{EstimateOptions, RadarEstimate, calibration_set, estimate_radars};
pub use objective::{
    Evaluation, Pair, ResidualStats, RunEvaluation, SegmentEvaluation, evaluate, objective, pairs,
};
pub use options::{Bounds, CalibrationOptions, Prior, ResidualWeights, ShortPenalty};

/// Which optimiser produced the result.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Optimiser {
    /// Differential evolution's best member.
    De,
    /// Powell's refinement of it.
    Powell,
}

/// Progress of [`calibrate`], for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Progress {
    /// A differential-evolution generation finished (`generation` 0 is the initial population).
    De(de::Generation),
    /// A Powell iteration finished.
    Powell(powell::Iteration),
}

/// What [`calibrate`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationResult {
    /// θ*: the lower-objective candidate of the two optimisers (eq. calibration_optimization).
    pub theta: RadarCalibration,
    /// `J_joint(θ*)`.
    pub objective: f64,
    /// Which optimiser gave θ*.
    pub winner: Optimiser,
    /// Differential evolution's best.
    pub de_theta: RadarCalibration,
    /// `J_joint` there.
    pub de_objective: f64,
    /// Generations run.
    pub de_generations: usize,
    /// Whether its convergence test ended it (not the generation limit).
    pub de_converged: bool,
    /// Powell's result; `None` when disabled or interrupted before it started.
    pub powell_theta: Option<RadarCalibration>,
    /// `J_joint` there.
    pub powell_objective: Option<f64>,
    /// Powell iterations run.
    pub powell_iterations: usize,
    /// Objective evaluations, both optimisers.
    pub evaluations: u64,
    /// Whether `stop()` ended the search early (θ* is then the best so far).
    pub interrupted: bool,
    /// The objective's breakdown at θ*.
    pub evaluation: Evaluation,
}

/// Estimates θ over `data` (eq. calibration_optimization): differential evolution over the box
/// Ω (`opts.bounds`), then Powell from the DE best, keeping the lower of the two. `progress` is
/// called after every DE generation and Powell iteration; `stop()` is checked once per
/// generation (and before every Powell line search) and ends the search with the best so far,
/// marked `interrupted`. Objective evaluations of a generation run on `opts.threads` threads
/// (0 = one per core); the result does not depend on the thread count.
pub fn calibrate(
    data: &CalibrationData,
    opts: &CalibrationOptions,
    progress: &dyn Fn(Progress),
    stop: &dyn Fn() -> bool,
) -> Result<CalibrationResult, CalibError> {
    opts.validate().map_err(CalibError::Options)?;
    let pool = if opts.threads == 0 {
        None
    } else {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
            .map_err(|e| CalibError::Options(vec![format!("threads: {e}")]))?;
        Some(pool)
    };
    Ok(run(pool.as_ref(), data, opts, progress, stop))
}

fn run(
    pool: Option<&rayon::ThreadPool>,
    data: &CalibrationData,
    opts: &CalibrationOptions,
    progress: &dyn Fn(Progress),
    stop: &dyn Fn() -> bool,
) -> CalibrationResult {
    let evaluations = AtomicU64::new(0);
    let f = |x: &[f64]| {
        evaluations.fetch_add(1, Ordering::Relaxed);
        objective(data, opts, &options::from_scaled(x))
    };
    let (lower, upper) = (opts.bounds.lower(), opts.bounds.upper());
    let de_out = de::minimize_in(
        pool,
        &f,
        &lower,
        &upper,
        &opts.de,
        &mut |g| progress(Progress::De(g)),
        stop,
    );
    let de_theta = options::from_scaled(&de_out.x);
    let mut interrupted = de_out.interrupted;
    let mut best = (de_theta, de_out.f, Optimiser::De);
    let (mut powell_theta, mut powell_objective, mut powell_iterations) = (None, None, 0);
    if opts.powell.enabled && !interrupted {
        let p = powell::minimize(
            &f,
            &de_out.x,
            &lower,
            &upper,
            &opts.powell,
            &mut |it| progress(Progress::Powell(it)),
            stop,
        );
        interrupted |= p.interrupted;
        let theta = options::from_scaled(&p.x);
        // Re-score the rounded θ so that the reported objective is exactly J(θ).
        let fp = objective(data, opts, &theta);
        powell_theta = Some(theta);
        powell_objective = Some(fp);
        powell_iterations = p.iterations;
        if fp < best.1 {
            best = (theta, fp, Optimiser::Powell);
        }
    }
    let evaluation = evaluate(data, opts, &best.0);
    CalibrationResult {
        theta: best.0,
        objective: evaluation.objective,
        winner: best.2,
        de_theta,
        de_objective: de_out.f,
        de_generations: de_out.generations,
        de_converged: de_out.converged,
        powell_theta,
        powell_objective,
        powell_iterations,
        evaluations: evaluations.load(Ordering::Relaxed),
        interrupted,
        evaluation,
    }
}
