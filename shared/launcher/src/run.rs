//! A batch of dataset runs through the real pipeline (`roadfuse run`). For every run it starts
//! the tracker and the drivers of the method's sensors as child processes (the `tracker`,
//! `radar-driver` and `cv-bridge` subcommands of the binary), over iceoryx2 with a prefix and
//! root folder of its own, waits for them, stops them cleanly when asked (track log and
//! histograms are still flushed), reports a failing child with its exit status and the last
//! lines of its log, and removes the run's iceoryx2 files afterwards.
//!
//! Everything is checked before anything is spawned ([`check`], [`RunBatch::plan`]): the method,
//! the options, the iceoryx2 configuration, the runs of the dataset, and the driver of every
//! sensor of the method (a sensor this tool cannot drive is refused with its name, and nothing
//! runs).
//!
//! **Why a failed child ends the run (and is not restarted).** A replay is a batch job whose
//! output must be complete: a restarted driver would replay its recording from the start into a
//! tracker that has moved on, and a restarted tracker would write a track log missing the steps
//! before its crash. Either would give a result that looks finished but is not. So in replay the
//! restart policy is "never", and the first child that fails ends that run cleanly: every other
//! child is terminated (SIGTERM, then SIGKILL after a grace period), the run's iceoryx2
//! resources are removed, and the failure is reported with its exit status and log tail. A live
//! deployment, which must keep running, is [`crate::serve`] (restart with back-off instead).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use roadfuse_data::manifest::{Manifest, Split};
use roadfuse_data::transform::RadarCalibration;
use roadfuse_fusion::TrackerConfig;
use roadfuse_fusion::config::{Method, SensorSpec};
use roadfuse_pipeline::nodes::radar_driver;
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::secure;
use roadfuse_runtime::transport::ipc_config;

use crate::children::{
    GRACE, child, cleanup, cleanup_hook, external_args, external_label, read_counters,
};
use crate::{ChildSpec, Event, EventKind, LaunchError, RestartPolicy, Supervisor, last_lines};

/// Options of a replay.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Method preset: lidar, radar, sekf, aekf.
    pub method: String,
    /// Parameter tune from methods.toml.
    pub tune: String,
    /// Real-time speed factor (`None`: replay as fast as the tracker takes frames).
    pub realtime: Option<f64>,
    /// Fault injection: extra delay of every LiDAR frame in real time, ms.
    pub lidar_delay_ms: f64,
    /// The iceoryx2 configuration file.
    pub iceoryx2_config: PathBuf,
    /// Record each run to `<dir>/<run>.mcap` with a `record` child (issue 17).
    pub record: Option<PathBuf>,
    /// Serve the Foxglove live view of each run on this port of 127.0.0.1 (0: any free port,
    /// written to `<out>/view_port_<run>.txt`) with a `view` child.
    pub view: Option<u16>,
}

/// The checked method and its tracker configuration.
#[derive(Debug, Clone)]
pub struct Checked {
    /// The method.
    pub method: Method,
    /// Its configuration (the sensors the drivers are for).
    pub cfg: TrackerConfig,
    /// The configuration set it was checked against (the sensors' drivers).
    pub set: ConfigSet,
}

/// Checks the method (refused on its own, as nothing else can be checked without it), then every
/// other problem of the options at once ([`LaunchError::Refused`]).
pub fn check(set: &ConfigSet, opts: &RunOptions) -> Result<Checked> {
    let Some(method) = Method::parse(&opts.method) else {
        bail!(
            "--method {:?}: expected one of {}",
            opts.method,
            Method::NAMES
        );
    };
    let cfg = set.resolve(method, &opts.tune)?;
    let mut problems = Vec::new();
    if let Some(s) = opts.realtime
        && !(s.is_finite() && s > 0.0)
    {
        problems.push(format!("--realtime {s}: the speed factor must be > 0"));
    }
    if !(opts.lidar_delay_ms.is_finite() && opts.lidar_delay_ms >= 0.0) {
        problems.push(format!(
            "--lidar-delay-ms {}: must be finite and ≥ 0",
            opts.lidar_delay_ms
        ));
    }
    // Every sensor's driver, before anything is started.
    for s in cfg.sensors.iter().filter(|s| s.enabled) {
        if let Err(e) = set
            .sensor(&s.name)
            .map_err(|e| e.to_string())
            .and_then(|spec| driver_of(set, spec, None, opts.lidar_delay_ms))
        {
            problems.push(e);
        }
    }
    if let Err(e) = ipc_config(&opts.iceoryx2_config, None, None) {
        problems.push(format!("--iceoryx2-config: {e}"));
    }
    if let Some(dir) = &opts.record
        && dir.exists()
        && !dir.is_dir()
    {
        problems.push(format!("--record {}: not a folder", dir.display()));
    }
    if !problems.is_empty() {
        return Err(LaunchError::Refused(problems).into());
    }
    Ok(Checked {
        method,
        cfg,
        set: set.clone(),
    })
}

