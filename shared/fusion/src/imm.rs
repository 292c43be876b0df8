//! The interacting multiple model (IMM) estimator over three motion modes — stationary
//! ([`crate::motion::stationary`]), constant velocity ([`crate::motion::cv`]) and CTRV
//! ([`crate::motion::ctrv`], the paper's) — for stop-and-go traffic (issue 15, not in the
//! paper; H. A. P. Blom and Y. Bar-Shalom, "The interacting multiple model algorithm for
//! systems with Markovian switching coefficients", IEEE TAC 33(8), 1988; Bar-Shalom, Li,
//! Kirubarajan, "Estimation with Applications to Tracking and Navigation", §11.6).
//!
//! A track keeps one EKF estimate per mode and the mode probabilities `μ`. Each operation ends
//! by writing the *combined* estimate, the Gaussian moment match of the mixture
//! `x = Σ μ_j x_j`, `P = Σ μ_j (P_j + (x_j − x)(x_j − x)ᵀ)`, which is what the gate, the
//! association cost, the fusion policies and the wire see: the rest of the tracker does not know
//! the track is an IMM.
//!
//! **Predict** over `T` (one IMM cycle's interaction and mode-matched prediction):
//! 1. mode switching as a continuous-time Markov chain: mode `i` is left at rate `1/τ_i` (`τ_i`
//!    its mean sojourn time, `[imm] sojourn_s`), to either other mode with equal probability:
//!    `p_ii = e^(−T/τ_i)`, `p_ij = (1 − p_ii)/2`; so `T = 0` switches nothing;
//! 2. mixing: `c_j = Σ_i p_ij μ_i`, `μ_{i|j} = p_ij μ_i / c_j`, `x⁰_j = Σ_i μ_{i|j} x_i`,
//!    `P⁰_j = Σ_i μ_{i|j} (P_i + (x_i − x⁰_j)(x_i − x⁰_j)ᵀ)`;
//! 3. each mode's EKF prediction from `(x⁰_j, P⁰_j)` with its model; `μ_j ← c_j`.
//!
//! **Update** with a position measurement `(z, R)` (an SEKF update, or the AEKF's merged one):
//! each mode's EKF update, and `μ_j ∝ μ_j Λ_j` with the mode-matched likelihood
//! `Λ_j = N(ν_j; 0, S_j)` (in logarithms, scaled by the largest, so no likelihood underflows).
//! A mode whose update fails keeps its prediction and gets `Λ_j = 0`; if every mode fails the
//! update is refused and nothing changes. Probabilities are kept at least `min_probability`
//! (renormalised), so a mode can always come back.
//!
//! Headings are averaged as angles: every difference is wrapped to (−π, π] against a reference
//! heading (the target mode's in the mixing, the most probable mode's in the combination).
//!
//! Every mode uses the method's σ_a and σ_ψ̇ except the stationary one, which has its own small
//! disturbance (`[imm] stationary_sigma_a_mps2`, `stationary_sigma_yaw_rate_radps`).
//! Fixed-size arrays only: nothing allocates.

use nalgebra::{Matrix2, Vector2};

use crate::ekf::{Estimate, canonicalize, symmetrize};
use crate::estimator::{Estimator, UpdateError};
use crate::motion::ctrv::Ctrv;
use crate::motion::cv::Cv;
use crate::motion::stationary::Stationary;
use crate::motion::{Mat5, ProcessNoise, State, YAW, wrap_angle};

/// Number of modes: stationary, constant velocity, CTRV, in this order.
pub const MODES: usize = 3;
/// The modes' names, in order.
pub const MODE_NAMES: [&str; MODES] = ["stationary", "cv", "ctrv"];

/// The IMM's settings (`[imm]` in tracker.toml).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImmOptions {
    /// Mean time spent in each mode before switching (stationary, cv, ctrv), s; each > 0.
    pub sojourn_s: [f64; MODES],
    /// Mode probabilities of a new track (stationary, cv, ctrv); each ≥ 0, summing to 1.
    pub initial: [f64; MODES],
    /// The stationary mode's creep acceleration σ_a, m/s².
    pub stationary_sigma_a_mps2: f64,
    /// The stationary mode's yaw-rate disturbance σ_ψ̇, rad/s.
    pub stationary_sigma_yaw_rate_radps: f64,
    /// Floor of every mode probability, in [0, 1/3).
    pub min_probability: f64,
}

