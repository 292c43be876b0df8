//! The deterministic fixed-step scheduler (DESIGN §5).
//!
//! It owns everything between the detection subscribers and [`roadfuse_fusion::Tracker::step`]:
//! the pending frames of every sensor, the step grid, the decision of *when* a step fires, the
//! order in which a step's frames are handed to the tracker, and the per-sensor counters
//! (accepted, late, overflow, absent transitions, end-of-stream).
//!
//! It is a pure library: it never reads a clock. The caller passes the monotonic "now" (ns, the
//! same clock as the `recv_mono_ns` it gives to [`Scheduler::offer`]) to [`Scheduler::poll`].
//!
//! Files: this one holds the [`Scheduler`], its pending-frame slots and the step cycle (offer,
//! poll, batches, finish); `config.rs` its settings and their validation; `outputs.rs` what it
//! reports (offers, steps, frame metadata, counters, sensor views); `grid.rs` the step grid and
//! the firing rule (`t_0`, deadlines, watermarks, skipping idle steps, rebasing);
//! `presence.rs` the per-sensor liveness bookkeeping (absent, ended); `history.rs` the fired
//! frames kept for re-runs within the horizon and the late frames folded in.
//!
//! # Contract
//! - Steps are `t_k = t_0 + k·Δ` on **sample** time (Δ = [`SchedulerConfig::step_ns`]). Step `k`
//!   takes the frames with `t_{k−1} < stamp ≤ t_k` (a frame exactly at `t_k` belongs to step
//!   `k`). `t_0` is on the Δ grid: the smallest multiple of Δ that is ≥ the first stamp.
//! - [`Mode::Replay`]: step `k` fires when every *live* sensor's watermark (its newest stamp, or
//!   +∞ after its end-of-stream frame) has reached `t_k`. `t_0` is fixed once every live sensor
//!   has a watermark (or has ended), as the grid ceiling of the smallest first stamp. The output
//!   is bit-identical whatever the interleaving of the sensors' frames, provided each sensor's
//!   own frames arrive in stamp order and the caller honours [`Scheduler::can_accept`].
//! - [`Mode::RealTime`]: a step also fires at its wall deadline, even if watermarks lag. The wall
//!   anchor is the first frame received (stamp `s`, receive time `m`):
//!   `wall(t) = m + (t − s) / speed`, `deadline(k) = wall(t_k) + slack_ns`, and
//!   `t_0 = ceil_grid(s)`. A frame for an already-closed window is *late*: counted and dropped
//!   — unless it is within the horizon ([`SchedulerConfig::horizon_ns`]): then it is kept with
//!   its step and the caller re-runs from there (`history.rs`; [`crate::engine`] does it).
//!   With [`SchedulerConfig::eager`] a step also fires as soon as any sensor's frame of its
//!   window (or a later one) has arrived ([`Trigger::Arrival`]).
//! - The frames of a step are ordered by (stamp, configured sensor order, arrival), never by
//!   arrival alone.
//! - A sensor silent for more than [`SchedulerConfig::sensor_timeout_ns`] of wall time (since
//!   its last frame, or since the first poll if it never sent one) is *absent*: steps fire
//!   without waiting for it until it sends again. A sensor whose pending slots are all full is
//!   not silent (the caller is holding it back), so it never becomes absent.
//! - A frame flagged [`roadfuse_wire::FLAG_END_OF_STREAM`] finishes its sensor; its detections,
//!   if it carries any, are accepted first like any frame (an end-of-stream frame with no
//!   detections is a pure marker and produces no batch). Once every sensor has ended or is
//!   absent (and at least one has ended), the remaining steps up to the newest pending stamp
//!   fire and then [`Scheduler::is_done`] is true. End-of-stream ends only a replay: in
//!   [`Mode::RealTime`] a later frame of an ended sensor revives it (a restarted driver, whose
//!   sequence starts at 0 again, which is not checked), counted in
//!   [`SensorCounters::restarts`] (as is a frame of an absent sensor). The node still ends when
//!   every sensor has ended at the same time.
//! - Deadline firing can be held back: [`Scheduler::poll_due`] with `deadline_ok = false` fires
//!   only on watermarks, for a caller that still has unread frames queued (after a stall);
//!   `now` should be taken before the caller drained its inputs.
//! - Bounded work: [`Scheduler::poll`] returns one step per call and the caller decides how many
//!   to fire per round (the tracker node: at most 32, checking its stop flag between them).
//!   [`Scheduler::skip_idle_steps`] jumps over a long run of due steps holding no frame in O(1)
//!   (counted in [`SchedulerStats::skipped_steps`]); the caller uses it only when firing those
//!   steps would not change its output (an empty tracker). [`Scheduler::rebase`] restarts the
//!   grid for a time base that went back for good.
//! - Input validation is not the scheduler's: the input boundary
//!   ([`crate::boundary::InputGuard`]) checks schema, count, identity, stamps and detections
//!   first; [`Scheduler::offer_with`] keeps only the detections it passed.
//! - Back-pressure instead of loss: each sensor has [`SchedulerConfig::max_pending_per_sensor`]
//!   slots. The caller reads a sensor's subscriber only while [`Scheduler::can_accept`] is true.
//!   A sensor whose slots are all full cannot block a step (it cannot deliver more until a step
//!   frees a slot); so if one sensor has more frames in one window than it has slots, that
//!   window fires with the first ones and the rest arrive late. This is deterministic too, but
//!   it loses data: size the slots above the frames per sensor per step.
//!
//! # Allocation
//! [`Scheduler::new`] allocates every slot (a [`FrameHeader`] copy and a `Vec` of capacity
//! [`MAX_DETECTIONS`] each) and the selection buffer. [`Scheduler::offer`],
//! [`Scheduler::offer_with`], [`Scheduler::poll`], [`Scheduler::poll_due`],
//! [`Scheduler::skip_idle_steps`], [`Scheduler::with_batches`], [`Scheduler::with_kept_batches`]
//! and [`Scheduler::finish_step`] allocate nothing (with a horizon, the kept frames live in
//! `max_kept_per_sensor` more preallocated slots per sensor).
//!
//! # Use
//! ```text
//! loop {
//!     now = clock()
//!     for each sensor i with sched.can_accept(i): read a frame, guard.check, sched.offer_with
//!     if the tracker is empty: sched.skip_idle_steps(now, drained, 32)
//!     up to 32 times, while !stop() and let Some(step) = sched.poll_due(now, drained) {
//!         sched.with_batches(|batches, meta| tracker.step(step.t_k_ns, batches));
//!         sched.finish_step();
//!     }
//!     if sched.is_done() { break }
//!     wait for frames, at most until sched.next_deadline_mono_ns()
//! }
//! ```
//! In replay the caller should still poll now and then while waiting, so that a dead driver is
//! eventually declared absent.

