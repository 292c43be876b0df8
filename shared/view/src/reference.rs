//! The target vehicle's reference when the viewer watches a replay of a dataset run
//! (`--dataset DIR --run NAME`): the run's target GNSS fixes read with `roadfuse-data`'s loader,
//! converted to the site ENU frame of the dataset's manifest (the same
//! [`roadfuse_data::convert::reference_track`] the evaluation scores against), and the position
//! interpolated at a track frame's stamp.

use std::path::Path;

use anyhow::{Context as _, Result, bail};
use roadfuse_data::convert::{reference_at, reference_track};
use roadfuse_data::csvio::{Mode, read_records};
use roadfuse_data::manifest::Manifest;
use roadfuse_data::records::TargetFix;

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
        Ok(Self {
            run: run.to_owned(),
            track,
        })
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
        };
        assert_eq!(r.at(10_000_000), Some((1.0, 11.0)));
        assert_eq!(r.at(20_000_000), Some((2.0, 12.0)));
        assert_eq!(r.at(-1), None);
        assert_eq!(r.at(600_000_000), None);
        // 480 ms between the last two fixes: too long a gap to interpolate.
        assert_eq!(r.at(100_000_000), None);
    }
}
