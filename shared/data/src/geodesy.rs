//! WGS84 geodesy: geodetic (latitude, longitude, ellipsoidal height) ↔ Earth-centred Earth-fixed
//! (ECEF) ↔ a local east-north-up (ENU) tangent frame, and the compass-heading ↔ ENU-yaw
//! conversion the sensor drivers apply (paper, Methods, "Data Preprocessing").
//!
//! Conventions: angles in degrees where the name says `_deg`, radians where it says `_rad`;
//! heights are ellipsoidal (above the WGS84 ellipsoid, not the geoid); ECEF and ENU coordinates
//! are metres. The inverse ECEF → geodetic conversion iterates Bowring's formula to convergence
//! and is accurate to well under 0.1 mm from −10 km to 100 km altitude.

use roadfuse_fusion::motion::wrap_angle;

/// WGS84 semi-major axis a, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening f.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// WGS84 semi-minor axis b = a(1 − f), metres.
const WGS84_B_M: f64 = WGS84_A_M * (1.0 - WGS84_F);
/// First eccentricity squared e² = f(2 − f).
const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
/// Second eccentricity squared e'² = e² / (1 − e²).
const WGS84_EP2: f64 = WGS84_E2 / (1.0 - WGS84_E2);

/// Most Bowring iterations `ecef_to_geodetic` performs (terrestrial points converge in 2–3).
const MAX_BOWRING_ITERATIONS: usize = 10;
/// Latitude change, radians, below which the Bowring iteration has converged (~6 nm).
const BOWRING_TOLERANCE_RAD: f64 = 1e-15;

/// A WGS84 geodetic position.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geodetic {
    /// Geodetic latitude, degrees, positive north.
    pub lat_deg: f64,
    /// Longitude, degrees, positive east.
    pub lon_deg: f64,
    /// Ellipsoidal height above the WGS84 ellipsoid, metres.
    pub alt_m: f64,
}

/// Prime-vertical radius of curvature N(φ) = a / √(1 − e² sin²φ), metres.
fn prime_vertical_radius_m(sin_lat: f64) -> f64 {
    WGS84_A_M / (1.0 - WGS84_E2 * sin_lat * sin_lat).sqrt()
}

/// Geodetic → ECEF `[x, y, z]`, metres.
pub fn geodetic_to_ecef(g: Geodetic) -> [f64; 3] {
    let (sin_lat, cos_lat) = g.lat_deg.to_radians().sin_cos();
    let (sin_lon, cos_lon) = g.lon_deg.to_radians().sin_cos();
    let n_m = prime_vertical_radius_m(sin_lat);
    let r_m = (n_m + g.alt_m) * cos_lat;
    [
        r_m * cos_lon,
        r_m * sin_lon,
        (n_m * (1.0 - WGS84_E2) + g.alt_m) * sin_lat,
    ]
}

/// ECEF `[x, y, z]` (metres) → geodetic.
///
/// Iterates Bowring's formula (on the parametric latitude) to convergence; accurate to well under
/// 0.1 mm from −10 km to 100 km altitude. Points on the polar axis (including the Earth's centre)
/// are handled explicitly: latitude ±90° (+90° for the centre), longitude 0°, no NaN. Points
/// within a few tens of kilometres of the Earth's centre (inside the ellipsoid's evolute) are not
/// meaningful geodetic positions and are only guaranteed to be finite.
pub fn ecef_to_geodetic(ecef: [f64; 3]) -> Geodetic {
    let [x, y, z] = ecef;
    let p_m = x.hypot(y);
    if p_m == 0.0 {
        // On the polar axis: longitude is arbitrary (0), latitude ±90°.
        let lat_deg = if z < 0.0 { -90.0 } else { 90.0 };
        return Geodetic {
            lat_deg,
            lon_deg: 0.0,
            alt_m: z.abs() - WGS84_B_M,
        };
    }
    let lon_rad = y.atan2(x);

    // Bowring: start from the parametric latitude of the point's geocentric direction.
    let mut beta_rad = z.atan2((1.0 - WGS84_F) * p_m);
    let mut lat_rad = 0.0_f64;
    for i in 0..MAX_BOWRING_ITERATIONS {
        let (sin_b, cos_b) = beta_rad.sin_cos();
        let next_lat_rad = (z + WGS84_EP2 * WGS84_B_M * sin_b * sin_b * sin_b)
            .atan2(p_m - WGS84_E2 * WGS84_A_M * cos_b * cos_b * cos_b);
        let converged = i > 0 && (next_lat_rad - lat_rad).abs() < BOWRING_TOLERANCE_RAD;
        lat_rad = next_lat_rad;
        if converged {
            break;
        }
        let (sin_l, cos_l) = lat_rad.sin_cos();
        beta_rad = ((1.0 - WGS84_F) * sin_l).atan2(cos_l);
    }

    // Height formula valid at every latitude (no division by cos φ near the poles).
    let (sin_lat, cos_lat) = lat_rad.sin_cos();
    let n_m = prime_vertical_radius_m(sin_lat);
    let alt_m = p_m * cos_lat + (z + WGS84_E2 * n_m * sin_lat) * sin_lat - n_m;
    Geodetic {
        lat_deg: lat_rad.to_degrees(),
        lon_deg: lon_rad.to_degrees(),
        alt_m,
    }
}