use std::fmt;

use roadfuse_fusion::SensorBatch;
use roadfuse_wire::{
    Detection, DetectionFrame, FLAG_END_OF_STREAM, FLAG_HEARTBEAT, FrameHeader, MAX_DETECTIONS,
};

mod config;
mod grid;
mod history;
mod outputs;
mod presence;

pub use config::{
    MAX_BATCHES_PER_STEP_LIMIT, MAX_HORIZON_STEPS, MAX_PENDING_PER_SENSOR_LIMIT, Mode,
    SchedulerConfig, SchedulerError,
};
pub use outputs::{
    FrameMeta, Offer, Presence, SchedulerStats, SensorCounters, SensorView, Step, Trigger,
};

use grid::{Anchor, ceil_grid};
use presence::SensorState;

/// One pending frame.
struct Slot {
    in_use: bool,
    header: FrameHeader,
    detections: Vec<Detection>,
    recv_mono_ns: i64,
    arrival: u64,
    /// `Some(k)`: already handed to step `k`, kept for re-runs (horizon > 0); `None`: pending.
    kept: Option<u64>,
}

/// A frame selected for the current step; the derived order is the contract order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Pick {
    stamp_ns: i64,
    rank: usize,
    arrival: u64,
    slot: usize,
}

const EMPTY_META: FrameMeta = FrameMeta {
    sensor_id: 0,
    sequence: 0,
    stamp_ns: 0,
    publish_mono_ns: 0,
    recv_mono_ns: 0,
};

/// The deterministic fixed-step scheduler; see the [module documentation](self).
pub struct Scheduler {
    cfg: SchedulerConfig,
    sensors: Vec<SensorState>,
    /// `region` slots per sensor, sensor `i` owning `i·R .. (i+1)·R`: up to
    /// `max_pending_per_sensor` pending frames and, with a horizon, up to
    /// `max_kept_per_sensor` kept ones.
    slots: Vec<Slot>,
    region: usize,
    /// The horizon in whole steps (0: late frames are dropped).
    horizon_steps: u64,
    /// No re-run may start before this step (its frames, or earlier ones, were let go).
    min_rewind_k: u64,
    /// The earliest step a folded frame asks to re-run from, until taken.
    rewind: Option<u64>,
    /// The frames of the current step, in contract order.
    picks: Vec<Pick>,
    /// The step returned by the last poll, until `finish_step`.
    current: Option<Step>,
    t0_ns: Option<i64>,
    /// Index of the next step to fire (or of `current`).
    next_k: u64,
    /// Every stamp ≤ this belongs to a closed window.
    closed_ns: Option<i64>,
    anchor: Option<Anchor>,
    first_poll_mono_ns: Option<i64>,
    arrivals: u64,
    stats: SchedulerStats,
}

