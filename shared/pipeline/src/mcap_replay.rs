//! Replay of an MCAP recording (`roadfuse replay --mcap`, issue 17): the recorded detection
//! frames go through the tracker node's own loop ([`run_tracker`]), in their recorded order,
//! and the track frames it publishes are compared with the recorded ones.
//!
//! Two paces:
//! - [`Pace::Stamps`] (replay mode): every frame is read as soon as the tracker takes it and
//!   steps close when every sensor has reported (the mode of `roadfuse run` without
//!   `--realtime`). The outcome depends only on the frames, never on time;
//! - [`Pace::Arrivals`] (real-time mode): each frame becomes readable at its recorded arrival
//!   time on a simulated clock that jumps from one event (an arrival, a step's deadline) to the
//!   next, so an hour of recording replays in the time the steps take. Deadlines, lateness,
//!   the late-frame horizon and eager firing behave as they did live, with the recorder's
//!   arrival times standing in for the tracker's (both read the same publish, microseconds
//!   apart).
//!
//! The recording is streamed: the file is read in order (which is arrival order: the recorder
//! stamps and writes on one thread), and a sensor's frames wait in its queue until the tracker
//! reads them. Recorded track frames are not kept: each is reduced to a digest of what the
//! tracker decided (step, stamp, tracks with ids, status, counts, state and covariance, bit
//! for bit; not the wall-clock stamps, not the revision), the last revision per step, and so
//! is each replayed frame. [`Comparison`] says which steps agree.

use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

use roadfuse_fusion::TrackerConfig;
use roadfuse_record::{RecordError, Recorded, read_recording};
use roadfuse_runtime::clock::{Clock, SimClock};
use roadfuse_runtime::scheduler::{Mode, SchedulerConfig};
use roadfuse_runtime::transport::{DetectionSource, TrackSink, TransportError, Wake};
use roadfuse_wire::{DetectionFrame, FLAG_END_OF_STREAM, TrackFrame, TrackFrameHeader};

use crate::PipelineError;
use crate::fusion_loop::{Input, NodeOptions, TrackerReport, run_tracker};

/// How the recorded frames are offered to the tracker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pace {
    /// Replay mode: as fast as the tracker reads, steps closed by the frames' stamps.
    Stamps,
    /// Real-time mode on a simulated clock: each frame readable from its recorded arrival.
    Arrivals,
}

/// A replay failure.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The recording could not be read (names the file and what is wrong).
    #[error(transparent)]
    Record(Box<RecordError>),
    /// The tracker configuration does not fit the recording.
    #[error("{0}")]
    Mismatch(String),
    /// The pace and the scheduler's mode disagree.
    #[error("pace {pace:?} needs the scheduler in {needs} mode")]
    Mode {
        /// The pace asked for.
        pace: Pace,
        /// The mode it needs.
        needs: &'static str,
    },
    /// The tracker loop failed.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
}

impl From<RecordError> for ReplayError {
    fn from(e: RecordError) -> Self {
        Self::Record(Box::new(e))
    }
}

/// What a replay did, and how it compares with the recording.
#[derive(Debug)]
pub struct McapReplay {
    /// The tracker node's report (counters, latency on the simulated clock).
    pub report: TrackerReport,
    /// Recorded and replayed track frames, step by step.
    pub comparison: Comparison,
    /// Detection frames read from the recording per sensor name (a sensor the method does not
    /// fuse is counted and skipped).
    pub frames: BTreeMap<String, u64>,
    /// Health snapshots in the recording.
    pub health_snapshots: u64,
}

/// Recorded versus replayed track frames (the last revision of each step).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Comparison {
    /// Track frames in the recording (every revision).
    pub recorded_frames: u64,
    /// Distinct steps in the recording.
    pub recorded_steps: u64,
    /// Track frames the replay published (every revision).
    pub replayed_frames: u64,
    /// Distinct steps the replay published.
    pub replayed_steps: u64,
    /// Steps in both whose final track frames are bit-identical.
    pub identical: u64,
    /// Steps in both that differ.
    pub differing: u64,
    /// Steps only in the recording.
    pub only_recorded: u64,
    /// Steps only in the replay.
    pub only_replayed: u64,
    /// The first step that differs (or is in one only).
    pub first_difference: Option<u64>,
}

impl Comparison {
    /// Whether every step of the recording was reproduced bit for bit and none was added.
    pub fn reproduced(&self) -> bool {
        self.differing == 0
            && self.only_recorded == 0
            && self.only_replayed == 0
            && self.recorded_steps > 0
    }

