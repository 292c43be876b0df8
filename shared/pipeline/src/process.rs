//! What every roadfuse process binary shares: [`ProcessArgs`] (the configuration folder, the
//! iceoryx2 options and the private, checked deployment they open ([`IpcArgs::node`]), the
//! real-time options of `runtime.toml` and `--wait`), [`ProcessArgs::start`], which loads the
//! one [`ConfigSet`] and applies the real-time options, the driver's publish life
//! ([`Started::serve_frames`]), logging set-up, and [`process_main`], the whole `main` of a
//! process binary.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use roadfuse_fusion::config::SensorSpec;
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::rt::{self, Realtime};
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
    /// Resolves the options of `role` from the configuration set (`runtime.toml`, else the
    /// defaults), applies `--wait`, and applies pinning and SCHED_FIFO to the calling thread.
    /// A refused option is an error, never a silent fallback.
    pub fn apply(&self, config: &ConfigSet, role: &str) -> Result<Realtime> {
        if config.runtime.is_none() {
            tracing::info!("no runtime.toml: real-time defaults");
        }
        let mut rt = config.realtime(role);
        if let Some(w) = self.wait {
            rt.wait = w;
        }
        rt::apply(role, &rt)?;
        let (policy, prio) = rt::current_scheduler();
        tracing::info!(%rt, policy, prio, cpus = ?rt::available_cpus().unwrap_or_default(), "{role}: real-time options applied");
        Ok(rt)
    }
}

/// What every roadfuse process takes: its configuration folder, iceoryx2 options and real-time
/// options. [`ProcessArgs::start`] is the first thing a process body does.
#[derive(clap::Args, Debug, Clone)]
pub struct ProcessArgs {
    /// Configuration folder: sensors.toml, tracker.toml, methods.toml, runtime.toml,
    /// iceoryx2.toml.
    #[arg(long, default_value = "config", env = "ROADFUSE_CONFIG_DIR")]
    pub config_dir: PathBuf,
    /// iceoryx2 options.
    #[command(flatten)]
    pub ipc: IpcArgs,
    /// Real-time options.
    #[command(flatten)]
    pub rt: RtArgs,
}

/// A process that has started: its configuration set loaded and checked (every problem of
/// every file listed at once), its real-time options applied.
pub struct Started<'a> {
    /// The process role (`tracker`, `radar-driver`, …): its `runtime.toml` block and node name.
    pub role: &'a str,
    /// The checked configuration of `--config-dir`.
    pub config: ConfigSet,
    /// The real-time options in force.
    pub rt: Realtime,
    args: &'a ProcessArgs,
}

impl ProcessArgs {
    /// Loads the configuration set of `--config-dir` and applies the real-time options of
    /// `role`.
    pub fn start<'a>(&'a self, role: &'a str) -> Result<Started<'a>> {
        let config = ConfigSet::load(Some(&self.config_dir))
            .with_context(|| format!("{role}: configuration"))?;
        let rt = self.rt.apply(&config, role)?;
        Ok(Started {
            role,
            config,
            rt,
            args: self,
        })
    }
}

impl Started<'_> {
    /// The iceoryx2 node `name` of this process ([`IpcArgs::node`]).
    pub fn node(&self, name: &str) -> Result<Ipc> {
        self.args.ipc.node(&self.args.config_dir, name)
    }

    /// The sensor named `name` in `sensors.toml`.
    pub fn sensor(&self, name: &str) -> Result<SensorSpec> {
        Ok(self.config.sensor(name)?.clone())
    }

    /// A driver's node (`<role>-<sensor>`) and detection publisher, with the send policy of
    /// this role (`live`: the real-time default timeout when `runtime.toml` sets none).
    pub fn open_publisher(
        &self,
        sensor: &SensorSpec,
        live: bool,
    ) -> Result<(Ipc, IpcDetectionPublisher, SendPolicy)> {
        let policy = SendPolicy::resolve(self.rt.send_timeout_ms, live);
        let node = self.node(&format!("{}-{}", self.role, sensor.name))?;
        let publisher = node.detection_publisher_with(&sensor.name, policy)?;
        tracing::info!(
            service = publisher.service_name(),
            send_timeout_ms = policy.send_timeout.as_millis() as u64,
            "{}: publishing",
            self.role
        );
        Ok((node, publisher, policy))
    }

    /// A driver process's life after conversion: open its publisher ([`Self::open_publisher`]),
    /// publish the frames, stay until the tracker has read the stream, print what was
    /// published and what readers did not take.
    pub fn serve_frames(
        &self,
        sensor: &SensorSpec,
        frames: &mut dyn FrameSource,
        opts: &PublishOptions,
    ) -> Result<PublishStats> {
        let (node, mut publisher, policy) =
            self.open_publisher(sensor, opts.realtime_speed.is_some())?;
        // Under systemd (`Type=notify`): READY=1 once the publisher exists, WATCHDOG=1 from
        // every loop of the driver (they all poll `stop`), STOPPING=1 at the end.
        let notifier = std::cell::RefCell::new(
            roadfuse_runtime::sdnotify::Notifier::from_env()
                .context("systemd notification socket")?,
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
        tracing::info!(?stats, "{} done", self.role);
        print_published(&stats, &policy);
        Ok(stats)
    }
}

/// Which recording a replaying driver process publishes (`radar-driver`, `cv-bridge`).
#[derive(clap::Args, Debug, Clone)]
pub struct RecordingArgs {
    /// Dataset folder (docs/dataset-format.md).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Run name.
    #[arg(long)]
    pub run: String,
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

// The command line of a process binary: its body's options and nothing else (a `//` comment:
// clap would print a doc comment as every binary's description).
#[derive(clap::Parser, Debug)]
struct ProcessCli<A: clap::Args> {
    #[command(flatten)]
    args: A,
}

/// The whole `main` of a process binary (`processes/*`): logging set up, the options `A`
/// parsed under the binary's `name` and `about` line (clap prints help or the error and exits),
/// then `run`.
pub fn process_main<A: clap::Args>(
    name: &'static str,
    about: &'static str,
    run: fn(&A) -> Result<()>,
) -> Result<()> {
    use clap::{CommandFactory, FromArgMatches};
    init_logging();
    let matches = ProcessCli::<A>::command()
        .name(name)
        .about(about)
        .version(env!("CARGO_PKG_VERSION"))
        .get_matches();
    let cli = ProcessCli::<A>::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    run(&cli.args)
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
