//! `roadfuse status`: reads the periodic health snapshots (`status_<run>.json`, written by the
//! tracker every health interval; `roadfuse_pipeline::health`) and prints, per process, how old
//! the snapshot is, the step and latency figures, a table per sensor and the warnings, or the
//! snapshots as JSON (`--json`).
//!
//! Exit status, for cron jobs and monitors: 0 all well; 1 a snapshot is stale (older than three
//! health intervals: the tracker is not running or hangs), has warnings, or a sensor is absent;
//! 2 a file or folder could not be read (named on stderr).

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};
use roadfuse_pipeline::health::{SensorState, Status, read_status};

/// Exit status: a snapshot needs attention (stale, warnings, absent sensor).
const EXIT_ATTENTION: i32 = 1;
/// Exit status: a file or folder could not be read.
const EXIT_READ_ERROR: i32 = 2;

/// Arguments of `roadfuse status`.
#[derive(clap::Args, Debug, Clone)]
pub struct StatusArgs {
    /// Folder holding the status files: every `status_*.json` in it is read.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Read this status file instead of the folder's (repeatable).
    #[arg(long)]
    pub file: Vec<PathBuf>,
    /// Print the snapshots as a JSON array instead of the tables (the exit status is the same).
    #[arg(long)]
    pub json: bool,
}

/// Runs `roadfuse status` and exits with its status (see the module documentation).
pub fn status(args: &StatusArgs) -> Result<()> {
    let code = match report(args, now_unix_s(), &mut std::io::stdout().lock()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("roadfuse status: {e:#}");
            EXIT_READ_ERROR
        }
    };
    if code != 0 {
        std::process::exit(code);
    }
    Ok(())
}

fn now_unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The status files to read: `--file`s, else every `status_*.json` of `--out`, sorted.
fn files(args: &StatusArgs) -> Result<Vec<PathBuf>> {
    if !args.file.is_empty() {
        return Ok(args.file.clone());
    }
    let dir = &args.out;
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("reading the folder {}", dir.display()))?;
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.with_context(|| format!("reading the folder {}", dir.display()))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with("status_") && name.ends_with(".json") {
            out.push(entry.path());
        }
    }
    out.sort();
    if out.is_empty() {
        bail!(
            "no status_*.json in {} (is the tracker running with --out {}?)",
            dir.display(),
            dir.display()
        );
    }
    Ok(out)
}

/// Prints the report of every file to `w`; returns the exit status. A file that cannot be read
/// is named on stderr (status 2) and the others are still printed.
fn report(args: &StatusArgs, now_unix_s: f64, w: &mut dyn std::io::Write) -> Result<i32> {
    let paths = files(args)?;
    let mut code = 0;
    let mut snapshots = Vec::new();
    for path in &paths {
        match read_status(path) {
            Ok(s) => snapshots.push((path.clone(), s)),
            Err(e) => {
                eprintln!("roadfuse status: {e}");
                code = EXIT_READ_ERROR;
            }
        }
    }
    for (_, s) in &snapshots {
        if code == 0 && needs_attention(s, now_unix_s) {
            code = EXIT_ATTENTION;
        }
    }
    if args.json {
        let all: Vec<&Status> = snapshots.iter().map(|(_, s)| s).collect();
        let text = serde_json::to_string_pretty(&all).context("encoding the snapshots")?;
        writeln!(w, "{text}")?;
    } else {
        for (i, (path, s)) in snapshots.iter().enumerate() {
            if i > 0 {
                writeln!(w)?;
            }
            write!(w, "{}", render(path, s, now_unix_s))?;
        }
    }
    Ok(code)
}

/// Stale, warned about, or with an absent sensor.
fn needs_attention(s: &Status, now_unix_s: f64) -> bool {
    s.is_stale(now_unix_s)
        || !s.warnings.is_empty()
        || s.sensors.iter().any(|x| x.state == SensorState::Absent)
}

/// `1h02m03s`, `4m05s`, `6.1s`.
fn duration(s: f64) -> String {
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
fn render(path: &Path, s: &Status, now_unix_s: f64) -> String {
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
        "sensor", "state", "rate[Hz]", "received", "accepted", "late", "overflow", "invalid",
        "restarts", "silent",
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
}
