//! The roadfuse driver SDK: everything an integrator needs to write a sensor-driver process
//! that feeds the tracker, and nothing else (a driver depends on `roadfuse-sdk`, plus `clap`
//! and `anyhow` for its `main`).
//!
//! A driver is a process that publishes one sensor's detections on the sensor's iceoryx2
//! service (`roadfuse/<site>/sensors/<sensor>/detections`), declared in the configuration
//! folder's `sensors.toml`. The SDK:
//!
//! - opens the publisher for a sensor named in the configuration ([`Driver::open`] with the
//!   command line of [`DriverArgs`]: `--config-dir`, `--sensor`, the iceoryx2 options, `--wait`,
//!   and the sample clock: live (default, or `--realtime` / the deployment's anchor) or
//!   `--replay`); it loads and checks the configuration set, applies the real-time options of the
//!   driver's `[process.<name>]` block in `runtime.toml`, and opens the deployment's private,
//!   checked iceoryx2 node, exactly as the shipped processes do;
//! - publishes a frame with a closure that fills it ([`Driver::publish`], [`Frame::push`]),
//!   without allocating;
//! - checks every frame at the source with the tracker's input-boundary checks and refuses a
//!   bad one with a typed error naming the field and the value ([`SdkError`],
//!   [`DetectionProblem`]), before anything of it leaves the process;
//! - sends heartbeats when a live sensor sees nothing ([`Driver::idle`]), so that the tracker
//!   knows the sensor is alive but empty, not absent;
//! - runs unbounded live sources and bounded replay sources behind one streaming trait
//!   ([`FrameSource`], [`Driver::run`]);
//! - stops cleanly on SIGTERM/SIGINT ([`Driver::stop_requested`]), sends end-of-stream only
//!   when the source ended, and stays until the tracker has read the last frames
//!   ([`Driver::finish`]).
//!
//! The process-independent part is [`Publisher`], over any [`transport::DetectionSink`]: a
//! driver's own tests run it over an in-process channel ([`transport::channel_pair`]). Its
//! documentation says how frames are filled and checked, when heartbeats are due, and why
//! end-of-stream is sent only when the source ended.
//!
//! ```no_run
//! use clap::Parser;
//! use roadfuse_sdk::{Detection, Driver, DriverArgs, DriverOptions, Ending};
//!
//! #[derive(Parser)]
//! struct Cli {
//!     #[command(flatten)]
//!     driver: DriverArgs,
//! }
//!
//! fn main() -> Result<(), roadfuse_sdk::SdkError> {
//!     roadfuse_sdk::init_logging();
//!     let cli = Cli::parse();
//!     let mut driver = Driver::open(&cli.driver, &DriverOptions::new("my-driver"))?;
//!     let mut t = driver.now_ns();
//!     while driver.wait_until(t) {
//!         driver.publish(t, |frame| frame.push(Detection::at(12.0, -3.5)))?;
//!         t += 100_000_000;
//!     }
//!     driver.finish(Ending::Stopped)?;
//!     Ok(())
//! }
//! ```
//!
//! `docs/sensor-driver.md` walks through writing, configuring, testing and deploying a driver;
//! `examples/minimal-driver` is a complete one.

mod check;
mod clock;
mod driver;
mod error;
mod publisher;

pub use check::check_detection;
pub use clock::{LiveClock, ReplayClock, SampleClock};
pub use driver::{Driver, DriverArgs, DriverOptions};
pub use error::{DetectionProblem, SdkError};
pub use publisher::{Ending, Frame, Publisher, PublisherOptions};

pub use roadfuse_data::convert::SensorFrame;
pub use roadfuse_fusion::config::{
    CoordinateFrame, DriverSpec, NoiseModel, SensorSpec, SiteOrigin,
};
pub use roadfuse_pipeline::driver::{FrameSource, Next, PublishStats};
pub use roadfuse_pipeline::process::{IpcArgs, ProcessArgs, RtArgs, init_logging};
pub use roadfuse_runtime::boundary::{BoundaryConfig, DropReason};
pub use roadfuse_wire::{
    Detection, DetectionFrame, FLAG_END_OF_STREAM, FrameHeader, MAX_DETECTIONS, WireError,
};

/// The transport types a driver meets: the sink [`Publisher`] publishes on, the in-process
/// channel a driver's tests use, and the transport's errors and options.
pub mod transport {
    pub use roadfuse_runtime::transport::{
        ChannelDetectionReceiver, ChannelDetectionSender, DetectionSink, DetectionSource,
        IpcDetectionPublisher, SendPolicy, TransportError, WaitMode, channel_pair,
    };
}
