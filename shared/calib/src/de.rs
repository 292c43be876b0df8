//! Differential evolution: the global, population-based search of the calibration (paper,
//! Methods, "Temporal and Spatial Calibration", eq. calibration_optimization: "a global
//! population-based differential evolution search").
//!
//! This module owns a generic, seeded, deterministic DE minimiser over a box:
//! Latin-hypercube initial population, `rand/1/bin` or `current-to-best/1/bin` mutation with a
//! per-generation dithered scale factor F ∈ [f_min, f_max), binomial crossover with one forced
//! coordinate, out-of-box coordinates reflected at the violated bound (then clamped), greedy
//! one-to-one selection. The trial vectors of a generation are built sequentially from one
//! SplitMix64 stream and evaluated in parallel (rayon), and selection is sequential, so the
//! result does not depend on the thread count. It stops after `generations`, when the
//! population's objective spread falls below `tol_abs + tol_rel · |mean|`, or when `stop()` says
//! so (checked once per generation).

use rayon::prelude::*;
use roadfuse_fusion::synthetic::SplitMix64;
use serde::{Deserialize, Serialize};

/// The mutation strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Strategy {
    /// `v = x_r1 + F (x_r2 − x_r3)`: the most exploratory.
    Rand1Bin,
    /// `v = x_i + F (x_best − x_i) + F (x_r1 − x_r2)`: faster convergence, still global.
    CurrentToBest1Bin,
}

/// Settings of [`minimize`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeOptions {
    /// Population size (at least 5).
    pub population: usize,
    /// Most generations after the initial population.
    pub generations: usize,
    /// Lower end of the dithered scale factor F.
    pub f_min: f64,
    /// Upper end of the dithered scale factor F (F is drawn in `[f_min, f_max)` per
    /// generation; equal ends give a constant F).
    pub f_max: f64,
    /// Crossover probability CR.
    pub cr: f64,
    /// Mutation strategy.
    pub strategy: Strategy,
    /// Seed of the generator.
    pub seed: u64,
    /// Stop when the population's objective standard deviation is at most
    /// `tol_abs + tol_rel · |mean|` (0 and 0 disable it).
    pub tol_rel: f64,
    /// See `tol_rel`.
    pub tol_abs: f64,
}

impl Default for DeOptions {
    fn default() -> Self {
        Self {
            population: 40,
            generations: 60,
            f_min: 0.5,
            f_max: 1.0,
            cr: 0.9,
            strategy: Strategy::CurrentToBest1Bin,
            seed: 1,
            tol_rel: 1e-4,
            tol_abs: 0.0,
        }
    }
}

impl DeOptions {
    /// Every problem, each as `key: message`.
    pub fn validate(&self) -> Vec<String> {
        let mut errors = Vec::new();
        if self.population < 5 {
            errors.push(format!(
                "population: must be at least 5, got {}",
                self.population
            ));
        }
        if self.population > 100_000 {
            errors.push(format!(
                "population: must be at most 100000, got {}",
                self.population
            ));
        }
        let ok_f = |v: f64| v.is_finite() && v > 0.0 && v <= 2.0;
        if !ok_f(self.f_min) || !ok_f(self.f_max) || self.f_min > self.f_max {
            errors.push(format!(
                "f_min, f_max: need 0 < f_min ≤ f_max ≤ 2, got {} and {}",
                self.f_min, self.f_max
            ));
        }
        if !(self.cr.is_finite() && (0.0..=1.0).contains(&self.cr)) {
            errors.push(format!("cr: must be in [0, 1], got {}", self.cr));
        }
        for (key, v) in [("tol_rel", self.tol_rel), ("tol_abs", self.tol_abs)] {
            if !(v.is_finite() && v >= 0.0) {
                errors.push(format!("{key}: must be finite and ≥ 0, got {v}"));
            }
        }
        errors
    }
}

/// What [`minimize`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct DeOutcome {
    /// Best point.
    pub x: Vec<f64>,
    /// Objective at `x`.
    pub f: f64,
    /// Generations run after the initial population.
    pub generations: usize,
    /// Objective evaluations.
    pub evaluations: u64,
    /// Whether the convergence test ended the search.
    pub converged: bool,
    /// Whether `stop()` ended the search.
    pub interrupted: bool,
}

