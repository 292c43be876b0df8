//! The one configuration loader: [`ConfigSet`] holds every document a roadfuse process or
//! command reads from its configuration folder — `sensors.toml`, `tracker.toml`,
//! `methods.toml`, `runtime.toml` and `iceoryx2.toml` — loaded and checked together, so every
//! problem of every file is reported at once, each naming its file and key.
//!
//! [`ConfigSet::load`] with no folder gives the configuration compiled into the binary (the
//! repository's `config/` as shipped, [`roadfuse_fusion::config::bundled`]), so tests, benches
//! and library users share one source of truth with the deployed files.

use std::path::{Path, PathBuf};

use roadfuse_fusion::TrackerConfig;
use roadfuse_fusion::config::{
    self, ConfigError, ConfigErrors, Method, MethodsFile, SensorSpec, SensorsFile, TrackerFile,
    bundled,
};

use crate::rt::{Realtime, RuntimeFile};
use crate::transport::check_ipc_config_file;

/// A problem of a file that is not one of the fusion documents (`runtime.toml`,
/// `iceoryx2.toml`), reported as `"<file>: <message>"`, as a [`ConfigError`] of that file.
fn file_problem(path: &Path, problem: String) -> ConfigError {
    let origin = path.display().to_string();
    let message = match problem.strip_prefix(&format!("{origin}: ")) {
        Some(rest) => rest.to_owned(),
        None => problem,
    };
    ConfigError {
        origin,
        key: String::new(),
        message,
    }
}

/// A method/tune pair that cannot be turned into a tracker configuration, or a sensor that is
/// not configured.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResolveError {
    /// The method tables do not resolve (every problem listed).
    #[error(transparent)]
    Config(#[from] ConfigErrors),
    /// No sensor of that name in `sensors.toml`.
    #[error("no sensor {name:?} in {origin}")]
    NoSensor {
        /// The name asked for.
        name: String,
        /// The sensors document.
        origin: String,
    },
}

/// The configuration documents of one folder (or the compiled-in ones), checked.
#[derive(Debug, Clone)]
pub struct ConfigSet {
    /// The folder they came from; `None` for the compiled-in configuration.
    pub dir: Option<PathBuf>,
    /// `sensors.toml`: the input channels.
    pub sensors: SensorsFile,
    /// Where `sensors.toml` came from (for messages).
    pub sensors_origin: String,
    /// `tracker.toml`: association, limits, initiation priors.
    pub tracker: TrackerFile,
    /// `methods.toml`: the tuned parameter tables.
    pub methods: MethodsFile,
    /// Where `methods.toml` came from (for messages).
    pub methods_origin: String,
    /// `runtime.toml`; `None` when the folder has none (the processes then use defaults).
    pub runtime: Option<RuntimeFile>,
    /// `iceoryx2.toml` when the folder has one (checked for unknown keys); `None`: iceoryx2's
    /// defaults.
    pub ipc_config: Option<PathBuf>,
}

/// Reads `<dir>/<name>`; a missing or unreadable file is a problem naming it.
fn read(dir: &Path, name: &str, problems: &mut Vec<ConfigError>) -> Option<(String, String)> {
    let path = dir.join(name);
    match std::fs::read_to_string(&path) {
        Ok(text) => Some((text, path.display().to_string())),
        Err(e) => {
            problems.push(file_problem(&path, format!("cannot read it: {e}")));
            None
        }
    }
}

/// Parses one document, recording its problems; `None` when it has any.
fn parse<T>(
    doc: Option<&(String, String)>,
    from_toml: impl Fn(&str, &str) -> Result<T, ConfigErrors>,
    problems: &mut Vec<ConfigError>,
) -> Option<T> {
    let (text, origin) = doc?;
    match from_toml(text, origin) {
        Ok(v) => Some(v),
        Err(e) => {
            problems.extend(e.0);
            None
        }
    }
}

impl ConfigSet {
    /// Loads and checks every document of `dir` (`None`: the compiled-in configuration),
    /// reporting the problems of all files together.
    pub fn load(dir: Option<&Path>) -> Result<Self, ConfigErrors> {
        let Some(dir) = dir else {
            return Self::bundled();
        };
        let mut problems = Vec::new();
        let s = read(dir, "sensors.toml", &mut problems);
        let t = read(dir, "tracker.toml", &mut problems);
        let m = read(dir, "methods.toml", &mut problems);
        let sensors = parse(s.as_ref(), SensorsFile::from_toml, &mut problems);
        let tracker = parse(t.as_ref(), TrackerFile::from_toml, &mut problems);
        let methods = parse(m.as_ref(), MethodsFile::from_toml, &mut problems);
        let runtime = match RuntimeFile::load(dir) {
            Ok(r) => r,
            Err(e) => {
                let path = dir.join("runtime.toml");
                problems.extend(e.0.into_iter().map(|p| file_problem(&path, p)));
                None
            }
        };
        let ipc = dir.join("iceoryx2.toml");
        let ipc_config = if ipc.exists() {
            let found = check_ipc_config_file(&ipc);
            problems.extend(found.into_iter().map(|p| file_problem(&ipc, p)));
            Some(ipc)
        } else {
            None
        };
        match (sensors, tracker, methods) {
            (Some(sensors), Some(tracker), Some(methods)) if problems.is_empty() => Ok(Self {
                dir: Some(dir.to_path_buf()),
                sensors,
                sensors_origin: s.map(|(_, o)| o).unwrap_or_default(),
                tracker,
                methods,
                methods_origin: m.map(|(_, o)| o).unwrap_or_default(),
                runtime,
                ipc_config,
            }),
            _ => Err(ConfigErrors(problems)),
        }
    }

