//! The sensors document (`config/sensors.toml`): one `[[sensor]]` block per input channel, with
//! its noise group, update order, noise model and default position noise σ (paper eq.
//! `measurement_covariance_Rs`), birth rules (paper, Methods, "Track Management"), the frame its
//! source reports in, its nominal rate and liveness timeout, and the driver process that feeds
//! it; its evidence for the `score` confirmation rule (detection probability, clutter density,
//! coverage; issue 15, [`crate::deleter`]); and the optional `[site]` origin. Everything a sensor needs is declared here, so adding
//! one never means rebuilding the tracker.

use serde::{Deserialize, Serialize};

use super::errors::{Check, ConfigErrors, parse_validated};

/// How a sensor's measurement covariance `R_s` is formed (paper eq. `measurement_covariance_Rs`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NoiseModel {
    /// The detection's own covariance when it carries one, else `σ² I` with the σ of the method
    /// table for the sensor's group (else the sensor's `sigma_m`). The default.
    #[default]
    Detection,
    /// Always `σ² I`; a covariance carried by the detection is ignored.
    Sigma,
}

/// The coordinate frame a sensor's source reports detections in; its driver converts them to
/// the site ENU frame that every frame on the wire uses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CoordinateFrame {
    /// Site ENU (east/north metres from the site origin): no conversion.
    #[default]
    Enu,
    /// WGS84 latitude/longitude: converted with the site origin (the dataset's `[site]` for a
    /// recording, the sensors file's `[site]` for a live input).
    Wgs84,
    /// The body frame of a moving platform (forward/left metres): converted with the platform's
    /// pose, from `pose_source`.
    Body,
}

impl CoordinateFrame {
    /// The name used in the file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Enu => "enu",
            Self::Wgs84 => "wgs84",
            Self::Body => "body",
        }
    }
}

/// The process the launcher starts for a sensor (`[sensor.driver]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverSpec {
    /// A built-in driver (`radar-driver`, `cv-bridge`, `udp-ingest`, `synth-driver`: a
    /// subcommand of the `roadfuse` binary) or the path of an executable (absolute, or relative
    /// to the configuration folder).
    pub command: String,
    /// Extra arguments, after the ones the launcher passes (`docs/sensor-driver.md`).
    #[serde(default)]
    pub args: Vec<String>,
}

/// The drivers built into the `roadfuse` binary.
pub const BUILTIN_DRIVERS: [&str; 4] = ["radar-driver", "cv-bridge", "udp-ingest", "synth-driver"];

impl DriverSpec {
    /// Whether `command` names a built-in driver.
    pub fn is_builtin(&self) -> bool {
        BUILTIN_DRIVERS.contains(&self.command.as_str())
    }

    /// The value after `flag` in the declared arguments (`args = ["--listen", "0.0.0.0:1"]`),
    /// if it is there: what the launcher passes the driver for it.
    pub fn arg_value(&self, flag: &str) -> Option<&str> {
        let i = self.args.iter().position(|a| a == flag)?;
        self.args.get(i + 1).map(String::as_str)
    }
}

/// The site the sensors are placed at (`[site]`): the origin of the site ENU frame, needed by
/// drivers of WGS84 sensors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteOrigin {
    /// WGS84 latitude of the ENU origin, degrees.
    pub origin_lat_deg: f64,
    /// WGS84 longitude of the ENU origin, degrees.
    pub origin_lon_deg: f64,
    /// Ellipsoidal height of the ENU origin, m.
    #[serde(default)]
    pub origin_alt_m: f64,
}

/// Where a fixed sensor can see (`coverage = { .. }`): a sector of a disc about the sensor's
/// position in the site ENU frame. A track inside it that the sensor's frame does not detect is
/// scored down by the `score` confirmation rule ([`crate::deleter`]); outside it, the sensor's
/// frames say nothing about the track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Coverage {
    /// Maximum range, m.
    pub range_m: f64,
    /// Half opening angle about the boresight, degrees; 180 (the default) sees all round.
    #[serde(default = "all_round_deg")]
    pub half_fov_deg: f64,
    /// Compass direction the sensor faces, degrees (0 north, 90 east, clockwise).
    #[serde(default)]
    pub boresight_deg: f64,
    /// The sensor's position east of the site origin, m.
    #[serde(default)]
    pub east_m: f64,
    /// The sensor's position north of the site origin, m.
    #[serde(default)]
    pub north_m: f64,
}

