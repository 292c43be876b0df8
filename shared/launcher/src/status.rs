//! Reading and judging the periodic health snapshots (`status_<run>.json`, written by the
//! tracker every health interval; [`roadfuse_pipeline::health`]) for `roadfuse status`: which
//! files, the snapshots read (and the files that could not be), the verdict and exit status, and
//! the text report per process (how old the snapshot is, the step and latency figures, a table
//! per sensor and the warnings).
//!
//! Exit status, for cron jobs and monitors: 0 all well; [`EXIT_ATTENTION`] a snapshot is stale
//! (older than three health intervals: the tracker is not running or hangs), has warnings, or a
//! sensor is absent; [`EXIT_READ_ERROR`] a file or folder could not be read.

use std::path::{Path, PathBuf};

#[cfg(test)]
use roadfuse_pipeline::health::STATUS_VERSION;
use roadfuse_pipeline::health::{SensorState, Status, read_status};

use crate::LaunchError;

/// Exit status: a snapshot needs attention (stale, warnings, absent sensor).
pub const EXIT_ATTENTION: i32 = 1;
/// Exit status: a file or folder could not be read.
pub const EXIT_READ_ERROR: i32 = 2;

/// The status files to read: `explicit` ones, else every `status_*.json` of `dir`, sorted.
pub fn files(dir: &Path, explicit: &[PathBuf]) -> Result<Vec<PathBuf>, LaunchError> {
    if !explicit.is_empty() {
        return Ok(explicit.to_vec());
    }
    let err = || LaunchError::file("reading the folder", dir);
    let entries = std::fs::read_dir(dir).map_err(err())?;
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(err())?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("status_") && name.ends_with(".json") {
            out.push(entry.path());
        }
    }
    out.sort();
    if out.is_empty() {
        return Err(LaunchError::NoStatus(dir.display().to_string()));
    }
    Ok(out)
}

/// The snapshots of some status files.
#[derive(Debug, Clone, Default)]
pub struct Snapshots {
    /// Each file read, with its snapshot.
    pub read: Vec<(PathBuf, Status)>,
    /// Why each of the others could not be read (naming the file).
    pub errors: Vec<String>,
}

impl Snapshots {
    /// Reads every file of `paths`; one that cannot be read is listed in `errors`.
    pub fn read(paths: &[PathBuf]) -> Self {
        let mut s = Self::default();
        for path in paths {
            match read_status(path) {
                Ok(st) => s.read.push((path.clone(), st)),
                Err(e) => s.errors.push(e.to_string()),
            }
        }
        s
    }

    /// The exit status at `now_unix_s`: a read error first, then a snapshot needing attention.
    pub fn exit_code(&self, now_unix_s: f64) -> i32 {
        if !self.errors.is_empty() {
            EXIT_READ_ERROR
        } else if self
            .read
            .iter()
            .any(|(_, s)| needs_attention(s, now_unix_s))
        {
            EXIT_ATTENTION
        } else {
            0
        }
    }

    /// The text reports of every snapshot read, a blank line between two.
    pub fn render(&self, now_unix_s: f64) -> String {
        let all: Vec<String> = self
            .read
            .iter()
            .map(|(path, s)| render(path, s, now_unix_s))
            .collect();
        all.join("\n")
    }
}

/// Stale, warned about, or with an absent sensor.
pub fn needs_attention(s: &Status, now_unix_s: f64) -> bool {
    s.is_stale(now_unix_s)
        || !s.warnings.is_empty()
        || s.sensors.iter().any(|x| x.state == SensorState::Absent)
}

/// `1h02m03s`, `4m05s`, `6.1s`.
pub fn duration(s: f64) -> String {
    if !s.is_finite() {
        return "-".to_owned();
    }
    let s = s.max(0.0);
    if s < 60.0 {
        return format!("{s:.1}s");
    }
    let total = s as u64;
    let (h, m, sec) = (total / 3600, total / 60 % 60, total % 60);
    if h > 0 {
        format!("{h}h{m:02}m{sec:02}s")
    } else {
        format!("{m}m{sec:02}s")
    }
}

fn us(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.1} us"))
}