/// The runs of `dataset` to replay: `run` alone (it must exist), else every run with `all`,
/// else the evaluation runs.
pub fn select_runs(dataset: &Path, run: Option<&str>, all: bool) -> Result<Vec<String>> {
    let manifest =
        Manifest::load(dataset).with_context(|| format!("loading {}", dataset.display()))?;
    Ok(match run {
        Some(r) => {
            if !manifest.runs.iter().any(|x| x.name == r) {
                bail!("no run {r:?} in {}", dataset.display());
            }
            vec![r.to_owned()]
        }
        None => manifest
            .runs
            .iter()
            .filter(|r| all || r.split == Split::Evaluation)
            .map(|r| r.name.clone())
            .collect(),
    })
}

/// How `roadfuse run` starts one sensor's driver.
#[derive(Debug, Clone, PartialEq)]
struct Driver {
    /// The sensor it feeds.
    sensor: String,
    /// `None`: a built-in driver, a subcommand of the `roadfuse` binary (the first of `args`);
    /// `Some`: an integrator's executable.
    program: Option<PathBuf>,
    /// The driver's name in child names and logs (the subcommand, or the file name).
    label: String,
    /// Its own arguments: for a built-in the subcommand, the recording and sensor options; for
    /// an executable the sensor's `[sensor.driver] args` (the launcher adds `--sensor` and the
    /// process options, docs/sensor-driver.md).
    args: Vec<String>,
}

/// The driver of sensor `s` as `roadfuse run` starts it (a replay of the dataset's recordings),
/// or why it cannot: no driver, an executable that is not there, or a live-only driver.
fn driver_of(
    set: &ConfigSet,
    s: &SensorSpec,
    theta: Option<&Path>,
    lidar_delay_ms: f64,
) -> Result<Driver, String> {
    let program = set.driver_program(s).map_err(|e| e.to_string())?;
    let Some(spec) = s.driver() else {
        return Err(format!("sensor {:?}: no driver", s.name));
    };
    if let Some(path) = program {
        return Ok(Driver {
            sensor: s.name.clone(),
            label: external_label(&path),
            program: Some(path),
            args: spec.args,
        });
    }
    let extra: Vec<String> = match spec.command.as_str() {
        "radar-driver" => theta
            .iter()
            .flat_map(|p| ["--calibration".to_owned(), p.display().to_string()])
            .collect(),
        "cv-bridge" => vec!["--extra-delay-ms".to_owned(), lidar_delay_ms.to_string()],
        live => {
            return Err(format!(
                "sensor {:?} (id {}): its driver {live:?} is a live input and `roadfuse run` replays the dataset's recordings (use `roadfuse serve`, or feed it with `roadfuse stream`; or use a method without this sensor)",
                s.name, s.id
            ));
        }
    };
    let mut args = vec![spec.command.clone()];
    args.extend(extra);
    args.extend(spec.args);
    Ok(Driver {
        sensor: s.name.clone(),
        program: None,
        label: spec.command,
        args,
    })
}