fn all_round_deg() -> f64 {
    180.0
}

impl Coverage {
    /// Whether the site ENU point (`east_m`, `north_m`) lies inside: within `range_m` of the
    /// sensor and at most `half_fov_deg` off its boresight (the boundary included).
    pub fn contains(&self, east_m: f64, north_m: f64) -> bool {
        let (de, dn) = (east_m - self.east_m, north_m - self.north_m);
        let r2 = de * de + dn * dn;
        if r2 > self.range_m * self.range_m {
            return false;
        }
        if self.half_fov_deg >= 180.0 {
            return true;
        }
        // The bearing's cosine to the boresight, `d·b / |d|`, against cos(half FOV).
        let (be, bn) = self.boresight_deg.to_radians().sin_cos();
        de * be + dn * bn >= r2.sqrt() * self.half_fov_deg.to_radians().cos()
    }
}

fn yes() -> bool {
    true
}

fn ten_hz() -> f64 {
    10.0
}

/// One input channel (`[[sensor]]` in the sensors file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Unique name; also the service-name segment (`[A-Za-z0-9_-]`, 1–64 characters).
    pub name: String,
    /// Unique id carried in every frame header.
    pub id: u16,
    /// Noise group (`[A-Za-z0-9_-]`): method tables give σ per group (`sigma_radar_m` is the
    /// group `radar`, `sigma_lidar_m` the group `lidar`, `sigma_m.<group>` any other), and the
    /// presets select sensors by group (`lidar`, `radar`: that group; `sekf`, `aekf`: all).
    /// Files written before groups existed call it `kind`.
    #[serde(alias = "kind")]
    pub group: String,
    /// Position in the SEKF update sequence (lower first; paper: radar, then LiDAR).
    pub order: u32,
    /// Default position noise σ, metres, used when the method table sets none for this sensor's
    /// group and the detection carries no covariance (paper eq. `R_s = diag(σ_s², σ_s²)`).
    pub sigma_m: f64,
    /// How the measurement covariance is formed.
    #[serde(default)]
    pub noise: NoiseModel,
    /// Heavy-tailed noise (issue 15; not in the paper): a detection whose Mahalanobis distance
    /// `d` to its track exceeds this is applied with its covariance inflated by `d / k` (the
    /// Huber weight), so one outlier inside the gate pulls the track less. Absent: Gaussian.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub huber_k: Option<f64>,
    /// Whether unassigned detections of this sensor start tentative tracks.
    #[serde(default = "yes")]
    pub can_start_tracks: bool,
    /// Probability that a frame of this sensor detects a vehicle inside its coverage (P_D), in
    /// (0, 1); used by the `score` confirmation rule (issue 15; not in the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_detect: Option<f64>,
    /// P_D that depends on the track's motion (a Doppler radar sees standing and receding
    /// vehicles poorly): in place of `p_detect` for a standing or a receding track; used by the
    /// `score` rule, needs `p_detect`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_detect_by_motion: Option<MotionDetect>,
    /// P_D of a track hidden behind another (a queued vehicle behind the one in front of it
    /// along the sensor's line of sight): its P_D times `factor`; used by the `score` rule for
    /// misses, needs `p_detect` and the coverage (the sensor's position).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub occlusion: Option<Occlusion>,
    /// P_D that falls with range (a radar's return weakens with distance): P_D times
    /// `1 − (r / range_m)^exponent`, r the range from the coverage's position; used by the
    /// `score` rule, needs `p_detect` and the coverage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p_detect_falloff: Option<RangeFalloff>,
    /// False detections per m² per frame (β_FA, the clutter density), in (0, 1]; used by the
    /// `score` confirmation rule.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clutter_per_m2: Option<f64>,
    /// Where the sensor sees, for a fixed sensor (not `frame = "body"`). Absent: the sensor's
    /// misses are never counted against a track (the `score` rule), only its detections.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coverage: Option<Coverage>,
    /// `[min, max]` m/s: a track born from this sensor takes the reported speed and heading when
    /// the speed lies in this range (paper, "Track Management"). Absent: never.
    #[serde(default)]
    pub valid_speed_mps: Option<[f64; 2]>,
    /// The frame the sensor's source reports in (its driver converts to site ENU).
    #[serde(default)]
    pub frame: CoordinateFrame,
    /// For `frame = "body"`: where the platform's pose comes from (e.g. `"cv_gnss"`: the
    /// dataset's CV GNSS/INS; `"datagram"`: carried in each UDP datagram).
    #[serde(default)]
    pub pose_source: Option<String>,
    /// Recorded radars (`radar-driver`; issue 15, not in the paper): move every detection from
    /// the point the dataset declares the radar reports (`reports = "near_face"`,
    /// `face_offset_m`) to the vehicle's box centre, where the LiDAR reports it, along the
    /// reported heading. Default false: detections as reported (the paper's).
    #[serde(default, skip_serializing_if = "is_false")]
    pub to_centre: bool,
    /// Nominal frame rate, Hz (a live driver sends a heartbeat when it has seen nothing for a
    /// period).
    #[serde(default = "ten_hz")]
    pub rate_hz: f64,
    /// Wall-time silence after which the tracker counts the sensor absent and steps fire without
    /// it, ms (absent: the tracker's default, `--sensor-timeout-ms`).
    #[serde(default)]
    pub liveness_timeout_ms: Option<u64>,
    /// The driver process the launcher starts for this sensor. Absent: the built-in driver of
    /// the group (`radar` → `radar-driver`, `lidar` → `cv-bridge`); any other group must name one.
    #[serde(default)]
    pub driver: Option<DriverSpec>,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl SensorSpec {
    /// The driver the launcher starts: `driver`, else the built-in one of the group.
    pub fn driver(&self) -> Option<DriverSpec> {
        self.driver.clone().or_else(|| {
            let command = match self.group.as_str() {
                "radar" => "radar-driver",
                "lidar" => "cv-bridge",
                _ => return None,
            };
            Some(DriverSpec {
                command: command.to_owned(),
                args: Vec::new(),
            })
        })
    }
}

