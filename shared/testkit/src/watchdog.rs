//! A watchdog for the child processes of a test, and bounded waits.
//!
//! - [`ChildGuard`]: a spawned child that is killed (SIGKILL, to its whole process group when it
//!   was spawned as a group leader) and reaped when the guard drops, so that a failing assertion
//!   never leaves a process behind;
//! - [`ChildGuard::wait_with_deadline`] and [`ChildGuard::output_with_deadline`]: wait for the
//!   child's exit *event* (a waiter thread blocked in `waitid`, received with a timeout), not
//!   by polling; at the deadline the child is killed, reaped, and the test fails naming what
//!   it waited for;
//! - [`wait_for`]: for conditions that have no event to wait on (a file appearing, a pid in a
//!   status file changing), polls the condition against a deadline.
//!
//! Deadlines here are watchdogs, generous bounds that fail a test only when the awaited thing
//! never happens; no test asserts how long something took.

use std::io::Read;
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, ExitStatus, Output};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The default watchdog of a test's waits: long enough for a loaded two-core machine.
pub const WATCHDOG: Duration = Duration::from_secs(60);

/// Pacing of [`wait_for`]'s polls.
const POLL_INTERVAL: Duration = Duration::from_millis(5);

/// A child process of a test, killed and reaped on drop.
#[derive(Debug)]
pub struct ChildGuard {
    child: Option<Child>,
    /// Whether the child leads its own process group (then the group is signalled).
    group: bool,
}

impl ChildGuard {
    /// Spawns `cmd`.
    ///
    /// # Panics
    /// If the command cannot be started (the message names the program).
    pub fn spawn(cmd: &mut Command) -> Self {
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("starting {:?}: {e}", cmd.get_program()));
        Self::new(child)
    }

    /// Spawns `cmd` as the leader of a new process group: the guard's kill reaches everything
    /// the child started in its group.
    ///
    /// # Panics
    /// As [`Self::spawn`].
    pub fn spawn_group(cmd: &mut Command) -> Self {
        let mut guard = Self::spawn(cmd.process_group(0));
        guard.group = true;
        guard
    }

    /// Guards an already spawned child (not a group leader).
    pub fn new(child: Child) -> Self {
        Self {
            child: Some(child),
            group: false,
        }
    }

    /// The child's pid.
    pub fn id(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// The child's pid as a `pid_t`.
    fn pid(&self) -> libc::pid_t {
        libc::pid_t::try_from(self.id()).unwrap_or(0)
    }

    /// The guarded child (for its pipes). `None` once it was waited for.
    pub fn child_mut(&mut self) -> Option<&mut Child> {
        self.child.as_mut()
    }

    /// Sends `signal` to the child (only to it, not its group).
    ///
    /// # Panics
    /// If the child was already waited for, or the signal cannot be sent.
    pub fn signal(&self, signal: libc::c_int) {
        assert!(self.child.is_some(), "signal: the child was already reaped");
        // SAFETY: kill(2) of our own child, which is not reaped yet (so its pid is not reused).
        let rc = unsafe { libc::kill(self.pid(), signal) };
        assert_eq!(rc, 0, "kill({}, {signal}) failed", self.id());
    }

    /// SIGKILL to the child, or to its group.
    fn kill(&self) {
        if self.child.is_none() {
            return;
        }
        let pid = self.pid();
        // SAFETY: kill(2)/killpg(2) of our own child, not reaped yet; errors (already dead) are
        // harmless.
        unsafe {
            if self.group {
                libc::killpg(pid, libc::SIGKILL);
            } else {
                libc::kill(pid, libc::SIGKILL);
            }
        }
    }

    /// Waits for the child to exit, at most `limit`, and reaps it. At the deadline the child
    /// (or its group) is killed and reaped and the test fails with `what`.
    ///
    /// # Panics
    /// At the deadline, or if the child was already waited for.
    pub fn wait_with_deadline(&mut self, what: &str, limit: Duration) -> ExitStatus {
        let exited = exit_event(self.pid());
        let timed_out = exited.recv_timeout(limit).is_err();
        if timed_out {
            self.kill();
        }
        let mut child = self
            .child
            .take()
            .expect("wait: the child was already reaped");
        let status = child.wait().expect("reaping the child");
        if timed_out && self.group {
            // Whatever else is left of the group goes with it.
            // SAFETY: killpg(2) of the group our child led; harmless if it is empty.
            unsafe {
                libc::killpg(
                    libc::pid_t::try_from(child.id()).unwrap_or(0),
                    libc::SIGKILL,
                )
            };
        }
        assert!(
            !timed_out,
            "watchdog: {what}: pid {} did not exit within {limit:?} (killed)",
            child.id()
        );
        status
    }

    /// [`Self::wait_with_deadline`], collecting the child's piped stdout and stderr (read on
    /// their own threads while waiting, so that a full pipe cannot stall the child).
    ///
    /// # Panics
    /// As [`Self::wait_with_deadline`].
    pub fn output_with_deadline(mut self, what: &str, limit: Duration) -> Output {
        let child = self.child.as_mut().expect("the child was already reaped");
        let stdout = child.stdout.take().map(drain);
        let stderr = child.stderr.take().map(drain);
        let status = self.wait_with_deadline(what, limit);
        let collect = |h: Option<std::thread::JoinHandle<Vec<u8>>>| {
            h.map(|h| h.join().unwrap_or_default()).unwrap_or_default()
        };
        Output {
            status,
            stdout: collect(stdout),
            stderr: collect(stderr),
        }
    }

    /// Gives up the guard: the child is no longer killed on drop.
    pub fn into_inner(mut self) -> Option<Child> {
        self.child.take()
    }
}

