//! What the [`Scheduler`](super::Scheduler) reports to its caller: the fate of an offered
//! frame ([`Offer`]), a due step and why it fired ([`Step`], [`Trigger`]), the metadata handed
//! with a step's batches ([`FrameMeta`]), the counters ([`SchedulerStats`],
//! [`SensorCounters`]) and where a sensor stands ([`SensorView`], [`Presence`]).

#[cfg(doc)]
use super::{Scheduler, SchedulerConfig};

/// What [`Scheduler::offer`] did with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// Stored for its step (or, for an end-of-stream marker without detections, noted).
    Accepted,
    /// Its window is already closed: counted and dropped (an end-of-stream flag still counts).
    Late,
    /// Its window is closed but within the horizon ([`SchedulerConfig::horizon_ns`]): kept
    /// with the frames of step `k`, which the caller re-runs (see
    /// [`Scheduler::take_rewind`]).
    Folded {
        /// The step whose window the frame belongs to.
        k: u64,
    },
    /// The sensor's slots are full: counted and dropped (the caller should have checked
    /// [`Scheduler::can_accept`]; an end-of-stream flag still counts).
    Overflow,
    /// The sensor id is not configured: dropped.
    UnknownSensor,
    /// The sensor already sent its end-of-stream frame: dropped.
    AfterEndOfStream,
}

/// Why a step fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trigger {
    /// Every live sensor's watermark reached the step.
    Watermark,
    /// Its wall deadline passed (real-time mode).
    Deadline,
    /// Every sensor has ended or is absent; pending frames are being flushed.
    EndOfStream,
    /// Eager firing: a frame of the step's window (or a later one) arrived from a live sensor.
    Arrival,
}

/// A step that is due.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// Step index, 0 at `t_0`.
    pub k: u64,
    /// `t_k`, sample time, ns: the stamp to pass to the tracker.
    pub t_k_ns: i64,
    /// Why it fired.
    pub trigger: Trigger,
    /// Frames handed to the step (the length of the [`Scheduler::with_batches`] slices).
    pub n_frames: usize,
}

/// Per-frame metadata handed with the batches (for latency measurement).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameMeta {
    /// Configured id of the sensor.
    pub sensor_id: u16,
    /// The frame's per-sensor sequence number.
    pub sequence: u64,
    /// The frame's sample time, ns.
    pub stamp_ns: i64,
    /// CLOCK_MONOTONIC when the driver published it, ns.
    pub publish_mono_ns: i64,
    /// CLOCK_MONOTONIC when it was offered to the scheduler, ns.
    pub recv_mono_ns: i64,
}

/// Counters of one sensor since construction.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SensorCounters {
    /// Configured id of the sensor.
    pub sensor_id: u16,
    /// Frames accepted (stored, or end-of-stream markers noted).
    pub accepted: u64,
    /// Frames dropped because their window was closed (beyond the horizon, if there is one).
    pub late: u64,
    /// Frames for a closed window kept within the horizon and folded in by a re-run.
    pub folded: u64,
    /// Frames dropped because the sensor's slots were full, or beyond
    /// [`SchedulerConfig::max_batches_per_step`] in a step.
    pub overflow: u64,
    /// Times the sensor went from live to absent.
    pub absent_transitions: u64,
    /// Whether its end-of-stream frame was received (in real-time mode: and it has not sent
    /// again since).
    pub end_of_stream: bool,
    /// Times the sensor came back: a frame after its end-of-stream in real-time mode (a
    /// restarted driver), or a frame after it had been declared absent.
    pub restarts: u64,
    /// Heartbeat frames ([`roadfuse_wire::FLAG_HEARTBEAT`]): the sensor heard, nothing stored.
    pub heartbeats: u64,
}

/// Counters since construction.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SchedulerStats {
    /// Steps fired.
    pub steps: u64,
    /// Steps fired on watermarks.
    pub watermark_steps: u64,
    /// Steps fired at their deadline.
    pub deadline_steps: u64,
    /// Steps fired while flushing after end of stream.
    pub eos_steps: u64,
    /// Steps fired eagerly, on the arrival of a frame of their window.
    pub arrival_steps: u64,
    /// Re-runs asked for by folded frames (several folded frames before the caller takes the
    /// rewind make one).
    pub rewinds: u64,
    /// Kept frames let go before their step left the horizon (more than
    /// [`SchedulerConfig::max_kept_per_sensor`] of one sensor).
    pub kept_evicted: u64,
    /// Due steps without any frame skipped by [`Scheduler::skip_idle_steps`] (not fired, not
    /// in `steps`).
    pub skipped_steps: u64,
    /// Times the step grid was restarted by [`Scheduler::rebase`].
    pub rebases: u64,
    /// Pending frames dropped by [`Scheduler::rebase`].
    pub rebase_dropped: u64,
    /// Per sensor, in configured order.
    pub sensors: Vec<SensorCounters>,
}

/// Where a sensor stands (see [`Scheduler::sensor_view`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Presence {
    /// No frame received yet.
    Waiting,
    /// Sending.
    Live,
    /// Silent past [`SchedulerConfig::sensor_timeout_ns`].
    Absent,
    /// Sent its end-of-stream frame.
    Ended,
}

/// A sensor as the scheduler sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorView {
    /// Where it stands.
    pub presence: Presence,
    /// Newest stamp received, ns.
    pub watermark_ns: Option<i64>,
    /// When its last frame was received (CLOCK_MONOTONIC, ns).
    pub last_heard_mono_ns: Option<i64>,
    /// Frames waiting for their step.
    pub pending: usize,
    /// Fired frames kept for re-runs.
    pub kept: usize,
}
