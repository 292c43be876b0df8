//! Real-time options of a process, from `config/runtime.toml`: CPU pinning, a SCHED_FIFO
//! priority, and how the process waits for input ([`WaitMode`]).
//!
//! ```toml
//! [default]               # every process
//! wait = "event"          # "poll" (busy-poll) | "event" (block on the iceoryx2 wake event)
//!
//! [process.tracker]       # one block per process role (tracker, radar-driver, cv-bridge, …)
//! cpus = [1]              # pin to these CPUs (sched_setaffinity)
//! fifo_priority = 50      # SCHED_FIFO at this priority, 1..=99 (sched_setscheduler)
//! send_timeout_ms = 20    # a driver gives up on a reader whose queue stays full this long
//! ```
//!
//! `send_timeout_ms` (0..=600000) is the back-pressure bound of a driver's detection publisher
//! (`transport::SendPolicy`): absent, a replay waits `SendPolicy::REPLAY_MS` and a live driver
//! `SendPolicy::LIVE_MS`; 0 never waits (a full reader loses the frame at once).
//!
//! A `[process.<role>]` value overrides the `[default]` one field by field. Every problem of the
//! file is listed at once, each as `file: key: message`. [`apply`] never falls back silently: a
//! CPU that is not available or a SCHED_FIFO request the OS refuses is an error that says what
//! to change.

use std::collections::BTreeMap;

use serde::Deserialize;
use thiserror::Error;

use crate::transport::WaitMode;

/// One block of the file (`[default]` or `[process.<role>]`); absent fields inherit.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessOptions {
    /// `"poll"` or `"event"`.
    pub wait: Option<String>,
    /// CPUs to pin the process to.
    pub cpus: Option<Vec<usize>>,
    /// SCHED_FIFO priority, 1..=99.
    pub fifo_priority: Option<i64>,
    /// A driver's send timeout towards a reader with a full queue, ms.
    pub send_timeout_ms: Option<u64>,
}

/// `config/runtime.toml`.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeFile {
    /// Options of every process.
    #[serde(default)]
    pub default: ProcessOptions,
    /// Per-role overrides.
    #[serde(default)]
    pub process: BTreeMap<String, ProcessOptions>,
    /// `[record]`: a live deployment (`roadfuse serve`) records everything to MCAP.
    pub record: Option<RecordBlock>,
    /// `[view]`: a live deployment serves the Foxglove live view.
    pub view: Option<ViewBlock>,
}

/// `[record]` of the runtime file: the recorder a live deployment starts (`roadfuse record
/// --out-dir`; a restarted recorder begins a new file).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordBlock {
    /// The recordings' folder; relative: inside the deployment's output folder.
    #[serde(default = "RecordBlock::default_dir")]
    pub dir: String,
    /// Rotate to a new file past this many MiB (0: never by size).
    #[serde(default = "RecordBlock::default_max_mb")]
    pub max_mb: u64,
    /// Rotate to a new file after this long, s (0: never by time).
    #[serde(default = "RecordBlock::default_max_duration_s")]
    pub max_duration_s: f64,
}

impl Default for RecordBlock {
    fn default() -> Self {
        Self {
            dir: Self::default_dir(),
            max_mb: Self::default_max_mb(),
            max_duration_s: Self::default_max_duration_s(),
        }
    }
}

impl RecordBlock {
    fn default_dir() -> String {
        "recordings".to_owned()
    }
    fn default_max_mb() -> u64 {
        1024
    }
    fn default_max_duration_s() -> f64 {
        3600.0
    }
}

/// `[view]` of the runtime file: the Foxglove WebSocket server a live deployment starts.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewBlock {
    /// The address to listen on (keep it on loopback unless the network is trusted: the
    /// protocol has no authentication).
    #[serde(default = "ViewBlock::default_host")]
    pub host: String,
    /// The port (0: any free port).
    #[serde(default = "ViewBlock::default_port")]
    pub port: u16,
}

impl ViewBlock {
    fn default_host() -> String {
        "127.0.0.1".to_owned()
    }
    fn default_port() -> u16 {
        8765
    }
}

/// Every problem found in a runtime file.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{}", .0.join("\n"))]
pub struct RtConfigErrors(pub Vec<String>);

/// The resolved options of one process.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Realtime {
    /// How the process waits for input.
    pub wait: WaitMode,
    /// CPUs to pin to; empty: no pinning.
    pub cpus: Vec<usize>,
    /// SCHED_FIFO priority; `None`: the normal scheduler.
    pub fifo_priority: Option<i32>,
    /// A driver's send timeout, ms; `None`: the default of its mode (replay or live).
    pub send_timeout_ms: Option<u64>,
}

