//! UDP loopback between two processes: the compact little-endian datagram layout of a
//! [`DetectionFrame`] (the header and the `count` used detections, [`encode`] / [`decode`]),
//! one side's socket and buffers ([`UdpEnd`]), the measuring side and the peer's answer loop.

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, ensure};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::WaitMode;
use roadfuse_wire::{Detection, DetectionFrame, FrameHeader, MAX_DETECTIONS, SCHEMA_VERSION};

use super::frames::{check_echo, fill_ping};
use super::harness::{Ctx, EchoTimes, Pinger, Sample, Spin, timed_out};
use super::{ECHO_SENSOR_ID, PeerOptions, Transport};

/// UDP layout: header bytes (schema_version u32, sensor_id u16, flags u16, sequence u64,
/// stamp_ns i64, publish_mono_ns i64, count u32; little-endian, no padding).
pub const UDP_HEADER_BYTES: usize = 36;
/// UDP layout: bytes per detection (7 × f64, confidence f32, object_id u32; little-endian).
pub const UDP_DETECTION_BYTES: usize = 64;
/// UDP layout: the largest datagram (a full frame).
pub const UDP_MAX_BYTES: usize = UDP_HEADER_BYTES + UDP_DETECTION_BYTES * MAX_DETECTIONS;
/// The first datagram of a UDP peer, telling the measuring side its address.
const UDP_HELLO: &[u8] = b"roadfuse bench-peer hello";

/// Serialises the header and the `count` used detections of `f` into `buf` (the layout of
/// [`UDP_HEADER_BYTES`] and [`UDP_DETECTION_BYTES`]); returns the datagram length.
pub fn encode(f: &DetectionFrame, buf: &mut [u8; UDP_MAX_BYTES]) -> usize {
    let mut pos = 0;
    let mut put = |bytes: &[u8]| {
        buf[pos..pos + bytes.len()].copy_from_slice(bytes);
        pos += bytes.len();
    };
    let h = &f.header;
    put(&h.schema_version.to_le_bytes());
    put(&h.sensor_id.to_le_bytes());
    put(&h.flags.to_le_bytes());
    put(&h.sequence.to_le_bytes());
    put(&h.stamp_ns.to_le_bytes());
    put(&h.publish_mono_ns.to_le_bytes());
    let dets = f.detections();
    put(&(dets.len() as u32).to_le_bytes());
    for d in dets {
        for v in [
            d.x_m,
            d.y_m,
            d.speed_mps,
            d.heading_rad,
            d.cov_xx_m2,
            d.cov_xy_m2,
            d.cov_yy_m2,
        ] {
            put(&v.to_le_bytes());
        }
        put(&d.confidence.to_le_bytes());
        put(&d.object_id.to_le_bytes());
    }
    pos
}

/// Reads fixed-size little-endian fields from a datagram.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N]> {
        let s = self
            .bytes
            .get(self.pos..self.pos + N)
            .ok_or_else(|| anyhow!("datagram of {} bytes is truncated", self.bytes.len()))?;
        self.pos += N;
        let mut a = [0; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn i64(&mut self) -> Result<i64> {
        Ok(i64::from_le_bytes(self.take()?))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_le_bytes(self.take()?))
    }
}

