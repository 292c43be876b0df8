//! Simulator parameters: the intersection, the signal, the traffic, the sensor models (each with
//! its delivery model: delay and loss on the way to the roadside unit), the true radar
//! calibration and an optional second radar on its own pole. Defaults resemble the paper's experiment ("Experiment Design",
//! "System Configuration"); every field can be overridden from TOML (`roadfuse sim --config`).

use serde::{Deserialize, Serialize};

use crate::manifest::Reports;
use crate::transform::RadarCalibration;

/// All simulator parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Site origin (the radar) and geometry.
    pub site: SiteConfig,
    /// The traffic signal at the intersection.
    pub signal: SignalConfig,
    /// Background traffic and the car-following model.
    pub traffic: TrafficConfig,
    /// The route driven by the target vehicle and the CV.
    pub route: RouteConfig,
    /// The roadside radar.
    pub radar: RadarModel,
    /// The CV LiDAR and its detector.
    pub lidar: LidarModel,
    /// The GNSS/INS units.
    pub gnss: GnssModel,
    /// The radar's true miscalibration, which `roadfuse calibrate` must recover.
    pub true_calibration: RadarCalibration,
    /// A second roadside radar on another pole (`[second_radar]`); absent = none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub second_radar: Option<SecondRadarConfig>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            site: SiteConfig::default(),
            signal: SignalConfig::default(),
            traffic: TrafficConfig::default(),
            route: RouteConfig::default(),
            radar: RadarModel::default(),
            lidar: LidarModel::default(),
            gnss: GnssModel::default(),
            true_calibration: RadarCalibration {
                dx_m: 1.8,
                dy_m: -1.2,
                yaw_rad: 1.5_f64.to_radians(),
                dt_ns: 250_000_000,
            },
            second_radar: None,
        }
    }
}

/// A second roadside radar: its own pole (position and boresight in the site ENU frame), its
/// own sensor model, its own miscalibration and clock offset, written as its own recording
/// (`<run>/<name>.csv`). By default it stands across the road from the first, on the north
/// kerb 120 m west of it, and looks east toward the intersection: it sees the departing traffic
/// coming toward it, which the first radar sees receding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SecondRadarConfig {
    /// Radar name in the dataset (`[[radar]]`) and in `calibration.toml`; not `radar`.
    pub name: String,
    /// Pole position east of the site origin, m.
    pub east_m: f64,
    /// Pole position north of the site origin, m.
    pub north_m: f64,
    /// Compass direction the radar faces, degrees.
    pub boresight_deg: f64,
    /// Its sensor model (`[second_radar.model]`; the same keys as `[radar]`).
    pub model: RadarModel,
    /// Its true miscalibration and clock offset (`[second_radar.true_calibration]`).
    pub true_calibration: RadarCalibration,
}

impl Default for SecondRadarConfig {
    fn default() -> Self {
        Self {
            name: "radar2".to_owned(),
            east_m: -120.0,
            north_m: 15.0,
            boresight_deg: 90.0,
            model: RadarModel {
                // Its own scan phase: the two radars do not scan in step.
                phase_ns: 50_000_000,
                ..RadarModel::default()
            },
            true_calibration: RadarCalibration {
                dx_m: -1.1,
                dy_m: 0.9,
                yaw_rad: (-0.8_f64).to_radians(),
                dt_ns: -120_000_000,
            },
        }
    }
}

/// Geometry of the divided road in the radar-centric ENU frame. The radar stands on the median
/// at the origin and looks west (`boresight_deg`); approach lanes (south of the median) carry
/// traffic east toward the stop line, departure lanes (north) carry it west, away.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SiteConfig {
    /// Radar latitude, degrees.
    pub origin_lat_deg: f64,
    /// Radar longitude, degrees.
    pub origin_lon_deg: f64,
    /// Radar ellipsoidal height, m.
    pub origin_alt_m: f64,
    /// Compass direction the radar faces, degrees.
    pub boresight_deg: f64,
    /// North offsets of the approach lane centres, m (negative: south of the median).
    pub approach_lanes_y_m: Vec<f64>,
    /// North offsets of the departure lane centres, m.
    pub departure_lanes_y_m: Vec<f64>,
    /// East coordinate of both stop lines, m.
    pub stop_line_x_m: f64,
    /// East coordinate where approach lanes begin (vehicles enter), m.
    pub approach_entry_x_m: f64,
    /// East coordinate where departure lanes end (vehicles leave), m.
    pub departure_exit_x_m: f64,
    /// Length of lane upstream of the departure stop line (the cross street), m.
    pub departure_upstream_m: f64,
    /// Length of lane past the approach stop line (through the intersection), m.
    pub approach_downstream_m: f64,
}

