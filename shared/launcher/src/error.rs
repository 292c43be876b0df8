//! The launcher's error: a child that could not be started, a log that could not be opened, a
//! file a deployment needs that could not be read or written.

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
    /// A deployment's plan was refused before anything was started: every problem, each naming
    /// its option.
    #[error("nothing was started:\n  - {}", .0.join("\n  - "))]
    Refused(Vec<String>),
    /// A folder holds no status snapshot.
    #[error("no status_*.json in {0} (is the tracker running with --out {0}?)")]
    NoStatus(String),
    /// A file could not be read or written.
    #[error("{action} {path}: {source}")]
    File {
        /// What was being done (`reading`, `writing`, `creating`, `copying`).
        action: &'static str,
        /// The file or folder.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
}

impl LaunchError {
    /// A file error of `action` on `path`.
    pub fn file(
        action: &'static str,
        path: &std::path::Path,
    ) -> impl FnOnce(std::io::Error) -> Self {
        let path = path.display().to_string();
        move |source| Self::File {
            action,
            path,
            source,
        }
    }
}
