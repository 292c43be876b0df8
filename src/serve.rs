//! `roadfuse serve`: the live deployment of [`roadfuse_launcher::serve`], supervised until
//! SIGTERM/Ctrl-C or `--duration`. It prints the supervisor's events and, every
//! `--status-every` s, the tracker's health line (from its status file); then it terminates
//! every child and removes the deployment's iceoryx2 files. The flags of the deployment
//! ([`DeployArgs`]) are shared with `roadfuse soak`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use roadfuse_launcher::serve::{DeployOptions, Deployment};

/// The deployment options `serve` and `soak` share.
#[derive(clap::Args, Debug, Clone)]
pub struct DeployArgs {
    /// Synthetic sensors (alternately radar- and LiDAR-kind), 1..=8, written into
    /// `<out>/config/sensors.toml` (default: one driver per enabled sensor of the method in
    /// `<config-dir>/sensors.toml`).
    #[arg(long)]
    pub sensors: Option<usize>,
    /// Moving targets per sensor frame (1..=128).
    #[arg(long, default_value_t = 32)]
    pub targets: usize,
    /// Frame rate of every sensor and the tracker's step rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Simulated time per wall time (1: real time; 20: twenty times faster).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Method preset.
    #[arg(long, default_value = "aekf", value_parser = crate::experiment::method_parser())]
    pub method: String,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// How long after its deadline a step waits for a late sensor, ms of wall time.
    #[arg(long, default_value_t = 50.0)]
    pub slack_ms: f64,
    /// The tracker's health interval (its status file and log line), s of wall time.
    #[arg(long, default_value_t = 5.0)]
    pub health_interval_s: f64,
    /// Output folder: the track log, status file, latency files, logs, children.json.
    #[arg(long, default_value = "out/serve")]
    pub out: PathBuf,
    /// The iceoryx2 configuration file (default: `<config-dir>/iceoryx2.toml`).
    #[arg(long)]
    pub iceoryx2_config: Option<PathBuf>,
    /// The deployment's iceoryx2 root folder (default: $RUNTIME_DIRECTORY, else
    /// $XDG_RUNTIME_DIR/roadfuse, else <temp>/roadfuse-<uid>).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// The deployment's iceoryx2 prefix (default: a random one, stored in the root).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
    /// Site name (the service-name segment).
    #[arg(long, default_value = "live")]
    pub site: String,
    /// First restart delay of a child that died, ms (doubling per restart in the window).
    #[arg(long, default_value_t = 100)]
    pub restart_initial_ms: u64,
    /// Longest restart delay, ms.
    #[arg(long, default_value_t = 10_000)]
    pub restart_max_ms: u64,
    /// Restarts allowed within the window before a child is given up.
    #[arg(long, default_value_t = 10)]
    pub restart_limit: u32,
    /// The window of the restart limit, s.
    #[arg(long, default_value_t = 60.0)]
    pub restart_window_s: f64,
    /// Record every detection frame, track frame and health snapshot to MCAP in this folder
    /// (one file per start of the recorder; default: the `[record]` block of runtime.toml, if
    /// any, else no recording).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Serve the Foxglove live view on this port (0: any free port, written to
    /// `<out>/view_port.txt`; default: the `[view]` block of runtime.toml, if any, else none).
    #[arg(long, value_name = "PORT")]
    pub view: Option<u16>,
}

/// Options of `roadfuse serve`.
#[derive(clap::Args, Debug, Clone)]
pub struct ServeArgs {
    /// The deployment.
    #[command(flatten)]
    pub deploy: DeployArgs,
    /// Stop after this many seconds of wall time (default: run until SIGTERM/Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Print the tracker's health line every this many seconds of wall time.
    #[arg(long, default_value_t = 10.0)]
    pub status_every: f64,
}

impl DeployArgs {
    /// The library's options (the children are this binary).
    pub fn options(&self) -> Result<DeployOptions> {
        Ok(DeployOptions {
            sensors: self.sensors,
            targets: self.targets,
            rate: self.rate,
            speed: self.speed,
            method: self.method.clone(),
            tune: self.tune.clone(),
            slack_ms: self.slack_ms,
            health_interval_s: self.health_interval_s,
            out: self.out.clone(),
            iceoryx2_config: self.iceoryx2_config.clone(),
            iceoryx2_root: self.iceoryx2_root.clone(),
            iceoryx2_prefix: self.iceoryx2_prefix.clone(),
            site: self.site.clone(),
            restart_initial_ms: self.restart_initial_ms,
            restart_max_ms: self.restart_max_ms,
            restart_limit: self.restart_limit,
            restart_window_s: self.restart_window_s,
            exe: std::env::current_exe().context("locating the roadfuse binary")?,
            record: self.record.clone(),
            view: self.view,
        })
    }
}

/// The stop flag set by SIGINT/SIGTERM (installed once).
pub(crate) fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("installing the signal handler")?;
    Ok(stop)
}

/// Runs `roadfuse serve`.
pub fn serve(config_dir: &Path, args: &ServeArgs) -> Result<()> {
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        bail!("--duration {d}: must be > 0 s");
    }
    if !(args.status_every.is_finite() && args.status_every > 0.0) {
        bail!("--status-every {}: must be > 0 s", args.status_every);
    }
    let stop = stop_flag()?;
    let mut dep = Deployment::start(config_dir, &args.deploy.options()?)?;
    println!(
        "roadfuse serve: tracker + {} live driver(s) at {} Hz, speed ×{}, iceoryx2 prefix {}, root {}; pids in {}",
        dep.drivers.len(),
        dep.rate,
        args.deploy.speed,
        dep.prefix,
        dep.root.display(),
        dep.out.join("children.json").display()
    );
    if let Some(dir) = &dep.recordings {
        println!("roadfuse serve: recording to {}", dir.display());
    }
    if let Some((host, port, file)) = &dep.view {
        println!(
            "roadfuse serve: Foxglove live view on ws://{host}:{port} (the bound port is written to {})",
            file.display()
        );
    }
    let started = Instant::now();
    let every = Duration::from_secs_f64(args.status_every);
    let mut next_status = started + every;
    loop {
        if stop.load(Ordering::SeqCst) {
            println!("roadfuse serve: stopping (signal received)");
            break;
        }
        if args
            .duration
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            println!("roadfuse serve: stopping (--duration reached)");
            break;
        }
        for ev in dep.poll() {
            println!("{ev}");
        }
        if Instant::now() >= next_status {
            next_status += every;
            match dep.status() {
                Some(st) => println!("status: {st}"),
                None => println!("status: the tracker has not written its status file yet"),
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let (events, left) = dep.stop();
    for ev in events {
        println!("{ev}");
    }
    if !left.is_empty() {
        eprintln!(
            "roadfuse serve: warning: {} iceoryx2 file(s) were left behind and removed: {left:?}",
            left.len()
        );
    }
    println!("roadfuse serve: stopped; nothing left running");
    Ok(())
}
