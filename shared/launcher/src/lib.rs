//! `roadfuse-launcher`: supervision of child processes for `roadfuse run`, `roadfuse serve`,
//! `roadfuse soak` and `roadfuse bench pipeline` (issue 11, "Supervision in a library").
//!
//! A [`Supervisor`] owns a set of children, each described by a [`ChildSpec`]:
//!
//! - **Own process group, no orphans.** Every child is started in a process group of its own
//!   (`setpgid(0, 0)`), with `prctl(PR_SET_PDEATHSIG, SIGKILL)`, and checks right after that the
//!   process that forked it is still its parent (the supervisor may have died between the fork
//!   and the `prctl`). So a supervisor killed with SIGKILL takes its children with it. The
//!   kernel sends the death signal when the *thread* that forked the child exits: call the
//!   supervisor from a thread that lives as long as the children should (the main thread).
//! - **One log per child.** stdout and stderr go to the child's log file: truncated at the first
//!   start, appended to (after a `--- roadfuse-launcher: restart …` line) at every restart.
//! - **Restart policy** ([`RestartPolicy`]): never, on failure, or always, with exponential
//!   back-off (`initial_backoff · 2^n`, at most `max_backoff`, where `n` is the number of
//!   restarts within the last `window`) and a limit: after `max_restarts` restarts within
//!   `window` the child is given up ([`EventKind::GaveUp`]) and the others keep running.
//! - **Cleanup hook.** A child's `on_exit` hook runs after every exit, before any restart (the
//!   roadfuse commands pass one that removes the dead node's iceoryx2 resources).
//! - **Termination.** [`Supervisor::terminate_all`] sends SIGTERM to every child's group, waits
//!   up to a grace period, then sends SIGKILL to what is left; dropping the supervisor does the
//!   same with [`Supervisor::set_drop_grace`] (default 2 s).
//! - **Events.** [`Supervisor::poll`] never blocks: it reaps what exited (with its resource
//!   usage, from `wait4`), runs hooks, starts due restarts, and returns what happened as
//!   [`Event`]s for the caller to print.
//!
//! The supervisor installs nothing process-wide (no signal handler, no SIGCHLD disposition):
//! signal handling stays with the binary, which calls [`Supervisor::terminate_all`] when it is
//! asked to stop. It reaps only the pids it started (`wait4(pid)`), so it coexists with other
//! children of the same process.

use std::ffi::{OsStr, OsString};
use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A launcher failure, naming the child or file.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// A child's log file could not be opened.
    #[error("log file {path} of {name}: {source}")]
    Log {
        /// The child.
        name: String,
        /// The log file.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A child could not be started.
    #[error("starting {name} ({program}): {source}")]
    Spawn {
        /// The child.
        name: String,
        /// The program.
        program: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// No child has this id.
    #[error("no child with id {0}")]
    NoSuchChild(usize),
}

/// When a child that exited is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Never: the child runs once.
    Never,
    /// When it exited with a non-zero status or was killed by a signal.
    OnFailure,
    /// Whenever it exits (a service that must always run).
    Always,
}

/// A child's restart policy: when, how soon, and how often.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// When to restart.
    pub restart: Restart,
    /// Delay before the first restart within a window.
    pub initial_backoff: Duration,
    /// Longest delay.
    pub max_backoff: Duration,
    /// Most restarts within `window`; one more failure and the child is given up.
    pub max_restarts: u32,
    /// The window the restarts are counted in.
    pub window: Duration,
}

impl RestartPolicy {
    /// Runs once, never restarted (a batch job).
    pub fn never() -> Self {
        Self {
            restart: Restart::Never,
            ..Self::always()
        }
    }

    /// Restarted whenever it exits: 100 ms back-off doubling up to 10 s, at most 10 restarts
    /// within 60 s.
    pub fn always() -> Self {
        Self {
            restart: Restart::Always,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(10),
            max_restarts: 10,
            window: Duration::from_secs(60),
        }
    }

    /// Restarted when it fails, with the back-off and limit of [`Self::always`].
    pub fn on_failure() -> Self {
        Self {
            restart: Restart::OnFailure,
            ..Self::always()
        }
    }

