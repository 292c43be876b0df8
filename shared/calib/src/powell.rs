//! Powell's direction-set method: the local refinement from the differential-evolution best
//! (paper, Methods, "Temporal and Spatial Calibration", eq. calibration_optimization: "followed
//! by a local Powell refinement").
//!
//! This module owns a derivative-free, box-constrained Powell minimiser: coordinate directions
//! scaled by `initial_step` × the box width, one line minimisation per direction and iteration,
//! the extrapolation test of Powell (1964) / Numerical Recipes §10.7 deciding whether the
//! iteration's net displacement replaces the direction of largest decrease. Each line search
//! brackets a minimum from the current point outward (golden-ratio expansion, clipped to the part
//! of the line inside the box) and then runs Brent's bounded minimiser (golden section with
//! parabolic steps) inside the bracket. A line search never returns a point worse than its start,
//! so the objective never increases.

use serde::{Deserialize, Serialize};

/// Settings of [`minimize`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PowellOptions {
    /// Whether to refine at all (false: the differential-evolution best is the result).
    pub enabled: bool,
    /// Most iterations (one sweep over all directions each).
    pub max_iterations: usize,
    /// Most objective evaluations.
    pub max_evaluations: u64,
    /// Line-search tolerance, in the optimiser's scaled units along the search line.
    pub xtol: f64,
    /// Stop when an iteration improves the objective by at most
    /// `ftol · (|f_old| + |f_new|) / 2`.
    pub ftol: f64,
    /// Length of the initial directions as a fraction of each coordinate's box width.
    pub initial_step: f64,
}

impl Default for PowellOptions {
    fn default() -> Self {
        Self {
            enabled: true,
            max_iterations: 20,
            max_evaluations: 1_500,
            xtol: 1e-3,
            ftol: 1e-6,
            initial_step: 0.02,
        }
    }
}

impl PowellOptions {
    /// Every problem, each as `key: message`.
    pub fn validate(&self) -> Vec<String> {
        let mut errors = Vec::new();
        if self.max_iterations == 0 {
            errors.push("max_iterations: must be at least 1".to_owned());
        }
        if self.max_evaluations == 0 {
            errors.push("max_evaluations: must be at least 1".to_owned());
        }
        for (key, v) in [("xtol", self.xtol), ("ftol", self.ftol)] {
            if !(v.is_finite() && v > 0.0) {
                errors.push(format!("{key}: must be finite and > 0, got {v}"));
            }
        }
        let s = self.initial_step;
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            errors.push(format!("initial_step: must be in (0, 1], got {s}"));
        }
        errors
    }
}

/// What [`minimize`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct PowellOutcome {
    /// Best point.
    pub x: Vec<f64>,
    /// Objective at `x`.
    pub f: f64,
    /// Iterations done.
    pub iterations: usize,
    /// Objective evaluations.
    pub evaluations: u64,
    /// Whether the `ftol` test ended the search (not an iteration or evaluation limit).
    pub converged: bool,
    /// Whether `stop()` ended the search.
    pub interrupted: bool,
}

/// One iteration's report to the caller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Iteration {
    /// Iterations done.
    pub iteration: usize,
    /// The configured maximum.
    pub max_iterations: usize,
    /// Best objective so far.
    pub best_f: f64,
    /// Evaluations so far.
    pub evaluations: u64,
}

/// The objective with an evaluation counter; NaN counts as +∞.
struct Counted<'a> {
    f: &'a dyn Fn(&[f64]) -> f64,
    evaluations: u64,
}

impl Counted<'_> {
    fn eval(&mut self, x: &[f64]) -> f64 {
        self.evaluations += 1;
        let v = (self.f)(x);
        if v.is_nan() { f64::INFINITY } else { v }
    }
}

/// The range `[t_lo, t_hi]` (containing 0) of `t` with `x + t·d` inside the box.
fn feasible_range(x: &[f64], d: &[f64], lower: &[f64], upper: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for j in 0..x.len() {
        if d[j] == 0.0 {
            continue;
        }
        let a = (lower[j] - x[j]) / d[j];
        let b = (upper[j] - x[j]) / d[j];
        let (a, b) = if a < b { (a, b) } else { (b, a) };
        lo = lo.max(a);
        hi = hi.min(b);
    }
    (lo.min(0.0), hi.max(0.0))
}

