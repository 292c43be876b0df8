//! The tracker document (`config/tracker.toml`): track-table limits, new-track priors and
//! association options (paper, Methods, "Track Management", "Measurement-to-Track
//! Association").

use serde::{Deserialize, Serialize};

use super::errors::{Check, ConfigErrors, parse_validated};

/// Track-table limits (`[limits]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Hits at which a tentative track is confirmed (paper: 1).
    pub confirm_hits: u32,
    /// A track is deleted when its consecutive misses exceed this (paper: 50, about 5 s).
    pub max_misses: u32,
    /// Track-table capacity; births beyond it are dropped and counted.
    pub max_tracks: usize,
    /// Detections used from one batch; the rest are dropped and counted.
    pub max_detections_per_batch: usize,
    /// Batches (sensor frames) accepted in one step.
    pub max_batches_per_step: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            confirm_hits: 1,
            max_misses: 50,
            max_tracks: 1024,
            max_detections_per_batch: 1024,
            max_batches_per_step: 32,
        }
    }
}

/// Prior variances of a new track (`[init]`; paper, "Track Management").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitPriors {
    /// Position variance, m². Absent: the detection's own measurement covariance.
    pub position_var_m2: Option<f64>,
    /// Speed variance when the speed comes from the sensor, (m/s)².
    pub speed_var_m2ps2: f64,
    /// Heading variance when the heading comes from the sensor, rad².
    pub yaw_var_rad2: f64,
    /// Speed variance when the speed is unknown (initialised to 0), (m/s)².
    pub unknown_speed_var_m2ps2: f64,
    /// Heading variance when the heading is unknown (initialised to 0), rad².
    pub unknown_yaw_var_rad2: f64,
    /// Yaw-rate variance (initialised to 0), (rad/s)².
    pub yaw_rate_var_rad2ps2: f64,
}

impl Default for InitPriors {
    fn default() -> Self {
        Self {
            position_var_m2: None,
            speed_var_m2ps2: 4.0,
            yaw_var_rad2: 0.25,
            unknown_speed_var_m2ps2: 100.0,
            unknown_yaw_var_rad2: core::f64::consts::PI * core::f64::consts::PI,
            yaw_rate_var_rad2ps2: 0.25,
        }
    }
}

/// The order in which gated pairs are assigned (`[association] cost`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AssociationCost {
    /// By `d² = νᵀS⁻¹ν`, as the paper writes it ("Measurement-to-Track Association").
    Mahalanobis,
    /// By the negative log-likelihood `d² + ln det S`. With `d²` alone a track with a large
    /// covariance (a radar-born track with σ_r = 9 m) looks closer to every detection than a
    /// converged one and takes the LiDAR detections of the vehicle that track already follows;
    /// the `ln det S` term charges for that spread. The gate is still `d² ≤ γ`.
    #[default]
    Likelihood,
}

/// Association options (`[association]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AssociationOptions {
    /// The assignment order of the gated pairs.
    pub cost: AssociationCost,
    /// Spatial gating (a grid lookup; the same assignments as brute force) is used from this
    /// many track × detection pairs per batch on; 0 always, a huge value never.
    pub spatial_min_pairs: usize,
}

impl Default for AssociationOptions {
    fn default() -> Self {
        Self {
            cost: AssociationCost::default(),
            spatial_min_pairs: 4096,
        }
    }
}

/// Largest `limits.max_batches_per_step` any roadfuse process accepts: the scheduler hands a
/// step's frames to the tracker from a stack array of this many entries
/// (`roadfuse_runtime::scheduler::MAX_BATCHES_PER_STEP_LIMIT` is this constant). Defined here so
/// that the configuration check and the process that enforces it cannot disagree.
pub const MAX_BATCHES_PER_STEP: usize = 128;

/// The tracker document.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerFile {
    /// Track-table limits.
    pub limits: Limits,
    /// New-track priors.
    pub init: InitPriors,
    /// Association options.
    pub association: AssociationOptions,
}

impl TrackerFile {
    /// Parses and validates a tracker document.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ConfigErrors> {
        parse_validated(text, origin, Self::validate)
    }

    /// Checks limits and priors; all problems at once.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigErrors> {
        let mut c = Check::new(origin);
        let l = &self.limits;
        c.int_range("limits.confirm_hits", l.confirm_hits.into(), 1, 1000);
        c.int_range("limits.max_misses", l.max_misses.into(), 0, 1_000_000);
        c.int_range("limits.max_tracks", l.max_tracks as u64, 1, 1 << 20);
        c.int_range(
            "limits.max_detections_per_batch",
            l.max_detections_per_batch as u64,
            1,
            1 << 16,
        );
        c.int_range(
            "limits.max_batches_per_step",
            l.max_batches_per_step as u64,
            1,
            MAX_BATCHES_PER_STEP as u64,
        );
        let p = &self.init;
        if let Some(v) = p.position_var_m2 {
            c.positive("init.position_var_m2", v, 1e6);
        }
        c.positive("init.speed_var_m2ps2", p.speed_var_m2ps2, 1e6);
        c.positive("init.yaw_var_rad2", p.yaw_var_rad2, 1e3);
        c.positive(
            "init.unknown_speed_var_m2ps2",
            p.unknown_speed_var_m2ps2,
            1e6,
        );
        c.positive("init.unknown_yaw_var_rad2", p.unknown_yaw_var_rad2, 1e3);
        c.positive("init.yaw_rate_var_rad2ps2", p.yaw_rate_var_rad2ps2, 1e3);
        c.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_keys_are_refused_with_position() {
        let e = TrackerFile::from_toml("[limits]\nmax_mises = 3\n", "tracker.toml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("tracker.toml"), "{msg}");
        assert!(msg.contains("max_mises"), "{msg}");
        assert!(msg.contains("line 2"), "{msg}");
    }

    #[test]
    fn tracker_limits_and_priors_are_range_checked_together() {
        let text = "[limits]\nconfirm_hits = 0\nmax_tracks = 0\n[init]\nyaw_var_rad2 = -1.0\n";
        let e = TrackerFile::from_toml(text, "t.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "limits.confirm_hits",
                "limits.max_tracks",
                "init.yaw_var_rad2"
            ]
        );
    }

    #[test]
    fn batches_per_step_is_limited_to_what_the_scheduler_holds() {
        // The scheduler refuses more than 128 batches per step; validate must say so first
        // (issue 11, defect 8: 200 passed `validate` and then stopped the tracker).
        let e =
            TrackerFile::from_toml("[limits]\nmax_batches_per_step = 200\n", "t.toml").unwrap_err();
        assert_eq!(e.0.len(), 1);
        assert_eq!(e.0[0].key, "limits.max_batches_per_step");
        assert!(e.to_string().contains("128"), "{e}");
        let ok = format!("[limits]\nmax_batches_per_step = {MAX_BATCHES_PER_STEP}\n");
        assert!(TrackerFile::from_toml(&ok, "t.toml").is_ok());
    }
}
