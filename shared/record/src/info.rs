//! What a recording says about its run beyond the sensor frames: the target vehicle's
//! reference positions ([`ReferencePoint`], the `/reference` channel) and the recording
//! metadata ([`RecordingInfo`]: the site origin, the dataset run and its segments, in the
//! `roadfuse.recording` metadata record). This module owns both types, their validation, the
//! metadata record's keys, and what a recording of a dataset run carries of it
//! ([`dataset_run`]); the binary layout of a reference point is in [`crate::encoding`].

use std::collections::BTreeMap;
use std::path::Path;

use roadfuse_data::convert::reference_track;
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::geodesy::{EnuFrame, Geodetic};
use roadfuse_data::manifest::{Manifest, Segment, Site, is_usable_name};
use roadfuse_data::recording::{RecordingError, find_run};
use roadfuse_data::records::TargetFix;

/// Metadata key of the site name (free text).
pub const META_SITE_NAME: &str = "site.name";
/// Metadata key of the site origin's WGS84 latitude, degrees (decimal text).
pub const META_SITE_LAT: &str = "site.origin_lat_deg";
/// Metadata key of the site origin's WGS84 longitude, degrees.
pub const META_SITE_LON: &str = "site.origin_lon_deg";
/// Metadata key of the site origin's ellipsoidal height, m.
pub const META_SITE_ALT: &str = "site.origin_alt_m";
/// Metadata key of the (first) radar's compass boresight, degrees.
pub const META_SITE_BORESIGHT: &str = "site.boresight_deg";
/// Metadata key of the dataset run the recording replayed.
pub const META_RUN: &str = "run.name";
/// Metadata key of the run's segments: a JSON array of `{"kind", "start_ns", "end_ns"}`.
pub const META_SEGMENTS: &str = "run.segments";

/// The target vehicle's reference position at one sample time, in the site ENU frame (what a
/// dataset's `target_gnss.csv` holds, converted to the site frame). Optional values are NaN
/// when absent.
///
/// Equality is bitwise (two absent values are equal).
#[derive(Debug, Clone, Copy)]
pub struct ReferencePoint {
    /// Sample time on the common time base, ns.
    pub stamp_ns: i64,
    /// East of the site origin, m.
    pub x_m: f64,
    /// North of the site origin, m.
    pub y_m: f64,
    /// Up from the site origin's tangent plane, m; NaN when unknown.
    pub up_m: f64,
    /// East velocity, m/s; NaN when unknown (then `vel_north_mps` is NaN too).
    pub vel_east_mps: f64,
    /// North velocity, m/s; NaN when unknown.
    pub vel_north_mps: f64,
}

impl PartialEq for ReferencePoint {
    fn eq(&self, other: &Self) -> bool {
        let f = |a: f64, b: f64| a.to_bits() == b.to_bits();
        self.stamp_ns == other.stamp_ns
            && f(self.x_m, other.x_m)
            && f(self.y_m, other.y_m)
            && f(self.up_m, other.up_m)
            && f(self.vel_east_mps, other.vel_east_mps)
            && f(self.vel_north_mps, other.vel_north_mps)
    }
}

/// What is wrong with a [`ReferencePoint`].
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// A required value is not finite, or an optional one is infinite.
    #[error("reference point: {field} = {value} is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// One velocity component is given and the other is not.
    #[error("reference point: vel_east_mps and vel_north_mps are given together or both NaN")]
    HalfVelocity,
}

impl ReferencePoint {
    /// A position-only point (height and velocity unknown).
    pub const fn at(stamp_ns: i64, x_m: f64, y_m: f64) -> Self {
        Self {
            stamp_ns,
            x_m,
            y_m,
            up_m: f64::NAN,
            vel_east_mps: f64::NAN,
            vel_north_mps: f64::NAN,
        }
    }