/// `x + t·d`, clamped into the box against rounding.
fn along(x: &[f64], d: &[f64], t: f64, lower: &[f64], upper: &[f64], out: &mut [f64]) {
    for j in 0..x.len() {
        out[j] = (x[j] + t * d[j]).clamp(lower[j], upper[j]);
    }
}

const GOLD: f64 = 1.618_033_988_749_895;

/// Line minimisation of `φ(t) = f(x + t·d)` over the feasible part of the line, starting at
/// `t = 0` with value `f0`. Returns the best `(t, φ(t))` seen (never worse than `(0, f0)`).
fn line_search(
    cf: &mut Counted<'_>,
    x: &[f64],
    d: &[f64],
    f0: f64,
    (lower, upper): (&[f64], &[f64]),
    xtol: f64,
    scratch: &mut [f64],
) -> (f64, f64) {
    let (t_lo, t_hi) = feasible_range(x, d, lower, upper);
    let mut best = (0.0, f0);
    let mut phi = |t: f64, best: &mut (f64, f64)| {
        along(x, d, t, lower, upper, scratch);
        let v = cf.eval(scratch);
        if v < best.1 {
            *best = (t, v);
        }
        v
    };
    // Bracket: step 1 (the direction's own length) forward, else backward, then expand.
    let step = 1.0_f64;
    let t1 = step.min(t_hi);
    let f1 = if t1 > 0.0 {
        phi(t1, &mut best)
    } else {
        f64::INFINITY
    };
    let (mut a, mut fa, mut b, mut fb) = if f1 < f0 {
        (0.0, f0, t1, f1)
    } else {
        let tm = (-step).max(t_lo);
        let fm = if tm < 0.0 {
            phi(tm, &mut best)
        } else {
            f64::INFINITY
        };
        if fm < f0 {
            (0.0, f0, tm, fm)
        } else {
            // 0 is below both neighbours: the bracket is [tm, t1].
            let (lo, hi) = (tm.min(0.0), t1.max(0.0));
            if hi > lo {
                brent(&mut |t| phi(t, &mut best), lo, hi, xtol);
            }
            return best;
        }
    };
    let bound = if b > a { t_hi } else { t_lo };
    let (lo, hi);
    let mut expansions = 0;
    loop {
        let next = (b + GOLD * (b - a)).clamp(t_lo, t_hi);
        if next == b || expansions >= 60 {
            // At the box edge (or expanded too far): the minimum is between a and the bound.
            let (p, q) = if a < bound { (a, bound) } else { (bound, a) };
            (lo, hi) = (p, q);
            break;
        }
        let fnext = phi(next, &mut best);
        expansions += 1;
        if fnext >= fb {
            let (p, q) = if a < next { (a, next) } else { (next, a) };
            (lo, hi) = (p, q);
            break;
        }
        (a, fa, b, fb) = (b, fb, next, fnext);
    }
    let _ = fa;
    if hi > lo {
        brent(&mut |t| phi(t, &mut best), lo, hi, xtol);
    }
    best
}

