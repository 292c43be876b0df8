//! The `synth-driver` process: a synthetic sensor for the benchmarks and the live deployment. It
//! publishes frames of a controllable number of moving targets ([`crate::synth`]) on the
//! sensor's detections service, exactly as a real driver does (in-place frames, back-pressure,
//! end-of-stream), paced in real time or as fast as the tracker takes them ("flood"), and writes
//! its counters on exit.
//!
//! With `--live` it is a live sensor ([`crate::synth::publish_live`]): it publishes until
//! SIGTERM, frames stamped from the deployment's sample clock (`--anchor-mono-ns`,
//! `--anchor-stamp-ns`, `--realtime` speed; without an anchor, the wall clock), so a restarted
//! driver continues on the same time base. `--stamp-offset-ms` (a wrong clock) and
//! `--hostile-frames` (garbage frames) are fault injection for `roadfuse soak`.

use std::path::PathBuf;

use crate::process::{PaceArgs, ProcessArgs, Started, print_published};
use crate::synth::{
    LiveClock, LiveOptions, LiveSource, SynthDelivery, SynthOptions, SynthSource, publish_live,
};
use anyhow::{Context, Result, bail};

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Sensor name in sensors.toml (its id and kind are used; radar-kind sensors report motion).
    #[arg(long)]
    pub sensor: String,
    /// Moving targets in every frame (1..=128).
    #[arg(long, default_value_t = 32)]
    pub targets: usize,
    /// Frame rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub rate_hz: f64,
    /// Sample time to cover, s (frames = duration × rate).
    #[arg(long, default_value_t = 10.0)]
    pub duration_s: f64,
    /// Position noise σ, m (default: the sensor's sigma_m in sensors.toml).
    #[arg(long)]
    pub sigma_m: Option<f64>,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Write `frames`, `detections` and `interrupted` here on exit (`key = value` lines).
    #[arg(long)]
    pub counters: Option<PathBuf>,
    /// Frames are stamped this long after the period boundary, ms, in [0, period): sensors
    /// that do not sample in phase.
    #[arg(long, default_value_t = 0.0, conflicts_with = "live")]
    pub phase_ms: f64,
    /// Mean delivery delay of every frame, ms (a V2X link; FIFO); in real time a frame is
    /// published at its arrival. 0: on time.
    #[arg(long, default_value_t = 0.0, conflicts_with = "live")]
    pub delay_ms: f64,
    /// Standard deviation of the delay, ms (normal, clamped to [delay/2, 2·delay]).
    #[arg(long, default_value_t = 0.0, conflicts_with = "live")]
    pub jitter_ms: f64,
    /// Live sensor: publish until SIGTERM on the deployment's sample clock (`--duration-s` is
    /// ignored).
    #[arg(long)]
    pub live: bool,
    /// Live: add this to every stamp, ms, without changing when frames are sent (a sensor whose
    /// clock jumped).
    #[arg(
        long,
        default_value_t = 0.0,
        allow_negative_numbers = true,
        requires = "live"
    )]
    pub stamp_offset_ms: f64,
    /// Live: send a hostile frame (far-future stamp, unknown sensor id, schema 99, count 100000,
    /// NaN position, stamp an hour back; cycled) before each of the first N frames.
    #[arg(long, default_value_t = 0, requires = "live")]
    pub hostile_frames: u32,
    /// Pacing options (`--realtime 1` paces frames by their stamps; default: flood).
    #[command(flatten)]
    pub pace: PaceArgs,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// Runs the process with `args` until its frames are published or a termination request arrives.