    /// The delay before a restart when `recent` restarts happened within the window.
    pub fn backoff(&self, recent: u32) -> Duration {
        let factor = 1u32.checked_shl(recent.min(31)).unwrap_or(u32::MAX);
        self.initial_backoff
            .checked_mul(factor)
            .unwrap_or(self.max_backoff)
            .min(self.max_backoff)
    }
}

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

    fn from_wait(status: i32) -> Self {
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

/// What happened to a child.
#[derive(Debug, Clone, PartialEq)]
pub enum EventKind {
    /// It was started (the first time or again).
    Started {
        /// Its pid.
        pid: u32,
    },
    /// It exited.
    Exited(Exit),
    /// It will be started again after this delay.
    Restarting {
        /// The back-off delay.
        delay: Duration,
    },
    /// It failed more often than its limit allows and stays down.
    GaveUp {
        /// Restarts within the window when it was given up.
        restarts: u32,
    },
    /// Starting it again failed (it is retried like an exit).
    StartFailed {
        /// The error, in words.
        error: String,
    },
}

/// An event of one child.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// The child.
    pub child: ChildId,
    /// Its name.
    pub name: String,
    /// What happened.
    pub kind: EventKind,
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.kind {
            EventKind::Started { pid } => write!(f, "{}: started, pid {pid}", self.name),
            EventKind::Exited(e) => write!(
                f,
                "{}: pid {} ended with {} after {:.1} s",
                self.name,
                e.pid,
                e.status,
                e.ran_for.as_secs_f64()
            ),
            EventKind::Restarting { delay } => {
                write!(f, "{}: restarting in {} ms", self.name, delay.as_millis())
            }
            EventKind::GaveUp { restarts } => write!(
                f,
                "{}: given up after {restarts} restarts within its window",
                self.name
            ),
            EventKind::StartFailed { error } => {
                write!(f, "{}: could not be started again: {error}", self.name)
            }
        }
    }
}

/// Index of a child in its [`Supervisor`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct ChildId(pub usize);

/// The cleanup hook of a child, called after each of its exits.
pub type ExitHook = Box<dyn FnMut(&str, &Exit)>;

/// What to start and how to keep it running.
pub struct ChildSpec {
    /// Name (events, messages).
    pub name: String,
    /// The program.
    pub program: PathBuf,
    /// Its arguments.
    pub args: Vec<OsString>,
    /// Extra environment variables.
    pub envs: Vec<(OsString, OsString)>,
    /// Log file for stdout and stderr.
    pub log: PathBuf,
    /// Restart policy.
    pub policy: RestartPolicy,
    /// Called with the child's name and exit after every exit, before a restart.
    pub on_exit: Option<ExitHook>,
}

impl fmt::Debug for ChildSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ChildSpec")
            .field("name", &self.name)
            .field("program", &self.program)
            .field("args", &self.args)
            .field("log", &self.log)
            .field("policy", &self.policy)
            .field("on_exit", &self.on_exit.is_some())
            .finish_non_exhaustive()
    }
}

impl ChildSpec {
    /// `program` as child `name`, logging to `log`, never restarted.
    pub fn new(
        name: impl Into<String>,
        program: impl Into<PathBuf>,
        log: impl Into<PathBuf>,
    ) -> Self {
        Self {
            name: name.into(),
            program: program.into(),
            args: Vec::new(),
            envs: Vec::new(),
            log: log.into(),
            policy: RestartPolicy::never(),
            on_exit: None,
        }
    }

    /// With these arguments.
    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        self.args = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
        self
    }

    /// With an extra environment variable.
    pub fn env(mut self, key: impl AsRef<OsStr>, value: impl AsRef<OsStr>) -> Self {
        self.envs
            .push((key.as_ref().to_owned(), value.as_ref().to_owned()));
        self
    }

    /// With this restart policy.
    pub fn policy(mut self, policy: RestartPolicy) -> Self {
        self.policy = policy;
        self
    }

    /// With a cleanup hook run after every exit, before any restart.
    pub fn on_exit(mut self, hook: impl FnMut(&str, &Exit) + 'static) -> Self {
        self.on_exit = Some(Box::new(hook));
        self
    }
}

/// Where a child stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Running with this pid.
    Running {
        /// Its pid.
        pid: u32,
    },
    /// Waiting for its back-off delay before the next start.
    BackingOff,
    /// Ended and not restarted (its policy said so, or the supervisor is terminating).
    Exited(ExitStatus),
    /// Failed past its restart limit.
    GaveUp,
}

struct Slot {
    spec: ChildSpec,
    state: State,
    pid: Option<u32>,
    started_at: Instant,
    restart_at: Option<Instant>,
    /// When the restarts of the current window happened.
    restart_times: Vec<Instant>,
    starts: u32,
    last_exit: Option<Exit>,
}

/// Supervises child processes; see the [crate documentation](crate).
pub struct Supervisor {
    slots: Vec<Slot>,
    events: Vec<Event>,
    terminating: bool,
    drop_grace: Duration,
}

impl Default for Supervisor {
    fn default() -> Self {
        Self::new()
    }
}

