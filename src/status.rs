//! `roadfuse status`: prints the health snapshots (`status_<run>.json`) read and judged by
//! [`roadfuse_launcher::status`] — per process how old the snapshot is, the step and latency
//! figures, a table per sensor and the warnings — or the snapshots as JSON (`--json`), and exits
//! with the verdict: 0 all well; 1 a snapshot is stale, has warnings, or a sensor is absent; 2 a
//! file or folder could not be read (named on stderr).

use std::path::PathBuf;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use roadfuse_launcher::status::{EXIT_READ_ERROR, Snapshots, files};

/// Arguments of `roadfuse status`.
#[derive(clap::Args, Debug, Clone)]
pub struct StatusArgs {
    /// Folder holding the status files: every `status_*.json` in it is read.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Read this status file instead of the folder's (repeatable).
    #[arg(long)]
    pub file: Vec<PathBuf>,
    /// Print the snapshots as a JSON array instead of the tables (the exit status is the same).
    #[arg(long)]
    pub json: bool,
}

/// Runs `roadfuse status` and exits with its status (see the module documentation).
pub fn status(args: &StatusArgs) -> Result<()> {
    let now_unix_s = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let code = match files(&args.out, &args.file) {
        Ok(paths) => {
            let snapshots = Snapshots::read(&paths);
            for e in &snapshots.errors {
                eprintln!("roadfuse status: {e}");
            }
            if args.json {
                let all: Vec<_> = snapshots.read.iter().map(|(_, s)| s).collect();
                println!(
                    "{}",
                    serde_json::to_string_pretty(&all).context("encoding the snapshots")?
                );
            } else {
                print!("{}", snapshots.render(now_unix_s));
            }
            snapshots.exit_code(now_unix_s)
        }
        Err(e) => {
            eprintln!("roadfuse status: {e}");
            EXIT_READ_ERROR
        }
    };
    if code != 0 {
        std::process::exit(code);
    }
    Ok(())
}
