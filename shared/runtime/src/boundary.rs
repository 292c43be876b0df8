//! The input boundary of the tracker (issue 11, "One validated input boundary"): every received
//! [`DetectionFrame`] is checked here before the [`crate::scheduler::Scheduler`] sees it.
//!
//! It owns the decision to accept or drop a frame, or single detections of it, the per-sensor
//! and per-reason drop counters, the per-sensor stamp history (with the clock resync of a sensor
//! whose time base jumped for good) and the rate limit of the warnings. It is pure: it never
//! reads a clock (the caller passes the receive time) and allocates nothing after
//! [`InputGuard::new`].
//!
//! # Checks, in order
//! Frame-level faults drop the whole frame:
//! 1. `schema_version` is [`SCHEMA_VERSION`] ([`DropReason::Schema`]);
//! 2. `count <= MAX_DETECTIONS`, never silently clamped ([`DropReason::Count`]);
//! 3. the header's sensor id is the configured id of the input (the service) the frame arrived
//!    on: identity comes from the service, the header must agree ([`DropReason::SensorId`]);
//! 4. the stamp is not before the sensor's last accepted stamp (equal is allowed)
//!    ([`DropReason::StampBackwards`]);
//! 5. the stamp is at most [`BoundaryConfig::max_future_ns`] (in real time: plus the wall time
//!    elapsed since, times the pace, see [`BoundaryConfig::pace`]) beyond the sensor's newest
//!    accepted stamp, or, for a sensor's first frame, beyond the newest accepted stamp of any
//!    sensor (the very first frame is accepted; a replay turns this cross-sensor check off with
//!    [`BoundaryConfig::first_frame_vs_others`], as it would depend on the arrival
//!    interleaving) ([`DropReason::StampFuture`]).
//!
//! A pure end-of-stream marker (the flag and no detections) passes checks 4 and 5 whatever its
//! stamp: it carries no sample, and drivers stamp it loosely.
//!
//! Detection-level faults drop only that detection; the good ones of the frame are kept (the
//! caller passes [`Verdict::keep`] to [`crate::scheduler::Scheduler::offer_with`]):
//! 6. [`Detection::validate`](roadfuse_wire::Detection::validate) ([`DropReason::DetectionInvalid`]);
//! 7. the position lies within [`BoundaryConfig::site_radius_m`] of the origin (the radar)
//!    ([`DropReason::OutOfSite`]);
//! 8. the reported speed is at most [`BoundaryConfig::max_speed_mps`] and the position
//!    variances at most the site radius squared ([`DropReason::Implausible`]): finite but absurd
//!    values would otherwise drive a track's state out of range.
//!
//! # Clock resync
//! A sensor whose clock jumped for good (forwards or backwards) would otherwise be refused
//! forever. After [`BoundaryConfig::resync_after`] consecutive stamp rejections of one sensor
//! that are consistent among themselves (each not before the previous one and not beyond
//! `max_future_ns` past it), the next consistent frame is accepted as the sensor's new time
//! base: counted in [`SensorBoundaryStats::clock_resyncs`] and flagged in the verdict so that the
//! caller warns. What that means downstream is the caller's business: the tracker node lets
//! the scheduler skip the empty steps of a forward jump in O(1) once its tracks have coasted out,
//! and restarts the step grid and the tracker (dropping its tracks) when the new time base is
//! behind the steps already fired.
//!
//! # Warnings
//! [`InputGuard::should_log`] says whether a warning line is due: at most one per sensor and
//! reason per [`BoundaryConfig::log_interval_ns`], with the number suppressed since the last
//! one and the field and value of the latest fault.

use roadfuse_wire::{DetectionFrame, FLAG_END_OF_STREAM, MAX_DETECTIONS, SCHEMA_VERSION};
use thiserror::Error;

