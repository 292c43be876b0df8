//! The settings of the [`Scheduler`](super::Scheduler): the step period, the firing mode
//! (replay or real time, eager or not), the late-frame horizon, the sensor timeout and the slot
//! limits, with their validation and
//! the errors [`Scheduler::new`](super::Scheduler::new) refuses a configuration with.

use thiserror::Error;

#[cfg(doc)]
use super::Scheduler;

/// Upper bound of [`SchedulerConfig::max_batches_per_step`]: [`Scheduler::with_batches`] builds
/// a step's batches in a stack array of this size.
pub const MAX_BATCHES_PER_STEP_LIMIT: usize = 128;

/// Upper bound of [`SchedulerConfig::max_pending_per_sensor`] (each slot holds one full frame,
/// about 8 KiB).
pub const MAX_PENDING_PER_SENSOR_LIMIT: usize = 4096;

/// Upper bound of [`SchedulerConfig::horizon_ns`] in whole steps: a re-run is bounded work,
/// and a caller keeps a tracker snapshot per step of the horizon.
pub const MAX_HORIZON_STEPS: i64 = 64;

/// When steps fire.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Mode {
    /// On watermarks only: offline replay, bit-identical output.
    Replay,
    /// On watermarks, or at each step's wall deadline at the latest.
    RealTime {
        /// Sample-time nanoseconds per wall nanosecond (1.0 = real time, 2.0 = twice as fast).
        speed: f64,
        /// How long past a step's wall time it waits for lagging sensors, ns.
        slack_ns: i64,
    },
}

/// Settings of a [`Scheduler`].
#[derive(Debug, Clone, PartialEq)]
pub struct SchedulerConfig {
    /// Δ, the step period on sample time, ns (default 100 ms, the radar rate).
    pub step_ns: i64,
    /// Replay or real-time firing.
    pub mode: Mode,
    /// Wall-time silence after which a sensor is absent, ns (default 10 s).
    pub sensor_timeout_ns: i64,
    /// Per-sensor overrides of `sensor_timeout_ns`: `(sensor id, ns)` (a sensor's
    /// `liveness_timeout_ms` in sensors.toml); the others use `sensor_timeout_ns`.
    pub sensor_timeouts_ns: Vec<(u16, i64)>,
    /// Pending-frame slots per sensor (default 64).
    pub max_pending_per_sensor: usize,
    /// Most frames handed to one step (default 32, at most [`MAX_BATCHES_PER_STEP_LIMIT`]);
    /// frames beyond it are dropped and counted as overflow of their sensor.
    pub max_batches_per_step: usize,
    /// Real time: how far back a late frame is still folded in, ns (0, the default: a frame
    /// for a closed window is dropped). A frame whose window closed at most this long before
    /// the newest closed window is kept, and the caller re-runs the steps from its window on
    /// ([`Scheduler::take_rewind`](super::Scheduler::take_rewind)); older ones are dropped.
    /// Rounded up to whole steps.
    pub horizon_ns: i64,
    /// Real time, with a horizon: fire a step as soon as a frame of its window (or a later
    /// one) has arrived from any live sensor, instead of waiting for every sensor's watermark
    /// or the deadline. The other sensors' frames of that window then arrive late and are
    /// folded in by re-running the step: the first revision of a step is out as soon as its
    /// first frame is there, and the last revision is what a replay would give.
    pub eager: bool,
    /// With a horizon: fired frames kept per sensor for re-runs (default 64). When a sensor
    /// holds more, its oldest kept frame is let go and no re-run can start at or before its
    /// step (counted in [`SchedulerStats::kept_evicted`](super::SchedulerStats)).
    pub max_kept_per_sensor: usize,
}

impl Default for SchedulerConfig {
    fn default() -> Self {
        Self {
            step_ns: 100_000_000,
            mode: Mode::Replay,
            sensor_timeout_ns: 10_000_000_000,
            sensor_timeouts_ns: Vec::new(),
            max_pending_per_sensor: 64,
            max_batches_per_step: 32,
            horizon_ns: 0,
            eager: false,
            max_kept_per_sensor: 64,
        }
    }
}

