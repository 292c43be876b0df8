//! The publish path of a driver over any [`DetectionSink`]: [`Publisher`] checks every frame at
//! the source, numbers the frames, sends heartbeats when the sensor sees nothing, runs a
//! streaming [`FrameSource`] until it ends or the driver is stopped, and sends end-of-stream.
//! It is the process-independent part of [`crate::Driver`], and what a driver's own tests run
//! over an in-process channel (`roadfuse_sdk::transport::channel_pair`).
//!
//! The details are on [`Publisher`].

use roadfuse_pipeline::driver::{Delivery, FrameSource, Next, PublishStats, send_end_of_stream};
use roadfuse_runtime::boundary::BoundaryConfig;
use roadfuse_runtime::transport::DetectionSink;
use roadfuse_wire::{Detection, MAX_DETECTIONS};

use crate::check::check_detection;
use crate::clock::SampleClock;
use crate::error::SdkError;

/// How a [`Publisher`] checks and paces its frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PublisherOptions {
    /// The input-boundary settings the detections are checked against (the tracker's
    /// `--site-radius-m` is [`BoundaryConfig::site_radius_m`]).
    pub boundary: BoundaryConfig,
    /// The sensor's nominal frame rate, Hz: a heartbeat is due when no frame was sent for one
    /// period. `None`: no heartbeats.
    pub heartbeat_hz: Option<f64>,
}

impl Default for PublisherOptions {
    fn default() -> Self {
        Self {
            boundary: BoundaryConfig::default(),
            heartbeat_hz: Some(10.0),
        }
    }
}

impl PublisherOptions {
    /// The heartbeat period, ns (`None`: no heartbeats, or a rate that is not > 0).
    pub fn heartbeat_period_ns(&self) -> Option<i64> {
        self.heartbeat_hz
            .filter(|hz| hz.is_finite() && *hz > 0.0)
            .map(|hz| ((1e9 / hz).round() as i64).max(1))
    }
}

/// How a [`Publisher::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// The source ended ([`Next::End`]): end-of-stream was sent.
    SourceEnded,
    /// The driver was asked to stop: no end-of-stream (see the module docs).
    Stopped,
}

/// A frame being filled: push detections, each checked as the tracker's input boundary would.
pub struct Frame<'a> {
    buf: &'a mut [Detection],
    len: &'a mut usize,
    boundary: &'a BoundaryConfig,
}

impl Frame<'_> {
    /// Appends `detection` after checking it; a refused detection is not added, and the error
    /// names the field and the value. More than [`MAX_DETECTIONS`] is refused too.
    pub fn push(&mut self, detection: Detection) -> Result<(), SdkError> {
        let index = *self.len;
        if index >= self.buf.len() {
            return Err(SdkError::Count {
                count: index + 1,
                capacity: self.buf.len(),
            });
        }
        check_detection(&detection, self.boundary)
            .map_err(|problem| SdkError::Detection { index, problem })?;
        self.buf[index] = detection;
        *self.len += 1;
        Ok(())
    }

    /// Detections pushed so far.
    pub fn len(&self) -> usize {
        *self.len
    }

    /// Whether no detection was pushed.
    pub fn is_empty(&self) -> bool {
        *self.len == 0
    }

    /// The detections pushed so far.
    pub fn detections(&self) -> &[Detection] {
        &self.buf[..*self.len]
    }
}

