//! One child process at the operating-system level: starting it in a process group of its own,
//! set to die with the supervisor (`setpgid`, `PR_SET_PDEATHSIG`, the parent check), with its
//! log; signalling its group; reaping it with `wait4` and its resource usage; how it ended
//! ([`ExitStatus`], [`Exit`]); and two helpers for callers ([`pid_alive`], [`last_lines`]).

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use crate::{ChildSpec, LaunchError};

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitStatus {
    /// It exited with this code.
    Code(i32),
    /// A signal killed it.
    Signal(i32),
}

impl ExitStatus {
    /// Whether it exited with code 0.
    pub fn success(self) -> bool {
        self == Self::Code(0)
    }

    pub(crate) fn from_wait(status: i32) -> Self {
        if libc::WIFSIGNALED(status) {
            Self::Signal(libc::WTERMSIG(status))
        } else {
            Self::Code(libc::WEXITSTATUS(status))
        }
    }
}

/// The name of a common signal.
fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTERM => "SIGTERM",
        _ => "?",
    }
}

impl fmt::Display for ExitStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Code(c) => write!(f, "exit status {c}"),
            Self::Signal(s) => write!(f, "signal {s} ({})", signal_name(*s)),
        }
    }
}

/// One exit of a child.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exit {
    /// The pid that exited.
    pub pid: u32,
    /// How it ended.
    pub status: ExitStatus,
    /// How long it ran.
    pub ran_for: Duration,
    /// User CPU time, s.
    pub user_s: f64,
    /// System CPU time, s.
    pub sys_s: f64,
}

/// Whether `pid` exists as a process that has not exited (a zombie counts as exited).
pub fn pid_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name.
        Ok(stat) => stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

/// The last `n` lines of a log, starting at its last `Error:` line when it has one (what a
/// failing roadfuse process printed last).
pub fn last_lines(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    let from = lines
        .iter()
        .rposition(|l| l.starts_with("Error:"))
        .unwrap_or(lines.len().saturating_sub(n));
    lines[from..lines.len().min(from + n)].join("\n")
}

/// Sends `sig` to the process group of `pid` (its own, see the crate docs), or, if the group
/// does not exist (yet) and `or_pid`, to `pid` alone (only for a pid not yet reaped).
pub(crate) fn signal_group(pid: u32, sig: i32, or_pid: bool) {
    let Ok(pid) = i32::try_from(pid) else {
        return;
    };
    // SAFETY: kill(2) with a negative pid signals that process group; no memory is involved.
    let r = unsafe { libc::kill(-pid, sig) };
    if r != 0 && or_pid {
        // SAFETY: as above, the process alone.
        unsafe {
            libc::kill(pid, sig);
        }
    }
}

/// `wait4` on `pid`: `Some((status, user_s, sys_s))` once it has exited.
pub(crate) fn reap(pid: u32, block: bool) -> Option<(ExitStatus, f64, f64)> {
    let pid = i32::try_from(pid).ok()?;
    let mut status = 0;
    // SAFETY: `rusage` is plain data, zero is a valid value.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let flags = if block { 0 } else { libc::WNOHANG };
    loop {
        // SAFETY: wait4 on a pid this supervisor started, with valid out-pointers.
        let r = unsafe { libc::wait4(pid, &mut status, flags, &mut ru) };
        if r == pid {
            let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
            return Some((
                ExitStatus::from_wait(status),
                secs(ru.ru_utime),
                secs(ru.ru_stime),
            ));
        }
        if r == -1 && std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
            continue;
        }
        if r == -1 {
            // ECHILD: reaped elsewhere; report it as gone with an unknown status.
            return Some((ExitStatus::Code(-1), 0.0, 0.0));
        }
        return None;
    }
}

/// Opens the log (truncated on the first start, appended to afterwards) and starts the child
/// in its own process group, set to die with this process.
pub(crate) fn start(spec: &ChildSpec, starts: u32) -> Result<u32, LaunchError> {
    let log_err = |source| LaunchError::Log {
        name: spec.name.clone(),
        path: spec.log.display().to_string(),
        source,
    };
    let mut out = if starts == 0 {
        File::create(&spec.log)
    } else {
        OpenOptions::new().append(true).create(true).open(&spec.log)
    }
    .map_err(log_err)?;
    if starts > 0 {
        writeln!(
            out,
            "--- roadfuse-launcher: restart {starts} of {} ---",
            spec.name
        )
        .map_err(log_err)?;
    }
    let err = out.try_clone().map_err(log_err)?;
    // SAFETY: getpid(2) has no preconditions.
    let parent = unsafe { libc::getpid() };
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .envs(spec.envs.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err);
    // SAFETY: the closure runs in the forked child before exec and only makes
    // async-signal-safe system calls (setpgid, prctl, getppid); it allocates nothing (the
    // error is built from a raw OS error code).
    unsafe {
        cmd.pre_exec(move || {
            if libc::setpgid(0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The supervisor died between fork and prctl: the death signal will never come.
            if libc::getppid() != parent {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
    let child = cmd.spawn().map_err(|source| LaunchError::Spawn {
        name: spec.name.clone(),
        program: spec.program.display().to_string(),
        source,
    })?;
    // The supervisor reaps by pid (wait4, with resource usage); the handle is not needed.
    Ok(child.id())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_status_reads_like_the_shell() {
        assert_eq!(ExitStatus::Code(3).to_string(), "exit status 3");
        assert_eq!(ExitStatus::Signal(9).to_string(), "signal 9 (SIGKILL)");
        assert!(ExitStatus::Code(0).success());
        assert!(!ExitStatus::Signal(15).success());
    }

    #[test]
    fn last_lines_start_at_the_error_line() {
        let dir = std::env::temp_dir().join(format!("launcher-ll-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let p = dir.join("x.log");
        std::fs::write(&p, "a\nb\nError: boom\ncaused by\nc\n").expect("write");
        assert_eq!(last_lines(&p, 2), "Error: boom\ncaused by");
        std::fs::write(&p, "a\nb\nc\n").expect("write");
        assert_eq!(last_lines(&p, 2), "b\nc");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
