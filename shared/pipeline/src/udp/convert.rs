//! A datagram's detections → the site ENU frame (the tracker's frame; paper, Methods, "Data
//! Preprocessing"): ENU records unchanged (bit for bit), WGS84 records through the site's ENU
//! tangent frame at its origin (as the radar driver converts, with the point at the origin's
//! height), body-frame records placed with the platform pose of the datagram's header (as the
//! CV bridge places LiDAR detections), the heading rotated and the covariance turned by
//! `R C Rᵀ`. The inverse placement for senders ([`enu_to_wgs84`]) is here too.

use roadfuse_data::geodesy::{EnuFrame, Geodetic, compass_deg_to_enu_rad, enu_rad_to_compass_deg};
use roadfuse_data::transform::{Pose2, body_to_enu};
use roadfuse_fusion::motion::wrap_angle;
use roadfuse_wire::Detection;
use roadfuse_wire::datagram::{DatagramHeader, FrameKind, PlatformPose};

/// How one datagram's records are placed in the site ENU frame, resolved once per datagram.
#[derive(Debug, Clone, Copy)]
pub enum Placement<'a> {
    /// Already site ENU.
    Enu,
    /// WGS84 through the site's tangent frame.
    Wgs84(&'a EnuFrame),
    /// A platform's body frame at this ENU pose.
    Body {
        /// The platform's pose in the site ENU frame (yaw of its forward axis).
        pose: Pose2,
    },
}

/// Why a datagram's records cannot be placed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlacementError {
    /// WGS84 values and no site origin to convert them with.
    #[error("field `{field}` is WGS84 but no site origin is configured (--origin)")]
    NoOrigin {
        /// `frame_kind` or `pose_kind`.
        field: &'static str,
    },
    /// A body frame without the platform pose.
    #[error("field `pose_kind` is 0 (none) but a body frame needs the platform pose")]
    NoPose,
}

impl<'a> Placement<'a> {
    /// The placement of `header`'s records, with the site's tangent frame if one is configured.
    pub fn of(header: &DatagramHeader, site: Option<&'a EnuFrame>) -> Result<Self, PlacementError> {
        match (header.frame, header.pose) {
            (FrameKind::Enu, _) => Ok(Self::Enu),
            (FrameKind::Wgs84, _) => site.map(Self::Wgs84).ok_or(PlacementError::NoOrigin {
                field: "frame_kind",
            }),
            (
                FrameKind::Body,
                Some(PlatformPose::Enu {
                    east_m,
                    north_m,
                    yaw_rad,
                }),
            ) => Ok(Self::Body {
                pose: Pose2 {
                    t_ns: header.stamp_ns,
                    east_m,
                    north_m,
                    yaw_rad,
                },
            }),
            (
                FrameKind::Body,
                Some(PlatformPose::Wgs84 {
                    lat_deg,
                    lon_deg,
                    heading_deg,
                }),
            ) => {
                let site = site.ok_or(PlacementError::NoOrigin { field: "pose_kind" })?;
                let [east_m, north_m, _] = site.to_enu(Geodetic {
                    lat_deg,
                    lon_deg,
                    alt_m: site.origin().alt_m,
                });
                Ok(Self::Body {
                    pose: Pose2 {
                        t_ns: header.stamp_ns,
                        east_m,
                        north_m,
                        yaw_rad: compass_deg_to_enu_rad(heading_deg),
                    },
                })
            }
            // The codec refuses a body frame without a pose; a hand-built header may have one.
            (FrameKind::Body, None) => Err(PlacementError::NoPose),
        }
    }

    /// One record in the site ENU frame. Absent (NaN) optional values stay absent.
    pub fn place(&self, d: &Detection) -> Detection {
        match *self {
            Self::Enu => *d,
            Self::Wgs84(site) => {
                let [e, n, _] = site.to_enu(Geodetic {
                    lat_deg: d.x_m,
                    lon_deg: d.y_m,
                    alt_m: site.origin().alt_m,
                });
                let heading_rad = if d.heading_rad.is_nan() {
                    d.heading_rad
                } else {
                    compass_deg_to_enu_rad(d.heading_rad)
                };
                Detection {
                    x_m: e,
                    y_m: n,
                    heading_rad,
                    ..*d
                }
            }
            Self::Body { pose } => {
                let (e, n) = body_to_enu(&pose, d.x_m, d.y_m);
                let heading_rad = if d.heading_rad.is_nan() {
                    d.heading_rad
                } else {
                    wrap_angle(pose.yaw_rad + d.heading_rad)
                };
                let [xx, xy, yy] =
                    rotate_covariance(pose.yaw_rad, [d.cov_xx_m2, d.cov_xy_m2, d.cov_yy_m2]);
                Detection {
                    x_m: e,
                    y_m: n,
                    heading_rad,
                    cov_xx_m2: xx,
                    cov_xy_m2: xy,
                    cov_yy_m2: yy,
                    ..*d
                }
            }
        }
    }
}

/// `R C Rᵀ` of a 2×2 covariance `[xx, xy, yy]` under the rotation by `yaw_rad`
/// (counter-clockwise); an absent (all-NaN) covariance stays absent.
pub fn rotate_covariance(yaw_rad: f64, cov: [f64; 3]) -> [f64; 3] {
    if cov.iter().all(|c| c.is_nan()) {
        return cov;
    }
    let [xx, xy, yy] = cov;
    let (s, c) = yaw_rad.sin_cos();
    [
        c * c * xx - 2.0 * c * s * xy + s * s * yy,
        c * s * xx + (c * c - s * s) * xy - c * s * yy,
        s * s * xx + 2.0 * c * s * xy + c * c * yy,
    ]
}