    fn of(
        recorded: &BTreeMap<u64, u64>,
        replayed: &BTreeMap<u64, u64>,
        frames: (u64, u64),
    ) -> Self {
        let mut c = Comparison {
            recorded_frames: frames.0,
            replayed_frames: frames.1,
            recorded_steps: recorded.len() as u64,
            replayed_steps: replayed.len() as u64,
            ..Self::default()
        };
        let note = |step: u64, c: &mut Comparison| {
            c.first_difference = Some(c.first_difference.map_or(step, |f| f.min(step)));
        };
        for (step, digest) in recorded {
            match replayed.get(step) {
                Some(d) if d == digest => c.identical += 1,
                Some(_) => {
                    c.differing += 1;
                    note(*step, &mut c);
                }
                None => {
                    c.only_recorded += 1;
                    note(*step, &mut c);
                }
            }
        }
        for step in replayed.keys() {
            if !recorded.contains_key(step) {
                c.only_replayed += 1;
                note(*step, &mut c);
            }
        }
        c
    }
}

/// FNV-1a over what the tracker decided at a step: the header's step, stamp and truncation
/// flag and every track's id, status, hits, misses, state and covariance bits (not the
/// wall-clock stamps or the revision, which differ between a live run and its replay).
pub fn track_frame_digest(frame: &TrackFrame) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    let hd = &frame.header;
    eat(&hd.step.to_le_bytes());
    eat(&hd.stamp_ns.to_le_bytes());
    eat(&hd.truncated.to_le_bytes());
    eat(&hd.count.to_le_bytes());
    for t in frame.tracks() {
        eat(&t.id.to_le_bytes());
        eat(&t.status.to_le_bytes());
        eat(&t.hits.to_le_bytes());
        eat(&t.misses.to_le_bytes());
        for v in t.x.iter().chain(t.p_upper.iter()) {
            eat(&v.to_bits().to_le_bytes());
        }
    }
    h
}

/// The recording read in order, handing each sensor's frames to its queue.
struct Feed {
    messages: Box<dyn Iterator<Item = Result<Recorded, RecordError>>>,
    /// The next unread message's arrival time and its data (detections only; tracks and
    /// health are consumed on the way).
    pending: Option<(i64, usize, Box<DetectionFrame>)>,
    /// Per input (the method's sensors), frames read from the file but not by the tracker.
    queues: Vec<VecDeque<(i64, Box<DetectionFrame>)>>,
    /// Sensor id → input index.
    index: BTreeMap<u16, usize>,
    /// Frames read per sensor name.
    frames: BTreeMap<String, u64>,
    recorded: BTreeMap<u64, u64>,
    recorded_frames: u64,
    health: u64,
    error: Option<RecordError>,
    done: bool,
    last_arrival_ns: i64,
    /// The first detection frame's stamp (for the end of stream of a sensor that sent none).
    first_stamp_ns: i64,
}

impl Feed {
    /// Reads the next detection frame of an input the method fuses into `pending`.
    fn fill(&mut self) {
        while self.pending.is_none() && !self.done {
            match self.messages.next() {
                None => self.done = true,
                Some(Err(e)) => {
                    self.error = Some(e);
                    self.done = true;
                }
                Some(Ok(Recorded::Detection {
                    sensor,
                    arrival_ns,
                    frame,
                })) => {
                    self.last_arrival_ns = self.last_arrival_ns.max(arrival_ns);
                    if self.first_stamp_ns == i64::MIN {
                        self.first_stamp_ns = frame.header.stamp_ns;
                    }
                    *self.frames.entry(sensor).or_default() += 1;
                    if let Some(&i) = self.index.get(&frame.header.sensor_id) {
                        self.pending = Some((arrival_ns, i, frame));
                    }
                }
                Some(Ok(Recorded::Track { frame, .. })) => {
                    self.recorded_frames += 1;
                    self.recorded
                        .insert(frame.header.step, track_frame_digest(&frame));
                }
                Some(Ok(Recorded::Health { .. })) => self.health += 1,
                // The reference is for scoring and export; the tracker never reads it.
                Some(Ok(Recorded::Reference { .. })) => {}
            }
        }
    }

    /// Moves every frame that has arrived by `now_ns` into its queue.
    fn deliver_until(&mut self, now_ns: i64) {
        loop {
            self.fill();
            match self.pending.take() {
                Some((at, i, f)) if at <= now_ns => self.queues[i].push_back((at, f)),
                other => {
                    self.pending = other;
                    return;
                }
            }
        }
    }

    /// Reads on until input `i` has a frame queued or the file ends.
    fn read_ahead_for(&mut self, i: usize) {
        while self.queues[i].is_empty() {
            self.fill();
            match self.pending.take() {
                Some((at, j, f)) => self.queues[j].push_back((at, f)),
                None => return,
            }
        }
    }

