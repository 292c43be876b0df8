//! The tracker document (`config/tracker.toml`): track-table limits, new-track priors,
//! association options and the fusion timing (paper, Methods, "Track Management",
//! "Measurement-to-Track Association", "Handling of Partial and Missing Observations"), and the
//! options beyond the paper: coasting, and the confirmation rule (`[confirmation]`: the paper's
//! hit count, M-of-N, or the SPRT track score; [`crate::deleter`]).
//!
//! The timing mode lives here, in `[fusion]`, rather than in the method tables: it is a property
//! of how the tracker treats measurement stamps, shared by every method and tune (a tune is a
//! column of the paper's tables and stays exactly that), and one switch reproduces the paper's
//! quantised behaviour for every method at once.

use serde::{Deserialize, Serialize};

use super::errors::{Check, ConfigErrors, parse_validated};
use crate::imm::ImmOptions;

/// Track-table limits (`[limits]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Hits at which a tentative track is confirmed (paper: 1; `[confirmation] rule = "hits"`).
    pub confirm_hits: u32,
    /// A track is deleted when its consecutive misses exceed this (paper: 50, about 5 s; the
    /// `hits` and `m_of_n` rules).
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

/// How the gated pairs of a sensor batch are assigned one to one (`[association] assignment`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AssignmentMethod {
    /// Greedy in ascending cost, as the paper does it ("Measurement-to-Track Association"):
    /// the cheapest gated pair is taken first, then the cheapest left, and so on.
    #[default]
    Greedy,
    /// Global nearest neighbour: among the one-to-one assignments of gated pairs, one with the
    /// most pairs and then the least total cost (solved exactly per connected component of the
    /// gating graph, see [`crate::associator`]). Not in the paper.
    Optimal,
    /// Global nearest neighbour priced by likelihood: the least total of `d² + ln det S − K`
    /// over the assigned pairs, a pair taken only when it costs less than `K`, the price of
    /// leaving a track without the detection: `K = 2 ln(P_D / ((1 − P_D) 2π β_FA))` from the
    /// sensor's declared `p_detect` and `clutter_per_m2` (the pair's likelihood ratio against
    /// a miss and a false detection, Blackman & Popoli 6.2). Unlike `optimal` it never forces a
    /// worse pair to make room for one more; needs `cost = "likelihood"`. Not in the paper.
    Gnn,
}

impl AssignmentMethod {
    /// The name used in the file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Greedy => "greedy",
            Self::Optimal => "optimal",
            Self::Gnn => "gnn",
        }
    }
}

/// Association options (`[association]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AssociationOptions {
    /// The assignment order of the gated pairs.
    pub cost: AssociationCost,
    /// Greedy (the paper's) or optimal (global nearest neighbour) assignment.
    pub assignment: AssignmentMethod,
    /// Spatial gating (a grid lookup; the same assignments as brute force) is used from this
    /// many track × detection pairs per batch on; 0 always, a huge value never.
    pub spatial_min_pairs: usize,
}

impl Default for AssociationOptions {
    fn default() -> Self {
        Self {
            cost: AssociationCost::default(),
            assignment: AssignmentMethod::default(),
            spatial_min_pairs: 4096,
        }
    }
}

/// When the detections of a step are taken to be observed (`[fusion] timing`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Timing {
    /// Every detection of a step is treated as observed at the step stamp t_k: tracks are
    /// predicted to t_k once and every batch is fused there (the paper predicts to the radar
    /// time step and associates there). The default, so the paper's tables reproduce.
    #[default]
    Quantised,
    /// Every batch is fused at its own stamp: batches are applied in stamp order, each track
    /// predicted from its own time of estimate to the batch stamp first; the AEKF averages only
    /// batches within `same_instant_ns` of each other and otherwise updates sequentially (paper,
    /// "Handling of Partial and Missing Observations"); tracks are reported at t_k as a
    /// prediction that leaves the track state at its last update.
    Exact,
}

impl Timing {
    /// The name used in the file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Quantised => "quantised",
            Self::Exact => "exact",
        }
    }
}

/// Largest `[fusion] same_instant_ns`: 1 s.
pub const MAX_SAME_INSTANT_NS: u64 = 1_000_000_000;

/// Fusion timing options (`[fusion]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionOptions {
    /// Quantised to the step (the paper's, the default) or exact per batch stamp.
    pub timing: Timing,
    /// Exact timing, AEKF: batches whose stamps are at most this far from the first stamp of
    /// their group are one instant and are averaged into one update; batches further apart are
    /// applied sequentially in stamp order. ns, in [0, 1 s]. Unused by quantised timing and by
    /// the sequential policies.
    pub same_instant_ns: u64,
}

