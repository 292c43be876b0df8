//! What every roadfuse process binary shares: the iceoryx2 options (config file, prefix, root,
//! site) and the private, checked deployment they open ([`IpcArgs::node`]), the real-time
//! options (`<config-dir>/runtime.toml`, `--wait`), logging set-up, and the
//! resolved-configuration log line.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use roadfuse_fusion::config::{SensorSpec, SensorsFile};
use roadfuse_runtime::rt::{self, Realtime, RuntimeFile};
use roadfuse_runtime::secure::{self, Deployment};
use roadfuse_runtime::transport::{
    Ipc, IpcDetectionPublisher, SendPolicy, WaitMode, ipc_config, ipc_default_config,
};

use crate::driver::{FrameSource, PublishOptions, PublishStats, linger, publish_from};

/// iceoryx2 options of a process.
#[derive(clap::Args, Debug, Clone)]
pub struct IpcArgs {
    /// The iceoryx2 configuration file every process loads (default:
    /// `<config-dir>/iceoryx2.toml`, iceoryx2's defaults when the folder has none); unknown keys
    /// are refused.
    #[arg(long)]
    pub iceoryx2_config: Option<PathBuf>,
    /// Prefix of this deployment's iceoryx2 files (default: the random one stored in
    /// `<root>/prefix`, created on first use).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
    /// Root folder of this deployment's iceoryx2 files, created 0700 and checked (default:
    /// $RUNTIME_DIRECTORY, else $XDG_RUNTIME_DIR/roadfuse, else <temp>/roadfuse-<uid>).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// Site name: the service-name segment `roadfuse/<site>/...`.
    #[arg(long, default_value = "site")]
    pub site: String,
}

impl IpcArgs {
    /// The iceoryx2 configuration file: `--iceoryx2-config`, else `<config_dir>/iceoryx2.toml`.
    pub fn config_path(&self, config_dir: &Path) -> PathBuf {
        self.iceoryx2_config
            .clone()
            .unwrap_or_else(|| config_dir.join("iceoryx2.toml"))
    }

    /// The node `name` of this process, in its private deployment: the root folder is
    /// resolved, created 0700 and checked, the prefix read from it (or given), the
    /// configuration file checked for unknown keys, the prefix's shared memory checked for
    /// tampering, and node creation bounded ([`roadfuse_runtime::transport::open_node`]).
    pub fn node(&self, config_dir: &Path, name: &str) -> Result<Ipc> {
        let path = self.config_path(config_dir);
        let dep = Deployment::prepare(
            self.iceoryx2_root.as_deref(),
            self.iceoryx2_prefix.as_deref(),
        )
        .with_context(|| format!("{name}: preparing the iceoryx2 deployment"))?;
        if let Some(mode) = dep.root.tightened_from {
            tracing::warn!(root = %dep.root.path.display(), "iceoryx2 root was mode {mode:04o} (readable by others); now 0700");
        }
        let (prefix, root) = (Some(dep.prefix.as_str()), Some(dep.root.path.as_path()));
        let cfg = if self.iceoryx2_config.is_none() && !path.exists() {
            tracing::info!(dir = %config_dir.display(), "no iceoryx2.toml: iceoryx2 defaults");
            ipc_default_config(prefix, root)?
        } else {
            ipc_config(&path, prefix, root)
                .with_context(|| format!("loading {}", path.display()))?
        };
        let ipc = roadfuse_runtime::transport::open_node(
            &cfg,
            name,
            &self.site,
            secure::NODE_CREATION_BOUND,
        )
        .with_context(|| format!("creating iceoryx2 node {name}"))?;
        tracing::info!(root = %dep.root.path.display(), prefix = %dep.prefix, config = %path.display(), "{name}: iceoryx2 node created");
        Ok(ipc)
    }
}

/// Real-time options of a process: `<config-dir>/runtime.toml` plus command-line overrides.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RtArgs {
    /// How to wait for input: poll (busy-poll) or event (block on the iceoryx2 wake event);
    /// overrides runtime.toml.
    #[arg(long, value_parser = parse_wait)]
    pub wait: Option<WaitMode>,
}

fn parse_wait(s: &str) -> Result<WaitMode, String> {
    WaitMode::parse(s).ok_or_else(|| format!("{s:?} is not one of {}", WaitMode::NAMES))
}

impl RtArgs {
    /// Reads `<config_dir>/runtime.toml` (absent: the defaults), resolves the options of `role`,
    /// applies `--wait`, and applies pinning and SCHED_FIFO to the calling thread. Call it first
    /// thing in a process. A refused option is an error, never a silent fallback.
    pub fn apply(&self, config_dir: &std::path::Path, role: &str) -> Result<Realtime> {
        let file = RuntimeFile::load(config_dir)?.unwrap_or_else(|| {
            tracing::info!(dir = %config_dir.display(), "no runtime.toml: real-time defaults");
            RuntimeFile::default()
        });
        let mut rt = file.resolve(role);
        if let Some(w) = self.wait {
            rt.wait = w;
        }
        rt::apply(role, &rt)?;
        let (policy, prio) = rt::current_scheduler();
        tracing::info!(%rt, policy, prio, cpus = ?rt::available_cpus().unwrap_or_default(), "{role}: real-time options applied");
        Ok(rt)
    }
}

/// What a measuring process's latency histograms record and keep (tracker, probe).
#[derive(clap::Args, Debug, Clone, Default)]
pub struct MeasureArgs {
    /// Also keep up to this many raw samples per latency metric and write them (`.samples`).
    #[arg(long, default_value_t = 0)]
    pub keep_samples: usize,
    /// Record latency only for frames and steps stamped at or after this sample time, ns (a
    /// benchmark's warm-up).
    #[arg(long)]
    pub record_from_ns: Option<i64>,
}

