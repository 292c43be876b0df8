//! The frame → message conversions of the viewer, as pure functions of their inputs: a
//! detection frame or a track frame to a Foxglove `SceneUpdate`, a track frame to the
//! `/tracks/state` JSON document, the 2σ covariance ellipse, the sensor poses to
//! `FrameTransforms`, the reference marker, and the sample stamp to a log time. Nothing here
//! reads a clock, a file or a socket, so each is unit-tested against values computed by hand.

use foxglove::messages::{
    ArrowPrimitive, Color, CubePrimitive, Duration, FrameTransform, FrameTransforms, KeyValuePair,
    LinePrimitive, Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion, SceneUpdate,
    SpherePrimitive, TextPrimitive, Timestamp, Vector3, line_primitive, scene_entity_deletion,
};
use roadfuse_wire::{Detection, DetectionFrame, TrackFrame, TrackState, TrackStatus};
use serde::Serialize;

/// The frame every entity is drawn in: the site ENU frame (x east, y north, metres), whose
/// origin is the site origin (the radar's position in the shipped configuration).
pub const SITE_FRAME: &str = "site";

/// Points of a covariance ellipse's line strip, the first repeated at the end to close it.
pub const ELLIPSE_POINTS: usize = 33;

/// Size of the box drawn for a track (length along the heading, width, height), m: a car.
pub const TRACK_BOX_M: [f64; 3] = [4.5, 1.8, 1.5];

/// Diameter of the sphere drawn for a detection, m.
pub const DETECTION_SPHERE_M: f64 = 1.0;

/// The log time of a message stamped `stamp_ns` on the common time base: the stamp itself, as
/// unsigned nanoseconds; a stamp before the epoch (negative) is logged at 0.
pub fn log_time_ns(stamp_ns: i64) -> u64 {
    u64::try_from(stamp_ns).unwrap_or(0)
}

/// The Foxglove timestamp of `stamp_ns` (negative stamps: 0; past 2106: the largest).
pub fn timestamp(stamp_ns: i64) -> Timestamp {
    let ns = log_time_ns(stamp_ns);
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    // The remainder is below 1e9, so it fits a u32.
    let nsec = u32::try_from(ns % 1_000_000_000).unwrap_or(0);
    Timestamp::new(sec, nsec)
}

/// The rotation about +z (up) by `yaw_rad` (counter-clockwise from +x, east).
pub fn yaw_quaternion(yaw_rad: f64) -> Quaternion {
    let (s, c) = (0.5 * yaw_rad).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

/// The ENU yaw (counter-clockwise from east) of a compass direction (clockwise from north),
/// radians.
pub fn compass_to_yaw_rad(compass_deg: f64) -> f64 {
    (90.0 - compass_deg).to_radians()
}

/// The `k`-sigma ellipse of the 2×2 position covariance `[[xx, xy], [xy, yy]]` (m²): its
/// semi-axes `(a, b)` (m, `a ≥ b`) and the angle of the major axis from +x (rad). `None` when
/// the covariance is not finite or not positive semi-definite.
pub fn ellipse_axes(cov_m2: [f64; 3], k: f64) -> Option<(f64, f64, f64)> {
    let [xx, xy, yy] = cov_m2;
    if !(xx.is_finite() && xy.is_finite() && yy.is_finite()) {
        return None;
    }
    // Eigenvalues of a symmetric 2×2: mean ± sqrt(half-difference² + xy²).
    let mean = 0.5 * (xx + yy);
    let r = (0.5 * (xx - yy)).hypot(xy);
    let (l1, l2) = (mean + r, mean - r);
    // A tiny negative eigenvalue from rounding is zero; a clearly negative one is no ellipse.
    if l2 < -1e-9 * l1.abs().max(1e-12) {
        return None;
    }
    let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
    Some((k * l1.sqrt(), k * l2.max(0.0).sqrt(), angle))
}

/// The `k`-sigma ellipse of `cov_m2` about `(cx, cy)` as [`ELLIPSE_POINTS`] points of a closed
/// line strip (z = 0); empty when [`ellipse_axes`] has none.
pub fn ellipse_points(cx: f64, cy: f64, cov_m2: [f64; 3], k: f64) -> Vec<Point3> {
    let Some((a, b, angle)) = ellipse_axes(cov_m2, k) else {
        return Vec::new();
    };
    let (sa, ca) = angle.sin_cos();
    (0..ELLIPSE_POINTS)
        .map(|i| {
            let t = std::f64::consts::TAU * (i % (ELLIPSE_POINTS - 1)) as f64
                / (ELLIPSE_POINTS - 1) as f64;
            let (u, v) = (a * t.cos(), b * t.sin());
            Point3 {
                x: cx + u * ca - v * sa,
                y: cy + u * sa + v * ca,
                z: 0.0,
            }
        })
        .collect()
}

/// The position covariance `[xx, xy, yy]` (m²) of a track: the top-left block of its P.
pub fn position_covariance(t: &TrackState) -> [f64; 3] {
    [t.p(0, 0), t.p(0, 1), t.p(1, 1)]
}

/// How a track is labelled: `tentative`, `confirmed`, or `coasting` (confirmed but missed at
/// this step, i.e. `misses > 0`: predicted without a detection); `unknown` for a status the
/// wire does not define (a validated frame has none).
pub fn track_status_name(t: &TrackState) -> &'static str {
    match TrackStatus::from_u32(t.status) {
        Some(TrackStatus::Tentative) => "tentative",
        Some(TrackStatus::Confirmed) if t.misses > 0 => "coasting",
        Some(TrackStatus::Confirmed) => "confirmed",
        None => "unknown",
    }
}

fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// The colour of the `index`-th sensor of the configuration (a fixed palette, repeating).
pub fn sensor_color(index: usize) -> Color {
    const PALETTE: [(f64, f64, f64); 6] = [
        (0.12, 0.47, 0.71), // blue
        (1.00, 0.50, 0.05), // orange
        (0.17, 0.63, 0.17), // green
        (0.58, 0.40, 0.74), // purple
        (0.55, 0.34, 0.29), // brown
        (0.09, 0.75, 0.81), // cyan
    ];
    let (r, g, b) = PALETTE[index % PALETTE.len()];
    rgba(r, g, b, 0.9)
}

/// The colour of a track by its status name.
fn status_color(status: &str) -> Color {
    match status {
        "confirmed" => rgba(0.85, 0.10, 0.10, 0.6),
        "coasting" => rgba(0.95, 0.75, 0.10, 0.6),
        _ => rgba(0.6, 0.6, 0.6, 0.4),
    }
}

fn pose(x: f64, y: f64, z: f64, yaw_rad: f64) -> Pose {
    Pose {
        position: Some(Vector3 { x, y, z }),
        orientation: Some(yaw_quaternion(yaw_rad)),
    }
}

/// An arrow from `(x, y)` along `yaw_rad` whose shaft and head together are `length_m` long.
fn arrow(x: f64, y: f64, z: f64, yaw_rad: f64, length_m: f64, color: Color) -> ArrowPrimitive {
    let head = (0.25 * length_m).min(1.0);
    ArrowPrimitive {
        pose: Some(pose(x, y, z, yaw_rad)),
        shaft_length: (length_m - head).max(0.0),
        shaft_diameter: 0.15,
        head_length: head,
        head_diameter: 0.5,
        color: Some(color),
    }
}

fn ellipse_line(points: Vec<Point3>, color: Color) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: Some(pose(0.0, 0.0, 0.0, 0.0)),
        thickness: 0.1,
        scale_invariant: false,
        points,
        color: Some(color),
        colors: Vec::new(),
        indices: Vec::new(),
    }
}

fn kv(key: &str, value: String) -> KeyValuePair {
    KeyValuePair {
        key: key.to_owned(),
        value,
    }
}

/// A deletion of every earlier entity of the topic: each update replaces the whole scene of
/// its channel, so a detection or track that is gone disappears.
fn delete_all(stamp_ns: i64) -> SceneEntityDeletion {
    SceneEntityDeletion {
        timestamp: Some(timestamp(stamp_ns)),
        r#type: scene_entity_deletion::Type::All as i32,
        id: String::new(),
    }
}

fn entity(stamp_ns: i64, id: String) -> SceneEntity {
    SceneEntity {
        timestamp: Some(timestamp(stamp_ns)),
        frame_id: SITE_FRAME.to_owned(),
        id,
        lifetime: Some(Duration::new(0, 0)),
        frame_locked: false,
        ..SceneEntity::default()
    }
}

