//! The children of the roadfuse binary (its `tracker`, driver and probe subcommands) as every
//! deployment starts them: a [`ChildSpec`] logging to `<logs>/<name>.log` with `RUST_LOG` passed
//! on, the exit hook that removes the dead nodes' iceoryx2 resources before any restart, the
//! removal of a job's iceoryx2 files afterwards, and the `key = value` counter files the
//! processes write; and how an integrator's driver executable is named and started
//! ([`external_label`], [`external_args`]).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Duration;

use roadfuse_runtime::transport::{cleanup_dead_nodes, ipc_config, remove_prefix_files};

use crate::{ChildSpec, Exit, LaunchError};

/// The name of an integrator's driver executable in child names and logs: its file name.
pub fn external_label(program: &Path) -> String {
    program
        .file_name()
        .map_or_else(|| "driver".to_owned(), |n| n.to_string_lossy().into_owned())
}

/// The command line of an integrator's driver executable (docs/sensor-driver.md): `--sensor`,
/// the process options `process_args` (what the SDK's `DriverArgs` parses), then the sensor's
/// own `[sensor.driver] args`.
pub fn external_args(sensor: &str, process_args: &[String], own: &[String]) -> Vec<String> {
    let mut a = vec!["--sensor".to_owned(), sensor.to_owned()];
    a.extend(process_args.iter().cloned());
    a.extend(own.iter().cloned());
    a
}

/// How long children get between SIGTERM and SIGKILL when a job stops.
pub const GRACE: Duration = Duration::from_secs(5);

/// A child of this binary: `<exe> <args>`, logging to `<logs>/<name>.log`, with `RUST_LOG`
/// passed on (default info).
pub fn child(exe: &Path, name: &str, args: &[String], logs: &Path) -> ChildSpec {
    ChildSpec::new(name, exe, logs.join(format!("{name}.log")))
        .args(args)
        .env(
            "RUST_LOG",
            std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
        )
}

/// The exit hook of every child of a deployment: remove the iceoryx2 resources of dead nodes
/// (the exited child's, if it could not remove them itself), before any restart.
pub fn cleanup_hook(cfg: iceoryx2::config::Config) -> impl FnMut(&str, &Exit) + 'static {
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

/// The files of `prefix` in /dev/shm, removed; iceoryx2 keeps a per-prefix management segment
/// after its last node exits, so that one is not listed. Returns the others.
pub fn remove_prefix_leftovers(prefix: &str) -> Vec<String> {
    remove_prefix_files(prefix)
        .into_iter()
        .filter(|n| !n.ends_with(".global_mgmt"))
        .collect()
}

/// Removes every file a job's prefix left in /dev/shm and the job's iceoryx2 root folder.
/// Returns what was left behind before the removal (empty after a clean job).
pub fn cleanup(prefix: &str, root: &Path, cfg_path: &Path) -> Vec<String> {
    if let Ok(cfg) = ipc_config(cfg_path, Some(prefix), Some(root)) {
        cleanup_dead_nodes(&cfg);
    }
    let left = remove_prefix_leftovers(prefix);
    let _ = std::fs::remove_dir_all(root);
    left
}

/// The counters a process wrote (`key = value` lines).
pub fn read_counters(path: &Path) -> Result<BTreeMap<String, String>, LaunchError> {
    let text = std::fs::read_to_string(path).map_err(LaunchError::file("reading", path))?;
    Ok(parse_counters(&text))
}

/// The `key = value` lines of a counter file; other lines are ignored.
pub fn parse_counters(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter_map(|l| l.split_once(" = "))
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counters_are_key_value_lines() {
        let c = parse_counters("steps = 12\n# note\nreceived.radar = 3\nbroken line\n");
        assert_eq!(c.len(), 2);
        assert_eq!(c["steps"], "12");
        assert_eq!(c["received.radar"], "3");
    }

    #[test]
    fn a_child_logs_under_its_name() {
        let spec = child(
            Path::new("/bin/roadfuse"),
            "tracker",
            &["tracker".into()],
            Path::new("/logs"),
        );
        assert_eq!(spec.log, Path::new("/logs/tracker.log"));
        assert_eq!(spec.args, ["tracker"]);
        assert!(spec.envs.iter().any(|(k, _)| k == "RUST_LOG"));
    }
}