impl fmt::Debug for Scheduler {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Scheduler")
            .field("cfg", &self.cfg)
            .field("sensors", &self.sensors)
            .field("current", &self.current)
            .field("t0_ns", &self.t0_ns)
            .field("next_k", &self.next_k)
            .field("closed_ns", &self.closed_ns)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Scheduler {
    /// Validates `cfg` and preallocates every slot. `sensor_ids` are in configured order (the
    /// order used for ties).
    pub fn new(cfg: SchedulerConfig, sensor_ids: &[u16]) -> Result<Self, SchedulerError> {
        cfg.validate()?;
        if sensor_ids.is_empty() {
            return Err(SchedulerError::NoSensors);
        }
        for (i, id) in sensor_ids.iter().enumerate() {
            if sensor_ids[..i].contains(id) {
                return Err(SchedulerError::DuplicateSensor(*id));
            }
        }
        if let Some(&(id, _)) = cfg
            .sensor_timeouts_ns
            .iter()
            .find(|(id, _)| !sensor_ids.contains(id))
        {
            return Err(SchedulerError::UnknownTimeoutSensor(id));
        }
        let horizon_steps =
            u64::try_from(cfg.horizon_ns.saturating_add(cfg.step_ns - 1) / cfg.step_ns)
                .unwrap_or(0);
        let region = cfg.max_pending_per_sensor
            + if horizon_steps > 0 {
                cfg.max_kept_per_sensor
            } else {
                0
            };
        let n_slots = sensor_ids.len() * region;
        let slots = (0..n_slots)
            .map(|_| Slot {
                in_use: false,
                header: FrameHeader {
                    schema_version: 0,
                    sensor_id: 0,
                    flags: 0,
                    sequence: 0,
                    stamp_ns: 0,
                    publish_mono_ns: 0,
                    count: 0,
                    reserved: 0,
                },
                detections: Vec::with_capacity(MAX_DETECTIONS),
                recv_mono_ns: 0,
                arrival: 0,
                kept: None,
            })
            .collect();
        let sensors = sensor_ids
            .iter()
            .map(|&id| SensorState {
                id,
                timeout_ns: cfg
                    .sensor_timeouts_ns
                    .iter()
                    .find(|(i, _)| *i == id)
                    .map_or(cfg.sensor_timeout_ns, |&(_, t)| t),
                first_stamp_ns: None,
                watermark_ns: None,
                eos: false,
                absent: false,
                last_heard_mono_ns: None,
                pending: 0,
                kept: 0,
            })
            .collect();
        let stats = SchedulerStats {
            sensors: sensor_ids
                .iter()
                .map(|&sensor_id| SensorCounters {
                    sensor_id,
                    ..SensorCounters::default()
                })
                .collect(),
            ..SchedulerStats::default()
        };
        Ok(Self {
            cfg,
            sensors,
            slots,
            region,
            horizon_steps,
            min_rewind_k: 0,
            rewind: None,
            picks: Vec::with_capacity(n_slots),
            current: None,
            t0_ns: None,
            next_k: 0,
            closed_ns: None,
            anchor: None,
            first_poll_mono_ns: None,
            arrivals: 0,
            stats,
        })
    }

    /// The configuration in force.
    pub fn config(&self) -> &SchedulerConfig {
        &self.cfg
    }

    /// Position of `sensor_id` in the configured order.
    pub fn sensor_index(&self, sensor_id: u16) -> Option<usize> {
        self.sensors.iter().position(|s| s.id == sensor_id)
    }

    /// Whether the sensor at `sensor_index` has a free slot, i.e. whether the caller may read
    /// another frame from its subscriber. False for an index out of range.
    pub fn can_accept(&self, sensor_index: usize) -> bool {
        self.sensors
            .get(sensor_index)
            .is_some_and(|s| s.pending < self.cfg.max_pending_per_sensor)
    }

    /// Takes a received frame (copying its header and its `header.count` detections into a
    /// slot) and says what became of it. `recv_mono_ns` is when it was received.
    pub fn offer(&mut self, frame: &DetectionFrame, recv_mono_ns: i64) -> Offer {
        self.offer_with(frame, recv_mono_ns, |_, _| true)
    }

    /// [`Self::offer`] keeping only the detections for which `keep(index, detection)` is true
    /// (the input boundary drops invalid or out-of-site detections this way, without copying
    /// the frame). A frame whose detections are all dropped still counts as a frame: it
    /// advances its sensor's watermark and is handed to its step as an empty batch.
    ///
    /// In [`Mode::RealTime`] a frame from a sensor that has ended revives it (a restarted
    /// driver; counted in [`SensorCounters::restarts`]); in [`Mode::Replay`] it is refused as
    /// [`Offer::AfterEndOfStream`].
    pub fn offer_with(
        &mut self,
        frame: &DetectionFrame,
        recv_mono_ns: i64,
        keep: impl Fn(usize, &Detection) -> bool,
    ) -> Offer {
        let h = frame.header;
        let Some(i) = self.sensor_index(h.sensor_id) else {
            return Offer::UnknownSensor;
        };
        let full = !self.can_accept(i);
        let closed = self.closed_ns;
        let realtime = matches!(self.cfg.mode, Mode::RealTime { .. });
        let s = &mut self.sensors[i];
        let c = &mut self.stats.sensors[i];
        if s.eos {
            if !realtime {
                return Offer::AfterEndOfStream;
            }
            // A live sensor's driver was restarted: end-of-stream ended only that run.
            s.eos = false;
            c.end_of_stream = false;
            c.restarts += 1;
        } else if s.absent {
            c.restarts += 1;
        }
        s.last_heard_mono_ns = Some(recv_mono_ns);
        s.absent = false;
        let eos = h.flags & FLAG_END_OF_STREAM != 0;
        if eos {
            s.eos = true;
            c.end_of_stream = true;
        }
        if eos && h.count == 0 {
            c.accepted += 1;
            return Offer::Accepted;
        }
        if h.flags & FLAG_HEARTBEAT != 0 && h.count == 0 {
            c.heartbeats += 1;
            return Offer::Accepted;
        }
        if closed.is_some_and(|t| h.stamp_ns <= t) {
            s.watermark_ns = Some(s.watermark_ns.map_or(h.stamp_ns, |w| w.max(h.stamp_ns)));
            return self.fold(i, frame, recv_mono_ns, keep);
        }
        if full {
            c.overflow += 1;
            return Offer::Overflow;
        }
        s.first_stamp_ns.get_or_insert(h.stamp_ns);
        s.watermark_ns = Some(s.watermark_ns.map_or(h.stamp_ns, |w| w.max(h.stamp_ns)));
        s.pending += 1;
        c.accepted += 1;

        if self.anchor.is_none() && realtime {
            self.anchor = Some(Anchor {
                stamp_ns: h.stamp_ns,
                mono_ns: recv_mono_ns,
            });
            self.set_t0(ceil_grid(h.stamp_ns, self.cfg.step_ns));
        }

        // A free slot exists: `pending` was below its limit before this frame.
        self.store(i, frame, recv_mono_ns, None, keep);
        Offer::Accepted
    }

    /// Copies `frame` (its detections passing `keep`) into a free slot of sensor `i`, pending
    /// (`kept` = `None`) or kept for step `k`. The caller has checked that the sensor's region
    /// has room.
    fn store(
        &mut self,
        i: usize,
        frame: &DetectionFrame,
        recv_mono_ns: i64,
        kept: Option<u64>,
        keep: impl Fn(usize, &Detection) -> bool,
    ) {
        let r = self.region;
        let arrival = self.arrivals;
        self.arrivals += 1;
        if let Some(slot) = self.slots[i * r..(i + 1) * r]
            .iter_mut()
            .find(|slot| !slot.in_use)
        {
            slot.in_use = true;
            slot.kept = kept;
            slot.header = frame.header;
            slot.detections.clear();
            let chosen = frame
                .detections()
                .iter()
                .enumerate()
                .filter(|(j, d)| keep(*j, d))
                .map(|(_, d)| *d);
            slot.detections.extend(chosen);
            slot.header.count = slot.detections.len() as u32;
            slot.recv_mono_ns = recv_mono_ns;
            slot.arrival = arrival;
        }
    }

    /// The next step due at `now_mono_ns`, if any. Calling `poll` again before
    /// [`Self::finish_step`] returns the same step. Returning a step closes its window: a frame
    /// offered afterwards with a stamp ≤ `t_k` is late.
    pub fn poll(&mut self, now_mono_ns: i64) -> Option<Step> {
        self.poll_due(now_mono_ns, true)
    }

    /// [`Self::poll`], with deadline firing allowed only when `deadline_ok` is true. In
    /// real-time mode the caller passes `false` while its inputs still hold frames it has not
    /// read yet (e.g. after the process was stalled): a step then fires only once its
    /// watermark is reached, and the queued frames are read before windows close by
    /// deadline, so a stall does not turn them all into late frames. `now_mono_ns` should be
    /// a time taken *before* the caller last drained its inputs.
    pub fn poll_due(&mut self, now_mono_ns: i64, deadline_ok: bool) -> Option<Step> {
        if let Some(step) = self.current {
            return Some(step);
        }
        self.update_presence(now_mono_ns);
        if self.is_done() {
            return None;
        }
        self.fix_t0_replay();
        self.t0_ns?;
        let k = self.next_k;
        let t_k = self.t_of(k);
        let trigger = self.due(t_k, now_mono_ns, deadline_ok)?;

        self.pick(|slot| slot.kept.is_none() && slot.header.stamp_ns <= t_k);
        let limit = self.cfg.max_batches_per_step;
        if self.picks.len() > limit {
            for pick in &self.picks[limit..] {
                self.slots[pick.slot].in_use = false;
                self.sensors[pick.rank].pending -= 1;
                self.stats.sensors[pick.rank].overflow += 1;
            }
            self.picks.truncate(limit);
        }
        self.closed_ns = Some(t_k);

        self.stats.steps += 1;
        match trigger {
            Trigger::Watermark => self.stats.watermark_steps += 1,
            Trigger::Deadline => self.stats.deadline_steps += 1,
            Trigger::EndOfStream => self.stats.eos_steps += 1,
            Trigger::Arrival => self.stats.arrival_steps += 1,
        }
        let step = Step {
            k,
            t_k_ns: t_k,
            trigger,
            n_frames: self.picks.len(),
        };
        self.current = Some(step);
        Some(step)
    }

    /// Selects the slots in use that `which` accepts into `picks`, in contract order.
    fn pick(&mut self, which: impl Fn(&Slot) -> bool) {
        self.picks.clear();
        let r = self.region;
        for (j, slot) in self.slots.iter().enumerate() {
            if slot.in_use && which(slot) {
                self.picks.push(Pick {
                    stamp_ns: slot.header.stamp_ns,
                    rank: j / r,
                    arrival: slot.arrival,
                    slot: j,
                });
            }
        }
        self.picks.sort_unstable();
    }

    /// Calls `f` with the frames of the step returned by the last [`Self::poll`] as fusion
    /// batches, in contract order (stamp, configured sensor order, arrival), and their metadata
    /// in the same order. Both slices are empty when no step is pending. Allocates nothing:
    /// the slices live in stack arrays of [`MAX_BATCHES_PER_STEP_LIMIT`] entries; a step never
    /// holds more than [`SchedulerConfig::max_batches_per_step`] frames (the extra frames are
    /// dropped at poll and counted as overflow of their sensor).
    pub fn with_batches<R>(&self, f: impl FnOnce(&[SensorBatch<'_>], &[FrameMeta]) -> R) -> R {
        let n = if self.current.is_some() {
            self.picks.len()
        } else {
            0
        };
        self.batches_of_picks(n, f)
    }

    /// Calls `f` with the batches and metadata of the first `n` picks.
    fn batches_of_picks<R>(
        &self,
        n: usize,
        f: impl FnOnce(&[SensorBatch<'_>], &[FrameMeta]) -> R,
    ) -> R {
        let empty = SensorBatch {
            sensor_id: 0,
            stamp_ns: 0,
            detections: &[],
        };
        let mut batches = [empty; MAX_BATCHES_PER_STEP_LIMIT];
        let mut meta = [EMPTY_META; MAX_BATCHES_PER_STEP_LIMIT];
        let n = n.min(self.picks.len()).min(MAX_BATCHES_PER_STEP_LIMIT);
        for (j, pick) in self.picks[..n].iter().enumerate() {
            let slot = &self.slots[pick.slot];
            batches[j] = SensorBatch {
                sensor_id: slot.header.sensor_id,
                stamp_ns: slot.header.stamp_ns,
                detections: &slot.detections,
            };
            meta[j] = FrameMeta {
                sensor_id: slot.header.sensor_id,
                sequence: slot.header.sequence,
                stamp_ns: slot.header.stamp_ns,
                publish_mono_ns: slot.header.publish_mono_ns,
                recv_mono_ns: slot.recv_mono_ns,
            };
        }
        f(&batches[..n], &meta[..n])
    }

    /// Closes the window of the last polled step and frees its slots. Does nothing when no
    /// step is pending.
    pub fn finish_step(&mut self) {
        let Some(step) = self.current.take() else {
            return;
        };
        let keep = self.horizon_steps > 0;
        for pick in &self.picks {
            self.sensors[pick.rank].pending -= 1;
            if keep {
                self.slots[pick.slot].kept = Some(step.k);
                self.sensors[pick.rank].kept += 1;
            } else {
                self.slots[pick.slot].in_use = false;
            }
        }
        self.picks.clear();
        self.next_k = step.k + 1;
        if keep {
            for i in 0..self.sensors.len() {
                self.enforce_kept_limit(i);
            }
            self.release_kept(self.next_k.saturating_sub(self.horizon_steps));
        }
    }

    /// Whether the run is over: every sensor has ended or is absent, at least one has ended,
    /// and no frame is pending.
    pub fn is_done(&self) -> bool {
        self.current.is_none()
            && self
                .sensors
                .iter()
                .all(|s| (s.eos || s.absent) && s.pending == 0)
            && self.sensors.iter().any(|s| s.eos)
    }

    /// Counters since construction.
    pub fn stats(&self) -> &SchedulerStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: i64 = 1_000_000;

    fn frame(sensor_id: u16, sequence: u64, stamp_ns: i64, xs: &[f64]) -> Box<DetectionFrame> {
        let mut f = DetectionFrame::boxed(sensor_id, sequence, stamp_ns);
        for &x in xs {
            f.push(Detection::at(x, 0.0)).expect("valid detection");
        }
        f.header.publish_mono_ns = stamp_ns;
        f
    }

    fn eos(sensor_id: u16, sequence: u64, stamp_ns: i64) -> Box<DetectionFrame> {
        let mut f = frame(sensor_id, sequence, stamp_ns, &[]);
        f.header.flags |= FLAG_END_OF_STREAM;
        f
    }

    /// (t_k, [(sensor, stamp, xs)]) of the step just polled.
    type Out = (i64, Vec<(u16, i64, Vec<f64>)>);

    fn take(s: &mut Scheduler, now: i64) -> Option<(Step, Out)> {
        let step = s.poll(now)?;
        let out = s.with_batches(|b, m| {
            assert_eq!(b.len(), m.len());
            for (b, m) in b.iter().zip(m) {
                assert_eq!((b.sensor_id, b.stamp_ns), (m.sensor_id, m.stamp_ns));
            }
            let v: Vec<_> = b
                .iter()
                .map(|b| {
                    let xs = b.detections.iter().map(|d| d.x_m).collect();
                    (b.sensor_id, b.stamp_ns, xs)
                })
                .collect();
            (step.t_k_ns, v)
        });
        assert_eq!(step.n_frames, out.1.len());
        s.finish_step();
        Some((step, out))
    }

    fn drain(s: &mut Scheduler, now: i64) -> Vec<(Step, Out)> {
        std::iter::from_fn(|| take(s, now)).collect()
    }

    fn replay(ids: &[u16]) -> Scheduler {
        Scheduler::new(SchedulerConfig::default(), ids).expect("valid config")
    }

    fn realtime(ids: &[u16], slack_ns: i64) -> Scheduler {
        let cfg = SchedulerConfig {
            mode: Mode::RealTime {
                speed: 1.0,
                slack_ns,
            },
            ..SchedulerConfig::default()
        };
        Scheduler::new(cfg, ids).expect("valid config")
    }

    #[test]
    fn t0_is_grid_ceiling_of_first_stamp() {
        for (first, t0) in [
            (150 * MS, 200 * MS),
            (200 * MS, 200 * MS),
            (-50 * MS, 0),
            (1, 100 * MS),
        ] {
            let mut s = replay(&[1]);
            assert_eq!(s.offer(&frame(1, 0, first, &[1.0]), 0), Offer::Accepted);
            assert_eq!(s.offer(&eos(1, 1, first), 0), Offer::Accepted);
            let steps = drain(&mut s, 0);
            assert_eq!(steps.len(), 1);
            assert_eq!(steps[0].0.k, 0);
            assert_eq!(steps[0].0.t_k_ns, t0, "first stamp {first}");
            assert!(s.is_done());
        }
    }

    #[test]
    fn replay_t0_uses_smallest_first_stamp_of_all_sensors() {
        let mut s = replay(&[1, 2]);
        s.offer(&frame(1, 0, 250 * MS, &[1.0]), 0);
        assert_eq!(s.poll(0), None, "sensor 2 has no watermark yet");
        s.offer(&frame(2, 0, 120 * MS, &[2.0]), 0);
        s.offer(&eos(1, 1, 0), 0);
        s.offer(&eos(2, 1, 0), 0);
        let ts: Vec<_> = drain(&mut s, 0).iter().map(|(st, _)| st.t_k_ns).collect();
        assert_eq!(ts, [200 * MS, 300 * MS]);
    }

    #[test]
    fn frame_exactly_at_t_k_belongs_to_step_k() {
        let mut s = replay(&[1]);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer(&frame(1, 1, 200 * MS, &[2.0]), 0);
        s.offer(&frame(1, 2, 200 * MS + 1, &[3.0]), 0);
        s.offer(&eos(1, 3, 0), 0);
        let steps = drain(&mut s, 0);
        let outs: Vec<_> = steps.into_iter().map(|(_, o)| o).collect();
        assert_eq!(
            outs,
            [
                (100 * MS, vec![(1, 100 * MS, vec![1.0])]),
                (200 * MS, vec![(1, 200 * MS, vec![2.0])]),
                (300 * MS, vec![(1, 200 * MS + 1, vec![3.0])]),
            ]
        );
    }

    #[test]
    fn replay_waits_for_slowest_live_sensor() {
        let mut s = replay(&[1, 2]);
        for k in 0..5 {
            s.offer(&frame(1, k, (k as i64 + 1) * 100 * MS, &[k as f64]), 0);
        }
        s.offer(&frame(2, 0, 100 * MS, &[10.0]), 0);
        let first = drain(&mut s, 0);
        assert_eq!(first.len(), 1, "only step t=100ms is covered by sensor 2");
        assert_eq!(first[0].0.trigger, Trigger::Watermark);
        assert_eq!(first[0].1.1.len(), 2);
        // Sensor 2 reaches 250 ms: steps 200 ms covered, 300 ms not yet.
        s.offer(&frame(2, 1, 250 * MS, &[11.0]), 0);
        let next = drain(&mut s, 0);
        assert_eq!(next.len(), 1);
        assert_eq!(next[0].1, (200 * MS, vec![(1, 200 * MS, vec![1.0])]));
        assert_eq!(s.poll(1_000 * MS), None, "replay never fires on wall time");
        assert_eq!(s.next_deadline_mono_ns(), None);
    }

    #[test]
    fn end_of_stream_flushes_remaining_steps_and_is_done() {
        let mut s = replay(&[1, 2]);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer(&frame(2, 0, 100 * MS, &[2.0]), 0);
        s.offer(&frame(1, 1, 420 * MS, &[3.0]), 0);
        // Sensor 2 ends with a frame that carries detections: they count.
        let mut last = frame(2, 1, 150 * MS, &[4.0]);
        last.header.flags |= FLAG_END_OF_STREAM;
        assert_eq!(s.offer(&last, 0), Offer::Accepted);
        assert!(!s.is_done());
        s.offer(&eos(1, 2, 0), 0);
        assert_eq!(
            s.offer(&frame(1, 3, 900 * MS, &[9.0]), 0),
            Offer::AfterEndOfStream
        );
        let steps = drain(&mut s, 0);
        let ts: Vec<_> = steps.iter().map(|(st, _)| st.t_k_ns).collect();
        assert_eq!(ts, [100 * MS, 200 * MS, 300 * MS, 400 * MS, 500 * MS]);
        assert_eq!(steps[1].1.1, vec![(2, 150 * MS, vec![4.0])]);
        assert!(steps[2].1.1.is_empty() && steps[3].1.1.is_empty());
        assert_eq!(steps[4].1.1, vec![(1, 420 * MS, vec![3.0])]);
        assert!(
            steps
                .iter()
                .all(|(st, _)| st.trigger == Trigger::EndOfStream)
        );
        assert!(s.is_done());
        assert_eq!(s.poll(0), None);
        let st = s.stats();
        assert_eq!((st.steps, st.eos_steps), (5, 5));
        assert!(st.sensors.iter().all(|c| c.end_of_stream));
        assert_eq!(st.sensors[0].accepted, 3);
        assert_eq!(st.sensors[1].accepted, 2);
    }

    #[test]
    fn no_frames_at_all_is_done_without_steps() {
        let mut s = replay(&[1, 2]);
        s.offer(&eos(1, 0, 0), 0);
        s.offer(&eos(2, 0, 0), 0);
        assert_eq!(s.poll(0), None);
        assert!(s.is_done());
        assert_eq!(s.stats().steps, 0);
    }

    #[test]
    fn ties_ordered_by_sensor_order_then_arrival() {
        // Configured order 5, 2 (not id order); sensor 2's frames arrive first.
        let mut s = replay(&[5, 2]);
        s.offer(&frame(2, 0, 50 * MS, &[20.0]), 0);
        s.offer(&frame(2, 1, 80 * MS, &[21.0]), 0);
        s.offer(&frame(5, 0, 80 * MS, &[50.0]), 0);
        s.offer(&frame(5, 1, 80 * MS, &[51.0]), 0);
        s.offer(&frame(5, 2, 30 * MS, &[52.0]), 0);
        s.offer(&eos(2, 2, 0), 0);
        s.offer(&eos(5, 3, 0), 0);
        let steps = drain(&mut s, 0);
        assert_eq!(steps.len(), 1);
        let order: Vec<_> = steps[0]
            .1
            .1
            .iter()
            .map(|(id, _, xs)| (*id, xs[0]))
            .collect();
        assert_eq!(
            order,
            [(5, 52.0), (2, 20.0), (5, 50.0), (5, 51.0), (2, 21.0)]
        );
    }

    #[test]
    fn poll_repeats_the_step_until_finished() {
        let mut s = replay(&[1]);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer(&frame(1, 1, 300 * MS, &[2.0]), 0);
        let a = s.poll(0).expect("due");
        assert_eq!(s.poll(5), Some(a));
        // Its window is closed from the poll on.
        assert_eq!(s.offer(&frame(1, 2, 100 * MS, &[3.0]), 0), Offer::Late);
        s.finish_step();
        let b = s.poll(0).expect("due");
        assert_eq!((b.k, b.t_k_ns), (1, 200 * MS));
        s.finish_step();
        s.finish_step();
        assert_eq!(s.poll(0).map(|st| st.k), Some(2));
    }

    #[test]
    fn realtime_deadline_fires_with_lagging_sensor_and_late_frame_is_dropped() {
        let slack = 20 * MS;
        let mut s = realtime(&[1, 2], slack);
        assert_eq!(s.next_deadline_mono_ns(), None, "not anchored yet");
        // Anchor: stamp 50 ms received at wall 1000 ms; t0 = 100 ms, wall(t0) = 1050 ms.
        let m0 = 1_000 * MS;
        s.offer(&frame(1, 0, 50 * MS, &[1.0]), m0);
        assert_eq!(s.next_deadline_mono_ns(), Some(m0 + 50 * MS + slack));
        assert_eq!(
            s.poll(m0 + 60 * MS),
            None,
            "sensor 2 lags, deadline not reached"
        );
        let (st, out) = take(&mut s, m0 + 70 * MS).expect("deadline");
        assert_eq!((st.k, st.trigger), (0, Trigger::Deadline));
        assert_eq!(out, (100 * MS, vec![(1, 50 * MS, vec![1.0])]));
        assert_eq!(s.next_deadline_mono_ns(), Some(m0 + 170 * MS));

        // Sensor 2's frame for the closed window arrives: late, dropped.
        assert_eq!(
            s.offer(&frame(2, 0, 90 * MS, &[2.0]), m0 + 75 * MS),
            Offer::Late
        );
        // Both sensors now cover 200 ms: the watermark fires before the deadline.
        s.offer(&frame(1, 1, 150 * MS, &[3.0]), m0 + 100 * MS);
        s.offer(&frame(2, 1, 200 * MS, &[4.0]), m0 + 150 * MS);
        assert_eq!(s.poll(m0 + 100 * MS), None);
        s.offer(&frame(1, 2, 210 * MS, &[5.0]), m0 + 160 * MS);
        let (st, out) = take(&mut s, m0 + 160 * MS).expect("watermark");
        assert_eq!((st.k, st.trigger), (1, Trigger::Watermark));
        assert_eq!(
            out.1,
            vec![(1, 150 * MS, vec![3.0]), (2, 200 * MS, vec![4.0])]
        );

        s.offer(&eos(1, 3, 0), m0 + 200 * MS);
        s.offer(&eos(2, 2, 0), m0 + 200 * MS);
        let rest = drain(&mut s, m0 + 200 * MS);
        assert_eq!(rest.len(), 1);
        assert_eq!(rest[0].0.trigger, Trigger::EndOfStream);
        assert_eq!(rest[0].1, (300 * MS, vec![(1, 210 * MS, vec![5.0])]));
        assert!(s.is_done());
        assert_eq!(s.next_deadline_mono_ns(), None);
        let st = s.stats();
        assert_eq!(
            (
                st.steps,
                st.deadline_steps,
                st.watermark_steps,
                st.eos_steps
            ),
            (3, 1, 1, 1)
        );
        assert_eq!((st.sensors[0].late, st.sensors[1].late), (0, 1));
    }

    #[test]
    fn realtime_empty_steps_keep_firing_by_deadline() {
        let mut s = realtime(&[1], 0);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        let (st, _) = take(&mut s, 0).expect("watermark");
        assert_eq!(st.trigger, Trigger::Watermark);
        assert_eq!(s.poll(99 * MS), None);
        let steps = drain(&mut s, 300 * MS);
        let ks: Vec<_> = steps.iter().map(|(st, _)| (st.k, st.trigger)).collect();
        assert_eq!(
            ks,
            [
                (1, Trigger::Deadline),
                (2, Trigger::Deadline),
                (3, Trigger::Deadline)
            ]
        );
    }

    #[test]
    fn realtime_speed_scales_the_deadlines() {
        let cfg = SchedulerConfig {
            mode: Mode::RealTime {
                speed: 4.0,
                slack_ns: 0,
            },
            ..SchedulerConfig::default()
        };
        let mut s = Scheduler::new(cfg, &[1, 2]).expect("valid");
        s.offer(&frame(1, 0, 0, &[]), 1_000);
        assert_eq!(s.next_deadline_mono_ns(), Some(1_000));
        take(&mut s, 1_000).expect("deadline of t0 = 0");
        assert_eq!(s.next_deadline_mono_ns(), Some(1_000 + 25 * MS));
    }

    #[test]
    fn a_heartbeat_keeps_a_sensor_present_and_changes_nothing_else() {
        let cfg = SchedulerConfig {
            sensor_timeout_ns: 1_000 * MS,
            ..SchedulerConfig::default()
        };
        let mut s = Scheduler::new(cfg, &[1, 2]).expect("valid");
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer(&frame(2, 0, 100 * MS, &[2.0]), 0);
        s.offer(&frame(1, 1, 200 * MS, &[3.0]), 0);
        assert_eq!(
            drain(&mut s, 0).len(),
            1,
            "t=100ms; sensor 2 blocks t=200ms"
        );
        // Sensor 2's driver has nothing new: heartbeats at its last stamp, for 2 s of wall time.
        for k in 1..=4 {
            let mut hb = frame(2, k, 100 * MS, &[]);
            hb.header.flags |= FLAG_HEARTBEAT;
            assert_eq!(s.offer(&hb, k as i64 * 500 * MS), Offer::Accepted);
            assert_eq!(drain(&mut s, k as i64 * 500 * MS).len(), 0, "still blocks");
        }
        let c = &s.stats().sensors[1];
        assert_eq!((c.heartbeats, c.late, c.absent_transitions), (4, 0, 0));
        assert_eq!(c.accepted, 1, "only the real frame");
        assert_eq!(
            s.sensor_view(1)
                .map(|v| (v.presence, v.watermark_ns, v.pending)),
            Some((Presence::Live, Some(100 * MS), 0))
        );
        // Without them, past the timeout, it would have gone absent.
        let _ = drain(&mut s, 3_100 * MS);
        assert_eq!(s.stats().sensors[1].absent_transitions, 1);
    }

    #[test]
    fn each_sensor_goes_absent_after_its_own_timeout() {
        let cfg = SchedulerConfig {
            sensor_timeout_ns: 1_000 * MS,
            sensor_timeouts_ns: vec![(3, 200 * MS)],
            ..SchedulerConfig::default()
        };
        let mut s = Scheduler::new(cfg.clone(), &[1, 2, 3]).expect("valid");
        for id in [1, 2, 3] {
            s.offer(&frame(id, 0, 100 * MS, &[1.0]), 0);
        }
        // Sensor 3 (200 ms) silent past its timeout, 2 (the 1 s default) not yet.
        s.offer(&frame(1, 1, 200 * MS, &[2.0]), 250 * MS);
        s.offer(&frame(2, 1, 200 * MS, &[2.0]), 250 * MS);
        let _ = drain(&mut s, 201 * MS);
        let absent: Vec<_> = s
            .stats()
            .sensors
            .iter()
            .map(|c| c.absent_transitions)
            .collect();
        assert_eq!(absent, [0, 0, 1]);
        assert_eq!(s.sensor_view(2).map(|v| v.presence), Some(Presence::Absent));
        assert_eq!(s.sensor_view(1).map(|v| v.presence), Some(Presence::Live));
        // A timeout for a sensor that is not configured, or not positive, is refused.
        assert_eq!(
            Scheduler::new(cfg.clone(), &[1, 2]).err(),
            Some(SchedulerError::UnknownTimeoutSensor(3))
        );
        let zero = SchedulerConfig {
            sensor_timeouts_ns: vec![(1, 0)],
            ..cfg
        };
        assert_eq!(
            Scheduler::new(zero, &[1]).err(),
            Some(SchedulerError::TimeoutNotPositive(0))
        );
    }

    #[test]
    fn absent_sensor_stops_blocking_and_returns_when_it_sends() {
        let cfg = SchedulerConfig {
            sensor_timeout_ns: 1_000 * MS,
            ..SchedulerConfig::default()
        };
        let mut s = Scheduler::new(cfg, &[1, 2]).expect("valid");
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer(&frame(2, 0, 100 * MS, &[2.0]), 0);
        s.offer(&frame(1, 1, 200 * MS, &[3.0]), 0);
        s.offer(&frame(1, 2, 300 * MS, &[4.0]), 500 * MS);
        assert_eq!(drain(&mut s, 500 * MS).len(), 1, "sensor 2 blocks t=200ms");
        // Sensor 2 silent for exactly the timeout: still live.
        assert_eq!(s.poll(1_000 * MS), None);
        // Past it: absent, steps fire up to sensor 1's watermark.
        let steps = drain(&mut s, 1_000 * MS + 1);
        let ts: Vec<_> = steps.iter().map(|(st, _)| st.t_k_ns).collect();
        assert_eq!(ts, [200 * MS, 300 * MS]);
        assert_eq!(s.stats().sensors[1].absent_transitions, 1);
        assert_eq!(s.stats().sensors[0].absent_transitions, 0);
        assert!(!s.is_done(), "no sensor has ended");

        // Sensor 2 returns: live again and blocking again.
        assert_eq!(
            s.offer(&frame(2, 1, 350 * MS, &[5.0]), 1_100 * MS),
            Offer::Accepted
        );
        s.offer(&frame(1, 3, 500 * MS, &[6.0]), 1_100 * MS);
        let steps = drain(&mut s, 1_100 * MS);
        assert_eq!(steps.len(), 0, "sensor 2 at 350 ms blocks t=400ms");
        s.offer(&frame(2, 2, 400 * MS, &[7.0]), 1_150 * MS);
        let steps = drain(&mut s, 1_150 * MS);
        assert_eq!(steps.len(), 1);
        assert_eq!(
            steps[0].1,
            (
                400 * MS,
                vec![(2, 350 * MS, vec![5.0]), (2, 400 * MS, vec![7.0])]
            )
        );

        // A sensor that never sends is absent after the timeout since the first poll.
        let mut s = Scheduler::new(
            SchedulerConfig {
                sensor_timeout_ns: 10,
                ..SchedulerConfig::default()
            },
            &[1, 2],
        )
        .expect("valid");
        assert_eq!(s.poll(100), None);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 105);
        s.offer(&eos(1, 1, 0), 105);
        assert_eq!(s.poll(110), None, "10 ns of silence is not more than 10");
        let steps = drain(&mut s, 111);
        assert_eq!(steps.len(), 1);
        assert_eq!(steps[0].0.trigger, Trigger::EndOfStream);
        assert!(s.is_done());
        assert_eq!(s.stats().sensors[1].absent_transitions, 1);
    }

    #[test]
    fn overflow_is_refused_and_counted_and_can_accept_tells() {
        let cfg = SchedulerConfig {
            max_pending_per_sensor: 2,
            ..SchedulerConfig::default()
        };
        let mut s = Scheduler::new(cfg, &[1, 2]).expect("valid");
        assert!(s.can_accept(0) && s.can_accept(1));
        assert!(!s.can_accept(2), "out of range");
        assert_eq!(s.offer(&frame(1, 0, 10 * MS, &[1.0]), 0), Offer::Accepted);
        assert!(s.can_accept(0));
        assert_eq!(s.offer(&frame(1, 1, 20 * MS, &[2.0]), 0), Offer::Accepted);
        assert!(!s.can_accept(0));
        assert!(s.can_accept(1));
        assert_eq!(s.offer(&frame(1, 2, 30 * MS, &[3.0]), 0), Offer::Overflow);
        assert_eq!(
            s.offer(&frame(9, 0, 30 * MS, &[3.0]), 0),
            Offer::UnknownSensor
        );
        assert_eq!(s.stats().sensors[0].overflow, 1);
        assert_eq!(s.stats().sensors[0].accepted, 2);

        // The full sensor does not block: once sensor 2 covers t0 the step fires and frees.
        s.offer(&frame(2, 0, 100 * MS, &[4.0]), 0);
        let steps = drain(&mut s, 0);
        assert_eq!(steps.len(), 1);
        assert_eq!(steps[0].1.1.len(), 3);
        assert!(s.can_accept(0));
    }

    #[test]
    fn frames_beyond_batch_limit_are_dropped_as_overflow() {
        let cfg = SchedulerConfig {
            max_batches_per_step: 2,
            ..SchedulerConfig::default()
        };
        let mut s = Scheduler::new(cfg, &[1, 2]).expect("valid");
        s.offer(&frame(2, 0, 10 * MS, &[20.0]), 0);
        s.offer(&frame(1, 0, 20 * MS, &[10.0]), 0);
        s.offer(&frame(1, 1, 30 * MS, &[11.0]), 0);
        s.offer(&eos(1, 2, 0), 0);
        s.offer(&eos(2, 1, 0), 0);
        let steps = drain(&mut s, 0);
        assert_eq!(steps.len(), 1);
        assert_eq!(
            steps[0].1.1,
            vec![(2, 10 * MS, vec![20.0]), (1, 20 * MS, vec![10.0])]
        );
        assert_eq!(s.stats().sensors[0].overflow, 1);
        assert!(s.is_done());
    }

    #[test]
    fn with_batches_without_a_step_is_empty() {
        let s = replay(&[1]);
        assert_eq!(s.with_batches(|b, m| (b.len(), m.len())), (0, 0));
    }

    #[test]
    fn realtime_end_of_stream_is_revived_and_counted_as_a_restart() {
        let mut s = realtime(&[1, 2], 0);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer(&eos(1, 1, 0), 0);
        assert_eq!(s.sensor_view(0).map(|v| v.presence), Some(Presence::Ended));
        assert_eq!(s.offer(&frame(1, 0, 200 * MS, &[2.0]), 0), Offer::Accepted);
        let c = &s.stats().sensors[0];
        assert_eq!((c.restarts, c.end_of_stream, c.accepted), (1, false, 3));
        // Replay keeps its end-of-stream for good.
        let mut r = replay(&[1]);
        r.offer(&eos(1, 0, 0), 0);
        assert_eq!(
            r.offer(&frame(1, 1, MS, &[1.0]), 0),
            Offer::AfterEndOfStream
        );
        assert_eq!(r.stats().sensors[0].restarts, 0);
    }

    #[test]
    fn deadline_steps_wait_until_the_caller_drained_its_inputs() {
        let mut s = realtime(&[1, 2], 0);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        assert_eq!(
            s.poll_due(10_000 * MS, false),
            None,
            "deadline due, but held back"
        );
        let st = s.poll_due(10_000 * MS, true).expect("deadline");
        assert_eq!(st.trigger, Trigger::Deadline);
    }

    #[test]
    fn a_long_empty_gap_is_skipped_in_one_go_and_filtered_offers_keep_good_detections() {
        let mut s = replay(&[1]);
        s.offer(&frame(1, 0, 100 * MS, &[1.0]), 0);
        s.offer_with(&frame(1, 1, 100_000 * MS, &[2.0, 3.0, 4.0]), 0, |j, _| {
            j != 1
        });
        assert_eq!(take(&mut s, 0).map(|(st, _)| st.k), Some(0));
        let n = s.skip_idle_steps(0, true, 32);
        assert_eq!(n, 998, "steps 0.2 s .. 99.9 s skipped");
        assert_eq!(s.stats().skipped_steps, 998);
        let (st, out) = take(&mut s, 0).expect("the frame's step");
        assert_eq!(
            (st.t_k_ns, out.1),
            (100_000 * MS, vec![(1, 100_000 * MS, vec![2.0, 4.0])])
        );
        // A short gap is fired step by step.
        assert_eq!(s.skip_idle_steps(0, true, 32), 0);
    }

    #[test]
    fn rebase_restarts_the_grid_for_an_earlier_time_base() {
        let mut s = replay(&[1]);
        s.offer(&frame(1, 0, 1_000 * MS, &[1.0]), 0);
        s.offer(&frame(1, 1, 1_100 * MS, &[1.0]), 0);
        take(&mut s, 0).expect("step");
        assert_eq!(s.offer(&frame(1, 2, 100 * MS, &[2.0]), 0), Offer::Late);
        s.rebase();
        assert_eq!((s.stats().rebases, s.stats().rebase_dropped), (1, 1));
        assert_eq!(s.offer(&frame(1, 2, 100 * MS, &[2.0]), 0), Offer::Accepted);
        s.offer(&eos(1, 3, 0), 0);
        let steps = drain(&mut s, 0);
        assert_eq!(steps[0].1, (100 * MS, vec![(1, 100 * MS, vec![2.0])]));
    }
}
