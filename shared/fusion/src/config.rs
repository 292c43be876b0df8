//! Configuration of the fusion core: sensors, tracker limits and priors, and the method tables
//! (paper, Methods, "Evaluation Procedure", Tables "Final parameter values selected after tuning"
//! and "... with LiDAR at 1 Hz").
//!
//! Three TOML documents, each parsed from text (this crate reads no files):
//! - sensors (`config/sensors.toml`): one `[[sensor]]` block per input channel;
//! - tracker (`config/tracker.toml`): `[limits]` and `[init]`;
//! - methods (`config/methods.toml`): `[tune.<tune>.<method>]` parameter sets.
//!
//! Unknown keys are refused by serde; every value is then range-checked and *all* problems are
//! reported at once, each naming its file and key ([`ConfigErrors`]). [`resolve`] combines the
//! three with a method preset into the [`TrackerConfig`] that [`crate::Tracker::new`] takes.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::ctrv::ProcessNoise;
use crate::policy::FusionPolicy;

/// One configuration problem: where, which key, what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// File (or other origin) of the document.
    pub origin: String,
    /// Dotted key path, e.g. `sensor[1].sigma_m`; empty for a syntax error.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.origin, self.message)
        } else {
            write!(f, "{}: {}: {}", self.origin, self.key, self.message)
        }
    }
}

/// Every problem found in a configuration, in document order.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.0.len();
        write!(
            f,
            "{n} configuration error{}:",
            if n == 1 { "" } else { "s" }
        )?;
        for e in &self.0 {
            write!(f, "\n  - {e}")?;
        }
        Ok(())
    }
}

/// Collects errors for one origin.
struct Check<'a> {
    origin: &'a str,
    errors: Vec<ConfigError>,
}

impl<'a> Check<'a> {
    fn new(origin: &'a str) -> Self {
        Self {
            origin,
            errors: Vec::new(),
        }
    }

    fn fail(&mut self, key: impl Into<String>, message: impl Into<String>) {
        self.errors.push(ConfigError {
            origin: self.origin.to_owned(),
            key: key.into(),
            message: message.into(),
        });
    }

    /// `lo < v ≤ hi` (exclusive lower bound, finite).
    fn positive(&mut self, key: impl Into<String>, v: f64, hi: f64) {
        if !(v.is_finite() && v > 0.0 && v <= hi) {
            self.fail(key, format!("must be in (0, {hi}], got {v}"));
        }
    }

    fn int_range(&mut self, key: &str, v: u64, lo: u64, hi: u64) {
        if v < lo || v > hi {
            self.fail(key, format!("must be in [{lo}, {hi}], got {v}"));
        }
    }

    fn finish(self) -> Result<(), ConfigErrors> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(ConfigErrors(self.errors))
        }
    }
}

fn parse<T: for<'de> Deserialize<'de>>(text: &str, origin: &str) -> Result<T, ConfigErrors> {
    toml::from_str(text).map_err(|e| {
        ConfigErrors(vec![ConfigError {
            origin: origin.to_owned(),
            key: String::new(),
            message: e.to_string().trim_end().replace('\n', "\n    "),
        }])
    })
}

/// What kind of observer a sensor is; method presets select sensors by kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// A roadside radar (σ_r in the method tables).
    Radar,
    /// A LiDAR, e.g. on a connected vehicle (σ_l in the method tables).
    Lidar,
    /// Any other position source; uses its own `sigma_m`.
    Other,
}

fn yes() -> bool {
    true
}

/// One input channel (`[[sensor]]` in the sensors file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Unique name; also the service-name segment (`[A-Za-z0-9_-]`, 1–64 characters).
    pub name: String,
    /// Unique id carried in every frame header.
    pub id: u16,
    /// Observer kind.
    pub kind: SensorKind,
    /// Position in the SEKF update sequence (lower first; paper: radar, then LiDAR).
    pub order: u32,
    /// Default position noise σ, metres, used when a method table does not set it for this kind
    /// and the detection carries no covariance (paper eq. `R_s = diag(σ_s², σ_s²)`).
    pub sigma_m: f64,
    /// Whether unassigned detections of this sensor start tentative tracks.
    #[serde(default = "yes")]
    pub can_start_tracks: bool,
    /// `[min, max]` m/s: a track born from this sensor takes the reported speed and heading when
    /// the speed lies in this range (paper, "Track Management"). Absent: never.
    #[serde(default)]
    pub valid_speed_mps: Option<[f64; 2]>,
}