impl SchedulerConfig {
    /// Checks every setting; the error names the first problem found.
    pub fn validate(&self) -> Result<(), SchedulerError> {
        if self.step_ns <= 0 {
            return Err(SchedulerError::StepNotPositive(self.step_ns));
        }
        if let Mode::RealTime { speed, slack_ns } = self.mode {
            if !speed.is_finite() || speed <= 0.0 {
                return Err(SchedulerError::InvalidSpeed(speed));
            }
            if slack_ns < 0 {
                return Err(SchedulerError::NegativeSlack(slack_ns));
            }
        }
        if self.sensor_timeout_ns <= 0 {
            return Err(SchedulerError::TimeoutNotPositive(self.sensor_timeout_ns));
        }
        if let Some(&(_, t)) = self.sensor_timeouts_ns.iter().find(|(_, t)| *t <= 0) {
            return Err(SchedulerError::TimeoutNotPositive(t));
        }
        if !(1..=MAX_PENDING_PER_SENSOR_LIMIT).contains(&self.max_pending_per_sensor) {
            return Err(SchedulerError::PendingOutOfRange(
                self.max_pending_per_sensor,
            ));
        }
        if !(1..=MAX_BATCHES_PER_STEP_LIMIT).contains(&self.max_batches_per_step) {
            return Err(SchedulerError::BatchesOutOfRange(self.max_batches_per_step));
        }
        if self.horizon_ns < 0
            || self.horizon_ns.saturating_add(self.step_ns - 1) / self.step_ns > MAX_HORIZON_STEPS
        {
            return Err(SchedulerError::HorizonOutOfRange(self.horizon_ns));
        }
        if self.horizon_ns > 0 && !matches!(self.mode, Mode::RealTime { .. }) {
            return Err(SchedulerError::HorizonInReplay);
        }
        if self.eager && self.horizon_ns < self.step_ns {
            return Err(SchedulerError::EagerNeedsHorizon {
                horizon_ns: self.horizon_ns,
                step_ns: self.step_ns,
            });
        }
        if self.horizon_ns > 0
            && !(1..=MAX_PENDING_PER_SENSOR_LIMIT).contains(&self.max_kept_per_sensor)
        {
            return Err(SchedulerError::KeptOutOfRange(self.max_kept_per_sensor));
        }
        Ok(())
    }
}