/// Decodes a datagram of [`encode`]'s layout into `f` (header and the first `count`
/// detections; the rest of `f` is left as it was). Refuses a wrong schema version, a count over
/// [`MAX_DETECTIONS`] and a length that does not match the count.
pub fn decode(bytes: &[u8], f: &mut DetectionFrame) -> Result<()> {
    let mut r = Reader { bytes, pos: 0 };
    let schema_version = r.u32()?;
    ensure!(
        schema_version == SCHEMA_VERSION,
        "datagram schema version {schema_version}, expected {SCHEMA_VERSION}"
    );
    let sensor_id = r.u16()?;
    let flags = r.u16()?;
    let sequence = r.u64()?;
    let stamp_ns = r.i64()?;
    let publish_mono_ns = r.i64()?;
    let count = r.u32()?;
    ensure!(
        count as usize <= MAX_DETECTIONS,
        "datagram count {count} over the capacity {MAX_DETECTIONS}"
    );
    let expected = UDP_HEADER_BYTES + count as usize * UDP_DETECTION_BYTES;
    ensure!(
        bytes.len() == expected,
        "datagram of {} bytes, expected {expected} for {count} detections",
        bytes.len()
    );
    for d in f.detections.iter_mut().take(count as usize) {
        *d = Detection {
            x_m: r.f64()?,
            y_m: r.f64()?,
            speed_mps: r.f64()?,
            heading_rad: r.f64()?,
            cov_xx_m2: r.f64()?,
            cov_xy_m2: r.f64()?,
            cov_yy_m2: r.f64()?,
            confidence: r.f32()?,
            object_id: r.u32()?,
        };
    }
    f.header = FrameHeader {
        schema_version,
        sensor_id,
        flags,
        sequence,
        stamp_ns,
        publish_mono_ns,
        count,
        reserved: 0,
    };
    Ok(())
}

/// One side of the UDP path: a connected loopback socket and its buffers.
struct UdpEnd {
    socket: UdpSocket,
    frame: Box<DetectionFrame>,
    buf: Box<[u8; UDP_MAX_BYTES]>,
    /// One byte more than the largest datagram, so that an oversized one shows as such.
    rbuf: Box<[u8; UDP_MAX_BYTES + 1]>,
    wait: WaitMode,
    timeout_ms: u64,
}

impl UdpEnd {
    fn new(socket: UdpSocket, wait: WaitMode, timeout_ms: u64) -> Result<Self> {
        match wait {
            WaitMode::Poll => socket.set_nonblocking(true),
            WaitMode::Event => socket
                .set_nonblocking(false)
                .and_then(|()| socket.set_read_timeout(Some(Duration::from_millis(timeout_ms)))),
        }
        .context("setting up the UDP socket")?;
        Ok(Self {
            socket,
            frame: DetectionFrame::boxed(0, 0, 0),
            buf: Box::new([0; UDP_MAX_BYTES]),
            rbuf: Box::new([0; UDP_MAX_BYTES + 1]),
            wait,
            timeout_ms,
        })
    }

    /// Stamps `self.frame`, encodes it and sends it.
    fn send_frame(&mut self) -> Result<()> {
        self.frame.header.publish_mono_ns = monotonic_ns();
        let len = encode(&self.frame, &mut self.buf);
        let sent = self
            .socket
            .send(&self.buf[..len])
            .context("sending a UDP datagram")?;
        ensure!(sent == len, "sent {sent} of {len} bytes");
        Ok(())
    }

    /// Receives the next datagram into `self.frame`; returns the receive time (after decoding).
    fn recv_frame(&mut self, deadline_ns: i64) -> Result<i64> {
        let mut spin = Spin { n: 0 };
        loop {
            match self.socket.recv(&mut self.rbuf[..]) {
                Ok(len) => {
                    decode(&self.rbuf[..len], &mut self.frame)?;
                    return Ok(monotonic_ns());
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    let expired = match self.wait {
                        WaitMode::Poll => spin.expired(deadline_ns),
                        WaitMode::Event => monotonic_ns() > deadline_ns,
                    };
                    if expired {
                        return Err(timed_out("the UDP socket", self.timeout_ms));
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e).context("receiving a UDP datagram"),
            }
        }
    }
}

struct UdpPinger {
    end: UdpEnd,
    n: usize,
}

impl Pinger for UdpPinger {
    fn ping(&mut self, seq: u64) -> Result<()> {
        let f = &mut self.end.frame;
        f.reset(0, 0, 0);
        fill_ping(f, seq, self.n);
        self.end.send_frame()
    }