/// One detection as a scene entity: a sphere at its position, an arrow of its reported heading
/// (as long as the distance it covers in one second, at least 1 m) when it reports motion, and
/// its 2σ ellipse when it carries a covariance.
pub fn detection_entity(
    sensor: &str,
    stamp_ns: i64,
    index: usize,
    d: &Detection,
    color: Color,
) -> SceneEntity {
    let mut e = entity(stamp_ns, format!("{sensor}/{index}"));
    e.spheres.push(SpherePrimitive {
        pose: Some(pose(d.x_m, d.y_m, 0.0, 0.0)),
        size: Some(Vector3 {
            x: DETECTION_SPHERE_M,
            y: DETECTION_SPHERE_M,
            z: DETECTION_SPHERE_M,
        }),
        color: Some(color),
    });
    if let Some((speed_mps, heading_rad)) = d.motion() {
        e.arrows.push(arrow(
            d.x_m,
            d.y_m,
            0.0,
            heading_rad,
            speed_mps.max(1.0),
            color,
        ));
    }
    if let Some(cov) = d.covariance() {
        let points = ellipse_points(d.x_m, d.y_m, cov, 2.0);
        if !points.is_empty() {
            e.lines.push(ellipse_line(points, color));
        }
    }
    e.metadata = vec![
        kv("sensor", sensor.to_owned()),
        kv("object_id", d.object_id.to_string()),
        kv("confidence", d.confidence.to_string()),
    ];
    e
}

/// A detection frame of `sensor` as a scene update: the earlier scene of the topic deleted, one
/// entity per detection ([`detection_entity`]), all stamped with the frame's sample time.
pub fn detection_scene(sensor: &str, frame: &DetectionFrame, color: Color) -> SceneUpdate {
    let stamp = frame.header.stamp_ns;
    SceneUpdate {
        deletions: vec![delete_all(stamp)],
        entities: frame
            .detections()
            .iter()
            .enumerate()
            .map(|(i, d)| detection_entity(sensor, stamp, i, d, color))
            .collect(),
    }
}

/// One track as a scene entity (id = the track id): a box at its position turned to its
/// heading ψ, an arrow of its speed (the distance covered in one second, when it moves at
/// 0.1 m/s or more), the 2σ ellipse of its position covariance (P's top-left block) as a closed
/// line strip, and a text `#<id> <status>` above it.
pub fn track_entity(stamp_ns: i64, t: &TrackState) -> SceneEntity {
    let [px, py, v, psi, _] = t.x;
    let status = track_status_name(t);
    let color = status_color(status);
    let mut e = entity(stamp_ns, t.id.to_string());
    e.cubes.push(CubePrimitive {
        pose: Some(pose(px, py, 0.5 * TRACK_BOX_M[2], psi)),
        size: Some(Vector3 {
            x: TRACK_BOX_M[0],
            y: TRACK_BOX_M[1],
            z: TRACK_BOX_M[2],
        }),
        color: Some(color),
    });
    if v.abs() >= 0.1 {
        e.arrows.push(arrow(
            px,
            py,
            TRACK_BOX_M[2],
            psi,
            v.abs(),
            rgba(1.0, 1.0, 1.0, 0.9),
        ));
    }
    let points = ellipse_points(px, py, position_covariance(t), 2.0);
    if !points.is_empty() {
        e.lines.push(ellipse_line(points, rgba(0.9, 0.2, 0.2, 1.0)));
    }
    e.texts.push(TextPrimitive {
        pose: Some(pose(px, py, TRACK_BOX_M[2] + 1.0, 0.0)),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: Some(rgba(1.0, 1.0, 1.0, 1.0)),
        text: format!("#{} {status}", t.id),
    });
    e.metadata = vec![
        kv("status", status.to_owned()),
        kv("hits", t.hits.to_string()),
        kv("misses", t.misses.to_string()),
        kv("speed_mps", v.to_string()),
    ];
    e
}

/// A track frame as a scene update: the earlier scene deleted, one entity per track
/// ([`track_entity`]).
pub fn track_scene(frame: &TrackFrame) -> SceneUpdate {
    let stamp = frame.header.stamp_ns;
    SceneUpdate {
        deletions: vec![delete_all(stamp)],
        entities: frame
            .tracks()
            .iter()
            .map(|t| track_entity(stamp, t))
            .collect(),
    }
}

