//! The UDP ingest loop: datagrams of one sensor ([`roadfuse_wire::datagram`]) in, validated
//! `DetectionFrame`s in the site ENU frame out, over any [`DetectionSink`].
//!
//! [`Ingest`] owns the per-datagram decisions and the counters; [`serve`] is the receive loop
//! over a bound socket. For each datagram, in order:
//! 1. decode (every [`DatagramError`] is a drop reason);
//! 2. the sensor id is the configured one ([`Fault::SensorId`]);
//! 3. the sequence: a datagram behind the expected one is a duplicate or reordered and is
//!    dropped ([`Fault::OutOfOrder`]), except 0, which is a restarted sender; one ahead means
//!    datagrams were lost: counted in [`IngestStats::lost`] and flagged on the next frame
//!    ([`FLAG_INPUT_GAP`]). Every datagram of the sensor that gets this far advances the
//!    sequence, even if a later check refuses it, so `lost` counts the datagrams that never
//!    arrived readable (a malformed one counts as dropped and, as its sequence is unknown, as
//!    lost);
//! 4. the frame kind is the one declared for the sensor ([`Fault::Frame`]);
//! 5. the records can be placed in the site ENU frame (a WGS84 frame or pose needs the site
//!    origin, [`Fault::NoOrigin`]);
//! 6. every converted detection passes [`Detection::validate`] ([`Fault::Detection`]; one bad
//!    record drops the datagram: its sender is faulty).
//!
//! A refused datagram is dropped, counted per reason, and logged at most once per reason per
//! [`IngestConfig::log_interval_ns`] with the sensor, the field and the value (and how many were
//! suppressed). Nothing a sender does can crash, stall or grow the loop: each datagram is one
//! bounded decode and at most one send.
//!
//! Heartbeats: when the socket is idle and no frame has been published for
//! [`IngestConfig::heartbeat_after_ns`] (one nominal period of the sensor), an empty frame is
//! published, so that a sensor that is
//! alive but sees nothing is not taken for absent. It carries the stamp of the last frame
//! (nothing new since then) and [`FLAG_HEARTBEAT`]: the tracker notes the sensor heard and
//! nothing else (no watermark, no step, not counted late), so a heartbeat can never make a later
//! real frame look old, and in replay timing it changes no step. There are no
//! heartbeats before a stream's first datagram (no time base yet) nor after its end-of-stream.
//!
//! Allocation: [`Ingest::new`] allocates the receive and conversion buffers; the loop
//! allocates nothing per datagram (only a rate-limited log line does).

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::Duration;

use roadfuse_data::geodesy::{EnuFrame, Geodetic};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{DetectionSink, TransportError};
use roadfuse_wire::datagram::{self, DatagramError, FrameKind, MAX_DATAGRAM_LEN};
use roadfuse_wire::{
    Detection, FLAG_END_OF_STREAM, FLAG_HEARTBEAT, FLAG_INPUT_GAP, MAX_DETECTIONS, WireError,
};

use super::convert::{Placement, PlacementError};

/// What the ingest of one sensor is configured with.
#[derive(Debug, Clone, PartialEq)]
pub struct IngestConfig {
    /// The sensor's configured id: every datagram must carry it.
    pub sensor_id: u16,
    /// The sensor's name (log lines).
    pub sensor_name: String,
    /// The frame the sensor is declared to send.
    pub frame: FrameKind,
    /// The site origin, for WGS84 frames and poses.
    pub origin: Option<Geodetic>,
    /// Publish an empty heartbeat frame after this long without a forwarded datagram, ns
    /// (0: never).
    pub heartbeat_after_ns: i64,
    /// Shortest interval between two log lines of one drop reason, ns.
    pub log_interval_ns: i64,
    /// Return from [`serve`] after forwarding the first end-of-stream datagram.
    pub once: bool,
    /// Source addresses datagrams are accepted from (empty: any); a datagram from another
    /// address is dropped before it is decoded ([`Fault::Source`]).
    pub allow_from: Vec<IpAddr>,
}

