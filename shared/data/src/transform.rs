//! Sensor frames → the radar-centric ENU frame (paper, Methods, "Data Preprocessing" and
//! "Temporal and Spatial Calibration"): the connected vehicle's body frame (x forward, y left)
//! placed in ENU with a planar pose, a pose track interpolated in time (e.g. 50 Hz GNSS converted
//! to ENU), and the radar calibration θ = (Δx, Δy, ψ, Δt).
//!
//! All angles are ENU yaw in radians (0 = east, counter-clockwise), wrapped to (−π, π] on output.

use roadfuse_fusion::motion::wrap_angle;

/// A planar pose in the radar ENU frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// Time on the common time base, nanoseconds.
    pub t_ns: i64,
    /// East position, metres.
    pub east_m: f64,
    /// North position, metres.
    pub north_m: f64,
    /// ENU yaw of the body x (forward) axis, radians.
    pub yaw_rad: f64,
}

/// Rotates `(x, y)` counter-clockwise by `yaw_rad`.
fn rotate(yaw_rad: f64, x: f64, y: f64) -> (f64, f64) {
    let (s, c) = yaw_rad.sin_cos();
    (c * x - s * y, s * x + c * y)
}

/// CV body (x forward, y left) → ENU `(east_m, north_m)` with the pose.
pub fn body_to_enu(pose: &Pose2, x_fwd_m: f64, y_left_m: f64) -> (f64, f64) {
    let (de, dn) = rotate(pose.yaw_rad, x_fwd_m, y_left_m);
    (pose.east_m + de, pose.north_m + dn)
}

/// ENU → CV body `(x_fwd_m, y_left_m)` with the pose; the inverse of [`body_to_enu`] (used by
/// the simulator).
pub fn enu_to_body(pose: &Pose2, east_m: f64, north_m: f64) -> (f64, f64) {
    rotate(-pose.yaw_rad, east_m - pose.east_m, north_m - pose.north_m)
}

/// Why a [`PoseTrack`] could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TransformError {
    /// The track has no poses.
    #[error("pose track is empty")]
    Empty,
    /// `poses[index].t_ns` is not strictly greater than `poses[index - 1].t_ns`.
    #[error("pose track not strictly increasing in t_ns at index {index}")]
    NotSorted {
        /// Index of the first pose whose time does not increase.
        index: usize,
    },
    /// `poses[index]` has a non-finite position or yaw.
    #[error("pose track has a non-finite position or yaw at index {index}")]
    NonFinite {
        /// Index of the offending pose.
        index: usize,
    },
}

/// Pose track sorted by `t_ns` (e.g. 50 Hz GNSS converted to ENU), interpolated at any time.
#[derive(Debug, Clone)]
pub struct PoseTrack {
    /// Non-empty, strictly increasing in `t_ns`, all finite.
    poses: Vec<Pose2>,
}

impl PoseTrack {
    /// Builds a track; refuses an empty track, times that are not strictly increasing, and
    /// non-finite positions or yaws.
    pub fn new(poses: Vec<Pose2>) -> Result<Self, TransformError> {
        if poses.is_empty() {
            return Err(TransformError::Empty);
        }
        for (index, p) in poses.iter().enumerate() {
            if !(p.east_m.is_finite() && p.north_m.is_finite() && p.yaw_rad.is_finite()) {
                return Err(TransformError::NonFinite { index });
            }
            if index > 0 && poses[index - 1].t_ns >= p.t_ns {
                return Err(TransformError::NotSorted { index });
            }
        }
        Ok(Self { poses })
    }

    /// The poses, strictly increasing in `t_ns`.
    pub fn poses(&self) -> &[Pose2] {
        &self.poses
    }

