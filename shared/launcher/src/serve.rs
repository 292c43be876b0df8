//! The live deployment on one host, supervised (`roadfuse serve`, and under faults `roadfuse
//! soak`): the tracker in real-time live mode and one live driver per configured sensor: the
//! sensor's declared driver when it is a live input (`udp-ingest`, or an integrator's
//! executable), else a `synth-driver --live` standing in for a recording's replayer
//! (`radar-driver`, `cv-bridge`: simulated traffic), each a child of a [`Supervisor`]:
//! in its own process group, killed by the kernel if the supervisor dies, restarted with
//! exponential back-off (and given up past a limit) when it dies, after the removal of the dead
//! node's iceoryx2 resources, while the others keep running. A restarted tracker subscribes again
//! and picks up the running drivers; a restarted driver continues on the deployment's sample
//! clock.
//!
//! **One clock per deployment.** Live stamps come from a scaled clock anchored once, when the
//! deployment starts (`sample = anchor_stamp + (mono − anchor_mono) · speed`, anchor stamp = the
//! wall clock in whole seconds), and passed to every child, so that restarted children share
//! it: a driver restarted after a crash starts at the first frame after *now*, never before,
//! and with `speed` > 1 simulated time runs faster than the wall clock for every process alike.
//!
//! [`Deployment`] keeps `<out>/children.json` (the pids) current for tools and tests, and
//! [`Deployment::stop`] terminates every child and removes the deployment's iceoryx2 files.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use roadfuse_fusion::config::Method;
use roadfuse_pipeline::health::{Status, read_status, status_path};
use roadfuse_runtime::config_set::ConfigSet;
use roadfuse_runtime::secure::{Deployment as IpcDeployment, PREFIX_FILE};
use roadfuse_runtime::transport::{cleanup_dead_nodes, ipc_config};
use serde::Serialize;

use crate::children::{
    GRACE, child, cleanup_hook, external_args, external_label, remove_prefix_leftovers,
};
use crate::synthetic::{Traffic, driver_args, write_config};
use crate::{ChildId, Event, EventKind, LaunchError, Restart, RestartPolicy, Supervisor};

/// The options of a live deployment (`roadfuse serve`, `roadfuse soak`); the messages of a bad
/// option name its command-line flag.
#[derive(Debug, Clone)]
pub struct DeployOptions {
    /// Synthetic sensors (alternately radar- and LiDAR-kind), 1..=8, written into
    /// `<out>/config/sensors.toml` (`None`: one driver per enabled sensor of the method in the
    /// configuration folder's `sensors.toml`).
    pub sensors: Option<usize>,
    /// Moving targets per sensor frame (1..=128).
    pub targets: usize,
    /// Frame rate of every sensor and the tracker's step rate, Hz.
    pub rate: f64,
    /// Simulated time per wall time (1: real time).
    pub speed: f64,
    /// Method preset.
    pub method: String,
    /// Parameter tune from methods.toml.
    pub tune: String,
    /// How long after its deadline a step waits for a late sensor, ms of wall time.
    pub slack_ms: f64,
    /// The tracker's health interval (its status file and log line), s of wall time.
    pub health_interval_s: f64,
    /// Output folder: the track log, status file, latency files, logs, children.json.
    pub out: PathBuf,
    /// The iceoryx2 configuration file (`None`: `<config-dir>/iceoryx2.toml`).
    pub iceoryx2_config: Option<PathBuf>,
    /// The deployment's iceoryx2 root folder (`None`: the user's checked default root).
    pub iceoryx2_root: Option<PathBuf>,
    /// The deployment's iceoryx2 prefix (`None`: a random one, stored in the root).
    pub iceoryx2_prefix: Option<String>,
    /// Site name (the service-name segment).
    pub site: String,
    /// First restart delay of a child that died, ms (doubling per restart in the window).
    pub restart_initial_ms: u64,
    /// Longest restart delay, ms.
    pub restart_max_ms: u64,
    /// Restarts allowed within the window before a child is given up.
    pub restart_limit: u32,
    /// The window of the restart limit, s.
    pub restart_window_s: f64,
    /// The binary whose `tracker` and `synth-driver` subcommands are the children.
    pub exe: PathBuf,
    /// Record everything into this folder (overrides `[record] dir` of runtime.toml, and
    /// records even without that block).
    pub record: Option<PathBuf>,
    /// Serve the Foxglove live view on this port (overrides `[view] port` of runtime.toml, and
    /// serves even without that block).
    pub view: Option<u16>,
}