/// The sensors document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsFile {
    /// The input channels.
    pub sensor: Vec<SensorSpec>,
}

impl SensorsFile {
    /// Parses and validates a sensors document.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigErrors> {
        let f: Self = parse(text, origin)?;
        f.validate(origin)?;
        Ok(f)
    }

    /// Checks every sensor; all problems at once.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigErrors> {
        let mut c = Check::new(origin);
        if self.sensor.is_empty() {
            c.fail("sensor", "at least one [[sensor]] is required");
        }
        for (i, s) in self.sensor.iter().enumerate() {
            let key = |k: &str| format!("sensor[{i}].{k}");
            if roadfuse_wire::services::check_segment("sensor", &s.name).is_err() {
                c.fail(
                    key("name"),
                    format!("{:?}: use 1-64 characters of [A-Za-z0-9_-]", s.name),
                );
            }
            for (j, t) in self.sensor.iter().enumerate().take(i) {
                if t.name == s.name {
                    c.fail(
                        key("name"),
                        format!("{:?} is also used by sensor[{j}]", s.name),
                    );
                }
                if t.id == s.id {
                    c.fail(key("id"), format!("{} is also used by sensor[{j}]", s.id));
                }
                if t.order == s.order {
                    c.fail(
                        key("order"),
                        format!("{} is also used by sensor[{j}]", s.order),
                    );
                }
            }
            c.positive(key("sigma_m"), s.sigma_m, 1000.0);
            if let Some([lo, hi]) = s.valid_speed_mps
                && !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 200.0)
            {
                c.fail(
                    key("valid_speed_mps"),
                    format!("must be [min, max] with 0 <= min <= max <= 200, got [{lo}, {hi}]"),
                );
            }
        }
        c.finish()
    }
}

/// Track-table limits (`[limits]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Hits at which a tentative track is confirmed (paper: 1).
    pub confirm_hits: u32,
    /// A track is deleted when its consecutive misses exceed this (paper: 50, about 5 s).
    pub max_misses: u32,
    /// Track-table capacity; births beyond it are dropped and counted.
    pub max_tracks: usize,
    /// Detections used from one batch; the rest are dropped and counted.
    pub max_detections_per_batch: usize,
    /// Batches (sensor frames) accepted in one step.
    pub max_batches_per_step: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            confirm_hits: 1,
            max_misses: 50,
            max_tracks: 1024,
            max_detections_per_batch: 1024,
            max_batches_per_step: 32,
        }
    }
}

/// Prior variances of a new track (`[init]`; paper, "Track Management").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitPriors {
    /// Position variance, m². Absent: the detection's own measurement covariance.
    pub position_var_m2: Option<f64>,
    /// Speed variance when the speed comes from the sensor, (m/s)².
    pub speed_var_m2ps2: f64,
    /// Heading variance when the heading comes from the sensor, rad².
    pub yaw_var_rad2: f64,
    /// Speed variance when the speed is unknown (initialised to 0), (m/s)².
    pub unknown_speed_var_m2ps2: f64,
    /// Heading variance when the heading is unknown (initialised to 0), rad².
    pub unknown_yaw_var_rad2: f64,
    /// Yaw-rate variance (initialised to 0), (rad/s)².
    pub yaw_rate_var_rad2ps2: f64,
}

impl Default for InitPriors {
    fn default() -> Self {
        Self {
            position_var_m2: None,
            speed_var_m2ps2: 4.0,
            yaw_var_rad2: 0.25,
            unknown_speed_var_m2ps2: 100.0,
            unknown_yaw_var_rad2: core::f64::consts::PI * core::f64::consts::PI,
            yaw_rate_var_rad2ps2: 0.25,
        }
    }
}

