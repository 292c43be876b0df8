//! What a calibration run can be told: the association gate, the temporal-matching window, the
//! search space Ω, the weights of the objective's terms and the optimisers' settings (paper,
//! Methods, "Temporal and Spatial Calibration"), with their defaults and their validation.
//!
//! Every struct is `serde`-(de)serialisable with `deny_unknown_fields` and `default`, so a TOML
//! file may give any subset of the keys. [`CalibrationOptions::validate`] lists every problem at
//! once, each named by its key (`bounds.dx_m`, `de.population`, ...).

use roadfuse_data::transform::RadarCalibration;
use serde::{Deserialize, Serialize};

use crate::de::DeOptions;
use crate::powell::PowellOptions;

/// Dimension of the calibration parameter vector θ = (Δx, Δy, ψ, Δt)
/// (eq. calibration_parameter_vector).
pub const DIM: usize = 4;

/// Nanoseconds per unit of the scaled Δt coordinate (0.1 s).
///
/// The optimisers work on a scaled vector `(Δx m, Δy m, ψ degrees, Δt deciseconds)`: one unit of
/// each moves a typical radar–LiDAR pair by the same order of magnitude (1 m; 1° at 60 m range
/// ≈ 1 m; 100 ms at 40 km/h ≈ 1.1 m), which keeps Powell's line searches well conditioned.
pub const DT_NS_PER_UNIT: f64 = 1e8;

/// θ → the optimisers' scaled vector `(dx_m, dy_m, yaw_deg, dt / 100 ms)`.
pub fn to_scaled(theta: &RadarCalibration) -> [f64; DIM] {
    [
        theta.dx_m,
        theta.dy_m,
        theta.yaw_rad.to_degrees(),
        theta.dt_ns as f64 / DT_NS_PER_UNIT,
    ]
}

/// The optimisers' scaled vector → θ (Δt rounded to the nanosecond). The inverse of
/// [`to_scaled`] up to that rounding. Coordinates beyond the first four are ignored; missing
/// ones are 0.
pub fn from_scaled(x: &[f64]) -> RadarCalibration {
    let at = |i: usize| x.get(i).copied().unwrap_or(0.0);
    let dt = (at(3) * DT_NS_PER_UNIT).round();
    RadarCalibration {
        dx_m: at(0),
        dy_m: at(1),
        yaw_rad: at(2).to_radians(),
        // `as` saturates at the i64 range; NaN becomes 0.
        dt_ns: dt as i64,
    }
}

/// The search space Ω (eq. calibration_optimization): a box, one `[low, high]` per parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Bounds {
    /// Δx (east), metres.
    pub dx_m: [f64; 2],
    /// Δy (north), metres.
    pub dy_m: [f64; 2],
    /// ψ (counter-clockwise), degrees.
    pub yaw_deg: [f64; 2],
    /// Δt (added to radar time), nanoseconds.
    pub dt_ns: [i64; 2],
}

impl Default for Bounds {
    fn default() -> Self {
        Self {
            dx_m: [-5.0, 5.0],
            dy_m: [-5.0, 5.0],
            yaw_deg: [-5.0, 5.0],
            dt_ns: [-500_000_000, 500_000_000],
        }
    }
}

impl Bounds {
    /// Lower corner in the scaled coordinates of [`to_scaled`].
    pub fn lower(&self) -> [f64; DIM] {
        [
            self.dx_m[0],
            self.dy_m[0],
            self.yaw_deg[0],
            self.dt_ns[0] as f64 / DT_NS_PER_UNIT,
        ]
    }

    /// Upper corner in the scaled coordinates of [`to_scaled`].
    pub fn upper(&self) -> [f64; DIM] {
        [
            self.dx_m[1],
            self.dy_m[1],
            self.yaw_deg[1],
            self.dt_ns[1] as f64 / DT_NS_PER_UNIT,
        ]
    }

    /// Whether θ lies inside the box (bounds included).
    pub fn contains(&self, theta: &RadarCalibration) -> bool {
        let x = to_scaled(theta);
        let (lo, hi) = (self.lower(), self.upper());
        (0..DIM).all(|i| lo[i] <= x[i] && x[i] <= hi[i])
    }

    fn validate(&self, errors: &mut Vec<String>) {
        let mut float = |key: &str, [lo, hi]: [f64; 2]| {
            if !(lo.is_finite() && hi.is_finite()) {
                errors.push(format!("bounds.{key}: must be finite, got [{lo}, {hi}]"));
            } else if lo >= hi {
                errors.push(format!(
                    "bounds.{key}: low must be below high, got [{lo}, {hi}]"
                ));
            }
        };
        float("dx_m", self.dx_m);
        float("dy_m", self.dy_m);
        float("yaw_deg", self.yaw_deg);
        if let [lo, hi] = self.yaw_deg
            && (lo < -180.0 || hi > 180.0)
        {
            errors.push(format!(
                "bounds.yaw_deg: must lie within [-180, 180], got [{lo}, {hi}]"
            ));
        }
        let [lo, hi] = self.dt_ns;
        if lo >= hi {
            errors.push(format!(
                "bounds.dt_ns: low must be below high, got [{lo}, {hi}]"
            ));
        }
        // A day either way is far beyond any clock offset and keeps all time arithmetic exact.
        const DAY_NS: i64 = 86_400_000_000_000;
        if lo < -DAY_NS || hi > DAY_NS {
            errors.push(format!(
                "bounds.dt_ns: must lie within ±{DAY_NS} ns, got [{lo}, {hi}]"
            ));
        }
    }
}