pub fn run(args: &Args) -> Result<()> {
    let started = args.process.start("synth-driver")?;
    let sensor = started.sensor(&args.sensor)?;
    if args.live {
        return run_live(args, &started, &sensor);
    }
    if !(args.duration_s.is_finite() && args.duration_s > 0.0) {
        bail!("--duration-s {}: must be > 0", args.duration_s);
    }
    let opts = SynthOptions {
        targets: args.targets,
        rate_hz: args.rate_hz,
        frames: (args.duration_s * args.rate_hz).round().max(1.0) as usize,
        sigma_m: args.sigma_m.unwrap_or(sensor.sigma_m),
        // Speed and heading for a sensor whose kinematics the tracker uses.
        reports_motion: sensor.valid_speed_mps.is_some(),
        seed: args.seed,
    };
    let ms = |v: f64| {
        if v.is_finite() {
            (v * 1e6).round() as i64
        } else {
            -1
        }
    };
    let delivery = SynthDelivery {
        phase_ns: ms(args.phase_ms),
        delay_ns: ms(args.delay_ms),
        jitter_ns: ms(args.jitter_ms),
        seed: args.seed ^ 0x5eed_de1a,
    };
    let mut problems = opts.problems();
    problems.extend(delivery.problems(opts.period_ns()));
    if !problems.is_empty() {
        bail!("synth-driver {}: {}", sensor.name, problems.join("; "));
    }
    tracing::info!(sensor = %sensor.name, id = sensor.id, ?opts, ?delivery, realtime = ?args.pace.realtime, "synth-driver configuration");
    let mut src = SynthSource::new(opts).with_delivery(delivery);
    let stats = started.serve_frames(&sensor, &mut src, &args.pace.publish_options())?;
    write_counters(args, &stats)
}

fn write_counters(args: &Args, stats: &crate::PublishStats) -> Result<()> {
    if let Some(path) = &args.counters {
        std::fs::write(
            path,
            format!(
                "frames = {}\ndetections = {}\ninterrupted = {}\n",
                stats.frames, stats.detections, stats.interrupted
            ),
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// `--live`: publish on the deployment's clock until a termination request.
fn run_live(
    args: &Args,
    started: &Started<'_>,
    sensor: &roadfuse_fusion::config::SensorSpec,
) -> Result<()> {
    let speed = args.pace.realtime.unwrap_or(1.0);
    let mut problems = Vec::new();
    if !(speed.is_finite() && speed > 0.0) {
        problems.push(format!("--realtime {speed}: must be > 0"));
    }
    if !args.stamp_offset_ms.is_finite() {
        problems.push(format!(
            "--stamp-offset-ms {}: must be finite",
            args.stamp_offset_ms
        ));
    }
    let opts = SynthOptions {
        targets: args.targets,
        rate_hz: args.rate_hz,
        frames: 0,
        sigma_m: args.sigma_m.unwrap_or(sensor.sigma_m),
        reports_motion: sensor.valid_speed_mps.is_some(),
        seed: args.seed,
    };
    problems.extend(opts.problems());
    if !problems.is_empty() {
        bail!("synth-driver {}: {}", sensor.name, problems.join("; "));
    }
    let clock = match (args.pace.anchor_mono_ns, args.pace.anchor_stamp_ns) {
        (Some(anchor_mono_ns), Some(anchor_stamp_ns)) => LiveClock {
            anchor_mono_ns,
            anchor_stamp_ns,
            speed,
        },
        _ => LiveClock::now(speed),
    };
    let src = LiveSource::new(opts, clock.anchor_stamp_ns);
    let first_frame =
        src.first_frame_after(clock.stamp_at(roadfuse_runtime::clock::monotonic_ns()));
    let live = LiveOptions {
        clock,
        stamp_offset_ns: (args.stamp_offset_ms * 1e6) as i64,
        hostile_frames: args.hostile_frames,
        first_frame: Some(first_frame),
    };
    tracing::info!(sensor = %sensor.name, id = sensor.id, ?opts, ?live, "synth-driver live configuration");
    // A live sensor never waits long for a reader (the transport's back-pressure policy).
    let (node, mut publisher, policy) = started.open_publisher(sensor, true)?;
    // The line tests and `roadfuse soak` read: the first stamp this instance publishes.
    println!(
        "live: first frame stamp_ns {}",
        src.stamp_of(first_frame)
            .saturating_add(live.stamp_offset_ns)
    );
    let stop = || node.termination_requested();
    let stats = publish_live(sensor.id, &src, &live, &mut publisher, &stop)
        .with_context(|| format!("publishing {}", sensor.name))?;
    tracing::info!(?stats, "synth-driver live done");
    print_published(&stats, &policy);
    write_counters(args, &stats)
}
