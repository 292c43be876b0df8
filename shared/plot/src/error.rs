//! Error type of every figure function ([`PlotError`], each variant names the output file) and
//! the crate-internal failure type used while drawing.

use std::path::{Path, PathBuf};

/// Why a figure could not be written. Every variant carries the output path it was for.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// The [`PlotOptions`](crate::PlotOptions) are unusable (e.g. a zero or huge size).
    #[error("{}: invalid plot options: {reason}", path.display())]
    InvalidOptions {
        /// Output file the figure was meant for.
        path: PathBuf,
        /// What is wrong with the options.
        reason: String,
    },
    /// The input cannot be turned into a figure at all (e.g. no panels, or values so large
    /// that their range overflows).
    #[error("{}: cannot plot: {reason}", path.display())]
    InvalidInput {
        /// Output file the figure was meant for.
        path: PathBuf,
        /// What is wrong with the input.
        reason: String,
    },
    /// Drawing failed inside a plotters backend (bitmap or SVG).
    #[error("{}: drawing failed: {message}", path.display())]
    Draw {
        /// Output file the figure was meant for.
        path: PathBuf,
        /// Backend error message.
        message: String,
    },
    /// The rendered image could not be encoded as PNG.
    #[error("{}: PNG encoding failed: {source}", path.display())]
    Encode {
        /// Output file the figure was meant for.
        path: PathBuf,
        /// Encoder error.
        #[source]
        source: png::EncodingError,
    },
    /// The PNG, the SVG or their parent directory could not be written (`path` is the file
    /// that failed).
    #[error("{}: cannot write file: {source}", path.display())]
    Io {
        /// Output file the figure was meant for.
        path: PathBuf,
        /// Underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

impl PlotError {
    /// The output path this error is about.
    pub fn path(&self) -> &Path {
        match self {
            PlotError::InvalidOptions { path, .. }
            | PlotError::InvalidInput { path, .. }
            | PlotError::Draw { path, .. }
            | PlotError::Encode { path, .. }
            | PlotError::Io { path, .. } => path,
        }
    }
}

/// Failure while composing a figure, before the output path is attached.
#[derive(Debug)]
pub(crate) enum Fail {
    /// Input that cannot be plotted.
    Input(String),
    /// Backend / font failure.
    Draw(String),
}

impl Fail {
    /// Attach the output path.
    pub(crate) fn at(self, path: &Path) -> PlotError {
        let path = path.to_path_buf();
        match self {
            Fail::Input(reason) => PlotError::InvalidInput { path, reason },
            Fail::Draw(message) => PlotError::Draw { path, message },
        }
    }
}

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>> for Fail {
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        Fail::Draw(e.to_string())
    }
}