/// A detection probability that depends on the track's motion (`p_detect_by_motion` of a
/// sensor; issue 15): a Doppler radar reports standing vehicles and vehicles driving away from
/// it far less often than approaching ones, and a single P_D would score such tracks down as if
/// they had vanished.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionDetect {
    /// P_D for a track slower than `standing_below_mps`, in (0, 1); absent: `p_detect`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub standing: Option<f64>,
    /// Speed below which a track counts as standing, m/s (default 0.5).
    #[serde(default = "half_mps")]
    pub standing_below_mps: f64,
    /// P_D for a moving track whose heading points away from the sensor (its coverage's
    /// position), in (0, 1); absent: `p_detect`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub receding: Option<f64>,
}

fn half_mps() -> f64 {
    0.5
}

/// Occlusion-aware detection probability (`occlusion` of a sensor; issue 15, not in the paper):
/// a fixed sensor rarely detects a vehicle whose line of sight passes through a nearer vehicle,
/// and a single P_D would score every queued vehicle's track down as if it had vanished. The
/// nearer vehicles are the other confirmed tracks, each taken as a disc of `half_width_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Occlusion {
    /// A hidden track's P_D as a fraction of what it would be in plain view, in [0, 1).
    pub factor: f64,
    /// Half the width of the body that hides a track, m (default 1.0: a car seen along its
    /// length or across it within a few tens of centimetres).
    #[serde(default = "one_m")]
    pub half_width_m: f64,
}

fn one_m() -> f64 {
    1.0
}

/// A detection probability that falls with range (`p_detect_falloff` of a sensor; issue 15,
/// not in the paper): `P_D(r) = P_D · max(0, 1 − (r / range_m)^exponent)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeFalloff {
    /// Range at which P_D reaches 0, m.
    pub range_m: f64,
    /// How fast it falls (2: quadratically), in (0, 100].
    pub exponent: f64,
}

