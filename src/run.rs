//! `roadfuse run`: replays dataset runs through the real pipeline. For every run it starts the
//! tracker and the drivers of the method's sensors as child processes (this same binary, with
//! the `tracker`, `radar-driver` and `cv-bridge` subcommands), over iceoryx2 with a prefix and
//! root folder of its own, waits for them, forwards Ctrl-C/SIGTERM for a clean shutdown (track
//! log and histograms are still flushed), reports a failing child with its exit status and the
//! last lines of its log, and removes the run's iceoryx2 files afterwards.
//!
//! Everything is checked before anything is spawned: the method, the options, the dataset and
//! its runs, the calibration file, the iceoryx2 configuration, and the driver of every sensor
//! of the method (a sensor this tool cannot drive is refused with its name, and nothing runs).
//!
//! The children run under the [`roadfuse_launcher::Supervisor`]: each in a process group of its
//! own and killed by the kernel if `run` dies (SIGKILL of `run` leaves no child behind), each
//! exit followed by the removal of dead nodes' iceoryx2 resources.
//!
//! **Why a failed child ends the run (and is not restarted).** A replay is a batch job whose
//! output must be complete: a restarted driver would replay its recording from the start into a
//! tracker that has moved on, and a restarted tracker would write a track log missing the steps
//! before its crash. Either would give a result that looks finished but is not. So in replay the
//! restart policy is "never", and the first child that fails ends that run cleanly: every other
//! child is terminated (SIGTERM, then SIGKILL after a grace period), the run's iceoryx2
//! resources are removed, and the failure is reported with its exit status and log tail. A live
//! deployment, which must keep running, is `roadfuse serve` (restart with back-off instead).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use roadfuse_data::manifest::{Manifest, Split};
use roadfuse_data::sim::ensure_default_scenario;
use roadfuse_fusion::config::{Method, SensorKind};
use roadfuse_launcher::{ChildSpec, EventKind, Exit, RestartPolicy, Supervisor, last_lines};
use roadfuse_runtime::secure;
use roadfuse_runtime::transport::{cleanup_dead_nodes, ipc_config, remove_prefix_files};

use crate::{Loaded, load};

/// Options of `roadfuse run`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// Dataset folder (default: the bundled default scenario).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Only this run.
    #[arg(long, conflicts_with = "all")]
    pub run: Option<String>,
    /// Every run of the dataset, calibration split included (default: the evaluation runs).
    #[arg(long)]
    pub all: bool,
    /// Method preset: lidar, radar, sekf, aekf.
    #[arg(long, default_value = "aekf")]
    pub method: String,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Real-time mode: drivers pace frames by their stamps, the scheduler fires steps at their
    /// deadlines; `--realtime` alone is 1× real time, `--realtime=4` four times faster.
    #[arg(long, num_args = 0..=1, default_missing_value = "1.0")]
    pub realtime: Option<f64>,
    /// Radar calibration θ (default: `<dataset>/calibration.toml`, else the simulator's
    /// `truth/calibration.toml`, else none).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Output folder: track logs, latency files, process logs.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// The iceoryx2 configuration file (default: `<config-dir>/iceoryx2.toml`).
    #[arg(long)]
    pub iceoryx2_config: Option<PathBuf>,
    /// Fault injection: extra delay of every LiDAR frame in real time, ms.
    #[arg(long, default_value_t = 0.0, hide = true)]
    pub lidar_delay_ms: f64,
}

impl RunArgs {
    /// The default job: the default scenario's evaluation runs, AEKF, replay, into `out/`.
    pub fn default_job() -> Self {
        Self {
            dataset: None,
            run: None,
            all: false,
            method: "aekf".into(),
            tune: "full".into(),
            realtime: None,
            calibration: None,
            out: PathBuf::from("out"),
            iceoryx2_config: None,
            lidar_delay_ms: 0.0,
        }
    }
}

/// How long children get between SIGTERM and SIGKILL when a run stops.
pub(crate) const GRACE: Duration = Duration::from_secs(5);

/// A child of this binary: `roadfuse <args>`, logging to `<logs>/<name>.log`, with `RUST_LOG`
/// passed on (default info).
pub(crate) fn child(exe: &Path, name: &str, args: &[String], logs: &Path) -> ChildSpec {
    ChildSpec::new(name, exe, logs.join(format!("{name}.log")))
        .args(args)
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
        )
}

/// The exit hook of every child of a deployment: remove the iceoryx2 resources of dead nodes
/// (the exited child's, if it could not remove them itself), before any restart.
pub(crate) fn cleanup_hook(cfg: iceoryx2::config::Config) -> impl FnMut(&str, &Exit) + 'static {
    move |name, exit| {
        let n = cleanup_dead_nodes(&cfg);
        if n > 0 {
            tracing::debug!(
                child = name,
                pid = exit.pid,
                nodes = n,
                "removed the iceoryx2 resources of dead nodes"
            );
        }
    }
}