    /// The pose at `t_ns`: linear interpolation of position; heading interpolated on the circle
    /// (shortest arc) and wrapped to (−π, π]. `None` outside `[first, last]` time, or when the
    /// bracketing samples are more than `max_gap_ns` apart. A time equal to a sample's returns
    /// that sample (yaw wrapped) whatever the gaps. O(log n).
    pub fn at(&self, t_ns: i64, max_gap_ns: i64) -> Option<Pose2> {
        let first = self.poses.first()?;
        let last = self.poses.last()?;
        if t_ns < first.t_ns || t_ns > last.t_ns {
            return None;
        }
        // First index whose time is > t_ns; ≥ 1 because poses[0].t_ns ≤ t_ns.
        let hi = self.poses.partition_point(|p| p.t_ns <= t_ns);
        let a = self.poses.get(hi.checked_sub(1)?)?;
        if a.t_ns == t_ns {
            return Some(Pose2 {
                yaw_rad: wrap_angle(a.yaw_rad),
                ..*a
            });
        }
        let b = self.poses.get(hi)?;
        // i128: the difference of two i64 times cannot overflow.
        let gap_ns = i128::from(b.t_ns) - i128::from(a.t_ns);
        if gap_ns > i128::from(max_gap_ns) {
            return None;
        }
        let s = (i128::from(t_ns) - i128::from(a.t_ns)) as f64 / gap_ns as f64;
        let dyaw_rad = wrap_angle(b.yaw_rad - a.yaw_rad);
        Some(Pose2 {
            t_ns,
            east_m: a.east_m + s * (b.east_m - a.east_m),
            north_m: a.north_m + s * (b.north_m - a.north_m),
            yaw_rad: wrap_angle(a.yaw_rad + s * dyaw_rad),
        })
    }
}

/// The radar calibration θ = (Δx, Δy, ψ, Δt) of the paper (eq. calibration_parameter_vector),
/// applied to a radar object in the radar ENU frame as `p_cal = Rot(yaw_rad) · p + (dx_m, dy_m)`,
/// `t_cal = t_radar + dt_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadarCalibration {
    /// East translation Δx, metres.
    pub dx_m: f64,
    /// North translation Δy, metres.
    pub dy_m: f64,
    /// Rotation ψ (counter-clockwise), radians.
    pub yaw_rad: f64,
    /// Time offset Δt added to radar timestamps, nanoseconds.
    pub dt_ns: i64,
}

impl RadarCalibration {
    /// Calibrates a radar object: `(t_cal_ns, east_m, north_m)`. The time saturates at the `i64`
    /// range instead of overflowing.
    pub fn apply(&self, t_radar_ns: i64, east_m: f64, north_m: f64) -> (i64, f64, f64) {
        let (e, n) = rotate(self.yaw_rad, east_m, north_m);
        (
            t_radar_ns.saturating_add(self.dt_ns),
            e + self.dx_m,
            n + self.dy_m,
        )
    }

    /// Calibrates a radar heading: `yaw + yaw_rad`, wrapped to (−π, π].
    pub fn apply_heading(&self, yaw_rad: f64) -> f64 {
        wrap_angle(yaw_rad + self.yaw_rad)
    }

    /// The inverse of [`apply`](Self::apply): from the true position and common-base time to what
    /// an uncalibrated radar reports, `(t_radar_ns, east_m, north_m)` (the simulator uses it).
    /// The time saturates at the `i64` range instead of overflowing.
    pub fn invert(&self, t_ns: i64, east_m: f64, north_m: f64) -> (i64, f64, f64) {
        let (e, n) = rotate(-self.yaw_rad, east_m - self.dx_m, north_m - self.dy_m);
        (t_ns.saturating_sub(self.dt_ns), e, n)
    }
}

/// The one-radar view of a calibration file: θ of the radar named `radar`
/// ([`crate::manifest::DEFAULT_RADAR`]).
///
/// Transitional: [`CalibrationSet`] is the file with a θ per radar. [`CalibrationFile::from_toml`]
/// reads both shapes (see [`CalibrationSet`]) and refuses a file without a θ for `radar`;
/// [`CalibrationFile::to_toml`] writes the one-radar `[radar]` table, which every version reads.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// θ of the radar.
    pub radar: RadarCalibration,
}

