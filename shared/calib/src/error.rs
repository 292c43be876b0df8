//! The crate's error type: what went wrong, naming the dataset file or run involved.

/// Why calibration data could not be loaded or a calibration could not run.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The options are invalid; every problem is listed.
    #[error("calibration options: {}", .0.join("; "))]
    Options(Vec<String>),
    /// The dataset's manifest could not be read.
    #[error("dataset {path}: {message}")]
    Manifest {
        /// The dataset folder.
        path: String,
        /// What failed.
        message: String,
    },
    /// One run's recordings could not be read or are unusable.
    #[error("run {run}: {message}")]
    Run {
        /// Run name.
        run: String,
        /// What failed.
        message: String,
    },
    /// The dataset's `truth/calibration.toml` exists but cannot be read.
    #[error("{path}: {message}")]
    Truth {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// The dataset has no run that can be used for calibration.
    #[error("dataset {path}: no usable calibration run ({})", reasons_text(.reasons))]
    NoUsableRuns {
        /// The dataset folder (or `"<memory>"` for in-memory data).
        path: String,
        /// Why each candidate run was left out, `run: reason`.
        reasons: Vec<String>,
    },
}

fn reasons_text(reasons: &[String]) -> String {
    if reasons.is_empty() {
        "the manifest lists no calibration-split run".to_owned()
    } else {
        reasons.join("; ")
    }
}