impl Drop for ChildGuard {
    fn drop(&mut self) {
        self.kill();
        if let Some(mut c) = self.child.take() {
            let _ = c.wait();
        }
    }
}

/// Reads a pipe to its end on a thread of its own.
fn drain(mut pipe: impl Read + Send + 'static) -> std::thread::JoinHandle<Vec<u8>> {
    std::thread::spawn(move || {
        let mut buf = Vec::new();
        let _ = pipe.read_to_end(&mut buf);
        buf
    })
}

/// A channel that receives `()` when `pid` (a child of this process) has exited. The waiter
/// thread observes the exit with `WNOWAIT`, leaving the child to be reaped by its owner, so
/// that the pid cannot be reused while the owner may still signal it.
fn exit_event(pid: libc::pid_t) -> mpsc::Receiver<()> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name(format!("exit-of-{pid}"))
        .spawn(move || {
            loop {
                // SAFETY: an all-zero siginfo_t is a valid out-parameter for waitid(2).
                let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
                // SAFETY: waitid(2) on our own child with a valid out-pointer; WNOWAIT leaves
                // it a zombie for its owner to reap.
                let rc = unsafe {
                    libc::waitid(
                        libc::P_PID,
                        libc::id_t::try_from(pid).unwrap_or(0),
                        &mut info,
                        libc::WEXITED | libc::WNOWAIT,
                    )
                };
                if rc == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
                    break;
                }
            }
            let _ = tx.send(());
        })
        .expect("starting the exit waiter thread");
    rx
}

/// Whether process `pid` has a handler installed for `signal` (its `SigCgt` mask in
/// `/proc/<pid>/status`): the condition to wait for before signalling a child that must catch
/// the signal, rather than a pause that hopes it got that far.
pub fn catches_signal(pid: u32, signal: libc::c_int) -> bool {
    let Ok(status) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return false;
    };
    status
        .lines()
        .find_map(|l| l.strip_prefix("SigCgt:"))
        .and_then(|m| u64::from_str_radix(m.trim(), 16).ok())
        .zip(u32::try_from(signal - 1).ok())
        .is_some_and(|(mask, bit)| bit < 64 && mask & (1 << bit) != 0)
}

