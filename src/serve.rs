//! `roadfuse serve`: the live deployment on one host, supervised. It starts the tracker in
//! real-time live mode and one `synth-driver --live` per configured sensor (simulated traffic is
//! the only live input this tool has), each a child of a [`roadfuse_launcher::Supervisor`]: in
//! its own process group, killed by the kernel if `serve` dies, restarted with exponential
//! back-off (and given up past a limit) when it dies, after the removal of the dead node's
//! iceoryx2 resources, while the others keep running. A restarted tracker subscribes again and
//! picks up the running drivers; a restarted driver continues on the deployment's sample clock.
//!
//! **One clock per deployment.** Live stamps come from a scaled clock anchored once, when the
//! deployment starts (`sample = anchor_stamp + (mono − anchor_mono) · speed`, anchor stamp = the
//! wall clock in whole seconds), and passed to every child, so that restarted children share
//! it: a driver restarted after a crash starts at the first frame after *now*, never before,
//! and with `--speed` > 1 simulated time runs faster than the wall clock for every process
//! alike.
//!
//! It prints the supervisor's events and, every `--status-every` s, the tracker's health line
//! (from its status file), and keeps `<out>/children.json` (the pids) current for tools and
//! tests. It runs until SIGTERM/Ctrl-C or `--duration`, then terminates every child (SIGTERM,
//! then SIGKILL after a grace period) and removes the deployment's iceoryx2 files. The
//! [`Deployment`] is shared with `roadfuse soak`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use roadfuse_fusion::config::Method;
use roadfuse_launcher::{ChildId, Event, EventKind, Restart, RestartPolicy, Supervisor};
use roadfuse_pipeline::health::{Status, read_status, status_path};
use roadfuse_runtime::secure::{Deployment as IpcDeployment, PREFIX_FILE};
use roadfuse_runtime::transport::{cleanup_dead_nodes, ipc_config, remove_prefix_files};
use serde::Serialize;

use crate::run::{GRACE, child, cleanup_hook};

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
    #[arg(long, default_value = "aekf")]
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

/// Sensor names and kinds of an N-sensor synthetic deployment (also `bench pipeline`'s): radar0,
/// lidar1, radar2, …
pub(crate) fn sensor_names(n: usize) -> Vec<(String, &'static str)> {
    (0..n)
        .map(|i| {
            let kind = if i % 2 == 0 { "radar" } else { "lidar" };
            (format!("{kind}{i}"), kind)
        })
        .collect()
}

/// The `sensors.toml` of `n` synthetic sensors ([`sensor_names`]), its comment naming `writer`.
pub(crate) fn sensors_toml(n: usize, writer: &str) -> String {
    let mut s =
        format!("# Written by {writer}: synthetic sensors, alternately radar- and LiDAR-kind.\n");
    for (i, (name, kind)) in sensor_names(n).iter().enumerate() {
        s.push_str(&format!(
            "\n[[sensor]]\nname = \"{name}\"\nid = {}\nkind = \"{kind}\"\norder = {i}\nsigma_m = {}\ncan_start_tracks = true\n",
            i + 1,
            if *kind == "radar" { 1.0 } else { 0.5 }
        ));
        if *kind == "radar" {
            s.push_str("valid_speed_mps = [0.5, 30.0]\n");
        }
    }
    s
}

