//! `roadfuse dataset check`: validates a dataset folder (docs/dataset-format.md) and prints
//! its summary and every problem (the check itself is `roadfuse_data::check`).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use roadfuse_data::check::{DatasetCheck, check};
use roadfuse_data::manifest::Split;

/// `roadfuse dataset …`.
#[derive(clap::Args, Debug, Clone)]
pub struct DatasetArgs {
    #[command(subcommand)]
    command: DatasetCommand,
}

#[derive(clap::Subcommand, Debug, Clone)]
enum DatasetCommand {
    /// Read every file of a dataset as the experiments will; print what it holds and every
    /// problem (file, line, field); exit 1 if there is one.
    Check {
        /// The dataset folder (holding dataset.toml).
        dataset: PathBuf,
        /// Print the check as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `roadfuse dataset`.
pub fn dataset(args: &DatasetArgs) -> Result<()> {
    let DatasetCommand::Check { dataset, json } = &args.command;
    let c = check(dataset).with_context(|| format!("checking {}", dataset.display()))?;
    let problems = c.problems();
    if *json {
        let doc = serde_json::json!({
            "dataset": dataset,
            "valid": problems.is_empty(),
            "check": c,
            "problems": problems,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print_summary(dataset, &c);
    }
    if !problems.is_empty() {
        let n = problems.len();
        bail!(
            "{}: {n} problem{}:\n  - {}",
            dataset.display(),
            if n == 1 { "" } else { "s" },
            problems.join("\n  - ")
        );
    }
    if !*json {
        println!("{}: the dataset is valid", dataset.display());
    }
    Ok(())
}

fn print_summary(dir: &std::path::Path, c: &DatasetCheck) {
    let segments: [usize; 2] = c
        .runs
        .iter()
        .fold([0, 0], |a, r| [a[0] + r.segments[0], a[1] + r.segments[1]]);
    println!(
        "{}: site {:?}, radars {}; {} runs ({} calibration, {} evaluation), {} approach + {} depart segments, {} with ground truth",
        dir.display(),
        c.site,
        c.radars.join(", "),
        c.runs.len(),
        c.runs_of(Split::Calibration),
        c.runs_of(Split::Evaluation),
        segments[0],
        segments[1],
        c.runs.iter().filter(|r| r.truth).count()
    );
    println!(
        "{:<12} {:<11} {:>5} {:>9}  files (rows; bad rows)",
        "run", "split", "segs", "segs [s]"
    );
    for r in &c.runs {
        let files: Vec<String> = r
            .files
            .iter()
            .map(|f| {
                if f.rows == 0 && f.bad_rows == 0 && !f.problems.is_empty() {
                    format!("{} unreadable", f.role)
                } else if f.bad_rows > 0 {
                    format!("{} {}; {} bad", f.role, f.rows, f.bad_rows)
                } else {
                    format!("{} {}", f.role, f.rows)
                }
            })
            .collect();
        println!(
            "{:<12} {:<11} {:>5} {:>9.1}  {}",
            r.name,
            match r.split {
                Split::Calibration => "calibration",
                Split::Evaluation => "evaluation",
            },
            r.segments[0] + r.segments[1],
            r.segment_s,
            files.join(", ")
        );
    }
}