/// The earliest frame stamp of a run over the method's sensors whose recordings this tool reads
/// (each radar with its own θ from the calibration file `theta`), for the shared real-time
/// anchor.
fn first_stamp_ns(
    dataset: &Path,
    run: &str,
    drivers: &[Driver],
    set: &ConfigSet,
    theta: Option<&Path>,
) -> Result<i64> {
    let manifest =
        Manifest::load(dataset).with_context(|| format!("loading {}", dataset.display()))?;
    let mut first = i64::MAX;
    for d in drivers.iter().filter(|d| d.program.is_none()) {
        let spec = set.sensor(&d.sensor)?;
        let id = spec.id;
        let frames = match d.label.as_str() {
            "radar-driver" => {
                let radar = radar_driver::radar_of(spec, &manifest);
                let t = match theta {
                    Some(p) => radar_driver::read_theta(p, &radar)?,
                    None => RadarCalibration::default(),
                };
                roadfuse_data::recording::radar_frames_of(dataset, run, &radar, t, id)?.0
            }
            "cv-bridge" => {
                roadfuse_data::recording::cv_frames(dataset, run, &Default::default(), id)?.0
            }
            _ => continue,
        };
        if let Some(f) = frames.first() {
            first = first.min(f.stamp_ns);
        }
    }
    Ok(if first == i64::MAX { 0 } else { first })
}

/// A checked replay of some runs of a dataset.
#[derive(Debug)]
pub struct RunBatch {
    /// The method and its configuration.
    pub checked: Checked,
    /// The options.
    pub opts: RunOptions,
    /// The dataset.
    pub dataset: PathBuf,
    /// The runs, in order.
    pub runs: Vec<String>,
    /// Each enabled sensor's driver.
    drivers: Vec<Driver>,
    /// Each run's first frame stamp (real time, or an integrator's driver), else 0.
    firsts: Vec<i64>,
    /// The output folder (absolute).
    pub out: PathBuf,
    /// The log folder.
    pub logs: PathBuf,
    /// The binary.
    exe: PathBuf,
    /// The configuration folder the children read.
    config_dir: PathBuf,
}

/// One run's iceoryx2 scope and children, ready to start.
#[derive(Debug)]
pub struct RunScope {
    /// The run.
    pub name: String,
    /// Its iceoryx2 prefix.
    pub prefix: String,
    /// Its iceoryx2 root folder.
    pub root: PathBuf,
    ipc: iceoryx2::config::Config,
    specs: Vec<ChildSpec>,
    observers: Vec<Observer>,
    started: Instant,
}

/// A child that watches the run (the recorder): started before the others, which start only
/// once it has created its ready file (its subscriptions are open, so it misses nothing).
#[derive(Debug)]
struct Observer {
    spec: ChildSpec,
    ready: PathBuf,
    /// Whether it ends by itself when the run does (the recorder); otherwise (the viewer) it
    /// is sent SIGTERM once the tracker and the drivers have exited.
    ends_itself: bool,
    /// Whether its ready file is removed once seen (a port file is kept: tools read it).
    remove_ready: bool,
}

/// Longest wait for an observer's ready file.
const OBSERVER_READY: Duration = Duration::from_secs(60);

/// How one run ended (a failed child is an error of [`RunBatch::execute`]).
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The tracker's counters (`counters_<run>.txt`).
    pub counters: BTreeMap<String, String>,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// iceoryx2 files the run left (removed).
    pub left: Vec<String>,
    /// Whether the stop hook ended it.
    pub interrupted: bool,
    /// The recording and the recorder's counters (`record_counters_<run>.txt`), with
    /// [`RunOptions::record`].
    pub recording: Option<(PathBuf, BTreeMap<String, String>)>,
}