    /// Checks the values: finite position; height and velocity finite or absent (NaN), the two
    /// velocity components together.
    pub fn validate(&self) -> Result<(), ReferenceError> {
        for (field, value) in [("x_m", self.x_m), ("y_m", self.y_m)] {
            if !value.is_finite() {
                return Err(ReferenceError::NonFinite { field, value });
            }
        }
        for (field, value) in [
            ("up_m", self.up_m),
            ("vel_east_mps", self.vel_east_mps),
            ("vel_north_mps", self.vel_north_mps),
        ] {
            if value.is_infinite() {
                return Err(ReferenceError::NonFinite { field, value });
            }
        }
        if self.vel_east_mps.is_nan() != self.vel_north_mps.is_nan() {
            return Err(ReferenceError::HalfVelocity);
        }
        Ok(())
    }

    /// The velocity `(east, north)`, m/s, when known.
    pub fn velocity_mps(&self) -> Option<(f64, f64)> {
        (!self.vel_east_mps.is_nan()).then_some((self.vel_east_mps, self.vel_north_mps))
    }

    /// Ground speed, m/s, when the velocity is known.
    pub fn speed_mps(&self) -> Option<f64> {
        self.velocity_mps().map(|(e, n)| e.hypot(n))
    }

    /// Heading in ENU (0 = east, counter-clockwise), radians, when the velocity is known.
    pub fn heading_rad(&self) -> Option<f64> {
        self.velocity_mps().map(|(e, n)| n.atan2(e))
    }
}

/// The site a recording's positions are relative to: the WGS84 origin of its ENU frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SiteInfo {
    /// Free-text site name, if known.
    pub name: Option<String>,
    /// WGS84 latitude of the ENU origin, degrees, in [-90, 90].
    pub origin_lat_deg: f64,
    /// WGS84 longitude of the ENU origin, degrees, in [-180, 180].
    pub origin_lon_deg: f64,
    /// Ellipsoidal height of the ENU origin, m.
    pub origin_alt_m: f64,
    /// Compass direction the (first) radar faces, degrees in [0, 360), if known.
    pub boresight_deg: Option<f64>,
}

impl SiteInfo {
    /// A dataset's `[site]`.
    pub fn of_dataset(site: &Site) -> Self {
        Self {
            name: Some(site.name.clone()),
            origin_lat_deg: site.origin_lat_deg,
            origin_lon_deg: site.origin_lon_deg,
            origin_alt_m: site.origin_alt_m,
            boresight_deg: Some(site.boresight_deg),
        }
    }
}

/// The recording metadata beyond the file bookkeeping: what every file of a recording repeats
/// in its `roadfuse.recording` record. Everything is optional: a live recording without a
/// configured site has none of it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordingInfo {
    /// The site origin, when known (a dataset's `[site]`, or a live deployment's sensors file).
    pub site: Option<SiteInfo>,
    /// The dataset run the recording replayed.
    pub run: Option<String>,
    /// That run's segments (empty when unknown).
    pub segments: Vec<Segment>,
}

