//! Per-sensor liveness in the [`Scheduler`]: the state kept per sensor (first stamp,
//! watermark, ended, absent, last heard, pending frames), marking silent sensors absent
//! ([`SchedulerConfig::sensor_timeout_ns`](super::SchedulerConfig::sensor_timeout_ns), or the
//! sensor's own from `sensor_timeouts_ns`) and the
//! view of a sensor for health reports ([`Scheduler::sensor_view`]). A frame of an ended or
//! absent sensor revives it in [`Scheduler::offer_with`].

use super::{Presence, Scheduler, SensorView};

/// The scheduler's view of one sensor.
#[derive(Debug, Clone, Copy)]
pub(super) struct SensorState {
    pub(super) id: u16,
    /// Silence after which it is absent, ns of wall time.
    pub(super) timeout_ns: i64,
    pub(super) first_stamp_ns: Option<i64>,
    /// Newest stamp received.
    pub(super) watermark_ns: Option<i64>,
    pub(super) eos: bool,
    pub(super) absent: bool,
    pub(super) last_heard_mono_ns: Option<i64>,
    pub(super) pending: usize,
    /// Fired frames kept for re-runs (horizon > 0).
    pub(super) kept: usize,
}

impl Scheduler {
    /// Marks silent sensors absent. A full sensor is held back by the caller, not silent.
    pub(super) fn update_presence(&mut self, now_mono_ns: i64) {
        let first_poll = *self.first_poll_mono_ns.get_or_insert(now_mono_ns);
        let p = self.cfg.max_pending_per_sensor;
        for (s, c) in self.sensors.iter_mut().zip(&mut self.stats.sensors) {
            if s.eos || s.absent {
                continue;
            }
            if s.pending >= p {
                s.last_heard_mono_ns = Some(
                    s.last_heard_mono_ns
                        .map_or(now_mono_ns, |t| t.max(now_mono_ns)),
                );
                continue;
            }
            let since = s.last_heard_mono_ns.unwrap_or(first_poll);
            if now_mono_ns.saturating_sub(since) > s.timeout_ns {
                s.absent = true;
                c.absent_transitions += 1;
            }
        }
    }

    /// Where the sensor at `sensor_index` stands, for health reports; `None` out of range.
    pub fn sensor_view(&self, sensor_index: usize) -> Option<SensorView> {
        let s = self.sensors.get(sensor_index)?;
        Some(SensorView {
            presence: if s.eos {
                Presence::Ended
            } else if s.absent {
                Presence::Absent
            } else if s.last_heard_mono_ns.is_none() {
                Presence::Waiting
            } else {
                Presence::Live
            },
            watermark_ns: s.watermark_ns,
            last_heard_mono_ns: s.last_heard_mono_ns,
            pending: s.pending,
            kept: s.kept,
        })
    }
}