/// The order in which gated pairs are assigned (`[association] cost`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AssociationCost {
    /// By `d² = νᵀS⁻¹ν`, as the paper writes it ("Measurement-to-Track Association").
    Mahalanobis,
    /// By the negative log-likelihood `d² + ln det S`. With `d²` alone a track with a large
    /// covariance (a radar-born track with σ_r = 9 m) looks closer to every detection than a
    /// converged one and takes the LiDAR detections of the vehicle that track already follows;
    /// the `ln det S` term charges for that spread. The gate is still `d² ≤ γ`.
    #[default]
    Likelihood,
}

/// Association options (`[association]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AssociationOptions {
    /// The assignment order of the gated pairs.
    pub cost: AssociationCost,
    /// Spatial gating (a grid lookup; the same assignments as brute force) is used from this
    /// many track × detection pairs per batch on; 0 always, a huge value never.
    pub spatial_min_pairs: usize,
}

impl Default for AssociationOptions {
    fn default() -> Self {
        Self {
            cost: AssociationCost::default(),
            spatial_min_pairs: 4096,
        }
    }
}

/// Largest `limits.max_batches_per_step` any roadfuse process accepts: the scheduler hands a
/// step's frames to the tracker from a stack array of this many entries
/// (`roadfuse_runtime::scheduler::MAX_BATCHES_PER_STEP_LIMIT` is this constant). Defined here so
/// that the configuration check and the process that enforces it cannot disagree.
pub const MAX_BATCHES_PER_STEP: usize = 128;

/// The tracker document.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerFile {
    /// Track-table limits.
    pub limits: Limits,
    /// New-track priors.
    pub init: InitPriors,
    /// Association options.
    pub association: AssociationOptions,
}

impl TrackerFile {
    /// Parses and validates a tracker document.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigErrors> {
        let f: Self = parse(text, origin)?;
        f.validate(origin)?;
        Ok(f)
    }

    /// Checks limits and priors; all problems at once.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigErrors> {
        let mut c = Check::new(origin);
        let l = &self.limits;
        c.int_range("limits.confirm_hits", l.confirm_hits.into(), 1, 1000);
        c.int_range("limits.max_misses", l.max_misses.into(), 0, 1_000_000);
        c.int_range("limits.max_tracks", l.max_tracks as u64, 1, 1 << 20);
        c.int_range(
            "limits.max_detections_per_batch",
            l.max_detections_per_batch as u64,
            1,
            1 << 16,
        );
        c.int_range(
            "limits.max_batches_per_step",
            l.max_batches_per_step as u64,
            1,
            MAX_BATCHES_PER_STEP as u64,
        );
        let p = &self.init;
        if let Some(v) = p.position_var_m2 {
            c.positive("init.position_var_m2", v, 1e6);
        }
        c.positive("init.speed_var_m2ps2", p.speed_var_m2ps2, 1e6);
        c.positive("init.yaw_var_rad2", p.yaw_var_rad2, 1e3);
        c.positive(
            "init.unknown_speed_var_m2ps2",
            p.unknown_speed_var_m2ps2,
            1e6,
        );
        c.positive("init.unknown_yaw_var_rad2", p.unknown_yaw_var_rad2, 1e3);
        c.positive("init.yaw_rate_var_rad2ps2", p.yaw_rate_var_rad2ps2, 1e3);
        c.finish()
    }
}

/// One tuned parameter set (one column of a paper table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodParams {
    /// Association gate γ on the squared Mahalanobis distance.
    pub gate: f64,
    /// Process noise σ_a, m/s².
    pub sigma_a_mps2: f64,
    /// Yaw-rate noise σ_ψ̇ (see [`crate::ctrv`] for how it enters Q).
    pub sigma_yaw_rate_radps: f64,
    /// Radar position noise σ_r, m (required when the method uses radar sensors).
    #[serde(default)]
    pub sigma_radar_m: Option<f64>,
    /// LiDAR position noise σ_l, m (required when the method uses LiDAR sensors).
    #[serde(default)]
    pub sigma_lidar_m: Option<f64>,
    /// Where the values come from (table and column), for reports.
    #[serde(default)]
    pub source: Option<String>,
}

