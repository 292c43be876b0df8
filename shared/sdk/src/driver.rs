//! The driver process: [`DriverArgs`] (its command line), [`DriverOptions`] (what the driver's
//! code decides) and [`Driver`], a [`Publisher`] over the sensor's iceoryx2 service together
//! with the process's life around it (configuration, real-time options, sample clock, systemd
//! notifications, stop requests, the end).

use std::cell::RefCell;

use roadfuse_fusion::config::SensorSpec;
use roadfuse_pipeline::driver::{FrameSource, PublishStats, linger};
use roadfuse_pipeline::process::{ProcessArgs, print_published};
use roadfuse_runtime::boundary::BoundaryConfig;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::sdnotify::Notifier;
use roadfuse_runtime::transport::{DetectionSink, Ipc, IpcDetectionPublisher, SendPolicy};

use crate::clock::{LiveClock, ReplayClock, SampleClock};
use crate::error::SdkError;
use crate::publisher::{Ending, Frame, Publisher, PublisherOptions};

/// The command line every driver takes (flatten it into the driver's own `clap` parser).
#[derive(clap::Args, Debug, Clone)]
pub struct DriverArgs {
    /// Sensor name in sensors.toml: the service the driver publishes on; its id goes into
    /// every frame header.
    #[arg(long)]
    pub sensor: String,
    /// Replay from sample time START_NS: no pacing, frames go as fast as the tracker (in replay
    /// mode) takes them, and the driver waits for the tracker before its first frame. Default:
    /// live.
    /// `roadfuse run` sets it through `ROADFUSE_REPLAY_NS` when it replays a dataset.
    #[arg(long, value_name = "START_NS", allow_negative_numbers = true, env = "ROADFUSE_REPLAY_NS", conflicts_with_all = ["realtime", "anchor_mono_ns"])]
    pub replay: Option<i64>,
    /// Live: sample time runs at this multiple of real time (default 1; `ROADFUSE_REALTIME`).
    #[arg(long, env = "ROADFUSE_REALTIME")]
    pub realtime: Option<f64>,
    /// Live: CLOCK_MONOTONIC ns at which sample time `--anchor-stamp-ns` is due (the
    /// deployment's shared anchor; default: now is the wall clock's now).
    #[arg(long, requires = "anchor_stamp_ns", env = "ROADFUSE_ANCHOR_MONO_NS")]
    pub anchor_mono_ns: Option<i64>,
    /// Live: the sample time, ns, that is due at `--anchor-mono-ns`.
    #[arg(
        long,
        requires = "anchor_mono_ns",
        allow_negative_numbers = true,
        env = "ROADFUSE_ANCHOR_STAMP_NS"
    )]
    pub anchor_stamp_ns: Option<i64>,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// What a driver's code decides (not its command line).
#[derive(Debug, Clone, PartialEq)]
pub struct DriverOptions {
    /// The driver's process role: its `[process.<role>]` block in `runtime.toml` and its
    /// iceoryx2 node name (`<role>-<sensor>`). Use the binary's name.
    pub role: String,
    /// Heartbeats while the sensor sees nothing ([`Driver::idle`]): at this rate, Hz; `None`:
    /// at the sensor's nominal `rate_hz` from `sensors.toml` (the default).
    pub heartbeat_hz: Option<f64>,
    /// Whether [`Driver::idle`] sends heartbeats at all (default true).
    pub heartbeats: bool,
    /// The input-boundary settings detections are checked against (keep them equal to the
    /// tracker's: `--site-radius-m`).
    pub boundary: BoundaryConfig,
    /// Replay: how long to wait for the tracker to subscribe before giving up, ms.
    pub subscriber_timeout_ms: u64,
    /// After the source ended: how long to wait for the tracker to read the last frames, ms.
    pub linger_ms: u64,
}

impl DriverOptions {
    /// The defaults for a driver with process role `role`: heartbeats at the sensor's nominal
    /// rate, the boundary's default settings, 20 s for the tracker to subscribe, 60 s to linger.
    pub fn new(role: impl Into<String>) -> Self {
        Self {
            role: role.into(),
            heartbeat_hz: None,
            heartbeats: true,
            boundary: BoundaryConfig::default(),
            subscriber_timeout_ms: 20_000,
            linger_ms: 60_000,
        }
    }

    /// With heartbeats at `hz` instead of the sensor's nominal rate.
    pub fn heartbeat_hz(mut self, hz: f64) -> Self {
        self.heartbeat_hz = Some(hz);
        self
    }