impl RecordingInfo {
    /// Every problem at once, each naming its metadata key; empty when the info is valid:
    /// latitude in [-90, 90], longitude in [-180, 180], finite height, boresight in [0, 360),
    /// a usable run name (`[A-Za-z0-9_-]`), segments with `end_ns > start_ns`.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(site) = &self.site {
            let range = |out: &mut Vec<String>, key: &str, v: f64, lo: f64, hi: f64| {
                if !(v.is_finite() && (lo..=hi).contains(&v)) {
                    out.push(format!(
                        "{key}: must be finite and in [{lo}, {hi}], got {v}"
                    ));
                }
            };
            range(&mut out, META_SITE_LAT, site.origin_lat_deg, -90.0, 90.0);
            range(&mut out, META_SITE_LON, site.origin_lon_deg, -180.0, 180.0);
            if !site.origin_alt_m.is_finite() {
                out.push(format!(
                    "{META_SITE_ALT}: must be finite, got {}",
                    site.origin_alt_m
                ));
            }
            if let Some(b) = site.boresight_deg
                && !(b.is_finite() && (0.0..360.0).contains(&b))
            {
                out.push(format!(
                    "{META_SITE_BORESIGHT}: must be in [0, 360), got {b}"
                ));
            }
        }
        if let Some(run) = &self.run
            && !is_usable_name(run)
        {
            out.push(format!(
                "{META_RUN}: {run:?} is not a run name (1 or more of A-Z a-z 0-9 _ -)"
            ));
        }
        for (i, s) in self.segments.iter().enumerate() {
            if s.end_ns <= s.start_ns {
                out.push(format!(
                    "{META_SEGMENTS}[{i}]: end_ns must be > start_ns ({} <= {})",
                    s.end_ns, s.start_ns
                ));
            }
        }
        out
    }

    /// The metadata entries of this info (none for what is absent).
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        if let Some(site) = &self.site {
            if let Some(name) = &site.name {
                m.insert(META_SITE_NAME.to_owned(), name.clone());
            }
            // `Display` of an f64 is the shortest text that parses back to the same value.
            m.insert(META_SITE_LAT.to_owned(), site.origin_lat_deg.to_string());
            m.insert(META_SITE_LON.to_owned(), site.origin_lon_deg.to_string());
            m.insert(META_SITE_ALT.to_owned(), site.origin_alt_m.to_string());
            if let Some(b) = site.boresight_deg {
                m.insert(META_SITE_BORESIGHT.to_owned(), b.to_string());
            }
        }
        if let Some(run) = &self.run {
            m.insert(META_RUN.to_owned(), run.clone());
        }
        if !self.segments.is_empty() {
            // Plain enums and integers: serialisation cannot fail; should it ever, the key is
            // left out and the reader sees no segments.
            if let Ok(text) = serde_json::to_string(&self.segments) {
                m.insert(META_SEGMENTS.to_owned(), text);
            }
        }
        m
    }

    /// Reads the info back from a metadata record's entries (other keys are ignored). Every
    /// problem is listed, each naming its key.
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Result<Self, Vec<String>> {
        let mut problems = Vec::new();
        let mut number = |key: &str| -> Option<f64> {
            let text = m.get(key)?;
            match text.trim().parse::<f64>() {
                Ok(v) if v.is_finite() => Some(v),
                _ => {
                    problems.push(format!("{key}: {text:?} is not a finite number"));
                    None
                }
            }
        };
        let lat = number(META_SITE_LAT);
        let lon = number(META_SITE_LON);
        let alt = number(META_SITE_ALT);
        let boresight_deg = number(META_SITE_BORESIGHT);
        let present = [META_SITE_LAT, META_SITE_LON, META_SITE_ALT]
            .iter()
            .filter(|k| m.contains_key(**k))
            .count();
        let site = match (lat, lon, alt) {
            (Some(origin_lat_deg), Some(origin_lon_deg), Some(origin_alt_m)) => Some(SiteInfo {
                name: m.get(META_SITE_NAME).cloned(),
                origin_lat_deg,
                origin_lon_deg,
                origin_alt_m,
                boresight_deg,
            }),
            _ => {
                if (1..3).contains(&present) {
                    problems.push(format!(
                        "{META_SITE_LAT}, {META_SITE_LON}, {META_SITE_ALT}: the site origin needs all three"
                    ));
                }
                None
            }
        };
        let segments = match m.get(META_SEGMENTS) {
            None => Vec::new(),
            Some(text) => match serde_json::from_str::<Vec<Segment>>(text) {
                Ok(s) => s,
                Err(e) => {
                    problems.push(format!("{META_SEGMENTS}: {e}"));
                    Vec::new()
                }
            },
        };
        let info = Self {
            site,
            run: m.get(META_RUN).cloned(),
            segments,
        };
        problems.extend(info.problems());
        if problems.is_empty() {
            Ok(info)
        } else {
            Err(problems)
        }
    }
}