/// Why the ingest refused a datagram that decoded (or did not).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Fault {
    /// The bytes are not a valid datagram.
    #[error(transparent)]
    Decode(#[from] DatagramError),
    /// Another sensor's id.
    #[error("field `sensor_id` is {found}, the configured id is {expected}")]
    SensorId {
        /// The id in the datagram.
        found: u16,
        /// The configured id.
        expected: u16,
    },
    /// Another frame than the sensor is declared to send.
    #[error("field `frame_kind` is {found}, the sensor is declared to send {expected}")]
    Frame {
        /// The datagram's frame.
        found: &'static str,
        /// The declared frame.
        expected: &'static str,
    },
    /// WGS84 values without a configured site origin (or a body frame without its pose, which
    /// the codec already refuses).
    #[error(transparent)]
    NoOrigin(#[from] PlacementError),
    /// A datagram behind the sender's sequence (duplicate or reordered).
    #[error("field `sequence` is {found}, expected {expected} or later (duplicate or reordered)")]
    OutOfOrder {
        /// The sequence found.
        found: u64,
        /// The next expected sequence.
        expected: u64,
    },
    /// A record that is invalid once in the site ENU frame.
    #[error("record {index}: {error}")]
    Detection {
        /// The record index.
        index: usize,
        /// What is wrong.
        error: WireError,
    },
    /// A datagram from an address the sensor is not allowed to send from.
    #[error("source address {from} is not one the sensor may send from")]
    Source {
        /// The sender's address.
        from: SocketAddr,
    },
}

/// The ingest's own drop reasons, after the codec's [`DatagramError::REASONS`].
const OWN_REASONS: [&str; 6] = [
    "sensor_id",
    "frame_mismatch",
    "no_origin",
    "out_of_order",
    "detection_invalid",
    "source",
];
/// Number of drop reasons.
pub const REASON_COUNT: usize = DatagramError::REASONS.len() + OWN_REASONS.len();

/// The name of drop reason `i` (`0..REASON_COUNT`).
pub fn reason_name(i: usize) -> &'static str {
    let n = DatagramError::REASONS.len();
    if i < n {
        DatagramError::REASONS[i]
    } else {
        OWN_REASONS.get(i - n).copied().unwrap_or("unknown")
    }
}

impl Fault {
    /// The index of this fault's reason (see [`reason_name`]).
    pub fn reason_index(&self) -> usize {
        let n = DatagramError::REASONS.len();
        match self {
            Self::Decode(e) => DatagramError::REASONS
                .iter()
                .position(|r| *r == e.reason())
                .unwrap_or(0),
            Self::SensorId { .. } => n,
            Self::Frame { .. } => n + 1,
            Self::NoOrigin(_) => n + 2,
            Self::OutOfOrder { .. } => n + 3,
            Self::Detection { .. } => n + 4,
            Self::Source { .. } => n + 5,
        }
    }
}

/// What the ingest did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IngestStats {
    /// Datagrams received (valid or not).
    pub datagrams: u64,
    /// Frames published: forwarded datagrams and heartbeats.
    pub frames: u64,
    /// Detections published.
    pub detections: u64,
    /// Heartbeat datagrams received from the sender (forwarded as empty frames).
    pub heartbeats_received: u64,
    /// Heartbeat frames this ingest published because the sender was silent.
    pub heartbeats_sent: u64,
    /// End-of-stream datagrams forwarded.
    pub end_of_stream: u64,
    /// Datagrams lost: the sum of the sequence gaps.
    pub lost: u64,
    /// Sequence gaps (each one or more lost datagrams).
    pub gaps: u64,
    /// A sender restarted (sequence back to 0 mid-stream).
    pub sender_restarts: u64,
    /// Socket receive errors (other than timeouts).
    pub recv_errors: u64,
    /// Datagrams dropped, per reason ([`reason_name`]).
    pub dropped: [u64; REASON_COUNT],
}

impl Default for IngestStats {
    fn default() -> Self {
        Self {
            datagrams: 0,
            frames: 0,
            detections: 0,
            heartbeats_received: 0,
            heartbeats_sent: 0,
            end_of_stream: 0,
            lost: 0,
            gaps: 0,
            sender_restarts: 0,
            recv_errors: 0,
            dropped: [0; REASON_COUNT],
        }
    }
}

impl IngestStats {
    /// Datagrams dropped for any reason.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.iter().sum()
    }

    /// Datagrams dropped for the reason named `name`.
    pub fn dropped_for(&self, name: &str) -> u64 {
        (0..REASON_COUNT)
            .find(|&i| reason_name(i) == name)
            .map_or(0, |i| self.dropped[i])
    }
}