impl core::fmt::Display for Realtime {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "wait {}", self.wait)?;
        if self.cpus.is_empty() {
            write!(f, ", not pinned")?;
        } else {
            write!(f, ", cpus {:?}", self.cpus)?;
        }
        match self.fifo_priority {
            Some(p) => write!(f, ", SCHED_FIFO {p}")?,
            None => write!(f, ", SCHED_OTHER")?,
        }
        match self.send_timeout_ms {
            Some(ms) => write!(f, ", send timeout {ms} ms"),
            None => write!(f, ", default send timeout"),
        }
    }
}

/// Highest CPU index accepted in a file (the size of a `cpu_set_t`).
pub const MAX_CPU: usize = 1023;

/// Highest `send_timeout_ms` accepted (10 minutes).
pub const MAX_SEND_TIMEOUT_MS: u64 = 600_000;

fn check_block(origin: &str, key: &str, o: &ProcessOptions, errors: &mut Vec<String>) {
    if let Some(w) = &o.wait
        && WaitMode::parse(w).is_none()
    {
        errors.push(format!(
            "{origin}: {key}.wait: {w:?} is not one of {}",
            WaitMode::NAMES
        ));
    }
    if let Some(cpus) = &o.cpus {
        if cpus.is_empty() {
            errors.push(format!(
                "{origin}: {key}.cpus: empty; omit the key for no pinning"
            ));
        }
        for (i, c) in cpus.iter().enumerate() {
            if *c > MAX_CPU {
                errors.push(format!("{origin}: {key}.cpus: CPU {c} is above {MAX_CPU}"));
            }
            if cpus[..i].contains(c) {
                errors.push(format!("{origin}: {key}.cpus: CPU {c} is listed twice"));
            }
        }
    }
    if let Some(p) = o.fifo_priority
        && !(1..=99).contains(&p)
    {
        errors.push(format!(
            "{origin}: {key}.fifo_priority: {p} is outside 1..=99; omit the key for the normal scheduler"
        ));
    }
    if let Some(ms) = o.send_timeout_ms
        && ms > MAX_SEND_TIMEOUT_MS
    {
        errors.push(format!(
            "{origin}: {key}.send_timeout_ms: {ms} is above {MAX_SEND_TIMEOUT_MS}; omit the key for the default of the mode"
        ));
    }
}

impl RuntimeFile {
    /// Parses and checks a runtime file; `origin` names it in messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, RtConfigErrors> {
        let file: Self = toml::from_str(text)
            .map_err(|e| RtConfigErrors(vec![format!("{origin}: {}", e.to_string().trim())]))?;
        let mut errors = Vec::new();
        check_block(origin, "default", &file.default, &mut errors);
        for (role, o) in &file.process {
            let ok = !role.is_empty()
                && role
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
            if !ok {
                errors.push(format!(
                    "{origin}: process.{role:?}: a role name is [A-Za-z0-9_-]+"
                ));
            }
            check_block(origin, &format!("process.{role}"), o, &mut errors);
        }
        if let Some(r) = &file.record {
            if r.dir.trim().is_empty() {
                errors.push(format!("{origin}: record.dir: must not be empty"));
            }
            if !(r.max_duration_s.is_finite() && r.max_duration_s >= 0.0) {
                errors.push(format!(
                    "{origin}: record.max_duration_s: must be finite and >= 0, got {}",
                    r.max_duration_s
                ));
            }
            if r.max_mb > u64::MAX / (1024 * 1024) {
                errors.push(format!("{origin}: record.max_mb: too large: {}", r.max_mb));
            }
        }
        if let Some(v) = &file.view
            && v.host.parse::<std::net::IpAddr>().is_err()
        {
            errors.push(format!(
                "{origin}: view.host: {:?} is not an IP address",
                v.host
            ));
        }
        if errors.is_empty() {
            Ok(file)
        } else {
            Err(RtConfigErrors(errors))
        }
    }

    /// Reads and checks `<dir>/runtime.toml`; `Ok(None)` when there is none (the processes then
    /// use the defaults). A file that cannot be read is an error naming it.
    pub fn load(dir: &std::path::Path) -> Result<Option<Self>, RtConfigErrors> {
        let path = dir.join("runtime.toml");
        match std::fs::read_to_string(&path) {
            Ok(text) => Self::from_toml(&text, &path.display().to_string()).map(Some),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(RtConfigErrors(vec![format!("{}: {e}", path.display())])),
        }
    }

    /// The options of the process `role`: its block over `[default]`, field by field.
    pub fn resolve(&self, role: &str) -> Realtime {
        let own = self.process.get(role);
        let wait = own
            .and_then(|o| o.wait.as_ref())
            .or(self.default.wait.as_ref());
        let cpus = own
            .and_then(|o| o.cpus.as_ref())
            .or(self.default.cpus.as_ref());
        let fifo = own
            .and_then(|o| o.fifo_priority)
            .or(self.default.fifo_priority);
        let send_timeout_ms = own
            .and_then(|o| o.send_timeout_ms)
            .or(self.default.send_timeout_ms);
        Realtime {
            // Checked in `from_toml`.
            wait: wait.and_then(|w| WaitMode::parse(w)).unwrap_or_default(),
            cpus: cpus.cloned().unwrap_or_default(),
            fifo_priority: fifo.map(|p| p as i32),
            send_timeout_ms,
        }
    }
}