impl Default for ImmOptions {
    fn default() -> Self {
        Self {
            sojourn_s: [8.0, 8.0, 4.0],
            initial: [0.2, 0.4, 0.4],
            stationary_sigma_a_mps2: 0.3,
            stationary_sigma_yaw_rate_radps: 0.05,
            min_probability: 1e-4,
        }
    }
}

impl ImmOptions {
    /// Every problem, as `(key, message)`.
    pub fn problems(&self) -> Vec<(String, String)> {
        let mut p = Vec::new();
        for (k, &t) in self.sojourn_s.iter().enumerate() {
            if !(t.is_finite() && t > 0.0) {
                p.push((
                    format!("sojourn_s[{k}]"),
                    format!("must be finite and > 0 s ({}), got {t}", MODE_NAMES[k]),
                ));
            }
        }
        let sum: f64 = self.initial.iter().sum();
        if !(self.initial.iter().all(|m| m.is_finite() && *m >= 0.0) && (sum - 1.0).abs() < 1e-9) {
            p.push((
                "initial".into(),
                format!("must be ≥ 0 each and sum to 1, got {:?}", self.initial),
            ));
        }
        for (key, v) in [
            ("stationary_sigma_a_mps2", self.stationary_sigma_a_mps2),
            (
                "stationary_sigma_yaw_rate_radps",
                self.stationary_sigma_yaw_rate_radps,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                p.push((key.into(), format!("must be finite and > 0, got {v}")));
            }
        }
        if !(self.min_probability.is_finite()
            && (0.0..1.0 / MODES as f64).contains(&self.min_probability))
        {
            p.push((
                "min_probability".into(),
                format!("must be in [0, 1/3), got {}", self.min_probability),
            ));
        }
        p
    }
}

/// A track's IMM state: one estimate per mode and the mode probabilities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImmState {
    /// The mode-matched estimates (stationary, cv, ctrv).
    pub modes: [Estimate; MODES],
    /// The mode probabilities, summing to 1.
    pub mu: [f64; MODES],
}

/// The IMM's models and settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imm {
    stationary: Stationary,
    cv: Cv,
    ctrv: Ctrv,
    opts: ImmOptions,
}

impl Imm {
    /// The IMM of a method with process noise `noise` (the moving modes') and settings `opts`.
    pub fn new(noise: ProcessNoise, opts: ImmOptions) -> Self {
        Self {
            stationary: Stationary::new(ProcessNoise {
                sigma_a_mps2: opts.stationary_sigma_a_mps2,
                sigma_yaw_rate_radps: opts.stationary_sigma_yaw_rate_radps,
            }),
            cv: Cv::new(noise),
            ctrv: Ctrv::new(noise),
            opts,
        }
    }

    /// The settings.
    pub fn options(&self) -> &ImmOptions {
        &self.opts
    }

    /// The state of a track born with estimate `e`: every mode starts from it, with the
    /// configured initial probabilities.
    pub fn start(&self, e: &Estimate) -> ImmState {
        ImmState {
            modes: [*e; MODES],
            mu: self.opts.initial,
        }
    }

    /// The mode transition probabilities over `dt_s`: `p[i][j]` from mode i to mode j.
    pub fn transition(&self, dt_s: f64) -> [[f64; MODES]; MODES] {
        let mut p = [[0.0; MODES]; MODES];
        for (i, row) in p.iter_mut().enumerate() {
            let stay = (-dt_s.max(0.0) / self.opts.sojourn_s[i]).exp();
            let leave = (1.0 - stay) / (MODES - 1) as f64;
            for (j, pij) in row.iter_mut().enumerate() {
                *pij = if i == j { stay } else { leave };
            }
        }
        p
    }

