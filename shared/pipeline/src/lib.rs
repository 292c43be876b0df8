//! The roadfuse pipeline nodes, independent of the transport: the sensor drivers
//! ([`driver`], with the benchmarks' synthetic sensor in [`synth`]), the tracker node
//! ([`fusion_loop`]), and [`run_in_process`], which runs the same
//! driver and tracker code as threads over crossbeam channels (the offline evaluation path;
//! the process binaries run it over iceoryx2), and [`run_simulated_live`], the tracker node in
//! real-time mode on a simulated clock with every frame delivered at its arrival time (what a
//! live run would have computed, for the experiments).

pub mod driver;
pub mod fusion_loop;
pub mod health;
pub mod mcap_replay;
pub mod nodes;
pub mod process;
pub mod simulated;
pub mod synth;
pub mod track_log;
pub mod udp;

use std::io::Write;
use std::sync::atomic::AtomicBool;

use roadfuse_data::convert::SensorFrame;
use roadfuse_fusion::TrackerConfig;
use roadfuse_runtime::clock::MonotonicClock;
use roadfuse_runtime::scheduler::SchedulerConfig;
use roadfuse_runtime::transport::{TransportError, channel_pair, track_channel_pair};

pub use driver::{PublishOptions, PublishStats};
pub use fusion_loop::{Input, NodeOptions, TrackerReport, run_tracker};
pub use simulated::run_simulated_live;

/// A pipeline failure, with what it concerns.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// Bad configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// Bad or missing input data.
    #[error("input: {0}")]
    Input(String),
    /// A dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] roadfuse_data::manifest::ManifestError),
    /// The transport failed.
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The tracker refused a step.
    #[error("tracker: {0}")]
    Step(#[from] roadfuse_fusion::StepError),
    /// A file could not be written.
    #[error("{what}: {source}")]
    Io {
        /// Which file.
        what: String,
        /// The OS error.
        source: std::io::Error,
    },
}

impl PipelineError {
    /// An `Io` error constructor for `map_err`.
    pub fn io(what: &str) -> impl Fn(std::io::Error) -> Self + '_ {
        move |source| Self::Io {
            what: what.to_owned(),
            source,
        }
    }
}

/// One sensor's recording, ready to publish.
#[derive(Debug, Clone)]
pub struct SensorStream {
    /// Sensor id.
    pub sensor_id: u16,
    /// Sensor name.
    pub name: String,
    /// Its frames in time order.
    pub frames: Vec<SensorFrame>,
}

/// Runs drivers (one thread per stream) and the tracker node (this thread) over in-process
/// channels with the same code the processes run over iceoryx2 (the same input boundary and
/// scheduler, in [`run_tracker`]).
///
/// `stop()` (e.g. a Ctrl-C/SIGTERM flag) ends the run early: the tracker returns with
/// [`TrackerReport::interrupted`] set, and the drivers are told to stop.
pub fn run_in_process(
    cfg: TrackerConfig,
    sched: SchedulerConfig,
    streams: Vec<SensorStream>,
    publish: PublishOptions,
    log: &mut dyn Write,
    stop_requested: &dyn Fn() -> bool,
) -> Result<(TrackerReport, Vec<PublishStats>), PipelineError> {
    let stop = AtomicBool::new(false);
    let (mut track_tx, _track_rx) = track_channel_pair("tracks", 16);
    std::thread::scope(|scope| {
        let mut inputs = Vec::new();
        let mut handles = Vec::new();
        for s in &streams {
            let (mut tx, rx) = channel_pair(&s.name, 64);
            inputs.push(Input {
                sensor_id: s.sensor_id,
                name: s.name.clone(),
                source: Box::new(rx),
            });
            let stop = &stop;
            handles.push(scope.spawn(move || {
                let should_stop = || stop.load(std::sync::atomic::Ordering::Relaxed);
                driver::publish(s.sensor_id, &s.frames, &mut tx, &publish, &should_stop)
            }));
        }
        let report = run_tracker(
            cfg,
            sched,
            inputs,
            &mut track_tx,
            log,
            &MonotonicClock,
            stop_requested,
            &fusion_loop::NodeOptions {
                health_interval_ns: 0,
                ..fusion_loop::NodeOptions::default()
            },
        );
        if report.as_ref().map_or(true, |r| r.interrupted) {
            // The drivers may be blocked on a full channel: stopping them and dropping the
            // receivers (in `run_tracker`'s inputs) lets them return.
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        let interrupted = report.as_ref().is_ok_and(|r| r.interrupted);
        let mut stats = Vec::new();
        for h in handles {
            match h.join() {
                Ok(Ok(s)) => stats.push(s),
                // Interrupted: a driver cut off from the stopped tracker is expected.
                Ok(Err(_)) if interrupted => {}
                Ok(Err(e)) => return Err(PipelineError::Transport(e)),
                Err(_) => return Err(PipelineError::Input("a driver thread panicked".into())),
            }
        }
        Ok((report?, stats))
    })
}