/// A real-time option the OS refused.
#[derive(Debug, Error)]
pub enum RtError {
    /// A CPU of the pinning set is not available to this process.
    #[error(
        "{role}: cannot pin to CPUs {requested:?}: CPU {missing} is not available to this process (available: {available:?}); change cpus in [process.{role}] or [default] of the runtime configuration"
    )]
    CpuNotAvailable {
        /// Process role.
        role: String,
        /// The configured set.
        requested: Vec<usize>,
        /// The first CPU not available.
        missing: usize,
        /// The CPUs this process may use.
        available: Vec<usize>,
    },
    /// SCHED_FIFO was not permitted.
    #[error(
        "{role}: SCHED_FIFO priority {priority} is not permitted ({os}). Run the process as root, grant it CAP_SYS_NICE (setcap cap_sys_nice=ep <binary>), or allow real-time priorities for its user (RLIMIT_RTPRIO: `ulimit -r`, /etc/security/limits.conf); or remove fifo_priority from [process.{role}] / [default] of the runtime configuration. roadfuse does not fall back to the normal scheduler."
    )]
    FifoNotPermitted {
        /// Process role.
        role: String,
        /// The configured priority.
        priority: i32,
        /// The OS error.
        os: std::io::Error,
    },
    /// Another OS failure.
    #[error("{role}: {what}: {os}")]
    Os {
        /// Process role.
        role: String,
        /// Which call.
        what: &'static str,
        /// The OS error.
        os: std::io::Error,
    },
}

/// The CPUs this process may run on (its current affinity mask).
pub fn available_cpus() -> Result<Vec<usize>, std::io::Error> {
    // SAFETY: `cpu_set_t` is plain data; sched_getaffinity fills it for the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        if libc::sched_getaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok((0..=MAX_CPU)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect())
    }
}

/// Applies the pinning and the scheduler of `rt` to the calling thread (call it first thing in
/// `main`, before other threads start, so that they inherit it). The wait mode is for the
/// caller's loop. Returns the options as applied, for the log.
pub fn apply(role: &str, rt: &Realtime) -> Result<(), RtError> {
    if !rt.cpus.is_empty() {
        let available = available_cpus().map_err(|os| RtError::Os {
            role: role.to_owned(),
            what: "sched_getaffinity",
            os,
        })?;
        if let Some(&missing) = rt.cpus.iter().find(|c| !available.contains(c)) {
            return Err(RtError::CpuNotAvailable {
                role: role.to_owned(),
                requested: rt.cpus.clone(),
                missing,
                available,
            });
        }
        // SAFETY: as above; every CPU index is ≤ MAX_CPU (< CPU_SETSIZE).
        let rc = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            for &c in &rt.cpus {
                libc::CPU_SET(c, &mut set);
            }
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if rc != 0 {
            return Err(RtError::Os {
                role: role.to_owned(),
                what: "sched_setaffinity",
                os: std::io::Error::last_os_error(),
            });
        }
    }
    if let Some(priority) = rt.fifo_priority {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: plain system call on the calling thread with a valid parameter block.
        let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
        if rc != 0 {
            let os = std::io::Error::last_os_error();
            return Err(match os.raw_os_error() {
                Some(libc::EPERM) => RtError::FifoNotPermitted {
                    role: role.to_owned(),
                    priority,
                    os,
                },
                _ => RtError::Os {
                    role: role.to_owned(),
                    what: "sched_setscheduler(SCHED_FIFO)",
                    os,
                },
            });
        }
    }
    Ok(())
}

