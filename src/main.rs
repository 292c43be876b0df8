//! `roadfuse`: the command-line tool that validates configuration and runs the fusion core.
//!
//! The default job (`roadfuse` with no arguments, i.e. `cargo run --release`) is `roadfuse run`
//! on the bundled default scenario (generated on first use): the tracker and the drivers run as
//! separate processes over iceoryx2, and it prints the track count, the latency table and where
//! the outputs are. The process bodies are subcommands of this same binary (`tracker`,
//! `radar-driver`, `cv-bridge`), so `cargo run` builds everything the pipeline needs.
//!
//! This file holds the clap tree, the dispatch, the logging set-up, `sim` and `validate`; each
//! other command's arguments and printing are in its own file, and the work is done by the
//! libraries (the experiments by `roadfuse-experiment`).

mod ablate;
mod bench;
mod calibrate;
mod dataset;
mod demo;
mod eval;
mod experiment;
mod export;
mod replay;
mod report;
mod run;
mod serve;
mod soak;
mod status;
mod stream;
mod tune;

use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{ArgAction, CommandFactory as _, Parser, Subcommand};
use roadfuse_data::sim::{SimConfig, SimOptions, Summary, generate};
use roadfuse_runtime::config_set::ConfigSet;

#[derive(Parser, Debug)]
#[command(
    name = "roadfuse",
    version,
    about = "Roadside radar + connected-vehicle LiDAR tracking",
    after_help = "Process commands, started by `run` and `serve` and named in sensors.toml \
                  (each has --help): tracker, radar-driver, cv-bridge, udp-ingest."
)]
struct Cli {
    /// Log more: -v debug, -vv trace (RUST_LOG, when set, decides instead).
    #[arg(short, long, global = true, action = ArgAction::Count)]
    verbose: u8,
    /// Log only warnings and errors (RUST_LOG, when set, decides instead).
    #[arg(short, long, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Folder holding sensors.toml, tracker.toml and methods.toml.
    #[arg(
        long,
        global = true,
        default_value = "config",
        env = "ROADFUSE_CONFIG_DIR"
    )]
    config_dir: PathBuf,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Replay dataset runs through the tracker and driver processes over iceoryx2 (the default
    /// job).
    Run(run::RunArgs),
    /// The live deployment, supervised: the tracker and one live driver per sensor, restarted
    /// with back-off when they die, until SIGTERM/Ctrl-C.
    Serve(serve::ServeArgs),
    /// `serve`'s deployment with faults injected on a schedule; a row of RSS, latency,
    /// restarts and counters per interval, and a JSON summary.
    Soak(soak::SoakArgs),
    /// Replay a dataset through the tracker in-process with every method and score it; with
    /// `--mcap`, replay a recording through the tracker and compare with its recorded tracks.
    Replay(replay::ReplayArgs),
    /// Record every detection frame, track frame and the health counters of a running
    /// deployment to MCAP (rotated by size or time), until SIGINT/SIGTERM.
    Record(roadfuse_pipeline::nodes::recorder::Args),
    /// Write a recording back as a dataset (docs/dataset-format.md): one run with its radars,
    /// LiDAR, CV pose, reference and arrival times, for `dataset check`, `eval` and `replay`.
    Export(export::ExportArgs),
    /// The paper's overall and by-segment tables on a dataset (sticky evaluator).
    Eval(eval::EvalArgs),
    /// Estimate the radar calibration θ from the calibration runs; writes calibration.toml.
    Calibrate(calibrate::CalibrateArgs),
    /// The paper's robustness experiments: LiDAR rate, occlusion windows, motion bins.
    Ablate(ablate::AblateArgs),
    /// Every experiment of the paper on a dataset: report.md, JSON tables and PNG figures.
    Report(report::ReportArgs),
    /// Grid-search one method's parameters on the calibration split; writes a methods table.
    Tune(tune::TuneArgs),
    /// The tracker process (normally started by `roadfuse run`).
    #[command(hide = true)]
    Tracker(roadfuse_pipeline::nodes::tracker::Args),
    /// The radar driver process (normally started by `roadfuse run`).
    #[command(hide = true)]
    RadarDriver(roadfuse_pipeline::nodes::radar_driver::Args),
    /// The CV bridge process (normally started by `roadfuse run`).
    #[command(hide = true)]
    CvBridge(roadfuse_pipeline::nodes::cv_bridge::Args),
    /// A live sensor's driver: receives its detection datagrams over UDP
    /// (docs/datagram-format.md) and publishes them to the tracker.
    #[command(hide = true)]
    UdpIngest(roadfuse_pipeline::nodes::udp_ingest::Args),
    /// Send a sensor's recording of a dataset run as detection datagrams to a UDP address (a
    /// `udp-ingest`).
    Stream(stream::StreamArgs),
    /// Run every method on a seeded synthetic lane scene (a load generator, no dataset).
    Demo(demo::DemoArgs),
    /// The live viewer: every sensor's detections and the tracks, served to the Foxglove app
    /// over its WebSocket protocol (ws://127.0.0.1:8765 by default) until SIGTERM/Ctrl-C.
    View(roadfuse_view::Args),
    /// Check the configuration files and list every problem at once.
    Validate {
        /// Print the result as JSON on stdout (`valid`, the counts, every problem).
        #[arg(long)]
        json: bool,
    },
    /// Print the live status of running processes (their status_<run>.json snapshots); exit 1
    /// if one is stale, has warnings or an absent sensor, 2 if one cannot be read.
    Status(status::StatusArgs),
    /// Simulate the paper's intersection and write a dataset (docs/dataset-format.md).
    Sim(SimArgs),
    /// Datasets: `dataset check D` validates one and prints its summary.
    Dataset(dataset::DatasetArgs),
    /// Latency benchmarks: the pipeline end to end, the transports side by side, step scaling.
    Bench(bench::BenchArgs),
    /// Print a shell completion script (e.g. `roadfuse completions bash >
    /// ~/.local/share/bash-completion/completions/roadfuse`).
    Completions {
        /// The shell.
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print the man page (roff), or with --out write one page per command into a folder.
    Man {
        /// Folder for roadfuse.1 and roadfuse-<command>.1 (created).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The far side of `roadfuse bench transport` (started by it).
    #[command(hide = true)]
    BenchPeer(bench::transport::PeerArgs),
    /// A synthetic sensor-driver process (started by `roadfuse bench pipeline`).
    #[command(hide = true)]
    SynthDriver(roadfuse_pipeline::nodes::synth_driver::Args),
    /// A subscriber on the tracks service that measures latency (started by `roadfuse bench
    /// pipeline`).
    #[command(hide = true)]
    Probe(roadfuse_pipeline::nodes::probe::Args),
}

#[derive(clap::Args, Debug, Clone)]
struct SimArgs {
    /// Output folder (created; existing run files are overwritten).
    #[arg(long)]
    out: PathBuf,
    /// Number of runs.
    #[arg(long, default_value_t = 15)]
    runs: usize,
    /// Of which the first N form the calibration split, fewer than --runs (default: a third of
    /// the runs, as the paper's 5 of 15, and at least one when there are two or more).
    #[arg(long)]
    calibration_runs: Option<usize>,
    /// Seed; the same seed gives byte-identical files.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator parameters overriding the defaults (TOML; see truth/sim.toml of any dataset).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Also place the second radar on its own pole (the defaults of `[second_radar]` in
    /// docs/simulator.md, unless `--config` sets that table).
    #[arg(long)]
    second_radar: bool,
    /// Worker threads (default: available cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Deliver the CV LiDAR's frames over V2X with this mean delay, ms: normal jitter of a
    /// quarter of the mean, clamped to [mean/2, 2·mean], 1 % loss unless `--v2x-loss` says
    /// otherwise (overrides `[lidar.delivery]`; docs/simulator.md).
    #[arg(long, value_name = "MEAN")]
    v2x_delay_ms: Option<f64>,
    /// With `--v2x-delay-ms`: the probability that a LiDAR frame is lost, in [0, 1).
    #[arg(long, value_name = "PROB", requires = "v2x_delay_ms")]
    v2x_loss: Option<f64>,
}

/// Loads and validates every configuration file of `dir` (the one loader, [`ConfigSet`]),
/// reporting the problems of all of them together.
fn load(dir: &Path) -> Result<ConfigSet> {
    Ok(load_listing(dir)?)
}

/// [`load`] with its problems as a list (what `validate --json` prints).
fn load_listing(dir: &Path) -> Result<ConfigSet, roadfuse_fusion::config::ConfigErrors> {
    tracing::debug!(dir = %dir.display(), "loading the configuration");
    ConfigSet::load(Some(dir))
}

/// The error of a command stopped by SIGINT or SIGTERM: the process then exits with 130
/// (128 + SIGINT, the shell's convention) instead of 1.
#[derive(Debug)]
pub(crate) struct Interrupted(pub(crate) String);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted: {}", self.0)
    }
}

