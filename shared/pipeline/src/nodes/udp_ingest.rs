//! The `udp-ingest` process: a live sensor's driver that receives its detection datagrams
//! (`docs/datagram-format.md`) on `--listen ADDR` and publishes them, validated and converted to
//! the site ENU frame, as `DetectionFrame`s on `roadfuse/<site>/sensors/<sensor>/detections`
//! ([`crate::udp::ingest`]). Bad datagrams are dropped and counted per reason, lost ones counted
//! from the sequence gaps, and heartbeats published when the sender is silent for one nominal
//! period (`--rate-hz`). SIGTERM stops it cleanly (an end-of-stream frame ends the open stream);
//! with `--once` it exits after forwarding the sender's end-of-stream, once the tracker has read
//! it.
//!
//! The frame the sensor sends in, the site origin and the nominal rate are the sensor's
//! declaration in sensors.toml (`frame`, `[site]`, `rate_hz`); `--frame`, `--origin` and
//! `--rate-hz` override them.
//!
//! The socket's receive buffer is raised (`--recv-buffer-bytes`, default 4 MiB, capped by the
//! kernel's `net.core.rmem_max`): in replay timing the tracker may read slower than a sender
//! bursts, and UDP has no back-pressure; the buffer holds the difference.

use std::io::Write;
use std::net::{SocketAddr, UdpSocket};

use crate::driver::linger;
use crate::process::ProcessArgs;
use crate::udp::ingest::{Ingest, IngestConfig, ServeEnd, serve};
use anyhow::{Context, Result, bail};
use roadfuse_data::geodesy::Geodetic;
use roadfuse_fusion::config::CoordinateFrame;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::DetectionSink;
use roadfuse_wire::datagram::FrameKind;

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// UDP address to receive datagrams on, e.g. `0.0.0.0:47000` (port 0: any free port; the
    /// bound address is printed). Default: the `--listen` of the sensor's `[sensor.driver]
    /// args` in sensors.toml (so a service unit needs only `--sensor`).
    #[arg(long)]
    pub listen: Option<SocketAddr>,
    /// Sensor name in sensors.toml: datagrams must carry its id.
    #[arg(long)]
    pub sensor: String,
    /// The frame the sensor sends: enu (site ENU), wgs84, or body (a moving platform's body
    /// frame, the pose in each datagram). Default: the sensor's `frame` in sensors.toml.
    #[arg(long, value_parser = parse_frame)]
    pub frame: Option<FrameKind>,
    /// The site origin `LAT,LON,ALT` (degrees, degrees, metres above the ellipsoid): needed for
    /// WGS84 detections or poses. Default: the `[site]` table of sensors.toml.
    #[arg(long, value_parser = parse_origin)]
    pub origin: Option<Geodetic>,
    /// The sensor's nominal rate, Hz: a heartbeat is published after one period without a
    /// datagram. Default: the sensor's `rate_hz`.
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Receive buffer requested for the socket, bytes.
    #[arg(long, default_value_t = 4 * 1024 * 1024)]
    pub recv_buffer_bytes: usize,
    /// The tracker runs in replay timing: wait for it under back-pressure instead of giving up
    /// on a slow reader after the live send timeout.
    #[arg(long)]
    pub replay: bool,
    /// Exit after forwarding the sender's first end-of-stream datagram.
    #[arg(long)]
    pub once: bool,
    /// Accept datagrams only from this source address (repeatable; default: any). Others are
    /// dropped before decoding and counted (`source`).
    #[arg(long, value_name = "IP")]
    pub allow_from: Vec<std::net::IpAddr>,
    /// How long to wait for the tracker to subscribe before receiving, ms (datagrams that
    /// arrive meanwhile wait in the socket buffer); afterwards frames are published whether or
    /// not a reader is there.
    #[arg(long, default_value_t = 20_000)]
    pub wait_subscriber_ms: u64,
    /// Shortest interval between two log lines of one drop reason, s.
    #[arg(long, default_value_t = 10.0)]
    pub log_interval_s: f64,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

fn parse_frame(s: &str) -> Result<FrameKind, String> {
    FrameKind::parse(s).ok_or_else(|| format!("{s:?} is not one of enu, wgs84, body"))
}

/// `LAT,LON,ALT` → a geodetic origin, range-checked.
pub fn parse_origin(s: &str) -> Result<Geodetic, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [lat, lon, alt] = parts.as_slice() else {
        return Err(format!("{s:?}: expected LAT,LON,ALT"));
    };
    let num = |what: &str, v: &str| {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{s:?}: {what} {v:?} is not a finite number"))
    };
    let (lat_deg, lon_deg, alt_m) = (num("LAT", lat)?, num("LON", lon)?, num("ALT", alt)?);
    if lat_deg.abs() > 90.0 || lon_deg.abs() > 180.0 {
        return Err(format!(
            "{s:?}: LAT must be in [-90, 90] and LON in [-180, 180]"
        ));
    }
    Ok(Geodetic {
        lat_deg,
        lon_deg,
        alt_m,
    })
}