/// A site ENU detection as a WGS84 record (what a sender of [`FrameKind::Wgs84`] writes):
/// latitude and longitude of the point on the site's tangent plane, the heading as a compass
/// heading in degrees. [`Placement::place`] inverts it to well under a millimetre within a few
/// kilometres of the origin (not bit for bit: the geodetic round trip rounds).
pub fn enu_to_wgs84(site: &EnuFrame, d: &Detection) -> Detection {
    let g = site.from_enu([d.x_m, d.y_m, 0.0]);
    let heading = if d.heading_rad.is_nan() {
        d.heading_rad
    } else {
        enu_rad_to_compass_deg(d.heading_rad)
    };
    Detection {
        x_m: g.lat_deg,
        y_m: g.lon_deg,
        heading_rad: heading,
        ..*d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    fn site() -> EnuFrame {
        EnuFrame::new(Geodetic {
            lat_deg: 42.30,
            lon_deg: -83.70,
            alt_m: 250.0,
        })
    }

    #[test]
    fn enu_records_pass_unchanged_bit_for_bit() {
        let d = Detection::at(1.25, -7.5)
            .with_motion(3.0, 0.5)
            .with_covariance(0.2, 0.01, 0.3)
            .with_object_id(4);
        let h = DatagramHeader::new(1, 0, 0, FrameKind::Enu);
        assert_eq!(Placement::of(&h, None).expect("enu").place(&d), d);
    }

    #[test]
    fn wgs84_round_trips_through_the_site_frame() {
        let site = site();
        let d = Detection::at(120.0, -45.0).with_motion(8.0, 2.0);
        let w = enu_to_wgs84(&site, &d);
        assert!((w.x_m - 42.30).abs() < 0.01 && (w.y_m + 83.70).abs() < 0.01);
        let h = DatagramHeader::new(1, 0, 0, FrameKind::Wgs84);
        let back = Placement::of(&h, Some(&site)).expect("origin").place(&w);
        assert!((back.x_m - 120.0).abs() < 1e-4, "{back:?}");
        assert!((back.y_m + 45.0).abs() < 1e-4, "{back:?}");
        assert!((back.heading_rad - 2.0).abs() < 1e-12);
        assert_eq!(back.speed_mps, 8.0);
        assert_eq!(
            Placement::of(&h, None).map(|_| ()),
            Err(PlacementError::NoOrigin {
                field: "frame_kind"
            })
        );
    }

    #[test]
    fn body_records_are_placed_with_the_platform_pose() {
        // The platform at (10, 20) facing north (yaw π/2): 5 m forward is 5 m north, 2 m left
        // is 2 m west.
        let h = DatagramHeader::new(1, 0, 0, FrameKind::Body).with_pose(PlatformPose::Enu {
            east_m: 10.0,
            north_m: 20.0,
            yaw_rad: FRAC_PI_2,
        });
        let p = Placement::of(&h, None).expect("enu pose");
        let d = Detection::at(5.0, 2.0)
            .with_motion(4.0, 0.0)
            .with_covariance(4.0, 0.0, 1.0);
        let e = p.place(&d);
        assert!(
            (e.x_m - 8.0).abs() < 1e-12 && (e.y_m - 25.0).abs() < 1e-12,
            "{e:?}"
        );
        assert!((e.heading_rad - FRAC_PI_2).abs() < 1e-12);
        // The forward variance (4 m²) is now north-north.
        assert!((e.cov_xx_m2 - 1.0).abs() < 1e-12 && (e.cov_yy_m2 - 4.0).abs() < 1e-12);
        assert!(e.cov_xy_m2.abs() < 1e-12);
        assert!(e.validate().is_ok());
        // No covariance stays no covariance.
        assert!(p.place(&Detection::at(1.0, 1.0)).covariance().is_none());
        // A WGS84 pose needs the site origin.
        let hw = DatagramHeader::new(1, 0, 0, FrameKind::Body).with_pose(PlatformPose::Wgs84 {
            lat_deg: 42.3,
            lon_deg: -83.7,
            heading_deg: 0.0,
        });
        assert!(Placement::of(&hw, None).is_err());
        let site = site();
        let Placement::Body { pose } = Placement::of(&hw, Some(&site)).expect("origin") else {
            panic!("a body placement");
        };
        assert!(pose.east_m.abs() < 1e-6 && pose.north_m.abs() < 1e-6);
        assert!(
            (pose.yaw_rad - FRAC_PI_2).abs() < 1e-12,
            "compass 0° is north"
        );
    }

    #[test]
    fn rotated_covariance_keeps_its_determinant_and_trace() {
        let c = [2.0, 0.3, 0.7];
        for yaw in [0.1, 1.0, -2.5, 3.0] {
            let r = rotate_covariance(yaw, c);
            let det = |c: [f64; 3]| c[0] * c[2] - c[1] * c[1];
            assert!((det(r) - det(c)).abs() < 1e-12);
            assert!((r[0] + r[2] - c[0] - c[2]).abs() < 1e-12);
        }
    }
}