/// The methods document: `tune.<tune name>.<method name>`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodsFile {
    /// Tune name → method name → parameters.
    pub tune: BTreeMap<String, BTreeMap<String, MethodParams>>,
}

impl MethodsFile {
    /// Parses and validates a methods document.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigErrors> {
        let f: Self = parse(text, origin)?;
        f.validate(origin)?;
        Ok(f)
    }

    /// Checks every parameter set; all problems at once.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigErrors> {
        let mut c = Check::new(origin);
        for (tune, methods) in &self.tune {
            for (name, p) in methods {
                let key = |k: &str| format!("tune.{tune}.{name}.{k}");
                if Method::parse(name).is_none() {
                    c.fail(
                        format!("tune.{tune}.{name}"),
                        format!("unknown method {name:?}; expected one of {}", Method::NAMES),
                    );
                }
                c.positive(key("gate"), p.gate, 1e6);
                c.positive(key("sigma_a_mps2"), p.sigma_a_mps2, 1000.0);
                c.positive(key("sigma_yaw_rate_radps"), p.sigma_yaw_rate_radps, 100.0);
                if let Some(v) = p.sigma_radar_m {
                    c.positive(key("sigma_radar_m"), v, 1000.0);
                }
                if let Some(v) = p.sigma_lidar_m {
                    c.positive(key("sigma_lidar_m"), v, 1000.0);
                }
            }
        }
        c.finish()
    }
}

/// The paper's four method presets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// LiDAR-only EKF: only LiDAR sensors are used.
    Lidar,
    /// Radar-only EKF: only radar sensors are used.
    Radar,
    /// Sequential EKF over every sensor.
    Sekf,
    /// Averaged EKF over every sensor.
    Aekf,
}

impl Method {
    /// All presets, in the paper's table order.
    pub const ALL: [Method; 4] = [Method::Lidar, Method::Radar, Method::Sekf, Method::Aekf];
    /// Their names, for messages.
    pub const NAMES: &'static str = "lidar, radar, sekf, aekf";

    /// Parses a preset name.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "lidar" => Some(Self::Lidar),
            "radar" => Some(Self::Radar),
            "sekf" => Some(Self::Sekf),
            "aekf" => Some(Self::Aekf),
            _ => None,
        }
    }

    /// The preset's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Lidar => "lidar",
            Self::Radar => "radar",
            Self::Sekf => "sekf",
            Self::Aekf => "aekf",
        }
    }

    /// Fusion policy of the preset (single-sensor presets update sequentially, which for one
    /// sensor is the plain EKF).
    pub fn policy(self) -> FusionPolicy {
        match self {
            Self::Aekf => FusionPolicy::Averaged,
            _ => FusionPolicy::Sequential,
        }
    }

    /// Whether the preset uses sensors of `kind`.
    pub fn uses(self, kind: SensorKind) -> bool {
        match self {
            Self::Lidar => kind == SensorKind::Lidar,
            Self::Radar => kind == SensorKind::Radar,
            Self::Sekf | Self::Aekf => true,
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A sensor as the tracker uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// Name.
    pub name: String,
    /// Id in frame headers.
    pub id: u16,
    /// Kind.
    pub kind: SensorKind,
    /// Effective position σ, m (method table value for its kind, else the sensor's own).
    pub sigma_m: f64,
    /// May start tracks.
    pub can_start_tracks: bool,
    /// Radar-born kinematics range, m/s.
    pub valid_speed_mps: Option<[f64; 2]>,
    /// Whether the method uses this sensor; batches of disabled sensors are ignored.
    pub enabled: bool,
}

/// Everything [`crate::Tracker::new`] needs. Sensors are in update order.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Sensors in configured order.
    pub sensors: Vec<SensorConfig>,
    /// SEKF or AEKF.
    pub policy: FusionPolicy,
    /// Association gate γ on d².
    pub gate: f64,
    /// Assignment order of the gated pairs.
    pub association: AssociationOptions,
    /// CTRV process noise.
    pub noise: ProcessNoise,
    /// Track-table limits.
    pub limits: Limits,
    /// New-track priors.
    pub init: InitPriors,
}