    /// Interaction and mode-matched prediction over `dt_s` (module docs); returns the combined
    /// estimate. `dt_s = 0` changes nothing.
    pub fn predict(&self, s: &mut ImmState, dt_s: f64) -> Estimate {
        if dt_s == 0.0 {
            return combine(&s.modes, &s.mu);
        }
        let p = self.transition(dt_s);
        let mut c = [0.0; MODES];
        for (j, cj) in c.iter_mut().enumerate() {
            *cj = (0..MODES).map(|i| p[i][j] * s.mu[i]).sum();
        }
        let mut mixed = s.modes;
        for j in 0..MODES {
            if c[j] <= 0.0 {
                continue;
            }
            let mut w = [0.0; MODES];
            for (i, wi) in w.iter_mut().enumerate() {
                *wi = p[i][j] * s.mu[i] / c[j];
            }
            mixed[j] = moment_match(&s.modes, &w, s.modes[j].x[YAW]);
        }
        for (j, e) in mixed.iter_mut().enumerate() {
            match j {
                0 => e.predict_by(&self.stationary, dt_s),
                1 => e.predict_by(&self.cv, dt_s),
                _ => e.predict_by(&self.ctrv, dt_s),
            }
        }
        s.modes = mixed;
        s.mu = c;
        self.floor(&mut s.mu);
        combine(&s.modes, &s.mu)
    }

    /// Every mode's update with `z`, `r` and the mode probabilities' (module docs); returns the
    /// combined estimate. On error (every mode's update failed) nothing changes.
    pub fn update(
        &self,
        s: &mut ImmState,
        z: &Vector2<f64>,
        r: &Matrix2<f64>,
    ) -> Result<Estimate, UpdateError> {
        let mut modes = s.modes;
        let mut log_l = [f64::NEG_INFINITY; MODES];
        let mut err = UpdateError::SingularInnovation;
        for (j, e) in modes.iter_mut().enumerate() {
            let Ok(inn) = e.innovation(z, r) else {
                continue;
            };
            let det = inn.s.determinant();
            if !(det.is_finite() && det > 0.0) {
                continue;
            }
            match e.update_with(&inn, r) {
                Ok(()) => {
                    log_l[j] =
                        -0.5 * inn.d2() - (2.0 * core::f64::consts::PI).ln() - 0.5 * det.ln();
                }
                Err(e) => err = e,
            }
        }
        let best = log_l.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !best.is_finite() {
            return Err(err);
        }
        let mut mu = [0.0; MODES];
        for j in 0..MODES {
            // A failed mode keeps its prediction (its likelihood is 0).
            if !log_l[j].is_finite() {
                modes[j] = s.modes[j];
            }
            mu[j] = s.mu[j] * (log_l[j] - best).exp();
        }
        let sum: f64 = mu.iter().sum();
        if !(sum.is_finite() && sum > 0.0) {
            return Err(UpdateError::NonFinite);
        }
        mu.iter_mut().for_each(|m| *m /= sum);
        self.floor(&mut mu);
        s.modes = modes;
        s.mu = mu;
        Ok(combine(&s.modes, &s.mu))
    }

    /// Keeps every probability at least `min_probability`, summing to 1.
    fn floor(&self, mu: &mut [f64; MODES]) {
        let lo = self.opts.min_probability;
        let sum: f64 = mu.iter().map(|m| m.max(lo)).sum();
        if sum > 0.0 && sum.is_finite() {
            mu.iter_mut().for_each(|m| *m = m.max(lo) / sum);
        }
    }
}

/// The moment match `Σ w_i N(x_i, P_i)` of estimates with weights `w` (summing to 1), headings
/// averaged as angles about `ref_yaw`.
fn moment_match(e: &[Estimate; MODES], w: &[f64; MODES], ref_yaw: f64) -> Estimate {
    let rel = |x: &State| {
        let mut d = *x;
        d[YAW] = wrap_angle(x[YAW] - ref_yaw);
        d
    };
    let mut m = State::zeros();
    for (ei, wi) in e.iter().zip(w) {
        if *wi > 0.0 {
            m += rel(&ei.x) * *wi;
        }
    }
    let mut p = Mat5::zeros();
    for (ei, wi) in e.iter().zip(w) {
        if *wi > 0.0 {
            let d = rel(&ei.x) - m;
            p += (ei.p + d * d.transpose()) * *wi;
        }
    }
    m[YAW] = wrap_angle(m[YAW] + ref_yaw);
    symmetrize(&mut p);
    canonicalize(&mut m, &mut p);
    Estimate { x: m, p }
}