/// A sensor's publish path over `S`.
///
/// # Filling a frame
/// [`Publisher::publish`] hands the caller a [`Frame`]: the driver's frame buffer (allocated
/// once, a frame's worth), into which it pushes detections, each checked as it is pushed. Only
/// a frame whose every detection passed is then written into the transport's loaned slot, in
/// one copy inside [`DetectionSink::send`]. The buffer is what makes "refused before it leaves
/// the process" hold: a loaned slot cannot be taken back (a send always sends), so a frame is
/// checked whole before a slot is loaned. Nothing is allocated per frame.
///
/// # Heartbeats
/// A live sensor that sees nothing still publishes: [`Publisher::idle`] sends an empty frame
/// stamped now when no frame was sent for a heartbeat period (the sensor's nominal frame
/// period), on that period's grid. The tracker's scheduler takes an empty frame as any frame: it advances the sensor's
/// watermark and is handed to its step as an empty batch, so the steps need not wait for the
/// sensor and the sensor is never taken for absent (alive but empty, not gone).
///
/// # Ending
/// End-of-stream ([`Publisher::end`]) says "this sensor's stream is complete". It is sent when
/// the source ended ([`Next::End`], a bounded replay), and not when a live driver is stopped
/// (SIGTERM/SIGINT): in real time a frame after end-of-stream revives a sensor, and a tracker
/// whose every sensor has ended stops, so a stopped live sensor leaves no marker and is simply
/// silent; the tracker declares it absent after its liveness timeout (logged) and fuses it
/// again when a restarted driver publishes.
pub struct Publisher<S: DetectionSink> {
    sensor_id: u16,
    sink: S,
    opts: PublisherOptions,
    heartbeat_ns: Option<i64>,
    buf: Box<[Detection]>,
    len: usize,
    sequence: u64,
    last_stamp_ns: Option<i64>,
    /// When the next heartbeat is due, sample ns (`None`: at once, nothing was sent yet).
    heartbeat_due_ns: Option<i64>,
    heartbeats: u64,
    ended: bool,
    stats: PublishStats,
    delivery: Delivery,
}

impl<S: DetectionSink> Publisher<S> {
    /// The publish path of sensor `sensor_id` (its configured id) over `sink`. The frame buffer
    /// is allocated here, once.
    pub fn new(sensor_id: u16, sink: S, opts: PublisherOptions) -> Self {
        let delivery = Delivery::new(&sink);
        Self {
            sensor_id,
            heartbeat_ns: opts.heartbeat_period_ns(),
            sink,
            opts,
            buf: vec![Detection::at(0.0, 0.0); MAX_DETECTIONS].into_boxed_slice(),
            len: 0,
            sequence: 0,
            last_stamp_ns: None,
            heartbeat_due_ns: None,
            heartbeats: 0,
            ended: false,
            stats: PublishStats::default(),
            delivery,
        }
    }

    /// The sensor id every frame carries.
    pub fn sensor_id(&self) -> u16 {
        self.sensor_id
    }

    /// The transport.
    pub fn sink(&self) -> &S {
        &self.sink
    }

    /// The options in force.
    pub fn options(&self) -> &PublisherOptions {
        &self.opts
    }

    /// What was published so far (frames include heartbeats and end-of-stream), and what the
    /// transport could not deliver.
    pub fn stats(&self) -> PublishStats {
        self.stats
    }

    /// Heartbeats sent so far (empty frames of [`Self::idle`]).
    pub fn heartbeats(&self) -> u64 {
        self.heartbeats
    }

    /// The stamp of the last frame sent.
    pub fn last_stamp_ns(&self) -> Option<i64> {
        self.last_stamp_ns
    }

    /// Whether end-of-stream was sent.
    pub fn has_ended(&self) -> bool {
        self.ended
    }