/// The `--listen ADDR` of the sensor's declared driver arguments.
fn declared_listen(sensor: &roadfuse_fusion::config::SensorSpec) -> Result<SocketAddr> {
    let driver = sensor.driver();
    let Some(value) = driver.as_ref().and_then(|d| d.arg_value("--listen")) else {
        bail!(
            "sensor {:?}: no --listen, and its [sensor.driver] args in sensors.toml name none",
            sensor.name
        );
    };
    value.parse().with_context(|| {
        format!(
            "sensor {:?}: [sensor.driver] args: --listen {value:?} is not an address",
            sensor.name
        )
    })
}

/// Runs the process with `args` until a termination request (or, with `--once`, the sender's
/// end-of-stream).
pub fn run(args: &Args) -> Result<()> {
    if let Some(hz) = args.rate_hz
        && !(hz.is_finite() && hz > 0.0)
    {
        bail!("--rate-hz {hz}: must be finite and > 0");
    }
    if !(args.log_interval_s.is_finite() && args.log_interval_s >= 0.0) {
        bail!(
            "--log-interval-s {}: must be finite and >= 0",
            args.log_interval_s
        );
    }
    let started = args.process.start("udp-ingest")?;
    let sensor = started.sensor(&args.sensor)?;
    // The sensor's declaration, with the command line's overrides.
    let frame = args.frame.unwrap_or(match sensor.frame {
        CoordinateFrame::Enu => FrameKind::Enu,
        CoordinateFrame::Wgs84 => FrameKind::Wgs84,
        CoordinateFrame::Body => FrameKind::Body,
    });
    let origin = args.origin.or_else(|| {
        started.config.sensors.site.map(|o| Geodetic {
            lat_deg: o.origin_lat_deg,
            lon_deg: o.origin_lon_deg,
            alt_m: o.origin_alt_m,
        })
    });
    let rate_hz = args.rate_hz.unwrap_or(sensor.rate_hz);
    let listen = match args.listen {
        Some(a) => a,
        None => declared_listen(&sensor)?,
    };
    if frame == FrameKind::Wgs84 && origin.is_none() {
        bail!(
            "sensor {:?} sends WGS84: the site origin is needed ([site] in sensors.toml, or --origin LAT,LON,ALT)",
            sensor.name
        );
    }
    let socket = UdpSocket::bind(listen).with_context(|| format!("binding {listen}"))?;
    let local = socket.local_addr().context("the bound address")?;
    match crate::udp::set_receive_buffer(&socket, args.recv_buffer_bytes) {
        Ok(granted) => tracing::info!(
            requested = args.recv_buffer_bytes,
            granted,
            "udp-ingest: socket receive buffer"
        ),
        Err(e) => tracing::warn!("udp-ingest: receive buffer not raised: {e}"),
    }
    let (node, mut publisher, _policy) = started.open_publisher(&sensor, !args.replay)?;
    let notifier = std::cell::RefCell::new(
        roadfuse_runtime::sdnotify::Notifier::from_env().context("systemd notification socket")?,
    );
    let stop = || {
        notifier.borrow_mut().tick(monotonic_ns());
        node.termination_requested()
    };
    if !publisher.wait_for_subscriber(args.wait_subscriber_ms, &stop) {
        tracing::warn!(
            "udp-ingest: no reader within {} ms; publishing anyway",
            args.wait_subscriber_ms
        );
    }
    if let Err(e) = notifier.borrow_mut().ready() {
        tracing::warn!("systemd readiness not sent: {e}");
    }
    tracing::info!(%local, sensor = %sensor.name, id = sensor.id, frame = frame.name(), origin = ?origin, rate_hz, replay = args.replay, "udp-ingest configuration");
    // The line tests and operators wait for: bound, publisher open, reader connected (or
    // waited for).
    println!(
        "udp-ingest: listening on {local} for sensor {} (id {}), frame {}",
        sensor.name,
        sensor.id,
        frame.name()
    );
    let _ = std::io::stdout().flush();
    let mut ingest = Ingest::new(IngestConfig {
        sensor_id: sensor.id,
        sensor_name: sensor.name.clone(),
        frame,
        origin,
        heartbeat_after_ns: (1e9 / rate_hz).max(1.0) as i64,
        log_interval_ns: (args.log_interval_s * 1e9) as i64,
        once: args.once,
        allow_from: args.allow_from.clone(),
    });
    let end = serve(&socket, &mut ingest, &mut publisher, &stop);
    let end = match end {
        Ok(ServeEnd::Stopped) => ingest
            .finish(monotonic_ns(), &mut publisher)
            .map(|_| ServeEnd::Stopped),
        other => other,
    };
    if let Ok(ServeEnd::EndOfStream) = end {
        linger(&publisher, 60_000, &stop);
    }
    let _ = notifier.borrow_mut().stopping();
    let stats = *ingest.stats();
    tracing::info!(
        ?stats,
        undelivered = publisher.undelivered(),
        "udp-ingest done"
    );
    println!("{stats}");
    end.with_context(|| format!("publishing {}", sensor.name))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origins_are_parsed_and_checked() {
        let g = parse_origin("42.3, -83.7, 250").expect("valid");
        assert_eq!((g.lat_deg, g.lon_deg, g.alt_m), (42.3, -83.7, 250.0));
        for bad in [
            "42.3,-83.7",
            "91,0,0",
            "0,181,0",
            "a,0,0",
            "0,0,inf",
            "1,2,3,4",
        ] {
            assert!(parse_origin(bad).is_err(), "{bad}");
        }
    }
}