/// Brent's bounded scalar minimiser on `[a, b]` (Brent 1973, ch. 5; the `fminbound` form):
/// golden-section steps with parabolic interpolation when it is acceptable. Returns the best
/// `(t, φ(t))` it evaluated.
fn brent(phi: &mut dyn FnMut(f64) -> f64, a: f64, b: f64, xatol: f64) -> (f64, f64) {
    let sqrt_eps = f64::EPSILON.sqrt();
    let golden_mean = 0.5 * (3.0 - 5.0_f64.sqrt());
    let (mut a, mut b) = (a, b);
    let mut fulc = a + golden_mean * (b - a);
    let mut nfc = fulc;
    let mut xf = fulc;
    let mut rat = 0.0_f64;
    let mut e = 0.0_f64;
    let mut fx = phi(xf);
    let mut ffulc = fx;
    let mut fnfc = fx;
    let mut xm = 0.5 * (a + b);
    let mut tol1 = sqrt_eps * xf.abs() + xatol / 3.0;
    let mut tol2 = 2.0 * tol1;
    let mut evaluations = 1;
    while (xf - xm).abs() > tol2 - 0.5 * (b - a) && evaluations < 200 {
        let mut golden = true;
        if e.abs() > tol1 {
            golden = false;
            let mut r = (xf - nfc) * (fx - ffulc);
            let mut q = (xf - fulc) * (fx - fnfc);
            let mut p = (xf - fulc) * q - (xf - nfc) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            r = e;
            e = rat;
            if p.abs() < (0.5 * q * r).abs() && p > q * (a - xf) && p < q * (b - xf) {
                rat = p / q;
                let x = xf + rat;
                if (x - a) < tol2 || (b - x) < tol2 {
                    let si = if xm - xf >= 0.0 { 1.0 } else { -1.0 };
                    rat = tol1 * si;
                }
            } else {
                golden = true;
            }
        }
        if golden {
            e = if xf >= xm { a - xf } else { b - xf };
            rat = golden_mean * e;
        }
        let si = if rat >= 0.0 { 1.0 } else { -1.0 };
        let x = xf + si * rat.abs().max(tol1);
        let fu = phi(x);
        evaluations += 1;
        if fu <= fx {
            if x >= xf {
                a = xf;
            } else {
                b = xf;
            }
            (fulc, ffulc) = (nfc, fnfc);
            (nfc, fnfc) = (xf, fx);
            (xf, fx) = (x, fu);
        } else {
            if x < xf {
                a = x;
            } else {
                b = x;
            }
            if fu <= fnfc || nfc == xf {
                (fulc, ffulc) = (nfc, fnfc);
                (nfc, fnfc) = (x, fu);
            } else if fu <= ffulc || fulc == xf || fulc == nfc {
                (fulc, ffulc) = (x, fu);
            }
        }
        xm = 0.5 * (a + b);
        tol1 = sqrt_eps * xf.abs() + xatol / 3.0;
        tol2 = 2.0 * tol1;
    }
    (xf, fx)
}

