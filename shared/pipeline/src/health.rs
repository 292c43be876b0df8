//! Live status of a running process: the periodic health snapshot the tracker node produces
//! (issue 11, "Live status"), its one-line log form, and the small JSON status file that
//! `roadfuse status` reads.
//!
//! The snapshot is built once per health interval (seconds), never per step, so building it may
//! allocate. The status file is replaced atomically (written beside the target, then renamed), so
//! a reader never sees a half-written file, and a crash leaves the previous snapshot in place.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// Version of the status file layout; bumped when a field changes meaning.
pub const STATUS_VERSION: u32 = 1;

/// Where a sensor stands, as the scheduler sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorState {
    /// No frame received yet.
    Waiting,
    /// Frames are arriving.
    Live,
    /// Silent past its timeout: steps fire without it.
    Absent,
    /// Sent its end-of-stream frame (a replay finished, or a driver was stopped).
    Ended,
}

impl SensorState {
    /// The lower-case name used in the log line and the status file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Waiting => "waiting",
            Self::Live => "live",
            Self::Absent => "absent",
            Self::Ended => "ended",
        }
    }
}

/// One sensor's health in a [`Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorStatus {
    /// Configured sensor name.
    pub name: String,
    /// Configured sensor id.
    pub id: u16,
    /// Where it stands.
    pub state: SensorState,
    /// Accepted frames per second over the last interval.
    pub rate_hz: f64,
    /// Frames received from its service since start.
    pub received: u64,
    /// Frames accepted by the scheduler since start.
    pub accepted: u64,
    /// Frames dropped because their window had closed (beyond the late-frame horizon), since
    /// start.
    pub late: u64,
    /// Frames that came after their step fired but within the horizon, folded in by re-running
    /// (`tracker.toml [live]`), since start. Absent in status files written before it existed.
    #[serde(default)]
    pub folded: u64,
    /// Frames dropped because the sensor's slots were full, since start.
    pub overflow: u64,
    /// Frames or detections dropped at the input boundary since start, by reason
    /// (`(reason, count)`, reasons with a zero count left out).
    pub invalid: Vec<(String, u64)>,
    /// Times the sensor came back after an end-of-stream or an absence.
    pub restarts: u64,
    /// Newest accepted sample stamp, ns.
    pub newest_stamp_ns: Option<i64>,
    /// Wall time since its last frame, s (`None` before the first).
    pub silent_s: Option<f64>,
}

impl SensorStatus {
    /// Total of [`Self::invalid`].
    pub fn invalid_total(&self) -> u64 {
        self.invalid.iter().map(|(_, n)| n).sum()
    }
}

/// A periodic health snapshot of one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Status {
    /// [`STATUS_VERSION`] of the writer.
    pub version: u32,
    /// Process role (`tracker`, …).
    pub process: String,
    /// Run or deployment name.
    pub run: String,
    /// Process id.
    pub pid: u32,
    /// When the snapshot was taken, Unix seconds.
    pub unix_time_s: f64,
    /// Since the process started, s.
    pub uptime_s: f64,
    /// The health interval, s (a reader calls the file stale after a few of these).
    pub interval_s: f64,
    /// Steps fired since start.
    pub steps: u64,
    /// Steps fired in the last interval.
    pub steps_interval: u64,
    /// Confirmed tracks published at the last step.
    pub confirmed_tracks: u64,
    /// Update-loop (`Tracker::step`) p99 over the last interval, µs (`None`: no step).
    pub update_p99_us: Option<f64>,
    /// Update-loop maximum over the last interval, µs.
    pub update_max_us: Option<f64>,
    /// Per sensor, in configured order.
    pub sensors: Vec<SensorStatus>,
    /// What an operator should look at, in words (empty when all is well).
    pub warnings: Vec<String>,
}

impl Status {
    /// Whether a snapshot taken at `unix_time_s` is older than three intervals at `now_unix_s`.
    pub fn is_stale(&self, now_unix_s: f64) -> bool {
        now_unix_s - self.unix_time_s > 3.0 * self.interval_s.max(1.0)
    }
}

impl fmt::Display for Status {
    /// The one-line log form: `steps=… (+…) tracks=… update_p99=…us | <sensor> live 10.0Hz acc=… late=… inv=… rst=… | …`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "steps={} (+{}) tracks={}",
            self.steps, self.steps_interval, self.confirmed_tracks
        )?;
        match self.update_p99_us {
            Some(p) => write!(f, " update_p99={p:.1}us")?,
            None => write!(f, " update_p99=-")?,
        }
        for s in &self.sensors {
            write!(
                f,
                " | {} {} {:.1}Hz acc={} late={} fold={} ovf={} inv={} rst={}",
                s.name,
                s.state.name(),
                s.rate_hz,
                s.accepted,
                s.late,
                s.folded,
                s.overflow,
                s.invalid_total(),
                s.restarts
            )?;
        }
        Ok(())
    }
}