    /// The configuration compiled into the binary (the repository's `config/` as shipped);
    /// no `runtime.toml` and iceoryx2's defaults.
    pub fn bundled() -> Result<Self, ConfigErrors> {
        let origin = |name: &str| format!("config/{name} (compiled in)");
        Ok(Self {
            dir: None,
            sensors: SensorsFile::from_toml(bundled::SENSORS_TOML, &origin("sensors.toml"))?,
            sensors_origin: origin("sensors.toml"),
            tracker: TrackerFile::from_toml(bundled::TRACKER_TOML, &origin("tracker.toml"))?,
            methods: MethodsFile::from_toml(bundled::METHODS_TOML, &origin("methods.toml"))?,
            methods_origin: origin("methods.toml"),
            runtime: None,
            ipc_config: None,
        })
    }

    /// The tracker configuration of `method` with the parameter tune `tune`.
    pub fn resolve(&self, method: Method, tune: &str) -> Result<TrackerConfig, ConfigErrors> {
        config::resolve(
            &self.sensors,
            &self.tracker,
            &self.methods,
            &self.methods_origin,
            method,
            tune,
        )
    }

    /// Every (tune, method) pair that has a table in `methods.toml`, in tune order then
    /// [`Method::ALL`] order, with its resolution.
    pub fn resolve_all(&self) -> Vec<(String, Method, Result<TrackerConfig, ConfigErrors>)> {
        let mut out = Vec::new();
        for (tune, tables) in &self.methods.tune {
            for method in Method::ALL {
                if tables.contains_key(method.name()) {
                    out.push((tune.clone(), method, self.resolve(method, tune)));
                }
            }
        }
        out
    }

    /// Whether `tune` has a table for `method`.
    pub fn has_table(&self, method: Method, tune: &str) -> bool {
        self.methods
            .tune
            .get(tune)
            .is_some_and(|t| t.contains_key(method.name()))
    }

    /// The sensor named `name`.
    pub fn sensor(&self, name: &str) -> Result<&SensorSpec, ResolveError> {
        self.sensors
            .sensor
            .iter()
            .find(|s| s.name == name)
            .ok_or_else(|| ResolveError::NoSensor {
                name: name.to_owned(),
                origin: self.sensors_origin.clone(),
            })
    }

    /// The program that drives `sensor`: `Ok(None)` for a built-in driver (a subcommand of the
    /// `roadfuse` binary), `Ok(Some(path))` for an executable (absolute, or relative to the
    /// configuration folder; it must exist and be executable), an error naming the sensor's key
    /// when there is none or it cannot be run.
    pub fn driver_program(&self, sensor: &SensorSpec) -> Result<Option<PathBuf>, ConfigError> {
        let index = self
            .sensors
            .sensor
            .iter()
            .position(|s| s.name == sensor.name)
            .unwrap_or(0);
        let problem = |key: &str, message: String| ConfigError {
            origin: self.sensors_origin.clone(),
            key: format!("sensor[{index}].{key}"),
            message,
        };
        let Some(driver) = sensor.driver() else {
            return Err(problem(
                "driver",
                format!(
                    "sensor {:?} has no driver: add [sensor.driver] command = ...",
                    sensor.name
                ),
            ));
        };
        if driver.is_builtin() {
            return Ok(None);
        }
        let path = Path::new(&driver.command);
        let path = match (&self.dir, path.is_absolute()) {
            (Some(dir), false) => dir.join(path),
            _ => path.to_path_buf(),
        };
        match std::fs::metadata(&path) {
            Ok(m) if m.is_file() && is_executable(&m) => Ok(Some(path)),
            Ok(_) => Err(problem(
                "driver.command",
                format!(
                    "sensor {:?}: {} is not an executable file (built-in drivers: {})",
                    sensor.name,
                    path.display(),
                    config::BUILTIN_DRIVERS.join(", ")
                ),
            )),
            Err(e) => Err(problem(
                "driver.command",
                format!(
                    "sensor {:?}: {}: {e} (built-in drivers: {})",
                    sensor.name,
                    path.display(),
                    config::BUILTIN_DRIVERS.join(", ")
                ),
            )),
        }
    }

    /// Every sensor whose driver cannot be started ([`Self::driver_program`]), all at once.
    pub fn driver_problems(&self) -> Vec<ConfigError> {
        self.sensors
            .sensor
            .iter()
            .filter_map(|s| self.driver_program(s).err())
            .collect()
    }