impl Default for FusionOptions {
    fn default() -> Self {
        Self {
            timing: Timing::Quantised,
            same_instant_ns: 1_000_000,
        }
    }
}

impl FusionOptions {
    /// Whether these are the defaults (then the table is left out when written, so tracker
    /// documents written before timing was selectable read and write the same).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// Largest `[coast]` time constant, s (an hour: longer is "off" in all but name).
pub const MAX_COAST_TIME_CONSTANT_S: f64 = 3600.0;

/// What a coasting track's motion does (`[coast]`; issue 15): a track that no sensor has
/// updated for a while (a queued vehicle hidden behind another) would otherwise keep its last
/// speed and yaw rate and draw circles until it is deleted. With a time constant τ its speed
/// and yaw rate relax toward zero, `v ← v·e^(−Δt/τ)` per prediction while it coasts, the
/// covariance scaled alike (`P ← J P J`, `J = diag(1, 1, e^(−Δt/τ_v), 1, e^(−Δt/τ_ψ̇))`). A
/// track coasts once it has missed `after_misses` steps in a row, so a sensor that updates
/// every few steps (a LiDAR at 1 Hz) does not slow its tracks down between frames. Not in the
/// paper (its tracks keep the CTRV motion): time constants of 0, the default, are the paper's
/// behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CoastOptions {
    /// Time constant of the speed's relaxation while coasting, s (0: off).
    pub speed_time_constant_s: f64,
    /// Time constant of the yaw rate's relaxation while coasting, s (0: off).
    pub yaw_rate_time_constant_s: f64,
    /// Consecutive missed steps after which a track coasts (default 10: a second at 10 Hz,
    /// longer than the gap between a 1 Hz sensor's frames).
    pub after_misses: u32,
}

impl Default for CoastOptions {
    fn default() -> Self {
        Self {
            speed_time_constant_s: 0.0,
            yaw_rate_time_constant_s: 0.0,
            after_misses: 10,
        }
    }
}

impl CoastOptions {
    /// Whether these are the defaults (then the table is left out when written).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// How tentative tracks are confirmed and tracks deleted (`[confirmation] rule`; issue 15). See
/// [`crate::deleter`] for the exact semantics and the literature.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConfirmationRule {
    /// The paper's: confirmed at `[limits] confirm_hits` steps with a detection, deleted after
    /// more than `[limits] max_misses` consecutive missed steps. The default.
    #[default]
    Hits,
    /// Confirmed when at least `m_hits` of the last `n_steps` steps had an associated detection;
    /// a tentative track still unconfirmed after `n_steps` steps is deleted; a confirmed one
    /// after more than `[limits] max_misses` consecutive missed steps.
    MOfN,
    /// The sequential log-likelihood ratio (SPRT) track score of Blackman & Popoli, from each
    /// sensor's detection probability, clutter density and coverage (`config/sensors.toml`).
    Score,
}

impl ConfirmationRule {
    /// The name used in the file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Hits => "hits",
            Self::MOfN => "m_of_n",
            Self::Score => "score",
        }
    }
}

/// Largest `[confirmation] n_steps`: the window is a 64-bit mask on the track.
pub const MAX_M_OF_N_STEPS: u32 = 64;