impl TrackerConfig {
    /// Checks a configuration built in code (files are checked when parsed).
    pub fn validate(&self) -> Result<(), ConfigErrors> {
        let mut c = Check::new("tracker config");
        if !self.sensors.iter().any(|s| s.enabled) {
            c.fail("sensors", "no sensor is enabled for this method");
        }
        for (i, s) in self.sensors.iter().enumerate() {
            c.positive(format!("sensors[{i}].sigma_m"), s.sigma_m, 1000.0);
            if self.sensors[..i].iter().any(|t| t.id == s.id) {
                c.fail(format!("sensors[{i}].id"), format!("duplicate id {}", s.id));
            }
        }
        c.positive("gate", self.gate, 1e6);
        c.positive("noise.sigma_a_mps2", self.noise.sigma_a_mps2, 1000.0);
        c.positive(
            "noise.sigma_yaw_rate_radps",
            self.noise.sigma_yaw_rate_radps,
            100.0,
        );
        let mut errors = c.finish().err().map(|e| e.0).unwrap_or_default();
        let file = TrackerFile {
            limits: self.limits,
            init: self.init,
            association: self.association,
        };
        if let Err(e) = file.validate("tracker config") {
            errors.extend(e.0);
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(ConfigErrors(errors))
        }
    }
}

/// Combines the three documents with a method preset and a tune into a [`TrackerConfig`].
///
/// `methods_origin` names the methods file in errors (missing tune, method or σ).
pub fn resolve(
    sensors: &SensorsFile,
    tracker: &TrackerFile,
    methods: &MethodsFile,
    methods_origin: &str,
    method: Method,
    tune: &str,
) -> Result<TrackerConfig, ConfigErrors> {
    let mut c = Check::new(methods_origin);
    let Some(table) = methods.tune.get(tune) else {
        let known: Vec<_> = methods.tune.keys().map(String::as_str).collect();
        c.fail(
            format!("tune.{tune}"),
            format!("no such tune; defined: {}", known.join(", ")),
        );
        return Err(ConfigErrors(c.errors));
    };
    let Some(p) = table.get(method.name()) else {
        c.fail(
            format!("tune.{tune}.{method}"),
            format!("tune {tune:?} has no parameters for method {method}"),
        );
        return Err(ConfigErrors(c.errors));
    };
    let mut ordered: Vec<&SensorSpec> = sensors.sensor.iter().collect();
    ordered.sort_by_key(|s| s.order);
    let mut out = Vec::with_capacity(ordered.len());
    for s in ordered {
        let enabled = method.uses(s.kind);
        let table_sigma = match s.kind {
            SensorKind::Radar => p.sigma_radar_m,
            SensorKind::Lidar => p.sigma_lidar_m,
            SensorKind::Other => None,
        };
        if enabled && table_sigma.is_none() && s.kind != SensorKind::Other {
            let k = if s.kind == SensorKind::Radar {
                "sigma_radar_m"
            } else {
                "sigma_lidar_m"
            };
            c.fail(
                format!("tune.{tune}.{method}.{k}"),
                format!(
                    "required: method {method} uses {:?} sensor {:?}",
                    s.kind, s.name
                ),
            );
        }
        out.push(SensorConfig {
            name: s.name.clone(),
            id: s.id,
            kind: s.kind,
            sigma_m: table_sigma.unwrap_or(s.sigma_m),
            can_start_tracks: s.can_start_tracks,
            valid_speed_mps: s.valid_speed_mps,
            enabled,
        });
    }
    if !out.iter().any(|s| s.enabled) {
        c.fail(
            format!("tune.{tune}.{method}"),
            format!("method {method} uses no configured sensor"),
        );
    }
    c.finish()?;
    Ok(TrackerConfig {
        sensors: out,
        policy: method.policy(),
        gate: p.gate,
        association: tracker.association,
        noise: ProcessNoise {
            sigma_a_mps2: p.sigma_a_mps2,
            sigma_yaw_rate_radps: p.sigma_yaw_rate_radps,
        },
        limits: tracker.limits,
        init: tracker.init,
    })
}