/// Why a frame or a detection was dropped at the boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DropReason {
    /// The frame's schema version is not this build's.
    Schema,
    /// The frame claims more detections than it can hold.
    Count,
    /// The header's sensor id is not the id configured for the input it arrived on.
    SensorId,
    /// The stamp is before the sensor's last accepted stamp.
    StampBackwards,
    /// The stamp is too far ahead of the sensor's (or the site's) newest accepted stamp.
    StampFuture,
    /// A detection failed [`Detection::validate`](roadfuse_wire::Detection::validate) (non-finite, bad covariance, …).
    DetectionInvalid,
    /// A detection lies outside the site radius.
    OutOfSite,
    /// A valid detection with an implausible value: a speed above
    /// [`BoundaryConfig::max_speed_mps`] or a position variance above the site radius squared.
    Implausible,
}

impl DropReason {
    /// Number of reasons (the length of the counter arrays).
    pub const COUNT: usize = 8;

    /// Every reason, in counter order.
    pub const ALL: [Self; Self::COUNT] = [
        Self::Schema,
        Self::Count,
        Self::SensorId,
        Self::StampBackwards,
        Self::StampFuture,
        Self::DetectionInvalid,
        Self::OutOfSite,
        Self::Implausible,
    ];

    /// The snake-case name used in counters, status files and log lines.
    pub fn name(self) -> &'static str {
        match self {
            Self::Schema => "schema",
            Self::Count => "count",
            Self::SensorId => "sensor_id",
            Self::StampBackwards => "stamp_backwards",
            Self::StampFuture => "stamp_future",
            Self::DetectionInvalid => "detection_invalid",
            Self::OutOfSite => "out_of_site",
            Self::Implausible => "implausible",
        }
    }

    /// Position in the counter arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// Whether the whole frame is dropped (otherwise only the detection).
    pub fn is_frame_level(self) -> bool {
        !matches!(
            self,
            Self::DetectionInvalid | Self::OutOfSite | Self::Implausible
        )
    }
}

/// Settings of an [`InputGuard`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoundaryConfig {
    /// How far a stamp may be ahead of the newest accepted stamp, ns (default 2 s).
    pub max_future_ns: i64,
    /// Radius around the origin (the radar) inside which detections are accepted, m (default
    /// 2,000 m).
    pub site_radius_m: f64,
    /// Largest plausible reported speed, m/s (default 150 m/s, 540 km/h).
    pub max_speed_mps: f64,
    /// Consecutive consistent stamp rejections after which a sensor's new time base is
    /// accepted (default 50; 0 never resyncs).
    pub resync_after: u32,
    /// At most one warning per sensor and reason per this interval, ns (default 10 s).
    pub log_interval_ns: i64,
    /// Real-time pacing, sample ns per wall ns (`Some` in real-time mode): the future bound then
    /// grows with the wall time elapsed since the reference frame was received, so a sensor
    /// back after a silence is not refused. `None` (replay): the bound is fixed.
    pub pace: Option<f64>,
    /// Whether a sensor's first frame is checked against the newest stamp of the other sensors
    /// (default true: live, where every sensor is on the same wall-paced time base). A replay
    /// sets it false: there a sensor may start long after another (a vehicle entering the
    /// site), and how far the others have been read depends on the arrival interleaving, so the
    /// check would make the replay's output depend on it.
    pub first_frame_vs_others: bool,
}

impl Default for BoundaryConfig {
    fn default() -> Self {
        Self {
            max_future_ns: 2_000_000_000,
            site_radius_m: 2_000.0,
            max_speed_mps: 150.0,
            resync_after: 50,
            log_interval_ns: 10_000_000_000,
            first_frame_vs_others: true,
            pace: None,
        }
    }
}

/// Settings an [`InputGuard`] refused; every problem is listed.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("invalid input boundary settings: {}", .problems.join("; "))]
pub struct BoundaryError {
    /// One line per problem, naming the setting and the value.
    pub problems: Vec<String>,
}