    fn exhausted(&self) -> bool {
        self.done && self.pending.is_none() && self.queues.iter().all(VecDeque::is_empty)
    }
}

/// One input of the tracker: its queue of the feed. In replay mode the clock stays at the
/// first arrival (time plays no part; the latency metrics of a replay measure nothing).
struct Source {
    feed: Rc<RefCell<Feed>>,
    index: usize,
    pace: Pace,
    clock: Arc<SimClock>,
    /// The last frame given to the tracker (sensor id, sequence, stamp, whether it ended the
    /// stream), for the end of stream a replay needs when the recording stops without one.
    last: (u16, u64, i64, bool),
}

impl DetectionSource for Source {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        let mut feed = self.feed.borrow_mut();
        match self.pace {
            Pace::Stamps => feed.read_ahead_for(self.index),
            Pace::Arrivals => feed.deliver_until(self.clock.now_ns()),
        }
        match feed.queues[self.index].pop_front() {
            Some((_, f)) => {
                let h = &f.header;
                self.last = (
                    h.sensor_id,
                    h.sequence,
                    h.stamp_ns,
                    h.flags & FLAG_END_OF_STREAM != 0,
                );
                read(&f);
                Ok(true)
            }
            // Replay mode waits for every sensor: a recording that stops without a sensor's end
            // of stream (a live one) gets one, as a driver sends at the end of its replay.
            None if self.pace == Pace::Stamps && feed.done && !self.last.3 => {
                let (id, seq, stamp, _) = self.last;
                let stamp = if seq == u64::MAX {
                    feed.first_stamp_ns
                } else {
                    stamp
                };
                let mut eos = DetectionFrame::boxed(id, seq.wrapping_add(1), stamp);
                eos.header.flags = FLAG_END_OF_STREAM;
                self.last.3 = true;
                read(&eos);
                Ok(true)
            }
            None => Ok(false),
        }
    }

    fn is_disconnected(&self) -> bool {
        let feed = self.feed.borrow();
        feed.done && feed.pending.is_none() && feed.queues[self.index].is_empty() && self.last.3
    }
}

/// The simulated clock's "wait": time jumps to the next arrival or to the end of the wait,
/// whichever is first.
struct Jump {
    feed: Rc<RefCell<Feed>>,
    clock: Arc<SimClock>,
}

impl Wake for Jump {
    fn wait(&self, timeout: core::time::Duration) -> Result<u64, TransportError> {
        let now = self.clock.now_ns();
        let until = now.saturating_add(timeout.as_nanos().min(i64::MAX as u128) as i64);
        let mut feed = self.feed.borrow_mut();
        feed.fill();
        let next = feed.pending.as_ref().map_or(until, |(at, _, _)| *at);
        self.clock.set(until.min(next).max(now + 1));
        Ok(0)
    }
}

/// The replay's track sink: a digest per step (last revision), and a count. One frame is built
/// into again and again: resetting its header (count 0) is what a fresh slot gives the tracker,
/// since only the first `count` tracks are ever read.
struct Digests {
    frame: Box<TrackFrame>,
    blank: TrackFrameHeader,
    steps: BTreeMap<u64, u64>,
    frames: u64,
}

impl TrackSink for Digests {
    fn send(&mut self, build: &mut dyn FnMut(&mut TrackFrame)) -> Result<(), TransportError> {
        self.frame.header = self.blank;
        build(&mut self.frame);
        self.steps
            .insert(self.frame.header.step, track_frame_digest(&self.frame));
        self.frames += 1;
        Ok(())
    }
}