/// What a recording of a dataset run carries besides its frames: the metadata (the dataset's
/// site, the run's name and segments) and the run's target reference in the site ENU frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetRun {
    /// Site, run and segments.
    pub info: RecordingInfo,
    /// One point per fix of the run's `target_gnss.csv`, in file order.
    pub reference: Vec<ReferencePoint>,
}

/// Reads run `run` of the dataset folder `dataset`: its manifest's site and segments, and its
/// target GNSS (strictly) converted to the site frame as the experiments do
/// ([`reference_track`]: east and north), with the height above the origin's tangent plane
/// and the fixes' ENU velocity. Errors name the dataset file or the run.
pub fn dataset_run(dataset: &Path, run: &str) -> Result<DatasetRun, RecordingError> {
    let manifest = Manifest::load(dataset)?;
    let found = find_run(&manifest, run)?;
    let (fixes, _) =
        read_records::<TargetFix>(&dataset.join(found.target_gnss_path()), Mode::Strict)?;
    let site = &manifest.site;
    let frame = EnuFrame::new(Geodetic {
        lat_deg: site.origin_lat_deg,
        lon_deg: site.origin_lon_deg,
        alt_m: site.origin_alt_m,
    });
    let reference = reference_track(site, &fixes)
        .into_iter()
        .zip(&fixes)
        .map(|((stamp_ns, x_m, y_m), fix)| ReferencePoint {
            stamp_ns,
            x_m,
            y_m,
            up_m: frame.to_enu(Geodetic {
                lat_deg: fix.lat_deg,
                lon_deg: fix.lon_deg,
                alt_m: fix.alt_m,
            })[2],
            vel_east_mps: fix.vel_east_mps,
            vel_north_mps: fix.vel_north_mps,
        })
        .collect();
    Ok(DatasetRun {
        info: RecordingInfo {
            site: Some(SiteInfo::of_dataset(site)),
            run: Some(found.name.clone()),
            segments: found.segments.clone(),
        },
        reference,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_data::manifest::SegmentKind;

    #[test]
    fn metadata_round_trips_and_bad_entries_are_named() {
        let info = RecordingInfo {
            site: Some(SiteInfo {
                name: Some("Hervanta".into()),
                origin_lat_deg: 61.449_123_456_789_01,
                origin_lon_deg: -23.1,
                origin_alt_m: 152.25,
                boresight_deg: Some(247.5),
            }),
            run: Some("eval-01".into()),
            segments: vec![Segment {
                kind: SegmentKind::Depart,
                start_ns: -5,
                end_ns: 9_000_000_000_000,
            }],
        };
        let back = RecordingInfo::from_metadata(&info.to_metadata()).expect("valid");
        assert_eq!(back, info);
        assert_eq!(
            RecordingInfo::from_metadata(&BTreeMap::new()).expect("empty"),
            RecordingInfo::default()
        );
        let mut m = info.to_metadata();
        m.insert(META_SITE_LAT.into(), "north".into());
        m.insert(META_SITE_BORESIGHT.into(), "360".into());
        m.insert(META_SEGMENTS.into(), "[{\"kind\":\"sideways\"}]".into());
        m.insert(META_RUN.into(), "a b".into());
        let problems = RecordingInfo::from_metadata(&m).expect_err("bad");
        for key in [META_SITE_LAT, META_SEGMENTS, META_RUN] {
            assert!(problems.iter().any(|p| p.starts_with(key)), "{problems:?}");
        }
    }

    #[test]
    fn reference_points_are_validated() {
        assert!(ReferencePoint::at(0, 1.0, 2.0).validate().is_ok());
        assert!(ReferencePoint::at(0, f64::NAN, 2.0).validate().is_err());
        let mut p = ReferencePoint::at(0, 1.0, 2.0);
        p.vel_east_mps = 3.0;
        assert_eq!(p.validate(), Err(ReferenceError::HalfVelocity));
        p.vel_north_mps = 4.0;
        assert_eq!(p.speed_mps(), Some(5.0));
        p.up_m = f64::INFINITY;
        assert!(p.validate().is_err());
    }
}