/// Why a status file could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum StatusError {
    /// The file system refused.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not a status file of this version.
    #[error("{path}: not a roadfuse status file: {reason}")]
    Format {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// The status file of `run` inside `out`.
pub fn status_path(out: &Path, run: &str) -> PathBuf {
    out.join(format!("status_{run}.json"))
}

/// Replaces `path` with `status` atomically (a temporary file beside it, then a rename).
pub fn write_status(path: &Path, status: &Status) -> Result<(), StatusError> {
    let io = |source| StatusError::Io {
        path: path.display().to_string(),
        source,
    };
    let text = serde_json::to_vec_pretty(status).map_err(|e| StatusError::Format {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    {
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&text).map_err(io)?;
        f.write_all(b"\n").map_err(io)?;
    }
    std::fs::rename(&tmp, path).map_err(io)
}

/// Reads a status file written by [`write_status`].
pub fn read_status(path: &Path) -> Result<Status, StatusError> {
    let text = std::fs::read_to_string(path).map_err(|source| StatusError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let status: Status = serde_json::from_str(&text).map_err(|e| StatusError::Format {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    if status.version != STATUS_VERSION {
        return Err(StatusError::Format {
            path: path.display().to_string(),
            reason: format!(
                "version {} (this build reads {STATUS_VERSION})",
                status.version
            ),
        });
    }
    Ok(status)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Status {
        Status {
            version: STATUS_VERSION,
            process: "tracker".into(),
            run: "live".into(),
            pid: 42,
            unix_time_s: 1_000.0,
            uptime_s: 12.5,
            interval_s: 5.0,
            steps: 125,
            steps_interval: 50,
            confirmed_tracks: 7,
            update_p99_us: Some(41.25),
            update_max_us: Some(80.0),
            sensors: vec![SensorStatus {
                name: "radar".into(),
                id: 1,
                state: SensorState::Live,
                rate_hz: 10.0,
                received: 126,
                accepted: 120,
                late: 2,
                folded: 5,
                overflow: 0,
                invalid: vec![("stamp_future".into(), 3), ("schema".into(), 1)],
                restarts: 1,
                newest_stamp_ns: Some(12_500_000_000),
                silent_s: Some(0.05),
            }],
            warnings: vec![],
        }
    }

    #[test]
    fn status_round_trips_through_the_file() {
        let dir = std::env::temp_dir().join(format!("roadfuse-health-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = status_path(&dir, "live");
        let s = sample();
        write_status(&path, &s).expect("write");
        assert_eq!(read_status(&path).expect("read"), s);
        // A newer snapshot replaces the old one whole.
        let mut t = s.clone();
        t.steps = 175;
        write_status(&path, &t).expect("rewrite");
        assert_eq!(read_status(&path).expect("read").steps, 175);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn times_round_trip_bit_exactly_through_json() {
        // serde_json's default float parser may be 1 ULP off; the status file needs its
        // `float_roundtrip` feature (workspace Cargo.toml) for a reader to see what was written.
        let mut x = 0x9E37_79B9_7F4A_7C15_u64;
        for _ in 0..10_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let t = 1.7e9 + (x >> 11) as f64 / (1u64 << 53) as f64 * 1e8;
            let back: f64 =
                serde_json::from_str(&serde_json::to_string(&t).expect("ser")).expect("de");
            assert_eq!(back.to_bits(), t.to_bits(), "{t}");
        }
    }

    #[test]
    fn log_line_names_every_sensor_and_the_invalid_total() {
        let line = sample().to_string();
        assert_eq!(
            line,
            "steps=125 (+50) tracks=7 update_p99=41.2us | radar live 10.0Hz acc=120 late=2 fold=5 ovf=0 inv=4 rst=1"
        );
    }

    #[test]
    fn staleness_is_three_intervals() {
        let s = sample();
        assert!(!s.is_stale(1_014.9));
        assert!(s.is_stale(1_015.1));
    }

    #[test]
    fn a_foreign_file_is_refused_with_its_path() {
        let dir = std::env::temp_dir().join(format!("roadfuse-health-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("status_x.json");
        std::fs::write(&path, "{\"version\": 1}").expect("write");
        let e = read_status(&path).unwrap_err().to_string();
        assert!(
            e.contains("status_x.json") && e.contains("not a roadfuse status file"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
