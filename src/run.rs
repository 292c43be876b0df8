//! `roadfuse run`: replays dataset runs through the real pipeline. For every run it starts the
//! tracker and the drivers of the method's sensors as child processes (this same binary, with
//! the `tracker`, `radar-driver` and `cv-bridge` subcommands), over iceoryx2 with a prefix and
//! root folder of its own, waits for them, forwards Ctrl-C/SIGTERM for a clean shutdown (track
//! log and histograms are still flushed), reports a failing child with its exit status and the
//! last lines of its log, and removes the run's iceoryx2 files afterwards.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use roadfuse_data::manifest::{Manifest, Split};
use roadfuse_data::sim::ensure_default_scenario;
use roadfuse_fusion::config::{Method, SensorKind};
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
    /// The iceoryx2 configuration file.
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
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
            iceoryx2_config: PathBuf::from("config/iceoryx2.toml"),
            lidar_delay_ms: 0.0,
        }
    }
}

/// One child process of a run (also of `roadfuse bench pipeline`).
pub(crate) struct Proc {
    pub(crate) name: String,
    pub(crate) child: Child,
    pub(crate) log: PathBuf,
}

/// The last `n` lines of a child's log, starting at its `Error:` line when it has one.
pub(crate) fn last_lines(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let from = lines
        .iter()
        .rposition(|l| l.starts_with("Error:"))
        .unwrap_or(lines.len().saturating_sub(n));
    lines[from..lines.len().min(from + n)].join("\n")
}

pub(crate) fn terminate(procs: &mut [Proc]) {
    for p in procs.iter_mut() {
        if let Ok(None) = p.child.try_wait() {
            // SAFETY: plain kill(2) on our own child's pid.
            unsafe {
                libc::kill(p.child.id() as i32, libc::SIGTERM);
            }
        }
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    for p in procs.iter_mut() {
        while matches!(p.child.try_wait(), Ok(None)) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if matches!(p.child.try_wait(), Ok(None)) {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
    }
}

pub(crate) fn spawn(exe: &Path, name: &str, args: &[String], logs: &Path) -> Result<Proc> {
    let log = logs.join(format!("{name}.log"));
    let out = std::fs::File::create(&log).with_context(|| format!("creating {}", log.display()))?;
    let err = out.try_clone().context("log file handle")?;
    let child = Command::new(exe)
        .args(args)
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
        )
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {name} ({})", exe.display()))?;
    Ok(Proc {
        name: name.to_owned(),
        child,
        log,
    })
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
    if let Some(s) = args.realtime
        && !(s.is_finite() && s > 0.0)
    {
        bail!("--realtime {s}: the speed factor must be > 0");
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
        let prefix = format!("rf{}r{i}_", std::process::id());
        let root = std::env::temp_dir().join(format!("roadfuse-iox-{}-{i}", std::process::id()));
        let mut common = vec![
            "--iceoryx2-config".to_owned(),
            args.iceoryx2_config.display().to_string(),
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
                let first = first_stamp_ns(&dataset, run_name, &cfg, theta.as_deref())?;
                let mono = roadfuse_runtime::clock::monotonic_ns() + 1_000_000_000;
                vec![
                    "--anchor-mono-ns".to_owned(),
                    mono.to_string(),
                    "--anchor-stamp-ns".to_owned(),
                    first.to_string(),
                ]
            }
            None => Vec::new(),
        };
        println!(
            "  {run_name}: iceoryx2 prefix {prefix}, root {}",
            root.display()
        );
        let started = Instant::now();
        let mut procs = Vec::new();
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
        procs.push(spawn(&exe, &format!("{run_name}-tracker"), &targs, &logs)?);
        for s in cfg.sensors.iter().filter(|s| s.enabled) {
            let (sub, extra): (&str, Vec<String>) = match s.kind {
                SensorKind::Radar => (
                    "radar-driver",
                    theta
                        .iter()
                        .flat_map(|p| ["--calibration".to_owned(), p.display().to_string()])
                        .collect(),
                ),
                SensorKind::Lidar => (
                    "cv-bridge",
                    vec![
                        "--extra-delay-ms".to_owned(),
                        args.lidar_delay_ms.to_string(),
                    ],
                ),
                SensorKind::Other => bail!(
                    "sensor {:?} of kind other has no driver in this tool",
                    s.name
                ),
            };
            let mut dargs = vec![
                sub.to_owned(),
                "--dataset".to_owned(),
                dataset.display().to_string(),
                "--run".to_owned(),
                run_name.clone(),
                "--sensor".to_owned(),
                s.name.clone(),
            ];
            dargs.extend(extra);
            dargs.extend(anchor.iter().cloned());
            dargs.extend(common.iter().cloned());
            procs.push(spawn(
                &exe,
                &format!("{run_name}-{sub}-{}", s.name),
                &dargs,
                &logs,
            )?);
        }
        // Wait for all; a failing child stops the run.
        let mut failure: Option<String> = None;
        let mut interrupted = false;
        loop {
            if stop.load(Ordering::SeqCst) && !interrupted {
                interrupted = true;
                eprintln!(
                    "roadfuse run: stopping (signal received); the tracker flushes its outputs"
                );
                terminate(&mut procs);
            }
            let mut running = 0;
            for p in procs.iter_mut() {
                match p.child.try_wait() {
                    Ok(None) => running += 1,
                    Ok(Some(st)) if !st.success() && failure.is_none() && !interrupted => {
                        failure = Some(format!(
                            "{} failed with {st}; last lines of {}:\n{}",
                            p.name,
                            p.log.display(),
                            last_lines(&p.log, 15)
                        ));
                    }
                    _ => {}
                }
            }
            if failure.is_some() {
                terminate(&mut procs);
                break;
            }
            if running == 0 {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let left = cleanup(&prefix, &root, &args.iceoryx2_config);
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