impl MeasureArgs {
    /// The first sample time recorded (`i64::MIN`: everything).
    pub fn record_from(&self) -> i64 {
        self.record_from_ns.unwrap_or(i64::MIN)
    }
}

/// How a driver paces its frames (shared by every driver process).
#[derive(clap::Args, Debug, Clone)]
pub struct PaceArgs {
    /// Pace frames by their stamps at this multiple of real time (default: replay, as fast as
    /// the tracker takes them).
    #[arg(long)]
    pub realtime: Option<f64>,
    /// Extra delay of every frame in real time, ms (fault injection).
    #[arg(long, default_value_t = 0.0)]
    pub extra_delay_ms: f64,
    /// Real time: CLOCK_MONOTONIC ns at which sample time `--anchor-stamp-ns` is due (the
    /// orchestrator gives every driver of a run the same anchor).
    #[arg(long, requires = "anchor_stamp_ns")]
    pub anchor_mono_ns: Option<i64>,
    /// Real time: the sample time, ns, that is due at `--anchor-mono-ns`.
    #[arg(long, requires = "anchor_mono_ns")]
    pub anchor_stamp_ns: Option<i64>,
}

impl PaceArgs {
    /// The publish options these flags describe.
    pub fn publish_options(&self) -> PublishOptions {
        PublishOptions {
            realtime_speed: self.realtime,
            extra_delay_ns: (self.extra_delay_ms * 1e6) as i64,
            anchor: self.anchor_mono_ns.zip(self.anchor_stamp_ns),
            ..PublishOptions::default()
        }
    }
}

/// Logs to stderr at `RUST_LOG` (default info), without colours (the orchestrator keeps these
/// lines in log files).
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(false)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The sensor named `name` in `<config_dir>/sensors.toml`.
pub fn find_sensor(config_dir: &std::path::Path, name: &str) -> Result<SensorSpec> {
    let path = config_dir.join("sensors.toml");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let sensors = SensorsFile::from_toml(&text, &path.display().to_string())?;
    sensors
        .sensor
        .into_iter()
        .find(|s| s.name == name)
        .with_context(|| format!("no sensor {name:?} in {}", path.display()))
}

/// A driver's node (`<role>-<sensor>`) and detection publisher, with the send policy of `role`
/// from `<config_dir>/runtime.toml` (`live`: the real-time default timeout).
pub fn open_publisher(
    ipc: &IpcArgs,
    config_dir: &Path,
    role: &str,
    sensor: &SensorSpec,
    live: bool,
) -> Result<(Ipc, IpcDetectionPublisher, SendPolicy)> {
    let rt = RuntimeFile::load(config_dir)?
        .unwrap_or_default()
        .resolve(role);
    let policy = SendPolicy::resolve(rt.send_timeout_ms, live);
    let node = ipc.node(config_dir, &format!("{role}-{}", sensor.name))?;
    let publisher = node.detection_publisher_with(&sensor.name, policy)?;
    tracing::info!(
        service = publisher.service_name(),
        send_timeout_ms = policy.send_timeout.as_millis() as u64,
        "{role}: publishing"
    );
    Ok((node, publisher, policy))
}

/// A driver's last line: frames and detections published, and what the transport could not
/// deliver (tests and `roadfuse run` read the `published N frames` start).
pub fn print_published(stats: &PublishStats, policy: &SendPolicy) {
    println!(
        "published {} frames ({} detections); undelivered {} (frame × reader, {} stuck-reader episodes, send timeout {} ms), reached no reader {}",
        stats.frames,
        stats.detections,
        stats.undelivered,
        stats.given_up,
        policy.send_timeout.as_millis(),
        stats.reached_none,
    );
}

/// A driver process's life after conversion: create its node (`<role>-<sensor>`) and publisher
/// (its send timeout from `<config_dir>/runtime.toml`, else the default of replay or real
/// time), publish the frames, stay until the tracker has read the stream, print what was
/// published and what readers did not take.
pub fn serve_frames(
    ipc: &IpcArgs,
    config_dir: &Path,
    role: &str,
    sensor: &SensorSpec,
    frames: &mut dyn FrameSource,
    opts: &PublishOptions,
) -> Result<PublishStats> {
    let (node, mut publisher, policy) =
        open_publisher(ipc, config_dir, role, sensor, opts.realtime_speed.is_some())?;
    // Under systemd (`Type=notify`): READY=1 once the publisher exists, WATCHDOG=1 from every
    // loop of the driver (they all poll `stop`), STOPPING=1 at the end.
    let notifier = std::cell::RefCell::new(
        roadfuse_runtime::sdnotify::Notifier::from_env().context("systemd notification socket")?,
    );
    if let Err(e) = notifier.borrow_mut().ready() {
        tracing::warn!("systemd readiness not sent: {e}");
    }
    let stop = || {
        notifier
            .borrow_mut()
            .tick(roadfuse_runtime::clock::monotonic_ns());
        node.termination_requested()
    };
    let result = publish_from(sensor.id, frames, &mut publisher, opts, &stop);
    if result.is_ok() {
        linger(&publisher, 60_000, &stop);
    }
    let _ = notifier.borrow_mut().stopping();
    let stats = result.with_context(|| format!("publishing {}", sensor.name))?;
    tracing::info!(?stats, "{role} done");
    print_published(&stats, &policy);
    Ok(stats)
}
