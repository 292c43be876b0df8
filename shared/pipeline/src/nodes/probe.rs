//! The `probe` process: a subscriber on the tracks service that measures what a consumer of the
//! tracks sees. Per track frame it records the end-to-end latency (frame received − newest
//! detection frame published that fed the step, `newest_input_mono_ns`) and the tracks-service
//! transport (received − published); it counts frames and the steps it missed (the tracks
//! service drops frames for a slow reader). It ends when the tracker's publisher has gone, or on
//! SIGINT/SIGTERM, and writes `.hgrm`, `.hlog` (and optionally the raw samples) and its counters.
//!
//! With `--detections <sensor>` it is instead a plain reader of that sensor's detections
//! service (a recorder or viewer), which runs until SIGTERM whatever the publisher does: the
//! reader `roadfuse soak` stops with SIGSTOP to check that a stuck reader cannot stall a live
//! driver. It writes `reader_<sensor>.txt` (frames read) on exit.

use std::path::PathBuf;

use crate::process::{MeasureArgs, ProcessArgs, Started};
use anyhow::{Context, Result, bail};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::latency::LatencySet;
use roadfuse_runtime::transport::{MAX_WAIT, TrackSource, WaitMode, Wake, idle};

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Output folder: `end_to_end.*`, `tracks_transport.*`, `probe_counters.txt`.
    #[arg(long)]
    pub out: PathBuf,
    /// Read this sensor's detections service instead of the tracks (until SIGTERM).
    #[arg(long)]
    pub detections: Option<String>,
    /// Give up when no tracker publishes within this time, s.
    #[arg(long, default_value_t = 30.0)]
    pub wait_for_tracker_s: f64,
    /// What the latency histograms record and keep (frames before `--record-from-ns` are still
    /// counted).
    #[command(flatten)]
    pub measure: MeasureArgs,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// Runs the process with `args` until the tracker has gone or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    let started = args.process.start("probe")?;
    let rt = &started.rt;
    if let Some(sensor) = &args.detections {
        return read_detections(args, &started, sensor);
    }
    let node = started.node("probe")?;
    let wake = match rt.wait {
        WaitMode::Event => Some(node.track_wake()?),
        WaitMode::Poll => None,
    };
    let mut sub = node.track_subscriber()?;
    let mut latency = LatencySet::new(&["end_to_end", "tracks_transport"]);
    if args.measure.keep_samples > 0 {
        latency.keep_samples(args.measure.keep_samples);
    }
    let (mut frames, mut first_step, mut last_step) = (0u64, None::<u64>, 0u64);
    let mut truncated = 0u64;
    let started = monotonic_ns();
    let start_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let record_from_ns = args.measure.record_from();
    let mut seen_publisher = false;
    let mut gone_since: Option<i64> = None;
    let mut interrupted = false;
    loop {
        if node.termination_requested() {
            interrupted = true;
            break;
        }
        let got = sub.try_recv(&mut |f| {
            let now = monotonic_ns();
            let h = &f.header;
            if h.stamp_ns >= record_from_ns {
                latency.metric_mut(1).record(now - h.publish_mono_ns);
                if h.newest_input_mono_ns > 0 {
                    latency.metric_mut(0).record(now - h.newest_input_mono_ns);
                }
            }
            frames += 1;
            first_step.get_or_insert(h.step);
            last_step = h.step;
            truncated += u64::from(h.truncated != 0);
        })?;
        if got {
            continue;
        }
        let now = monotonic_ns();
        if sub.has_publisher() {
            seen_publisher = true;
            gone_since = None;
        } else if seen_publisher {
            // The tracker has gone: finish once nothing more arrived for 100 ms.
            let since = *gone_since.get_or_insert(now);
            if now - since > 100_000_000 {
                break;
            }
        } else if (now - started) as f64 * 1e-9 > args.wait_for_tracker_s {
            bail!(
                "probe: no tracker published on the tracks service within {} s",
                args.wait_for_tracker_s
            );
        }
        idle(wake.as_ref().map(|w| w as &dyn Wake), MAX_WAIT)?;
    }
    let missed = first_step.map_or(0, |f| (last_step - f + 1).saturating_sub(frames));
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    latency
        .write_files(
            &args.out,
            start_unix_s,
            (monotonic_ns() - started) as f64 * 1e-9,
        )
        .with_context(|| format!("writing latency files to {}", args.out.display()))?;
    let counters = args.out.join("probe_counters.txt");
    std::fs::write(
        &counters,
        format!(
            "frames = {frames}\nfirst_step = {}\nlast_step = {last_step}\nmissed_steps = {missed}\ntruncated = {truncated}\ninterrupted = {interrupted}\n",
            first_step.unwrap_or(0)
        ),
    )
    .with_context(|| format!("writing {}", counters.display()))?;
    println!("probe: {frames} track frames, {missed} steps missed");
    print!("{}", latency.table());
    Ok(())
}

/// `--detections`: read a sensor's detections until a termination request.
fn read_detections(args: &Args, started: &Started<'_>, sensor: &str) -> Result<()> {
    use roadfuse_runtime::transport::DetectionSource;
    let node = started.node(&format!("reader-{sensor}"))?;
    let wake = match started.rt.wait {
        WaitMode::Event => Some(node.detection_wake()?),
        WaitMode::Poll => None,
    };
    let mut sub = node.detection_subscriber(sensor)?;
    let mut frames = 0u64;
    while !node.termination_requested() {
        if sub.try_recv(&mut |_| frames += 1)? {
            continue;
        }
        idle(wake.as_ref().map(|w| w as &dyn Wake), MAX_WAIT)?;
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let path = args.out.join(format!("reader_{sensor}.txt"));
    std::fs::write(&path, format!("frames = {frames}\n"))
        .with_context(|| format!("writing {}", path.display()))?;
    println!("reader {sensor}: {frames} frames");
    Ok(())
}