    /// The real-time options of the process `role` (its `runtime.toml` block over
    /// `[default]`; the defaults when there is no `runtime.toml`).
    pub fn realtime(&self, role: &str) -> Realtime {
        match &self.runtime {
            Some(file) => file.resolve(role),
            None => RuntimeFile::default().resolve(role),
        }
    }

    /// The number of `[process.<role>]` blocks of `runtime.toml`.
    pub fn runtime_blocks(&self) -> usize {
        self.runtime.as_ref().map_or(0, |r| r.process.len())
    }
}

/// Whether a file's mode lets someone execute it.
fn is_executable(m: &std::fs::Metadata) -> bool {
    use std::os::unix::fs::PermissionsExt;
    m.permissions().mode() & 0o111 != 0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str, files: &[(&str, &str)]) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("roadfuse-config-set-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp folder");
        for (f, text) in files {
            std::fs::write(d.join(f), text).expect("write");
        }
        d
    }

    fn shipped() -> Vec<(&'static str, &'static str)> {
        vec![
            ("sensors.toml", bundled::SENSORS_TOML),
            ("tracker.toml", bundled::TRACKER_TOML),
            ("methods.toml", bundled::METHODS_TOML),
        ]
    }

    #[test]
    fn no_folder_gives_the_compiled_in_files_and_a_folder_of_them_resolves_the_same() {
        let compiled = ConfigSet::load(None).expect("compiled in");
        assert!(compiled.dir.is_none() && compiled.runtime.is_none());
        let d = folder("same", &shipped());
        let from_dir = ConfigSet::load(Some(&d)).expect("shipped files load");
        assert_eq!(from_dir.sensors.sensor.len(), compiled.sensors.sensor.len());
        let a = compiled.resolve(Method::Aekf, "full").expect("aekf full");
        let b = from_dir.resolve(Method::Aekf, "full").expect("aekf full");
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(
            compiled.resolve_all().len(),
            from_dir.resolve_all().len(),
            "the same tables"
        );
        assert!(compiled.resolve_all().iter().all(|(_, _, r)| r.is_ok()));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn every_problem_of_every_file_is_listed_at_once() {
        let mut files = shipped();
        // A missing tracker.toml, a bad key in sensors.toml, a bad runtime.toml.
        files.retain(|(f, _)| *f != "tracker.toml");
        let bad_sensors = format!("{}\nbogus_key = 1\n", bundled::SENSORS_TOML);
        files.retain(|(f, _)| *f != "sensors.toml");
        let d = folder("bad", &files);
        std::fs::write(d.join("sensors.toml"), bad_sensors).expect("write");
        std::fs::write(d.join("runtime.toml"), "[default]\nwait = \"sometimes\"\n").expect("w");
        std::fs::write(d.join("iceoryx2.toml"), "[global]\nnot_a_key = 1\n").expect("w");
        let e = ConfigSet::load(Some(&d)).expect_err("problems");
        let text = e.to_string();
        for needle in [
            "tracker.toml: cannot read it",
            "sensors.toml",
            "bogus_key",
            "runtime.toml",
            "iceoryx2.toml",
            "not_a_key",
        ] {
            assert!(text.contains(needle), "{needle:?} missing from:\n{text}");
        }
        assert!(e.0.len() >= 4, "{text}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_unknown_sensor_is_named() {
        let c = ConfigSet::bundled().expect("compiled in");
        let first = &c.sensors.sensor[0].name;
        assert_eq!(&c.sensor(first).expect("configured").name, first);
        let e = c.sensor("no-such-sensor").expect_err("unknown");
        assert!(e.to_string().contains("no-such-sensor"), "{e}");
    }

    #[test]
    fn a_driver_that_cannot_be_run_is_named_before_anything_starts() {
        use std::os::unix::fs::PermissionsExt;
        let extra = "\n[[sensor]]\nname = \"gate\"\nid = 9\ngroup = \"loops\"\norder = 5\nsigma_m = 2.0\n[sensor.driver]\ncommand = \"drivers/gate-driver\"\n";
        let mut files = shipped();
        files.retain(|(f, _)| *f != "sensors.toml");
        let d = folder("drivers", &files);
        std::fs::write(
            d.join("sensors.toml"),
            format!("{}{extra}", bundled::SENSORS_TOML),
        )
        .expect("write");
        let c = ConfigSet::load(Some(&d)).expect("the documents are valid");
        let p = c.driver_problems();
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!(p[0].key, "sensor[2].driver.command");
        assert!(p[0].message.contains("drivers/gate-driver"), "{}", p[0]);
        // Present but not executable: still refused; executable: its path.
        std::fs::create_dir_all(d.join("drivers")).expect("mkdir");
        let exe = d.join("drivers/gate-driver");
        std::fs::write(&exe, "#!/bin/sh\n").expect("write");
        assert!(c.driver_problems()[0].message.contains("not an executable"));
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        assert!(c.driver_problems().is_empty());
        let gate = c.sensor("gate").expect("configured");
        assert_eq!(c.driver_program(gate).expect("runs"), Some(exe));
        let radar = c.sensor("radar").expect("configured");
        assert_eq!(c.driver_program(radar).expect("built in"), None);
        let _ = std::fs::remove_dir_all(&d);
    }
}