    /// Without heartbeats ([`Driver::idle`] sends nothing).
    pub fn without_heartbeats(mut self) -> Self {
        self.heartbeats = false;
        self
    }
}

/// The sample clock of a driver process.
#[derive(Debug)]
enum DriverClock {
    Live(LiveClock),
    Replay(ReplayClock),
}

impl SampleClock for DriverClock {
    fn now_ns(&self) -> i64 {
        match self {
            Self::Live(c) => c.now_ns(),
            Self::Replay(c) => c.now_ns(),
        }
    }

    fn wait_until(&self, stamp_ns: i64, stop: &dyn Fn() -> bool) -> bool {
        match self {
            Self::Live(c) => c.wait_until(stamp_ns, stop),
            Self::Replay(c) => c.wait_until(stamp_ns, stop),
        }
    }

    fn observe(&self, stamp_ns: i64) {
        if let Self::Replay(c) = self {
            c.advance_to(stamp_ns);
        }
    }
}

/// A sensor-driver process: its configuration, its publisher and its clock. See the
/// [crate documentation](crate).
pub struct Driver {
    role: String,
    sensor: SensorSpec,
    policy: SendPolicy,
    clock: DriverClock,
    linger_ms: u64,
    notifier: RefCell<Notifier>,
    publisher: Publisher<IpcDetectionPublisher>,
    // Dropped last: the publisher's port belongs to the node.
    node: Ipc,
}

impl Driver {
    /// Starts the driver: loads and checks the configuration set of `--config-dir` (every
    /// problem of every file at once), finds `--sensor` in `sensors.toml`, applies the
    /// real-time options of `[process.<role>]`, opens the deployment's iceoryx2 node and the
    /// sensor's publisher, and (in replay) waits for the tracker to subscribe. Under systemd it
    /// then says READY=1.
    pub fn open(args: &DriverArgs, opts: &DriverOptions) -> Result<Self, SdkError> {
        let role = opts.role.as_str();
        if let Some(speed) = args.realtime
            && !(speed.is_finite() && speed > 0.0)
        {
            return Err(SdkError::setup(
                format!("{role}: --realtime"),
                format!("{speed}: must be finite and > 0"),
            ));
        }
        let started = args
            .process
            .start(role)
            .map_err(|e| SdkError::setup(format!("{role}: starting"), e))?;
        let sensor = started
            .sensor(&args.sensor)
            .map_err(|e| SdkError::setup(format!("{role}: --sensor"), e))?;
        let live = args.replay.is_none();
        let (node, publisher, policy) = started
            .open_publisher(&sensor, live)
            .map_err(|e| SdkError::setup(format!("{role}: opening the publisher"), e))?;
        let clock = match args.replay {
            Some(start_ns) => DriverClock::Replay(ReplayClock::new(start_ns)),
            None => DriverClock::Live(live_clock(args)),
        };
        let notifier = Notifier::from_env()
            .map_err(|e| SdkError::setup(format!("{role}: systemd notification socket"), e))?;
        if !live
            && !publisher
                .wait_for_subscriber(opts.subscriber_timeout_ms, &|| node.termination_requested())
            && !node.termination_requested()
        {
            return Err(SdkError::setup(
                format!("{role}: sensor {}", sensor.name),
                format!(
                    "no subscriber (tracker) within {} ms",
                    opts.subscriber_timeout_ms
                ),
            ));
        }
        let publisher = Publisher::new(
            sensor.id,
            publisher,
            PublisherOptions {
                boundary: opts.boundary,
                heartbeat_hz: opts
                    .heartbeats
                    .then(|| opts.heartbeat_hz.unwrap_or(sensor.rate_hz)),
            },
        );
        let notifier = RefCell::new(notifier);
        if let Err(e) = notifier.borrow_mut().ready() {
            tracing::warn!("systemd readiness not sent: {e}");
        }
        tracing::info!(sensor = %sensor.name, id = sensor.id, ?clock, "{role}: driver started");
        Ok(Self {
            role: role.to_owned(),
            sensor,
            policy,
            clock,
            linger_ms: opts.linger_ms,
            notifier,
            publisher,
            node,
        })
    }

    /// The sensor this driver publishes for, as `sensors.toml` declares it.
    pub fn sensor(&self) -> &SensorSpec {
        &self.sensor
    }