/// The combined estimate of the modes `e` with probabilities `mu` (module docs), headings
/// about the most probable mode's.
pub fn combine(e: &[Estimate; MODES], mu: &[f64; MODES]) -> Estimate {
    let mut top = 0;
    for j in 1..MODES {
        if mu[j] > mu[top] {
            top = j;
        }
    }
    moment_match(e, mu, e[top].x[YAW])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::{PX, PY, V, YAW_RATE};

    fn noise() -> ProcessNoise {
        ProcessNoise {
            sigma_a_mps2: 2.5,
            sigma_yaw_rate_radps: 0.25,
        }
    }

    fn est(px: f64, v: f64, var: f64) -> Estimate {
        Estimate {
            x: State::new(px, 0.0, v, 0.0, 0.0),
            p: Mat5::identity() * var,
        }
    }

    #[test]
    fn the_mixture_moments_by_hand() {
        // Two modes at px = 0 and px = 2 (variance 1 each), weights 1/2: mean 1, variance
        // 1 + (±1)² = 2 in px, cross terms 0; the third mode has weight 0.
        let e = [est(0.0, 3.0, 1.0), est(2.0, 3.0, 1.0), est(50.0, 9.0, 9.0)];
        let c = combine(&e, &[0.5, 0.5, 0.0]);
        assert!((c.x[PX] - 1.0).abs() < 1e-15 && (c.p[(PX, PX)] - 2.0).abs() < 1e-15);
        assert_eq!(c.p[(PY, PY)], 1.0);
        assert_eq!(c.p[(PX, V)], 0.0);
        // Headings across ±π average to π, not 0: 0.9π and −0.9π (= 1.1π) → π.
        let mut a = est(0.0, 1.0, 1.0);
        let mut b = a;
        a.x[YAW] = 0.9 * core::f64::consts::PI;
        b.x[YAW] = -0.9 * core::f64::consts::PI;
        let c = combine(&[a, b, a], &[0.5, 0.5, 0.0]);
        assert!(
            (c.x[YAW].abs() - core::f64::consts::PI).abs() < 1e-12,
            "{}",
            c.x[YAW]
        );
    }

    #[test]
    fn transition_probabilities() {
        let imm = Imm::new(noise(), ImmOptions::default());
        assert_eq!(
            imm.transition(0.0),
            [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
        );
        // τ = 8 s over 1 s: stay e^(−1/8) = 0.8824969, leave to each other (1 − 0.8825)/2.
        let p = imm.transition(1.0);
        assert!((p[0][0] - (-0.125f64).exp()).abs() < 1e-15);
        assert!((p[0][1] - (1.0 - (-0.125f64).exp()) / 2.0).abs() < 1e-15);
        for row in p {
            assert!((row.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn with_all_weight_on_ctrv_it_is_the_ctrv_ekf() {
        let opts = ImmOptions {
            sojourn_s: [1e15; 3],
            initial: [0.0, 0.0, 1.0],
            min_probability: 0.0,
            ..ImmOptions::default()
        };
        let imm = Imm::new(noise(), opts);
        let mut e = Estimate {
            x: State::new(1.0, 2.0, 8.0, 0.4, 0.1),
            p: Mat5::identity() * 2.0,
        };
        let mut s = imm.start(&e);
        let r = Matrix2::identity() * 0.25;
        for k in 0..20 {
            let z = Vector2::new(1.0 + 0.8 * k as f64, 2.0 + 0.3 * k as f64);
            e.predict_by(&Ctrv::new(noise()), 0.1);
            let c = imm.predict(&mut s, 0.1);
            assert!(
                (c.x - e.x).norm() < 1e-9 && (c.p - e.p).norm() < 1e-9,
                "step {k}"
            );
            e.update(&z, &r).expect("regular");
            let c = imm.update(&mut s, &z, &r).expect("regular");
            assert!(
                (c.x - e.x).norm() < 1e-9 && (c.p - e.p).norm() < 1e-9,
                "step {k}"
            );
        }
    }

    /// splitmix64 → standard normal by Box–Muller.
    struct Noise(u64);
    impl Noise {
        fn unit(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.unit().max(1e-300), self.unit());
            (-2.0 * u.ln()).sqrt() * (core::f64::consts::TAU * v).cos()
        }
    }

    #[test]
    fn stop_and_go_the_stationary_mode_takes_over_and_the_error_shrinks() {
        // A vehicle drives east at 10 m/s for 20 s, stands 30 s, and drives on; a sensor sees
        // its position once a second with σ = 0.5 m per axis. While it stands, the stationary
        // mode explains the measurements far better than a moving one (its predicted spread is
        // tiny), so its probability goes to nearly 1 and the position error becomes that of an
        // average over many measurements; the CTRV EKF keeps weighting each new measurement as
        // if the vehicle could have moved metres, so its error stays near the measurement noise.
        let imm = Imm::new(noise(), ImmOptions::default());
        let truth = |t: f64| {
            if t < 20.0 {
                10.0 * t
            } else if t < 50.0 {
                200.0
            } else {
                200.0 + 10.0 * (t - 50.0)
            }
        };
        let mut rng = Noise(3);
        let r = Matrix2::identity() * 0.25;
        let start = Estimate {
            x: State::new(0.0, 0.0, 10.0, 0.0, 0.0),
            p: Mat5::from_diagonal(&nalgebra::Vector5::new(0.25, 0.25, 4.0, 0.25, 0.25)),
        };
        let (mut ekf, mut s) = (start, imm.start(&start));
        let (mut sq_imm, mut sq_ekf, mut n) = (0.0, 0.0, 0);
        for k in 1..=70 {
            let t = k as f64;
            let z = Vector2::new(truth(t) + 0.5 * rng.normal(), 0.5 * rng.normal());
            ekf.predict_by(&Ctrv::new(noise()), 1.0);
            imm.predict(&mut s, 1.0);
            ekf.update(&z, &r).expect("regular");
            let c = imm.update(&mut s, &z, &r).expect("regular");
            if (30..50).contains(&k) {
                // Settled into the stop.
                assert!(s.mu[0] > 0.75, "t = {t}: μ = {:?}", s.mu);
                sq_imm += (c.x[PX] - 200.0).powi(2) + c.x[PY].powi(2);
                sq_ekf += (ekf.x[PX] - 200.0).powi(2) + ekf.x[PY].powi(2);
                n += 1;
                assert!(
                    c.x[V] < 0.5 && c.x[YAW_RATE].abs() < 0.1,
                    "stopped: {:?}",
                    c.x
                );
            }
            if (10..20).contains(&k) || (60..70).contains(&k) {
                assert!(s.mu[0] < 0.1, "moving at t = {t}: μ = {:?}", s.mu);
                assert!((c.x[V] - 10.0).abs() < 2.0, "t = {t}: v = {}", c.x[V]);
            }
        }
        let (rmse_imm, rmse_ekf) = ((sq_imm / n as f64).sqrt(), (sq_ekf / n as f64).sqrt());
        assert!(
            rmse_imm < 0.6 * rmse_ekf,
            "standing: IMM {rmse_imm:.3} m vs CTRV {rmse_ekf:.3} m"
        );
    }

    #[test]
    fn a_failed_update_changes_nothing() {
        let imm = Imm::new(noise(), ImmOptions::default());
        let mut s = imm.start(&est(0.0, 1.0, 1.0));
        let before = s;
        let z = Vector2::new(f64::NAN, 0.0);
        assert!(imm.update(&mut s, &z, &Matrix2::identity()).is_err());
        assert_eq!(s, before);
        assert!(ImmOptions::default().problems().is_empty());
        let bad = ImmOptions {
            sojourn_s: [0.0, 1.0, f64::NAN],
            initial: [0.5, 0.5, 0.5],
            stationary_sigma_a_mps2: -1.0,
            stationary_sigma_yaw_rate_radps: 0.1,
            min_probability: 0.5,
        };
        assert_eq!(bad.problems().len(), 5, "{:?}", bad.problems());
    }
}