impl std::fmt::Display for IngestStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "published {} frames ({} detections, {} heartbeats sent) from {} datagrams ({} heartbeats, {} end-of-stream), lost {} in {} gaps, {} sender restarts, {} receive errors, dropped {}",
            self.frames,
            self.detections,
            self.heartbeats_sent,
            self.datagrams,
            self.heartbeats_received,
            self.end_of_stream,
            self.lost,
            self.gaps,
            self.sender_restarts,
            self.recv_errors,
            self.dropped_total(),
        )?;
        for (i, n) in self.dropped.iter().enumerate().filter(|(_, n)| **n > 0) {
            write!(f, " {}={n}", reason_name(i))?;
        }
        Ok(())
    }
}

/// What became of a datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Published as a frame of this many detections.
    Published {
        /// Detections in the frame.
        detections: usize,
        /// Whether it carried end-of-stream.
        end_of_stream: bool,
    },
    /// Dropped.
    Dropped(Fault),
}

/// The ingest of one sensor's datagrams.
pub struct Ingest {
    cfg: IngestConfig,
    site: Option<EnuFrame>,
    stats: IngestStats,
    decoded: Box<[Detection]>,
    placed: Box<[Detection]>,
    /// [`serve`]'s receive buffer: one byte longer than the longest datagram, so that a
    /// datagram that fills it is known to be oversized (the kernel truncated it).
    recv_buf: Box<[u8]>,
    /// The next expected datagram sequence; `None` before a stream's first datagram.
    expected_seq: Option<u64>,
    /// A gap was seen: flag the next published frame.
    gap_pending: bool,
    /// The stamp of the last forwarded frame of the current stream (`None`: no stream, or
    /// it ended): what heartbeats carry.
    last_stamp_ns: Option<i64>,
    /// When the last frame was published, monotonic ns.
    last_publish_mono_ns: i64,
    /// Per reason: when it was last logged, and how many were not logged since.
    last_log_ns: [i64; REASON_COUNT],
    /// When a sequence gap was last logged.
    last_gap_log_ns: i64,
    suppressed: [u64; REASON_COUNT],
}