    /// Publishes one frame stamped `stamp_ns`: `fill` pushes its detections into a [`Frame`].
    /// Returns how many detections were sent. A stamp before the last one, a refused detection
    /// (the first error of `fill`) or an error of `fill` itself sends nothing.
    pub fn publish(
        &mut self,
        stamp_ns: i64,
        fill: impl FnOnce(&mut Frame<'_>) -> Result<(), SdkError>,
    ) -> Result<usize, SdkError> {
        self.check_stamp(stamp_ns)?;
        self.len = 0;
        let mut frame = Frame {
            buf: &mut self.buf,
            len: &mut self.len,
            boundary: &self.opts.boundary,
        };
        fill(&mut frame)?;
        let n = self.len;
        self.send(stamp_ns, n)?;
        Ok(n)
    }

    /// Publishes `detections` as one frame stamped `stamp_ns` ([`Self::publish`]).
    pub fn publish_detections(
        &mut self,
        stamp_ns: i64,
        detections: &[Detection],
    ) -> Result<usize, SdkError> {
        self.publish(stamp_ns, |f| {
            for d in detections {
                f.push(*d)?;
            }
            Ok(())
        })
    }

    /// The sensor sees nothing at sample time `now_ns`: sends a heartbeat (an empty frame
    /// stamped `now_ns`) when one is due, and returns whether one was sent. Heartbeats are due
    /// on the grid of the heartbeat period after the last frame sent (at once when nothing was
    /// sent yet), so a driver that calls this once per period, or in a tight loop, sends them
    /// at the nominal rate; after a longer pause the grid restarts at `now_ns`.
    pub fn idle(&mut self, now_ns: i64) -> Result<bool, SdkError> {
        let Some(period) = self.heartbeat_ns else {
            return Ok(false);
        };
        if self.ended {
            return Err(SdkError::Ended);
        }
        if self.heartbeat_due_ns.is_some_and(|due| now_ns < due) {
            return Ok(false);
        }
        self.check_stamp(now_ns)?;
        let due = self.heartbeat_due_ns.unwrap_or(now_ns);
        self.send(now_ns, 0)?;
        self.heartbeats += 1;
        // On the grid, unless the caller fell more than a period behind it.
        let next = if now_ns.saturating_sub(due) >= period {
            now_ns
        } else {
            due
        };
        self.heartbeat_due_ns = Some(next.saturating_add(period));
        Ok(true)
    }

    /// Sends end-of-stream (once; later calls do nothing): the stream is complete.
    pub fn end(&mut self) -> Result<(), SdkError> {
        if self.ended {
            return Ok(());
        }
        let stamp = self.last_stamp_ns.unwrap_or(0);
        send_end_of_stream(&mut self.sink, self.sensor_id, self.sequence, stamp)?;
        self.ended = true;
        self.sequence += 1;
        self.stats.frames += 1;
        self.delivery
            .note(self.sensor_id, &self.sink, &mut self.stats);
        Ok(())
    }

    /// Publishes `src` until it ends (then sends end-of-stream: [`Ending::SourceEnded`]) or
    /// `stop()` (no end-of-stream: [`Ending::Stopped`]). [`Next::Idle`] sends a heartbeat when
    /// due, stamped `clock.now_ns()`. A refused frame is returned as the error, nothing of it
    /// sent; calling `run` again goes on with the source's next frame.
    pub fn run(
        &mut self,
        src: &mut dyn FrameSource,
        clock: &dyn SampleClock,
        stop: &dyn Fn() -> bool,
    ) -> Result<Ending, SdkError> {
        loop {
            if stop() {
                self.stats.interrupted = true;
                return Ok(Ending::Stopped);
            }
            match src.next(&mut self.buf) {
                Next::Frame { stamp_ns, count } => {
                    self.send_filled(stamp_ns, count)?;
                    clock.observe(stamp_ns);
                }
                Next::Idle => {
                    self.idle(clock.now_ns())?;
                }
                Next::End => {
                    self.end()?;
                    return Ok(Ending::SourceEnded);
                }
            }
        }
    }

    /// A frame a [`FrameSource`] wrote into the buffer: checked whole, then sent.
    fn send_filled(&mut self, stamp_ns: i64, count: usize) -> Result<(), SdkError> {
        if count > self.buf.len() {
            return Err(SdkError::Count {
                count,
                capacity: self.buf.len(),
            });
        }
        self.check_stamp(stamp_ns)?;
        for (index, d) in self.buf[..count].iter().enumerate() {
            check_detection(d, &self.opts.boundary)
                .map_err(|problem| SdkError::Detection { index, problem })?;
        }
        self.send(stamp_ns, count)
    }

    fn check_stamp(&self, stamp_ns: i64) -> Result<(), SdkError> {
        if self.ended {
            return Err(SdkError::Ended);
        }
        match self.last_stamp_ns {
            Some(previous_ns) if stamp_ns < previous_ns => Err(SdkError::StampBackwards {
                stamp_ns,
                previous_ns,
            }),
            _ => Ok(()),
        }
    }

    /// Sends the first `n` detections of the buffer as a frame stamped `stamp_ns` (checked).
    fn send(&mut self, stamp_ns: i64, n: usize) -> Result<(), SdkError> {
        let (sensor_id, sequence, buf) = (self.sensor_id, self.sequence, &self.buf);
        self.sink.send(&mut |frame| {
            frame.header.sensor_id = sensor_id;
            frame.header.sequence = sequence;
            frame.header.stamp_ns = stamp_ns;
            frame.detections[..n].copy_from_slice(&buf[..n]);
            frame.header.count = n as u32;
        })?;
        self.sequence += 1;
        self.last_stamp_ns = Some(stamp_ns);
        if let Some(period) = self.heartbeat_ns {
            self.heartbeat_due_ns = Some(stamp_ns.saturating_add(period));
        }
        self.stats.frames += 1;
        self.stats.detections += n as u64;
        self.delivery
            .note(self.sensor_id, &self.sink, &mut self.stats);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::cell::Cell;

    use roadfuse_runtime::transport::TransportError;
    use roadfuse_wire::{DetectionFrame, FLAG_END_OF_STREAM, FrameHeader, WireError};

    use super::*;
    use crate::error::DetectionProblem;

    /// A sink that keeps every frame sent.
    #[derive(Default)]
    struct Sent(Vec<(FrameHeader, Vec<Detection>)>);

    impl DetectionSink for Sent {
        fn send(
            &mut self,
            build: &mut dyn FnMut(&mut DetectionFrame),
        ) -> Result<(), TransportError> {
            let mut f = DetectionFrame::boxed(0, 0, 0);
            build(&mut f);
            self.0.push((f.header, f.detections().to_vec()));
            Ok(())
        }
        fn subscribers(&self) -> usize {
            1
        }
    }

    impl Sent {
        fn stamps(&self) -> Vec<i64> {
            self.0.iter().map(|(h, _)| h.stamp_ns).collect()
        }
    }

    /// A clock the test (or a scripted source) moves.
    struct Fake(Cell<i64>);

    impl SampleClock for Fake {
        fn now_ns(&self) -> i64 {
            self.0.get()
        }
        fn wait_until(&self, stamp_ns: i64, _stop: &dyn Fn() -> bool) -> bool {
            self.0.set(self.0.get().max(stamp_ns));
            true
        }
    }

    const MS: i64 = 1_000_000;

    fn publisher(heartbeat_hz: Option<f64>) -> Publisher<Sent> {
        Publisher::new(
            7,
            Sent::default(),
            PublisherOptions {
                heartbeat_hz,
                ..PublisherOptions::default()
            },
        )
    }

    #[test]
    fn a_refused_detection_sends_nothing_and_names_the_field_and_value() {
        let mut p = publisher(None);
        let e = p
            .publish(100, |f| {
                f.push(Detection::at(1.0, 2.0))?;
                f.push(Detection::at(3.0, 4.0).with_motion(f64::INFINITY, 0.0))
            })
            .expect_err("refused");
        match &e {
            SdkError::Detection {
                index: 1,
                problem: DetectionProblem::Invalid(WireError::NonFinite { field, value }),
            } => assert_eq!((*field, *value), ("speed_mps", f64::INFINITY)),
            other => panic!("{other:?}"),
        }
        assert!(e.is_refusal());
        assert!(e.to_string().contains("detection 1") && e.to_string().contains("speed_mps"));
        let e = p
            .publish(100, |f| f.push(Detection::at(2500.0, 0.0)))
            .expect_err("outside the site");
        assert!(
            matches!(&e, SdkError::Detection { index: 0, problem } if problem.field() == "x_m,y_m" && problem.value() == 2500.0),
            "{e}"
        );
        assert!(p.sink().0.is_empty(), "nothing of a refused frame left");
        // The driver goes on: the next frame is frame 0.
        assert_eq!(
            p.publish(100, |f| f.push(Detection::at(1.0, 2.0))).ok(),
            Some(1)
        );
        let (h, d) = &p.sink().0[0];
        assert_eq!(
            (h.sensor_id, h.sequence, h.stamp_ns, h.count),
            (7, 0, 100, 1)
        );
        assert_eq!(d, &[Detection::at(1.0, 2.0)]);
    }

    #[test]
    fn stamps_never_go_backwards_and_a_frame_holds_at_most_max_detections() {
        let mut p = publisher(None);
        p.publish_detections(1_000, &[Detection::at(0.0, 0.0)])
            .expect("first");
        p.publish_detections(1_000, &[]).expect("an equal stamp");
        let e = p.publish_detections(999, &[]).expect_err("backwards");
        assert!(matches!(
            e,
            SdkError::StampBackwards {
                stamp_ns: 999,
                previous_ns: 1_000
            }
        ));
        assert!(e.to_string().contains("stamp_ns = 999"), "{e}");
        let too_many = vec![Detection::at(1.0, 1.0); MAX_DETECTIONS + 1];
        let e = p.publish_detections(2_000, &too_many).expect_err("full");
        assert!(
            matches!(e, SdkError::Count { count, capacity } if count == MAX_DETECTIONS + 1 && capacity == MAX_DETECTIONS)
        );
        let full = vec![Detection::at(1.0, 1.0); MAX_DETECTIONS];
        assert_eq!(
            p.publish_detections(2_000, &full).ok(),
            Some(MAX_DETECTIONS)
        );
        assert_eq!(p.sink().stamps(), [1_000, 1_000, 2_000]);
        assert_eq!(p.stats().frames, 3);
        assert_eq!(p.stats().detections, 1 + MAX_DETECTIONS as u64);
    }

    #[test]
    fn heartbeats_follow_the_nominal_period_after_the_last_frame() {
        let mut p = publisher(Some(10.0));
        // Nothing sent yet: the first idle answer announces the sensor at once.
        assert_eq!(p.idle(0).ok(), Some(true));
        assert_eq!(p.idle(50 * MS).ok(), Some(false));
        assert_eq!(p.idle(100 * MS).ok(), Some(true));
        assert_eq!(p.idle(130 * MS).ok(), Some(false));
        assert_eq!(p.idle(199 * MS).ok(), Some(false));
        assert_eq!(
            p.idle(203 * MS).ok(),
            Some(true),
            "late by 3 ms: still sent"
        );
        // The grid holds: the next one is due at 300 ms, not 303 ms.
        assert_eq!(p.idle(300 * MS).ok(), Some(true));
        // A frame with detections restarts the period.
        p.publish_detections(350 * MS, &[Detection::at(1.0, 1.0)])
            .expect("frame");
        assert_eq!(p.idle(400 * MS).ok(), Some(false));
        assert_eq!(p.idle(450 * MS).ok(), Some(true));
        // After a pause of several periods the grid restarts at the late call.
        assert_eq!(p.idle(1_000 * MS).ok(), Some(true));
        assert_eq!(p.idle(1_099 * MS).ok(), Some(false));
        assert_eq!(p.idle(1_100 * MS).ok(), Some(true));
        assert_eq!(
            p.sink().stamps(),
            [0, 100, 203, 300, 350, 450, 1_000, 1_100].map(|t| t * MS)
        );
        assert_eq!(p.heartbeats(), 7);
        assert!(
            p.sink()
                .0
                .iter()
                .all(|(h, d)| (h.count as usize) == d.len() && h.flags == 0)
        );
        assert!(p.sink().0.iter().filter(|(_, d)| d.is_empty()).count() == 7);
        // Without a heartbeat rate nothing is sent.
        let mut quiet = publisher(None);
        assert_eq!(quiet.idle(0).ok(), Some(false));
        assert!(quiet.sink().0.is_empty());
    }

    #[test]
    fn a_tight_idle_loop_sends_heartbeats_at_the_nominal_rate() {
        let mut p = publisher(Some(10.0));
        // Called every 7 ms for one second: one heartbeat per 100 ms grid point.
        let mut t = 0;
        while t < 1_000 * MS {
            p.idle(t).expect("idle");
            t += 7 * MS;
        }
        let stamps = p.sink().stamps();
        assert_eq!(stamps.len(), 10, "{stamps:?}");
        for (k, s) in stamps.iter().enumerate() {
            let grid = k as i64 * 100 * MS;
            assert!((grid..grid + 7 * MS).contains(s), "heartbeat {k} at {s}");
        }
    }

    /// Frames at 0, 100, 200 ms, then idle answers (the clock moves 10 ms each), then 600 ms,
    /// then the end (or, with `endless`, idle answers for ever); with `bad_at`, that call
    /// returns a frame with a NaN position instead.
    struct Script {
        clock: std::rc::Rc<Fake>,
        calls: usize,
        endless: bool,
        bad_at: Option<usize>,
    }

    impl FrameSource for Script {
        fn next(&mut self, out: &mut [Detection]) -> Next {
            self.calls += 1;
            let k = self.calls;
            if self.bad_at == Some(k) {
                out[0] = Detection::at(f64::NAN, 0.0);
                return Next::Frame {
                    stamp_ns: self.clock.now_ns(),
                    count: 1,
                };
            }
            match k {
                1..=3 => {
                    let t = (k as i64 - 1) * 100 * MS;
                    self.clock.0.set(t);
                    out[0] = Detection::at(k as f64, 0.0);
                    Next::Frame {
                        stamp_ns: t,
                        count: 1,
                    }
                }
                4..=43 => {
                    self.clock.0.set(self.clock.now_ns() + 10 * MS);
                    Next::Idle
                }
                44 if !self.endless => {
                    self.clock.0.set(600 * MS);
                    out[0] = Detection::at(9.0, 0.0);
                    out[1] = Detection::at(9.0, 5.0);
                    Next::Frame {
                        stamp_ns: 600 * MS,
                        count: 2,
                    }
                }
                _ if !self.endless => Next::End,
                _ => {
                    self.clock.0.set(self.clock.now_ns() + 10 * MS);
                    Next::Idle
                }
            }
        }
    }

    fn script(endless: bool, bad_at: Option<usize>) -> (Script, std::rc::Rc<Fake>) {
        let clock = std::rc::Rc::new(Fake(Cell::new(0)));
        (
            Script {
                clock: std::rc::Rc::clone(&clock),
                calls: 0,
                endless,
                bad_at,
            },
            clock,
        )
    }

    #[test]
    fn run_publishes_a_source_with_heartbeats_and_ends_with_end_of_stream() {
        let (mut src, clock) = script(false, None);
        let mut p = publisher(Some(10.0));
        let ending = p.run(&mut src, clock.as_ref(), &|| false).expect("run");
        assert_eq!(ending, Ending::SourceEnded);
        // Idle after 200 ms (40 answers, clock 210 … 600 ms): heartbeats at 300, 400, 500 and
        // 600 ms (the last idle answer is at exactly 600 ms), then the frame at 600 ms (an
        // equal stamp is allowed) and end-of-stream stamped as the last frame.
        let sent = &p.sink().0;
        let stamps: Vec<i64> = sent.iter().map(|(h, _)| h.stamp_ns / MS).collect();
        assert_eq!(stamps, [0, 100, 200, 300, 400, 500, 600, 600, 600]);
        let counts: Vec<u32> = sent.iter().map(|(h, _)| h.count).collect();
        assert_eq!(counts, [1, 1, 1, 0, 0, 0, 0, 2, 0]);
        let seqs: Vec<u64> = sent.iter().map(|(h, _)| h.sequence).collect();
        assert_eq!(seqs, (0..9).collect::<Vec<_>>());
        let last = sent.last().expect("frames");
        assert_eq!(last.0.flags, FLAG_END_OF_STREAM, "end-of-stream last");
        assert!(p.has_ended());
        assert!(matches!(p.idle(10_000 * MS), Err(SdkError::Ended)));
        assert!(matches!(
            p.publish_detections(10_000 * MS, &[]),
            Err(SdkError::Ended)
        ));
        assert_eq!(p.stats().frames, 9);
        assert_eq!(p.stats().detections, 5);
    }

    #[test]
    fn a_stopped_run_sends_no_end_of_stream() {
        let (mut src, clock) = script(true, None);
        let mut p = publisher(Some(10.0));
        let polls = Cell::new(0);
        let stop = || {
            polls.set(polls.get() + 1);
            polls.get() > 100
        };
        assert_eq!(
            p.run(&mut src, clock.as_ref(), &stop).expect("run"),
            Ending::Stopped
        );
        assert!(p.stats().interrupted);
        assert!(!p.has_ended());
        assert!(
            p.sink()
                .0
                .iter()
                .all(|(h, _)| h.flags & FLAG_END_OF_STREAM == 0)
        );
        // 100 calls: 3 frames, then 97 idle answers of 10 ms each (210 … 1,170 ms), with
        // heartbeats at 300, 400, …, 1,100 ms.
        assert_eq!(p.sink().0.len(), 3 + 9);
    }

    #[test]
    fn run_returns_a_refused_frame_and_goes_on_when_called_again() {
        let (mut src, clock) = script(false, Some(2));
        let mut p = publisher(None);
        let e = p
            .run(&mut src, clock.as_ref(), &|| false)
            .expect_err("refused");
        assert!(
            matches!(&e, SdkError::Detection { index: 0, problem } if problem.field() == "x_m" && problem.value().is_nan()),
            "{e}"
        );
        assert_eq!(p.sink().0.len(), 1, "only the frame before the bad one");
        assert_eq!(
            p.run(&mut src, clock.as_ref(), &|| false).expect("again"),
            Ending::SourceEnded
        );
        let counts: Vec<u32> = p.sink().0.iter().map(|(h, _)| h.count).collect();
        assert_eq!(counts, [1, 1, 2, 0], "frames 3 and 44, end-of-stream");
    }
}