/// One track of the `/tracks/state` document.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrackStateJson {
    /// Track id.
    pub id: u64,
    /// `tentative`, `confirmed` or `coasting` ([`track_status_name`]).
    pub status: String,
    /// Steps with an associated detection.
    pub hits: u32,
    /// Consecutive steps without one.
    pub misses: u32,
    /// The CTRV state `[px_m, py_m, v_mps, psi_rad, psi_dot_radps]`, exactly the frame's f64s.
    pub x: [f64; 5],
    /// The 2σ ellipse of the position `[a_m, b_m, angle_rad]` (semi-axes, major axis from +x);
    /// `None` when P's position block is not positive semi-definite.
    pub ellipse_2sigma: Option<[f64; 3]>,
}

/// A reference position in a `/tracks/state` document.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct ReferenceJson {
    /// East of the site origin, m.
    pub east_m: f64,
    /// North of the site origin, m.
    pub north_m: f64,
}

/// The `/tracks/state` document of one track frame.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrackFrameJson {
    /// Scheduler step k.
    pub step: u64,
    /// Step time t_k on the common time base, ns.
    pub stamp_ns: i64,
    /// The step's output revision (a re-run for a late frame publishes a higher one).
    pub revision: u32,
    /// Whether the tracker had more confirmed tracks than fit.
    pub truncated: bool,
    /// The tracks, in the frame's order (id order).
    pub tracks: Vec<TrackStateJson>,
    /// The target's reference position at `stamp_ns` when the viewer replays a dataset run
    /// (`--dataset --run`) and the reference covers that time; else absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<ReferenceJson>,
}

/// The `/tracks/state` document of `frame`, with the reference position at its stamp if known.
pub fn track_state_json(frame: &TrackFrame, reference: Option<(f64, f64)>) -> TrackFrameJson {
    let h = &frame.header;
    TrackFrameJson {
        step: h.step,
        stamp_ns: h.stamp_ns,
        revision: h.revision,
        truncated: h.truncated != 0,
        tracks: frame
            .tracks()
            .iter()
            .map(|t| TrackStateJson {
                id: t.id,
                status: track_status_name(t).to_owned(),
                hits: t.hits,
                misses: t.misses,
                x: t.x,
                ellipse_2sigma: ellipse_axes(position_covariance(t), 2.0)
                    .map(|(a, b, g)| [a, b, g]),
            })
            .collect(),
        reference: reference.map(|(east_m, north_m)| ReferenceJson { east_m, north_m }),
    }
}

/// Where a sensor stands in the site frame, as the configuration declares it.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorPose {
    /// Sensor name: its child frame is `sensor/<name>`.
    pub name: String,
    /// East of the site origin, m.
    pub east_m: f64,
    /// North of the site origin, m.
    pub north_m: f64,
    /// The direction it faces, ENU yaw (counter-clockwise from east), rad.
    pub yaw_rad: f64,
}

/// The child frame id of a sensor's pose.
pub fn sensor_frame_id(name: &str) -> String {
    format!("sensor/{name}")
}

/// The sensor poses as transforms `site` → `sensor/<name>` stamped `stamp_ns`.
pub fn sensor_transforms(poses: &[SensorPose], stamp_ns: i64) -> FrameTransforms {
    FrameTransforms {
        transforms: poses
            .iter()
            .map(|p| FrameTransform {
                timestamp: Some(timestamp(stamp_ns)),
                parent_frame_id: SITE_FRAME.to_owned(),
                child_frame_id: sensor_frame_id(&p.name),
                translation: Some(Vector3 {
                    x: p.east_m,
                    y: p.north_m,
                    z: 0.0,
                }),
                rotation: Some(yaw_quaternion(p.yaw_rad)),
            })
            .collect(),
    }
}

/// The transforms `site` → `sensor/<name>` of the sensors riding on the CV, at its pose
/// `(east_m, north_m, yaw_rad)` at `stamp_ns`.
pub fn cv_transforms(sensors: &[String], stamp_ns: i64, cv: (f64, f64, f64)) -> FrameTransforms {
    let poses: Vec<SensorPose> = sensors
        .iter()
        .map(|name| SensorPose {
            name: name.clone(),
            east_m: cv.0,
            north_m: cv.1,
            yaw_rad: cv.2,
        })
        .collect();
    sensor_transforms(&poses, stamp_ns)
}