impl Default for SiteConfig {
    fn default() -> Self {
        Self {
            origin_lat_deg: 60.186_9,
            origin_lon_deg: 24.953_1,
            origin_alt_m: 24.0,
            boresight_deg: 270.0,
            approach_lanes_y_m: vec![-2.0, -5.25, -8.5],
            departure_lanes_y_m: vec![2.0, 5.25, 8.5, 11.75],
            stop_line_x_m: -25.0,
            approach_entry_x_m: -280.0,
            departure_exit_x_m: -280.0,
            departure_upstream_m: 70.0,
            approach_downstream_m: 60.0,
        }
    }
}

/// A two-phase signal: approach green, then departure green, each followed by amber and
/// all-red.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SignalConfig {
    /// Green time of the approach phase, s.
    pub approach_green_s: f64,
    /// Green time of the departure (cross-street) phase, s.
    pub departure_green_s: f64,
    /// Amber after each green, s.
    pub amber_s: f64,
    /// All-red after each amber, s.
    pub all_red_s: f64,
}

impl Default for SignalConfig {
    fn default() -> Self {
        Self {
            approach_green_s: 30.0,
            departure_green_s: 30.0,
            amber_s: 3.0,
            all_red_s: 2.0,
        }
    }
}

impl SignalConfig {
    /// Length of one cycle, s.
    pub fn cycle_s(&self) -> f64 {
        self.approach_green_s + self.departure_green_s + 2.0 * (self.amber_s + self.all_red_s)
    }
}

/// Background traffic and the Intelligent Driver Model (IDM) of every vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrafficConfig {
    /// Mean vehicles per hour entering each approach lane.
    pub approach_veh_per_h_per_lane: f64,
    /// Mean vehicles per hour entering each departure lane.
    pub departure_veh_per_h_per_lane: f64,
    /// Desired speed (mean), m/s; the speed limit is 40 km/h.
    pub desired_speed_mps: f64,
    /// Spread of desired speeds across drivers (uniform ±), m/s.
    pub desired_speed_spread_mps: f64,
    /// IDM maximum acceleration, m/s².
    pub max_accel_mps2: f64,
    /// IDM comfortable deceleration, m/s².
    pub comfort_decel_mps2: f64,
    /// IDM time headway, s.
    pub time_headway_s: f64,
    /// IDM standstill gap, m.
    pub min_gap_m: f64,
    /// Vehicle lengths are uniform in [min, max], m.
    pub length_m: [f64; 2],
    /// Vehicle widths are uniform in [min, max], m.
    pub width_m: [f64; 2],
    /// Background traffic before the first segment, s.
    pub warmup_s: f64,
}

impl Default for TrafficConfig {
    fn default() -> Self {
        Self {
            approach_veh_per_h_per_lane: 260.0,
            departure_veh_per_h_per_lane: 240.0,
            desired_speed_mps: 11.1,
            desired_speed_spread_mps: 1.0,
            max_accel_mps2: 0.8,
            comfort_decel_mps2: 1.4,
            time_headway_s: 1.3,
            min_gap_m: 2.0,
            length_m: [4.2, 5.0],
            width_m: [1.75, 1.95],
            warmup_s: 40.0,
        }
    }
}

/// The target vehicle and the CV drive this route once per run: a depart segment (target in
/// front of the CV) and, after a drive outside the field of view, an approach segment (CV in
/// front of the target), as in the paper's "Experiment Design".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RouteConfig {
    /// Departure lane index (0 = nearest the median) used by the pair.
    pub departure_lane: usize,
    /// Approach lane index used by the pair.
    pub approach_lane: usize,
    /// Following distance between the pair at spawn, m (bumper to bumper).
    pub following_gap_m: f64,
    /// Time between leaving the depart segment and entering the approach lane, s.
    pub loop_time_s: f64,
    /// Range from the radar within which a segment counts as inside the field of view, m.
    pub segment_range_m: f64,
    /// Time after the approach segment before the run ends, s.
    pub tail_s: f64,
    /// Probability that the pair is timed to reach a stop line shortly after it turns red (the
    /// paper's runs spent about 46 % of the reference samples stationary, mostly at the light);
    /// otherwise its arrival is uniform over the signal cycle.
    pub arrive_on_red_prob: f64,
    /// When timed to arrive on red, the arrival falls uniformly in [0, this] s after red onset.
    pub arrive_on_red_spread_s: f64,
}