/// Removes every file this run's prefix left in /dev/shm and the run's iceoryx2 root folder.
/// Returns what was left behind before the removal (empty after a clean run).
pub(crate) fn cleanup(prefix: &str, root: &Path, cfg_path: &Path) -> Vec<String> {
    if let Ok(cfg) = ipc_config(cfg_path, Some(prefix), Some(root)) {
        cleanup_dead_nodes(&cfg);
    }
    // iceoryx2 keeps a per-prefix management segment after its last node exits; anything else
    // left under this run's prefix is reported.
    let left: Vec<String> = remove_prefix_files(prefix)
        .into_iter()
        .filter(|n| !n.ends_with(".global_mgmt"))
        .collect();
    let _ = std::fs::remove_dir_all(root);
    left
}

/// Counters written by the tracker process (`key = value` lines).
pub fn read_counters(path: &Path) -> Result<BTreeMap<String, String>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(text
        .lines()
        .filter_map(|l| l.split_once(" = "))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect())
}

/// The earliest frame stamp of a run over the method's sensors (after calibration), for the
/// shared real-time anchor.
fn first_stamp_ns(
    dataset: &Path,
    run: &str,
    cfg: &roadfuse_fusion::TrackerConfig,
    theta: Option<&Path>,
) -> Result<i64> {
    let theta = match theta {
        Some(p) => crate::experiment::read_calibration(p)?,
        None => Default::default(),
    };
    let mut first = i64::MAX;
    for s in cfg.sensors.iter().filter(|s| s.enabled) {
        let frames = match s.kind {
            SensorKind::Radar => {
                roadfuse_pipeline::driver::radar_frames(dataset, run, theta, s.id)?.0
            }
            _ => roadfuse_pipeline::driver::cv_frames(dataset, run, &Default::default(), s.id)?.0,
        };
        if let Some(f) = frames.first() {
            first = first.min(f.stamp_ns);
        }
    }
    Ok(if first == i64::MAX { 0 } else { first })
}

/// A sensor's driver process: the subcommand and its sensor-specific arguments.
fn driver_of(
    s: &roadfuse_fusion::config::SensorConfig,
    theta: Option<&Path>,
    lidar_delay_ms: f64,
) -> Result<(&'static str, Vec<String>), String> {
    match s.kind {
        SensorKind::Radar => Ok((
            "radar-driver",
            theta
                .iter()
                .flat_map(|p| ["--calibration".to_owned(), p.display().to_string()])
                .collect(),
        )),
        SensorKind::Lidar => Ok((
            "cv-bridge",
            vec!["--extra-delay-ms".to_owned(), lidar_delay_ms.to_string()],
        )),
        SensorKind::Other => Err(format!(
            "sensor {:?} (id {}) is of kind \"other\": roadfuse run has no driver for it (disable it in sensors.toml or use a method without it)",
            s.name, s.id
        )),
    }
}