/// The target's reference position at `stamp_ns` as a scene update: a green sphere (2 m) with
/// the text `reference`, and the CV at its pose `(east_m, north_m, yaw_rad)` as a blue box
/// labelled `CV` when known; with neither, just the deletion of the earlier markers (the
/// recording does not cover that time).
pub fn reference_scene(
    stamp_ns: i64,
    position: Option<(f64, f64)>,
    cv: Option<(f64, f64, f64)>,
) -> SceneUpdate {
    let mut update = SceneUpdate {
        deletions: vec![delete_all(stamp_ns)],
        entities: Vec::new(),
    };
    if let Some((x, y)) = position {
        let mut e = entity(stamp_ns, "reference".to_owned());
        let green = rgba(0.1, 0.85, 0.2, 0.8);
        e.spheres.push(SpherePrimitive {
            pose: Some(pose(x, y, 0.0, 0.0)),
            size: Some(Vector3 {
                x: 2.0,
                y: 2.0,
                z: 2.0,
            }),
            color: Some(green),
        });
        e.texts.push(TextPrimitive {
            pose: Some(pose(x, y, 2.0, 0.0)),
            billboard: true,
            font_size: 12.0,
            scale_invariant: true,
            color: Some(green),
            text: "reference".to_owned(),
        });
        update.entities.push(e);
    }
    if let Some((x, y, yaw)) = cv {
        let mut e = entity(stamp_ns, "cv".to_owned());
        let blue = rgba(0.2, 0.4, 1.0, 0.7);
        e.cubes.push(CubePrimitive {
            pose: Some(pose(x, y, 0.5 * TRACK_BOX_M[2], yaw)),
            size: Some(Vector3 {
                x: TRACK_BOX_M[0],
                y: TRACK_BOX_M[1],
                z: TRACK_BOX_M[2],
            }),
            color: Some(blue),
        });
        e.texts.push(TextPrimitive {
            pose: Some(pose(x, y, TRACK_BOX_M[2] + 1.0, 0.0)),
            billboard: true,
            font_size: 12.0,
            scale_invariant: true,
            color: Some(blue),
            text: "CV".to_owned(),
        });
        update.entities.push(e);
    }
    update
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_wire::track::upper_index;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs().max(1.0)
    }

    #[test]
    fn log_time_is_the_stamp_and_clamps_negative_stamps() {
        assert_eq!(log_time_ns(1_234_567_890_123), 1_234_567_890_123);
        assert_eq!(log_time_ns(0), 0);
        assert_eq!(log_time_ns(-5), 0);
        let t = timestamp(3_000_000_007);
        assert_eq!((t.sec(), t.nsec()), (3, 7));
        assert_eq!(timestamp(-1).total_nanos(), 0);
    }

    #[test]
    fn the_yaw_quaternion_turns_about_up() {
        // 90° counter-clockwise: (0, 0, sin 45°, cos 45°).
        let q = yaw_quaternion(std::f64::consts::FRAC_PI_2);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(q.z, h) && close(q.w, h) && q.x == 0.0 && q.y == 0.0);
        // Compass 270° (facing west) is ENU yaw 180°; north (0°) is 90°.
        assert!(close(compass_to_yaw_rad(270.0), -std::f64::consts::PI));
        assert!(close(compass_to_yaw_rad(0.0), std::f64::consts::FRAC_PI_2));
    }

    #[test]
    fn a_diagonal_covariance_has_its_two_sigma_axes_along_x_and_y() {
        // P = diag(4, 1): σx = 2 m, σy = 1 m, so the 2σ semi-axes are 4 m and 2 m.
        let (a, b, angle) = ellipse_axes([4.0, 0.0, 1.0], 2.0).expect("positive-definite");
        assert_eq!((a, b, angle), (4.0, 2.0, 0.0));
        let pts = ellipse_points(10.0, -3.0, [4.0, 0.0, 1.0], 2.0);
        assert_eq!(pts.len(), ELLIPSE_POINTS);
        assert_eq!(pts[0], pts[ELLIPSE_POINTS - 1], "the strip is closed");
        // t = 0, π/2, π, 3π/2 are points 0, 8, 16, 24 of 32.
        let want = [(14.0, -3.0), (10.0, -1.0), (6.0, -3.0), (10.0, -5.0)];
        for (k, (x, y)) in want.into_iter().enumerate() {
            let p = pts[8 * k];
            assert!(close(p.x, x) && close(p.y, y), "point {}: {p:?}", 8 * k);
        }
        // Every point lies on (x/4)² + (y/2)² = 1 about the centre.
        for p in &pts {
            let r = ((p.x - 10.0) / 4.0).powi(2) + ((p.y + 3.0) / 2.0).powi(2);
            assert!(close(r, 1.0), "{p:?}: {r}");
        }
    }

    #[test]
    fn a_correlated_covariance_turns_the_ellipse() {
        // [[2, 1], [1, 2]] has eigenvalues 3 (along (1, 1)) and 1 (along (1, −1)).
        let (a, b, angle) = ellipse_axes([2.0, 1.0, 2.0], 1.0).expect("positive-definite");
        assert!(close(a, 3f64.sqrt()) && close(b, 1.0));
        assert!(close(angle, std::f64::consts::FRAC_PI_4));
        // Not positive semi-definite (det = 1 − 4 < 0), or not finite: no ellipse.
        assert_eq!(ellipse_axes([1.0, 2.0, 1.0], 2.0), None);
        assert_eq!(ellipse_axes([f64::NAN, 0.0, 1.0], 2.0), None);
        assert!(ellipse_points(0.0, 0.0, [1.0, 2.0, 1.0], 2.0).is_empty());
        // Singular (a line): the minor axis is 0.
        let (a, b, _) = ellipse_axes([1.0, 0.0, 0.0], 2.0).expect("semi-definite");
        assert_eq!((a, b), (2.0, 0.0));
    }

    fn track(id: u64, status: TrackStatus, misses: u32, x: [f64; 5]) -> TrackState {
        let mut p_upper = [0.0; 15];
        p_upper[upper_index(0, 0)] = 4.0;
        p_upper[upper_index(1, 1)] = 1.0;
        p_upper[upper_index(2, 2)] = 0.5;
        TrackState {
            id,
            status: status as u32,
            hits: 7,
            misses,
            reserved: 0,
            x,
            p_upper,
        }
    }

    #[test]
    fn statuses_are_named_with_coasting_for_a_missed_confirmed_track() {
        let x = [0.0; 5];
        assert_eq!(
            track_status_name(&track(1, TrackStatus::Tentative, 0, x)),
            "tentative"
        );
        assert_eq!(
            track_status_name(&track(1, TrackStatus::Confirmed, 0, x)),
            "confirmed"
        );
        assert_eq!(
            track_status_name(&track(1, TrackStatus::Confirmed, 3, x)),
            "coasting"
        );
        let mut odd = track(1, TrackStatus::Confirmed, 0, x);
        odd.status = 9;
        assert_eq!(track_status_name(&odd), "unknown");
    }

    #[test]
    fn a_track_is_a_turned_box_a_speed_arrow_an_ellipse_and_a_label() {
        let psi = 0.5;
        let t = track(42, TrackStatus::Confirmed, 0, [12.0, -7.0, 8.0, psi, 0.01]);
        let e = track_entity(2_000_000_000, &t);
        assert_eq!(e.id, "42");
        assert_eq!(e.frame_id, SITE_FRAME);
        let cube = e.cubes[0];
        let pos = cube.pose.and_then(|p| p.position).expect("position");
        assert_eq!((pos.x, pos.y), (12.0, -7.0));
        let q = cube.pose.and_then(|p| p.orientation).expect("orientation");
        assert!(close(q.z, (psi / 2.0).sin()) && close(q.w, (psi / 2.0).cos()));
        let arrow = e.arrows[0];
        assert!(close(arrow.shaft_length + arrow.head_length, 8.0));
        // The ellipse of P's position block diag(4, 1): 2σ semi-axes 4 m and 2 m.
        let line = &e.lines[0];
        assert_eq!(line.points.len(), ELLIPSE_POINTS);
        assert!(close(line.points[0].x, 16.0) && close(line.points[0].y, -7.0));
        assert_eq!(e.texts[0].text, "#42 confirmed");
        assert_eq!(e.timestamp.expect("stamped").sec(), 2);
        // A standing track has no arrow.
        let standing = track(1, TrackStatus::Confirmed, 2, [0.0, 0.0, 0.0, 0.0, 0.0]);
        let e = track_entity(0, &standing);
        assert!(e.arrows.is_empty());
        assert_eq!(e.texts[0].text, "#1 coasting");
    }

    #[test]
    fn the_state_document_carries_the_frames_values_exactly() {
        let mut f = TrackFrame::boxed(17, 1_700_000_000_123);
        f.header.revision = 2;
        let x = [0.1 + 0.2, -1.0 / 3.0, 11.111_111_111_111_1, -3.1, 1e-300];
        f.push(track(5, TrackStatus::Confirmed, 0, x))
            .expect("valid");
        let doc = track_state_json(&f, Some((1.5, -2.5)));
        assert_eq!(
            (doc.step, doc.stamp_ns, doc.revision),
            (17, 1_700_000_000_123, 2)
        );
        assert!(!doc.truncated);
        assert_eq!(doc.tracks[0].ellipse_2sigma, Some([4.0, 2.0, 0.0]));
        let text = serde_json::to_string(&doc).expect("serialise");
        let back: TrackFrameJson = serde_json::from_str(&text).expect("parse");
        for (a, b) in back.tracks[0].x.iter().zip(x) {
            assert_eq!(a.to_bits(), b.to_bits(), "{text}");
        }
        assert_eq!(back, doc);
        let without = serde_json::to_string(&track_state_json(&f, None)).expect("serialise");
        assert!(!without.contains("reference"), "{without}");
    }

    #[test]
    fn a_detection_frame_replaces_the_scene_with_one_entity_per_detection() {
        let mut f = DetectionFrame::boxed(1, 0, 5_000_000_000);
        f.push(Detection::at(3.0, 4.0)).expect("valid");
        f.push(
            Detection::at(-1.0, 2.0)
                .with_motion(5.0, std::f64::consts::PI)
                .with_covariance(4.0, 0.0, 1.0)
                .with_object_id(77),
        )
        .expect("valid");
        let s = detection_scene("radar", &f, sensor_color(0));
        assert_eq!(s.deletions.len(), 1);
        assert_eq!(
            s.deletions[0].r#type,
            scene_entity_deletion::Type::All as i32
        );
        assert_eq!(s.entities.len(), 2);
        let (a, b) = (&s.entities[0], &s.entities[1]);
        assert_eq!((a.id.as_str(), b.id.as_str()), ("radar/0", "radar/1"));
        let p = a.spheres[0]
            .pose
            .and_then(|p| p.position)
            .expect("position");
        assert_eq!((p.x, p.y), (3.0, 4.0));
        assert!(a.arrows.is_empty() && a.lines.is_empty());
        assert_eq!(b.arrows.len(), 1);
        // The covariance diag(4, 1): the 2σ ellipse starts at x + 4 m.
        assert!(close(b.lines[0].points[0].x, 3.0) && close(b.lines[0].points[0].y, 2.0));
        assert!(
            b.metadata
                .iter()
                .any(|m| m.key == "object_id" && m.value == "77")
        );
    }

    #[test]
    fn sensor_poses_are_transforms_from_the_site() {
        let poses = [SensorPose {
            name: "radar".into(),
            east_m: 1.0,
            north_m: 2.0,
            yaw_rad: compass_to_yaw_rad(270.0),
        }];
        let tf = sensor_transforms(&poses, 0);
        let t = &tf.transforms[0];
        assert_eq!(t.parent_frame_id, "site");
        assert_eq!(t.child_frame_id, "sensor/radar");
        let tr = t.translation.expect("translation");
        assert_eq!((tr.x, tr.y, tr.z), (1.0, 2.0, 0.0));
        // Facing west: a half turn about up.
        let q = t.rotation.expect("rotation");
        assert!(close(q.z.abs(), 1.0) && q.w.abs() < 1e-12);
    }

    #[test]
    fn the_reference_marker_is_cleared_where_the_reference_has_no_position() {
        let s = reference_scene(1, Some((5.0, 6.0)), Some((1.0, 2.0, 0.0)));
        let p = s.entities[0].spheres[0]
            .pose
            .and_then(|p| p.position)
            .expect("position");
        assert_eq!((p.x, p.y), (5.0, 6.0));
        assert_eq!(s.entities[1].id, "cv");
        let s = reference_scene(1, None, None);
        assert!(s.entities.is_empty() && s.deletions.len() == 1);
        let tf = cv_transforms(&["lidar".to_owned()], 7, (3.0, 4.0, 0.0));
        assert_eq!(tf.transforms[0].child_frame_id, "sensor/lidar");
        assert_eq!(tf.transforms[0].timestamp.expect("stamped").nsec(), 7);
    }
}