impl DeployArgs {
    /// Every problem of the options, each naming its flag.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if let Some(n) = self.sensors
            && !(1..=8).contains(&n)
        {
            p.push(format!("--sensors {n}: must be in 1..=8"));
        }
        if !(1..=roadfuse_wire::MAX_DETECTIONS).contains(&self.targets) {
            p.push(format!(
                "--targets {}: must be in 1..={}",
                self.targets,
                roadfuse_wire::MAX_DETECTIONS
            ));
        }
        if !(self.rate.is_finite() && self.rate > 0.0 && self.rate <= 1000.0) {
            p.push(format!("--rate {}: must be in (0, 1000] Hz", self.rate));
        }
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 10_000.0) {
            p.push(format!("--speed {}: must be in (0, 10000]", self.speed));
        }
        if Method::parse(&self.method).is_none() {
            p.push(format!(
                "--method {:?}: expected one of {}",
                self.method,
                Method::NAMES
            ));
        }
        if !(self.health_interval_s.is_finite() && self.health_interval_s > 0.0) {
            p.push(format!(
                "--health-interval-s {}: must be > 0",
                self.health_interval_s
            ));
        }
        if !(self.slack_ms.is_finite() && self.slack_ms >= 0.0) {
            p.push(format!("--slack-ms {}: must be ≥ 0", self.slack_ms));
        }
        if self.restart_initial_ms == 0 || self.restart_max_ms < self.restart_initial_ms {
            p.push(format!(
                "--restart-initial-ms {} / --restart-max-ms {}: need 0 < initial ≤ max",
                self.restart_initial_ms, self.restart_max_ms
            ));
        }
        if !(self.restart_window_s.is_finite() && self.restart_window_s > 0.0) {
            p.push(format!(
                "--restart-window-s {}: must be > 0",
                self.restart_window_s
            ));
        }
        p
    }

    fn policy(&self) -> RestartPolicy {
        RestartPolicy {
            restart: Restart::Always,
            initial_backoff: Duration::from_millis(self.restart_initial_ms),
            max_backoff: Duration::from_millis(self.restart_max_ms),
            max_restarts: self.restart_limit,
            window: Duration::from_secs_f64(self.restart_window_s),
        }
    }
}

/// One child of the deployment, as written to `children.json`.
#[derive(Debug, Clone, Serialize)]
pub struct ChildRow {
    /// Its name (`tracker`, `synth-driver-<sensor>`, …).
    pub name: String,
    /// Its pid while it runs.
    pub pid: Option<u32>,
    /// Restarts so far.
    pub restarts: u32,
}

#[derive(Serialize)]
struct ChildrenFile<'a> {
    supervisor_pid: u32,
    iceoryx2_prefix: &'a str,
    iceoryx2_root: &'a Path,
    anchor_mono_ns: i64,
    anchor_stamp_ns: i64,
    speed: f64,
    children: Vec<ChildRow>,
}

/// A running live deployment: the supervisor and what its children share.
pub struct Deployment {
    /// The supervisor of every child.
    pub sup: Supervisor,
    /// The tracker's id.
    pub tracker: ChildId,
    /// Each sensor's name and its driver's id.
    pub drivers: Vec<(String, ChildId)>,
    /// The output folder (absolute).
    pub out: PathBuf,
    /// The iceoryx2 prefix.
    pub prefix: String,
    /// The iceoryx2 root folder.
    pub root: PathBuf,
    /// Whether this deployment created the root (then it removes it at the end).
    root_created: bool,
    /// The iceoryx2 configuration every child uses.
    pub ipc: iceoryx2::config::Config,
    /// The deployment's clock: `(anchor_mono_ns, anchor_stamp_ns, speed)`.
    pub anchor: (i64, i64, f64),
    /// Arguments every child gets (iceoryx2, site, config folder).
    pub common: Vec<String>,
    /// The binary.
    pub exe: PathBuf,
    /// The log folder.
    pub logs: PathBuf,
    /// The sensors' frame rate, Hz.
    pub rate: f64,
    /// Restart policy of every child.
    pub policy: RestartPolicy,
    /// Each driver's base arguments (without fault options), by sensor.
    pub driver_args: Vec<Vec<String>>,
}

