//! The drivers' conversions as pure functions: what `radar-driver` and `cv-bridge` do to a
//! recording's rows before publishing (paper, "Data Preprocessing", figures "Connected vehicle
//! preprocessing pipeline" and "Roadside radar preprocessing pipeline"), the target's reference
//! track, LiDAR decimation, and grouping sensor frames into fixed steps on sample time. Reading a
//! run's files and applying these lives in [`crate::recording`].
//!
//! - Radar: WGS84 → radar-centric ENU, calibration θ (position, heading, clock) applied,
//!   speed and heading kept for radar-born tracks; one frame per scan.
//! - CV: detections below the confidence threshold dropped (paper: 0.2), the CV pose
//!   interpolated at the LiDAR time (heading on the circle), body → ENU; one frame per LiDAR
//!   frame.

use roadfuse_wire::Detection;

use crate::geodesy::{EnuFrame, Geodetic, compass_deg_to_enu_rad};
use crate::manifest::{ReferencePoint, Site};
use crate::records::{CvPose, LidarDetection, RadarObject, TargetFix};
use crate::transform::{Pose2, PoseTrack, RadarCalibration, TransformError, body_to_enu};

/// The detections of one sensor frame, in the radar-centric ENU frame, on the common time base.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorFrame {
    /// Configured sensor id.
    pub sensor_id: u16,
    /// Frame time on the common base, ns.
    pub stamp_ns: i64,
    /// When the frame reached the roadside unit, on the common base, ns (≥ `stamp_ns`; the
    /// stamp itself when the dataset records no delivery delay). Real-time replay publishes the
    /// frame at this time; replay as fast as possible and the tracker's result ignore it.
    pub arrival_ns: i64,
    /// Detections.
    pub detections: Vec<Detection>,
}

impl SensorFrame {
    /// A frame delivered at its stamp (no delivery delay).
    pub fn new(sensor_id: u16, stamp_ns: i64, detections: Vec<Detection>) -> Self {
        Self {
            sensor_id,
            stamp_ns,
            arrival_ns: stamp_ns,
            detections,
        }
    }
}

/// Counts of what a conversion dropped, for the operator.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ConversionStats {
    /// Objects converted.
    pub converted: u64,
    /// Dropped: below the confidence threshold.
    pub low_confidence: u64,
    /// Dropped: no CV pose within the allowed gap at the detection time.
    pub no_pose: u64,
    /// Dropped: invalid after conversion (non-finite).
    pub invalid: u64,
    /// Objects beyond the frame capacity, dropped.
    pub over_capacity: u64,
}

fn site_frame(site: &Site) -> EnuFrame {
    EnuFrame::new(Geodetic {
        lat_deg: site.origin_lat_deg,
        lon_deg: site.origin_lon_deg,
        alt_m: site.origin_alt_m,
    })
}

/// The radar driver's conversion.
#[derive(Debug, Clone)]
pub struct RadarConverter {
    frame: EnuFrame,
    calibration: RadarCalibration,
    sensor_id: u16,
    /// Move each detection from this reference point to the box centre (`None`: as reported).
    to_centre: Option<(ReferencePoint, [f64; 2])>,
}

impl RadarConverter {
    /// For a site, a calibration θ and the radar's sensor id.
    pub fn new(site: &Site, calibration: RadarCalibration, sensor_id: u16) -> Self {
        Self {
            frame: site_frame(site),
            calibration,
            sensor_id,
            to_centre: None,
        }
    }

    /// The same conversion, with every detection moved from the radar's declared reference
    /// point `reference` to the vehicle's box centre (what the LiDAR reports; issue 15, not in
    /// the paper, which fuses the reported points as they are). A radar standing at `pole_m`
    /// (site ENU, m) that reports the near face sees the face pointing toward it, so the centre
    /// lies `offset_m` along the reported heading when the vehicle heads away from the radar
    /// and against it when it heads toward it (the dataset format's definition of `near_face`,
    /// docs/dataset-format.md). A centre-reporting radar is left as it is.
    pub fn to_centre(mut self, reference: ReferencePoint, pole_m: [f64; 2]) -> Self {
        self.to_centre = Some((reference, pole_m));
        self
    }

    /// One radar object → (stamp on the common base, detection); `None` if not finite.
    pub fn convert(&self, o: &RadarObject) -> Option<(i64, Detection)> {
        let enu = self.frame.to_enu(Geodetic {
            lat_deg: o.lat_deg,
            lon_deg: o.lon_deg,
            alt_m: self.frame.origin().alt_m,
        });
        let (t, mut e, mut n) = self.calibration.apply(o.t_radar_ns, enu[0], enu[1]);
        let yaw = self
            .calibration
            .apply_heading(compass_deg_to_enu_rad(o.heading_deg));
        if let Some((reference, [pe, pn])) = self.to_centre {
            let offset_m = reference.offset_m();
            if offset_m > 0.0 && yaw.is_finite() {
                let (sin, cos) = yaw.sin_cos();
                let away = cos * (e - pe) + sin * (n - pn) > 0.0;
                let along = if away { offset_m } else { -offset_m };
                e += along * cos;
                n += along * sin;
            }
        }
        let d = Detection::at(e, n)
            .with_motion(o.speed_mps.max(0.0), yaw)
            .with_object_id(o.object_id);
        d.validate().is_ok().then_some((t, d))
    }