/// The configuration shipped in the repository's `config/` folder, compiled in so that tests,
/// benches and the demo share one source of truth with the deployed files.
pub mod bundled {
    use super::*;

    /// `config/sensors.toml` as shipped.
    pub const SENSORS_TOML: &str = include_str!("../../../config/sensors.toml");
    /// `config/tracker.toml` as shipped.
    pub const TRACKER_TOML: &str = include_str!("../../../config/tracker.toml");
    /// `config/methods.toml` as shipped.
    pub const METHODS_TOML: &str = include_str!("../../../config/methods.toml");

    /// The shipped configuration for `method` with `tune` (`full` or `1hz`).
    pub fn tracker_config(method: Method, tune: &str) -> Result<TrackerConfig, ConfigErrors> {
        let s = SensorsFile::from_toml(SENSORS_TOML, "config/sensors.toml")?;
        let t = TrackerFile::from_toml(TRACKER_TOML, "config/tracker.toml")?;
        let m = MethodsFile::from_toml(METHODS_TOML, "config/methods.toml")?;
        resolve(&s, &t, &m, "config/methods.toml", method, tune)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_files_hold_the_papers_tables() {
        // Table "Final parameter values selected after tuning" (full rate).
        let want_full = [
            (Method::Lidar, 24.0, 3.5, 0.65, None, Some(0.5)),
            (Method::Radar, 44.0, 8.0, 0.85, Some(1.0), None),
            (Method::Sekf, 32.0, 4.5, 0.95, Some(9.0), Some(0.4)),
            (Method::Aekf, 36.0, 5.0, 0.95, Some(9.0), Some(0.5)),
        ];
        // Table "... after tuning with LiDAR at 1 Hz" (no radar column).
        let want_1hz = [
            (Method::Lidar, 24.0, 8.0, 0.65, None, Some(0.8)),
            (Method::Sekf, 24.0, 10.5, 0.6, Some(10.0), Some(0.6)),
            (Method::Aekf, 46.0, 7.5, 0.9, Some(8.0), Some(0.5)),
        ];
        let m = MethodsFile::from_toml(bundled::METHODS_TOML, "methods").expect("valid");
        for (tune, rows) in [("full", &want_full[..]), ("1hz", &want_1hz[..])] {
            assert_eq!(m.tune[tune].len(), rows.len(), "tune {tune}");
            for &(method, gate, sa, sw, sr, sl) in rows {
                let p = &m.tune[tune][method.name()];
                assert_eq!(
                    (
                        p.gate,
                        p.sigma_a_mps2,
                        p.sigma_yaw_rate_radps,
                        p.sigma_radar_m,
                        p.sigma_lidar_m
                    ),
                    (gate, sa, sw, sr, sl),
                    "{tune}.{method}"
                );
                assert!(p.source.is_some(), "{tune}.{method} must cite its table");
            }
        }
    }

    #[test]
    fn presets_resolve_sensors_policy_and_sigma() {
        let sekf = bundled::tracker_config(Method::Sekf, "full").expect("valid");
        assert_eq!(sekf.policy, FusionPolicy::Sequential);
        let names: Vec<_> = sekf.sensors.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["radar", "lidar"], "paper order: radar first");
        assert_eq!(sekf.sensors[0].sigma_m, 9.0);
        assert_eq!(sekf.sensors[1].sigma_m, 0.4);
        assert!(sekf.sensors.iter().all(|s| s.enabled));
        let lidar = bundled::tracker_config(Method::Lidar, "full").expect("valid");
        assert!(!lidar.sensors[0].enabled && lidar.sensors[1].enabled);
        let aekf = bundled::tracker_config(Method::Aekf, "1hz").expect("valid");
        assert_eq!(aekf.policy, FusionPolicy::Averaged);
        assert_eq!(aekf.gate, 46.0);
        assert_eq!(sekf.limits.max_misses, 50);
        assert_eq!(sekf.limits.confirm_hits, 1);
    }