impl DeployOptions {
    /// Every problem of the options, each naming its flag.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Traffic {
            sensors: self.sensors,
            targets: self.targets,
            rate: self.rate,
            method: &self.method,
            slack_ms: self.slack_ms,
        }
        .problems();
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 10_000.0) {
            p.push(format!("--speed {}: must be in (0, 10000]", self.speed));
        }
        if !(self.health_interval_s.is_finite() && self.health_interval_s > 0.0) {
            p.push(format!(
                "--health-interval-s {}: must be > 0",
                self.health_interval_s
            ));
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

    /// The restart policy of every child.
    pub fn policy(&self) -> RestartPolicy {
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
#[derive(Debug)]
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
    /// The observers (the recorder, the viewer) by name, with their ids.
    pub observers: Vec<(String, ChildId)>,
    /// Where the recorder writes, when there is one.
    pub recordings: Option<PathBuf>,
    /// The viewer's host, port as asked, and the file it writes its bound port to.
    pub view: Option<(String, u16, PathBuf)>,
}

/// A live driver as `serve` starts it.
struct LiveDriver {
    /// The executable (this binary, or an integrator's).
    program: PathBuf,
    /// The child's name (`<driver>-<sensor>`).
    name: String,
    /// Its arguments.
    args: Vec<String>,
    /// Its environment beyond the supervisor's.
    env: Vec<(String, String)>,
}

/// The live driver `serve` starts for `sensor`, `synth` being its simulated stand-in's
/// arguments: the declared driver when it is a live input, else the stand-in.
fn live_driver(
    loaded: &ConfigSet,
    sensor: &str,
    exe: &Path,
    synth: Vec<String>,
    common: &[String],
    anchor: (i64, i64, f64),
) -> Result<LiveDriver> {
    let spec = loaded.sensor(sensor)?;
    let program = loaded
        .driver_program(spec)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let declared = spec.driver().map(|d| (d.command, d.args));
    Ok(match (program, declared) {
        (Some(path), Some((_, own))) => {
            let env = vec![
                ("ROADFUSE_REALTIME".to_owned(), anchor.2.to_string()),
                ("ROADFUSE_ANCHOR_MONO_NS".to_owned(), anchor.0.to_string()),
                ("ROADFUSE_ANCHOR_STAMP_NS".to_owned(), anchor.1.to_string()),
            ];
            LiveDriver {
                name: format!("{}-{sensor}", external_label(&path)),
                args: external_args(sensor, common, &own),
                program: path,
                env,
            }
        }
        (None, Some((command, own))) if command == "udp-ingest" => {
            let mut a = vec![command.clone(), "--sensor".to_owned(), sensor.to_owned()];
            a.extend(own);
            a.extend(common.iter().cloned());
            LiveDriver {
                program: exe.to_path_buf(),
                name: format!("{command}-{sensor}"),
                args: a,
                env: Vec::new(),
            }
        }
        _ => LiveDriver {
            program: exe.to_path_buf(),
            name: format!("synth-driver-{sensor}"),
            args: synth,
            env: Vec::new(),
        },
    })
}

impl Deployment {
    /// Checks everything, then starts the tracker and the drivers. Nothing is started when a
    /// check fails.
    pub fn start(config_dir: &Path, args: &DeployOptions) -> Result<Self> {
        let problems = args.problems();
        if !problems.is_empty() {
            return Err(LaunchError::Refused(problems).into());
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
                write_config(
                    &d,
                    config_dir,
                    n,
                    "roadfuse serve",
                    &[
                        "tracker.toml",
                        "methods.toml",
                        "runtime.toml",
                        "iceoryx2.toml",
                    ],
                )?;
                d
            }
            None => config_dir
                .canonicalize()
                .with_context(|| format!("configuration folder {}", config_dir.display()))?,
        };
        let loaded = ConfigSet::load(Some(&cfg_dir))?;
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
        let exe = args.exe.clone();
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
                let counters = out.join(format!("driver_{name}.txt"));
                let mut d = driver_args(name, i, args.targets, args.rate, &counters);
                d.extend([
                    "--live".to_owned(),
                    "--realtime".into(),
                    args.speed.to_string(),
                    "--anchor-mono-ns".into(),
                    anchor.0.to_string(),
                    "--anchor-stamp-ns".into(),
                    anchor.1.to_string(),
                ]);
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
        // Every driver is checked before anything starts.
        let live: Vec<_> = sensors
            .iter()
            .zip(&driver_args)
            .map(|(name, synth)| live_driver(&loaded, name, &exe, synth.clone(), &common, anchor))
            .collect::<Result<_>>()?;
        // Observers first, so that they see the first frames.
        let mut observers = Vec::new();
        let record = match (
            &args.record,
            loaded.runtime.as_ref().and_then(|r| r.record.clone()),
        ) {
            (Some(dir), block) => Some((dir.clone(), block.unwrap_or_default())),
            (None, Some(block)) => Some((out.join(&block.dir), block)),
            (None, None) => None,
        };
        if let Some((dir, block)) = &record {
            let mut r_args = vec![
                "record".to_owned(),
                "--out-dir".into(),
                s(dir),
                "--max-mb".into(),
                block.max_mb.to_string(),
                "--max-duration-s".into(),
                block.max_duration_s.to_string(),
                "--status".into(),
                s(&roadfuse_pipeline::health::status_path(&out, "live")),
            ];
            r_args.extend(common.iter().cloned());
            observers.push(("record".to_owned(), spawn(&mut sup, "record", &r_args)?));
        }
        let view = match (
            args.view,
            loaded.runtime.as_ref().and_then(|r| r.view.clone()),
        ) {
            (Some(port), block) => Some((
                block.map_or_else(|| "127.0.0.1".to_owned(), |b| b.host),
                port,
            )),
            (None, Some(block)) => Some((block.host, block.port)),
            (None, None) => None,
        };
        let view_port_file = out.join("view_port.txt");
        if let Some((host, port)) = &view {
            let mut v_args = vec![
                "view".to_owned(),
                "--host".into(),
                host.clone(),
                "--port".into(),
                port.to_string(),
                "--port-file".into(),
                s(&view_port_file),
                "--status".into(),
                s(&roadfuse_pipeline::health::status_path(&out, "live")),
            ];
            v_args.extend(common.iter().cloned());
            observers.push(("view".to_owned(), spawn(&mut sup, "view", &v_args)?));
        }
        let tracker = spawn(&mut sup, "tracker", &t_args)?;
        let mut drivers = Vec::new();
        for (name, d) in sensors.iter().zip(live) {
            let mut spec = child(&d.program, &d.name, &d.args, &logs)
                .policy(policy)
                .on_exit(cleanup_hook(ipc.clone()));
            for (k, v) in d.env {
                spec = spec.env(k, v);
            }
            drivers.push((name.clone(), sup.spawn(spec)?));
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
            observers,
            recordings: record.map(|(dir, _)| dir),
            view: view.map(|(host, port)| (host, port, view_port_file.clone())),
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
        let mut left = remove_prefix_leftovers(&self.prefix);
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// `roadfuse serve`'s defaults.
    pub(crate) fn options() -> DeployOptions {
        DeployOptions {
            sensors: None,
            targets: 32,
            rate: 10.0,
            speed: 1.0,
            method: "aekf".into(),
            tune: "full".into(),
            slack_ms: 50.0,
            health_interval_s: 5.0,
            out: PathBuf::from("out/serve"),
            iceoryx2_config: None,
            iceoryx2_root: None,
            iceoryx2_prefix: None,
            site: "live".into(),
            restart_initial_ms: 100,
            restart_max_ms: 10_000,
            restart_limit: 10,
            restart_window_s: 60.0,
            exe: PathBuf::from("/nonexistent/roadfuse"),
            record: None,
            view: None,
        }
    }

    #[test]
    fn the_defaults_are_a_valid_plan_with_serves_policy() {
        let o = options();
        assert!(o.problems().is_empty(), "{:?}", o.problems());
        let p = o.policy();
        assert_eq!(p.restart, Restart::Always);
        assert_eq!(p.initial_backoff, Duration::from_millis(100));
        assert_eq!(p.window, Duration::from_secs(60));
    }

    #[test]
    fn a_bad_plan_is_refused_with_every_problem_and_nothing_started() {
        let base = std::env::temp_dir().join(format!("launcher-refused-{}", std::process::id()));
        let o = DeployOptions {
            sensors: Some(9),
            targets: 0,
            rate: f64::NAN,
            speed: 0.0,
            method: "ukf".into(),
            health_interval_s: -1.0,
            slack_ms: -2.0,
            restart_initial_ms: 0,
            restart_window_s: 0.0,
            out: base.join("out"),
            ..options()
        };
        let e = Deployment::start(&base, &o).expect_err("refused");
        let text = e.to_string();
        for flag in [
            "--sensors 9",
            "--targets 0",
            "--rate NaN",
            "--speed 0",
            "--method \"ukf\"",
            "--health-interval-s -1",
            "--slack-ms -2",
            "--restart-initial-ms 0",
            "--restart-window-s 0",
        ] {
            assert!(text.contains(flag), "{flag} missing from {text}");
        }
        assert!(text.starts_with("nothing was started:"), "{text}");
        assert!(matches!(
            e.downcast_ref::<LaunchError>(),
            Some(LaunchError::Refused(p)) if p.len() == 9
        ));
        assert!(!base.join("out").exists(), "nothing was created");
    }
}