/// Calls `f` until it returns `Some`, at most `limit`, pacing the polls by a few ms; fails the
/// test with `what` at the deadline. For conditions without an event to wait on (a file's
/// content, a pid in a status file); a child's exit has one, see
/// [`ChildGuard::wait_with_deadline`]. The pause between polls only paces them: the
/// condition, not the pause, is what the caller waits for.
///
/// # Panics
/// At the deadline.
pub fn wait_for<T>(what: &str, limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "watchdog: {what} (not within {limit:?})"
        );
        std::thread::sleep(POLL_INTERVAL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Stdio;

    fn sh(script: &str) -> Command {
        let mut c = Command::new("/bin/sh");
        c.args(["-c", script]);
        c
    }

    fn alive(pid: u32) -> bool {
        // /proc/<pid>/stat's state after the command name; a zombie counts as gone.
        std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            .and_then(|s| {
                s.rsplit_once(')')
                    .map(|(_, r)| !r.trim_start().starts_with('Z'))
            })
            .unwrap_or(false)
    }

    #[test]
    fn a_child_that_exits_is_reaped_with_its_status_and_output() {
        let g = ChildGuard::spawn(
            sh("echo out; echo err >&2; exit 3")
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        );
        let o = g.output_with_deadline("sh exits", WATCHDOG);
        assert_eq!(o.status.code(), Some(3));
        assert_eq!(o.stdout, b"out\n");
        assert_eq!(o.stderr, b"err\n");
    }

    #[test]
    fn a_child_past_its_deadline_is_killed_and_the_wait_fails() {
        let mut g = ChildGuard::spawn(&mut sh("exec sleep 60"));
        let pid = g.id();
        let failed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            g.wait_with_deadline("sleep 60", Duration::from_millis(50))
        }));
        let msg = failed.expect_err("the wait failed at the deadline");
        let msg = msg.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(msg.contains("watchdog: sleep 60"), "{msg}");
        assert!(!alive(pid), "killed and reaped");
    }

    #[test]
    fn dropping_the_guard_kills_the_whole_group() {
        let dir = std::env::temp_dir().join(format!("testkit-group-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let pid_file = dir.join("grandchild.pid");
        let g = ChildGuard::spawn_group(&mut sh(&format!(
            "sleep 60 & echo $! > {}.tmp; mv {0}.tmp {0}; wait",
            pid_file.display()
        )));
        let child = g.id();
        let grandchild: u32 = wait_for("the grandchild's pid", WATCHDOG, || {
            std::fs::read_to_string(&pid_file).ok()?.trim().parse().ok()
        });
        assert!(alive(grandchild));
        drop(g);
        assert!(!alive(child), "the child is killed and reaped");
        // The grandchild is not our child: it dies of the SIGKILL, then init reaps it.
        wait_for("the grandchild dies with its group", WATCHDOG, || {
            (!alive(grandchild)).then_some(())
        });
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_trap_shows_as_a_caught_signal() {
        // The shell idles in `sleep 1` (a trap runs between commands), not to pace the test.
        let g = ChildGuard::spawn(
            sh("trap 'exit 0' USR1; while :; do sleep 1; done").stdout(Stdio::piped()),
        );
        let pid = g.id();
        wait_for("sh traps SIGUSR1", WATCHDOG, || {
            catches_signal(pid, libc::SIGUSR1).then_some(())
        });
        assert!(!catches_signal(std::process::id(), libc::SIGUSR1));
        g.signal(libc::SIGUSR1);
        let o = g.output_with_deadline("sh exits on SIGUSR1", WATCHDOG);
        assert!(o.status.success(), "{o:?}");
    }

    #[test]
    fn wait_for_returns_the_first_value_and_fails_at_the_deadline() {
        let mut n = 0;
        let got = wait_for("the third call", WATCHDOG, || {
            n += 1;
            (n == 3).then_some(n)
        });
        assert_eq!(got, 3);
        let failed = std::panic::catch_unwind(|| {
            wait_for("never", Duration::from_millis(20), || None::<()>)
        });
        assert!(failed.is_err());
    }
}
