//! What the supervisor reports: a child's id, and the events of its life (started, exited,
//! restarting, given up, start failed), printable as one line each.

use std::fmt;
use std::time::Duration;

use crate::Exit;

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
