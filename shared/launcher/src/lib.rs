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

//!
//! Beside the supervisor, the deployments of the roadfuse binary as library code: [`children`]
//! (a child of this binary, the iceoryx2 clean-up around it, its counters), [`synthetic`] (the
//! configuration of an N-sensor synthetic deployment), [`run`] (`roadfuse run`: a batch of
//! dataset runs), [`serve`] (`roadfuse serve`: the supervised live deployment), [`soak`] (`roadfuse
//! soak`: faults on a schedule and a row per interval) and [`status`] (`roadfuse status`:
//! reading and judging health snapshots); each module is named after the command it serves.

mod error;
mod event;
mod policy;
mod process;
mod spec;
mod supervisor;

pub mod children;
pub mod run;
pub mod serve;
pub mod soak;
pub mod status;
pub mod synthetic;

pub use error::LaunchError;
pub use event::{ChildId, Event, EventKind};
pub use policy::{Restart, RestartPolicy};
pub use process::{Exit, ExitStatus, last_lines, pid_alive};
pub use spec::{ChildSpec, ExitHook};
pub use supervisor::{State, Supervisor};