impl RangeFalloff {
    /// The factor on P_D at range `r_m`, in [0, 1].
    #[inline]
    pub fn factor(&self, r_m: f64) -> f64 {
        (1.0 - (r_m / self.range_m).powf(self.exponent)).clamp(0.0, 1.0)
    }
}

impl Occlusion {
    /// Whether a body at `q` hides a track at `p` from a sensor at `from` (site ENU, m): `q`
    /// lies within `half_width_m` of the line of sight from `from` to `p`, and its body ends
    /// before `p`'s begins (range to `q` below the range to `p` less two half-widths: a second
    /// track on the same vehicle never hides it).
    #[inline]
    pub fn hides(&self, from: (f64, f64), p: (f64, f64), q: (f64, f64)) -> bool {
        let (dx, dy) = (p.0 - from.0, p.1 - from.1);
        let (ex, ey) = (q.0 - from.0, q.1 - from.1);
        let range_p = dx.hypot(dy);
        if range_p <= 0.0 {
            return false;
        }
        // Along the line of sight (q's range projected on it), and off it.
        let along = (ex * dx + ey * dy) / range_p;
        let off = (dx * ey - dy * ex).abs() / range_p;
        along > 0.0 && along < range_p - 2.0 * self.half_width_m && off < self.half_width_m
    }
}

/// Which of a [`MotionDetect`]'s probabilities applies to a track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionClass {
    /// Slower than `standing_below_mps`.
    Standing,
    /// Moving, its heading pointing away from the sensor.
    Receding,
    /// Moving otherwise.
    Other,
}

impl MotionDetect {
    /// The class of a track at (`east_m`, `north_m`) with `speed_mps` and heading `yaw_rad`
    /// (ENU, from east), seen from `from` (the sensor's position).
    #[inline]
    pub fn class(
        &self,
        from: (f64, f64),
        east_m: f64,
        north_m: f64,
        speed_mps: f64,
        yaw_rad: f64,
    ) -> MotionClass {
        if speed_mps.abs() < self.standing_below_mps {
            return MotionClass::Standing;
        }
        let (c, s) = (yaw_rad.cos(), yaw_rad.sin());
        // A negative speed drives backwards along the heading.
        if speed_mps.signum() * (c * (east_m - from.0) + s * (north_m - from.1)) > 0.0 {
            MotionClass::Receding
        } else {
            MotionClass::Other
        }
    }

    /// The P_D of `class` (`base`: the sensor's `p_detect`).
    pub fn p_of(&self, class: MotionClass, base: f64) -> f64 {
        match class {
            MotionClass::Standing => self.standing.unwrap_or(base),
            MotionClass::Receding => self.receding.unwrap_or(base),
            MotionClass::Other => base,
        }
    }
}

