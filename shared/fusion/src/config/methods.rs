//! The methods document (`config/methods.toml`): `[tune.<tune>.<method>]` parameter sets, one
//! per column of the paper's tables (Methods, "Evaluation Procedure", Tables "Final parameter
//! values selected after tuning" and "... with LiDAR at 1 Hz"), and the four method presets.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use super::errors::{Check, ConfigErrors, parse_validated};
use crate::motion::MotionKind;
use crate::policy::FusionPolicy;

/// One tuned parameter set (one column of a paper table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodParams {
    /// Association gate γ on the squared Mahalanobis distance.
    pub gate: f64,
    /// Process noise σ_a, m/s².
    pub sigma_a_mps2: f64,
    /// Yaw-rate noise σ_ψ̇ (the motion model says how it enters Q).
    pub sigma_yaw_rate_radps: f64,
    /// Radar position noise σ_r, m (required when the method uses radar sensors).
    #[serde(default)]
    pub sigma_radar_m: Option<f64>,
    /// LiDAR position noise σ_l, m (required when the method uses LiDAR sensors).
    #[serde(default)]
    pub sigma_lidar_m: Option<f64>,
    /// Position noise σ, m, of other noise groups (`sigma_m.<group>`; the groups `radar` and
    /// `lidar` take `sigma_radar_m` and `sigma_lidar_m`). A group without a σ here uses each
    /// sensor's own `sigma_m` from the sensors file.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub sigma_m: BTreeMap<String, f64>,
    /// The noise groups this method fuses, overriding the preset's choice (`lidar`, `radar`: that
    /// group; `sekf`, `aekf`: every group).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub groups: Option<Vec<String>>,
    /// Where the values come from (table and column), for reports.
    #[serde(default)]
    pub source: Option<String>,
    /// The motion model (`"ctrv"`, the paper's and the default, or `"cv"`). Left out when
    /// written if it is the default, so tables written before models were selectable read and
    /// write the same.
    #[serde(default, skip_serializing_if = "MotionKind::is_default")]
    pub motion: MotionKind,
    /// The estimator (`"ekf"`, the paper's and the default, with `motion`; or `"imm"`, the
    /// interacting multiple model over stationary, CV and CTRV modes with tracker.toml's
    /// `[imm]`, which then ignores `motion`; issue 15). Left out when written if default.
    #[serde(default, skip_serializing_if = "EstimatorKind::is_default")]
    pub estimator: EstimatorKind,
}

/// Which estimator a method's tracks use (`estimator` in a `[tune.<tune>.<method>]` block).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// One EKF with the method's motion model (the paper's).
    #[default]
    Ekf,
    /// The interacting multiple model over stationary, CV and CTRV modes ([`crate::imm`]).
    Imm,
}

impl EstimatorKind {
    /// Whether this is the default (then written tables omit the field).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The configuration name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ekf => "ekf",
            Self::Imm => "imm",
        }
    }
}

impl MethodParams {
    /// Whether `method` with these parameters fuses sensors of `group`: the table's `groups`
    /// when set, else the preset's choice.
    pub fn uses(&self, method: Method, group: &str) -> bool {
        match &self.groups {
            Some(g) => g.iter().any(|x| x == group),
            None => method.uses(group),
        }
    }

    /// The table's σ for noise group `group`, m (`None`: the sensor's own applies).
    pub fn sigma_of(&self, group: &str) -> Option<f64> {
        match group {
            "radar" => self.sigma_radar_m,
            "lidar" => self.sigma_lidar_m,
            other => self.sigma_m.get(other).copied(),
        }
    }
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
        parse_validated(text, origin, Self::validate)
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
                for (group, v) in &p.sigma_m {
                    let k = key(&format!("sigma_m.{group}"));
                    if group == "radar" || group == "lidar" {
                        c.fail(k, format!("use sigma_{group}_m for the group {group:?}"));
                    } else {
                        c.positive(k, *v, 1000.0);
                    }
                }
                if let Some(g) = &p.groups
                    && g.is_empty()
                {
                    c.fail(key("groups"), "must name at least one noise group");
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

    /// Whether the preset uses sensors of noise group `group` (a method table's `groups`
    /// overrides this, [`MethodParams::uses`]).
    pub fn uses(self, group: &str) -> bool {
        match self {
            Self::Lidar => group == "lidar",
            Self::Radar => group == "radar",
            Self::Sekf | Self::Aekf => true,
        }
    }
}

impl fmt::Display for Method {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{SensorsFile, TrackerFile, bundled, resolve};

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
        // A valid table that lacks σ_l for a method using LiDAR: the LiDAR sensor's own σ
        // (0.5 m in the shipped sensors file) applies, and the table's σ_r to the radar.
        let text = "[tune.full.sekf]\ngate = 3.0\nsigma_a_mps2 = 1.0\nsigma_yaw_rate_radps = 1.0\nsigma_radar_m = 2.0\n";
        let m = MethodsFile::from_toml(text, "m.toml").expect("valid");
        let s = SensorsFile::from_toml(bundled::SENSORS_TOML, "s").expect("valid");
        let cfg = resolve(
            &s,
            &TrackerFile::default(),
            &m,
            "m.toml",
            Method::Sekf,
            "full",
        )
        .expect("resolves");
        let sigmas: Vec<_> = cfg
            .sensors
            .iter()
            .map(|s| (s.name.as_str(), s.sigma_m))
            .collect();
        assert_eq!(sigmas, [("radar", 2.0), ("lidar", 0.5)]);
    }