/// Replays the recording whose first file is `base` through a tracker with `cfg` and `sched`
/// at `pace`, writing the track log to `log`. The scheduler's mode must match the pace (replay
/// mode for stamps, real time for arrivals). Every sensor the method fuses must have a channel
/// in the recording; frames of other sensors are counted and skipped.
pub fn replay_mcap(
    base: &Path,
    cfg: TrackerConfig,
    sched: SchedulerConfig,
    pace: Pace,
    log: &mut dyn Write,
    opts: &NodeOptions<'_>,
) -> Result<McapReplay, ReplayError> {
    match (pace, sched.mode) {
        (Pace::Stamps, Mode::Replay) | (Pace::Arrivals, Mode::RealTime { .. }) => {}
        (Pace::Stamps, _) => {
            return Err(ReplayError::Mode {
                pace,
                needs: "replay",
            });
        }
        (Pace::Arrivals, _) => {
            return Err(ReplayError::Mode {
                pace,
                needs: "real-time",
            });
        }
    }
    // The recording's sensors, from its first file's summary.
    let files = roadfuse_record::recording_files(base);
    let first = files.first().map(PathBuf::as_path).unwrap_or(base);
    let summary = roadfuse_record::summary(first)?;
    let recorded_ids: BTreeMap<u16, String> = summary
        .channels
        .values()
        .filter_map(|c| {
            let id = c.metadata.get("sensor_id")?.parse().ok()?;
            Some((id, c.metadata.get("sensor_name")?.clone()))
        })
        .collect();
    let fused: Vec<(u16, String)> = cfg
        .sensors
        .iter()
        .filter(|s| s.enabled)
        .map(|s| (s.id, s.name.clone()))
        .collect();
    let missing: Vec<String> = fused
        .iter()
        .filter(|(id, name)| recorded_ids.get(id) != Some(name))
        .map(|(id, name)| format!("{name} (id {id})"))
        .collect();
    if !missing.is_empty() {
        let have: Vec<String> = recorded_ids
            .iter()
            .map(|(id, n)| format!("{n} (id {id})"))
            .collect();
        return Err(ReplayError::Mismatch(format!(
            "{}: the method fuses {} but the recording has no channel for it (it has: {}); choose a method whose sensors were recorded",
            base.display(),
            missing.join(", "),
            if have.is_empty() {
                "none".to_owned()
            } else {
                have.join(", ")
            }
        )));
    }
    let feed = Rc::new(RefCell::new(Feed {
        messages: Box::new(read_recording(base)),
        pending: None,
        queues: vec![VecDeque::new(); fused.len()],
        index: fused
            .iter()
            .enumerate()
            .map(|(i, (id, _))| (*id, i))
            .collect(),
        frames: BTreeMap::new(),
        recorded: BTreeMap::new(),
        recorded_frames: 0,
        health: 0,
        error: None,
        done: false,
        last_arrival_ns: i64::MIN,
        first_stamp_ns: i64::MIN,
    }));
    // The clock starts at the first arrival.
    let clock = Arc::new(SimClock::new(0));
    {
        let mut f = feed.borrow_mut();
        f.fill();
        let start = f.pending.as_ref().map_or(0, |(at, _, _)| *at);
        clock.set(start);
    }
    let inputs: Vec<Input> = fused
        .iter()
        .enumerate()
        .map(|(i, (id, name))| Input {
            sensor_id: *id,
            name: name.clone(),
            source: Box::new(Source {
                feed: Rc::clone(&feed),
                index: i,
                pace,
                clock: Arc::clone(&clock),
                last: (*id, u64::MAX, 0, false),
            }),
        })
        .collect();
    let jump = Jump {
        feed: Rc::clone(&feed),
        clock: Arc::clone(&clock),
    };
    // Real time: once the file is read, the run ends when the late-frame horizon, the slack and
    // a sensor's liveness timeout have all passed after the last arrival (a live recording has
    // no end-of-stream frames); the tracker's final outputs are written then.
    let tail_ns = match sched.mode {
        Mode::RealTime { slack_ns, .. } => {
            sched.horizon_ns.max(0) + slack_ns.max(0) + 2 * sched.step_ns + sched.sensor_timeout_ns
        }
        Mode::Replay => 0,
    };
    let stop = || {
        let f = feed.borrow();
        pace == Pace::Arrivals
            && f.exhausted()
            && clock.now_ns() > f.last_arrival_ns.saturating_add(tail_ns)
    };
    let frame = TrackFrame::boxed(0, 0);
    let mut sink = Digests {
        blank: frame.header,
        frame,
        steps: BTreeMap::new(),
        frames: 0,
    };
    let clock_dyn: &dyn Clock = clock.as_ref();
    let node_opts = NodeOptions {
        wake: match pace {
            Pace::Arrivals => Some(&jump),
            Pace::Stamps => None,
        },
        ..*opts
    };
    let mut report = run_tracker(
        cfg, sched, inputs, &mut sink, log, clock_dyn, &stop, &node_opts,
    )?;
    // A live recording ends by the stop above, which is not an interruption.
    if pace == Pace::Arrivals {
        report.interrupted = false;
    }
    let mut f = feed.borrow_mut();
    // The rest of the file (track frames after the last detection frame).
    while !f.done {
        f.pending = None;
        f.fill();
    }
    if let Some(e) = f.error.take() {
        return Err(e.into());
    }
    let comparison = Comparison::of(&f.recorded, &sink.steps, (f.recorded_frames, sink.frames));
    Ok(McapReplay {
        report,
        comparison,
        frames: std::mem::take(&mut f.frames),
        health_snapshots: f.health,
    })
}