/// The sensors document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsFile {
    /// The site (needed by WGS84 sensors' drivers).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub site: Option<SiteOrigin>,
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
            if roadfuse_wire::services::check_segment("group", &s.group).is_err() {
                c.fail(
                    key("group"),
                    format!("{:?}: use 1-64 characters of [A-Za-z0-9_-]", s.group),
                );
            }
            c.positive(key("sigma_m"), s.sigma_m, 1000.0);
            c.positive(key("rate_hz"), s.rate_hz, 10_000.0);
            if let Some(k) = s.huber_k
                && !(k.is_finite() && (0.5..=10.0).contains(&k))
            {
                c.fail(
                    key("huber_k"),
                    format!("must be in [0.5, 10] (a Mahalanobis distance), got {k}"),
                );
            }
            if let Some(p) = s.p_detect
                && !(p.is_finite() && p > 0.0 && p < 1.0)
            {
                c.fail(key("p_detect"), format!("must be in (0, 1), got {p}"));
            }
            if let Some(b) = s.clutter_per_m2 {
                c.positive(key("clutter_per_m2"), b, 1.0);
            }
            if let Some(m) = &s.p_detect_by_motion {
                for (k, v) in [("standing", m.standing), ("receding", m.receding)] {
                    if let Some(p) = v
                        && !(p.is_finite() && p > 0.0 && p < 1.0)
                    {
                        c.fail(
                            key(&format!("p_detect_by_motion.{k}")),
                            format!("must be in (0, 1), got {p}"),
                        );
                    }
                }
                c.positive(
                    key("p_detect_by_motion.standing_below_mps"),
                    m.standing_below_mps,
                    100.0,
                );
                if s.p_detect.is_none() {
                    c.fail(
                        key("p_detect_by_motion"),
                        "needs p_detect (the probability for a track that neither stands nor recedes)",
                    );
                }
                if m.receding.is_some() && s.coverage.is_none() {
                    c.fail(
                        key("p_detect_by_motion.receding"),
                        "needs the sensor's coverage (its position says which way is away from it)",
                    );
                }
            }
            if let Some(o) = &s.occlusion {
                if !(o.factor.is_finite() && (0.0..1.0).contains(&o.factor)) {
                    c.fail(
                        key("occlusion.factor"),
                        format!("must be in [0, 1), got {}", o.factor),
                    );
                }
                c.positive(key("occlusion.half_width_m"), o.half_width_m, 100.0);
                if s.p_detect.is_none() {
                    c.fail(
                        key("occlusion"),
                        "needs p_detect (the probability of a track in plain view)",
                    );
                }
                if s.coverage.is_none() {
                    c.fail(
                        key("occlusion"),
                        "needs the sensor's coverage (its position is where lines of sight start)",
                    );
                }
            }
            if let Some(f) = &s.p_detect_falloff {
                c.positive(key("p_detect_falloff.range_m"), f.range_m, 100_000.0);
                c.positive(key("p_detect_falloff.exponent"), f.exponent, 100.0);
                if s.p_detect.is_none() {
                    c.fail(
                        key("p_detect_falloff"),
                        "needs p_detect (the probability at zero range)",
                    );
                }
                if s.coverage.is_none() {
                    c.fail(
                        key("p_detect_falloff"),
                        "needs the sensor's coverage (its position is where range is measured from)",
                    );
                }
            }
            if let Some(v) = &s.coverage {
                c.positive(key("coverage.range_m"), v.range_m, 100_000.0);
                c.positive(key("coverage.half_fov_deg"), v.half_fov_deg, 180.0);
                if !(v.boresight_deg.is_finite() && (0.0..360.0).contains(&v.boresight_deg)) {
                    c.fail(
                        key("coverage.boresight_deg"),
                        format!("must be in [0, 360), got {}", v.boresight_deg),
                    );
                }
                for (k, x) in [
                    ("coverage.east_m", v.east_m),
                    ("coverage.north_m", v.north_m),
                ] {
                    if !(x.is_finite() && x.abs() <= 100_000.0) {
                        c.fail(key(k), format!("must be in [-100000, 100000], got {x}"));
                    }
                }
                if s.frame == CoordinateFrame::Body {
                    c.fail(
                        key("coverage"),
                        "a sensor on a moving platform (frame = \"body\") has no fixed coverage in the site frame: leave it out (its misses are then not counted)",
                    );
                }
            }
            if let Some(t) = s.liveness_timeout_ms
                && !(1..=3_600_000).contains(&t)
            {
                c.fail(
                    key("liveness_timeout_ms"),
                    format!("must be in [1, 3600000], got {t}"),
                );
            }
            match (s.frame, &s.pose_source) {
                (CoordinateFrame::Body, None) => c.fail(
                    key("pose_source"),
                    "required for frame = \"body\": where the platform pose comes from",
                ),
                (CoordinateFrame::Body, Some(p)) if p.trim().is_empty() => {
                    c.fail(key("pose_source"), "must not be empty")
                }
                (f @ (CoordinateFrame::Enu | CoordinateFrame::Wgs84), Some(_)) => c.fail(
                    key("pose_source"),
                    format!("only for frame = \"body\", not {:?}", f.name()),
                ),
                _ => {}
            }
            match &s.driver {
                Some(d) if d.command.trim().is_empty() => {
                    c.fail(key("driver.command"), "must not be empty")
                }
                Some(_) => {}
                None if s.driver().is_none() => c.fail(
                    key("driver"),
                    format!(
                        "group {:?} has no built-in driver: add [sensor.driver] command = ... (one of {} or an executable)",
                        s.group,
                        BUILTIN_DRIVERS.join(", ")
                    ),
                ),
                None => {}
            }
            if let Some([lo, hi]) = s.valid_speed_mps
                && !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 200.0)
            {
                c.fail(
                    key("valid_speed_mps"),
                    format!("must be [min, max] with 0 <= min <= max <= 200, got [{lo}, {hi}]"),
                );
            }
        }
        if let Some(o) = &self.site {
            if !(o.origin_lat_deg.is_finite() && o.origin_lat_deg.abs() <= 90.0) {
                c.fail(
                    "site.origin_lat_deg",
                    format!("must be in [-90, 90], got {}", o.origin_lat_deg),
                );
            }
            if !(o.origin_lon_deg.is_finite() && o.origin_lon_deg.abs() <= 180.0) {
                c.fail(
                    "site.origin_lon_deg",
                    format!("must be in [-180, 180], got {}", o.origin_lon_deg),
                );
            }
            if !o.origin_alt_m.is_finite() {
                c.fail("site.origin_alt_m", "must be finite");
            }
        }
        c.finish()
    }

    /// The sensor named `name`.
    pub fn get(&self, name: &str) -> Option<&SensorSpec> {
        self.sensor.iter().find(|s| s.name == name)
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

    #[test]
    fn driver_frame_rate_and_liveness_are_declared_and_checked() {
        let text = r#"
[site]
origin_lat_deg = 60.0
origin_lon_deg = 24.9

[[sensor]]
name = "north-radar"
id = 3
group = "radar"
order = 2
sigma_m = 1.5
frame = "wgs84"
rate_hz = 20.0
liveness_timeout_ms = 300
[sensor.driver]
command = "udp-ingest"
args = ["--listen", "127.0.0.1:7001"]

[[sensor]]
name = "lidar"
id = 2
kind = "lidar"
order = 1
sigma_m = 0.5
frame = "body"
pose_source = "cv_gnss"
noise = "sigma"
"#;
        let f = SensorsFile::from_toml(text, "s.toml").expect("valid");
        let radar = f.get("north-radar").expect("declared");
        assert_eq!(radar.frame, CoordinateFrame::Wgs84);
        assert_eq!(
            (radar.rate_hz, radar.liveness_timeout_ms),
            (20.0, Some(300))
        );
        let d = radar.driver().expect("declared driver");
        assert_eq!(d.command, "udp-ingest");
        assert!(d.is_builtin());
        let lidar = f.get("lidar").expect("declared");
        assert_eq!(lidar.group, "lidar", "`kind` is read as the group");
        assert_eq!(lidar.noise, NoiseModel::Sigma);
        let methods = super::super::MethodsFile::from_toml(
            super::super::bundled::METHODS_TOML,
            "methods.toml",
        )
        .expect("shipped tables");
        let cfg = super::super::resolve(
            &f,
            &super::super::TrackerFile::default(),
            &methods,
            "methods.toml",
            super::super::Method::Sekf,
            "full",
        )
        .expect("resolves");
        let own: Vec<_> = cfg
            .sensors
            .iter()
            .map(|s| (s.name.as_str(), s.detection_covariance))
            .collect();
        assert_eq!(
            own,
            [("lidar", false), ("north-radar", true)],
            "in update order"
        );
        assert_eq!(lidar.driver().map(|d| d.command), Some("cv-bridge".into()));
        assert_eq!(lidar.rate_hz, 10.0, "default nominal rate");

        let bad = r#"
[[sensor]]
name = "a"
id = 1
group = "other"
order = 0
sigma_m = 1.0
frame = "wgs84"
rate_hz = 0.0
liveness_timeout_ms = 0

[[sensor]]
name = "b"
id = 2
group = "lidar"
order = 1
sigma_m = 1.0
frame = "body"
[sensor.driver]
command = " "
"#;
        let e = SensorsFile::from_toml(bad, "s.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "sensor[0].rate_hz",
                "sensor[0].liveness_timeout_ms",
                "sensor[0].driver",
                "sensor[1].pose_source",
                "sensor[1].driver.command",
            ]
        );
        assert!(
            e.to_string()
                .contains("group \"other\" has no built-in driver"),
            "{e}"
        );
    }

    const ONE: &str = r#"