impl RunBatch {
    /// Plans the replay of `runs` of `dataset` with the calibration file `theta` (its path and
    /// θ): every driver, the real-time anchors (reading the runs' first stamps), the output and
    /// log folders. The children are `exe` reading `config_dir`.
    pub fn plan(
        checked: Checked,
        opts: RunOptions,
        dataset: PathBuf,
        runs: Vec<String>,
        theta: Option<(PathBuf, RadarCalibration)>,
        out: &Path,
        paths: (PathBuf, PathBuf),
    ) -> Result<Self> {
        let (exe, config_dir) = paths;
        let theta_path = theta.as_ref().map(|(p, _)| p.as_path());
        let set = &checked.set;
        // The drivers again, now with the calibration file found for the dataset.
        let drivers: Vec<Driver> = checked
            .cfg
            .sensors
            .iter()
            .filter(|s| s.enabled)
            .map(|s| {
                let spec = set.sensor(&s.name).map_err(|e| e.to_string())?;
                driver_of(set, spec, theta_path, opts.lidar_delay_ms)
            })
            .collect::<Result<_, String>>()
            .map_err(anyhow::Error::msg)?;
        // Real time: the run's first stamps, read before any process starts.
        // (Also in replay when an integrator's driver needs the start of the run's sample time.)
        let external = drivers.iter().any(|d| d.program.is_some());
        let firsts: Vec<i64> = if opts.realtime.is_some() || external {
            runs.iter()
                .map(|r| first_stamp_ns(&dataset, r, &drivers, set, theta_path))
                .collect::<Result<_>>()?
        } else {
            vec![0; runs.len()]
        };
        if let Some(dir) = &opts.record {
            let taken: Vec<String> = runs
                .iter()
                .map(|r| dir.join(format!("{r}.mcap")))
                .filter(|p| p.exists())
                .map(|p| p.display().to_string())
                .collect();
            if !taken.is_empty() {
                bail!(
                    "--record: recordings exist already (a recording is never overwritten): {}",
                    taken.join(", ")
                );
            }
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating the recording folder {}", dir.display()))?;
        }
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        let out = out.canonicalize().context("output folder")?;
        let logs = out.join("logs");
        std::fs::create_dir_all(&logs).context("creating the log folder")?;
        Ok(Self {
            checked,
            opts,
            dataset,
            runs,
            drivers,
            firsts,
            out,
            logs,
            exe,
            config_dir,
        })
    }