/// Runs `roadfuse run`.
pub fn run(config_dir: &Path, args: &RunArgs) -> Result<()> {
    let loaded: Loaded = load(config_dir)?;
    let Some(method) = Method::parse(&args.method) else {
        bail!(
            "--method {:?}: expected one of {}",
            args.method,
            Method::NAMES
        );
    };
    let cfg = loaded.resolve(method, &args.tune)?;
    let mut problems = Vec::new();
    if let Some(s) = args.realtime
        && !(s.is_finite() && s > 0.0)
    {
        problems.push(format!("--realtime {s}: the speed factor must be > 0"));
    }
    if !(args.lidar_delay_ms.is_finite() && args.lidar_delay_ms >= 0.0) {
        problems.push(format!(
            "--lidar-delay-ms {}: must be finite and ≥ 0",
            args.lidar_delay_ms
        ));
    }
    // Every sensor's driver, before anything is started.
    for s in cfg.sensors.iter().filter(|s| s.enabled) {
        if let Err(e) = driver_of(s, None, args.lidar_delay_ms) {
            problems.push(e);
        }
    }
    let ipc_path = args
        .iceoryx2_config
        .clone()
        .unwrap_or_else(|| config_dir.join("iceoryx2.toml"));
    if let Err(e) = ipc_config(&ipc_path, None, None) {
        problems.push(format!("--iceoryx2-config: {e}"));
    }
    if !problems.is_empty() {
        bail!(
            "roadfuse run: nothing was started:\n  - {}",
            problems.join("\n  - ")
        );
    }
    let dataset = match &args.dataset {
        Some(d) => d.clone(),
        None => {
            let cache = crate::replay::cache_dir();
            let (dir, generated) = ensure_default_scenario(&cache, 2).with_context(|| {
                format!("preparing the default scenario in {}", cache.display())
            })?;
            println!(
                "default scenario: {} ({})",
                dir.display(),
                if generated.is_some() {
                    "generated now"
                } else {
                    "cached"
                }
            );
            dir
        }
    };
    let manifest =
        Manifest::load(&dataset).with_context(|| format!("loading {}", dataset.display()))?;
    let runs: Vec<String> = match &args.run {
        Some(r) => {
            if !manifest.runs.iter().any(|x| &x.name == r) {
                bail!("no run {r:?} in {}", dataset.display());
            }
            vec![r.clone()]
        }
        None => manifest
            .runs
            .iter()
            .filter(|r| args.all || r.split == Split::Evaluation)
            .map(|r| r.name.clone())
            .collect(),
    };
    let theta = crate::experiment::find_calibration(&dataset, args.calibration.as_deref());
    if let Some(t) = &theta {
        crate::experiment::read_calibration(t).context("--calibration")?;
    }
    // The drivers again, now with the calibration file found for the dataset.
    let drivers: Vec<(String, (&str, Vec<String>))> = cfg
        .sensors
        .iter()
        .filter(|s| s.enabled)
        .map(|s| driver_of(s, theta.as_deref(), args.lidar_delay_ms).map(|d| (s.name.clone(), d)))
        .collect::<Result<_, String>>()
        .map_err(anyhow::Error::msg)?;
    // Real time: the run's first stamps, read before any process starts.
    let firsts: Vec<i64> = match args.realtime {
        Some(_) => runs
            .iter()
            .map(|r| first_stamp_ns(&dataset, r, &cfg, theta.as_deref()))
            .collect::<Result<_>>()?,
        None => vec![0; runs.len()],
    };
    let exe = std::env::current_exe().context("locating the roadfuse binary")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let out = args.out.canonicalize().context("output folder")?;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).context("creating the log folder")?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the signal handler")?;
    }
    println!(
        "roadfuse run: {} run(s) of {}, method {method}, tune {}, {}",
        runs.len(),
        dataset.display(),
        args.tune,
        match args.realtime {
            Some(s) => format!("real time ×{s}"),
            None => "replay (as fast as the tracker takes frames)".into(),
        }
    );
    println!(
        "  radar calibration: {}",
        match &theta {
            None => "none (radar positions and clock uncorrected)".into(),
            Some(p) if p.parent().is_some_and(|d| d.ends_with("truth")) => format!(
                "{} (the simulator's true θ; `roadfuse calibrate` writes the dataset's own)",
                p.display()
            ),
            Some(p) => p.display().to_string(),
        }
    );
    let site = "rf";
    for (i, run_name) in runs.iter().enumerate() {
        // A root of the run's own inside this user's checked default root (never a folder
        // another user could have planted), and a random prefix stored in it.
        let root = secure::job_root(&format!("run-{}-{i}", std::process::id()))
            .with_context(|| format!("the iceoryx2 root of {run_name}"))?;
        secure::prepare_root(&root).with_context(|| format!("the iceoryx2 root of {run_name}"))?;
        let prefix = secure::deployment_prefix(&root, None)
            .with_context(|| format!("the iceoryx2 prefix of {run_name}"))?;
        let ipc = ipc_config(&ipc_path, Some(&prefix), Some(&root))
            .with_context(|| format!("iceoryx2 configuration for {run_name}"))?;
        let mut common = vec![
            "--iceoryx2-config".to_owned(),
            ipc_path.display().to_string(),
            "--iceoryx2-prefix".to_owned(),
            prefix.clone(),
            "--iceoryx2-root".to_owned(),
            root.display().to_string(),
            "--site".to_owned(),
            site.to_owned(),
            "--config-dir".to_owned(),
            config_dir.display().to_string(),
        ];
        let realtime: Vec<String> = args
            .realtime
            .map(|s| vec!["--realtime".to_owned(), s.to_string()])
            .unwrap_or_default();
        common.extend(realtime.iter().cloned());
        // Real time: one pacing anchor for all drivers, the run's earliest frame due 1 s from
        // now (time for every process to start and connect).
        let anchor: Vec<String> = match args.realtime {
            Some(_) => {
                let mono = roadfuse_runtime::clock::monotonic_ns() + 1_000_000_000;
                vec![
                    "--anchor-mono-ns".to_owned(),
                    mono.to_string(),
                    "--anchor-stamp-ns".to_owned(),
                    firsts[i].to_string(),
                ]
            }
            None => Vec::new(),
        };
        println!(
            "  {run_name}: iceoryx2 prefix {prefix}, root {}",
            root.display()
        );
        let started = Instant::now();
        let mut specs = Vec::new();
        let mut targs = vec![
            "tracker".to_owned(),
            "--out".to_owned(),
            out.display().to_string(),
            "--run".to_owned(),
            run_name.clone(),
            "--method".to_owned(),
            method.name().to_owned(),
            "--tune".to_owned(),
            args.tune.clone(),
        ];
        targs.extend(common.iter().cloned());
        specs.push(child(&exe, &format!("{run_name}-tracker"), &targs, &logs));
        for (sensor, (sub, extra)) in &drivers {
            let mut dargs = vec![
                (*sub).to_owned(),
                "--dataset".to_owned(),
                dataset.display().to_string(),
                "--run".to_owned(),
                run_name.clone(),
                "--sensor".to_owned(),
                sensor.clone(),
            ];
            dargs.extend(extra.iter().cloned());
            dargs.extend(anchor.iter().cloned());
            dargs.extend(common.iter().cloned());
            specs.push(child(
                &exe,
                &format!("{run_name}-{sub}-{sensor}"),
                &dargs,
                &logs,
            ));
        }
        let (failure, interrupted) = supervise_batch(specs, &ipc, &stop);
        let left = cleanup(&prefix, &root, &ipc_path);
        if let Some(f) = failure {
            bail!("run {run_name}: {f}");
        }
        if !left.is_empty() {
            eprintln!(
                "roadfuse run: warning: {} iceoryx2 file(s) were left by {run_name} and removed",
                left.len()
            );
        }
        let counters = read_counters(&out.join(format!("counters_{run_name}.txt")))?;
        let get = |k: &str| counters.get(k).map_or("?", String::as_str);
        let sensors: Vec<String> = cfg
            .sensors
            .iter()
            .filter(|s| s.enabled)
            .map(|s| {
                format!(
                    "{} {} received / {} accepted / {} late",
                    s.name,
                    get(&format!("received.{}", s.name)),
                    get(&format!("accepted.{}", s.name)),
                    get(&format!("late.{}", s.name))
                )
            })
            .collect();
        println!(
            "\n{run_name}: {} steps, {} confirmed tracks, {:.1} s wall; {}",
            get("steps"),
            get("confirmed_tracks"),
            started.elapsed().as_secs_f64(),
            sensors.join("; ")
        );
        let lat = out.join(format!("latency_{run_name}"));
        print!(
            "{}",
            std::fs::read_to_string(lat.join("table.txt")).unwrap_or_default()
        );
        println!(
            "  outputs: {}, {}/ (.hgrm, .hlog), logs in {}",
            roadfuse_pipeline::tracker_node::track_log_path(&out, run_name).display(),
            lat.display(),
            logs.display()
        );
        if interrupted {
            bail!("interrupted by a signal after {run_name}");
        }
    }
    Ok(())
}