    /// Every scan of a recording (rows sharing `t_radar_ns`) as one frame, in time order.
    pub fn frames(&self, objects: &[RadarObject], stats: &mut ConversionStats) -> Vec<SensorFrame> {
        let mut out: Vec<SensorFrame> = Vec::new();
        let mut last_t_radar = None;
        for o in objects {
            if last_t_radar != Some(o.t_radar_ns) {
                let (stamp_ns, _, _) = self.calibration.apply(o.t_radar_ns, 0.0, 0.0);
                out.push(SensorFrame::new(self.sensor_id, stamp_ns, Vec::new()));
                last_t_radar = Some(o.t_radar_ns);
            }
            match (self.convert(o), out.last_mut()) {
                (Some((_, d)), Some(f)) if f.detections.len() < roadfuse_wire::MAX_DETECTIONS => {
                    f.detections.push(d);
                    stats.converted += 1;
                }
                (Some(_), _) => stats.over_capacity += 1,
                (None, _) => stats.invalid += 1,
            }
        }
        out
    }
}

/// The CV bridge's conversion.
#[derive(Debug, Clone)]
pub struct CvConverter {
    poses: PoseTrack,
    min_confidence: f64,
    max_pose_gap_ns: i64,
    sensor_id: u16,
}

/// The paper's LiDAR confidence threshold.
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.2;

impl CvConverter {
    /// From the CV's GNSS/INS samples (converted to ENU at the site), the confidence threshold
    /// and the LiDAR's sensor id. Poses further apart than `max_pose_gap_ns` are not
    /// interpolated across.
    pub fn new(
        site: &Site,
        cv_gnss: &[CvPose],
        min_confidence: f64,
        max_pose_gap_ns: i64,
        sensor_id: u16,
    ) -> Result<Self, TransformError> {
        let frame = site_frame(site);
        let poses = cv_gnss
            .iter()
            .map(|p| {
                let enu = frame.to_enu(Geodetic {
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    alt_m: p.alt_m,
                });
                Pose2 {
                    t_ns: p.t_ns,
                    east_m: enu[0],
                    north_m: enu[1],
                    yaw_rad: compass_deg_to_enu_rad(p.heading_deg),
                }
            })
            .collect();
        Ok(Self {
            poses: PoseTrack::new(poses)?,
            min_confidence,
            max_pose_gap_ns,
            sensor_id,
        })
    }

    /// One LiDAR detection → ENU detection, or why it was dropped.
    pub fn convert(&self, d: &LidarDetection, stats: &mut ConversionStats) -> Option<Detection> {
        if d.confidence < self.min_confidence {
            stats.low_confidence += 1;
            return None;
        }
        let Some(pose) = self.poses.at(d.t_ns, self.max_pose_gap_ns) else {
            stats.no_pose += 1;
            return None;
        };
        let (e, n) = body_to_enu(&pose, d.x_m, d.y_m);
        let det = Detection::at(e, n).with_confidence(d.confidence as f32);
        if det.validate().is_err() {
            stats.invalid += 1;
            return None;
        }
        stats.converted += 1;
        Some(det)
    }

    /// Every LiDAR frame (rows sharing `t_ns`) as one frame, in time order. Frames with no
    /// usable detection are kept (empty): they still advance the sensor's watermark.
    pub fn frames(&self, dets: &[LidarDetection], stats: &mut ConversionStats) -> Vec<SensorFrame> {
        let mut out: Vec<SensorFrame> = Vec::new();
        for d in dets {
            if out.last().is_none_or(|f| f.stamp_ns != d.t_ns) {
                out.push(SensorFrame::new(self.sensor_id, d.t_ns, Vec::new()));
            }
            if let Some(det) = self.convert(d, stats)
                && let Some(f) = out.last_mut()
            {
                if f.detections.len() < roadfuse_wire::MAX_DETECTIONS {
                    f.detections.push(det);
                } else {
                    stats.over_capacity += 1;
                }
            }
        }
        out
    }
}

/// The target vehicle's reference trajectory in the site's ENU frame: `(t_ns, east_m,
/// north_m)` per GNSS fix (used by evaluation, the score of `roadfuse replay`, and the
/// occlusion injection; never by the trackers).
pub fn reference_track(site: &Site, fixes: &[TargetFix]) -> Vec<(i64, f64, f64)> {
    let enu = site_frame(site);
    fixes
        .iter()
        .map(|f| {
            let p = enu.to_enu(Geodetic {
                lat_deg: f.lat_deg,
                lon_deg: f.lon_deg,
                alt_m: f.alt_m,
            });
            (f.t_ns, p[0], p[1])
        })
        .collect()
}