/// The calling thread's scheduling policy and priority as the OS reports them (for reports and
/// tests): `("SCHED_FIFO", 50)`, `("SCHED_OTHER", 0)`, ….
pub fn current_scheduler() -> (&'static str, i32) {
    // SAFETY: plain system calls on the calling thread.
    let (policy, prio) = unsafe {
        let mut p = libc::sched_param { sched_priority: 0 };
        let policy = libc::sched_getscheduler(0);
        libc::sched_getparam(0, &mut p);
        (policy, p.sched_priority)
    };
    let name = match policy {
        libc::SCHED_FIFO => "SCHED_FIFO",
        libc::SCHED_RR => "SCHED_RR",
        libc::SCHED_OTHER => "SCHED_OTHER",
        libc::SCHED_BATCH => "SCHED_BATCH",
        libc::SCHED_IDLE => "SCHED_IDLE",
        _ => "unknown",
    };
    (name, prio)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn process_blocks_override_the_default_field_by_field() {
        let f = RuntimeFile::from_toml(
            r#"
[default]
wait = "poll"
cpus = [0]

send_timeout_ms = 1000

[process.tracker]
wait = "event"
fifo_priority = 20

[process.probe]
cpus = [0, 1]

[process.radar-driver]
send_timeout_ms = 0
"#,
            "rt.toml",
        )
        .expect("valid");
        assert_eq!(
            f.resolve("tracker"),
            Realtime {
                wait: WaitMode::Event,
                cpus: vec![0],
                fifo_priority: Some(20),
                send_timeout_ms: Some(1000),
            }
        );
        assert_eq!(
            f.resolve("probe"),
            Realtime {
                wait: WaitMode::Poll,
                cpus: vec![0, 1],
                fifo_priority: None,
                send_timeout_ms: Some(1000),
            }
        );
        assert_eq!(
            f.resolve("radar-driver"),
            Realtime {
                wait: WaitMode::Poll,
                cpus: vec![0],
                fifo_priority: None,
                send_timeout_ms: Some(0),
            }
        );
        assert_eq!(
            RuntimeFile::default().resolve("x"),
            Realtime::default(),
            "no file: event wait, no pinning, normal scheduler"
        );
        assert_eq!(Realtime::default().wait, WaitMode::Event);
    }

    #[test]
    fn record_and_view_blocks_default_and_are_checked() {
        let f =
            RuntimeFile::from_toml("[record]\n[view]\nport = 9000\n", "rt.toml").expect("valid");
        let r = f.record.expect("record");
        assert_eq!(
            (r.dir.as_str(), r.max_mb, r.max_duration_s),
            ("recordings", 1024, 3600.0)
        );
        let v = f.view.expect("view");
        assert_eq!((v.host.as_str(), v.port), ("127.0.0.1", 9000));
        assert_eq!(
            RuntimeFile::from_toml("", "rt.toml").expect("empty").record,
            None,
            "no block: no recorder"
        );
        let e = RuntimeFile::from_toml(
            "[record]\ndir = \" \"\nmax_duration_s = -1.0\n[view]\nhost = \"localhost:1\"\n",
            "rt.toml",
        )
        .expect_err("refused")
        .to_string();
        for what in ["record.dir", "record.max_duration_s", "view.host"] {
            assert!(e.contains(&format!("rt.toml: {what}")), "{e}");
        }
        assert!(RuntimeFile::from_toml("[record]\nmax_gb = 1\n", "rt.toml").is_err());
    }

    #[test]
    fn every_problem_is_listed_at_once() {
        let e = RuntimeFile::from_toml(
            r#"
[default]
wait = "spin"
cpus = []

[process.tracker]
fifo_priority = 0
cpus = [1, 1, 5000]
send_timeout_ms = 600001

[process."bad name"]
wait = "poll"
"#,
            "rt.toml",
        )
        .expect_err("invalid");
        let text = e.to_string();
        for needle in [
            "rt.toml: default.wait: \"spin\" is not one of poll, event",
            "rt.toml: default.cpus: empty",
            "rt.toml: process.tracker.fifo_priority: 0 is outside 1..=99",
            "rt.toml: process.tracker.cpus: CPU 1 is listed twice",
            "rt.toml: process.tracker.cpus: CPU 5000 is above 1023",
            "rt.toml: process.\"bad name\": a role name",
            "rt.toml: process.tracker.send_timeout_ms: 600001 is above 600000",
        ] {
            assert!(text.contains(needle), "missing {needle:?} in:\n{text}");
        }
        assert_eq!(e.0.len(), 7, "{text}");
        let unknown = RuntimeFile::from_toml("[default]\nwiat = \"poll\"\n", "rt.toml")
            .expect_err("unknown key");
        assert!(
            unknown.to_string().contains("rt.toml") && unknown.to_string().contains("wiat"),
            "{unknown}"
        );
    }

    #[test]
    fn pinning_to_an_available_cpu_takes_effect_and_a_missing_one_is_refused() {
        // On a thread of its own, so that the test harness's threads keep their affinity.
        std::thread::spawn(|| {
            let available = available_cpus().expect("affinity");
            let first = available[0];
            apply(
                "test",
                &Realtime {
                    cpus: vec![first],
                    ..Realtime::default()
                },
            )
            .expect("pin");
            assert_eq!(available_cpus().expect("affinity"), vec![first]);
            let err = apply(
                "test",
                &Realtime {
                    cpus: vec![MAX_CPU],
                    ..Realtime::default()
                },
            )
            .expect_err("not available");
            let msg = err.to_string();
            assert!(
                msg.contains("CPU 1023 is not available") && msg.contains(&format!("[{first}]")),
                "{msg}"
            );
        })
        .join()
        .expect("thread");
    }
}