/// Starts `specs` under a supervisor (never restarted, dead nodes' resources removed after
/// each exit) and waits for all of them. The first failure, or `stop`, terminates the others.
/// Returns the failure (name, status, log tail) and whether `stop` ended the run.
fn supervise_batch(
    specs: Vec<ChildSpec>,
    ipc: &iceoryx2::config::Config,
    stop: &AtomicBool,
) -> (Option<String>, bool) {
    let mut sup = Supervisor::new();
    sup.set_drop_grace(GRACE);
    let mut failure: Option<String> = None;
    for spec in specs {
        let spec = spec
            .policy(RestartPolicy::never())
            .on_exit(cleanup_hook(ipc.clone()));
        if let Err(e) = sup.spawn(spec) {
            failure = Some(format!("{e}"));
            break;
        }
    }
    let mut interrupted = false;
    while failure.is_none() {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            eprintln!("roadfuse run: stopping (signal received); the tracker flushes its outputs");
            break;
        }
        let events = sup.poll();
        note_failure(events, &mut failure, interrupted, &sup);
        if sup.settled() {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let events = sup.terminate_all(GRACE);
    note_failure(events, &mut failure, interrupted, &sup);
    (failure, interrupted)
}

/// Keeps the first failed exit among `events` (unless a stop was requested) in `failure`.
fn note_failure(
    events: Vec<roadfuse_launcher::Event>,
    failure: &mut Option<String>,
    interrupted: bool,
    sup: &Supervisor,
) {
    for ev in events {
        tracing::debug!("{ev}");
        if let EventKind::Exited(x) = &ev.kind
            && !x.status.success()
            && failure.is_none()
            && !interrupted
        {
            let log = sup.log_path(ev.child).unwrap_or(Path::new("?"));
            *failure = Some(format!(
                "{} failed with {}; last lines of {}:\n{}",
                ev.name,
                x.status,
                log.display(),
                last_lines(log, 15)
            ));
        }
    }
}