    #[test]
    fn missing_tune_or_method_is_named() {
        let e = bundled::tracker_config(Method::Radar, "1hz").unwrap_err();
        assert_eq!(e.0.len(), 1);
        assert_eq!(e.0[0].key, "tune.1hz.radar");
        let e = bundled::tracker_config(Method::Sekf, "2hz").unwrap_err();
        assert!(e.0[0].message.contains("full"), "{e}");
    }

    #[test]
    fn every_sensor_error_is_listed_at_once() {
        let text = r#"
[[sensor]]
name = "radar"
id = 1
kind = "radar"
order = 0
sigma_m = -1.0
valid_speed_mps = [5.0, 1.0]

[[sensor]]
name = "bad/name"
id = 1
kind = "lidar"
order = 0
sigma_m = 0.5
"#;
        let e = SensorsFile::from_toml(text, "sensors.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "sensor[0].sigma_m",
                "sensor[0].valid_speed_mps",
                "sensor[1].name",
                "sensor[1].id",
                "sensor[1].order"
            ]
        );
        let shown = e.to_string();
        assert!(shown.starts_with("5 configuration errors:"), "{shown}");
        assert!(shown.contains("sensors.toml: sensor[0].sigma_m: must be in (0, 1000], got -1"));
    }

    #[test]
    fn unknown_keys_are_refused_with_position() {
        let e = TrackerFile::from_toml("[limits]\nmax_mises = 3\n", "tracker.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("tracker.toml"), "{msg}");
        assert!(msg.contains("max_mises"), "{msg}");
        assert!(msg.contains("line 2"), "{msg}");
    }

    #[test]
    fn tracker_limits_and_priors_are_range_checked_together() {
        let text = "[limits]\nconfirm_hits = 0\nmax_tracks = 0\n[init]\nyaw_var_rad2 = -1.0\n";
        let e = TrackerFile::from_toml(text, "t.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "limits.confirm_hits",
                "limits.max_tracks",
                "init.yaw_var_rad2"
            ]
        );
    }

    #[test]
    fn batches_per_step_is_limited_to_what_the_scheduler_holds() {
        // The scheduler refuses more than 128 batches per step; validate must say so first
        // (issue 11, defect 8: 200 passed `validate` and then stopped the tracker).
        let e =
            TrackerFile::from_toml("[limits]\nmax_batches_per_step = 200\n", "t.toml").unwrap_err();
        assert_eq!(e.0.len(), 1);
        assert_eq!(e.0[0].key, "limits.max_batches_per_step");
        assert!(e.to_string().contains("128"), "{e}");
        let ok = format!("[limits]\nmax_batches_per_step = {MAX_BATCHES_PER_STEP}\n");
        assert!(TrackerFile::from_toml(&ok, "t.toml").is_ok());
    }

    #[test]
    fn method_table_errors_are_listed() {
        let text = r#"
[tune.full.sekf]
gate = 0.0
sigma_a_mps2 = 4.5
sigma_yaw_rate_radps = 0.95
sigma_radar_m = 9.0

[tune.full.kalman]
gate = 3.0
sigma_a_mps2 = -4.5
sigma_yaw_rate_radps = 0.95
"#;
        let e = MethodsFile::from_toml(text, "m.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "tune.full.kalman",
                "tune.full.kalman.sigma_a_mps2",
                "tune.full.sekf.gate"
            ]
        );
        // A valid table that lacks σ_l for a method using LiDAR fails at resolution.
        let text = "[tune.full.sekf]\ngate = 3.0\nsigma_a_mps2 = 1.0\nsigma_yaw_rate_radps = 1.0\nsigma_radar_m = 2.0\n";
        let m = MethodsFile::from_toml(text, "m.toml").expect("valid");
        let s = SensorsFile::from_toml(bundled::SENSORS_TOML, "s").expect("valid");
        let e = resolve(
            &s,
            &TrackerFile::default(),
            &m,
            "m.toml",
            Method::Sekf,
            "full",
        )
        .unwrap_err();
        assert_eq!(e.0[0].key, "tune.full.sekf.sigma_lidar_m");
    }
}