impl CalibrationFile {
    /// Parses a calibration file of either shape and takes the θ of the radar named `radar`;
    /// `origin` names the file in the error.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, String> {
        let set = CalibrationSet::from_toml(text, origin)?;
        let name = crate::manifest::DEFAULT_RADAR;
        set.theta_of(name)
            .map(|radar| Self { radar })
            .ok_or_else(|| {
                format!(
                    "{origin}: no θ for radar {name:?} (the file has: {})",
                    set.names().collect::<Vec<_>>().join(", ")
                )
            })
    }

    /// The file's text (the one-radar `[radar]` table), with a comment line first.
    pub fn to_toml(&self, comment: &str) -> String {
        CalibrationSet::from_iter([(crate::manifest::DEFAULT_RADAR.to_owned(), self.radar)])
            .to_toml(comment)
    }
}

/// `calibration.toml` as a whole: a θ per radar, by radar name. `roadfuse calibrate` writes it;
/// the radar driver reads the θ of the radar it publishes; the simulator writes every simulated
/// radar's true θ to `truth/calibration.toml`.
///
/// Two shapes, told apart by their key:
/// - one radar: a `[radar]` table holding θ, the θ of the radar named `radar` (the only shape
///   before several radars; still written whenever the set is exactly that one radar, so older
///   readers keep reading it);
/// - any radars: one `[radars.<name>]` table per radar, e.g. `[radars.radar2]`.
///
/// A file with both `radar` and `radars`, with neither, with an unknown key or a non-finite θ
/// is refused. Names are made of `[A-Za-z0-9_-]`, like the dataset's radar names.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CalibrationSet {
    radars: std::collections::BTreeMap<String, RadarCalibration>,
}

/// Both shapes as serde sees them.
#[derive(Debug, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationToml {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    radar: Option<RadarCalibration>,
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    radars: std::collections::BTreeMap<String, RadarCalibration>,
}

impl FromIterator<(String, RadarCalibration)> for CalibrationSet {
    fn from_iter<I: IntoIterator<Item = (String, RadarCalibration)>>(iter: I) -> Self {
        Self {
            radars: iter.into_iter().collect(),
        }
    }
}