impl Deployment {
    /// Checks everything, then starts the tracker and the drivers. Nothing is started when a
    /// check fails.
    pub fn start(config_dir: &Path, args: &DeployArgs) -> Result<Self> {
        let problems = args.problems();
        if !problems.is_empty() {
            bail!("nothing was started:\n  - {}", problems.join("\n  - "));
        }
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("creating {}", args.out.display()))?;
        let out = args.out.canonicalize().context("output folder")?;
        let logs = out.join("logs");
        std::fs::create_dir_all(&logs).context("creating the log folder")?;
        // The configuration the children read.
        let cfg_dir = match args.sensors {
            Some(n) => {
                let d = out.join("config");
                std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
                std::fs::write(d.join("sensors.toml"), sensors_toml(n, "roadfuse serve"))
                    .context("writing the deployment's sensors.toml")?;
                for f in [
                    "tracker.toml",
                    "methods.toml",
                    "runtime.toml",
                    "iceoryx2.toml",
                ] {
                    let from = config_dir.join(f);
                    if from.is_file() {
                        std::fs::copy(&from, d.join(f))
                            .with_context(|| format!("copying {}", from.display()))?;
                    } else {
                        let _ = std::fs::remove_file(d.join(f));
                    }
                }
                d
            }
            None => config_dir
                .canonicalize()
                .with_context(|| format!("configuration folder {}", config_dir.display()))?,
        };
        let loaded = crate::load(&cfg_dir)?;
        let method = Method::parse(&args.method).context("method")?;
        let cfg = loaded.resolve(method, &args.tune)?;
        let sensors: Vec<String> = cfg
            .sensors
            .iter()
            .filter(|s| s.enabled)
            .map(|s| s.name.clone())
            .collect();
        let cfg_path = args
            .iceoryx2_config
            .clone()
            .unwrap_or_else(|| cfg_dir.join("iceoryx2.toml"));
        let dep = IpcDeployment::prepare(
            args.iceoryx2_root.as_deref(),
            args.iceoryx2_prefix.as_deref(),
        )
        .context("preparing the iceoryx2 deployment")?;
        let root = dep.root.path.clone();
        let prefix = dep.prefix.clone();
        let ipc = ipc_config(&cfg_path, Some(&prefix), Some(&root))
            .with_context(|| format!("loading {}", cfg_path.display()))?;
        let exe = std::env::current_exe().context("locating the roadfuse binary")?;
        let s = |p: &Path| p.display().to_string();
        let common = vec![
            "--iceoryx2-config".to_owned(),
            s(&cfg_path),
            "--iceoryx2-prefix".into(),
            prefix.clone(),
            "--iceoryx2-root".into(),
            s(&root),
            "--site".into(),
            args.site.clone(),
            "--config-dir".into(),
            s(&cfg_dir),
        ];
        // The deployment's clock: sample time = the wall clock in whole seconds, 1 s from now
        // (time for every process to start), running `speed` × the wall clock.
        let unix_s = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as i64);
        let anchor = (
            roadfuse_runtime::clock::monotonic_ns() + 1_000_000_000,
            (unix_s + 1) * 1_000_000_000,
            args.speed,
        );
        let step_ms = 1000.0 / args.rate;
        let mut t_args = vec![
            "tracker".to_owned(),
            "--out".into(),
            s(&out),
            "--run".into(),
            "live".into(),
            "--method".into(),
            args.method.clone(),
            "--tune".into(),
            args.tune.clone(),
            "--realtime".into(),
            args.speed.to_string(),
            "--slack-ms".into(),
            args.slack_ms.to_string(),
            "--step-ms".into(),
            step_ms.to_string(),
            "--health-interval-s".into(),
            args.health_interval_s.to_string(),
        ];
        t_args.extend(common.iter().cloned());
        let driver_args: Vec<Vec<String>> = sensors
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let mut d = vec![
                    "synth-driver".to_owned(),
                    "--live".into(),
                    "--sensor".into(),
                    name.clone(),
                    "--targets".into(),
                    args.targets.to_string(),
                    "--rate-hz".into(),
                    args.rate.to_string(),
                    "--seed".into(),
                    (i + 1).to_string(),
                    "--realtime".into(),
                    args.speed.to_string(),
                    "--anchor-mono-ns".into(),
                    anchor.0.to_string(),
                    "--anchor-stamp-ns".into(),
                    anchor.1.to_string(),
                    "--counters".into(),
                    s(&out.join(format!("driver_{name}.txt"))),
                ];
                d.extend(common.iter().cloned());
                d
            })
            .collect();
        let policy = args.policy();
        let mut sup = Supervisor::new();
        sup.set_drop_grace(GRACE);
        let spawn = |sup: &mut Supervisor, name: &str, a: &[String]| {
            sup.spawn(
                child(&exe, name, a, &logs)
                    .policy(policy)
                    .on_exit(cleanup_hook(ipc.clone())),
            )
        };
        let tracker = spawn(&mut sup, "tracker", &t_args)?;
        let mut drivers = Vec::new();
        for (name, a) in sensors.iter().zip(&driver_args) {
            drivers.push((
                name.clone(),
                spawn(&mut sup, &format!("synth-driver-{name}"), a)?,
            ));
        }
        let d = Self {
            sup,
            tracker,
            drivers,
            out,
            prefix,
            root,
            root_created: dep.root.created,
            ipc,
            anchor,
            common,
            exe,
            logs,
            rate: args.rate,
            policy,
            driver_args,
        };
        d.write_children()?;
        Ok(d)
    }

    /// Starts one more supervised child of this binary (`roadfuse <args>` + the common
    /// arguments), with the deployment's restart policy.
    pub fn add_child(&mut self, name: &str, args: &[String]) -> Result<ChildId> {
        let mut a = args.to_vec();
        a.extend(self.common.iter().cloned());
        let id = self.sup.spawn(
            child(&self.exe, name, &a, &self.logs)
                .policy(self.policy)
                .on_exit(cleanup_hook(self.ipc.clone())),
        )?;
        self.write_children()?;
        Ok(id)
    }

    /// The sample time now on the deployment's clock, ns.
    pub fn sample_now_ns(&self) -> i64 {
        let (m0, s0, speed) = self.anchor;
        let now = roadfuse_runtime::clock::monotonic_ns();
        s0 + ((now - m0) as f64 * speed) as i64
    }

    /// The children, with their pids and restarts.
    pub fn children(&self) -> Vec<ChildRow> {
        self.sup
            .ids()
            .map(|id| ChildRow {
                name: self.sup.name(id).unwrap_or("?").to_owned(),
                pid: self.sup.pid(id),
                restarts: self.sup.restarts(id),
            })
            .collect()
    }

    fn write_children(&self) -> Result<()> {
        let file = ChildrenFile {
            supervisor_pid: std::process::id(),
            iceoryx2_prefix: &self.prefix,
            iceoryx2_root: &self.root,
            anchor_mono_ns: self.anchor.0,
            anchor_stamp_ns: self.anchor.1,
            speed: self.anchor.2,
            children: self.children(),
        };
        let path = self.out.join("children.json");
        let tmp = self.out.join("children.json.tmp");
        std::fs::write(
            &tmp,
            serde_json::to_vec_pretty(&file).context("serialising children.json")?,
        )
        .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("writing {}", path.display()))
    }

    /// The supervisor's events since the last call (children.json rewritten on every start).
    pub fn poll(&mut self) -> Vec<Event> {
        let events = self.sup.poll();
        if events
            .iter()
            .any(|e| matches!(e.kind, EventKind::Started { .. }))
            && let Err(e) = self.write_children()
        {
            tracing::warn!("{e:#}");
        }
        events
    }

    /// The tracker's newest health snapshot, if it wrote one.
    pub fn status(&self) -> Option<Status> {
        read_status(&status_path(&self.out, "live")).ok()
    }

    /// Stops every child (SIGTERM, SIGKILL after the grace period) and removes the
    /// deployment's iceoryx2 files: those of its prefix in /dev/shm and, when this deployment
    /// created the root folder, the folder (otherwise the root's entries of the prefix and the
    /// prefix file). Returns the last events and what was left behind before the removal.
    pub fn stop(mut self) -> (Vec<Event>, Vec<String>) {
        let events = self.sup.terminate_all(GRACE);
        let _ = self.write_children();
        cleanup_dead_nodes(&self.ipc);
        let mut left: Vec<String> = remove_prefix_files(&self.prefix)
            .into_iter()
            .filter(|n| !n.ends_with(".global_mgmt"))
            .collect();
        if self.root_created {
            let _ = std::fs::remove_dir_all(&self.root);
        } else {
            let _ = std::fs::remove_file(self.root.join(PREFIX_FILE));
            left.extend(remove_named(&self.root, &self.prefix));
        }
        (events, left)
    }
}

/// Removes every entry under `dir` (recursively) whose name starts with `prefix`; returns the
/// names removed.
fn remove_named(dir: &Path, prefix: &str) -> Vec<String> {
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return removed;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let path = e.path();
        if name.starts_with(prefix) {
            let ok = if path.is_dir() {
                std::fs::remove_dir_all(&path).is_ok()
            } else {
                std::fs::remove_file(&path).is_ok()
            };
            if ok {
                removed.push(name);
            }
        } else if path.is_dir() {
            removed.extend(remove_named(&path, prefix));
        }
    }
    removed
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
    let mut dep = Deployment::start(config_dir, &args.deploy)?;
    println!(
        "roadfuse serve: tracker + {} live driver(s) at {} Hz, speed ×{}, iceoryx2 prefix {}, root {}; pids in {}",
        dep.drivers.len(),
        dep.rate,
        args.deploy.speed,
        dep.prefix,
        dep.root.display(),
        dep.out.join("children.json").display()
    );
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