[[sensor]]
name = "radar"
id = 1
group = "radar"
order = 0
sigma_m = 1.0
"#;

    #[test]
    fn evidence_and_coverage_are_read_and_checked() {
        let f = SensorsFile::from_toml(
            &format!(
                "{ONE}p_detect = 0.6\nclutter_per_m2 = 2.65e-5\n\
                 coverage = {{ range_m = 180.0, half_fov_deg = 40.0, boresight_deg = 270.0 }}\n"
            ),
            "s.toml",
        )
        .expect("valid");
        let s = &f.sensor[0];
        assert_eq!((s.p_detect, s.clutter_per_m2), (Some(0.6), Some(2.65e-5)));
        let c = s.coverage.expect("declared");
        assert_eq!(
            (c.east_m, c.north_m),
            (0.0, 0.0),
            "at the origin by default"
        );
        // Facing west: (−100, 0) on the boresight; (−100, 83.9) 40.0° off; (−100, 84.2) 40.1°.
        assert!(c.contains(-100.0, 0.0) && c.contains(-100.0, 83.9));
        assert!(!c.contains(-100.0, 84.2) && !c.contains(100.0, 0.0));
        assert!(!c.contains(-180.1, 0.0) && c.contains(-179.9, 0.0));
        // Absent by default, and not written then.
        let bare = SensorsFile::from_toml(ONE, "s.toml").expect("valid");
        assert_eq!(bare.sensor[0].coverage, None);
        let written = toml::to_string(&bare).expect("serialise");
        assert!(
            !written.contains("p_detect") && !written.contains("coverage"),
            "{written}"
        );
        // All round about an offset position (a second radar's pole).
        let round = Coverage {
            range_m: 10.0,
            half_fov_deg: 180.0,
            boresight_deg: 0.0,
            east_m: -120.0,
            north_m: 15.0,
        };
        assert!(round.contains(-129.0, 15.0) && round.contains(-120.0, 5.5));
        assert!(!round.contains(-120.0, 4.0) && !round.contains(0.0, 0.0));

        let by_motion = SensorsFile::from_toml(
            &format!(
                "{ONE}p_detect = 0.6\nclutter_per_m2 = 2.65e-5\n\
                 p_detect_by_motion = {{ standing = 0.03, receding = 0.09 }}\n\
                 coverage = {{ range_m = 180.0, half_fov_deg = 40.0, boresight_deg = 270.0 }}\n"
            ),
            "s.toml",
        )
        .expect("valid");
        let m = by_motion.sensor[0].p_detect_by_motion.expect("declared");
        assert_eq!(
            (m.standing, m.receding, m.standing_below_mps),
            (Some(0.03), Some(0.09), 0.5)
        );
        let e = SensorsFile::from_toml(
            &format!(
                "{ONE}p_detect_by_motion = {{ standing = 1.5, receding = 0.1, standing_below_mps = -1.0 }}\n"
            ),
            "s.toml",
        )
        .unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        for k in ["standing", "standing_below_mps", "receding"] {
            assert!(
                keys.iter()
                    .any(|x| x.ends_with(&format!("p_detect_by_motion.{k}"))),
                "{k}: {keys:?}"
            );
        }
        assert!(
            keys.iter().any(|x| x.ends_with("].p_detect_by_motion")),
            "needs p_detect: {keys:?}"
        );

        let bad = format!(
            "{ONE}p_detect = 1.0\nclutter_per_m2 = 0.0\nframe = \"body\"\npose_source = \"cv_gnss\"\n\
             coverage = {{ range_m = 0.0, half_fov_deg = 200.0, boresight_deg = 360.0, east_m = inf }}\n"
        );
        let e = SensorsFile::from_toml(&bad, "s.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "sensor[0].p_detect",
                "sensor[0].clutter_per_m2",
                "sensor[0].coverage.range_m",
                "sensor[0].coverage.half_fov_deg",
                "sensor[0].coverage.boresight_deg",
                "sensor[0].coverage.east_m",
                "sensor[0].coverage",
            ]
        );
        assert!(e.to_string().contains("moving platform"), "{e}");
    }

    #[test]
    fn a_nearer_body_on_the_line_of_sight_hides_a_track_and_one_beside_it_does_not() {
        let o = Occlusion {
            factor: 0.1,
            half_width_m: 1.0,
        };
        let radar = (0.0, 0.0);
        let far = (-60.0, -5.0);
        // On the line of sight halfway (distance 0 from it): hidden.
        assert!(o.hides(radar, far, (-30.0, -2.5)));
        // 0.9 m off the line (perpendicular to it): hidden; 1.1 m off: not.
        let (ux, uy) = (-5.0 / 60.0_f64.hypot(5.0), 60.0 / 60.0_f64.hypot(5.0));
        let off = |d: f64| (-30.0 + d * ux, -2.5 + d * uy);
        assert!(o.hides(radar, far, off(0.9)) && o.hides(radar, far, off(-0.9)));
        assert!(!o.hides(radar, far, off(1.1)) && !o.hides(radar, far, off(-1.1)));
        // Behind the track, or behind the sensor: not.
        assert!(!o.hides(radar, far, (-90.0, -7.5)) && !o.hides(radar, far, (30.0, 2.5)));
        // A body whose disc reaches the track's (a second track on the same vehicle): not; one
        // whose body ends before it (more than two half-widths nearer): hidden.
        let r = 60.0_f64.hypot(5.0);
        let at = |range: f64| (-60.0 * range / r, -5.0 * range / r);
        assert!(!o.hides(radar, far, at(r - 1.9)) && o.hides(radar, far, at(r - 2.1)));
        // A track at the sensor has no line of sight.
        assert!(!o.hides(radar, radar, (0.0, 0.0)));

        let f = RangeFalloff {
            range_m: 180.0,
            exponent: 2.0,
        };
        assert_eq!(f.factor(0.0), 1.0);
        assert!((f.factor(90.0) - 0.75).abs() < 1e-12);
        assert_eq!((f.factor(180.0), f.factor(500.0)), (0.0, 0.0));
    }

    #[test]
    fn occlusion_and_range_falloff_are_read_and_checked() {
        let f = SensorsFile::from_toml(
            &format!(
                "{ONE}p_detect = 0.6
clutter_per_m2 = 2.65e-5
                 occlusion = {{ factor = 0.1 }}
                 p_detect_falloff = {{ range_m = 180.0, exponent = 2.0 }}
                 coverage = {{ range_m = 180.0, half_fov_deg = 40.0, boresight_deg = 270.0 }}
"
            ),
            "s.toml",
        )
        .expect("valid");
        let s = &f.sensor[0];
        let o = s.occlusion.expect("declared");
        assert_eq!(
            (o.factor, o.half_width_m),
            (0.1, 1.0),
            "half width defaults to 1 m"
        );
        assert_eq!(
            s.p_detect_falloff,
            Some(RangeFalloff {
                range_m: 180.0,
                exponent: 2.0
            })
        );
        // Every problem at once: out of range, and missing what they need.
        let e = SensorsFile::from_toml(
            &format!(
                "{ONE}occlusion = {{ factor = 1.0, half_width_m = 0.0 }}
                 p_detect_falloff = {{ range_m = -1.0, exponent = 0.0 }}
"
            ),
            "s.toml",
        )
        .unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "sensor[0].occlusion.factor",
                "sensor[0].occlusion.half_width_m",
                "sensor[0].occlusion",
                "sensor[0].occlusion",
                "sensor[0].p_detect_falloff.range_m",
                "sensor[0].p_detect_falloff.exponent",
                "sensor[0].p_detect_falloff",
                "sensor[0].p_detect_falloff",
            ]
        );
        let text = e.to_string();
        assert!(
            text.contains("needs p_detect") && text.contains("coverage"),
            "{text}"
        );
    }
}