impl Default for RouteConfig {
    fn default() -> Self {
        Self {
            departure_lane: 1,
            approach_lane: 1,
            following_gap_m: 9.0,
            loop_time_s: 25.0,
            segment_range_m: 160.0,
            tail_s: 5.0,
            arrive_on_red_prob: 0.9,
            arrive_on_red_spread_s: 10.0,
        }
    }
}

/// The roadside radar (SmartMicro UMRR-11 type 44 in the paper): 10 Hz object lists in WGS84.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RadarModel {
    /// Scan period, ns.
    pub period_ns: i64,
    /// Phase of the scans against the common time base, ns.
    pub phase_ns: i64,
    /// Maximum range, m.
    pub max_range_m: f64,
    /// Half opening angle of the field of view, degrees.
    pub half_fov_deg: f64,
    /// Detection probability at zero range, broadside-free aspect.
    pub detection_prob: f64,
    /// Detection probability multiplier for a vehicle slower than 0.3 m/s (Doppler radars
    /// lose stationary objects).
    pub stationary_factor: f64,
    /// Detection probability multiplier for a vehicle moving away from the radar (a traffic
    /// radar aimed at approaching traffic sees the rear of receding vehicles poorly).
    pub receding_factor: f64,
    /// Detection probability multiplier when the line of sight is blocked by a nearer vehicle.
    pub occluded_factor: f64,
    /// Standard deviation of the position noise per axis, m.
    pub sigma_m: f64,
    /// Degrees of freedom of the Student-t position noise (heavier tails than Gaussian; > 4).
    pub noise_dof: u32,
    /// Speed noise, m/s.
    pub speed_sigma_mps: f64,
    /// Heading noise, degrees.
    pub heading_sigma_deg: f64,
    /// Mean false objects per scan (Poisson), uniform in the field of view.
    pub clutter_per_scan: f64,
    /// Where the radar reports a vehicle: `"near_face"` (the face toward the radar, half the
    /// vehicle's length from its centre) or `"centre"` (the box centre). Written to the dataset
    /// as the radar's declaration.
    pub reports: Reports,
    /// Delivery of each scan to the roadside unit (`[radar.delivery]`: the radar's processing
    /// and link delay, loss); by default none.
    #[serde(skip_serializing_if = "DeliveryModel::is_none")]
    pub delivery: DeliveryModel,
}

impl Default for RadarModel {
    fn default() -> Self {
        Self {
            period_ns: 100_000_000,
            phase_ns: 40_000_000,
            max_range_m: 180.0,
            half_fov_deg: 40.0,
            detection_prob: 0.6,
            stationary_factor: 0.05,
            receding_factor: 0.15,
            occluded_factor: 0.1,
            sigma_m: 1.3,
            noise_dof: 5,
            speed_sigma_mps: 0.3,
            heading_sigma_deg: 4.0,
            clutter_per_scan: 0.6,
            reports: Reports::NearFace,
            delivery: DeliveryModel::default(),
        }
    }
}

/// The CV LiDAR (Velodyne VLP-32C in the paper) with a PointPillars-like detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LidarModel {
    /// Frame period, ns.
    pub period_ns: i64,
    /// Phase of the frames against the common time base, ns (frames at `phase + k·period`). The
    /// default 0 is out of phase with the radar's default 40 ms.
    #[serde(skip_serializing_if = "is_zero")]
    pub phase_ns: i64,
    /// Maximum detection range, m.
    pub max_range_m: f64,
    /// Detection probability of an unoccluded vehicle at zero range; it falls as (r/max)⁴.
    pub detection_prob: f64,
    /// Detection probability multiplier when the line of sight is blocked.
    pub occluded_factor: f64,
    /// Standard deviation of the position noise per axis, m.
    pub sigma_m: f64,
    /// The detected box centre lies this far toward the sensor along the line of sight, m (the
    /// detector sees only the near faces of a vehicle).
    pub centre_bias_m: f64,
    /// Yaw noise, rad.
    pub yaw_sigma_rad: f64,
    /// Mean false positives per frame (Poisson) within `false_positive_range_m`.
    pub false_positives_per_frame: f64,
    /// Range of the false positives, m.
    pub false_positive_range_m: f64,
    /// Fraction of false positives whose confidence is below 0.2.
    pub false_positive_low_conf_fraction: f64,
    /// Delivery of each frame to the roadside unit over V2X (`[lidar.delivery]`: delay with
    /// jitter, loss); by default none.
    #[serde(skip_serializing_if = "DeliveryModel::is_none")]
    pub delivery: DeliveryModel,
}