/// Track confirmation and deletion (`[confirmation]`; issue 15, not in the paper unless `rule`
/// is `hits`). The keys of the other rules are read and checked but unused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConfirmationOptions {
    /// Which rule (the paper's `hits` by default).
    pub rule: ConfirmationRule,
    /// `m_of_n`: steps with a detection, among the last `n_steps`, that confirm a track (M).
    pub m_hits: u32,
    /// `m_of_n`: the window, steps (N, at most 64).
    pub n_steps: u32,
    /// `score`: density of new targets, per m² per sensor frame (β_NT): a track born from a
    /// detection of a sensor with detection probability P_D and clutter density β_FA starts at
    /// `L = ln(P_D β_NT / β_FA)`.
    pub new_target_per_m2: f64,
    /// `score`: the score every track starts at instead (overrides `new_target_per_m2`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_score: Option<f64>,
    /// `score`: the SPRT's false-confirmation probability α (confirm at `L ≥ ln((1−β)/α)`).
    pub false_confirm_prob: f64,
    /// `score`: the SPRT's probability β of deleting a true track while tentative (delete a
    /// tentative track at `L ≤ ln(β/(1−α))`).
    pub true_delete_prob: f64,
    /// `score`: a confirmed track is deleted when its score falls more than this below its
    /// running maximum.
    pub confirmed_drop: f64,
    /// `score`: a confirmed track is deleted once it has gone longer than this without an
    /// associated detection, s.
    pub max_coast_s: f64,
    /// `score`: a tentative track is deleted once it has gone longer than this without an
    /// associated detection, s (a track no sensor with a declared coverage sees is never scored
    /// down).
    pub tentative_max_coast_s: f64,
    /// `score`: a confirmed track whose position lies outside the coverage of every sensor
    /// that declares one (it has left the fixed sensors' view: nothing that could update it
    /// knows it is there) is deleted once it has gone longer than this without an associated
    /// detection, s; unset = `max_coast_s` everywhere. Without any declared coverage it has no
    /// effect.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outside_max_coast_s: Option<f64>,
    /// Any rule: a confirmed track whose position standard deviation along its most uncertain axis (the
    /// square root of the larger eigenvalue of its position covariance) exceeds this is
    /// deleted, m; unset = never. A track that has coasted until its gate spans lanes takes
    /// whatever detection falls into it (clutter, the next vehicle's) and wanders from vehicle
    /// to vehicle; it no longer says where any vehicle is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_position_sd_m: Option<f64>,
}

impl Default for ConfirmationOptions {
    fn default() -> Self {
        Self {
            rule: ConfirmationRule::Hits,
            m_hits: 2,
            n_steps: 3,
            new_target_per_m2: 1e-5,
            initial_score: None,
            false_confirm_prob: 1e-6,
            true_delete_prob: 0.1,
            confirmed_drop: 10.0,
            max_coast_s: 5.0,
            tentative_max_coast_s: 1.0,
            outside_max_coast_s: None,
            max_position_sd_m: None,
        }
    }
}

impl ConfirmationOptions {
    /// Whether these are the defaults (then the table is left out when written).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// The SPRT's confirmation threshold `ln((1 − β)/α)`.
    pub fn confirm_threshold(&self) -> f64 {
        ((1.0 - self.true_delete_prob) / self.false_confirm_prob).ln()
    }

    /// The SPRT's deletion threshold for tentative tracks, `ln(β/(1 − α))`.
    pub fn delete_threshold(&self) -> f64 {
        (self.true_delete_prob / (1.0 - self.false_confirm_prob)).ln()
    }

    fn check(&self, c: &mut Check<'_>) {
        c.int_range(
            "confirmation.n_steps",
            self.n_steps.into(),
            1,
            MAX_M_OF_N_STEPS.into(),
        );
        c.int_range(
            "confirmation.m_hits",
            self.m_hits.into(),
            1,
            self.n_steps.clamp(1, MAX_M_OF_N_STEPS).into(),
        );
        c.positive(
            "confirmation.new_target_per_m2",
            self.new_target_per_m2,
            1.0,
        );
        if let Some(l) = self.initial_score
            && !(l.is_finite() && l.abs() <= 1000.0)
        {
            c.fail(
                "confirmation.initial_score",
                format!("must be in [-1000, 1000], got {l}"),
            );
        }
        for (key, p) in [
            ("confirmation.false_confirm_prob", self.false_confirm_prob),
            ("confirmation.true_delete_prob", self.true_delete_prob),
        ] {
            if !(p.is_finite() && p > 0.0 && p < 0.5) {
                c.fail(key, format!("must be in (0, 0.5), got {p}"));
            }
        }
        c.positive("confirmation.confirmed_drop", self.confirmed_drop, 1000.0);
        c.positive("confirmation.max_coast_s", self.max_coast_s, 3600.0);
        c.positive(
            "confirmation.tentative_max_coast_s",
            self.tentative_max_coast_s,
            3600.0,
        );
        if let Some(s) = self.outside_max_coast_s {
            c.positive("confirmation.outside_max_coast_s", s, 3600.0);
        }
        if let Some(m) = self.max_position_sd_m {
            c.positive("confirmation.max_position_sd_m", m, 100_000.0);
        }
    }
}

/// Largest `[live] horizon_ms`: 60 s (the scheduler also bounds it to 64 steps).
pub const MAX_HORIZON_MS: u64 = 60_000;

/// How the tracker process schedules steps in real time (`[live]`; issue 14). Unused by a
/// replay, which waits for every frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveOptions {
    /// A frame whose step already fired is folded in by re-running the steps from its window
    /// when that window closed at most this long before the newest one, ms; 0 drops every
    /// late frame (counted). At most 64 steps.
    pub horizon_ms: u64,
    /// Fire a step as soon as the first frame of its window arrives (the other sensors'
    /// frames of the window are then folded in): tracks are out right after a detection comes
    /// in instead of at the step's deadline. Needs a horizon of at least one step.
    pub eager: bool,
}