/// The text report of one snapshot.
pub fn render(path: &Path, s: &Status, now_unix_s: f64) -> String {
    let age_s = now_unix_s - s.unix_time_s;
    let verdict = if s.is_stale(now_unix_s) {
        "STALE"
    } else if needs_attention(s, now_unix_s) {
        "NEEDS ATTENTION"
    } else {
        "ok"
    };
    let mut out = format!(
        "{}, run {}, pid {} ({}): {verdict}\n",
        s.process,
        s.run,
        s.pid,
        path.display(),
    );
    if s.is_stale(now_unix_s) {
        out.push_str(&format!(
            "  STALE: the snapshot is {} old, more than three health intervals of {}: is the {} running?\n",
            duration(age_s),
            duration(s.interval_s),
            s.process
        ));
    }
    out.push_str(&format!(
        "  snapshot {} old (every {}), uptime {}\n",
        duration(age_s),
        duration(s.interval_s),
        duration(s.uptime_s)
    ));
    out.push_str(&format!(
        "  steps {} (+{} in the interval), confirmed tracks {}, update p99 {}, max {}\n",
        s.steps,
        s.steps_interval,
        s.confirmed_tracks,
        us(s.update_p99_us),
        us(s.update_max_us)
    ));
    let header = [
        "sensor", "state", "rate[Hz]", "received", "accepted", "late", "folded", "overflow",
        "invalid", "restarts", "silent",
    ];
    let mut rows: Vec<Vec<String>> = vec![header.iter().map(|h| (*h).to_owned()).collect()];
    for x in &s.sensors {
        let invalid = if x.invalid.is_empty() {
            "0".to_owned()
        } else {
            let reasons: Vec<String> = x.invalid.iter().map(|(r, n)| format!("{r}={n}")).collect();
            format!("{} ({})", x.invalid_total(), reasons.join(", "))
        };
        rows.push(vec![
            format!("{} (id {})", x.name, x.id),
            // Upper case for what must catch the eye.
            if x.state == SensorState::Absent {
                x.state.name().to_uppercase()
            } else {
                x.state.name().to_owned()
            },
            format!("{:.1}", x.rate_hz),
            x.received.to_string(),
            x.accepted.to_string(),
            x.late.to_string(),
            x.folded.to_string(),
            x.overflow.to_string(),
            invalid,
            x.restarts.to_string(),
            x.silent_s.map_or_else(|| "-".to_owned(), duration),
        ]);
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    for r in &rows {
        let cells: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(cell, &w)| format!("{cell:<w$}"))
            .collect();
        out.push_str(&format!("  {}\n", cells.join("  ").trim_end()));
    }
    if s.warnings.is_empty() {
        out.push_str("  no warnings\n");
    } else {
        out.push_str("  warnings:\n");
        for warning in &s.warnings {
            out.push_str(&format!("    - {warning}\n"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_like_a_clock() {
        assert_eq!(duration(6.12), "6.1s");
        assert_eq!(duration(245.0), "4m05s");
        assert_eq!(duration(3723.0), "1h02m03s");
        assert_eq!(duration(-3.0), "0.0s");
        assert_eq!(duration(f64::NAN), "-");
    }

    /// A snapshot written at t = 1000 s with a 5 s health interval, all well.
    fn snapshot() -> Status {
        serde_json::from_value(serde_json::json!({
            "version": STATUS_VERSION, "process": "tracker", "run": "live", "pid": 7, "unix_time_s": 1000.0,
            "interval_s": 5.0, "uptime_s": 65.0, "steps": 650, "steps_interval": 50,
            "confirmed_tracks": 3, "update_p99_us": 41.5, "update_max_us": 80.0,
            "sensors": [], "warnings": []
        }))
        .expect("a snapshot")
    }

    #[test]
    fn a_fresh_snapshot_is_ok_a_stale_or_warned_one_needs_attention() {
        let s = snapshot();
        let ok = Snapshots {
            read: vec![(PathBuf::from("status_live.json"), s.clone())],
            errors: vec![],
        };
        // 10 s old: within three intervals (15 s).
        assert_eq!(ok.exit_code(1010.0), 0);
        assert!(
            ok.render(1010.0)
                .starts_with("tracker, run live, pid 7 (status_live.json): ok\n")
        );
        // 16 s old: stale.
        assert_eq!(ok.exit_code(1016.0), EXIT_ATTENTION);
        let text = ok.render(1016.0);
        assert!(
            text.contains("): STALE\n") && text.contains("the snapshot is 16.0s old"),
            "{text}"
        );
        let mut warned = s;
        warned
            .warnings
            .push("lidar: 500 frames late in the last interval".into());
        let w = Snapshots {
            read: vec![(PathBuf::from("status_live.json"), warned)],
            errors: vec!["status_bad.json: not JSON".into()],
        };
        assert!(w.render(1010.0).contains("): NEEDS ATTENTION\n"));
        assert!(
            w.render(1010.0)
                .contains("warnings:\n    - lidar: 500 frames late")
        );
        // A read error outranks attention.
        assert_eq!(w.exit_code(1010.0), EXIT_READ_ERROR);
    }

    #[test]
    fn an_empty_folder_is_named() {
        let d = std::env::temp_dir().join(format!("launcher-status-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("dir");
        let e = files(&d, &[]).expect_err("no status files");
        assert!(e.to_string().contains("no status_*.json in"), "{e}");
        let explicit = [d.join("a.json")];
        assert_eq!(files(&d, &explicit).expect("explicit"), explicit);
        let _ = std::fs::remove_dir_all(&d);
    }
}