impl Default for LidarModel {
    fn default() -> Self {
        Self {
            period_ns: 100_000_000,
            phase_ns: 0,
            max_range_m: 70.0,
            detection_prob: 0.97,
            occluded_factor: 0.05,
            sigma_m: 0.55,
            centre_bias_m: 0.55,
            yaw_sigma_rad: 0.05,
            false_positives_per_frame: 1.5,
            false_positive_range_m: 40.0,
            false_positive_low_conf_fraction: 0.85,
            delivery: DeliveryModel::default(),
        }
    }
}

fn is_zero(v: &i64) -> bool {
    *v == 0
}

/// How a sensor's frames reach the roadside unit: each frame is lost with probability
/// `loss_prob`, else delayed by a draw of `delay_ms`. The link is FIFO: a frame never arrives
/// before the one taken before it (`arrival_i = max(stamp_i + delay_i, arrival_{i−1})`, a
/// delayed frame holds back the ones behind it). The default is no delay and no loss; a sensor
/// with the default draws nothing, so its dataset is the one without delivery modelling.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DeliveryModel {
    /// The delay from a frame's stamp to its arrival, ms (`delay_ms = { mean, jitter, shape,
    /// min, max }`).
    pub delay_ms: DelayMs,
    /// Probability that a frame is lost on the way, in [0, 1).
    pub loss_prob: f64,
}

/// A delay distribution, every value in ms: `mean + jitter · z`, `z` standard normal (`shape =
/// "normal"`: `jitter` is the standard deviation) or uniform in [−1, 1] (`"uniform"`: `jitter`
/// is the half-width), clamped to `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DelayMs {
    /// Mean before clamping, ms.
    pub mean: f64,
    /// Standard deviation (normal) or half-width (uniform), ms.
    pub jitter: f64,
    /// The jitter's shape.
    pub shape: JitterShape,
    /// Smallest delay, ms.
    pub min: f64,
    /// Largest delay, ms; absent = unbounded.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
}

impl Default for DelayMs {
    fn default() -> Self {
        Self {
            mean: 0.0,
            jitter: 0.0,
            shape: JitterShape::Normal,
            min: 0.0,
            max: None,
        }
    }
}

/// The shape of a delay's jitter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JitterShape {
    /// Gaussian: `jitter` is the standard deviation.
    #[default]
    Normal,
    /// Uniform: `jitter` is the half-width.
    Uniform,
}

impl DeliveryModel {
    /// The `roadfuse sim --v2x-delay-ms MEAN` model: normal jitter with a standard deviation of a
    /// quarter of the mean, clamped to [mean/2, 2·mean], and 1 % loss (`loss_prob`).
    pub fn v2x(mean_ms: f64, loss_prob: f64) -> Self {
        Self {
            delay_ms: DelayMs {
                mean: mean_ms,
                jitter: 0.25 * mean_ms,
                shape: JitterShape::Normal,
                min: 0.5 * mean_ms,
                max: Some(2.0 * mean_ms),
            },
            loss_prob,
        }
    }

    /// The loss probability of [`DeliveryModel::v2x`] unless told otherwise.
    pub const V2X_LOSS_PROB: f64 = 0.01;

    /// Whether frames are delivered at their stamps and never lost (nothing to draw).
    pub fn is_none(&self) -> bool {
        let d = &self.delay_ms;
        d.mean == 0.0 && d.jitter == 0.0 && d.min <= 0.0 && self.loss_prob == 0.0
    }

    /// A frame's delay, ns, from a standard draw `z` (normal or uniform in [−1, 1], as the
    /// shape says): `mean + jitter · z` clamped to `[min, max]`, rounded to the ns.
    pub fn delay_ns(&self, z: f64) -> i64 {
        let d = &self.delay_ms;
        let ms = (d.mean + d.jitter * z)
            .max(d.min)
            .min(d.max.unwrap_or(f64::INFINITY));
        (ms * 1e6).round() as i64
    }