    #[test]
    fn other_groups_take_their_sigma_and_tables_can_choose_groups() {
        let sensors = r#"
[[sensor]]
name = "radar"
id = 1
group = "radar"
order = 0
sigma_m = 1.0

[[sensor]]
name = "loop"
id = 7
group = "loops"
order = 1
sigma_m = 3.0
[sensor.driver]
command = "udp-ingest"
"#;
        let s = SensorsFile::from_toml(sensors, "s.toml").expect("valid");
        let table = "[tune.t.sekf]\ngate = 3.0\nsigma_a_mps2 = 1.0\nsigma_yaw_rate_radps = 1.0\nsigma_radar_m = 2.0\nsigma_m = { loops = 4.5 }\n[tune.t.radar]\ngate = 3.0\nsigma_a_mps2 = 1.0\nsigma_yaw_rate_radps = 1.0\ngroups = [\"loops\"]\n";
        let m = MethodsFile::from_toml(table, "m.toml").expect("valid");
        let t = TrackerFile::default();
        let sekf = resolve(&s, &t, &m, "m.toml", Method::Sekf, "t").expect("resolves");
        let got: Vec<_> = sekf
            .sensors
            .iter()
            .map(|s| (s.group.as_str(), s.sigma_m, s.enabled))
            .collect();
        assert_eq!(got, [("radar", 2.0, true), ("loops", 4.5, true)]);
        // The radar preset with `groups = ["loops"]` fuses the loops alone, at their own σ.
        let radar = resolve(&s, &t, &m, "m.toml", Method::Radar, "t").expect("resolves");
        let got: Vec<_> = radar
            .sensors
            .iter()
            .map(|s| (s.group.as_str(), s.sigma_m, s.enabled))
            .collect();
        assert_eq!(got, [("radar", 1.0, false), ("loops", 3.0, true)]);
        // σ of the radar and LiDAR groups has its own key; an empty group list is refused.
        let bad = "[tune.t.sekf]\ngate = 3.0\nsigma_a_mps2 = 1.0\nsigma_yaw_rate_radps = 1.0\nsigma_m = { radar = 1.0, x = -1.0 }\ngroups = []\n";
        let e = MethodsFile::from_toml(bad, "m.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "tune.t.sekf.sigma_m.radar",
                "tune.t.sekf.sigma_m.x",
                "tune.t.sekf.groups"
            ]
        );
    }

    const CV_TABLE: &str = "[tune.t.lidar]\ngate = 24.0\nsigma_a_mps2 = 3.5\nsigma_yaw_rate_radps = 0.65\nsigma_lidar_m = 0.5\nmotion = \"cv\"\n";

    #[test]
    fn motion_defaults_to_ctrv_and_cv_is_selectable() {
        let m = MethodsFile::from_toml(CV_TABLE, "m.toml").expect("valid");
        assert_eq!(m.tune["t"]["lidar"].motion, MotionKind::Cv);
        let without = CV_TABLE.replace("motion = \"cv\"\n", "");
        let m = MethodsFile::from_toml(&without, "m.toml").expect("valid");
        assert_eq!(m.tune["t"]["lidar"].motion, MotionKind::Ctrv);
    }

    #[test]
    fn an_unknown_motion_model_is_refused_naming_file_field_and_choices() {
        let text = CV_TABLE.replace("\"cv\"", "\"imm\"");
        let e = MethodsFile::from_toml(&text, "methods.toml").unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.0.len(), 1, "{msg}");
        for needle in [
            "methods.toml",
            "line 6",
            "motion = \"imm\"",
            "`ctrv`",
            "`cv`",
        ] {
            assert!(msg.contains(needle), "{needle:?} missing from {msg}");
        }
    }

    #[test]
    fn written_tables_omit_the_default_model() {
        // `roadfuse tune` writes MethodParams; a CTRV table reads and writes as before.
        let mut m = MethodsFile::from_toml(CV_TABLE, "m.toml").expect("valid");
        let cv = toml::to_string(&m).expect("serialise");
        assert!(cv.contains("motion = \"cv\""), "{cv}");
        if let Some(p) = m.tune.get_mut("t").and_then(|t| t.get_mut("lidar")) {
            p.motion = MotionKind::Ctrv;
        }
        let ctrv = toml::to_string(&m).expect("serialise");
        assert!(!ctrv.contains("motion"), "{ctrv}");
        assert_eq!(MethodsFile::from_toml(&ctrv, "m.toml").expect("valid"), m);
    }
}
