//! The roadfuse test kit: what several test binaries need and must not each write again. Used
//! only as a dev-dependency; never published.
//!
//! - [`alloc`]: the counting global allocator, armed per thread, for the zero-allocation tests
//!   of the hot paths;
//! - [`dataset`] (feature `datasets`): small simulated datasets generated once per test binary
//!   and shared by its tests;
//! - [`watchdog`]: child processes killed and reaped on drop, waited for on their exit event
//!   with a deadline, and bounded waits for conditions that have no event;
//! - [`shm_files`] and [`fresh_dir`]: the small file helpers every process test repeats.

pub mod alloc;
#[cfg(feature = "datasets")]
pub mod dataset;
pub mod watchdog;

use std::path::{Path, PathBuf};

/// The names of the files in `/dev/shm` that start with `prefix` (what an iceoryx2 deployment
/// with that prefix left behind).
pub fn shm_files(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// `parent/name`, emptied: removed if it existed (not created).
pub fn fresh_dir(parent: &Path, name: &str) -> PathBuf {
    let d = parent.join(name);
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The files of a roadfuse configuration folder.
pub const CONFIG_FILES: [&str; 5] = [
    "sensors.toml",
    "tracker.toml",
    "methods.toml",
    "runtime.toml",
    "iceoryx2.toml",
];

/// Copies the configuration folder `src` ([`CONFIG_FILES`]) into `dst` (created), for a test
/// that changes its copy.
///
/// # Panics
/// On any I/O error.
pub fn copy_config(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).expect("configuration folder");
    for f in CONFIG_FILES {
        std::fs::copy(src.join(f), dst.join(f))
            .unwrap_or_else(|e| panic!("copying {f} to {}: {e}", dst.display()));
    }
}

/// Replaces `from` by `to` in the configuration file `dir/file` (a test's copy).
///
/// # Panics
/// On any I/O error, or when `from` is not in the file (the bundled file changed: the test
/// would silently test something else).
pub fn edit_config(dir: &Path, file: &str, from: &str, to: &str) {
    let path = dir.join(file);
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    assert!(text.contains(from), "{} has no {from:?}", path.display());
    std::fs::write(&path, text.replacen(from, to, 1))
        .unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

/// The integer `key = value` lines of a counters file a process wrote (`counters_<run>.txt`,
/// `record_counters_<run>.txt`, …); other lines are skipped.
///
/// # Panics
/// When the file cannot be read.
pub fn read_counters(path: &Path) -> std::collections::BTreeMap<String, u64> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .filter_map(|l| l.split_once(" = "))
        .filter_map(|(k, v)| Some((k.to_owned(), v.parse().ok()?)))
        .collect()
}

/// This crate's own unit tests count with the allocator they test.
#[cfg(test)]
#[global_allocator]
static GLOBAL: alloc::CountingAllocator = alloc::CountingAllocator;
