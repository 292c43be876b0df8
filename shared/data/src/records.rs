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

/// Implements [`Record`] from the one list of a row type's columns, in file and struct order:
/// the time column, the other integer columns, then the floating-point ones (which are the
/// finiteness-checked [`Record::floats`]).
macro_rules! record {
    ($row:ty, $file:literal, time: $time:ident, ints: [$($int:ident),*], floats: [$($float:ident),+]) => {
        impl Record for $row {
            const FILE: &'static str = $file;
            const COLUMNS: &'static [&'static str] =
                &[stringify!($time), $(stringify!($int),)* $(stringify!($float)),+];
            const TIME_COLUMN: &'static str = stringify!($time);
            fn time_ns(&self) -> i64 {
                self.$time
            }
            fn floats(&self) -> Vec<(&'static str, f64)> {
                vec![$((stringify!($float), self.$float)),+]
            }
        }
    };
}

record!(RadarObject, "radar.csv", time: t_radar_ns, ints: [object_id],
    floats: [lat_deg, lon_deg, speed_mps, heading_deg]);
record!(LidarDetection, "lidar.csv", time: t_ns, ints: [],
    floats: [x_m, y_m, yaw_rad, length_m, width_m, confidence]);
record!(CvPose, "cv_gnss.csv", time: t_ns, ints: [],
    floats: [lat_deg, lon_deg, alt_m, heading_deg, speed_mps]);
record!(TargetFix, "target_gnss.csv", time: t_ns, ints: [],
    floats: [lat_deg, lon_deg, alt_m, vel_east_mps, vel_north_mps]);

#[cfg(test)]
mod tests {
    use super::*;

    /// The header the CSV writer derives from the struct's fields, split.
    fn serde_columns<R: Record>(row: R) -> Vec<String> {
        let mut w = csv::Writer::from_writer(Vec::new());
        w.serialize(row).expect("serialize");
        let bytes = w.into_inner().expect("flush");
        let text = String::from_utf8(bytes).expect("utf-8");
        let header = text.lines().next().unwrap_or("");
        header.split(',').map(str::to_owned).collect()
    }

    fn check<R: Record>(row: R, non_floats: usize) {
        assert_eq!(serde_columns(row), R::COLUMNS, "{}", R::FILE);
        assert_eq!(R::COLUMNS[0], R::TIME_COLUMN);
        let floats: Vec<&str> = row.floats().iter().map(|(c, _)| *c).collect();
        assert_eq!(floats, R::COLUMNS[non_floats..], "{}", R::FILE);
    }

    #[test]
    fn columns_are_the_struct_fields_in_order_and_the_floats_their_tail() {
        check(
            RadarObject {
                t_radar_ns: 1,
                object_id: 2,
                lat_deg: 3.0,
                lon_deg: 4.0,
                speed_mps: 5.0,
                heading_deg: 6.0,
            },
            2,
        );
        check(
            LidarDetection {
                t_ns: 1,
                x_m: 2.0,
                y_m: 3.0,
                yaw_rad: 4.0,
                length_m: 5.0,
                width_m: 6.0,
                confidence: 0.5,
            },
            1,
        );
        let pose = CvPose {
            t_ns: 1,
            lat_deg: 2.0,
            lon_deg: 3.0,
            alt_m: 4.0,
            heading_deg: 5.0,
            speed_mps: 6.0,
        };
        check(pose, 1);
        let fix = TargetFix {
            t_ns: 1,
            lat_deg: 2.0,
            lon_deg: 3.0,
            alt_m: 4.0,
            vel_east_mps: 5.0,
            vel_north_mps: 6.0,
        };
        check(fix, 1);
    }
}