/// How the residuals of a segment are summarised (eq. segment_calibration_objective):
/// `RMSE₉₀ + median_weight · median + p90_weight · P₉₀`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResidualWeights {
    /// Share of the largest residuals removed before the RMSE (paper: 0.10, "RMSE₉₀").
    pub trim_fraction: f64,
    /// Weight of the median residual (paper: 0.10).
    pub median_weight: f64,
    /// Weight of the 90th-percentile residual (paper: 0.05).
    pub p90_weight: f64,
}

impl Default for ResidualWeights {
    fn default() -> Self {
        Self {
            trim_fraction: 0.10,
            median_weight: 0.10,
            p90_weight: 0.05,
        }
    }
}

/// The match-shortage penalty `J_short(s)` (eq. segment_calibration_objective).
///
/// For each LiDAR frame the *capacity* is `min(LiDAR detections, radar objects matched to the
/// frame that lie inside the detections' bounding box grown by the gate)`: the most pairs the
/// frame could give. With `n_s` the associated pairs of segment `s` and `C_s` its summed
/// capacity, the expected count is `n_min = min(C_s, max(min_pairs, min_fraction · C_s))` and
/// `J_short(s) = weight_m · max(0, 1 − n_s / n_min)²`: zero while a candidate associates at
/// least that share of what it could, rising smoothly to `weight_m` as the associations vanish.
/// It is what stops a candidate from scoring well by matching a few objects perfectly and gating
/// out the rest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShortPenalty {
    /// Penalty when no pair is associated, metres (the objective's unit).
    pub weight_m: f64,
    /// Fewest pairs a segment should have whatever its capacity.
    pub min_pairs: usize,
    /// Share of the capacity below which the penalty starts.
    pub min_fraction: f64,
}

impl Default for ShortPenalty {
    fn default() -> Self {
        Self {
            weight_m: 1.0,
            min_pairs: 10,
            min_fraction: 0.3,
        }
    }
}

/// The weak quadratic prior `J_prior(θ)` (eq. segment_calibration_objective):
/// `weight_m · ((Δx² + Δy²)/sigma_xy_m² + ψ²/sigma_yaw_deg² + Δt²/sigma_dt_ns²)` (ψ in degrees).
///
/// With the defaults it is 0.01 m at a correction of one σ in every parameter: weak enough to
/// move the optimum by millimetres, strong enough to break ties between equally good candidates
/// in favour of the smaller correction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Prior {
    /// Overall weight, metres.
    pub weight_m: f64,
    /// Scale of the translation, metres.
    pub sigma_xy_m: f64,
    /// Scale of the rotation, degrees.
    pub sigma_yaw_deg: f64,
    /// Scale of the clock offset, nanoseconds.
    pub sigma_dt_ns: f64,
}

impl Default for Prior {
    fn default() -> Self {
        Self {
            weight_m: 0.01,
            sigma_xy_m: 5.0,
            sigma_yaw_deg: 5.0,
            sigma_dt_ns: 5e8,
        }
    }
}

impl Prior {
    /// `J_prior(θ)`.
    pub fn value(&self, theta: &RadarCalibration) -> f64 {
        let xy = (theta.dx_m * theta.dx_m + theta.dy_m * theta.dy_m)
            / (self.sigma_xy_m * self.sigma_xy_m);
        let yaw = theta.yaw_rad.to_degrees() / self.sigma_yaw_deg;
        let dt = theta.dt_ns as f64 / self.sigma_dt_ns;
        self.weight_m * (xy + yaw * yaw + dt * dt)
    }
}

/// How radar objects are brought to a LiDAR frame's time `t_r = t_l − Δt` (radar clock).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TemporalMatching {
    /// The radar scan nearest to `t_r` (within `window_ns`), each object moved to `t_r` with
    /// the velocity the radar reports for it.
    NearestExtrapolated,
    /// Objects in both scans bracketing `t_r` interpolated linearly between them; objects in
    /// only the nearer scan extrapolated as above.
    Interpolated,
}

