//! `roadfuse soak`: `roadfuse serve`'s deployment with faults injected on a schedule of
//! simulated time ([`roadfuse_launcher::soak`]), printing a row of what an operator would watch
//! per interval, the supervisor's events and the faults, then a summary; the JSON report goes to
//! `<out>/soak.json`.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;

use anyhow::Result;
use roadfuse_launcher::LaunchError;
use roadfuse_launcher::soak::{self, Progress, SoakOptions, parse_duration_s};

use crate::serve::{DeployArgs, stop_flag};

/// Options of `roadfuse soak`.
#[derive(clap::Args, Debug, Clone)]
pub struct SoakArgs {
    /// The deployment (as `roadfuse serve`; `--speed` sets how much faster than the wall clock
    /// simulated time runs).
    #[command(flatten)]
    pub deploy: DeployArgs,
    /// Simulated time to run: seconds, or with a unit (`90s`, `30m`, `12h`, `1d`).
    #[arg(long, value_parser = parse_duration_s)]
    pub duration: f64,
    /// Simulated time between two faults (same units; default 3 simulated minutes).
    #[arg(long, value_parser = parse_duration_s, default_value = "180")]
    pub fault_every: f64,
    /// Simulated time between two report rows (default: `--fault-every`).
    #[arg(long, value_parser = parse_duration_s)]
    pub report_every: Option<f64>,
    /// The clock jump of the clock-jump fault, ms of sample time (beyond the tracker's default
    /// future bound of 2 s).
    #[arg(long, default_value_t = 5000.0)]
    pub clock_jump_ms: f64,
    /// Hostile frames sent by the hostile-frame fault.
    #[arg(long, default_value_t = 6)]
    pub hostile_frames: u32,
    /// The JSON report (default: `<out>/soak.json`).
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Runs `roadfuse soak`.
pub fn soak(config_dir: &Path, args: &SoakArgs) -> Result<()> {
    let opts = SoakOptions {
        deploy: args.deploy.options()?,
        duration: args.duration,
        fault_every: args.fault_every,
        report_every: args.report_every,
        clock_jump_ms: args.clock_jump_ms,
        hostile_frames: args.hostile_frames,
        json: args.json.clone(),
    };
    // Refused before the signal handler is installed.
    let problems = opts.problems();
    if !problems.is_empty() {
        return Err(LaunchError::Refused(problems).into());
    }
    let stop = stop_flag()?;
    let o = soak::run(
        config_dir,
        &opts,
        &|| stop.load(Ordering::SeqCst),
        &mut |p| match p {
            Progress::Window { from_s, to_s } => println!(
                "roadfuse soak: restart window {from_s} s → {to_s:.3} s (one fault interval of wall time)"
            ),
            Progress::Started {
                deployment: dep,
                rotation,
            } => {
                let speed = args.deploy.speed;
                println!(
                    "roadfuse soak: {} simulated s at ×{speed} (~{:.0} s wall), a fault every {} simulated s ({rotation} in turn), tracker + {} driver(s) + a reader; iceoryx2 prefix {}, root {}",
                    args.duration,
                    args.duration / speed,
                    args.fault_every,
                    dep.drivers.len(),
                    dep.prefix,
                    dep.root.display()
                );
                println!("{}", soak::header(&dep.children()));
            }
            Progress::Event(sim_s, ev) => println!("  {sim_s:>9.1} {ev}"),
            Progress::Row(r) => println!("{}", soak::row_line(r)),
            Progress::Fault(sim_s, fault) => println!("  {sim_s:>9.1} fault: {fault:?}"),
        },
    )?;
    print!("{}", soak::summary(&o));
    if o.interrupted {
        return Err(crate::Interrupted("by a signal".into()).into());
    }
    Ok(())
}
