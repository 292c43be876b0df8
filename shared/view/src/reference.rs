//! The target vehicle's reference when the viewer watches a replay of a dataset run
//! (`--dataset DIR --run NAME`): the run's target GNSS fixes read with `roadfuse-data`'s loader,
//! converted to the site ENU frame of the dataset's manifest (the same
//! [`roadfuse_data::convert::reference_track`] the evaluation scores against), and the position
//! interpolated at a track frame's stamp; and the connected vehicle's pose from the run's CV
//! GNSS/INS (where its LiDAR is), interpolated the same way.

use std::path::Path;

use anyhow::{Context as _, Result, bail};
use roadfuse_data::convert::{reference_at, reference_track};
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::geodesy::{EnuFrame, Geodetic};
use roadfuse_data::manifest::Manifest;
use roadfuse_data::records::{CvPose, TargetFix};

/// Largest gap between two GNSS fixes the reference is interpolated across, ns (the
/// evaluation's bound: the 50 Hz fixes are 20 ms apart).
pub const MAX_GAP_NS: i64 = 100_000_000;

/// A run's reference trajectory in the site ENU frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// The run's name.
    pub run: String,
    /// `(t_ns, east_m, north_m)` per fix, in time order.
    pub track: Vec<(i64, f64, f64)>,
    /// The connected vehicle's pose `(t_ns, east_m, north_m, yaw_rad)` (ENU yaw of its body x
    /// axis), in time order; empty when the run has no readable CV GNSS file.
    pub cv: Vec<(i64, f64, f64, f64)>,
}

impl Reference {
    /// Loads run `run` of the dataset in `dataset`; the error names `--dataset` or `--run`.
    pub fn load(dataset: &Path, run: &str) -> Result<Self> {
        let manifest = Manifest::load(dataset)
            .with_context(|| format!("--dataset {}: loading the manifest", dataset.display()))?;
        let Some(r) = manifest.runs.iter().find(|r| r.name == run) else {
            let names: Vec<&str> = manifest.runs.iter().map(|r| r.name.as_str()).collect();
            bail!(
                "--run {run:?}: {} has no such run (it has {})",
                dataset.display(),
                names.join(", ")
            );
        };
        let path = dataset.join(r.target_gnss_path());
        let (fixes, _) = read_records::<TargetFix>(&path, Mode::Strict)
            .with_context(|| format!("--run {run}: reading the target GNSS {}", path.display()))?;
        let mut track = reference_track(&manifest.site, &fixes);
        track.sort_by_key(|p| p.0);
        let cv_path = dataset.join(r.cv_gnss_path());
        let cv = match read_records::<CvPose>(&cv_path, Mode::Strict) {
            Ok((poses, _)) => {
                let site = &manifest.site;
                let enu = EnuFrame::new(Geodetic {
                    lat_deg: site.origin_lat_deg,
                    lon_deg: site.origin_lon_deg,
                    alt_m: site.origin_alt_m,
                });
                let mut cv: Vec<_> = poses
                    .iter()
                    .map(|p| {
                        let e = enu.to_enu(Geodetic {
                            lat_deg: p.lat_deg,
                            lon_deg: p.lon_deg,
                            alt_m: p.alt_m,
                        });
                        (
                            p.t_ns,
                            e[0],
                            e[1],
                            crate::convert::compass_to_yaw_rad(p.heading_deg),
                        )
                    })
                    .collect();
                cv.sort_by_key(|p| p.0);
                cv
            }
            Err(e) => {
                tracing::warn!("--run {run}: no CV pose ({e}); the CV is not drawn");
                Vec::new()
            }
        };
        Ok(Self {
            run: run.to_owned(),
            track,
            cv,
        })
    }

    /// The CV's pose `(east_m, north_m, yaw_rad)` at `t_ns`: position linear between samples,
    /// yaw along the shorter way round; `None` outside the samples or across a gap longer than
    /// [`MAX_GAP_NS`].
    pub fn cv_at(&self, t_ns: i64) -> Option<(f64, f64, f64)> {
        let i = self.cv.partition_point(|p| p.0 < t_ns);
        let b = *self.cv.get(i)?;
        if b.0 == t_ns {
            return Some((b.1, b.2, b.3));
        }
        let a = *self.cv.get(i.checked_sub(1)?)?;
        if b.0 - a.0 > MAX_GAP_NS {
            return None;
        }
        let w = (t_ns - a.0) as f64 / (b.0 - a.0) as f64;
        let turn = (b.3 - a.3 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        Some((a.1 + w * (b.1 - a.1), a.2 + w * (b.2 - a.2), a.3 + w * turn))
    }

    /// The reference position at `t_ns` (linear between fixes), `None` outside the run or
    /// across a gap longer than [`MAX_GAP_NS`].
    pub fn at(&self, t_ns: i64) -> Option<(f64, f64)> {
        reference_at(&self.track, t_ns, MAX_GAP_NS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_position_is_interpolated_between_fixes_and_absent_outside() {
        let r = Reference {
            run: "r".into(),
            track: vec![
                (0, 0.0, 10.0),
                (20_000_000, 2.0, 12.0),
                (500_000_000, 9.0, 9.0),
            ],
            cv: vec![(0, 1.0, 1.0, 3.0), (50_000_000, 2.0, 3.0, -3.0)],
        };
        assert_eq!(r.at(10_000_000), Some((1.0, 11.0)));
        assert_eq!(r.at(20_000_000), Some((2.0, 12.0)));
        assert_eq!(r.at(-1), None);
        assert_eq!(r.at(600_000_000), None);
        // 480 ms between the last two fixes: too long a gap to interpolate.
        assert_eq!(r.at(100_000_000), None);
        // Half way from yaw 3 to −3 rad the short way (through ±π): 3 + (2π − 6)/2.
        let (e, n, yaw) = r.cv_at(25_000_000).expect("inside");
        assert_eq!((e, n), (1.5, 2.0));
        assert!(
            (yaw - (3.0 + (std::f64::consts::TAU - 6.0) / 2.0)).abs() < 1e-12,
            "{yaw}"
        );
        assert_eq!(r.cv_at(60_000_000), None);
    }
}