impl std::error::Error for Interrupted {}

/// The exit status for a failed command: 130 when a signal stopped it, else 1.
fn exit_code(e: &anyhow::Error) -> ExitCode {
    let interrupted = e.chain().any(|c| {
        c.is::<Interrupted>()
            || matches!(
                c.downcast_ref::<roadfuse_experiment::ExperimentError>(),
                Some(roadfuse_experiment::ExperimentError::Interrupted)
            )
    });
    if interrupted {
        ExitCode::from(130)
    } else {
        ExitCode::FAILURE
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("Error: {e:?}");
            exit_code(&e)
        }
    }
}

/// Whether stderr takes colour: a terminal, and `NO_COLOR` unset or empty (no-color.org).
fn colour_on_stderr() -> bool {
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

fn dispatch(cli: Cli) -> Result<()> {
    match &cli.command {
        Some(Command::Tracker(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::tracker::run(a);
        }
        Some(Command::RadarDriver(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::radar_driver::run(a);
        }
        Some(Command::CvBridge(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::cv_bridge::run(a);
        }
        Some(Command::UdpIngest(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::udp_ingest::run(a);
        }
        Some(Command::SynthDriver(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::synth_driver::run(a);
        }
        Some(Command::Probe(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::probe::run(a);
        }
        Some(Command::Record(a)) => {
            roadfuse_pipeline::process::init_logging();
            return roadfuse_pipeline::nodes::recorder::run(a);
        }
        _ => {}
    }
    let level = match (cli.quiet, cli.verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        (false, _) => "trace",
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level)),
        )
        .with_ansi(colour_on_stderr())
        .with_writer(std::io::stderr)
        .init();
    if matches!(
        cli.command,
        Some(
            Command::Eval(_)
                | Command::Ablate(_)
                | Command::Tune(_)
                | Command::Calibrate(_)
                | Command::Report(_)
        )
    ) {
        // Experiments stop cleanly on Ctrl-C: install the handler before any work starts.
        experiment::stop_flag();
    }
    match cli.command {
        None => run::run(&cli.config_dir, &run::RunArgs::default_job()),
        Some(Command::Run(args)) => run::run(&cli.config_dir, &args),
        Some(Command::Serve(args)) => serve::serve(&cli.config_dir, &args),
        Some(Command::Soak(args)) => soak::soak(&cli.config_dir, &args),
        Some(Command::Replay(args)) => replay::replay(&cli.config_dir, &args),
        Some(Command::Export(args)) => export::export(&args),
        Some(Command::Eval(args)) => eval::eval(&cli.config_dir, &args),
        Some(Command::Calibrate(args)) => calibrate::run(&args),
        Some(Command::Ablate(args)) => ablate::ablate(&cli.config_dir, &args),
        Some(Command::Report(args)) => report::report(&cli.config_dir, &args),
        Some(Command::Tune(args)) => tune::tune(&cli.config_dir, &args),
        // Handled before logging was set up.
        Some(
            Command::Tracker(_)
            | Command::RadarDriver(_)
            | Command::CvBridge(_)
            | Command::UdpIngest(_)
            | Command::SynthDriver(_)
            | Command::Probe(_)
            | Command::Record(_),
        ) => Ok(()),
        Some(Command::Stream(args)) => stream::stream(&cli.config_dir, &args),
        Some(Command::Demo(args)) => demo::demo(&cli.config_dir, &args),
        Some(Command::View(args)) => roadfuse_view::run(&args),
        Some(Command::Validate { json }) => validate(&cli.config_dir, json),
        Some(Command::Status(args)) => status::status(&args),
        Some(Command::Sim(args)) => sim(&args),
        Some(Command::Dataset(args)) => dataset::dataset(&args),
        Some(Command::Bench(args)) => bench::bench(&cli.config_dir, &args),
        Some(Command::BenchPeer(args)) => bench::transport::peer(&args),
        Some(Command::Completions { shell }) => {
            clap_complete::generate(
                shell,
                &mut Cli::command(),
                "roadfuse",
                &mut std::io::stdout(),
            );
            Ok(())
        }
        Some(Command::Man { out }) => man(out.as_deref()),
    }
}

fn sim(args: &SimArgs) -> Result<()> {
    let cfg = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading simulator configuration {}", path.display()))?;
            SimConfig::from_toml(&text, &path.display().to_string()).map_err(anyhow::Error::msg)?
        }
        None => SimConfig::default(),
    };
    let mut cfg = cfg;
    if args.second_radar && cfg.second_radar.is_none() {
        cfg.second_radar = Some(roadfuse_data::sim::config::SecondRadarConfig::default());
    }
    if let Some(mean_ms) = args.v2x_delay_ms {
        use roadfuse_data::sim::config::DeliveryModel;
        let loss = args.v2x_loss.unwrap_or(DeliveryModel::V2X_LOSS_PROB);
        cfg.lidar.delivery = DeliveryModel::v2x(mean_ms, loss);
    }
    let opts = SimOptions {
        runs: args.runs,
        calibration_runs: calibration_split(args.runs, args.calibration_runs)?,
        seed: args.seed,
    };
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    let start = Instant::now();
    let bar = indicatif::ProgressBar::new(args.runs as u64).with_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:40}] {pos}/{len} runs, {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix("simulating");
    let summary = generate(&cfg, &args.out, &opts, threads, &mut |done, _| {
        bar.set_position(done as u64)
    })
    .with_context(|| format!("simulating into {}", args.out.display()))?;
    bar.finish_and_clear();
    print_sim_summary(&args.out, &summary, start.elapsed().as_secs_f64());
    Ok(())
}

/// How many of `runs` simulated runs form the calibration split: `asked`, which must leave at
/// least one evaluation run, or by default a third of them (the paper's 5 of 15), at least one
/// when there are two or more runs.
fn calibration_split(runs: usize, asked: Option<usize>) -> Result<usize> {
    if runs == 0 {
        bail!("--runs 0: a dataset needs at least one run");
    }
    match asked {
        Some(k) if k >= runs => bail!(
            "--calibration-runs {k} leaves no evaluation run of --runs {runs}: give at most {}",
            runs - 1
        ),
        Some(k) => Ok(k),
        None if runs == 1 => Ok(0),
        None => Ok((runs / 3).max(1)),
    }
}

fn print_sim_summary(out: &Path, s: &Summary, wall_s: f64) {
    let bins = s.motion_bins;
    let total = bins.iter().sum::<u64>().max(1) as f64;
    println!("dataset written to {} in {wall_s:.1} s", out.display());
    println!(
        "  runs {}, segments {}, simulated {:.0} s, vehicles {}",
        s.runs, s.segments, s.simulated_s, s.vehicles
    );
    println!(
        "  radar: {} scans, {} objects ({:.1} per scan)",
        s.radar_scans,
        s.radar_objects,
        s.radar_objects as f64 / s.radar_scans.max(1) as f64
    );
    if s.second_radar_scans > 0 {
        println!(
            "  second radar: {} scans, {} objects ({:.1} per scan)",
            s.second_radar_scans,
            s.second_radar_objects,
            s.second_radar_objects as f64 / s.second_radar_scans as f64
        );
    }
    println!(
        "  LiDAR: {} frames, {} detections ({:.1} per frame), {} below confidence 0.2",
        s.lidar_frames,
        s.lidar_detections,
        s.lidar_detections as f64 / s.lidar_frames.max(1) as f64,
        s.lidar_below_0_2
    );
    if s.radar_lost + s.second_radar_lost + s.lidar_lost > 0 {
        println!(
            "  lost on the way (left out of the files): radar {} scans, second radar {} scans, LiDAR {} frames",
            s.radar_lost, s.second_radar_lost, s.lidar_lost
        );
    }
    println!(
        "  GNSS: CV {} samples, target {} samples",
        s.cv_gnss, s.target_gnss
    );
    println!(
        "  target samples in segments by motion bin: stationary {} ({:.1} %), slow {} ({:.1} %), moving {} ({:.1} %)",
        bins[0],
        100.0 * bins[0] as f64 / total,
        bins[1],
        100.0 * bins[1] as f64 / total,
        bins[2],
        100.0 * bins[2] as f64 / total
    );
}

/// The man page of `roadfuse` to stdout, or with `out` one page per visible command.
fn man(out: Option<&Path>) -> Result<()> {
    let cmd = Cli::command();
    let Some(dir) = out else {
        clap_mangen::Man::new(cmd)
            .render(&mut std::io::stdout())
            .context("writing the man page")?;
        return Ok(());
    };
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut pages = vec![("roadfuse".to_owned(), cmd.clone())];
    for sub in cmd.get_subcommands().filter(|c| !c.is_hide_set()) {
        let name = format!("roadfuse-{}", sub.get_name());
        pages.push((name.clone(), sub.clone().name(name)));
    }
    for (name, page) in pages {
        let path = dir.join(format!("{name}.1"));
        let mut file =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        clap_mangen::Man::new(page)
            .render(&mut file)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    println!("man pages written to {}", dir.display());
    Ok(())
}

fn validate(dir: &Path, json: bool) -> Result<()> {
    let mut problems = Vec::new();
    let mut counts = None;
    match load_listing(dir) {
        Err(errors) => problems.extend(errors.0.iter().map(ToString::to_string)),
        Ok(loaded) => {
            let mut resolved = 0;
            for (tune, method, r) in loaded.resolve_all() {
                match r {
                    Ok(_) => resolved += 1,
                    Err(e) => problems.push(format!("{tune}.{method}: {e:#}")),
                }
            }
            // Every sensor must have a driver that can be started, before anything is.
            problems.extend(loaded.driver_problems().iter().map(|e| e.to_string()));
            counts = Some((
                loaded.sensors.sensor.len(),
                resolved,
                loaded.runtime_blocks(),
            ));
        }
    }
    if json {
        let (sensors, method_tables, process_blocks) = counts.unwrap_or_default();
        let doc = serde_json::json!({
            "config_dir": dir,
            "valid": problems.is_empty(),
            "sensors": sensors,
            "method_tables": method_tables,
            "process_blocks": process_blocks,
            "problems": problems,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        if !problems.is_empty() {
            bail!(
                "{}: the configuration has {} problem(s), listed in the JSON",
                dir.display(),
                problems.len()
            );
        }
        return Ok(());
    }
    if !problems.is_empty() {
        let n = problems.len();
        bail!(
            "{n} configuration error{}:\n  - {}",
            if n == 1 { "" } else { "s" },
            problems.join("\n  - ")
        );
    }
    let (sensors, resolved, blocks) = counts.unwrap_or_default();
    println!(
        "{}: {sensors} sensors (each with a driver), {resolved} method tables resolve, runtime.toml has {blocks} process blocks; configuration is valid",
        dir.display(),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    /// clap's own consistency checks (unique argument names, valid defaults) on every
    /// subcommand; a release build skips them at run time.
    #[test]
    fn the_command_line_is_consistent() {
        super::Cli::command().debug_assert();
    }

    /// The split scales with --runs: a third to calibration (the paper's 5 of 15), at least
    /// one, and never every run.
    #[test]
    fn the_calibration_split_scales_with_the_runs_and_leaves_an_evaluation_run() {
        use super::calibration_split;
        let default = |n| calibration_split(n, None).expect("valid");
        assert_eq!([1, 2, 3, 4, 5, 15, 16].map(default), [0, 1, 1, 1, 1, 5, 5]);
        assert_eq!(calibration_split(4, Some(3)).expect("valid"), 3);
        assert_eq!(calibration_split(4, Some(0)).expect("valid"), 0);
        for (n, k) in [(4, 4), (4, 5), (1, 1)] {
            let e = calibration_split(n, Some(k)).expect_err("no evaluation run");
            assert!(
                e.to_string().contains(&format!("give at most {}", n - 1)),
                "{e}"
            );
        }
        assert!(calibration_split(0, None).is_err());
    }
}