/// A local east-north-up tangent frame at a geodetic origin (e.g. the radar position).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnuFrame {
    /// The frame's origin.
    origin: Geodetic,
    /// The origin in ECEF, metres.
    origin_ecef: [f64; 3],
    /// Rows are the ECEF components of the east, north and up unit vectors (ECEF → ENU).
    rot: [[f64; 3]; 3],
}

impl EnuFrame {
    /// The ENU frame tangent to the ellipsoid normal at `origin`.
    pub fn new(origin: Geodetic) -> Self {
        let (sin_lat, cos_lat) = origin.lat_deg.to_radians().sin_cos();
        let (sin_lon, cos_lon) = origin.lon_deg.to_radians().sin_cos();
        let rot = [
            [-sin_lon, cos_lon, 0.0],
            [-sin_lat * cos_lon, -sin_lat * sin_lon, cos_lat],
            [cos_lat * cos_lon, cos_lat * sin_lon, sin_lat],
        ];
        Self {
            origin,
            origin_ecef: geodetic_to_ecef(origin),
            rot,
        }
    }

    /// The frame's geodetic origin.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// Geodetic → `[east, north, up]`, metres.
    pub fn to_enu(&self, g: Geodetic) -> [f64; 3] {
        self.ecef_to_enu(geodetic_to_ecef(g))
    }

    /// `[east, north, up]` (metres) → geodetic.
    pub fn from_enu(&self, enu: [f64; 3]) -> Geodetic {
        ecef_to_geodetic(self.enu_to_ecef(enu))
    }

    /// ECEF `[x, y, z]` → `[east, north, up]`, metres.
    pub fn ecef_to_enu(&self, ecef: [f64; 3]) -> [f64; 3] {
        let d = [
            ecef[0] - self.origin_ecef[0],
            ecef[1] - self.origin_ecef[1],
            ecef[2] - self.origin_ecef[2],
        ];
        self.rot
            .map(|row| row[0] * d[0] + row[1] * d[1] + row[2] * d[2])
    }

    /// `[east, north, up]` → ECEF `[x, y, z]`, metres.
    pub fn enu_to_ecef(&self, enu: [f64; 3]) -> [f64; 3] {
        let r = &self.rot;
        let mut out = self.origin_ecef;
        for (k, o) in out.iter_mut().enumerate() {
            // The inverse rotation is the transpose.
            *o += r[0][k] * enu[0] + r[1][k] * enu[1] + r[2][k] * enu[2];
        }
        out
    }
}

/// Compass heading (0 = north, clockwise, degrees) → ENU yaw (0 = east, counter-clockwise,
/// radians, wrapped to (−π, π]).
pub fn compass_deg_to_enu_rad(heading_deg: f64) -> f64 {
    wrap_angle(core::f64::consts::FRAC_PI_2 - heading_deg.to_radians())
}