impl BoundaryConfig {
    /// Checks every setting and lists every problem at once.
    pub fn validate(&self) -> Result<(), BoundaryError> {
        let mut problems = Vec::new();
        if self.max_future_ns <= 0 {
            problems.push(format!(
                "max_future_ns must be > 0, got {}",
                self.max_future_ns
            ));
        }
        if !self.site_radius_m.is_finite() || self.site_radius_m <= 0.0 {
            problems.push(format!(
                "site_radius_m must be finite and > 0, got {}",
                self.site_radius_m
            ));
        }
        if !self.max_speed_mps.is_finite() || self.max_speed_mps <= 0.0 {
            problems.push(format!(
                "max_speed_mps must be finite and > 0, got {}",
                self.max_speed_mps
            ));
        }
        if let Some(p) = self.pace
            && (!p.is_finite() || p <= 0.0)
        {
            problems.push(format!("pace must be finite and > 0, got {p}"));
        }
        if self.log_interval_ns < 0 {
            problems.push(format!(
                "log_interval_ns must be >= 0, got {}",
                self.log_interval_ns
            ));
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(BoundaryError { problems })
        }
    }
}

/// What [`InputGuard::check`] decided about a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Hand the frame to the scheduler, keeping the detections set in `keep`.
    Accept {
        /// Bit `j` set: detection `j` is kept (`MAX_DETECTIONS` is 128).
        keep: u128,
        /// Detections dropped as invalid.
        invalid: u32,
        /// Detections dropped as outside the site.
        out_of_site: u32,
        /// Detections dropped as implausible (speed, variance).
        implausible: u32,
        /// This frame starts a new time base of its sensor (a clock resync).
        resynced: bool,
    },
    /// Drop the frame.
    Drop(DropReason),
}

impl Verdict {
    /// Whether detection `index` is kept (false for a dropped frame).
    pub fn keep(&self, index: usize) -> bool {
        match self {
            Self::Accept { keep, .. } => index < 128 && keep >> index & 1 == 1,
            Self::Drop(_) => false,
        }
    }
}

const _: () = assert!(MAX_DETECTIONS <= 128, "Verdict::keep is a 128-bit mask");

/// The latest fault of one sensor and reason, for a warning line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// The offending field (`schema_version`, `count`, `sensor_id`, `stamp_ns`, `x_m`, …).
    pub field: &'static str,
    /// Its value (stamps in ns, converted to `f64`).
    pub value: f64,
}

/// A warning line that is due (see [`InputGuard::should_log`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Warning {
    /// The latest fault of this sensor and reason.
    pub fault: Fault,
    /// Faults of this sensor and reason not logged since the previous line.
    pub suppressed: u64,
}

/// Boundary counters of one sensor since start.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SensorBoundaryStats {
    /// Configured sensor id.
    pub sensor_id: u16,
    /// Frames checked.
    pub checked: u64,
    /// Frames passed to the scheduler.
    pub accepted: u64,
    /// Frames (frame-level reasons) or detections (detection-level reasons) dropped, indexed by
    /// [`DropReason::index`].
    pub dropped: [u64; DropReason::COUNT],
    /// Times a new time base was accepted after a run of stamp rejections.
    pub clock_resyncs: u64,
    /// When the last frame was checked (CLOCK_MONOTONIC, ns).
    pub last_checked_mono_ns: Option<i64>,
}

impl SensorBoundaryStats {
    /// Count of one reason.
    pub fn count(&self, reason: DropReason) -> u64 {
        self.dropped[reason.index()]
    }

    /// Frames dropped whole.
    pub fn frames_dropped(&self) -> u64 {
        DropReason::ALL
            .iter()
            .filter(|r| r.is_frame_level())
            .map(|r| self.count(*r))
            .sum()
    }
}

/// Per-sensor state.
#[derive(Debug, Clone, Copy, Default)]
struct SensorGuard {
    last_stamp_ns: Option<i64>,
    /// When the frame of `last_stamp_ns` was received.
    last_recv_ns: i64,
    /// Consecutive consistent stamp rejections, and the stamp of the newest of them.
    streak: u32,
    streak_stamp_ns: i64,
    faults: [Option<Fault>; DropReason::COUNT],
    last_log_ns: [Option<i64>; DropReason::COUNT],
    suppressed: [u64; DropReason::COUNT],
}

