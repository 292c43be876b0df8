//! The sensors document (`config/sensors.toml`): one `[[sensor]]` block per input channel, with
//! its kind, update order, default position noise σ (paper eq. `measurement_covariance_Rs`) and
//! birth rules (paper, Methods, "Track Management").

use serde::{Deserialize, Serialize};

use super::errors::{Check, ConfigErrors, parse_validated};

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
        parse_validated(text, origin, Self::validate)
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