/// ENU yaw (0 = east, counter-clockwise, radians) → compass heading (0 = north, clockwise,
/// degrees) in [0, 360).
pub fn enu_rad_to_compass_deg(yaw_rad: f64) -> f64 {
    let h_deg = (90.0 - yaw_rad.to_degrees()).rem_euclid(360.0);
    // `rem_euclid` can round a tiny negative remainder up to exactly 360.
    if h_deg >= 360.0 { h_deg - 360.0 } else { h_deg }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::{FRAC_PI_2, PI};
    use proptest::prelude::*;

    const MM: f64 = 1e-3;

    fn g(lat_deg: f64, lon_deg: f64, alt_m: f64) -> Geodetic {
        Geodetic {
            lat_deg,
            lon_deg,
            alt_m,
        }
    }

    fn assert_vec_close(got: [f64; 3], want: [f64; 3], tol: f64) {
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() < tol,
                "component {k}: got {got:?}, want {want:?}"
            );
        }
    }

    fn assert_geodetic_close(got: Geodetic, want: Geodetic, tol_deg: f64, tol_m: f64) {
        assert!(
            (got.lat_deg - want.lat_deg).abs() < tol_deg
                && (got.lon_deg - want.lon_deg).abs() < tol_deg
                && (got.alt_m - want.alt_m).abs() < tol_m,
            "got {got:?}, want {want:?}"
        );
    }

    #[test]
    fn analytic_points_to_ecef() {
        let b = WGS84_A_M * (1.0 - WGS84_F);
        assert_vec_close(
            geodetic_to_ecef(g(0.0, 0.0, 0.0)),
            [WGS84_A_M, 0.0, 0.0],
            MM,
        );
        assert_vec_close(geodetic_to_ecef(g(90.0, 0.0, 0.0)), [0.0, 0.0, b], MM);
        assert_vec_close(geodetic_to_ecef(g(-90.0, 0.0, 0.0)), [0.0, 0.0, -b], MM);
        assert_vec_close(
            geodetic_to_ecef(g(0.0, 90.0, 100.0)),
            [0.0, WGS84_A_M + 100.0, 0.0],
            MM,
        );
        // b from the published WGS84 value.
        assert!((b - 6_356_752.314_245).abs() < MM);
    }

    #[test]
    fn analytic_points_from_ecef() {
        let b = WGS84_A_M * (1.0 - WGS84_F);
        assert_geodetic_close(
            ecef_to_geodetic([WGS84_A_M, 0.0, 0.0]),
            g(0.0, 0.0, 0.0),
            1e-12,
            MM,
        );
        assert_geodetic_close(
            ecef_to_geodetic([0.0, WGS84_A_M + 100.0, 0.0]),
            g(0.0, 90.0, 100.0),
            1e-12,
            MM,
        );
        assert_geodetic_close(
            ecef_to_geodetic([0.0, 0.0, b + 5.0]),
            g(90.0, 0.0, 5.0),
            1e-12,
            MM,
        );
        assert_geodetic_close(
            ecef_to_geodetic([0.0, 0.0, -b - 5.0]),
            g(-90.0, 0.0, 5.0),
            1e-12,
            MM,
        );
    }

    #[test]
    fn poles_and_origin_have_no_nan() {
        let b = WGS84_A_M * (1.0 - WGS84_F);
        let centre = ecef_to_geodetic([0.0, 0.0, 0.0]);
        assert_eq!(centre, g(90.0, 0.0, -b));
        // Just off the polar axis.
        let near_pole = ecef_to_geodetic([1e-9, -1e-9, b]);
        assert!(near_pole.lat_deg.is_finite() && near_pole.lon_deg.is_finite());
        assert!((near_pole.lat_deg - 90.0).abs() < 1e-9 && near_pole.alt_m.abs() < MM);
        // Deep inside the Earth: meaningless but finite.
        for p in [
            [1.0, 0.0, 0.0],
            [1000.0, 2000.0, -3000.0],
            [30_000.0, 0.0, 1.0],
        ] {
            let q = ecef_to_geodetic(p);
            assert!(q.lat_deg.is_finite() && q.lon_deg.is_finite() && q.alt_m.is_finite());
        }
    }

    /// Reference values computed with PROJ 9.5.1 through pyproj 3.7.2,
    /// `Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)`.
    const PROJ_REFERENCE: [((f64, f64, f64), [f64; 3]); 4] = [
        (
            (60.1699, 24.9384, 25.0),
            [
                2_884_145.649_133_864,
                1_341_126.033_721_445_6,
                5_509_939.098_475_64,
            ],
        ),
        (
            (-33.8688, -70.6, 500.0),
            [
                1_761_051.068_388_927,
                -5_000_775.557_595_461,
                -3_534_651.034_438_096,
            ],
        ),
        (
            (78.2232, 15.6267, 10.0),
            [
                1_257_701.197_282_990_4,
                351_788.347_648_534_4,
                6_222_079.835_125_142,
            ],
        ),
        (
            (31.5, 35.4, -420.0),
            [
                4_436_637.857_154_462_5,
                3_152_954.411_099_734,
                3_313_067.568_163_347_4,
            ],
        ),
    ];

    #[test]
    fn proj_reference_geodetic_to_ecef() {
        for ((lat, lon, h), want) in PROJ_REFERENCE {
            assert_vec_close(geodetic_to_ecef(g(lat, lon, h)), want, MM);
        }
    }

    #[test]
    fn proj_reference_ecef_to_geodetic() {
        for ((lat, lon, h), ecef) in PROJ_REFERENCE {
            assert_geodetic_close(ecef_to_geodetic(ecef), g(lat, lon, h), 1e-9, MM);
        }
    }

    #[test]
    fn round_trip_extreme_altitudes_sub_tenth_mm() {
        for lat in [
            -90.0,
            -89.999_999,
            -60.0,
            -45.0,
            -0.5,
            0.0,
            1e-7,
            30.0,
            45.0,
            89.9,
            90.0,
        ] {
            for alt in [-10_000.0, -420.0, 0.0, 25.0, 10_000.0, 100_000.0] {
                let p = g(lat, 123.456, alt);
                let ecef = geodetic_to_ecef(p);
                let back = geodetic_to_ecef(ecef_to_geodetic(ecef));
                assert_vec_close(back, ecef, 1e-4);
                assert!((ecef_to_geodetic(ecef).alt_m - alt).abs() < 1e-4);
            }
        }
    }

    // Expected values computed with PROJ 9.5.1 (pyproj 3.7.2) through the pipeline
    // `axisswap order=2,1 | unitconvert deg→rad | cart ellps=WGS84 | topocentric ellps=WGS84
    // lat_0=60.1699 lon_0=24.9384 h_0=25`, and the 100 m-north latitude with
    // `Geod(ellps="WGS84").fwd(24.9384, 60.1699, az=0, dist=100)`.
    const HELSINKI: Geodetic = Geodetic {
        lat_deg: 60.1699,
        lon_deg: 24.9384,
        alt_m: 25.0,
    };

    #[test]
    fn enu_origin_is_zero() {
        let frame = EnuFrame::new(HELSINKI);
        assert_eq!(frame.origin(), HELSINKI);
        assert_vec_close(frame.to_enu(HELSINKI), [0.0, 0.0, 0.0], 1e-9);
    }

    #[test]
    fn enu_hundred_metres_north_matches_proj() {
        let frame = EnuFrame::new(HELSINKI);
        let north = g(60.170_797_543_782_626, 24.9384, 25.0);
        let enu = frame.to_enu(north);
        assert_vec_close(
            enu,
            [
                1.735e-10,
                100.000_391_624_608_67,
                -0.000_783_257_221_108_613_1,
            ],
            MM,
        );
        // Geometric cross-check: a 100 m meridian arc of radius M drops below the tangent
        // plane by ≈ s²/(2M) and its chord is shorter than the arc by ≈ s³/(24M²).
        let sin_lat = HELSINKI.lat_deg.to_radians().sin();
        let m_m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * sin_lat * sin_lat).powf(1.5);
        assert!((enu[2] + 100.0_f64.powi(2) / (2.0 * m_m)).abs() < 1e-5);
        assert!(enu[1] < 100.0 + 1e-3 && enu[1] > 99.999);
    }

    #[test]
    fn enu_general_offset_matches_proj() {
        let frame = EnuFrame::new(HELSINKI);
        let p = g(60.1669, 24.9484, 37.5);
        assert_vec_close(
            frame.to_enu(p),
            [
                555.190_284_104_750_4,
                -334.205_367_161_182_04,
                12.467_149_205_470_292,
            ],
            MM,
        );
    }

    #[test]
    fn enu_round_trips() {
        let frame = EnuFrame::new(g(-33.8688, -70.6, 500.0));
        for p in [
            g(-33.8688, -70.6, 500.0),
            g(-33.87, -70.59, 480.0),
            g(-33.80, -70.7, 1500.0),
        ] {
            assert_geodetic_close(frame.from_enu(frame.to_enu(p)), p, 1e-9, 1e-6);
        }
        for enu in [
            [0.0, 0.0, 0.0],
            [120.5, -33.25, 2.0],
            [-4000.0, 2500.0, -10.0],
        ] {
            assert_vec_close(frame.ecef_to_enu(frame.enu_to_ecef(enu)), enu, 1e-6);
        }
    }

    #[test]
    fn enu_axes_point_east_north_up_at_equator() {
        let frame = EnuFrame::new(g(0.0, 0.0, 0.0));
        // ECEF +y is east, +z is north and +x is up on the prime meridian at the equator.
        assert_vec_close(
            frame.ecef_to_enu([WGS84_A_M, 1.0, 0.0]),
            [1.0, 0.0, 0.0],
            1e-9,
        );
        assert_vec_close(
            frame.ecef_to_enu([WGS84_A_M, 0.0, 1.0]),
            [0.0, 1.0, 0.0],
            1e-9,
        );
        assert_vec_close(
            frame.ecef_to_enu([WGS84_A_M + 1.0, 0.0, 0.0]),
            [0.0, 0.0, 1.0],
            1e-9,
        );
    }

    #[test]
    fn compass_to_enu_cardinal_points() {
        assert!((compass_deg_to_enu_rad(0.0) - FRAC_PI_2).abs() < 1e-12);
        assert!(compass_deg_to_enu_rad(90.0).abs() < 1e-12);
        assert!((compass_deg_to_enu_rad(180.0) + FRAC_PI_2).abs() < 1e-12);
        let west = compass_deg_to_enu_rad(270.0);
        assert!(west > -PI && west <= PI);
        assert!((west.abs() - PI).abs() < 1e-12);
        assert!((compass_deg_to_enu_rad(360.0) - FRAC_PI_2).abs() < 1e-12);
        assert!((compass_deg_to_enu_rad(-90.0) - PI).abs() < 1e-12);
    }

    #[test]
    fn enu_to_compass_cardinal_points() {
        assert!(enu_rad_to_compass_deg(FRAC_PI_2).abs() < 1e-9);
        assert!((enu_rad_to_compass_deg(0.0) - 90.0).abs() < 1e-9);
        assert!((enu_rad_to_compass_deg(-FRAC_PI_2) - 180.0).abs() < 1e-9);
        assert!((enu_rad_to_compass_deg(PI) - 270.0).abs() < 1e-9);
        assert!((enu_rad_to_compass_deg(-PI) - 270.0).abs() < 1e-9);
        let h = enu_rad_to_compass_deg(FRAC_PI_2 + 1e-17);
        assert!((0.0..360.0).contains(&h));
    }

    #[test]
    fn compass_round_trip() {
        for i in 0..3600 {
            let h = f64::from(i) * 0.1;
            let back = enu_rad_to_compass_deg(compass_deg_to_enu_rad(h));
            let diff = (back - h).rem_euclid(360.0);
            assert!(diff.min(360.0 - diff) < 1e-9, "{h} -> {back}");
            assert!((0.0..360.0).contains(&back));
        }
    }

    proptest! {
        #[test]
        fn prop_geodetic_round_trip(
            lat in -90.0_f64..=90.0,
            lon in -180.0_f64..180.0,
            alt in -10_000.0_f64..=100_000.0,
        ) {
            let ecef = geodetic_to_ecef(g(lat, lon, alt));
            let back = ecef_to_geodetic(ecef);
            prop_assert!((back.alt_m - alt).abs() < 1e-4);
            prop_assert!((back.lat_deg - lat).abs() < 1e-9);
            let re = geodetic_to_ecef(back);
            for k in 0..3 {
                prop_assert!((re[k] - ecef[k]).abs() < 1e-4);
            }
        }

        #[test]
        fn prop_yaw_round_trip(yaw in -PI..=PI) {
            let back = compass_deg_to_enu_rad(enu_rad_to_compass_deg(yaw));
            prop_assert!(wrap_angle(back - yaw).abs() < 1e-12);
        }
    }
}