    /// The model's problems, each as `<prefix>.key: message`.
    fn validate(&self, prefix: &str, p: &mut Vec<String>) {
        let d = &self.delay_ms;
        for (key, v) in [("mean", d.mean), ("jitter", d.jitter), ("min", d.min)] {
            if !(v.is_finite() && v >= 0.0) {
                p.push(format!(
                    "{prefix}.delay_ms.{key}: must be finite and ≥ 0, got {v}"
                ));
            }
        }
        if let Some(max) = d.max
            && !(max.is_finite() && max >= d.min)
        {
            p.push(format!(
                "{prefix}.delay_ms.max: must be finite and ≥ min ({}), got {max}",
                d.min
            ));
        }
        if !(0.0..1.0).contains(&self.loss_prob) {
            p.push(format!(
                "{prefix}.loss_prob: must be in [0, 1), got {}",
                self.loss_prob
            ));
        }
    }
}

/// GNSS/INS units on the CV and the target (Novatel PwrPak7D-E2 in the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GnssModel {
    /// Sample period, ns (50 Hz).
    pub period_ns: i64,
    /// Horizontal position noise per axis, m.
    pub sigma_m: f64,
    /// Heading noise, degrees.
    pub heading_sigma_deg: f64,
    /// Velocity noise per axis, m/s.
    pub velocity_sigma_mps: f64,
}

impl Default for GnssModel {
    fn default() -> Self {
        Self {
            period_ns: 20_000_000,
            sigma_m: 0.02,
            heading_sigma_deg: 0.1,
            velocity_sigma_mps: 0.02,
        }
    }
}

impl SimConfig {
    /// Parses a TOML override file (missing keys keep their defaults) and validates it.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, String> {
        let cfg: Self = toml::from_str(text).map_err(|e| format!("{origin}: {e}"))?;
        cfg.validate().map_err(|problems| {
            format!(
                "{origin}: {} problem(s):\n  - {}",
                problems.len(),
                problems.join("\n  - ")
            )
        })?;
        Ok(cfg)
    }

    /// Every problem at once, as `key: message`.
    pub fn validate(&self) -> Result<(), Vec<String>> {
        let mut p = Vec::new();
        let mut pos = |key: &str, v: f64| {
            if !(v.is_finite() && v > 0.0) {
                p.push(format!("{key}: must be > 0, got {v}"));
            }
        };
        pos("signal.approach_green_s", self.signal.approach_green_s);
        pos("signal.departure_green_s", self.signal.departure_green_s);
        pos("traffic.desired_speed_mps", self.traffic.desired_speed_mps);
        pos("traffic.max_accel_mps2", self.traffic.max_accel_mps2);
        pos(
            "traffic.comfort_decel_mps2",
            self.traffic.comfort_decel_mps2,
        );
        pos("traffic.time_headway_s", self.traffic.time_headway_s);
        pos("radar.max_range_m", self.radar.max_range_m);
        pos("radar.sigma_m", self.radar.sigma_m);
        pos("lidar.max_range_m", self.lidar.max_range_m);
        pos("lidar.sigma_m", self.lidar.sigma_m);
        pos("gnss.sigma_m", self.gnss.sigma_m);
        pos("route.following_gap_m", self.route.following_gap_m);
        if !(self.lidar.centre_bias_m.is_finite()
            && (0.0..=5.0).contains(&self.lidar.centre_bias_m))
        {
            p.push(format!(
                "lidar.centre_bias_m: must be in [0, 5] m, got {}",
                self.lidar.centre_bias_m
            ));
        }
        for (key, v) in [
            ("radar.period_ns", self.radar.period_ns),
            ("lidar.period_ns", self.lidar.period_ns),
            ("gnss.period_ns", self.gnss.period_ns),
        ] {
            if v <= 0 || v % super::STEP_NS != 0 {
                p.push(format!(
                    "{key}: must be a positive multiple of {} ns, got {v}",
                    super::STEP_NS
                ));
            }
        }
        for (key, v) in [
            ("radar.phase_ns", self.radar.phase_ns),
            ("lidar.phase_ns", self.lidar.phase_ns),
        ] {
            if v < 0 || v % super::STEP_NS != 0 {
                p.push(format!(
                    "{key}: must be a non-negative multiple of {} ns, got {v}",
                    super::STEP_NS
                ));
            }
        }
        self.radar.delivery.validate("radar.delivery", &mut p);
        self.lidar.delivery.validate("lidar.delivery", &mut p);
        for (key, v) in [
            ("radar.detection_prob", self.radar.detection_prob),
            ("radar.stationary_factor", self.radar.stationary_factor),
            ("radar.receding_factor", self.radar.receding_factor),
            ("radar.occluded_factor", self.radar.occluded_factor),
            ("lidar.detection_prob", self.lidar.detection_prob),
            ("lidar.occluded_factor", self.lidar.occluded_factor),
            (
                "lidar.false_positive_low_conf_fraction",
                self.lidar.false_positive_low_conf_fraction,
            ),
            ("route.arrive_on_red_prob", self.route.arrive_on_red_prob),
        ] {
            if !(0.0..=1.0).contains(&v) {
                p.push(format!("{key}: must be in [0, 1], got {v}"));
            }
        }
        if self.radar.noise_dof <= 4 {
            p.push(format!(
                "radar.noise_dof: must be > 4 so the noise has a finite kurtosis, got {}",
                self.radar.noise_dof
            ));
        }
        if self.route.departure_lane >= self.site.departure_lanes_y_m.len() {
            p.push(format!(
                "route.departure_lane: {} but there are {} departure lanes",
                self.route.departure_lane,
                self.site.departure_lanes_y_m.len()
            ));
        }
        if self.route.approach_lane >= self.site.approach_lanes_y_m.len() {
            p.push(format!(
                "route.approach_lane: {} but there are {} approach lanes",
                self.route.approach_lane,
                self.site.approach_lanes_y_m.len()
            ));
        }
        if self.site.approach_entry_x_m >= self.site.stop_line_x_m {
            p.push("site.approach_entry_x_m: must be west of (less than) stop_line_x_m".into());
        }
        if let Some(r2) = &self.second_radar {
            r2.validate(&mut p);
        }
        if p.is_empty() { Ok(()) } else { Err(p) }
    }
}