impl CalibrationSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Parses a calibration file of either shape; `origin` names it in the error, which lists
    /// every problem (each naming its key) at once.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, String> {
        let raw: CalibrationToml =
            toml::from_str(text).map_err(|e| format!("{origin}: {}", e.to_string().trim_end()))?;
        let mut problems = Vec::new();
        let radars = match (raw.radar, raw.radars.is_empty()) {
            (Some(_), false) => {
                problems.push(
                    "radar, radars: a file holds either one [radar] table (the radar named \
                     \"radar\") or [radars.<name>] tables, not both"
                        .to_owned(),
                );
                raw.radars
            }
            (None, true) => {
                problems.push(
                    "radars: no θ in the file (expected a [radar] table or [radars.<name>] tables)"
                        .to_owned(),
                );
                raw.radars
            }
            (Some(theta), true) => {
                if !finite(&theta) {
                    problems.push("radar: dx_m, dy_m and yaw_rad must be finite".to_owned());
                }
                std::iter::once((crate::manifest::DEFAULT_RADAR.to_owned(), theta)).collect()
            }
            (None, false) => raw.radars,
        };
        for (name, theta) in &radars {
            if !crate::manifest::is_usable_name(name) {
                problems.push(format!(
                    "radars.{name:?}: a radar name is non-empty and uses only [A-Za-z0-9_-]"
                ));
            }
            if !finite(theta) {
                problems.push(format!(
                    "radars.{name}: dx_m, dy_m and yaw_rad must be finite"
                ));
            }
        }
        if problems.is_empty() {
            Ok(Self { radars })
        } else {
            Err(format!("{origin}: {}", problems.join("; ")))
        }
    }

    /// θ of radar `name`, if the set has one.
    pub fn theta_of(&self, name: &str) -> Option<RadarCalibration> {
        self.radars.get(name).copied()
    }

    /// Sets θ of radar `name` (replacing any).
    pub fn insert(&mut self, name: &str, theta: RadarCalibration) {
        self.radars.insert(name.to_owned(), theta);
    }

    /// The radar names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.radars.keys().map(String::as_str)
    }

    /// Every `(name, θ)`, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, RadarCalibration)> {
        self.radars.iter().map(|(n, t)| (n.as_str(), *t))
    }

    /// How many radars the set holds.
    pub fn len(&self) -> usize {
        self.radars.len()
    }

    /// Whether the set holds no θ.
    pub fn is_empty(&self) -> bool {
        self.radars.is_empty()
    }

    /// The file's text with a comment line first: the one-radar `[radar]` table when the set is
    /// exactly the radar named `radar`, else one `[radars.<name>]` table per radar.
    pub fn to_toml(&self, comment: &str) -> String {
        let name = crate::manifest::DEFAULT_RADAR;
        let raw = match (self.radars.len(), self.radars.get(name)) {
            (1, Some(theta)) => CalibrationToml {
                radar: Some(*theta),
                radars: Default::default(),
            },
            _ => CalibrationToml {
                radar: None,
                radars: self.radars.clone(),
            },
        };
        // Numbers and tables only: serialisation cannot fail; should it ever, the body is empty
        // and `from_toml` refuses the file for holding no θ.
        let body = toml::to_string(&raw).unwrap_or_default();
        format!("# {comment}\n{body}")
    }
}