    fn echo(&mut self, seq: u64, deadline_ns: i64) -> Result<EchoTimes> {
        let t = self.end.recv_frame(deadline_ns)?;
        check_echo(&self.end.frame, seq, self.n)?;
        Ok(EchoTimes {
            peer_recv_ns: self.end.frame.header.stamp_ns,
            recv_ns: t,
        })
    }
}

fn loopback() -> SocketAddr {
    SocketAddr::from((Ipv4Addr::LOCALHOST, 0))
}

pub(super) fn measure_udp(ctx: &Ctx, wait: WaitMode, frames: u64) -> Result<Vec<Sample>> {
    let socket = UdpSocket::bind(loopback()).context("binding a UDP socket on 127.0.0.1")?;
    let port = socket.local_addr().context("UDP socket address")?.port();
    let mut peer = ctx.spawn_peer(Transport::Udp, wait, ctx.warmup + frames, None, Some(port))?;
    let result =
        (|| {
            // The peer's first datagram tells its address.
            socket
                .set_read_timeout(Some(Duration::from_millis(10)))
                .context("setting up the UDP socket")?;
            let mut hello = [0u8; 64];
            let mut from = None;
            ctx.await_peer(&mut peer, "say hello over UDP", &mut || match socket
                .recv_from(&mut hello)
            {
                Ok((len, addr)) => {
                    ensure!(
                        hello.get(..len) == Some(UDP_HELLO),
                        "unexpected first datagram from {addr}"
                    );
                    from = Some(addr);
                    Ok(true)
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    Ok(false)
                }
                Err(e) => Err(e).context("receiving the peer's hello"),
            })?;
            let from = from.ok_or_else(|| anyhow!("no hello from the UDP peer"))?;
            socket
                .connect(from)
                .with_context(|| format!("connecting the UDP socket to {from}"))?;
            let mut p = UdpPinger {
                end: UdpEnd::new(socket, wait, ctx.timeout_ms)?,
                n: ctx.detections,
            };
            ctx.harness(&mut p, frames)
        })();
    peer.conclude(result, ctx.timeout())
}

pub(super) fn peer_udp(args: &PeerOptions) -> Result<()> {
    let port = args
        .udp_port
        .ok_or_else(|| anyhow!("--udp-port is required for --transport udp"))?;
    let socket = UdpSocket::bind(loopback()).context("binding a UDP socket on 127.0.0.1")?;
    socket
        .connect((Ipv4Addr::LOCALHOST, port))
        .with_context(|| format!("connecting to 127.0.0.1:{port} (--udp-port)"))?;
    socket.send(UDP_HELLO).context("sending the hello")?;
    let mut end = UdpEnd::new(socket, args.wait, args.timeout_ms)?;
    let timeout_ns = args.timeout_ms as i64 * 1_000_000;
    for _ in 0..args.frames {
        let t = end.recv_frame(monotonic_ns() + timeout_ns)?;
        // The echo is the ping with the peer's sensor id and receive time.
        end.frame.header.sensor_id = ECHO_SENSOR_ID;
        end.frame.header.stamp_ns = t;
        end.send_frame()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn udp_layout_round_trips_and_refuses_bad_datagrams() {
        let mut f = DetectionFrame::boxed(0, 0, 0);
        fill_ping(&mut f, 77, 5);
        f.header.stamp_ns = -12;
        f.header.publish_mono_ns = 99;
        let mut buf = Box::new([0u8; UDP_MAX_BYTES]);
        let len = encode(&f, &mut buf);
        assert_eq!(len, UDP_HEADER_BYTES + 5 * UDP_DETECTION_BYTES);
        let mut g = DetectionFrame::boxed(0, 0, 0);
        decode(&buf[..len], &mut g).expect("decodes");
        assert_eq!(g.header, f.header);
        assert_eq!(g.detections(), f.detections());
        assert!(decode(&buf[..len - 1], &mut g).is_err(), "short");
        assert!(decode(&buf[..10], &mut g).is_err(), "truncated header");
        let mut bad = buf.clone();
        bad[32..36].copy_from_slice(&(MAX_DETECTIONS as u32 + 1).to_le_bytes());
        assert!(decode(&bad[..len], &mut g).is_err(), "count over capacity");
        let mut bad = buf.clone();
        bad[0] = 9;
        assert!(decode(&bad[..len], &mut g).is_err(), "schema version");
        let full = {
            let mut f = DetectionFrame::boxed(0, 0, 0);
            fill_ping(&mut f, 1, MAX_DETECTIONS);
            encode(&f, &mut buf)
        };
        assert_eq!(full, UDP_MAX_BYTES);
    }
}