/// A configuration [`Scheduler::new`] refused.
#[derive(Debug, Error, PartialEq)]
pub enum SchedulerError {
    /// `step_ns` is zero or negative.
    #[error("invalid scheduler config: step_ns must be > 0, got {0}")]
    StepNotPositive(i64),
    /// The real-time speed is zero, negative or not finite.
    #[error("invalid scheduler config: real-time speed must be finite and > 0, got {0}")]
    InvalidSpeed(f64),
    /// The real-time slack is negative.
    #[error("invalid scheduler config: real-time slack_ns must be >= 0, got {0}")]
    NegativeSlack(i64),
    /// `sensor_timeout_ns` is zero or negative.
    #[error("invalid scheduler config: sensor_timeout_ns must be > 0, got {0}")]
    TimeoutNotPositive(i64),
    /// `max_pending_per_sensor` is outside `1..=MAX_PENDING_PER_SENSOR_LIMIT`.
    #[error(
        "invalid scheduler config: max_pending_per_sensor must be in 1..={MAX_PENDING_PER_SENSOR_LIMIT}, got {0}"
    )]
    PendingOutOfRange(usize),
    /// `max_batches_per_step` is outside `1..=MAX_BATCHES_PER_STEP_LIMIT`.
    #[error(
        "invalid scheduler config: max_batches_per_step must be in 1..={MAX_BATCHES_PER_STEP_LIMIT}, got {0}"
    )]
    BatchesOutOfRange(usize),
    /// `horizon_ns` is negative or longer than [`MAX_HORIZON_STEPS`] steps.
    #[error(
        "invalid scheduler config: horizon_ns must be >= 0 and at most {MAX_HORIZON_STEPS} steps, got {0}"
    )]
    HorizonOutOfRange(i64),
    /// A horizon was asked for in replay mode (a replay has no late frames).
    #[error(
        "invalid scheduler config: a late-frame horizon applies to real-time mode only (a replay waits for every frame)"
    )]
    HorizonInReplay,
    /// Eager firing without a horizon of at least one step.
    #[error(
        "invalid scheduler config: eager firing needs a horizon of at least one step ({step_ns} ns) to fold in the frames that arrive after a step fired, got {horizon_ns} ns"
    )]
    EagerNeedsHorizon {
        /// The horizon asked for.
        horizon_ns: i64,
        /// The step.
        step_ns: i64,
    },
    /// `max_kept_per_sensor` is outside `1..=MAX_PENDING_PER_SENSOR_LIMIT`.
    #[error(
        "invalid scheduler config: max_kept_per_sensor must be in 1..={MAX_PENDING_PER_SENSOR_LIMIT}, got {0}"
    )]
    KeptOutOfRange(usize),
    /// The sensor list is empty.
    #[error("invalid scheduler config: no sensors configured")]
    NoSensors,
    /// A per-sensor timeout names a sensor that is not in the sensor list.
    #[error("invalid scheduler config: a sensor timeout is set for unknown sensor id {0}")]
    UnknownTimeoutSensor(u16),
    /// A sensor id appears twice in the sensor list.
    #[error("invalid scheduler config: sensor id {0} is configured twice")]
    DuplicateSensor(u16),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scheduler::Scheduler;

    #[test]
    fn config_validation() {
        let ok = SchedulerConfig::default();
        assert_eq!(ok.validate(), Ok(()));
        let bad = |f: fn(&mut SchedulerConfig)| {
            let mut c = SchedulerConfig::default();
            f(&mut c);
            Scheduler::new(c, &[1]).expect_err("invalid")
        };
        assert_eq!(bad(|c| c.step_ns = 0), SchedulerError::StepNotPositive(0));
        assert_eq!(bad(|c| c.step_ns = -5), SchedulerError::StepNotPositive(-5));
        for speed in [0.0, -1.0, f64::INFINITY] {
            let c = SchedulerConfig {
                mode: Mode::RealTime { speed, slack_ns: 0 },
                ..SchedulerConfig::default()
            };
            assert_eq!(
                Scheduler::new(c, &[1]).expect_err("invalid"),
                SchedulerError::InvalidSpeed(speed)
            );
        }
        let c = SchedulerConfig {
            mode: Mode::RealTime {
                speed: f64::NAN,
                slack_ns: 0,
            },
            ..SchedulerConfig::default()
        };
        assert!(matches!(
            Scheduler::new(c, &[1]),
            Err(SchedulerError::InvalidSpeed(v)) if v.is_nan()
        ));
        assert_eq!(
            bad(|c| c.mode = Mode::RealTime {
                speed: 1.0,
                slack_ns: -1
            }),
            SchedulerError::NegativeSlack(-1)
        );
        assert_eq!(
            bad(|c| c.sensor_timeout_ns = 0),
            SchedulerError::TimeoutNotPositive(0)
        );
        assert_eq!(
            bad(|c| c.max_pending_per_sensor = 0),
            SchedulerError::PendingOutOfRange(0)
        );
        assert_eq!(
            bad(|c| c.max_batches_per_step = 0),
            SchedulerError::BatchesOutOfRange(0)
        );
        assert_eq!(
            bad(|c| c.max_batches_per_step = MAX_BATCHES_PER_STEP_LIMIT + 1),
            SchedulerError::BatchesOutOfRange(MAX_BATCHES_PER_STEP_LIMIT + 1)
        );
        let rt = Mode::RealTime {
            speed: 1.0,
            slack_ns: 0,
        };
        assert_eq!(
            bad(|c| c.horizon_ns = -1),
            SchedulerError::HorizonOutOfRange(-1)
        );
        assert_eq!(
            bad(|c| c.horizon_ns = MAX_HORIZON_STEPS * c.step_ns + 1),
            SchedulerError::HorizonOutOfRange(MAX_HORIZON_STEPS * 100_000_000 + 1)
        );
        assert_eq!(bad(|c| c.horizon_ns = 1), SchedulerError::HorizonInReplay);
        let e = Scheduler::new(
            SchedulerConfig {
                mode: rt,
                eager: true,
                horizon_ns: 99_000_000,
                ..SchedulerConfig::default()
            },
            &[1],
        )
        .expect_err("invalid");
        assert_eq!(
            e,
            SchedulerError::EagerNeedsHorizon {
                horizon_ns: 99_000_000,
                step_ns: 100_000_000
            }
        );
        let e = Scheduler::new(
            SchedulerConfig {
                mode: rt,
                horizon_ns: 500_000_000,
                max_kept_per_sensor: 0,
                ..SchedulerConfig::default()
            },
            &[1],
        )
        .expect_err("invalid");
        assert_eq!(e, SchedulerError::KeptOutOfRange(0));
        assert_eq!(
            Scheduler::new(ok.clone(), &[]).expect_err("invalid"),
            SchedulerError::NoSensors
        );
        let e = Scheduler::new(ok, &[3, 4, 3]).expect_err("invalid");
        assert_eq!(e, SchedulerError::DuplicateSensor(3));
        assert!(e.to_string().contains("sensor id 3"), "{e}");
    }
}