/// Whether θ's floating-point parts are finite.
fn finite(t: &RadarCalibration) -> bool {
    [t.dx_m, t.dy_m, t.yaw_rad].iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{FRAC_PI_2, PI};
    use proptest::prelude::*;

    const EPS: f64 = 1e-9;

    fn pose(t_ns: i64, east_m: f64, north_m: f64, yaw_rad: f64) -> Pose2 {
        Pose2 {
            t_ns,
            east_m,
            north_m,
            yaw_rad,
        }
    }

    fn close2(got: (f64, f64), want: (f64, f64), tol: f64) -> bool {
        (got.0 - want.0).abs() < tol && (got.1 - want.1).abs() < tol
    }

    #[test]
    fn body_to_enu_yaw_zero() {
        // Facing east: forward is +east, left is +north.
        let p = pose(0, 10.0, 20.0, 0.0);
        assert!(close2(body_to_enu(&p, 3.0, 4.0), (13.0, 24.0), EPS));
    }

    #[test]
    fn body_to_enu_yaw_half_pi() {
        // Facing north: forward is +north, left is −east (west).
        let p = pose(0, 10.0, 20.0, FRAC_PI_2);
        assert!(close2(body_to_enu(&p, 3.0, 4.0), (6.0, 23.0), EPS));
    }

    #[test]
    fn body_to_enu_yaw_thirty_deg() {
        // cos 30° = √3/2, sin 30° = 1/2: forward 2 m → (√3, 1); left 2 m → (−1, √3).
        let p = pose(0, -5.0, 1.0, 30.0_f64.to_radians());
        let r3 = 3.0_f64.sqrt();
        assert!(close2(body_to_enu(&p, 2.0, 0.0), (-5.0 + r3, 2.0), EPS));
        assert!(close2(body_to_enu(&p, 0.0, 2.0), (-6.0, 1.0 + r3), EPS));
        assert!(close2(
            body_to_enu(&p, 2.0, 2.0),
            (-6.0 + r3, 2.0 + r3),
            EPS
        ));
    }

    #[test]
    fn enu_to_body_hand_case_and_round_trip() {
        let p = pose(0, 10.0, 20.0, FRAC_PI_2);
        assert!(close2(enu_to_body(&p, 6.0, 23.0), (3.0, 4.0), EPS));
        for yaw in [-3.0, -1.0, 0.0, 0.5, 2.5, PI] {
            let p = pose(0, 123.4, -56.7, yaw);
            for (x, y) in [(0.0, 0.0), (12.5, -3.25), (-40.0, 7.0)] {
                let (e, n) = body_to_enu(&p, x, y);
                assert!(close2(enu_to_body(&p, e, n), (x, y), EPS));
            }
        }
    }

    fn track() -> PoseTrack {
        let poses = vec![
            pose(1_000, 0.0, 0.0, 0.0),
            pose(21_000, 2.0, -4.0, 0.4),
            pose(41_000, 2.0, -4.0, 179.0_f64.to_radians()),
            pose(61_000, 4.0, 0.0, -179.0_f64.to_radians()),
            pose(1_000_000, 100.0, 100.0, 0.0),
        ];
        match PoseTrack::new(poses) {
            Ok(t) => t,
            Err(e) => panic!("valid track refused: {e}"),
        }
    }

    #[test]
    fn interpolates_at_midpoints() {
        let t = track();
        let Some(p) = t.at(11_000, 20_000) else {
            panic!("midpoint not interpolated")
        };
        assert_eq!(p.t_ns, 11_000);
        assert!(close2((p.east_m, p.north_m), (1.0, -2.0), EPS));
        assert!((p.yaw_rad - 0.2).abs() < EPS);
        // A quarter of the way: 0.25 · (2, −4) and 0.25 · 0.4.
        let Some(q) = t.at(6_000, 20_000) else {
            panic!("quarter point not interpolated")
        };
        assert!(close2((q.east_m, q.north_m), (0.5, -1.0), EPS));
        assert!((q.yaw_rad - 0.1).abs() < EPS);
    }

    #[test]
    fn exact_sample_times_return_the_sample() {
        let t = track();
        for s in t.poses() {
            assert_eq!(t.at(s.t_ns, 0), Some(*s));
        }
    }

    #[test]
    fn heading_interpolates_across_the_seam() {
        let t = track();
        // 179° → −179° (ENU degrees) through 180°, not through 0°.
        let Some(mid) = t.at(51_000, 20_000) else {
            panic!("seam midpoint not interpolated")
        };
        assert!((mid.yaw_rad.abs() - PI).abs() < 1e-9, "{}", mid.yaw_rad);
        assert!(close2((mid.east_m, mid.north_m), (3.0, -2.0), EPS));
        // A quarter of the way is 179.5°, three quarters is −179.5°.
        let q1 = t.at(46_000, 20_000).map(|p| p.yaw_rad.to_degrees());
        let q3 = t.at(56_000, 20_000).map(|p| p.yaw_rad.to_degrees());
        assert!(q1.is_some_and(|d| (d - 179.5).abs() < 1e-9), "{q1:?}");
        assert!(q3.is_some_and(|d| (d + 179.5).abs() < 1e-9), "{q3:?}");
    }

    #[test]
    fn outside_the_track_is_none() {
        let t = track();
        assert_eq!(t.at(999, i64::MAX), None);
        assert_eq!(t.at(1_000_001, i64::MAX), None);
        assert_eq!(t.at(i64::MIN, i64::MAX), None);
        assert_eq!(t.at(i64::MAX, i64::MAX), None);
    }

    #[test]
    fn gap_is_none() {
        let t = track();
        // The last two samples are 939 µs apart.
        assert_eq!(t.at(500_000, 20_000), None);
        assert!(t.at(500_000, 939_000).is_some());
        assert_eq!(t.at(500_000, 938_999), None);
        // Exact gap equal to the limit is accepted.
        assert!(t.at(11_000, 20_000).is_some());
        assert_eq!(t.at(11_000, 19_999), None);
    }

    #[test]
    fn single_pose_track() {
        let Ok(t) = PoseTrack::new(vec![pose(5, 1.0, 2.0, 3.0)]) else {
            panic!("single pose refused")
        };
        assert_eq!(t.at(5, 0), Some(pose(5, 1.0, 2.0, 3.0)));
        assert_eq!(t.at(4, 100), None);
        assert_eq!(t.at(6, 100), None);
    }

    #[test]
    fn refuses_bad_tracks() {
        assert_eq!(PoseTrack::new(vec![]).err(), Some(TransformError::Empty));
        let unsorted = vec![
            pose(0, 0.0, 0.0, 0.0),
            pose(10, 0.0, 0.0, 0.0),
            pose(20, 0.0, 0.0, 0.0),
            pose(15, 0.0, 0.0, 0.0),
        ];
        let err = PoseTrack::new(unsorted).err();
        assert_eq!(err, Some(TransformError::NotSorted { index: 3 }));
        assert!(err.is_some_and(|e| e.to_string().contains("index 3")));
        let duplicate = vec![pose(0, 0.0, 0.0, 0.0), pose(0, 1.0, 0.0, 0.0)];
        assert_eq!(
            PoseTrack::new(duplicate).err(),
            Some(TransformError::NotSorted { index: 1 })
        );
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let poses = vec![
                pose(0, 0.0, 0.0, 0.0),
                pose(1, 0.0, 0.0, 0.0),
                pose(2, 0.0, bad, 0.0),
            ];
            assert_eq!(
                PoseTrack::new(poses).err(),
                Some(TransformError::NonFinite { index: 2 })
            );
            let poses = vec![pose(0, bad, 0.0, 0.0)];
            assert_eq!(
                PoseTrack::new(poses).err(),
                Some(TransformError::NonFinite { index: 0 })
            );
            let poses = vec![pose(0, 0.0, 0.0, 0.0), pose(1, 0.0, 0.0, bad)];
            assert_eq!(
                PoseTrack::new(poses).err(),
                Some(TransformError::NonFinite { index: 1 })
            );
        }
    }

    #[test]
    fn calibration_apply_hand_case() {
        // Rotate (10, 0) by 90° → (0, 10), then translate by (1, −2); time +250 ms.
        let cal = RadarCalibration {
            dx_m: 1.0,
            dy_m: -2.0,
            yaw_rad: FRAC_PI_2,
            dt_ns: 250_000_000,
        };
        let (t, e, n) = cal.apply(1_000_000_000, 10.0, 0.0);
        assert_eq!(t, 1_250_000_000);
        assert!(close2((e, n), (1.0, 8.0), EPS));
        let (_, e, n) = cal.apply(0, 3.0, 4.0);
        assert!(close2((e, n), (-3.0, 1.0), EPS));
        assert!((cal.apply_heading(0.25) - (0.25 + FRAC_PI_2)).abs() < EPS);
        // 3 rad + 90° wraps past π.
        assert!((cal.apply_heading(3.0) - (3.0 + FRAC_PI_2 - 2.0 * PI)).abs() < EPS);
        // Negative dt shifts time backwards.
        let back = RadarCalibration {
            dt_ns: -40,
            ..RadarCalibration::default()
        };
        assert_eq!(back.apply(100, 1.0, 2.0), (60, 1.0, 2.0));
    }

    #[test]
    fn default_calibration_is_identity() {
        let cal = RadarCalibration::default();
        assert_eq!(cal.apply(42, 1.5, -2.5), (42, 1.5, -2.5));
        assert_eq!(cal.invert(42, 1.5, -2.5), (42, 1.5, -2.5));
    }

    #[test]
    fn calibration_round_trip() {
        let cal = RadarCalibration {
            dx_m: -3.2,
            dy_m: 7.75,
            yaw_rad: -0.035,
            dt_ns: -12_345_678,
        };
        for (t, e, n) in [(0_i64, 0.0, 0.0), (1_700_000_000_000_000_000, 55.5, -12.25)] {
            let (tr, er, nr) = cal.invert(t, e, n);
            let (tc, ec, nc) = cal.apply(tr, er, nr);
            assert_eq!(tc, t);
            assert!(close2((ec, nc), (e, n), EPS));
            let (ta, ea, na) = cal.apply(t, e, n);
            let (ti, ei, ni) = cal.invert(ta, ea, na);
            assert_eq!(ti, t);
            assert!(close2((ei, ni), (e, n), EPS));
        }
        // Extreme times saturate instead of panicking.
        assert_eq!(cal.apply(i64::MIN, 0.0, 0.0).0, i64::MIN);
        assert_eq!(cal.invert(i64::MAX, 0.0, 0.0).0, i64::MAX);
    }

    #[test]
    fn calibration_toml_is_strict() {
        let cal: Result<RadarCalibration, _> =
            toml::from_str("dx_m = 1.0\ndy_m = -2.0\nyaw_rad = 0.01\ndt_ns = 150\n");
        assert_eq!(
            cal.ok(),
            Some(RadarCalibration {
                dx_m: 1.0,
                dy_m: -2.0,
                yaw_rad: 0.01,
                dt_ns: 150
            })
        );
        let unknown: Result<RadarCalibration, _> =
            toml::from_str("dx_m = 1.0\ndy_m = 0.0\nyaw_rad = 0.0\ndt_ns = 0\ndz_m = 1.0\n");
        assert!(unknown.is_err());
    }

    fn theta(dx_m: f64) -> RadarCalibration {
        RadarCalibration {
            dx_m,
            dy_m: -0.5,
            yaw_rad: 0.01,
            dt_ns: -20,
        }
    }

    #[test]
    fn old_one_radar_file_reads_as_the_radar_named_radar() {
        let text = "# written before several radars\n[radar]\ndx_m = 1.5\ndy_m = -0.5\n\
                    yaw_rad = 0.01\ndt_ns = -20\n";
        let set = CalibrationSet::from_toml(text, "c.toml").expect("old shape");
        assert_eq!(set.len(), 1);
        assert_eq!(set.theta_of("radar"), Some(theta(1.5)));
        assert_eq!(set.theta_of("radar2"), None);
        let one = CalibrationFile::from_toml(text, "c.toml").expect("old shape");
        assert_eq!(one.radar, theta(1.5));
        // Written back in the same shape, byte for byte apart from the comment.
        assert_eq!(set.to_toml("written before several radars"), text);
        assert_eq!(one.to_toml("written before several radars"), text);
    }

    #[test]
    fn a_theta_per_radar_round_trips() {
        let mut set = CalibrationSet::new();
        set.insert("radar", theta(1.0));
        set.insert("north-2", theta(-2.0));
        let text = set.to_toml("two radars");
        assert!(text.contains("[radars.radar]"), "{text}");
        assert!(text.contains("[radars.north-2]"), "{text}");
        assert!(!text.contains("\n[radar]"), "{text}");
        let back = CalibrationSet::from_toml(&text, "c.toml").expect("re-reads");
        assert_eq!(back, set);
        assert_eq!(back.names().collect::<Vec<_>>(), vec!["north-2", "radar"]);
        // The one-radar view takes the radar named `radar`.
        let one = CalibrationFile::from_toml(&text, "c.toml").expect("has radar");
        assert_eq!(one.radar, theta(1.0));
        // A set without `radar` is written as tables and refused by the one-radar view.
        let only = CalibrationSet::from_iter([("radar2".to_owned(), theta(3.0))]);
        let text = only.to_toml("one other radar");
        assert!(text.contains("[radars.radar2]"), "{text}");
        let err = CalibrationFile::from_toml(&text, "c.toml").expect_err("no radar");
        assert!(
            err.contains("no θ for radar \"radar\"") && err.contains("radar2"),
            "{err}"
        );
    }

    #[test]
    fn calibration_file_problems_are_named() {
        let t = "dx_m = 1.0\ndy_m = 0.0\nyaw_rad = 0.0\ndt_ns = 0\n";
        let both = format!("[radar]\n{t}[radars.radar2]\n{t}");
        let err = CalibrationSet::from_toml(&both, "c.toml").expect_err("both shapes");
        assert!(err.starts_with("c.toml: radar, radars:"), "{err}");
        let err = CalibrationSet::from_toml("# nothing\n", "c.toml").expect_err("empty");
        assert!(err.contains("radars: no θ"), "{err}");
        let nan = "[radars.a]\ndx_m = nan\ndy_m = 0.0\nyaw_rad = 0.0\ndt_ns = 0\n\
                   [radars.\"b c\"]\ndx_m = 0.0\ndy_m = 0.0\nyaw_rad = 0.0\ndt_ns = 0\n";
        let err = CalibrationSet::from_toml(nan, "c.toml").expect_err("bad");
        assert!(err.contains("radars.\"b c\": a radar name"), "{err}");
        assert!(
            err.contains("radars.a: dx_m, dy_m and yaw_rad must be finite"),
            "{err}"
        );
        let unknown = format!("[radar]\n{t}[lidar]\n{t}");
        let err = CalibrationSet::from_toml(&unknown, "c.toml").expect_err("unknown");
        assert!(err.contains("unknown field `lidar`"), "{err}");
        let unknown = format!("[radars.r]\n{t}dz_m = 1.0\n");
        let err = CalibrationSet::from_toml(&unknown, "c.toml").expect_err("unknown");
        assert!(err.contains("unknown field `dz_m`"), "{err}");
    }

    proptest! {
        #[test]
        fn prop_body_enu_round_trip(
            e0 in -1e4_f64..1e4, n0 in -1e4_f64..1e4, yaw in -10.0_f64..10.0,
            x in -200.0_f64..200.0, y in -200.0_f64..200.0,
        ) {
            let p = pose(0, e0, n0, yaw);
            let (e, n) = body_to_enu(&p, x, y);
            let (bx, by) = enu_to_body(&p, e, n);
            prop_assert!((bx - x).abs() < 1e-8 && (by - y).abs() < 1e-8);
        }

        #[test]
        fn prop_calibration_round_trip(
            dx in -50.0_f64..50.0, dy in -50.0_f64..50.0, psi in -PI..PI,
            dt in -1_000_000_000_i64..1_000_000_000, t in -1_000_000_000_000_i64..1_000_000_000_000,
            e in -500.0_f64..500.0, n in -500.0_f64..500.0,
        ) {
            let cal = RadarCalibration { dx_m: dx, dy_m: dy, yaw_rad: psi, dt_ns: dt };
            let (tr, er, nr) = cal.invert(t, e, n);
            let (tc, ec, nc) = cal.apply(tr, er, nr);
            prop_assert_eq!(tc, t);
            prop_assert!((ec - e).abs() < 1e-9 && (nc - n).abs() < 1e-9);
        }

        #[test]
        fn prop_interpolated_heading_stays_on_short_arc(
            ya in -PI..PI, yb in -PI..PI, frac in 0.0_f64..=1.0,
        ) {
            let Ok(t) = PoseTrack::new(vec![pose(0, 0.0, 0.0, ya), pose(1_000, 0.0, 0.0, yb)]) else {
                return Err(TestCaseError::fail("valid track refused"));
            };
            let tq = (frac * 1_000.0).round() as i64;
            let Some(p) = t.at(tq, 1_000) else {
                return Err(TestCaseError::fail("in-range query refused"));
            };
            // Distance along the circle from ya never exceeds the short arc |wrap(yb − ya)|.
            let arc = wrap_angle(yb - ya).abs();
            prop_assert!(wrap_angle(p.yaw_rad - ya).abs() <= arc + 1e-12);
            prop_assert!(p.yaw_rad > -PI && p.yaw_rad <= PI);
        }
    }
}
