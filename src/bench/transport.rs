//! `roadfuse bench transport` and its hidden far side `roadfuse bench-peer`: the flags, parsed
//! into [`roadfuse_bench::transport`]'s options, and the printing of its progress and table.

use std::path::PathBuf;

use anyhow::{Context, Result};
use roadfuse_bench::transport::{self, Options, PeerOptions, Transport};
use roadfuse_runtime::transport::WaitMode;
use roadfuse_wire::MAX_DETECTIONS;

fn parse_wait(s: &str) -> Result<WaitMode, String> {
    WaitMode::parse(s).ok_or_else(|| format!("expected one of: {}", WaitMode::NAMES))
}

fn parse_transport(s: &str) -> Result<Transport, String> {
    Transport::parse(s).ok_or_else(|| "expected one of: raw, roadfuse, crossbeam, udp".to_owned())
}

/// Options of `roadfuse bench transport`.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// Transports, comma-separated: raw (iceoryx2 used directly), roadfuse (roadfuse's layer over
    /// iceoryx2), crossbeam (two threads), udp (loopback, frames serialised).
    #[arg(long, value_delimiter = ',', default_value = "raw,roadfuse,crossbeam,udp", value_parser = parse_transport)]
    pub transports: Vec<Transport>,
    /// Wait modes, comma-separated: poll (busy-poll), event (block until woken).
    #[arg(long, value_delimiter = ',', default_value = "poll,event", value_parser = parse_wait)]
    pub wait: Vec<WaitMode>,
    /// Measured frames per row, all rounds together (split evenly over the rounds).
    #[arg(long, default_value_t = 60_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub frames: u64,
    /// Frames discarded at the start of every measurement (each round of each row).
    #[arg(long, default_value_t = 1000)]
    pub warmup: u64,
    /// Detections filled in each ping (0 to 128); the echo carries the same ones back.
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u32).range(0..=MAX_DETECTIONS as i64))]
    pub detections: u32,
    /// Pause between an echo and the next ping, µs (slept, not spun).
    #[arg(long, default_value_t = 100)]
    pub gap_us: u64,
    /// Measurements per row; the rows' histograms merge their rounds. The transport order is
    /// rotated every two rounds and reversed every other round.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..))]
    pub rounds: u32,
    /// Longest wait for one echo (and for a peer to start or to exit), ms.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub timeout_ms: u64,
    /// A measurement that fails (an echo lost or not back within --timeout-ms, a peer that
    /// died) is run again with a fresh peer up to this many times, each retry reported; the
    /// bench stops only when a measurement fails every time (or on Ctrl-C).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(0..=10))]
    pub retries: u32,
    /// Fault injection for tests: the first raw-iceoryx2 peer does not answer its ping number N
    /// (0-based, warm-up included).
    #[arg(long, hide = true)]
    pub fault_drop_ping: Option<u64>,
    /// The iceoryx2 configuration (the prefix and root folder are overridden per measurement).
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
    /// Output folder (created) for transport.json, one .hgrm file per metric (each row's one
    /// way and round trip) and one_way_percentiles.png.
    #[arg(long, default_value = "out/bench-transport")]
    pub out: PathBuf,
    /// Print the JSON document (transport.json) instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Options of the hidden peer process (`roadfuse bench-peer`), started by `roadfuse bench
/// transport`: it answers every ping with an echo.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerArgs {
    /// raw, roadfuse or udp (crossbeam runs in-process).
    #[arg(long, value_parser = parse_transport)]
    pub transport: Transport,
    /// poll or event.
    #[arg(long, value_parser = parse_wait)]
    pub wait: WaitMode,
    /// Pings to answer (warm-up included).
    #[arg(long)]
    pub frames: u64,
    /// Longest wait for one ping, ms.
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub timeout_ms: u64,
    /// The iceoryx2 configuration (raw, roadfuse).
    #[arg(long, default_value = "config/iceoryx2.toml")]
    pub iceoryx2_config: PathBuf,
    /// The measurement's iceoryx2 prefix (raw, roadfuse).
    #[arg(long)]
    pub iceoryx2_prefix: Option<String>,
    /// The measurement's iceoryx2 root folder (raw, roadfuse).
    #[arg(long)]
    pub iceoryx2_root: Option<PathBuf>,
    /// The measuring side's UDP port on 127.0.0.1 (udp).
    #[arg(long)]
    pub udp_port: Option<u16>,
    /// Fault injection for tests (raw): do not answer ping number N (0-based).
    #[arg(long, hide = true)]
    pub drop_ping: Option<u64>,
}

/// Runs the benchmark and prints its table (or JSON).
pub fn run(a: &Args) -> Result<()> {
    let opts = Options {
        transports: a.transports.clone(),
        wait: a.wait.clone(),
        frames: a.frames,
        warmup: a.warmup,
        detections: a.detections,
        gap_us: a.gap_us,
        rounds: a.rounds,
        timeout_ms: a.timeout_ms,
        retries: a.retries,
        fault_drop_ping: a.fault_drop_ping,
        iceoryx2_config: a.iceoryx2_config.clone(),
        out: a.out.clone(),
        peer_exe: std::env::current_exe().context("locating the roadfuse binary")?,
    };
    let o = transport::run(&opts, &|| false, &mut |p| eprintln!("bench transport: {p}"))?;
    if a.json {
        println!("{}", o.json);
    } else {
        print!("{}", transport::table(&o.report));
        println!(
            "wrote {}, {} .hgrm files and {} to {}",
            o.json_path.display(),
            o.hgrm_files,
            o.figure.display(),
            a.out.display()
        );
    }
    Ok(())
}

/// Runs the peer process.
pub fn peer(a: &PeerArgs) -> Result<()> {
    transport::peer(&PeerOptions {
        transport: a.transport,
        wait: a.wait,
        frames: a.frames,
        timeout_ms: a.timeout_ms,
        iceoryx2_config: a.iceoryx2_config.clone(),
        iceoryx2_prefix: a.iceoryx2_prefix.clone(),
        iceoryx2_root: a.iceoryx2_root.clone(),
        udp_port: a.udp_port,
        drop_ping: a.drop_ping,
    })
}