/// The input boundary; see the [module documentation](self).
#[derive(Debug, Clone)]
pub struct InputGuard {
    cfg: BoundaryConfig,
    ids: Vec<u16>,
    sensors: Vec<SensorGuard>,
    stats: Vec<SensorBoundaryStats>,
}

impl InputGuard {
    /// Validates `cfg`; `sensor_ids[i]` is the configured sensor of input `i`.
    pub fn new(cfg: BoundaryConfig, sensor_ids: &[u16]) -> Result<Self, BoundaryError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            ids: sensor_ids.to_vec(),
            sensors: vec![SensorGuard::default(); sensor_ids.len()],
            stats: sensor_ids
                .iter()
                .map(|&sensor_id| SensorBoundaryStats {
                    sensor_id,
                    ..SensorBoundaryStats::default()
                })
                .collect(),
        })
    }

    /// The settings in force.
    pub fn config(&self) -> &BoundaryConfig {
        &self.cfg
    }

    /// Counters of input `input_index`.
    pub fn stats(&self, input_index: usize) -> Option<&SensorBoundaryStats> {
        self.stats.get(input_index)
    }

    /// Counters of every input, in input order.
    pub fn all_stats(&self) -> &[SensorBoundaryStats] {
        &self.stats
    }

    /// The newest accepted stamp of input `input_index`.
    pub fn last_stamp_ns(&self, input_index: usize) -> Option<i64> {
        self.sensors.get(input_index).and_then(|s| s.last_stamp_ns)
    }

    /// The latest fault of an input and reason.
    pub fn last_fault(&self, input_index: usize, reason: DropReason) -> Option<Fault> {
        self.sensors
            .get(input_index)
            .and_then(|s| s.faults[reason.index()])
    }

    /// Checks a frame received on input `input_index` at `recv_mono_ns` (CLOCK_MONOTONIC, ns;
    /// only recorded, in [`SensorBoundaryStats::last_checked_mono_ns`]). An input index out of
    /// range drops the frame as [`DropReason::SensorId`] without counting it.
    pub fn check(
        &mut self,
        input_index: usize,
        frame: &DetectionFrame,
        recv_mono_ns: i64,
    ) -> Verdict {
        let Some(&expected_id) = self.ids.get(input_index) else {
            return Verdict::Drop(DropReason::SensorId);
        };
        let h = &frame.header;
        self.stats[input_index].checked += 1;
        self.stats[input_index].last_checked_mono_ns = Some(recv_mono_ns);
        if h.schema_version != SCHEMA_VERSION {
            return self.drop(
                input_index,
                DropReason::Schema,
                "schema_version",
                f64::from(h.schema_version),
            );
        }
        if h.count as usize > MAX_DETECTIONS {
            return self.drop(input_index, DropReason::Count, "count", f64::from(h.count));
        }
        if h.sensor_id != expected_id {
            return self.drop(
                input_index,
                DropReason::SensorId,
                "sensor_id",
                f64::from(h.sensor_id),
            );
        }
        let marker = h.flags & FLAG_END_OF_STREAM != 0 && h.count == 0;
        let mut resynced = false;
        if !marker {
            match self.stamp_check(input_index, h.stamp_ns, recv_mono_ns) {
                Ok(r) => resynced = r,
                Err(reason) => {
                    return self.drop(input_index, reason, "stamp_ns", h.stamp_ns as f64);
                }
            }
        }
        let (mut keep, mut invalid, mut out_of_site, mut implausible) = (0u128, 0u32, 0u32, 0u32);
        let r2 = self.cfg.site_radius_m * self.cfg.site_radius_m;
        for (j, d) in frame.detections().iter().enumerate() {
            match d.validate() {
                Err(e) => {
                    invalid += 1;
                    let (field, value) = wire_fault(&e);
                    self.note(input_index, DropReason::DetectionInvalid, field, value);
                }
                Ok(()) if d.x_m * d.x_m + d.y_m * d.y_m > r2 => {
                    out_of_site += 1;
                    self.note(
                        input_index,
                        DropReason::OutOfSite,
                        "x_m,y_m",
                        d.x_m.hypot(d.y_m),
                    );
                }
                Ok(()) if d.speed_mps > self.cfg.max_speed_mps => {
                    implausible += 1;
                    self.note(
                        input_index,
                        DropReason::Implausible,
                        "speed_mps",
                        d.speed_mps,
                    );
                }
                Ok(()) if d.cov_xx_m2 > r2 || d.cov_yy_m2 > r2 => {
                    implausible += 1;
                    let v = d.cov_xx_m2.max(d.cov_yy_m2);
                    self.note(input_index, DropReason::Implausible, "cov_m2", v);
                }
                Ok(()) => keep |= 1 << j,
            }
        }
        let s = &mut self.stats[input_index];
        s.dropped[DropReason::DetectionInvalid.index()] += u64::from(invalid);
        s.dropped[DropReason::OutOfSite.index()] += u64::from(out_of_site);
        s.dropped[DropReason::Implausible.index()] += u64::from(implausible);
        s.accepted += 1;
        if resynced {
            s.clock_resyncs += 1;
        }
        Verdict::Accept {
            keep,
            invalid,
            out_of_site,
            implausible,
            resynced,
        }
    }

    /// Whether a warning line for `reason` on input `input_index` is due at `now_ns`; then
    /// returns the latest fault and the count suppressed since the last line. Otherwise counts
    /// this fault as suppressed.
    pub fn should_log(
        &mut self,
        input_index: usize,
        reason: DropReason,
        now_ns: i64,
    ) -> Option<Warning> {
        let interval = self.cfg.log_interval_ns;
        let s = self.sensors.get_mut(input_index)?;
        let r = reason.index();
        let fault = s.faults[r]?;
        let due = s.last_log_ns[r].is_none_or(|t| now_ns.saturating_sub(t) >= interval);
        if !due {
            s.suppressed[r] += 1;
            return None;
        }
        s.last_log_ns[r] = Some(now_ns);
        let suppressed = std::mem::take(&mut s.suppressed[r]);
        Some(Warning { fault, suppressed })
    }

    /// The stamp checks; `Ok(true)` when this frame starts a new time base.
    fn stamp_check(&mut self, i: usize, stamp_ns: i64, recv_ns: i64) -> Result<bool, DropReason> {
        let max_future = i128::from(self.cfg.max_future_ns);
        let newest_any = if self.cfg.first_frame_vs_others {
            self.sensors
                .iter()
                .filter_map(|s| s.last_stamp_ns.map(|t| (t, s.last_recv_ns)))
                .max()
        } else {
            None
        };
        let pace = self.cfg.pace;
        let resync_after = self.cfg.resync_after;
        let s = &mut self.sensors[i];
        let reference = s.last_stamp_ns.map(|t| (t, s.last_recv_ns)).or(newest_any);
        // Real time: the reference's clock has moved on by the wall time elapsed since.
        let allowance = |(_, ref_recv): (i64, i64)| -> i128 {
            let elapsed = pace.map_or(0.0, |p| {
                (recv_ns.saturating_sub(ref_recv)).max(0) as f64 * p
            });
            max_future + elapsed.min(1e30) as i128
        };
        let verdict = match (s.last_stamp_ns, reference) {
            (Some(last), _) if stamp_ns < last => Err(DropReason::StampBackwards),
            (_, Some(r)) if i128::from(stamp_ns) > i128::from(r.0) + allowance(r) => {
                Err(DropReason::StampFuture)
            }
            _ => Ok(()),
        };
        match verdict {
            Ok(()) => {
                s.last_stamp_ns = Some(stamp_ns);
                s.last_recv_ns = recv_ns;
                s.streak = 0;
                Ok(false)
            }
            Err(reason) => {
                let consistent = s.streak > 0
                    && stamp_ns >= s.streak_stamp_ns
                    && i128::from(stamp_ns) <= i128::from(s.streak_stamp_ns) + max_future;
                if consistent && resync_after > 0 && s.streak >= resync_after {
                    s.last_stamp_ns = Some(stamp_ns);
                    s.last_recv_ns = recv_ns;
                    s.streak = 0;
                    return Ok(true);
                }
                s.streak = if consistent { s.streak + 1 } else { 1 };
                s.streak_stamp_ns = stamp_ns;
                Err(reason)
            }
        }
    }

    fn note(&mut self, i: usize, reason: DropReason, field: &'static str, value: f64) {
        self.sensors[i].faults[reason.index()] = Some(Fault { field, value });
    }

    fn drop(&mut self, i: usize, reason: DropReason, field: &'static str, value: f64) -> Verdict {
        self.note(i, reason, field, value);
        self.stats[i].dropped[reason.index()] += 1;
        Verdict::Drop(reason)
    }
}

