//! Resolution: the three documents and a method preset with a tune combined into the
//! [`TrackerConfig`] that [`crate::Tracker::new`] takes (sensors in update order with their
//! effective σ, the fusion policy and timing, gate, motion model and process noise, limits and
//! priors).

use super::errors::{Check, ConfigErrors};
use super::methods::{EstimatorKind, Method, MethodsFile};
use super::sensors::{
    Coverage, MotionDetect, NoiseModel, Occlusion, RangeFalloff, SensorSpec, SensorsFile,
};
use super::tracker::{
    AssignmentMethod, AssociationCost, AssociationOptions, CoastOptions, ConfirmationOptions,
    ConfirmationRule, FusionOptions, InitPriors, Limits, TrackerFile,
};
use crate::imm::ImmOptions;
use crate::motion::{MotionKind, ProcessNoise};
use crate::policy::FusionPolicy;

/// A sensor as the tracker uses it.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// Name.
    pub name: String,
    /// Id in frame headers.
    pub id: u16,
    /// Noise group.
    pub group: String,
    /// Effective position σ, m (the method table's value for its group, else the sensor's own).
    pub sigma_m: f64,
    /// Whether a covariance carried by a detection is used ([`NoiseModel::Detection`]); else
    /// `σ² I` always.
    pub detection_covariance: bool,
    /// May start tracks.
    pub can_start_tracks: bool,
    /// Radar-born kinematics range, m/s.
    pub valid_speed_mps: Option<[f64; 2]>,
    /// Huber threshold of the robust update (see [`SensorSpec::huber_k`]); `None`: Gaussian.
    pub huber_k: Option<f64>,
    /// Whether the method uses this sensor; batches of disabled sensors are ignored.
    pub enabled: bool,
    /// Detection probability inside the coverage (see [`SensorSpec::p_detect`]).
    pub p_detect: Option<f64>,
    /// P_D by the track's motion (see [`SensorSpec::p_detect_by_motion`]).
    pub p_detect_by_motion: Option<MotionDetect>,
    /// P_D of a hidden track (see [`SensorSpec::occlusion`]).
    pub occlusion: Option<Occlusion>,
    /// P_D's fall with range (see [`SensorSpec::p_detect_falloff`]).
    pub p_detect_falloff: Option<RangeFalloff>,
    /// False detections per m² per frame (see [`SensorSpec::clutter_per_m2`]).
    pub clutter_per_m2: Option<f64>,
    /// Where a fixed sensor sees; `None`: its misses are not counted.
    pub coverage: Option<Coverage>,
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
    /// The motion model tracks are predicted with.
    pub motion: MotionKind,
    /// Process-noise intensities of the motion model.
    pub noise: ProcessNoise,
    /// Track-table limits.
    pub limits: Limits,
    /// New-track priors.
    pub init: InitPriors,
    /// Fusion timing (quantised to the step, or exact per batch stamp).
    pub fusion: FusionOptions,
    /// What a coasting track's motion does.
    pub coast: CoastOptions,
    /// One EKF with `motion`, or the IMM.
    pub estimator: EstimatorKind,
    /// The IMM's settings (used with [`EstimatorKind::Imm`]).
    pub imm: ImmOptions,
    /// Track confirmation and deletion.
    pub confirmation: ConfirmationOptions,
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
            // What needs each used sensor's declared evidence (P_D, β_FA).
            let needs = [
                (
                    self.association.assignment == AssignmentMethod::Gnn,
                    "[association] assignment = \"gnn\" prices a miss from",
                ),
                (
                    self.confirmation.rule == ConfirmationRule::Score,
                    "[confirmation] rule = \"score\" needs",
                ),
            ];
            for (_, what) in needs.iter().filter(|(on, _)| *on && s.enabled) {
                for (k, v) in [
                    ("p_detect", s.p_detect),
                    ("clutter_per_m2", s.clutter_per_m2),
                ] {
                    if v.is_none() {
                        c.fail(
                            format!("sensors[{i}].{k}"),
                            format!(
                                "sensor {:?} is used by the method: {what} its {k} (config/sensors.toml)",
                                s.name
                            ),
                        );
                    }
                }
            }
            if let Some(p) = s.p_detect
                && !(p.is_finite() && p > 0.0 && p < 1.0)
            {
                c.fail(
                    format!("sensors[{i}].p_detect"),
                    format!("must be in (0, 1), got {p}"),
                );
            }
            if let Some(b) = s.clutter_per_m2 {
                c.positive(format!("sensors[{i}].clutter_per_m2"), b, 1.0);
            }
        }
        if self.association.assignment == AssignmentMethod::Gnn
            && self.association.cost != AssociationCost::Likelihood
        {
            c.fail(
                "association.assignment",
                "\"gnn\" prices pairs by d² + ln det S: it needs [association] cost = \"likelihood\"",
            );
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
            fusion: self.fusion,
            live: Default::default(),
            coast: self.coast,
            imm: self.imm,
            confirmation: self.confirmation,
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
        out.push(SensorConfig {
            name: s.name.clone(),
            id: s.id,
            group: s.group.clone(),
            sigma_m: p.sigma_of(&s.group).unwrap_or(s.sigma_m),
            detection_covariance: s.noise == NoiseModel::Detection,
            can_start_tracks: s.can_start_tracks,
            valid_speed_mps: s.valid_speed_mps,
            huber_k: s.huber_k,
            enabled: p.uses(method, &s.group),
            p_detect: s.p_detect,
            p_detect_by_motion: s.p_detect_by_motion,
            occlusion: s.occlusion,
            p_detect_falloff: s.p_detect_falloff,
            clutter_per_m2: s.clutter_per_m2,
            coverage: s.coverage,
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
        motion: p.motion,
        noise: ProcessNoise {
            sigma_a_mps2: p.sigma_a_mps2,
            sigma_yaw_rate_radps: p.sigma_yaw_rate_radps,
        },
        limits: tracker.limits,
        init: tracker.init,
        fusion: tracker.fusion,
        coast: tracker.coast,
        estimator: p.estimator,
        imm: tracker.imm,
        confirmation: tracker.confirmation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::bundled;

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
    fn the_cv_tune_is_the_full_tune_with_the_cv_model() {
        for method in Method::ALL {
            let full = bundled::tracker_config(method, "full").expect("valid");
            let cv = bundled::tracker_config(method, "cv").expect("valid");
            assert_eq!(full.motion, MotionKind::Ctrv, "{method}: the paper's model");
            assert_eq!(cv.motion, MotionKind::Cv, "{method}");
            assert_eq!(
                TrackerConfig {
                    motion: MotionKind::Ctrv,
                    ..cv
                },
                full,
                "{method}: every other value as in full"
            );
        }
    }
}