/// The reference position at `t_ns`, linearly interpolated between the bracketing fixes; `None`
/// outside the track or across a gap longer than `max_gap_ns`.
pub fn reference_at(track: &[(i64, f64, f64)], t_ns: i64, max_gap_ns: i64) -> Option<(f64, f64)> {
    let i = track.partition_point(|r| r.0 < t_ns);
    let b = *track.get(i)?;
    if b.0 == t_ns {
        return Some((b.1, b.2));
    }
    let a = *track.get(i.checked_sub(1)?)?;
    if b.0 - a.0 > max_gap_ns {
        return None;
    }
    let w = (t_ns - a.0) as f64 / (b.0 - a.0) as f64;
    Some((a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2)))
}

/// Keeps one LiDAR frame per `1/rate_hz` (the paper's refresh-rate ablation): a frame is kept
/// when at least `period − half a source period` has passed since the last kept one.
pub fn decimate(frames: Vec<SensorFrame>, rate_hz: f64, source_period_ns: i64) -> Vec<SensorFrame> {
    let period_ns = (1e9 / rate_hz).round() as i64;
    let tolerance = source_period_ns / 2;
    let mut last: Option<i64> = None;
    frames
        .into_iter()
        .filter(|f| {
            let keep = last.is_none_or(|l| f.stamp_ns - l >= period_ns - tolerance);
            if keep {
                last = Some(f.stamp_ns);
            }
            keep
        })
        .collect()
}

/// Groups frames of all sensors into steps `t_k = t0 + kΔ`: step k takes the frames with
/// `t_{k−1} < stamp ≤ t_k`, ordered by (stamp, sensor order, position), the ordering of the
/// scheduler contract. Returns `(t_k, frame indices)` for every step from the first frame to the
/// last.
pub fn steps(frames: &[SensorFrame], sensor_order: &[u16], dt_ns: i64) -> Vec<(i64, Vec<usize>)> {
    let mut idx: Vec<usize> = (0..frames.len()).collect();
    let rank = |id: u16| {
        sensor_order
            .iter()
            .position(|s| *s == id)
            .unwrap_or(usize::MAX)
    };
    idx.sort_by_key(|&i| (frames[i].stamp_ns, rank(frames[i].sensor_id), i));
    let (Some(&first), Some(&last)) = (idx.first(), idx.last()) else {
        return Vec::new();
    };
    let t_first = frames[first].stamp_ns;
    let t_last = frames[last].stamp_ns;
    // t0 on the Δ grid at or after the first frame.
    let mut t_k = t_first.div_euclid(dt_ns) * dt_ns;
    if t_k < t_first {
        t_k += dt_ns;
    }
    let mut out = Vec::new();
    let mut p = 0;
    while p < idx.len() || t_k <= t_last {
        let mut members = Vec::new();
        while p < idx.len() && frames[idx[p]].stamp_ns <= t_k {
            members.push(idx[p]);
            p += 1;
        }
        out.push((t_k, members));
        t_k += dt_ns;
        if p >= idx.len() && t_k > t_last {
            break;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(sensor_id: u16, stamp_ns: i64) -> SensorFrame {
        SensorFrame::new(sensor_id, stamp_ns, Vec::new())
    }

    #[test]
    fn steps_take_the_half_open_window_in_contract_order() {
        let f = [
            frame(2, 100),
            frame(1, 100),
            frame(1, 40),
            frame(2, 150),
            frame(1, 201),
        ];
        let s = steps(&f, &[1, 2], 100);
        // t = 100: (40, radar) (100, radar) (100, lidar); t = 200: (150, lidar); t = 300: (201, radar).
        assert_eq!(
            s,
            vec![(100, vec![2, 1, 0]), (200, vec![3]), (300, vec![4])]
        );
    }

    #[test]
    fn reference_interpolation() {
        let r = [
            (0, 0.0, 0.0),
            (20_000_000, 2.0, -2.0),
            (300_000_000, 9.0, 9.0),
        ];
        assert_eq!(reference_at(&r, 10_000_000, 100_000_000), Some((1.0, -1.0)));
        assert_eq!(reference_at(&r, 20_000_000, 100_000_000), Some((2.0, -2.0)));
        assert_eq!(reference_at(&r, 100_000_000, 100_000_000), None, "gap");
        // Halfway between 20 ms and 300 ms: (2 + 9) / 2, (−2 + 9) / 2.
        assert_eq!(reference_at(&r, 160_000_000, 300_000_000), Some((5.5, 3.5)));
        assert_eq!(reference_at(&r, -1, 100_000_000), None);
        assert_eq!(reference_at(&r, 300_000_001, 100_000_000), None);
    }

    #[test]
    fn decimation_keeps_one_frame_per_period() {
        let f: Vec<_> = (0..20).map(|k| frame(2, k * 100_000_000)).collect();
        let kept: Vec<_> = decimate(f.clone(), 2.0, 100_000_000)
            .iter()
            .map(|f| f.stamp_ns)
            .collect();
        assert_eq!(kept, (0..4).map(|k| k * 500_000_000).collect::<Vec<_>>());
        assert_eq!(decimate(f.clone(), 10.0, 100_000_000).len(), 20);
        assert_eq!(decimate(f, 0.5, 100_000_000).len(), 1);
    }
}