    /// Run `i`'s iceoryx2 scope (a root of its own inside this user's checked default root,
    /// never a folder another user could have planted, and a random prefix stored in it) and
    /// its children's specs.
    pub fn prepare(&self, i: usize, site: &str) -> Result<RunScope> {
        let run_name = &self.runs[i];
        let ipc_path = &self.opts.iceoryx2_config;
        let root = secure::job_root(&format!("run-{}-{i}", std::process::id()))
            .with_context(|| format!("the iceoryx2 root of {run_name}"))?;
        secure::prepare_root(&root).with_context(|| format!("the iceoryx2 root of {run_name}"))?;
        let prefix = secure::deployment_prefix(&root, None)
            .with_context(|| format!("the iceoryx2 prefix of {run_name}"))?;
        let ipc = ipc_config(ipc_path, Some(&prefix), Some(&root))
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
            self.config_dir.display().to_string(),
        ];
        // What every process takes (an integrator's driver takes exactly these and --sensor).
        let process_args = common.clone();
        if let Some(s) = self.opts.realtime {
            common.extend(["--realtime".to_owned(), s.to_string()]);
        }
        // Real time: one pacing anchor for all drivers, the run's earliest frame due 1 s from
        // now (time for every process to start and connect).
        let anchor: Vec<String> = match self.opts.realtime {
            Some(_) => {
                let mono = roadfuse_runtime::clock::monotonic_ns() + 1_000_000_000;
                vec![
                    "--anchor-mono-ns".to_owned(),
                    mono.to_string(),
                    "--anchor-stamp-ns".to_owned(),
                    self.firsts[i].to_string(),
                ]
            }
            None => Vec::new(),
        };
        let started = Instant::now();
        let mut targs = vec![
            "tracker".to_owned(),
            "--out".to_owned(),
            self.out.display().to_string(),
            "--run".to_owned(),
            run_name.clone(),
            "--method".to_owned(),
            self.checked.method.name().to_owned(),
            "--tune".to_owned(),
            self.opts.tune.clone(),
        ];
        targs.extend(common.iter().cloned());
        let mut specs = vec![child(
            &self.exe,
            &format!("{run_name}-tracker"),
            &targs,
            &self.logs,
        )];
        for d in &self.drivers {
            let name = format!("{run_name}-{}-{}", d.label, d.sensor);
            let spec = match &d.program {
                None => {
                    let mut dargs = vec![d.args[0].clone()];
                    dargs.extend([
                        "--dataset".to_owned(),
                        self.dataset.display().to_string(),
                        "--run".to_owned(),
                        run_name.clone(),
                        "--sensor".to_owned(),
                        d.sensor.clone(),
                    ]);
                    dargs.extend(d.args[1..].iter().cloned());
                    dargs.extend(anchor.iter().cloned());
                    dargs.extend(common.iter().cloned());
                    child(&self.exe, &name, &dargs, &self.logs)
                }
                // An integrator's driver: `--sensor` and the process options on its command
                // line (what the SDK's `DriverArgs` parses), then its own arguments; the replay's
                // context in its environment (docs/sensor-driver.md).
                Some(program) => {
                    let dargs = external_args(&d.sensor, &process_args, &d.args);
                    let mut spec = child(program, &name, &dargs, &self.logs)
                        .env("ROADFUSE_DATASET", &self.dataset)
                        .env("ROADFUSE_RUN", run_name);
                    match self.opts.realtime {
                        Some(speed) => spec = spec.env("ROADFUSE_REALTIME", speed.to_string()),
                        None => spec = spec.env("ROADFUSE_REPLAY_NS", self.firsts[i].to_string()),
                    }
                    if let [_, mono, _, stamp] = anchor.as_slice() {
                        spec = spec
                            .env("ROADFUSE_ANCHOR_MONO_NS", mono)
                            .env("ROADFUSE_ANCHOR_STAMP_NS", stamp);
                    }
                    spec
                }
            };
            specs.push(spec);
        }
        let mut observers = Vec::new();
        if let Some(dir) = &self.opts.record {
            let ready = root.join(format!("record-{run_name}.ready"));
            let _ = std::fs::remove_file(&ready);
            let mut rargs = vec![
                "record".to_owned(),
                "--out".to_owned(),
                dir.join(format!("{run_name}.mcap")).display().to_string(),
                "--until-tracker-exits".to_owned(),
                "--status".to_owned(),
                roadfuse_pipeline::health::status_path(&self.out, run_name)
                    .display()
                    .to_string(),
                "--counters".to_owned(),
                self.out
                    .join(format!("record_counters_{run_name}.txt"))
                    .display()
                    .to_string(),
                "--ready-file".to_owned(),
                ready.display().to_string(),
                // The run's reference, site and segments, so that `roadfuse export` can make
                // the recording a dataset again.
                "--dataset".to_owned(),
                self.dataset.display().to_string(),
                "--run".to_owned(),
                run_name.clone(),
            ];
            rargs.extend(process_args.iter().cloned());
            observers.push(Observer {
                spec: child(&self.exe, &format!("{run_name}-record"), &rargs, &self.logs),
                ready,
                ends_itself: true,
                remove_ready: true,
            });
        }
        if let Some(port) = self.opts.view {
            let port_file = self.out.join(format!("view_port_{run_name}.txt"));
            let _ = std::fs::remove_file(&port_file);
            let mut vargs = vec![
                "view".to_owned(),
                "--port".to_owned(),
                port.to_string(),
                "--port-file".to_owned(),
                port_file.display().to_string(),
                "--status".to_owned(),
                roadfuse_pipeline::health::status_path(&self.out, run_name)
                    .display()
                    .to_string(),
                "--dataset".to_owned(),
                self.dataset.display().to_string(),
                "--run".to_owned(),
                run_name.clone(),
            ];
            vargs.extend(process_args.iter().cloned());
            observers.push(Observer {
                spec: child(&self.exe, &format!("{run_name}-view"), &vargs, &self.logs),
                ready: port_file,
                ends_itself: false,
                remove_ready: false,
            });
        }
        Ok(RunScope {
            name: run_name.clone(),
            prefix,
            root,
            ipc,
            specs,
            observers,
            started,
        })
    }

    /// Starts a run's children, waits for all of them, removes the run's iceoryx2 files and
    /// reads the tracker's counters. The first failure, or `stop` (`on_stop` is called then),
    /// terminates the others; a failure is the error, with the child's status and log tail.
    pub fn execute(
        &self,
        scope: RunScope,
        stop: &dyn Fn() -> bool,
        on_stop: &mut dyn FnMut(),
    ) -> Result<RunOutcome> {
        let RunScope {
            name,
            prefix,
            root,
            ipc,
            specs,
            observers,
            started,
        } = scope;
        let (failure, interrupted) = supervise_batch(observers, specs, &ipc, stop, on_stop);
        let left = cleanup(&prefix, &root, &self.opts.iceoryx2_config);
        if let Some(f) = failure {
            bail!("run {name}: {f}");
        }
        let counters = match read_counters(&self.out.join(format!("counters_{name}.txt"))) {
            Ok(c) => c,
            // Stopped before the tracker had written them (a signal right after the start):
            // an interrupted run, not a failed one.
            Err(_) if interrupted => BTreeMap::new(),
            Err(e) => return Err(e.into()),
        };
        let recording = match &self.opts.record {
            Some(dir) => {
                let path = self.out.join(format!("record_counters_{name}.txt"));
                let c = match read_counters(&path) {
                    Ok(c) => c,
                    Err(_) if interrupted => BTreeMap::new(),
                    Err(e) => return Err(e.into()),
                };
                Some((dir.join(format!("{name}.mcap")), c))
            }
            None => None,
        };
        Ok(RunOutcome {
            counters,
            wall_s: started.elapsed().as_secs_f64(),
            left,
            interrupted,
            recording,
        })
    }
}