/// One generation's report to the caller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Generation {
    /// Generations done (0 = the initial population).
    pub generation: usize,
    /// The configured maximum.
    pub generations: usize,
    /// Best objective so far.
    pub best_f: f64,
    /// Evaluations so far.
    pub evaluations: u64,
}

/// NaN sorts as the worst value.
fn key(f: f64) -> f64 {
    if f.is_nan() { f64::INFINITY } else { f }
}

/// Uniform integer in `0..n` (`n ≥ 1`).
fn below(rng: &mut SplitMix64, n: usize) -> usize {
    ((rng.uniform() * n as f64) as usize).min(n.saturating_sub(1))
}

/// `v` reflected into `[lo, hi]` at the bound it violates, then clamped.
fn reflect(v: f64, lo: f64, hi: f64) -> f64 {
    let r = if v < lo {
        lo + (lo - v)
    } else if v > hi {
        hi - (v - hi)
    } else {
        v
    };
    r.clamp(lo, hi)
}

/// Minimises `f` over the box `[lower, upper]` (same lengths, `lower < upper` everywhere;
/// checked by the caller's option validation, violations give an empty outcome with `f = ∞`).
/// `on_generation` is called after the initial population and after every generation, on the
/// calling thread. Evaluations run on rayon's current pool.
pub fn minimize<F>(
    f: &F,
    lower: &[f64],
    upper: &[f64],
    opts: &DeOptions,
    on_generation: &mut dyn FnMut(Generation),
    stop: &dyn Fn() -> bool,
) -> DeOutcome
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    minimize_in(None, f, lower, upper, opts, on_generation, stop)
}

/// [`minimize`] with the evaluations on `pool` (`None`: rayon's current pool). The callbacks
/// stay on the calling thread, so they need not be `Sync`.
pub fn minimize_in<F>(
    pool: Option<&rayon::ThreadPool>,
    f: &F,
    lower: &[f64],
    upper: &[f64],
    opts: &DeOptions,
    on_generation: &mut dyn FnMut(Generation),
    stop: &dyn Fn() -> bool,
) -> DeOutcome
where
    F: Fn(&[f64]) -> f64 + Sync,
{
    let eval_all = |xs: &[Vec<f64>]| -> Vec<f64> {
        let go = || xs.par_iter().map(|x| f(x)).collect();
        match pool {
            Some(p) => p.install(go),
            None => go(),
        }
    };
    let dim = lower.len();
    let np = opts.population.max(5);
    if dim == 0 || upper.len() != dim || !lower.iter().zip(upper).all(|(l, u)| l < u) {
        return DeOutcome {
            x: lower.to_vec(),
            f: f64::INFINITY,
            generations: 0,
            evaluations: 0,
            converged: false,
            interrupted: false,
        };
    }
    let mut rng = SplitMix64::new(opts.seed ^ 0x0DE0_CA11_B0A7_5EED);
    // Latin hypercube: each coordinate's range cut into `np` strata, one member per stratum.
    let mut pop = vec![vec![0.0; dim]; np];
    let mut perm: Vec<usize> = (0..np).collect();
    for j in 0..dim {
        for i in (1..np).rev() {
            perm.swap(i, below(&mut rng, i + 1));
        }
        for (i, member) in pop.iter_mut().enumerate() {
            let u = (perm[i] as f64 + rng.uniform()) / np as f64;
            member[j] = lower[j] + u * (upper[j] - lower[j]);
        }
    }
    let mut fit: Vec<f64> = eval_all(&pop);
    let mut evaluations = np as u64;
    let best_index = |fit: &[f64]| {
        fit.iter()
            .enumerate()
            .min_by(|a, b| key(*a.1).total_cmp(&key(*b.1)))
            .map_or(0, |(i, _)| i)
    };
    let mut best = best_index(&fit);
    on_generation(Generation {
        generation: 0,
        generations: opts.generations,
        best_f: fit[best],
        evaluations,
    });
    let mut generations = 0;
    let mut converged = false;
    let mut interrupted = false;
    let mut trials = vec![vec![0.0; dim]; np];
    while generations < opts.generations {
        if stop() {
            interrupted = true;
            break;
        }
        if converged_now(&fit, opts) {
            converged = true;
            break;
        }
        let scale = opts.f_min + (opts.f_max - opts.f_min) * rng.uniform();
        for (i, trial) in trials.iter_mut().enumerate() {
            // Three distinct members, all different from i.
            let mut pick = [i; 3];
            for k in 0..3 {
                loop {
                    let r = below(&mut rng, np);
                    if r != i && !pick[..k].contains(&r) {
                        pick[k] = r;
                        break;
                    }
                }
            }
            let [r1, r2, r3] = pick;
            let forced = below(&mut rng, dim);
            for j in 0..dim {
                let mutant = match opts.strategy {
                    Strategy::Rand1Bin => pop[r1][j] + scale * (pop[r2][j] - pop[r3][j]),
                    Strategy::CurrentToBest1Bin => {
                        pop[i][j]
                            + scale * (pop[best][j] - pop[i][j])
                            + scale * (pop[r1][j] - pop[r2][j])
                    }
                };
                trial[j] = if j == forced || rng.uniform() < opts.cr {
                    reflect(mutant, lower[j], upper[j])
                } else {
                    pop[i][j]
                };
            }
        }
        let trial_fit: Vec<f64> = eval_all(&trials);
        evaluations += np as u64;
        for i in 0..np {
            if key(trial_fit[i]) <= key(fit[i]) {
                std::mem::swap(&mut pop[i], &mut trials[i]);
                fit[i] = trial_fit[i];
            }
        }
        best = best_index(&fit);
        generations += 1;
        on_generation(Generation {
            generation: generations,
            generations: opts.generations,
            best_f: fit[best],
            evaluations,
        });
    }
    DeOutcome {
        x: pop[best].clone(),
        f: fit[best],
        generations,
        evaluations,
        converged,
        interrupted,
    }
}

