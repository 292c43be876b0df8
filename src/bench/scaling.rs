//! `roadfuse bench scaling`: the flags, parsed into [`roadfuse_bench::scaling`]'s options, a
//! progress bar, and the printing of its tables (or JSON).

use std::path::{Path, PathBuf};

use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use roadfuse_bench::scaling::{self, Options, Progress};

/// Options of `roadfuse bench scaling`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Smallest size: tracks = targets = detections per sensor. Sizes double from here.
    #[arg(long, default_value_t = 8)]
    pub min_tracks: usize,
    /// Largest size (inclusive; at most 65536). Sizes double from --min-tracks up to this.
    #[arg(long, default_value_t = 2048)]
    pub max_tracks: usize,
    /// Sensor counts, comma-separated (1 to 16). N sensors are ⌈N/2⌉ radars and ⌊N/2⌋ LiDARs,
    /// each detecting every target in every frame.
    #[arg(long, default_value = "2,4", value_delimiter = ',')]
    pub sensors: Vec<usize>,
    /// Methods, comma-separated: sekf, aekf (the single-sensor presets lidar and radar also run,
    /// ignoring the other kind's batches).
    #[arg(long, default_value = "sekf,aekf", value_delimiter = ',', value_parser = crate::experiment::method_parser())]
    pub methods: Vec<String>,
    /// Timed steps per configuration; each step is timed on its own.
    #[arg(long, default_value_t = 200)]
    pub steps: usize,
    /// Untimed steps before timing, from an empty tracker (tracks are born and converge).
    #[arg(long, default_value_t = 30)]
    pub warmup: usize,
    /// Parameter tune from methods.toml.
    #[arg(long, default_value = "full")]
    pub tune: String,
    /// Seed of the synthetic scene.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Output folder for scaling.png and scaling.json (created).
    #[arg(long, default_value = "out/bench-scaling")]
    pub out: PathBuf,
    /// Print the results as JSON (the scaling.json document) instead of tables.
    #[arg(long)]
    pub json: bool,
}

/// Runs the benchmark.
pub fn run(config_dir: &Path, a: &Args) -> Result<()> {
    let opts = Options {
        min_tracks: a.min_tracks,
        max_tracks: a.max_tracks,
        sensors: a.sensors.clone(),
        methods: a.methods.clone(),
        steps: a.steps,
        warmup: a.warmup,
        tune: a.tune.clone(),
        seed: a.seed,
        out: a.out.clone(),
    };
    let set = crate::load(config_dir)?;
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps, {elapsed} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let say = |line: String| match bar.is_hidden() {
        true => eprintln!("{line}"),
        false => bar.println(line),
    };
    let o = scaling::run(&set, &opts, &|| false, &mut |p| match p {
        Progress::Plan {
            configs,
            min,
            max,
            total_steps,
        } => {
            bar.set_length(total_steps as u64);
            say(format!(
                "bench scaling: {configs} configurations, sizes {min}..={max}, {} warm-up + {} \
                 timed steps each",
                a.warmup, a.steps
            ));
        }
        Progress::Measuring {
            method,
            sensors,
            tracks,
        } => bar.set_message(format!("{method}, {sensors} sensors, {tracks} tracks")),
        Progress::Step => bar.inc(1),
        Progress::Measured(r) => say(format!(
            "{}, {} sensors, {:>5} tracks: median {:.1} µs, p99 {:.1} µs",
            r.method, r.sensors, r.tracks, r.median_us, r.p99_us
        )),
    });
    bar.finish_and_clear();
    let o = o?;
    let wrote = format!(
        "wrote {} and {}",
        o.png_path.display(),
        o.json_path.display()
    );
    if a.json {
        println!("{}", o.json);
        eprintln!("{wrote}");
    } else {
        print!("{}", scaling::tables(&o.report));
        println!("{wrote}");
    }
    Ok(())
}
