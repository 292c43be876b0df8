//! Row types of the per-run CSV files, in the sensors' native frames (see
//! `docs/dataset-format.md`). Times are integer nanoseconds: `t_ns` on the common time base (the
//! CV GNSS time, paper "Temporal and Spatial Calibration"), `t_radar_ns` on the radar's own clock.
//! Angles named `*_deg` are compass headings (0 = north, clockwise, degrees); `*_rad` in the CV
//! body frame are mathematical (counter-clockwise from the x axis).

use serde::{Deserialize, Serialize};

/// One object as the roadside radar reports it (`radar.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RadarObject {
    /// Scan time on the radar's clock, ns. All objects of one scan share it.
    pub t_radar_ns: i64,
    /// The radar's object id.
    pub object_id: u32,
    /// WGS84 latitude, degrees.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees.
    pub lon_deg: f64,
    /// Reported ground speed, m/s.
    pub speed_mps: f64,
    /// Reported compass heading, degrees (0 = north, clockwise).
    pub heading_deg: f64,
}

/// One LiDAR object detection on the CV (`lidar.csv`), in the CV body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LidarDetection {
    /// Frame time on the common time base, ns. All detections of one frame share it.
    pub t_ns: i64,
    /// Forward of the CV reference point, m.
    pub x_m: f64,
    /// Left of the CV reference point, m.
    pub y_m: f64,
    /// Object yaw in the body frame, rad (counter-clockwise from forward).
    pub yaw_rad: f64,
    /// Object box length, m.
    pub length_m: f64,
    /// Object box width, m.
    pub width_m: f64,
    /// Detector confidence in [0, 1].
    pub confidence: f64,
}

/// One CV GNSS/INS pose sample at 50 Hz (`cv_gnss.csv`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CvPose {
    /// Time on the common time base, ns.
    pub t_ns: i64,
    /// WGS84 latitude, degrees.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees.
    pub lon_deg: f64,
    /// Ellipsoidal height, m.
    pub alt_m: f64,
    /// Compass heading of the body x axis, degrees (0 = north, clockwise).
    pub heading_deg: f64,
    /// Ground speed, m/s.
    pub speed_mps: f64,
}

/// One target-vehicle GNSS sample at 50 Hz (`target_gnss.csv`): the evaluation reference, read
/// only by evaluation and calibration, never by the trackers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TargetFix {
    /// Time on the common time base, ns.
    pub t_ns: i64,
    /// WGS84 latitude, degrees.
    pub lat_deg: f64,
    /// WGS84 longitude, degrees.
    pub lon_deg: f64,
    /// Ellipsoidal height, m.
    pub alt_m: f64,
    /// East velocity, m/s.
    pub vel_east_mps: f64,
    /// North velocity, m/s.
    pub vel_north_mps: f64,
}

/// A row type with a time column, the columns that must be finite, and its file's default name.
pub trait Record: Serialize + for<'de> Deserialize<'de> + Copy {
    /// Default file name inside a run folder.
    const FILE: &'static str;
    /// Header row, in order.
    const COLUMNS: &'static [&'static str];
    /// Name of the time column.
    const TIME_COLUMN: &'static str;
    /// The row's time, ns.
    fn time_ns(&self) -> i64;
    /// The floating-point fields as (column, value), for the finiteness check.
    fn floats(&self) -> Vec<(&'static str, f64)>;
}

impl Record for RadarObject {
    const FILE: &'static str = "radar.csv";
    const COLUMNS: &'static [&'static str] = &[
        "t_radar_ns",
        "object_id",
        "lat_deg",
        "lon_deg",
        "speed_mps",
        "heading_deg",
    ];
    const TIME_COLUMN: &'static str = "t_radar_ns";
    fn time_ns(&self) -> i64 {
        self.t_radar_ns
    }
    fn floats(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("lat_deg", self.lat_deg),
            ("lon_deg", self.lon_deg),
            ("speed_mps", self.speed_mps),
            ("heading_deg", self.heading_deg),
        ]
    }
}

impl Record for LidarDetection {
    const FILE: &'static str = "lidar.csv";
    const COLUMNS: &'static [&'static str] = &[
        "t_ns",
        "x_m",
        "y_m",
        "yaw_rad",
        "length_m",
        "width_m",
        "confidence",
    ];
    const TIME_COLUMN: &'static str = "t_ns";
    fn time_ns(&self) -> i64 {
        self.t_ns
    }
    fn floats(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("x_m", self.x_m),
            ("y_m", self.y_m),
            ("yaw_rad", self.yaw_rad),
            ("length_m", self.length_m),
            ("width_m", self.width_m),
            ("confidence", self.confidence),
        ]
    }
}

impl Record for CvPose {
    const FILE: &'static str = "cv_gnss.csv";
    const COLUMNS: &'static [&'static str] = &[
        "t_ns",
        "lat_deg",
        "lon_deg",
        "alt_m",
        "heading_deg",
        "speed_mps",
    ];
    const TIME_COLUMN: &'static str = "t_ns";
    fn time_ns(&self) -> i64 {
        self.t_ns
    }
    fn floats(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("lat_deg", self.lat_deg),
            ("lon_deg", self.lon_deg),
            ("alt_m", self.alt_m),
            ("heading_deg", self.heading_deg),
            ("speed_mps", self.speed_mps),
        ]
    }
}

impl Record for TargetFix {
    const FILE: &'static str = "target_gnss.csv";
    const COLUMNS: &'static [&'static str] = &[
        "t_ns",
        "lat_deg",
        "lon_deg",
        "alt_m",
        "vel_east_mps",
        "vel_north_mps",
    ];
    const TIME_COLUMN: &'static str = "t_ns";
    fn time_ns(&self) -> i64 {
        self.t_ns
    }
    fn floats(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("lat_deg", self.lat_deg),
            ("lon_deg", self.lon_deg),
            ("alt_m", self.alt_m),
            ("vel_east_mps", self.vel_east_mps),
            ("vel_north_mps", self.vel_north_mps),
        ]
    }
}
