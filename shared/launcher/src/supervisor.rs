//! The [`Supervisor`]: owns a set of children, reaps them without blocking, runs their hooks,
//! restarts them by their policy, and terminates them (SIGTERM, then SIGKILL after a grace
//! period), also when dropped.

use std::ffi::{OsStr, OsString};
use std::fmt;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::process::{reap, signal_group, start};
use crate::{ChildId, ChildSpec, Event, EventKind, Exit, ExitStatus, LaunchError, Restart};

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