impl LiveOptions {
    /// Whether these are the defaults (then the table is left out when written).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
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
    /// Fusion timing.
    #[serde(skip_serializing_if = "FusionOptions::is_default")]
    pub fusion: FusionOptions,
    /// Real-time scheduling (late-frame horizon, eager firing).
    #[serde(skip_serializing_if = "LiveOptions::is_default")]
    pub live: LiveOptions,
    /// What a coasting track's motion does.
    #[serde(skip_serializing_if = "CoastOptions::is_default")]
    pub coast: CoastOptions,
    /// The IMM's settings, for methods with `estimator = "imm"`.
    #[serde(skip_serializing_if = "is_default_imm")]
    pub imm: ImmOptions,
    /// Track confirmation and deletion.
    #[serde(skip_serializing_if = "ConfirmationOptions::is_default")]
    pub confirmation: ConfirmationOptions,
}

fn is_default_imm(o: &ImmOptions) -> bool {
    *o == ImmOptions::default()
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
        c.int_range(
            "fusion.same_instant_ns",
            self.fusion.same_instant_ns,
            0,
            MAX_SAME_INSTANT_NS,
        );
        c.int_range("live.horizon_ms", self.live.horizon_ms, 0, MAX_HORIZON_MS);
        c.int_range(
            "coast.after_misses",
            self.coast.after_misses.into(),
            1,
            1_000_000,
        );
        for (key, v) in [
            (
                "coast.speed_time_constant_s",
                self.coast.speed_time_constant_s,
            ),
            (
                "coast.yaw_rate_time_constant_s",
                self.coast.yaw_rate_time_constant_s,
            ),
        ] {
            if !(v == 0.0 || (v.is_finite() && v > 0.0 && v <= MAX_COAST_TIME_CONSTANT_S)) {
                c.fail(
                    key,
                    format!("must be 0 (off) or in (0, {MAX_COAST_TIME_CONSTANT_S}] s, got {v}"),
                );
            }
        }
        self.confirmation.check(&mut c);
        if self.live.eager && self.live.horizon_ms == 0 {
            c.fail(
                "live.eager",
                "eager firing needs a horizon (live.horizon_ms of at least one step) to fold in the frames that arrive after a step fired",
            );
        }
        for (key, message) in self.imm.problems() {
            c.fail(format!("imm.{key}"), message);
        }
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
    fn assignment_method_is_read_and_defaults_to_greedy() {
        let d = TrackerFile::from_toml("", "t.toml").expect("empty is valid");
        assert_eq!(d.association.assignment, AssignmentMethod::Greedy);
        // The shipped file says so too (the paper's; the behaviour lock depends on it).
        let shipped = TrackerFile::from_toml(super::super::bundled::TRACKER_TOML, "tracker.toml")
            .expect("shipped file is valid");
        assert_eq!(shipped.association.assignment, AssignmentMethod::Greedy);
        let f = TrackerFile::from_toml("[association]\nassignment = \"optimal\"\n", "t.toml")
            .expect("valid");
        assert_eq!(f.association.assignment, AssignmentMethod::Optimal);
        assert_eq!(f.association.cost, AssociationCost::Likelihood);
        assert_eq!(AssignmentMethod::Optimal.name(), "optimal");
        let e = TrackerFile::from_toml("[association]\nassignment = \"hungarian\"\n", "t.toml")
            .unwrap_err();
        assert!(e.to_string().contains("greedy"), "{e}");
    }

    #[test]
    fn fusion_timing_is_read_defaulted_and_checked() {
        let d = TrackerFile::from_toml("", "t.toml").expect("empty is valid");
        assert_eq!(d.fusion.timing, Timing::Quantised, "the paper's by default");
        assert_eq!(d.fusion.same_instant_ns, 1_000_000);
        let f = TrackerFile::from_toml(
            "[fusion]\ntiming = \"exact\"\nsame_instant_ns = 5000\n",
            "t.toml",
        )
        .expect("valid");
        assert_eq!(
            f.fusion,
            FusionOptions {
                timing: Timing::Exact,
                same_instant_ns: 5000
            }
        );
        // Every problem at once, with the other sections'.
        let text = "[limits]\nmax_tracks = 0\n[fusion]\nsame_instant_ns = 2000000000\n";
        let e = TrackerFile::from_toml(text, "t.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, ["limits.max_tracks", "fusion.same_instant_ns"]);
        // Unknown keys and modes are refused by name.
        let e = TrackerFile::from_toml("[fusion]\ntimming = \"exact\"\n", "t.toml").unwrap_err();
        assert!(e.to_string().contains("timming"), "{e}");
        let e = TrackerFile::from_toml("[fusion]\ntiming = \"late\"\n", "t.toml").unwrap_err();
        assert!(e.to_string().contains("quantised"), "{e}");
    }

    #[test]
    fn live_options_are_read_defaulted_and_checked() {
        let d = TrackerFile::from_toml("", "t.toml").expect("empty is valid");
        assert_eq!(d.live, LiveOptions::default());
        assert_eq!((d.live.horizon_ms, d.live.eager), (0, false));
        let f = TrackerFile::from_toml(
            "[live]
horizon_ms = 500
eager = true
",
            "t.toml",
        )
        .expect("valid");
        assert_eq!((f.live.horizon_ms, f.live.eager), (500, true));
        let text = "[live]
horizon_ms = 60001
[fusion]
same_instant_ns = 2000000000
";
        let e = TrackerFile::from_toml(text, "t.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(keys, ["fusion.same_instant_ns", "live.horizon_ms"]);
        let e = TrackerFile::from_toml(
            "[live]
eager = true
",
            "t.toml",
        )
        .unwrap_err();
        assert_eq!(e.0[0].key, "live.eager");
        assert!(e.to_string().contains("horizon"), "{e}");
        let e = TrackerFile::from_toml(
            "[live]
horizon = 5
",
            "t.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("horizon"), "{e}");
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

    #[test]
    fn confirmation_is_read_defaulted_and_checked() {
        let d = TrackerFile::from_toml("", "t.toml").expect("empty is valid");
        assert_eq!(d.confirmation.rule, ConfirmationRule::Hits, "the paper's");
        assert!(d.confirmation.is_default());
        // Left out when written at its defaults, so older files read and write the same.
        let written = toml::to_string(&d).expect("serialise");
        assert!(!written.contains("confirmation"), "{written}");
        let shipped =
            TrackerFile::from_toml(super::super::bundled::TRACKER_TOML, "config/tracker.toml")
                .expect("shipped");
        assert!(
            shipped.confirmation.is_default(),
            "the shipped block spells out the defaults"
        );
        let f = TrackerFile::from_toml(
            "[confirmation]\nrule = \"score\"\ninitial_score = 1.5\nmax_coast_s = 2.0\n",
            "t.toml",
        )
        .expect("valid");
        assert_eq!(f.confirmation.rule, ConfirmationRule::Score);
        assert_eq!(f.confirmation.initial_score, Some(1.5));
        assert_eq!(f.confirmation.max_coast_s, 2.0);
        let m = TrackerFile::from_toml(
            "[confirmation]\nrule = \"m_of_n\"\nm_hits = 3\nn_steps = 64\n",
            "t.toml",
        )
        .expect("valid");
        assert_eq!(
            (
                m.confirmation.rule.name(),
                m.confirmation.m_hits,
                m.confirmation.n_steps
            ),
            ("m_of_n", 3, 64)
        );
        // Every problem at once.
        let text = "[confirmation]\nm_hits = 5\nn_steps = 65\nnew_target_per_m2 = 0.0\n\
                    initial_score = 1e9\nfalse_confirm_prob = 0.5\ntrue_delete_prob = 0.0\n\
                    confirmed_drop = -1.0\nmax_coast_s = 0.0\ntentative_max_coast_s = 4000.0\n";
        let e = TrackerFile::from_toml(text, "t.toml").unwrap_err();
        let keys: Vec<_> = e.0.iter().map(|e| e.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "confirmation.n_steps",
                "confirmation.new_target_per_m2",
                "confirmation.initial_score",
                "confirmation.false_confirm_prob",
                "confirmation.true_delete_prob",
                "confirmation.confirmed_drop",
                "confirmation.max_coast_s",
                "confirmation.tentative_max_coast_s",
            ]
        );
        // M may not exceed N.
        let e = TrackerFile::from_toml("[confirmation]\nm_hits = 4\nn_steps = 3\n", "t.toml")
            .unwrap_err();
        assert_eq!(e.0[0].key, "confirmation.m_hits");
        assert!(e.to_string().contains("[1, 3]"), "{e}");
        let e = TrackerFile::from_toml("[confirmation]\nrule = \"sprt\"\n", "t.toml").unwrap_err();
        assert!(e.to_string().contains("m_of_n"), "{e}");
    }
}