/// Starts the `observers`, each waited for until its ready file exists, then `specs`, under a
/// supervisor (never restarted, dead nodes' resources removed after each exit), and waits for
/// all of them. The first failure, or `stop`, terminates the others. Returns the failure
/// (name, status, log tail) and whether `stop` ended the run.
fn supervise_batch(
    observers: Vec<Observer>,
    specs: Vec<ChildSpec>,
    ipc: &iceoryx2::config::Config,
    stop: &dyn Fn() -> bool,
    on_stop: &mut dyn FnMut(),
) -> (Option<String>, bool) {
    let mut sup = Supervisor::new();
    sup.set_drop_grace(GRACE);
    let mut failure: Option<String> = None;
    // The observers that must be told when the run is over.
    let mut to_stop = Vec::new();
    for o in observers {
        if failure.is_some() {
            break;
        }
        let name = o.spec.name.clone();
        let spec = o
            .spec
            .policy(RestartPolicy::never())
            .on_exit(cleanup_hook(ipc.clone()));
        let id = match sup.spawn(spec) {
            Ok(id) => id,
            Err(e) => {
                failure = Some(format!("{e}"));
                break;
            }
        };
        let deadline = Instant::now() + OBSERVER_READY;
        while !o.ready.exists() && failure.is_none() {
            note_failure(sup.poll(), &mut failure, false, &sup);
            if stop() || Instant::now() > deadline || sup.pid(id).is_none() {
                if failure.is_none() && !stop() {
                    let log = sup.log_path(id).unwrap_or(Path::new("?"));
                    failure = Some(format!(
                        "{name} did not get ready; last lines of {}:\n{}",
                        log.display(),
                        last_lines(log, 15)
                    ));
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        if o.remove_ready {
            let _ = std::fs::remove_file(&o.ready);
        }
        if !o.ends_itself {
            to_stop.push(id);
        }
    }
    let mut pipeline = Vec::new();
    for spec in specs {
        if failure.is_some() {
            break;
        }
        let spec = spec
            .policy(RestartPolicy::never())
            .on_exit(cleanup_hook(ipc.clone()));
        match sup.spawn(spec) {
            Ok(id) => pipeline.push(id),
            Err(e) => {
                failure = Some(format!("{e}"));
                break;
            }
        }
    }
    let mut interrupted = false;
    let mut told = false;
    while failure.is_none() {
        if stop() {
            interrupted = true;
            on_stop();
            break;
        }
        let events = sup.poll();
        note_failure(events, &mut failure, interrupted, &sup);
        if sup.settled() {
            break;
        }
        // The run is over when the tracker and the drivers are: the viewer is told so.
        if !told && pipeline.iter().all(|id| sup.pid(*id).is_none()) {
            told = true;
            for id in &to_stop {
                sup.signal(*id, libc::SIGTERM);
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let events = sup.terminate_all(GRACE);
    note_failure(events, &mut failure, interrupted, &sup);
    (failure, interrupted)
}

/// Keeps the first failed exit among `events` (unless a stop was requested) in `failure`.
fn note_failure(
    events: Vec<Event>,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> RunOptions {
        RunOptions {
            method: "aekf".into(),
            tune: "full".into(),
            realtime: None,
            lidar_delay_ms: 0.0,
            iceoryx2_config: PathBuf::from("/nonexistent/iceoryx2.toml"),
            record: None,
            view: None,
        }
    }

    #[test]
    fn a_bad_replay_is_refused_with_every_problem() {
        let set = ConfigSet::bundled().expect("compiled in");
        let bad = RunOptions {
            realtime: Some(0.0),
            lidar_delay_ms: f64::NAN,
            ..options()
        };
        let e = check(&set, &bad).expect_err("refused");
        let Some(LaunchError::Refused(p)) = e.downcast_ref::<LaunchError>() else {
            panic!("not a refusal: {e:#}");
        };
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(p[0].starts_with("--realtime 0:"), "{p:?}");
        assert!(p[1].starts_with("--lidar-delay-ms NaN:"), "{p:?}");
        assert!(p[2].starts_with("--iceoryx2-config:"), "{p:?}");
        let unknown = check(
            &set,
            &RunOptions {
                method: "ukf".into(),
                ..options()
            },
        );
        assert!(
            unknown
                .expect_err("unknown")
                .to_string()
                .contains("--method \"ukf\"")
        );
    }

    #[test]
    fn each_sensor_is_driven_as_its_config_says() {
        let mut set = ConfigSet::bundled().expect("compiled in");
        // The shipped sensors: the built-in driver of their group, with its options.
        let radar = set.sensor("radar").expect("radar").clone();
        let d = driver_of(&set, &radar, Some(Path::new("c.toml")), 0.0).expect("radar");
        assert_eq!(d.program, None);
        assert_eq!(d.args, ["radar-driver", "--calibration", "c.toml"]);
        let lidar = set.sensor("lidar").expect("lidar").clone();
        let d = driver_of(&set, &lidar, None, 7.5).expect("lidar");
        assert_eq!(d.args, ["cv-bridge", "--extra-delay-ms", "7.5"]);
        // A declared driver wins over the group's, with its extra arguments.
        let mut second = radar.clone();
        second.name = "radar2".into();
        assert!(radar.driver.is_some(), "the shipped file names its drivers");
        second.driver = Some(roadfuse_fusion::config::DriverSpec {
            command: "radar-driver".into(),
            args: vec!["--recording".into(), "radar2".into()],
        });
        let d = driver_of(&set, &second, None, 0.0).expect("radar2");
        assert_eq!(d.args, ["radar-driver", "--recording", "radar2"]);
        // A group without a built-in driver, a missing executable and a live-only driver are
        // refused with the sensor's name.
        let mut other = radar.clone();
        other.name = "gate".into();
        other.group = "loops".into();
        other.driver = None;
        set.sensors.sensor.push(other.clone());
        let e = driver_of(&set, &other, None, 0.0).expect_err("no driver");
        assert!(e.contains("\"gate\"") && e.contains("driver"), "{e}");
        other.driver = Some(roadfuse_fusion::config::DriverSpec {
            command: "/nonexistent/gate-driver".into(),
            args: Vec::new(),
        });
        let e = driver_of(&set, &other, None, 0.0).expect_err("missing");
        assert!(e.contains("/nonexistent/gate-driver"), "{e}");
        other.driver = Some(roadfuse_fusion::config::DriverSpec {
            command: "udp-ingest".into(),
            args: Vec::new(),
        });
        let e = driver_of(&set, &other, None, 0.0).expect_err("live");
        assert!(e.contains("live input"), "{e}");
        // An executable: run as it is, with its own arguments.
        other.driver = Some(roadfuse_fusion::config::DriverSpec {
            command: "/bin/true".into(),
            args: vec!["--rate".into(), "5".into()],
        });
        let d = driver_of(&set, &other, None, 0.0).expect("executable");
        assert_eq!(
            (d.program, d.label, d.args),
            (
                Some(PathBuf::from("/bin/true")),
                "true".to_owned(),
                vec!["--rate".to_owned(), "5".to_owned()]
            )
        );
    }
}