/// Everything [`calibrate`](crate::calibrate) and [`objective`](crate::objective()) need besides
/// the data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationOptions {
    /// Association gate d_gate, metres (paper: 4.0): pairs further apart are never associated.
    pub gate_m: f64,
    /// Temporal matching window, ns: a radar object seen in only one of the two scans
    /// bracketing the LiDAR time is used when that scan is at most this far from it (60 ms).
    pub window_ns: i64,
    /// How radar objects are brought to the LiDAR time.
    pub temporal: TemporalMatching,
    /// Two consecutive radar scans further apart than this are not interpolated between, ns
    /// (250 ms: a dropped scan is bridged, a recording gap is not).
    pub max_scan_gap_ns: i64,
    /// Override of the distance from the radar's reported point to the vehicle centre the
    /// LiDAR reports, metres; absent (the default) = the radar's declared reference point in the
    /// dataset (`[[radar]] reports`/`face_offset_m`: 0 for a `centre` radar and for a radar
    /// the dataset does not declare). Each radar object is moved this far away from the radar
    /// along its reported heading (radially when it reports none) before θ is applied. 0
    /// compares the raw points, as the paper's residual does; for a near-face radar the whole
    /// offset then ends up in Δx (and Δt), since every vehicle in view shows the radar the same
    /// face direction.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub radar_face_offset_m: Option<f64>,
    /// Use every `frame_stride`-th LiDAR frame of each segment (1 = all).
    pub frame_stride: usize,
    /// The search space Ω.
    pub bounds: Bounds,
    /// Weights of the residual summary.
    pub residuals: ResidualWeights,
    /// The match-shortage penalty.
    pub short: ShortPenalty,
    /// The weak prior.
    pub prior: Prior,
    /// Differential evolution, the global search.
    pub de: DeOptions,
    /// Powell refinement from the differential-evolution best.
    pub powell: PowellOptions,
    /// Worker threads for the objective evaluations of a generation; 0 = one per core.
    pub threads: usize,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            gate_m: 4.0,
            window_ns: 60_000_000,
            temporal: TemporalMatching::NearestExtrapolated,
            max_scan_gap_ns: 250_000_000,
            radar_face_offset_m: None,
            frame_stride: 1,
            bounds: Bounds::default(),
            residuals: ResidualWeights::default(),
            short: ShortPenalty::default(),
            prior: Prior::default(),
            de: DeOptions::default(),
            powell: PowellOptions::default(),
            threads: 0,
        }
    }
}

impl CalibrationOptions {
    /// The face-to-centre offset used on `data`, m: the override, else the reference point
    /// declared for `data`'s radar.
    pub fn face_offset_m(&self, data: &crate::CalibrationData) -> f64 {
        self.radar_face_offset_m
            .unwrap_or_else(|| data.radar().reference.offset_m())
    }

    /// Checks every value; the error lists every problem, each as `key: message`.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut errors = Vec::new();
        let mut positive = |key: &str, v: f64| {
            if !(v.is_finite() && v > 0.0) {
                errors.push(format!("{key}: must be finite and > 0, got {v}"));
            }
        };
        positive("gate_m", self.gate_m);

        positive("prior.sigma_xy_m", self.prior.sigma_xy_m);
        positive("prior.sigma_yaw_deg", self.prior.sigma_yaw_deg);
        positive("prior.sigma_dt_ns", self.prior.sigma_dt_ns);
        let mut non_negative = |key: &str, v: f64| {
            if !(v.is_finite() && v >= 0.0) {
                errors.push(format!("{key}: must be finite and ≥ 0, got {v}"));
            }
        };
        if let Some(v) = self.radar_face_offset_m {
            non_negative("radar_face_offset_m", v);
        }
        non_negative("residuals.median_weight", self.residuals.median_weight);
        non_negative("residuals.p90_weight", self.residuals.p90_weight);
        non_negative("short.weight_m", self.short.weight_m);
        non_negative("prior.weight_m", self.prior.weight_m);
        let fr = self.short.min_fraction;
        if !(fr.is_finite() && fr > 0.0 && fr <= 1.0) {
            errors.push(format!("short.min_fraction: must be in (0, 1], got {fr}"));
        }
        let t = self.residuals.trim_fraction;
        if !(t.is_finite() && (0.0..1.0).contains(&t)) {
            errors.push(format!(
                "residuals.trim_fraction: must be in [0, 1), got {t}"
            ));
        }
        if self.gate_m.is_finite() && self.gate_m > 1e6 {
            errors.push(format!(
                "gate_m: must be at most 1e6 m, got {}",
                self.gate_m
            ));
        }
        if self.window_ns < 0 {
            errors.push(format!("window_ns: must be ≥ 0, got {}", self.window_ns));
        }
        if self.max_scan_gap_ns <= 0 {
            errors.push(format!(
                "max_scan_gap_ns: must be > 0, got {}",
                self.max_scan_gap_ns
            ));
        }
        if self.frame_stride == 0 {
            errors.push("frame_stride: must be at least 1".to_owned());
        }
        self.bounds.validate(&mut errors);
        errors.extend(self.de.validate().into_iter().map(|e| format!("de.{e}")));
        errors.extend(
            self.powell
                .validate()
                .into_iter()
                .map(|e| format!("powell.{e}")),
        );
        if errors.is_empty() {
            Ok(())
        } else {
            Err(errors)
        }
    }
}
