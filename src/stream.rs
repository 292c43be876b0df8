//! `roadfuse stream`: sends one sensor's recording of a dataset run as detection datagrams
//! (`docs/datagram-format.md`) to a UDP address, where `roadfuse udp-ingest` publishes them to
//! the tracker: the live path, end to end, on one machine. This file holds the options and the
//! printing; the work is `roadfuse_pipeline::udp::stream`.

use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::{Context, Result, bail};
use roadfuse_data::geodesy::Geodetic;
use roadfuse_data::manifest::Manifest;
use roadfuse_data::transform::RadarCalibration;
use roadfuse_experiment::dataset::{find_calibration, read_calibration};
use roadfuse_pipeline::udp::stream::{StreamOptions, recording_frames, stream as send};
use roadfuse_wire::datagram::FrameKind;

/// `roadfuse stream` options.
#[derive(clap::Args, Debug, Clone)]
pub struct StreamArgs {
    /// Dataset folder (docs/dataset-format.md).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Run name.
    #[arg(long)]
    pub run: String,
    /// Sensor name in sensors.toml: its id goes in every datagram, its kind chooses the
    /// recording (radar or the CV LiDAR).
    #[arg(long)]
    pub sensor: String,
    /// Where to send, `HOST:PORT` (a `udp-ingest --listen` address).
    #[arg(long)]
    pub to: String,
    /// Pace datagrams by their stamps: `--realtime` alone is 1× real time, `--realtime=4` four
    /// times faster. Without it: as fast as is safe on loopback (`--gap-us` apart).
    #[arg(long, num_args = 0..=1, default_missing_value = "1.0")]
    pub realtime: Option<f64>,
    /// Frame of the datagrams: enu (bit for bit the file driver's detections) or wgs84
    /// (through the dataset's site origin).
    #[arg(long, default_value = "enu")]
    pub frame: String,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else the simulator's
    /// `truth/calibration.toml`, else none), as `roadfuse run` uses it.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Without `--realtime`: gap between two datagrams, µs.
    #[arg(long, default_value_t = 200)]
    pub gap_us: u64,
    /// Real time: CLOCK_MONOTONIC ns at which sample time `--anchor-stamp-ns` is due (the
    /// drivers' shared anchor).
    #[arg(long, requires = "anchor_stamp_ns")]
    pub anchor_mono_ns: Option<i64>,
    /// Real time: the sample time, ns, due at `--anchor-mono-ns`.
    #[arg(long, requires = "anchor_mono_ns")]
    pub anchor_stamp_ns: Option<i64>,
}

fn destination(to: &str) -> Result<SocketAddr> {
    to.to_socket_addrs()
        .with_context(|| format!("--to {to:?}: expected HOST:PORT"))?
        .next()
        .with_context(|| format!("--to {to:?}: no address"))
}

/// Runs `roadfuse stream`.
pub fn stream(config_dir: &Path, args: &StreamArgs) -> Result<()> {
    let Some(frame) = FrameKind::parse(&args.frame) else {
        bail!("--frame {:?}: expected enu or wgs84", args.frame);
    };
    if let Some(s) = args.realtime
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--realtime {s}: the speed factor must be finite and > 0");
    }
    let set = crate::load(config_dir)?;
    let sensor = set.sensor(&args.sensor)?.clone();
    let radar =
        sensor.group == "radar" || sensor.driver().is_some_and(|d| d.command == "radar-driver");
    let theta = match (
        radar,
        find_calibration(&args.dataset, args.calibration.as_deref()),
    ) {
        (true, Some(p)) => {
            read_calibration(&p).with_context(|| format!("calibration {}", p.display()))?
        }
        _ => RadarCalibration::default(),
    };
    let frames = recording_frames(&args.dataset, &args.run, &sensor, theta)?;
    let origin = match frame {
        FrameKind::Wgs84 => {
            let m = Manifest::load(&args.dataset)
                .with_context(|| format!("loading {}", args.dataset.display()))?;
            Some(Geodetic {
                lat_deg: m.site.origin_lat_deg,
                lon_deg: m.site.origin_lon_deg,
                alt_m: m.site.origin_alt_m,
            })
        }
        _ => None,
    };
    let to = destination(&args.to)?;
    let bind: SocketAddr = if to.is_ipv4() {
        "0.0.0.0:0".parse()?
    } else {
        "[::]:0".parse()?
    };
    let socket = UdpSocket::bind(bind).context("binding the sending socket")?;
    let opts = StreamOptions {
        frame,
        origin,
        realtime_speed: args.realtime,
        anchor: args.anchor_mono_ns.zip(args.anchor_stamp_ns),
        gap_ns: i64::try_from(args.gap_us.saturating_mul(1_000)).unwrap_or(i64::MAX),
    };
    tracing::info!(dataset = %args.dataset.display(), run = %args.run, sensor = %sensor.name, id = sensor.id, %to, frame = frame.name(), frames = frames.len(), realtime = ?args.realtime, "stream configuration");
    let stop = crate::experiment::stop_flag();
    let stats = send(sensor.id, &frames, &socket, to, &opts, &|| {
        stop.load(Ordering::Relaxed)
    })?;
    println!(
        "streamed {} datagrams ({} detections) of {} to {to}, frame {}; {} send errors{}",
        stats.datagrams,
        stats.detections,
        sensor.name,
        frame.name(),
        stats.send_errors,
        if stats.interrupted {
            " (interrupted)"
        } else {
            ""
        }
    );
    Ok(())
}