impl RadarModel {
    /// The model's problems, each as `<prefix>.key: message`.
    fn validate(&self, prefix: &str, p: &mut Vec<String>) {
        for (key, v) in [("max_range_m", self.max_range_m), ("sigma_m", self.sigma_m)] {
            if !(v.is_finite() && v > 0.0) {
                p.push(format!("{prefix}.{key}: must be > 0, got {v}"));
            }
        }
        if self.period_ns <= 0 || self.period_ns % super::STEP_NS != 0 {
            p.push(format!(
                "{prefix}.period_ns: must be a positive multiple of {} ns, got {}",
                super::STEP_NS,
                self.period_ns
            ));
        }
        if self.phase_ns < 0 || self.phase_ns % super::STEP_NS != 0 {
            p.push(format!(
                "{prefix}.phase_ns: must be a non-negative multiple of {} ns, got {}",
                super::STEP_NS,
                self.phase_ns
            ));
        }
        for (key, v) in [
            ("detection_prob", self.detection_prob),
            ("stationary_factor", self.stationary_factor),
            ("receding_factor", self.receding_factor),
            ("occluded_factor", self.occluded_factor),
        ] {
            if !(0.0..=1.0).contains(&v) {
                p.push(format!("{prefix}.{key}: must be in [0, 1], got {v}"));
            }
        }
        if self.noise_dof <= 4 {
            p.push(format!(
                "{prefix}.noise_dof: must be > 4 so the noise has a finite kurtosis, got {}",
                self.noise_dof
            ));
        }
        self.delivery.validate(&format!("{prefix}.delivery"), p);
    }
}

impl SecondRadarConfig {
    /// The second radar's problems, each as `second_radar.key: message`.
    fn validate(&self, p: &mut Vec<String>) {
        if !crate::manifest::is_usable_name(&self.name)
            || self.name == crate::manifest::DEFAULT_RADAR
        {
            p.push(format!(
                "second_radar.name: must use only [A-Za-z0-9_-] and differ from \"radar\" (the \
                 first radar), got {:?}",
                self.name
            ));
        }
        for (key, v) in [("east_m", self.east_m), ("north_m", self.north_m)] {
            if !v.is_finite() {
                p.push(format!("second_radar.{key}: must be finite, got {v}"));
            }
        }
        if !(self.boresight_deg.is_finite() && (0.0..360.0).contains(&self.boresight_deg)) {
            p.push(format!(
                "second_radar.boresight_deg: must be in [0, 360), got {}",
                self.boresight_deg
            ));
        }
        self.model.validate("second_radar.model", p);
        let t = &self.true_calibration;
        if ![t.dx_m, t.dy_m, t.yaw_rad].iter().all(|v| v.is_finite()) {
            p.push(
                "second_radar.true_calibration: dx_m, dy_m and yaw_rad must be finite".to_owned(),
            );
        }
    }
}
