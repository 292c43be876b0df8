//! What to start and how to keep it running: a child's program, arguments, environment, log
//! file, restart policy and exit hook.

use std::ffi::{OsStr, OsString};
use std::fmt;
use std::path::PathBuf;

use crate::{Exit, RestartPolicy};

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
