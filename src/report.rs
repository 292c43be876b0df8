//! `roadfuse report`: every experiment of the paper's Results on one dataset, written to a
//! folder as `report.md`, JSON tables and PNG figures (the engine is
//! [`roadfuse_experiment::report`]); prints each stage's wall time and where the report is.

use std::path::{Path, PathBuf};

use anyhow::Result;
use roadfuse_experiment::report::{self, ReportOptions};

use crate::experiment::with_hooks;

/// Options of `roadfuse report`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// The dataset, θ and the evaluator settings.
    #[command(flatten)]
    pub data: crate::experiment::DatasetArgs,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Sections to run, comma-separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "calibrate,tune,eval,rate,occlusion"
    )]
    pub sections: Vec<Section>,
    /// Without the `tune` section: the full-rate and the 1 Hz tune from methods.toml.
    #[arg(long, value_delimiter = ',', default_value = "full,1hz")]
    pub tunes: Vec<String>,
}

/// A part of the report.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Section {
    /// Estimate θ (else `--calibration` or the dataset's calibration file).
    Calibrate,
    /// Grid-search every method at full rate and at 1 Hz (else `--tunes`).
    Tune,
    /// Overall and by-segment tables, error clouds, bird's-eye view.
    Eval,
    /// The refresh-rate and motion-conditioned tables, RMSE against rate.
    Rate,
    /// The occlusion table.
    Occlusion,
}

impl From<Section> for report::Section {
    fn from(s: Section) -> Self {
        match s {
            Section::Calibrate => Self::Calibrate,
            Section::Tune => Self::Tune,
            Section::Eval => Self::Eval,
            Section::Rate => Self::Rate,
            Section::Occlusion => Self::Occlusion,
        }
    }
}

/// Runs `roadfuse report`.
pub fn report(config_dir: &Path, args: &ReportArgs) -> Result<()> {
    let opts = ReportOptions {
        config_dir: Some(config_dir.to_path_buf()),
        data: args.data.options(),
        out: args.out.clone(),
        sections: args.sections.iter().map(|s| (*s).into()).collect(),
        tunes: args.tunes.clone(),
    };
    let done = with_hooks(|hooks| report::write(&opts, hooks))?;
    println!(
        "wrote {} ({:.1} s); figures and JSON beside it",
        done.path.display(),
        done.total_s
    );
    Ok(())
}