/// The population's objective spread test.
fn converged_now(fit: &[f64], opts: &DeOptions) -> bool {
    if opts.tol_rel == 0.0 && opts.tol_abs == 0.0 {
        return false;
    }
    if fit.iter().any(|v| !v.is_finite()) {
        return false;
    }
    let n = fit.len() as f64;
    let mean = fit.iter().sum::<f64>() / n;
    let var = fit.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    var.sqrt() <= opts.tol_abs + opts.tol_rel * mean.abs()
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::TAU;

    fn run(
        f: &(dyn Fn(&[f64]) -> f64 + Sync),
        lo: &[f64],
        hi: &[f64],
        opts: &DeOptions,
    ) -> DeOutcome {
        minimize(&|x: &[f64]| f(x), lo, hi, opts, &mut |_| {}, &|| false)
    }

    const SHIFT: [f64; 4] = [1.3, -2.1, 0.7, 3.4];

    fn sphere(x: &[f64]) -> f64 {
        x.iter().zip(SHIFT).map(|(v, s)| (v - s) * (v - s)).sum()
    }

    fn rastrigin(x: &[f64]) -> f64 {
        x.iter()
            .zip(SHIFT)
            .map(|(v, s)| {
                let z = v - s;
                z * z - 10.0 * (TAU * z).cos() + 10.0
            })
            .sum()
    }

    #[test]
    fn finds_the_shifted_sphere_minimum_in_4d() {
        for strategy in [Strategy::Rand1Bin, Strategy::CurrentToBest1Bin] {
            let opts = DeOptions {
                generations: 300,
                strategy,
                tol_rel: 0.0,
                ..DeOptions::default()
            };
            let out = run(&sphere, &[-5.0; 4], &[5.0; 4], &opts);
            for (v, s) in out.x.iter().zip(SHIFT) {
                assert!((v - s).abs() < 1e-4, "{strategy:?}: {:?}", out.x);
            }
            assert_eq!(out.evaluations, 40 * 301);
        }
    }

    #[test]
    fn finds_the_shifted_rastrigin_global_minimum_in_4d() {
        // Rastrigin has ~10⁴ local minima in this box; the global one is at SHIFT.
        for strategy in [Strategy::Rand1Bin, Strategy::CurrentToBest1Bin] {
            let opts = DeOptions {
                population: 60,
                generations: 400,
                strategy,
                tol_rel: 0.0,
                ..DeOptions::default()
            };
            let out = run(&rastrigin, &[-5.12; 4], &[5.12; 4], &opts);
            assert!(out.f < 1e-6, "{strategy:?}: f {} at {:?}", out.f, out.x);
            for (v, s) in out.x.iter().zip(SHIFT) {
                assert!((v - s).abs() < 1e-3, "{strategy:?}: {:?}", out.x);
            }
        }
    }

    #[test]
    fn is_deterministic_and_seed_dependent() {
        let opts = DeOptions {
            generations: 20,
            ..DeOptions::default()
        };
        let a = run(&rastrigin, &[-5.0; 4], &[5.0; 4], &opts);
        let b = run(&rastrigin, &[-5.0; 4], &[5.0; 4], &opts);
        assert_eq!(a, b);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().ok();
        assert!(pool.is_some());
        let c = minimize_in(
            pool.as_ref(),
            &rastrigin,
            &[-5.0; 4],
            &[5.0; 4],
            &opts,
            &mut |_| {},
            &|| false,
        );
        assert_eq!(c, a, "thread count changed the result");
        let d = run(
            &rastrigin,
            &[-5.0; 4],
            &[5.0; 4],
            &DeOptions { seed: 2, ..opts },
        );
        assert_ne!(a.x, d.x);
    }

    #[test]
    fn stays_inside_the_box() {
        // The minimum lies outside the box: the search must end on the bound, never beyond.
        let f = |x: &[f64]| x.iter().map(|v| (v - 10.0).powi(2)).sum::<f64>();
        let seen = std::sync::Mutex::new(Vec::new());
        let g = |x: &[f64]| {
            if let Ok(mut s) = seen.lock() {
                s.push(x.to_vec());
            }
            f(x)
        };
        let opts = DeOptions {
            generations: 50,
            tol_rel: 0.0,
            ..DeOptions::default()
        };
        let out = minimize(&g, &[-1.0; 3], &[2.0; 3], &opts, &mut |_| {}, &|| false);
        let seen = seen.into_inner().unwrap_or_default();
        assert!(!seen.is_empty());
        assert!(seen.iter().flatten().all(|v| (-1.0..=2.0).contains(v)));
        assert!(out.x.iter().all(|v| (v - 2.0).abs() < 1e-3), "{:?}", out.x);
    }

    #[test]
    fn stop_and_convergence_end_the_search() {
        let calls = std::cell::Cell::new(0);
        let stop = || {
            calls.set(calls.get() + 1);
            calls.get() > 3
        };
        let mut reports = Vec::new();
        let out = minimize(
            &sphere,
            &[-5.0; 4],
            &[5.0; 4],
            &DeOptions::default(),
            &mut |g| reports.push(g),
            &stop,
        );
        assert!(out.interrupted);
        assert_eq!(out.generations, 3);
        assert_eq!(reports.len(), 4);
        assert!(reports.windows(2).all(|w| w[1].best_f <= w[0].best_f));
        // A constant function converges at once.
        let flat = minimize(
            &|_: &[f64]| 1.0,
            &[0.0; 2],
            &[1.0; 2],
            &DeOptions::default(),
            &mut |_| {},
            &|| false,
        );
        assert!(flat.converged);
        assert_eq!(flat.generations, 0);
    }

    #[test]
    fn refuses_an_empty_box_without_panicking() {
        let out = run(&sphere, &[1.0; 4], &[1.0; 4], &DeOptions::default());
        assert_eq!(out.evaluations, 0);
        assert!(out.f.is_infinite());
        let nan = run(
            &|_: &[f64]| f64::NAN,
            &[0.0; 2],
            &[1.0; 2],
            &DeOptions {
                generations: 3,
                ..DeOptions::default()
            },
        );
        assert!(nan.f.is_nan());
        let bad = DeOptions {
            population: 2,
            f_min: 1.5,
            f_max: 1.0,
            cr: 2.0,
            tol_rel: -1.0,
            ..DeOptions::default()
        };
        assert_eq!(bad.validate().len(), 4, "{:?}", bad.validate());
        assert!(DeOptions::default().validate().is_empty());
    }
}