/// The field and value named by a detection's validation error.
fn wire_fault(e: &roadfuse_wire::WireError) -> (&'static str, f64) {
    use roadfuse_wire::WireError as W;
    match *e {
        W::NonFinite { field, value } | W::OutOfRange { field, value, .. } => (field, value),
        _ => ("detection", f64::NAN),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_wire::Detection;

    const S: i64 = 1_000_000_000;

    fn frame(id: u16, stamp_ns: i64, xs: &[f64]) -> Box<DetectionFrame> {
        let mut f = DetectionFrame::boxed(id, 0, stamp_ns);
        for &x in xs {
            f.push(Detection::at(x, 0.0)).expect("valid");
        }
        f
    }

    fn guard(ids: &[u16]) -> InputGuard {
        InputGuard::new(BoundaryConfig::default(), ids).expect("valid")
    }

    #[test]
    fn names_and_indices_are_consistent() {
        for (i, r) in DropReason::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
        }
        let mut names: Vec<_> = DropReason::ALL.iter().map(|r| r.name()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), DropReason::COUNT);
    }

    #[test]
    fn config_lists_every_problem() {
        let cfg = BoundaryConfig {
            max_future_ns: 0,
            site_radius_m: f64::NAN,
            max_speed_mps: 150.0,
            resync_after: 3,
            log_interval_ns: -1,
            first_frame_vs_others: true,
            pace: Some(0.0),
        };
        let e = InputGuard::new(cfg, &[1]).expect_err("invalid");
        assert_eq!(e.problems.len(), 4, "{e}");
        let text = e.to_string();
        assert!(text.contains("max_future_ns") && text.contains("site_radius_m"));
        assert!(text.contains("log_interval_ns"));
    }

    #[test]
    fn stamps_backwards_and_too_far_ahead_are_dropped() {
        let mut g = guard(&[1, 2]);
        assert!(matches!(
            g.check(0, &frame(1, 10 * S, &[1.0]), 0),
            Verdict::Accept { .. }
        ));
        assert!(
            matches!(
                g.check(0, &frame(1, 10 * S, &[1.0]), 0),
                Verdict::Accept { .. }
            ),
            "equal is allowed"
        );
        assert_eq!(
            g.check(0, &frame(1, 10 * S - 1, &[1.0]), 0),
            Verdict::Drop(DropReason::StampBackwards)
        );
        assert!(
            matches!(
                g.check(0, &frame(1, 12 * S, &[]), 0),
                Verdict::Accept { .. }
            ),
            "exactly 2 s ahead"
        );
        assert_eq!(
            g.check(0, &frame(1, 14 * S + 1, &[]), 0),
            Verdict::Drop(DropReason::StampFuture)
        );
        // The first frame of sensor 2 is checked against the newest stamp of any sensor.
        assert_eq!(
            g.check(1, &frame(2, 100 * S, &[]), 0),
            Verdict::Drop(DropReason::StampFuture)
        );
        assert!(
            matches!(g.check(1, &frame(2, 1, &[]), 0), Verdict::Accept { .. }),
            "behind is fine for a first frame"
        );
        let st = g.stats(0).expect("input 0");
        assert_eq!(st.count(DropReason::StampBackwards), 1);
        assert_eq!(st.count(DropReason::StampFuture), 1);
        assert_eq!((st.checked, st.accepted), (5, 3));
        assert_eq!(
            g.stats(1).expect("input 1").count(DropReason::StampFuture),
            1
        );
        assert_eq!(
            g.last_fault(0, DropReason::StampFuture),
            Some(Fault {
                field: "stamp_ns",
                value: (14 * S + 1) as f64
            })
        );
    }

    #[test]
    fn far_future_stamp_is_dropped_and_time_goes_on() {
        let mut g = guard(&[1]);
        g.check(0, &frame(1, S, &[]), 0);
        assert_eq!(
            g.check(0, &frame(1, S + 100_000_000_000_000_000, &[]), 0),
            Verdict::Drop(DropReason::StampFuture)
        );
        assert!(matches!(
            g.check(0, &frame(1, S + 100_000_000, &[]), 0),
            Verdict::Accept {
                resynced: false,
                ..
            }
        ));
        assert_eq!(g.last_stamp_ns(0), Some(S + 100_000_000));
    }

    #[test]
    fn in_real_time_the_bound_grows_with_the_wall_time_elapsed() {
        let cfg = BoundaryConfig {
            pace: Some(1.0),
            ..BoundaryConfig::default()
        };
        let mut g = InputGuard::new(cfg, &[1]).expect("valid");
        assert!(matches!(
            g.check(0, &frame(1, 10 * S, &[]), 0),
            Verdict::Accept { .. }
        ));
        // Silent for 60 s of wall time, then back at +60 s: accepted.
        assert!(matches!(
            g.check(0, &frame(1, 70 * S, &[]), 60 * S),
            Verdict::Accept { .. }
        ));
        // But not 3 s further ahead than the wall time allows.
        assert_eq!(
            g.check(0, &frame(1, 70 * S + 4 * S, &[]), 61 * S),
            Verdict::Drop(DropReason::StampFuture)
        );
    }

    #[test]
    fn an_end_of_stream_marker_is_not_stamp_checked() {
        let mut g = guard(&[1]);
        g.check(0, &frame(1, 10 * S, &[]), 0);
        let mut eos = frame(1, 0, &[]);
        eos.header.flags |= FLAG_END_OF_STREAM;
        assert!(matches!(g.check(0, &eos, 0), Verdict::Accept { .. }));
        assert_eq!(
            g.last_stamp_ns(0),
            Some(10 * S),
            "a marker does not move the history"
        );
    }

    #[test]
    fn a_clock_jump_for_good_is_accepted_after_the_resync_count() {
        let cfg = BoundaryConfig {
            resync_after: 3,
            ..BoundaryConfig::default()
        };
        let mut g = InputGuard::new(cfg, &[1]).expect("valid");
        g.check(0, &frame(1, 10 * S, &[]), 0);
        let jump = 3_600 * S;
        for k in 0..3 {
            assert_eq!(
                g.check(0, &frame(1, jump + k * 100_000_000, &[]), 0),
                Verdict::Drop(DropReason::StampFuture),
                "rejection {k}"
            );
        }
        assert!(matches!(
            g.check(0, &frame(1, jump + 300_000_000, &[]), 0),
            Verdict::Accept { resynced: true, .. }
        ));
        assert!(matches!(
            g.check(0, &frame(1, jump + 400_000_000, &[]), 0),
            Verdict::Accept {
                resynced: false,
                ..
            }
        ));
        let st = g.stats(0).expect("input");
        assert_eq!(
            (st.clock_resyncs, st.count(DropReason::StampFuture)),
            (1, 3)
        );

        // Backwards for good, with an inconsistent outlier that restarts the streak.
        g.check(0, &frame(1, 5 * S, &[]), 0);
        g.check(0, &frame(1, 5 * S + 1, &[]), 0);
        g.check(0, &frame(1, 4 * S, &[]), 0); // goes back: not consistent, streak restarts
        g.check(0, &frame(1, 4 * S + 1, &[]), 0);
        g.check(0, &frame(1, 4 * S + 2, &[]), 0);
        assert!(matches!(
            g.check(0, &frame(1, 4 * S + 3, &[]), 0),
            Verdict::Accept { resynced: true, .. }
        ));
        assert_eq!(g.stats(0).expect("input").clock_resyncs, 2);
        assert_eq!(
            g.stats(0).expect("input").count(DropReason::StampBackwards),
            5
        );
    }

    #[test]
    fn frame_level_faults_drop_the_frame() {
        let mut g = guard(&[1, 2]);
        let mut f = frame(1, S, &[1.0]);
        f.header.schema_version = 99;
        assert_eq!(g.check(0, &f, 0), Verdict::Drop(DropReason::Schema));
        let mut f = frame(1, S, &[1.0]);
        f.header.count = 100_000;
        assert_eq!(g.check(0, &f, 0), Verdict::Drop(DropReason::Count));
        // Sensor 2's id on sensor 1's service.
        assert_eq!(
            g.check(0, &frame(2, S, &[1.0]), 0),
            Verdict::Drop(DropReason::SensorId)
        );
        assert_eq!(
            g.check(7, &frame(1, S, &[1.0]), 0),
            Verdict::Drop(DropReason::SensorId)
        );
        let st = g.stats(0).expect("input");
        assert_eq!(st.count(DropReason::Schema), 1);
        assert_eq!(st.count(DropReason::Count), 1);
        assert_eq!(st.count(DropReason::SensorId), 1);
        assert_eq!(st.frames_dropped(), 3);
        assert_eq!(st.accepted, 0);
        assert_eq!(
            g.last_fault(0, DropReason::Count).map(|f| f.value),
            Some(100_000.0)
        );
    }

    #[test]
    fn bad_detections_are_dropped_one_by_one() {
        let mut g = guard(&[1]);
        let mut f = frame(1, S, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        f.detections[1].x_m = f64::NAN;
        f.detections[2].x_m = 2_500.0;
        f.detections[3].confidence = 2.0;
        f.detections[4] = Detection::at(5.0, 0.0).with_motion(1e300, 0.0);
        let v = g.check(0, &f, 0);
        assert_eq!(
            v,
            Verdict::Accept {
                keep: 0b10_0001,
                invalid: 2,
                out_of_site: 1,
                implausible: 1,
                resynced: false
            }
        );
        assert!(v.keep(0) && !v.keep(1) && !v.keep(2) && !v.keep(3) && !v.keep(200));
        let st = g.stats(0).expect("input");
        assert_eq!(st.count(DropReason::DetectionInvalid), 2);
        assert_eq!(st.count(DropReason::OutOfSite), 1);
        assert_eq!(st.count(DropReason::Implausible), 1);
        assert_eq!(st.accepted, 1);
        assert_eq!(
            g.last_fault(0, DropReason::DetectionInvalid)
                .map(|f| f.field),
            Some("confidence")
        );
    }

    #[test]
    fn warnings_are_rate_limited_per_sensor_and_reason() {
        let mut g = guard(&[1, 2]);
        assert_eq!(g.should_log(0, DropReason::Schema, 0), None, "no fault yet");
        let mut f = frame(1, S, &[]);
        f.header.schema_version = 99;
        g.check(0, &f, 0);
        let w = g.should_log(0, DropReason::Schema, 0).expect("first line");
        assert_eq!(
            (w.fault.field, w.fault.value, w.suppressed),
            ("schema_version", 99.0, 0)
        );
        for t in 1..=3 {
            g.check(0, &f, 0);
            assert_eq!(g.should_log(0, DropReason::Schema, t * S), None);
        }
        // Another sensor has its own budget.
        let mut f2 = frame(2, S, &[]);
        f2.header.schema_version = 98;
        g.check(1, &f2, 0);
        assert!(g.should_log(1, DropReason::Schema, 3 * S).is_some());
        g.check(0, &f, 0);
        let w = g
            .should_log(0, DropReason::Schema, 10 * S)
            .expect("interval passed");
        assert_eq!(w.suppressed, 3);
    }
}
