//! The crate's error type: what failed, with a context naming the dataset, file or run, and the
//! underlying error as its source (so a caller's error chain reads "loading <dataset>: caused
//! by …").

use roadfuse_calib::CalibError;
use roadfuse_data::csvio::CsvError;
use roadfuse_data::manifest::ManifestError;
use roadfuse_data::recording::RecordingError;
use roadfuse_data::sim::SimError;
use roadfuse_data::transform::TransformError;
use roadfuse_data::truth::TruthError;
use roadfuse_fusion::StepError;
use roadfuse_fusion::config::ConfigErrors;
use roadfuse_pipeline::PipelineError;
use roadfuse_plot::PlotError;

/// Why an experiment could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The stop hook was raised before the work finished.
    #[error("interrupted")]
    Interrupted,
    /// Invalid input or options (the message says which and why).
    #[error("{0}")]
    Invalid(String),
    /// Reading or writing a file.
    #[error("{context}")]
    Io {
        /// The file and what was done with it.
        context: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A dataset's manifest or run recordings.
    #[error("{context}")]
    Dataset {
        /// The dataset or run.
        context: String,
        /// The cause.
        #[source]
        source: ManifestError,
    },
    /// A dataset's manifest or run recordings (the error names its file).
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// A CSV recording.
    #[error("{context}")]
    Csv {
        /// The run and recording.
        context: String,
        /// The cause.
        #[source]
        source: CsvError,
    },
    /// A run's recordings turned into sensor frames.
    #[error("{context}")]
    Recording {
        /// The run and stream.
        context: String,
        /// The cause.
        #[source]
        source: RecordingError,
    },
    /// A run's in-process pipeline.
    #[error("{context}")]
    Pipeline {
        /// The run.
        context: String,
        /// The cause.
        #[source]
        source: PipelineError,
    },
    /// A run's coordinate conversion.
    #[error("{context}")]
    Transform {
        /// The run and stream.
        context: String,
        /// The cause.
        #[source]
        source: TransformError,
    },
    /// A run's ground truth of the scene (`truth/<run>/`).
    #[error("{context}")]
    Truth {
        /// The run.
        context: String,
        /// The cause (naming the file and line).
        #[source]
        source: TruthError,
    },
    /// Generating the default scenario.
    #[error("{context}")]
    Sim {
        /// Where.
        context: String,
        /// The cause.
        #[source]
        source: SimError,
    },
    /// Loading the calibration runs.
    #[error("{context}")]
    CalibData {
        /// The dataset.
        context: String,
        /// The cause.
        #[source]
        source: CalibError,
    },
    /// The calibration search.
    #[error(transparent)]
    Calib(#[from] CalibError),
    /// A method table that does not resolve, or a configuration folder with problems.
    #[error(transparent)]
    Config(#[from] ConfigErrors),
    /// A tracker step.
    #[error(transparent)]
    Step(#[from] StepError),
    /// A figure.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A JSON table.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// A TOML file read.
    #[error("{context}")]
    TomlRead {
        /// The file.
        context: String,
        /// The cause.
        #[source]
        source: toml::de::Error,
    },
    /// A TOML document written.
    #[error("{context}")]
    TomlWrite {
        /// What was written.
        context: String,
        /// The cause.
        #[source]
        source: toml::ser::Error,
    },
    /// A track log that does not parse.
    #[error("{context}")]
    TrackLog {
        /// The line and field.
        context: String,
        /// The cause, when there is one.
        #[source]
        source: Option<Box<dyn std::error::Error + Send + Sync>>,
    },
}

/// An error that takes a context string into an [`ExperimentError`].
pub(crate) trait IntoExperimentError {
    /// The error with `context` naming what was being done.
    fn with(self, context: String) -> ExperimentError;
}

macro_rules! into_experiment_error {
    ($($ty:ty => $variant:ident),* $(,)?) => {$(
        impl IntoExperimentError for $ty {
            fn with(self, context: String) -> ExperimentError {
                ExperimentError::$variant { context, source: self }
            }
        }
    )*};
}

into_experiment_error!(
    std::io::Error => Io,
    ManifestError => Dataset,
    CsvError => Csv,
    PipelineError => Pipeline,
    RecordingError => Recording,
    TransformError => Transform,
    TruthError => Truth,
    SimError => Sim,
    CalibError => CalibData,
    toml::de::Error => TomlRead,
    toml::ser::Error => TomlWrite,
);

/// `anyhow`-style context on a result whose error has an [`ExperimentError`] variant.
pub(crate) trait Context<T> {
    /// The error, if any, with the context `f()`.
    fn context_with(self, f: impl FnOnce() -> String) -> Result<T, ExperimentError>;
}

impl<T, E: IntoExperimentError> Context<T> for Result<T, E> {
    fn context_with(self, f: impl FnOnce() -> String) -> Result<T, ExperimentError> {
        self.map_err(|e| e.with(f()))
    }
}