/// Minimises `f` from `x0` inside the box `[lower, upper]` (`x0` is clamped into it). Lengths
/// must agree and `lower < upper`; otherwise `x0` is returned unevaluated with `f = ∞`.
/// `on_iteration` is called after every iteration; `stop()` is checked before every line search.
pub fn minimize(
    f: &dyn Fn(&[f64]) -> f64,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    opts: &PowellOptions,
    on_iteration: &mut dyn FnMut(Iteration),
    stop: &dyn Fn() -> bool,
) -> PowellOutcome {
    let n = x0.len();
    if n == 0
        || lower.len() != n
        || upper.len() != n
        || !lower.iter().zip(upper).all(|(l, u)| l < u)
    {
        return PowellOutcome {
            x: x0.to_vec(),
            f: f64::INFINITY,
            iterations: 0,
            evaluations: 0,
            converged: false,
            interrupted: false,
        };
    }
    let mut cf = Counted { f, evaluations: 0 };
    let mut x: Vec<f64> = (0..n).map(|j| x0[j].clamp(lower[j], upper[j])).collect();
    let mut fval = cf.eval(&x);
    let mut dirs: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut d = vec![0.0; n];
            d[i] = opts.initial_step * (upper[i] - lower[i]);
            d
        })
        .collect();
    let mut scratch = vec![0.0; n];
    let mut iterations = 0;
    let mut converged = false;
    let mut interrupted = false;
    let budget_left = |cf: &Counted<'_>| cf.evaluations < opts.max_evaluations;
    'outer: while iterations < opts.max_iterations && budget_left(&cf) {
        let x_start = x.clone();
        let f_start = fval;
        let mut biggest = (0usize, 0.0_f64);
        for (i, d) in dirs.iter().enumerate() {
            if stop() {
                interrupted = true;
                break 'outer;
            }
            if !budget_left(&cf) {
                break 'outer;
            }
            let norm = d.iter().map(|v| v * v).sum::<f64>().sqrt();
            if norm == 0.0 {
                continue;
            }
            let before = fval;
            let (t, ft) = line_search(
                &mut cf,
                &x,
                d,
                fval,
                (lower, upper),
                opts.xtol / norm,
                &mut scratch,
            );
            if ft < fval {
                along(&x.clone(), d, t, lower, upper, &mut x);
                fval = ft;
            }
            if before - fval > biggest.1 {
                biggest = (i, before - fval);
            }
        }
        iterations += 1;
        on_iteration(Iteration {
            iteration: iterations,
            max_iterations: opts.max_iterations,
            best_f: fval,
            evaluations: cf.evaluations,
        });
        if 2.0 * (f_start - fval) <= opts.ftol * (f_start.abs() + fval.abs()) + 1e-20 {
            converged = true;
            break;
        }
        if !budget_left(&cf) {
            break;
        }
        // The net displacement of this iteration, and the point one more displacement away.
        let disp: Vec<f64> = (0..n).map(|j| x[j] - x_start[j]).collect();
        let (_, t_hi) = feasible_range(&x, &disp, lower, upper);
        along(&x, &disp, t_hi.min(1.0), lower, upper, &mut scratch);
        let f_ext = cf.eval(&scratch);
        if f_ext < f_start {
            let delta = biggest.1;
            let t = 2.0 * (f_start - 2.0 * fval + f_ext) * (f_start - fval - delta).powi(2)
                - delta * (f_start - f_ext).powi(2);
            if t < 0.0 {
                let norm = disp.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm > 0.0 {
                    let (tt, ft) = line_search(
                        &mut cf,
                        &x,
                        &disp,
                        fval,
                        (lower, upper),
                        opts.xtol / norm,
                        &mut scratch,
                    );
                    if ft < fval {
                        along(&x.clone(), &disp, tt, lower, upper, &mut x);
                        fval = ft;
                    }
                    let last = n - 1;
                    dirs[biggest.0] = dirs[last].clone();
                    dirs[last] = disp;
                }
            }
        }
    }
    PowellOutcome {
        x,
        f: fval,
        iterations,
        evaluations: cf.evaluations,
        converged,
        interrupted,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(
        f: &dyn Fn(&[f64]) -> f64,
        x0: &[f64],
        lo: f64,
        hi: f64,
        opts: &PowellOptions,
    ) -> PowellOutcome {
        let n = x0.len();
        minimize(
            f,
            x0,
            &vec![lo; n],
            &vec![hi; n],
            opts,
            &mut |_| {},
            &|| false,
        )
    }

    fn tight() -> PowellOptions {
        PowellOptions {
            max_iterations: 500,
            max_evaluations: 100_000,
            xtol: 1e-9,
            ftol: 1e-14,
            initial_step: 0.05,
            ..PowellOptions::default()
        }
    }

    #[test]
    fn minimises_a_rotated_ill_conditioned_quadratic() {
        // f = zᵀ diag(1, 30, 200, 5) z with z = R(x − c), R a rotation in two planes.
        let c = [0.7, -1.9, 2.2, 0.3];
        let f = |x: &[f64]| {
            let d: Vec<f64> = x.iter().zip(c).map(|(v, c)| v - c).collect();
            let (s1, c1) = 0.6_f64.sin_cos();
            let (s2, c2) = (-1.1_f64).sin_cos();
            let z = [
                c1 * d[0] - s1 * d[1],
                s1 * d[0] + c1 * d[1],
                c2 * d[2] - s2 * d[3],
                s2 * d[2] + c2 * d[3],
            ];
            z[0] * z[0] + 30.0 * z[1] * z[1] + 200.0 * z[2] * z[2] + 5.0 * z[3] * z[3]
        };
        let out = run(&f, &[4.0, 4.0, -4.0, -4.0], -5.0, 5.0, &tight());
        for (v, want) in out.x.iter().zip(c) {
            assert!(
                (v - want).abs() < 1e-4,
                "{:?} after {} evals",
                out.x,
                out.evaluations
            );
        }
        assert!(out.converged);
    }

    #[test]
    fn minimises_rosenbrock() {
        let f = |x: &[f64]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
        let out = run(&f, &[-1.2, 1.0], -5.0, 5.0, &tight());
        assert!(
            (out.x[0] - 1.0).abs() < 1e-4 && (out.x[1] - 1.0).abs() < 1e-4,
            "{:?}",
            out
        );
        // 4-D Rosenbrock as well, from a start in the global minimum's basin (it also has a local
        // minimum near (−0.78, 0.61, 0.38, 0.15), which a local method rightly stops in).
        let f4 = |x: &[f64]| {
            (0..3)
                .map(|i| (1.0 - x[i]).powi(2) + 100.0 * (x[i + 1] - x[i] * x[i]).powi(2))
                .sum::<f64>()
        };
        let out = run(&f4, &[0.0, 0.0, 0.0, 0.0], -5.0, 5.0, &tight());
        assert!(out.x.iter().all(|v| (v - 1.0).abs() < 1e-4), "{:?}", out);
    }

    #[test]
    fn respects_the_box_and_never_gets_worse() {
        // Minimum outside the box at (3, 3): the answer is the corner (2, 2).
        let f = |x: &[f64]| (x[0] - 3.0).powi(2) + (x[1] - 3.0).powi(2) + x[0] * x[1] * 0.1;
        let seen = std::cell::RefCell::new(Vec::new());
        let g = |x: &[f64]| {
            seen.borrow_mut().push(x.to_vec());
            f(x)
        };
        let mut reports = Vec::new();
        let out = minimize(
            &g,
            &[0.0, 0.0],
            &[-2.0, -2.0],
            &[2.0, 2.0],
            &tight(),
            &mut |it| reports.push(it.best_f),
            &|| false,
        );
        assert!(
            seen.borrow()
                .iter()
                .flatten()
                .all(|v| (-2.0..=2.0).contains(v))
        );
        assert!(
            (out.x[0] - 2.0).abs() < 1e-6 && (out.x[1] - 2.0).abs() < 1e-6,
            "{out:?}"
        );
        assert!(reports.windows(2).all(|w| w[1] <= w[0]));
        // A start outside the box is clamped in.
        let out = run(&f, &[9.0, -9.0], -2.0, 2.0, &tight());
        assert!(out.x.iter().all(|v| (-2.0..=2.0).contains(v)));
    }

    #[test]
    fn brent_finds_a_scalar_minimum() {
        let mut phi = |t: f64| (t - 0.3).powi(2) + 1.0;
        let (t, ft) = brent(&mut phi, -2.0, 3.0, 1e-10);
        assert!((t - 0.3).abs() < 1e-8 && (ft - 1.0).abs() < 1e-12);
    }

    #[test]
    fn limits_stop_and_bad_input() {
        let f = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>();
        let out = run(
            &f,
            &[1.0, 2.0],
            -5.0,
            5.0,
            &PowellOptions {
                max_evaluations: 7,
                ..tight()
            },
        );
        assert!(out.evaluations <= 7 + 60, "{}", out.evaluations);
        assert!(out.f < 5.0);
        let stopped = minimize(
            &f,
            &[1.0, 2.0],
            &[-5.0; 2],
            &[5.0; 2],
            &tight(),
            &mut |_| {},
            &|| true,
        );
        assert!(stopped.interrupted);
        assert_eq!(stopped.evaluations, 1);
        let bad = minimize(&f, &[1.0], &[2.0], &[1.0], &tight(), &mut |_| {}, &|| false);
        assert!(bad.f.is_infinite() && bad.evaluations == 0);
        let nan = run(&|_: &[f64]| f64::NAN, &[0.5], 0.0, 1.0, &tight());
        assert!(nan.f.is_infinite());
        let opts = PowellOptions {
            max_iterations: 0,
            max_evaluations: 0,
            xtol: 0.0,
            ftol: f64::NAN,
            initial_step: 2.0,
            enabled: true,
        };
        assert_eq!(opts.validate().len(), 5);
        assert!(PowellOptions::default().validate().is_empty());
    }
}