    /// Sample time now, ns: the live clock, or in replay the newest time waited for.
    pub fn now_ns(&self) -> i64 {
        self.clock.now_ns()
    }

    /// Whether a termination request (SIGTERM, SIGINT) arrived. Also keeps systemd's watchdog
    /// fed: call it from the driver's loop (the other methods here do).
    pub fn stop_requested(&self) -> bool {
        stop(&self.notifier, &self.node)
    }

    /// Waits until sample time `stamp_ns` is due (live; at once in replay), checking for stop
    /// requests at least every 20 ms. Returns false when stopped first.
    pub fn wait_until(&self, stamp_ns: i64) -> bool {
        let (notifier, node) = (&self.notifier, &self.node);
        self.clock.wait_until(stamp_ns, &|| stop(notifier, node))
    }

    /// Publishes one frame stamped `stamp_ns`, filled by `fill` ([`Publisher::publish`]):
    /// checked at the source, nothing of a refused frame is sent.
    pub fn publish(
        &mut self,
        stamp_ns: i64,
        fill: impl FnOnce(&mut Frame<'_>) -> Result<(), SdkError>,
    ) -> Result<usize, SdkError> {
        self.clock.observe(stamp_ns);
        self.publisher.publish(stamp_ns, fill)
    }

    /// The sensor sees nothing now: sends a heartbeat stamped now when one is due
    /// ([`Publisher::idle`]). Returns whether one was sent.
    pub fn idle(&mut self) -> Result<bool, SdkError> {
        self.publisher.idle(self.clock.now_ns())
    }

    /// Publishes `src` until it ends or a stop request ([`Publisher::run`]): heartbeats while it
    /// is idle, end-of-stream when it ended.
    pub fn run(&mut self, src: &mut dyn FrameSource) -> Result<Ending, SdkError> {
        let (notifier, node) = (&self.notifier, &self.node);
        self.publisher
            .run(src, &self.clock, &|| stop(notifier, node))
    }

    /// What was published so far.
    pub fn stats(&self) -> PublishStats {
        self.publisher.stats()
    }

    /// The publish path (counters, options).
    pub fn publisher(&self) -> &Publisher<IpcDetectionPublisher> {
        &self.publisher
    }

    /// Ends the driver. [`Ending::SourceEnded`]: sends end-of-stream (unless [`Self::run`]
    /// already did) and waits, at most [`DriverOptions::linger_ms`] or until a stop request,
    /// until the tracker has read the stream, so that no frame is lost with the process.
    /// [`Ending::Stopped`]: no end-of-stream (a stopped live sensor is silent, then absent for
    /// the tracker, and rejoins when restarted). Prints the `published N frames …` line and
    /// returns the counters.
    pub fn finish(mut self, ending: Ending) -> Result<PublishStats, SdkError> {
        let result = match ending {
            Ending::SourceEnded => self.publisher.end(),
            Ending::Stopped => Ok(()),
        };
        if result.is_ok() && ending == Ending::SourceEnded {
            let (notifier, node) = (&self.notifier, &self.node);
            linger(self.publisher.sink(), self.linger_ms, &|| {
                stop(notifier, node)
            });
        }
        let _ = self.notifier.borrow_mut().stopping();
        result?;
        let stats = self.publisher.stats();
        tracing::info!(
            ?stats,
            heartbeats = self.publisher.heartbeats(),
            ?ending,
            subscribers = self.publisher.sink().subscribers(),
            "{} done",
            self.role
        );
        print_published(&stats, &self.policy);
        Ok(stats)
    }
}

fn stop(notifier: &RefCell<Notifier>, node: &Ipc) -> bool {
    notifier.borrow_mut().tick(monotonic_ns());
    node.termination_requested()
}

/// The live clock of `args`: the deployment's anchor, else now on the wall clock (Unix ns).
fn live_clock(args: &DriverArgs) -> LiveClock {
    let speed = args.realtime.unwrap_or(1.0);
    match (args.anchor_mono_ns, args.anchor_stamp_ns) {
        (Some(anchor_mono_ns), Some(anchor_stamp_ns)) => LiveClock {
            anchor_mono_ns,
            anchor_stamp_ns,
            speed,
        },
        _ => {
            let unix_ns = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX));
            LiveClock {
                anchor_mono_ns: monotonic_ns(),
                anchor_stamp_ns: unix_ns,
                speed,
            }
        }
    }
}