impl Ingest {
    /// An ingest for `cfg`; allocates its buffers.
    pub fn new(cfg: IngestConfig) -> Self {
        let zero = Detection::at(0.0, 0.0);
        Self {
            site: cfg.origin.map(EnuFrame::new),
            cfg,
            stats: IngestStats::default(),
            decoded: vec![zero; MAX_DETECTIONS].into_boxed_slice(),
            placed: vec![zero; MAX_DETECTIONS].into_boxed_slice(),
            recv_buf: vec![0u8; MAX_DATAGRAM_LEN + 1].into_boxed_slice(),
            expected_seq: None,
            gap_pending: false,
            last_stamp_ns: None,
            last_publish_mono_ns: 0,
            last_log_ns: [i64::MIN; REASON_COUNT],
            last_gap_log_ns: i64::MIN,
            suppressed: [0; REASON_COUNT],
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> &IngestStats {
        &self.stats
    }

    /// The configuration.
    pub fn config(&self) -> &IngestConfig {
        &self.cfg
    }

    fn drop_with(&mut self, fault: Fault, from: Option<SocketAddr>, now_ns: i64) -> Outcome {
        let i = fault.reason_index();
        self.stats.dropped[i] += 1;
        if now_ns.saturating_sub(self.last_log_ns[i]) >= self.cfg.log_interval_ns {
            let suppressed = self.suppressed[i];
            self.last_log_ns[i] = now_ns;
            self.suppressed[i] = 0;
            tracing::warn!(
                sensor = %self.cfg.sensor_name,
                reason = reason_name(i),
                from = ?from,
                suppressed,
                "udp-ingest: dropped a datagram of sensor {}: {fault}",
                self.cfg.sensor_name
            );
        } else {
            self.suppressed[i] += 1;
        }
        Outcome::Dropped(fault)
    }

    /// Takes one received datagram: checks it, and publishes it on `sink` as a frame in the
    /// site ENU frame or drops it. `now_ns` is the monotonic receive time.
    pub fn on_datagram(
        &mut self,
        bytes: &[u8],
        from: Option<SocketAddr>,
        now_ns: i64,
        sink: &mut dyn DetectionSink,
    ) -> Result<Outcome, TransportError> {
        self.stats.datagrams += 1;
        if let Some(addr) = from
            && !self.cfg.allow_from.is_empty()
            && !self.cfg.allow_from.contains(&addr.ip())
        {
            return Ok(self.drop_with(Fault::Source { from: addr }, from, now_ns));
        }
        let (header, count) = match datagram::decode(bytes, &mut self.decoded) {
            Ok(x) => x,
            Err(e) => return Ok(self.drop_with(Fault::Decode(e), from, now_ns)),
        };
        if header.sensor_id != self.cfg.sensor_id {
            let f = Fault::SensorId {
                found: header.sensor_id,
                expected: self.cfg.sensor_id,
            };
            return Ok(self.drop_with(f, from, now_ns));
        }
        // The sequence: a restart (0), a gap (ahead), or out of order (behind).
        let mut gap = 0;
        let mut restart = false;
        if let Some(expected) = self.expected_seq {
            if header.sequence > expected {
                gap = header.sequence - expected;
            } else if header.sequence < expected {
                if header.sequence == 0 {
                    restart = true;
                } else {
                    let f = Fault::OutOfOrder {
                        found: header.sequence,
                        expected,
                    };
                    return Ok(self.drop_with(f, from, now_ns));
                }
            }
        }
        // Every readable datagram of this sensor advances the sequence, whether or not it is
        // then refused: `lost` counts only the datagrams that never arrived readable.
        if restart {
            self.stats.sender_restarts += 1;
            tracing::info!(sensor = %self.cfg.sensor_name, "udp-ingest: the sender restarted (sequence 0)");
        }
        if gap > 0 {
            self.stats.lost += gap;
            self.stats.gaps += 1;
            self.gap_pending = true;
            if now_ns.saturating_sub(self.last_gap_log_ns) >= self.cfg.log_interval_ns {
                self.last_gap_log_ns = now_ns;
                tracing::warn!(
                    sensor = %self.cfg.sensor_name,
                    lost = gap,
                    lost_total = self.stats.lost,
                    gaps = self.stats.gaps,
                    "udp-ingest: datagrams of sensor {} lost: field `sequence` is {}, expected {}",
                    self.cfg.sensor_name,
                    header.sequence,
                    header.sequence - gap
                );
            }
        }
        self.expected_seq = Some(header.sequence.saturating_add(1));
        if header.frame != self.cfg.frame {
            let f = Fault::Frame {
                found: header.frame.name(),
                expected: self.cfg.frame.name(),
            };
            return Ok(self.drop_with(f, from, now_ns));
        }
        let placement = match Placement::of(&header, self.site.as_ref()) {
            Ok(p) => p,
            Err(e) => return Ok(self.drop_with(Fault::NoOrigin(e), from, now_ns)),
        };
        for (i, d) in self.decoded[..count].iter().enumerate() {
            let p = placement.place(d);
            if let Err(error) = p.validate() {
                let f = Fault::Detection { index: i, error };
                return Ok(self.drop_with(f, from, now_ns));
            }
            self.placed[i] = p;
        }
        let eos = header.is_end_of_stream();
        let mut flags = 0;
        if eos {
            flags |= FLAG_END_OF_STREAM;
        }
        if self.gap_pending {
            flags |= FLAG_INPUT_GAP;
        }
        let first_of_stream = self.last_stamp_ns.is_none();
        self.publish(sink, header.stamp_ns, flags, count, now_ns)?;
        self.gap_pending = false;
        if first_of_stream {
            tracing::info!(
                sensor = %self.cfg.sensor_name,
                sequence = header.sequence,
                "udp-ingest: stream started, first frame stamp_ns {}",
                header.stamp_ns
            );
        }
        if header.is_heartbeat() {
            self.stats.heartbeats_received += 1;
        }
        if eos {
            self.stats.end_of_stream += 1;
            self.expected_seq = None;
            self.last_stamp_ns = None;
        } else {
            self.last_stamp_ns = Some(header.stamp_ns);
        }
        Ok(Outcome::Published {
            detections: count,
            end_of_stream: eos,
        })
    }

    /// Publishes `placed[..count]` as the next frame.
    fn publish(
        &mut self,
        sink: &mut dyn DetectionSink,
        stamp_ns: i64,
        flags: u16,
        count: usize,
        now_ns: i64,
    ) -> Result<(), TransportError> {
        let sensor_id = self.cfg.sensor_id;
        let sequence = self.stats.frames;
        let placed = &self.placed[..count];
        sink.send(&mut |f| {
            f.header.sensor_id = sensor_id;
            f.header.sequence = sequence;
            f.header.stamp_ns = stamp_ns;
            f.header.flags = flags;
            f.detections[..placed.len()].copy_from_slice(placed);
            f.header.count = placed.len() as u32;
        })?;
        self.stats.frames += 1;
        self.stats.detections += count as u64;
        self.last_publish_mono_ns = now_ns;
        Ok(())
    }

    /// When the next heartbeat is due (monotonic ns), if one will be.
    pub fn heartbeat_due_ns(&self) -> Option<i64> {
        (self.cfg.heartbeat_after_ns > 0 && self.last_stamp_ns.is_some())
            .then(|| self.last_publish_mono_ns + self.cfg.heartbeat_after_ns)
    }

    /// Publishes a heartbeat if one is due at `now_ns`; returns whether it did.
    pub fn on_idle(
        &mut self,
        now_ns: i64,
        sink: &mut dyn DetectionSink,
    ) -> Result<bool, TransportError> {
        match (self.heartbeat_due_ns(), self.last_stamp_ns) {
            (Some(due), Some(stamp_ns)) if now_ns >= due => {
                let gap = if self.gap_pending { FLAG_INPUT_GAP } else { 0 };
                self.publish(sink, stamp_ns, FLAG_HEARTBEAT | gap, 0, now_ns)?;
                self.gap_pending = false;
                self.stats.heartbeats_sent += 1;
                Ok(true)
            }
            _ => Ok(false),
        }
    }
}

impl Ingest {
    /// Ends the current stream, if one is open, with an empty end-of-stream frame at its last
    /// stamp (a clean stop: the tracker sees the sensor end rather than fall silent). Returns
    /// whether one was sent.
    pub fn finish(
        &mut self,
        now_ns: i64,
        sink: &mut dyn DetectionSink,
    ) -> Result<bool, TransportError> {
        let Some(stamp_ns) = self.last_stamp_ns.take() else {
            return Ok(false);
        };
        self.publish(sink, stamp_ns, FLAG_END_OF_STREAM, 0, now_ns)?;
        self.expected_seq = None;
        Ok(true)
    }
}

/// How [`serve`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServeEnd {
    /// `stop()` returned true.
    Stopped,
    /// The first end-of-stream was forwarded ([`IngestConfig::once`]).
    EndOfStream,
}

/// Shortest and longest wait of one receive call: bounds how late a heartbeat or a stop
/// request is noticed.
const MIN_TICK_NS: i64 = 1_000_000;
const MAX_TICK_NS: i64 = 50_000_000;

/// The receive loop: datagrams from `socket` through `ingest` onto `sink`, heartbeats when
/// the sender is silent, until `stop()` (checked at least every 50 ms) or, with
/// [`IngestConfig::once`], the first end-of-stream. Allocates nothing per datagram.
pub fn serve(
    socket: &UdpSocket,
    ingest: &mut Ingest,
    sink: &mut dyn DetectionSink,
    stop: &dyn Fn() -> bool,
) -> Result<ServeEnd, TransportError> {
    let tick_ns = match ingest.cfg.heartbeat_after_ns {
        0 => MAX_TICK_NS,
        h => (h / 4).clamp(MIN_TICK_NS, MAX_TICK_NS),
    };
    socket
        .set_read_timeout(Some(Duration::from_nanos(tick_ns as u64)))
        .map_err(|e| TransportError::Disconnected {
            channel: format!("udp socket: setting the read timeout: {e}"),
        })?;
    // The receive buffer is taken out of the ingest for the loop (an empty box in its place
    // allocates nothing) and put back whatever the loop's end.
    let mut buf = std::mem::take(&mut ingest.recv_buf);
    let end = receive_loop(socket, ingest, sink, stop, tick_ns, &mut buf);
    ingest.recv_buf = buf;
    end
}

fn receive_loop(
    socket: &UdpSocket,
    ingest: &mut Ingest,
    sink: &mut dyn DetectionSink,
    stop: &dyn Fn() -> bool,
    tick_ns: i64,
    buf: &mut [u8],
) -> Result<ServeEnd, TransportError> {
    let mut last_error_log_ns = i64::MIN;
    loop {
        if stop() {
            return Ok(ServeEnd::Stopped);
        }
        let received = socket.recv_from(buf);
        let now = monotonic_ns();
        match received {
            Ok((n, from)) => {
                let r = ingest.on_datagram(&buf[..n.min(buf.len())], Some(from), now, sink);
                if let Outcome::Published {
                    end_of_stream: true,
                    ..
                } = r?
                    && ingest.cfg.once
                {
                    return Ok(ServeEnd::EndOfStream);
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                // The socket was idle for a tick: a heartbeat may be due. Only then: after a
                // send that waited under back-pressure, queued datagrams are no silence.
                ingest.on_idle(monotonic_ns(), sink)?;
            }
            Err(e) => {
                // E.g. an ICMP error reported on the socket: counted, logged at most every
                // 10 s, and paced by one tick so that a persistent error cannot spin.
                ingest.stats.recv_errors += 1;
                if now.saturating_sub(last_error_log_ns) >= 10_000_000_000 {
                    last_error_log_ns = now;
                    tracing::warn!(sensor = %ingest.cfg.sensor_name, errors = ingest.stats.recv_errors, "udp-ingest: receive error: {e}");
                }
                std::thread::sleep(Duration::from_nanos(tick_ns as u64));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_runtime::transport::{DetectionSource, channel_pair};
    use roadfuse_wire::DetectionFrame;
    use roadfuse_wire::datagram::{
        DG_FLAG_END_OF_STREAM, DG_FLAG_HEARTBEAT, DatagramHeader, PlatformPose, encode,
    };

    const LIDAR: u16 = 2;

    fn cfg(frame: FrameKind) -> IngestConfig {
        IngestConfig {
            sensor_id: LIDAR,
            sensor_name: "lidar".into(),
            frame,
            origin: None,
            heartbeat_after_ns: 100_000_000,
            log_interval_ns: 1_000_000_000,
            once: false,
            allow_from: Vec::new(),
        }
    }

    fn dg(h: &DatagramHeader, d: &[Detection]) -> Vec<u8> {
        let mut b = vec![0u8; MAX_DATAGRAM_LEN];
        let n = encode(h, d, &mut b).expect("encodes");
        b.truncate(n);
        b
    }

    fn enu(seq: u64, stamp_ns: i64) -> Vec<u8> {
        dg(
            &DatagramHeader::new(LIDAR, seq, stamp_ns, FrameKind::Enu),
            &[Detection::at(seq as f64, 1.0)],
        )
    }

    fn drain(rx: &mut dyn DetectionSource) -> Vec<Box<DetectionFrame>> {
        let mut out = Vec::new();
        while rx
            .try_recv(&mut |f| out.push(Box::new(f.clone())))
            .expect("recv")
        {}
        out
    }

    #[test]
    fn good_datagrams_become_frames_and_bad_ones_are_counted_by_reason() {
        let (mut tx, mut rx) = channel_pair("lidar", 64);
        let mut ing = Ingest::new(cfg(FrameKind::Enu));
        let mut feed =
            |ing: &mut Ingest, b: &[u8]| ing.on_datagram(b, None, 0, &mut tx).expect("transport");
        assert!(matches!(
            feed(&mut ing, &enu(0, 100)),
            Outcome::Published { detections: 1, .. }
        ));
        // Wrong sensor, wrong frame, garbage, a NaN position, a bad covariance.
        let other = dg(&DatagramHeader::new(9, 1, 200, FrameKind::Enu), &[]);
        assert!(matches!(
            feed(&mut ing, &other),
            Outcome::Dropped(Fault::SensorId {
                found: 9,
                expected: 2
            })
        ));
        let wgs = dg(&DatagramHeader::new(LIDAR, 1, 200, FrameKind::Wgs84), &[]);
        assert!(matches!(
            feed(&mut ing, &wgs),
            Outcome::Dropped(Fault::Frame { found: "wgs84", .. })
        ));
        assert!(matches!(
            feed(&mut ing, b"hello"),
            Outcome::Dropped(Fault::Decode(DatagramError::Truncated { len: 5 }))
        ));
        let mut nan = enu(2, 200);
        nan[64..72].copy_from_slice(&f64::NAN.to_le_bytes());
        assert!(matches!(
            feed(&mut ing, &nan),
            Outcome::Dropped(Fault::Decode(DatagramError::NonFinite { field: "x_m", .. }))
        ));
        let bad_cov = dg(
            &DatagramHeader::new(LIDAR, 3, 200, FrameKind::Enu),
            &[Detection::at(0.0, 0.0).with_covariance(1.0, 5.0, 1.0)],
        );
        let Outcome::Dropped(f) = feed(&mut ing, &bad_cov) else {
            panic!("refused");
        };
        assert!(
            f.to_string().starts_with("record 0: field `cov_xx_m2`"),
            "{f}"
        );
        // The stream goes on; the unreadable datagram (sequence 2) counts as lost.
        assert!(matches!(
            feed(&mut ing, &enu(4, 200)),
            Outcome::Published { .. }
        ));
        let s = *ing.stats();
        assert_eq!((s.datagrams, s.frames, s.detections), (7, 2, 2));
        for (reason, n) in [
            ("sensor_id", 1),
            ("frame_mismatch", 1),
            ("truncated", 1),
            ("non_finite", 1),
            ("detection_invalid", 1),
        ] {
            assert_eq!(s.dropped_for(reason), n, "{reason}");
        }
        assert_eq!(s.dropped_total(), 5);
        assert_eq!((s.lost, s.gaps), (1, 1));
        let frames = drain(&mut rx);
        assert_eq!(frames.len(), 2);
        assert_eq!(frames[0].header.sequence, 0);
        assert_eq!(frames[1].header.sequence, 1);
        assert_eq!(frames[1].header.stamp_ns, 200);
        assert_eq!(frames[1].detections(), &[Detection::at(4.0, 1.0)]);
        assert!(
            frames
                .iter()
                .all(|f| f.validate().is_ok() && f.header.sensor_id == LIDAR)
        );
    }

    #[test]
    fn datagrams_from_an_address_not_allowed_are_dropped_before_decoding() {
        let (mut tx, mut rx) = channel_pair("lidar", 64);
        let allowed: IpAddr = "10.0.0.7".parse().expect("ip");
        let mut ing = Ingest::new(IngestConfig {
            allow_from: vec![allowed],
            ..cfg(FrameKind::Enu)
        });
        let at = |ip: &str| SocketAddr::new(ip.parse().expect("ip"), 47000);
        // The allowed sender's frame goes through; another address's is dropped, even when
        // its bytes are a valid datagram of the sensor, and even garbage is not decoded.
        let ok = ing
            .on_datagram(&enu(0, 100), Some(at("10.0.0.7")), 0, &mut tx)
            .expect("transport");
        assert!(matches!(ok, Outcome::Published { detections: 1, .. }));
        for bytes in [enu(1, 200), vec![0xff; 3]] {
            let r = ing
                .on_datagram(&bytes, Some(at("10.0.0.8")), 0, &mut tx)
                .expect("transport");
            assert!(matches!(r, Outcome::Dropped(Fault::Source { .. })), "{r:?}");
        }
        let s = *ing.stats();
        assert_eq!(s.dropped_for("source"), 2);
        assert_eq!(
            s.dropped_total(),
            2,
            "nothing else was counted: not decoded"
        );
        assert_eq!(drain(&mut rx).len(), 1);
        // The allowed sender goes on where it was: its next sequence is not a gap.
        let next = ing
            .on_datagram(&enu(1, 200), Some(at("10.0.0.7")), 0, &mut tx)
            .expect("transport");
        assert!(matches!(next, Outcome::Published { .. }));
        assert_eq!(ing.stats().lost, 0);
    }

    #[test]
    fn gaps_are_counted_and_flagged_reordered_datagrams_dropped_restarts_accepted() {
        let (mut tx, mut rx) = channel_pair("lidar", 64);
        let mut ing = Ingest::new(cfg(FrameKind::Enu));
        for (seq, stamp) in [(5, 10), (6, 20), (9, 30), (7, 25), (10, 40), (0, 50)] {
            ing.on_datagram(&enu(seq, stamp), None, 0, &mut tx)
                .expect("transport");
        }
        let s = *ing.stats();
        assert_eq!((s.lost, s.gaps, s.sender_restarts), (2, 1, 1));
        assert_eq!(s.dropped_for("out_of_order"), 1);
        let frames = drain(&mut rx);
        let stamps: Vec<i64> = frames.iter().map(|f| f.header.stamp_ns).collect();
        assert_eq!(stamps, [10, 20, 30, 40, 50]);
        let gap_flags: Vec<bool> = frames
            .iter()
            .map(|f| f.header.flags & FLAG_INPUT_GAP != 0)
            .collect();
        assert_eq!(gap_flags, [false, false, true, false, false]);
    }

    #[test]
    fn heartbeats_hold_the_last_stamp_and_stop_at_end_of_stream() {
        let (mut tx, mut rx) = channel_pair("lidar", 64);
        let mut ing = Ingest::new(cfg(FrameKind::Enu));
        const MS: i64 = 1_000_000;
        assert!(
            !ing.on_idle(10_000 * MS, &mut tx).expect("idle"),
            "no stream yet"
        );
        ing.on_datagram(&enu(0, 7_000), None, 1_000 * MS, &mut tx)
            .expect("t");
        assert!(!ing.on_idle(1_050 * MS, &mut tx).expect("idle"), "not due");
        assert!(
            ing.on_idle(1_100 * MS, &mut tx).expect("idle"),
            "due after 100 ms"
        );
        assert!(!ing.on_idle(1_150 * MS, &mut tx).expect("idle"));
        assert!(ing.on_idle(1_200 * MS, &mut tx).expect("idle"));
        // The sender's own heartbeat is forwarded as an empty frame at its stamp.
        let hb = dg(
            &DatagramHeader::new(LIDAR, 1, 8_000, FrameKind::Enu).with_flags(DG_FLAG_HEARTBEAT),
            &[],
        );
        ing.on_datagram(&hb, None, 1_250 * MS, &mut tx).expect("t");
        let eos = dg(
            &DatagramHeader::new(LIDAR, 2, 9_000, FrameKind::Enu).with_flags(DG_FLAG_END_OF_STREAM),
            &[Detection::at(3.0, 3.0)],
        );
        ing.on_datagram(&eos, None, 1_300 * MS, &mut tx).expect("t");
        assert!(
            !ing.on_idle(5_000 * MS, &mut tx).expect("idle"),
            "none after end-of-stream"
        );
        let frames = drain(&mut rx);
        let v: Vec<(i64, usize, bool)> = frames
            .iter()
            .map(|f| {
                (
                    f.header.stamp_ns,
                    f.detections().len(),
                    f.is_end_of_stream(),
                )
            })
            .collect();
        assert_eq!(
            v,
            [
                (7_000, 1, false),
                (7_000, 0, false),
                (7_000, 0, false),
                (8_000, 0, false),
                (9_000, 1, true)
            ]
        );
        let s = *ing.stats();
        assert_eq!(
            (s.heartbeats_sent, s.heartbeats_received, s.end_of_stream),
            (2, 1, 1)
        );
        // A new stream after the end: no gap against the old one.
        ing.on_datagram(&enu(0, 20_000), None, 2_000 * MS, &mut tx)
            .expect("t");
        assert_eq!((ing.stats().gaps, ing.stats().sender_restarts), (0, 0));
    }

    #[test]
    fn body_and_wgs84_frames_are_converted_and_need_the_origin_for_wgs84() {
        let (mut tx, mut rx) = channel_pair("lidar", 64);
        let mut ing = Ingest::new(cfg(FrameKind::Body));
        let h = DatagramHeader::new(LIDAR, 0, 1, FrameKind::Body).with_pose(PlatformPose::Enu {
            east_m: 10.0,
            north_m: 0.0,
            yaw_rad: core::f64::consts::PI,
        });
        ing.on_datagram(&dg(&h, &[Detection::at(2.0, 0.0)]), None, 0, &mut tx)
            .expect("t");
        let hw = DatagramHeader::new(LIDAR, 1, 2, FrameKind::Body).with_pose(PlatformPose::Wgs84 {
            lat_deg: 42.0,
            lon_deg: -83.0,
            heading_deg: 0.0,
        });
        let o = ing
            .on_datagram(&dg(&hw, &[Detection::at(2.0, 0.0)]), None, 0, &mut tx)
            .expect("t");
        assert!(matches!(o, Outcome::Dropped(Fault::NoOrigin(_))), "{o:?}");
        let f = drain(&mut rx);
        assert_eq!(f.len(), 1);
        let d = f[0].detections()[0];
        assert!((d.x_m - 8.0).abs() < 1e-12 && d.y_m.abs() < 1e-12, "{d:?}");
    }

    #[test]
    fn serve_forwards_datagrams_from_a_socket_until_end_of_stream() {
        let rx_sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let to = rx_sock.local_addr().expect("addr");
        let tx_sock = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let (mut tx, mut rx) = channel_pair("lidar", 256);
        let mut ing = Ingest::new(IngestConfig {
            once: true,
            ..cfg(FrameKind::Enu)
        });
        for seq in 0..20u64 {
            tx_sock
                .send_to(&enu(seq, seq as i64 * 100), to)
                .expect("send");
        }
        // An oversized datagram is refused, not truncated into a valid one.
        tx_sock
            .send_to(&vec![0u8; MAX_DATAGRAM_LEN + 100], to)
            .expect("send");
        let eos = dg(
            &DatagramHeader::new(LIDAR, 20, 2_000, FrameKind::Enu)
                .with_flags(DG_FLAG_END_OF_STREAM),
            &[],
        );
        tx_sock.send_to(&eos, to).expect("send");
        let end = serve(&rx_sock, &mut ing, &mut tx, &|| false).expect("serve");
        assert_eq!(end, ServeEnd::EndOfStream);
        assert_eq!(ing.stats().dropped_for("oversized"), 1);
        let frames = drain(&mut rx);
        assert_eq!(frames.len(), 21);
        assert!(frames[20].is_end_of_stream());
    }
}