impl fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let children: Vec<(&str, State)> = self
            .slots
            .iter()
            .map(|s| (s.spec.name.as_str(), s.state))
            .collect();
        f.debug_struct("Supervisor")
            .field("children", &children)
            .field("terminating", &self.terminating)
            .finish_non_exhaustive()
    }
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
fn signal_group(pid: u32, sig: i32, or_pid: bool) {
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
fn reap(pid: u32, block: bool) -> Option<(ExitStatus, f64, f64)> {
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

impl Supervisor {
    /// An empty supervisor.
    pub fn new() -> Self {
        Self {
            slots: Vec::new(),
            events: Vec::new(),
            terminating: false,
            drop_grace: Duration::from_secs(2),
        }
    }

    /// The grace period [`Drop`] gives the children between SIGTERM and SIGKILL.
    pub fn set_drop_grace(&mut self, grace: Duration) {
        self.drop_grace = grace;
    }

    /// Starts `spec` now and supervises it from then on. An error (the log file or the program
    /// could not be opened) starts nothing and adds no child.
    pub fn spawn(&mut self, spec: ChildSpec) -> Result<ChildId, LaunchError> {
        let id = ChildId(self.slots.len());
        let pid = start(&spec, 0)?;
        self.slots.push(Slot {
            spec,
            state: State::Running { pid },
            pid: Some(pid),
            started_at: Instant::now(),
            restart_at: None,
            restart_times: Vec::new(),
            starts: 1,
            last_exit: None,
        });
        self.push(id, EventKind::Started { pid });
        Ok(id)
    }

    fn push(&mut self, child: ChildId, kind: EventKind) {
        let name = self.slots[child.0].spec.name.clone();
        self.events.push(Event { child, name, kind });
    }

    fn slot(&self, id: ChildId) -> Result<&Slot, LaunchError> {
        self.slots.get(id.0).ok_or(LaunchError::NoSuchChild(id.0))
    }

    /// The children's ids, in spawn order.
    pub fn ids(&self) -> impl Iterator<Item = ChildId> + use<> {
        (0..self.slots.len()).map(ChildId)
    }

    /// A child's name.
    pub fn name(&self, id: ChildId) -> Option<&str> {
        self.slots.get(id.0).map(|s| s.spec.name.as_str())
    }

    /// A child's pid while it runs.
    pub fn pid(&self, id: ChildId) -> Option<u32> {
        self.slots.get(id.0).and_then(|s| s.pid)
    }

    /// Where a child stands.
    pub fn state(&self, id: ChildId) -> Option<State> {
        self.slots.get(id.0).map(|s| s.state)
    }

    /// How often a child was started again after an exit.
    pub fn restarts(&self, id: ChildId) -> u32 {
        self.slots
            .get(id.0)
            .map_or(0, |s| s.starts.saturating_sub(1))
    }

    /// A child's most recent exit.
    pub fn last_exit(&self, id: ChildId) -> Option<Exit> {
        self.slots.get(id.0).and_then(|s| s.last_exit)
    }

    /// A child's log file.
    pub fn log_path(&self, id: ChildId) -> Option<&Path> {
        self.slots.get(id.0).map(|s| s.spec.log.as_path())
    }

    /// Replaces a child's arguments for its next start (a running child is not affected).
    pub fn set_args<I, S>(&mut self, id: ChildId, args: I) -> Result<(), LaunchError>
    where
        I: IntoIterator<Item = S>,
        S: AsRef<OsStr>,
    {
        let slot = self
            .slots
            .get_mut(id.0)
            .ok_or(LaunchError::NoSuchChild(id.0))?;
        slot.spec.args = args.into_iter().map(|a| a.as_ref().to_owned()).collect();
        Ok(())
    }

    /// A child's current arguments.
    pub fn args(&self, id: ChildId) -> Result<&[OsString], LaunchError> {
        Ok(&self.slot(id)?.spec.args)
    }

    /// Sends `sig` to a running child's process group. Returns whether it was running.
    pub fn signal(&self, id: ChildId, sig: i32) -> bool {
        match self.pid(id) {
            Some(pid) => {
                signal_group(pid, sig, true);
                true
            }
            None => false,
        }
    }

    /// Children running now.
    pub fn running(&self) -> usize {
        self.slots.iter().filter(|s| s.pid.is_some()).count()
    }

    /// Whether nothing runs and nothing waits for a restart.
    pub fn settled(&self) -> bool {
        self.slots
            .iter()
            .all(|s| s.pid.is_none() && s.restart_at.is_none())
    }

    /// Reaps the children that exited, runs their hooks, decides their restarts, starts the
    /// restarts that are due, and returns every event since the last call. Never blocks.
    pub fn poll(&mut self) -> Vec<Event> {
        for i in 0..self.slots.len() {
            let Some(pid) = self.slots[i].pid else {
                continue;
            };
            if let Some((status, user_s, sys_s)) = reap(pid, false) {
                self.exited(ChildId(i), pid, status, user_s, sys_s);
            }
        }
        let now = Instant::now();
        for i in 0..self.slots.len() {
            if self.terminating {
                break;
            }
            if self.slots[i].restart_at.is_some_and(|t| t <= now) {
                self.restart(ChildId(i));
            }
        }
        std::mem::take(&mut self.events)
    }

    /// The earliest pending restart, for a caller that wants to sleep until then.
    pub fn next_restart(&self) -> Option<Instant> {
        self.slots.iter().filter_map(|s| s.restart_at).min()
    }

    fn exited(&mut self, id: ChildId, pid: u32, status: ExitStatus, user_s: f64, sys_s: f64) {
        let slot = &mut self.slots[id.0];
        let exit = Exit {
            pid,
            status,
            ran_for: slot.started_at.elapsed(),
            user_s,
            sys_s,
        };
        slot.pid = None;
        slot.last_exit = Some(exit);
        // Whatever else the child left in its group goes with it.
        signal_group(pid, libc::SIGKILL, false);
        if let Some(hook) = slot.spec.on_exit.as_mut() {
            hook(&slot.spec.name, &exit);
        }
        self.push(id, EventKind::Exited(exit));
        self.decide(id, status);
    }

    /// After an exit (or a failed start): restart later, stay down, or give up.
    fn decide(&mut self, id: ChildId, status: ExitStatus) {
        let slot = &mut self.slots[id.0];
        let policy = slot.spec.policy;
        let wanted = match policy.restart {
            Restart::Never => false,
            Restart::OnFailure => !status.success(),
            Restart::Always => true,
        };
        if !wanted || self.terminating {
            slot.state = State::Exited(status);
            return;
        }
        let now = Instant::now();
        slot.restart_times
            .retain(|t| now.duration_since(*t) < policy.window);
        let recent = slot.restart_times.len() as u32;
        if recent >= policy.max_restarts {
            slot.state = State::GaveUp;
            self.push(id, EventKind::GaveUp { restarts: recent });
            return;
        }
        let delay = policy.backoff(recent);
        slot.restart_times.push(now);
        slot.restart_at = Some(now + delay);
        slot.state = State::BackingOff;
        self.push(id, EventKind::Restarting { delay });
    }

    fn restart(&mut self, id: ChildId) {
        let slot = &mut self.slots[id.0];
        slot.restart_at = None;
        match start(&slot.spec, slot.starts) {
            Ok(pid) => {
                slot.pid = Some(pid);
                slot.state = State::Running { pid };
                slot.started_at = Instant::now();
                slot.starts += 1;
                self.push(id, EventKind::Started { pid });
            }
            Err(e) => {
                self.push(
                    id,
                    EventKind::StartFailed {
                        error: e.to_string(),
                    },
                );
                self.decide(id, ExitStatus::Code(-1));
            }
        }
    }

    /// Stops every child: cancels pending restarts, sends SIGTERM to every running child's
    /// process group, waits up to `grace` for them to exit, then sends SIGKILL to every group
    /// still running and reaps it. Hooks run for every exit. Returns the events, the exits
    /// included. The supervisor restarts nothing afterwards.
    pub fn terminate_all(&mut self, grace: Duration) -> Vec<Event> {
        self.terminating = true;
        for s in &mut self.slots {
            if s.restart_at.take().is_some() {
                s.state = State::Exited(s.last_exit.map_or(ExitStatus::Code(-1), |e| e.status));
            }
            if let Some(pid) = s.pid {
                signal_group(pid, libc::SIGTERM, true);
            }
        }
        let deadline = Instant::now() + grace;
        while self.running() > 0 && Instant::now() < deadline {
            self.reap_all(false);
            if self.running() > 0 {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        for s in &self.slots {
            if let Some(pid) = s.pid {
                signal_group(pid, libc::SIGKILL, true);
            }
        }
        self.reap_all(true);
        std::mem::take(&mut self.events)
    }

    fn reap_all(&mut self, block: bool) {
        for i in 0..self.slots.len() {
            let Some(pid) = self.slots[i].pid else {
                continue;
            };
            if let Some((status, user_s, sys_s)) = reap(pid, block) {
                self.exited(ChildId(i), pid, status, user_s, sys_s);
            }
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if self.running() > 0 {
            let grace = self.drop_grace;
            self.terminate_all(grace);
        }
    }
}

/// Opens the log (truncated on the first start, appended to afterwards) and starts the child
/// in its own process group, set to die with this process.
fn start(spec: &ChildSpec, starts: u32) -> Result<u32, LaunchError> {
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
    fn backoff_doubles_up_to_the_maximum() {
        let p = RestartPolicy {
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_millis(700),
            ..RestartPolicy::always()
        };
        let ms: Vec<u128> = (0..6).map(|n| p.backoff(n).as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 700, 700, 700]);
        assert_eq!(p.backoff(200), Duration::from_millis(700), "no overflow");
    }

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
