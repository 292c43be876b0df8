//! The transport benchmark: one-way latency and round trip of a [`DetectionFrame`] between two
//! processes over every transport a roadfuse user could pick, in one run of one harness.
//!
//! This module owns the benchmark's options ([`Options`], [`Transport`]), its progress events
//! and the measuring loop ([`run`]: the schedule of rounds, the retries, the `.hgrm` files and
//! `transport.json`). The parts: [`frames`] (ping and echo content), [`harness`] (the ping loop
//! and the peer process), [`raw`] (iceoryx2 used directly, the reference), [`layer`] (roadfuse's
//! layer over iceoryx2), [`crossbeam`] (two threads), [`udp`] (loopback, frames serialised),
//! [`peer`] (the far side's process, the hidden `bench-peer` subcommand) and [`report`] (the
//! results as data and the table).
//!
//! Transports:
//! - `raw`: iceoryx2 used directly. The services are opened through
//!   [`roadfuse_wire::services::open_detections`], so their settings are roadfuse's; a frame is
//!   `loan_uninit` + [`DetectionFrame::init_in_place`] + fill + `send`. In event mode each
//!   direction also has a raw iceoryx2 event service, notified after every send.
//! - `roadfuse`: roadfuse's own layer ([`Ipc`](roadfuse_runtime::transport::Ipc), its detection publisher and subscriber, and in
//!   event mode the site's [`IpcWake`](roadfuse_runtime::transport::IpcWake)). There is one wake service per site, so the ping direction
//!   uses the site `bench-ping` and the echo direction `bench-echo`: no process wakes on its own
//!   notifications.
//! - `crossbeam`: two threads of this process. Busy-poll runs over [`channel_pair`](roadfuse_runtime::transport::channel_pair), roadfuse's
//!   in-process path; its receiver can only `try_recv`, so event mode runs over bounded crossbeam
//!   channels of recycled boxed frames (the same scheme) with a blocking `recv_timeout`.
//! - `udp`: loopback between two processes, each frame serialised into a compact little-endian
//!   layout (the header and the `count` used detections, see [`udp::encode`]).
//!
//! Harness: this process sends a ping with `--detections` detections; the peer receives it and at
//! once sends an echo back with the same sequence and detections, and its receive time in the
//! echo's `header.stamp_ns` (both processes read the same CLOCK_MONOTONIC). With `t0` taken just
//! before the ping's send call, so that whatever a transport does to send a frame (loan, in-place
//! zeroing, fill, notification, serialisation) is inside the figures:
//! one-way = peer's receive time − `t0`, round trip = echo received − `t0`. "Received" means the
//! frame is in the reader's hands: a sample returned by iceoryx2 or a channel, a datagram decoded.
//! Busy-poll spins on the non-blocking receive (`std::hint::spin_loop`); event mode blocks (an
//! iceoryx2 listener, a blocking channel receive, a blocking socket receive) and then drains.
//! The sender sleeps `--gap-us` between pings, so that a busy-polling peer does not compete with a
//! spinning sender for a core. The first `--warmup` frames of every measurement are discarded.
//!
//! Every iceoryx2 measurement runs under a prefix (`rfbt<pid>_<n>_`) and root folder of its own,
//! both removed afterwards together with any dead-node resources; the peer process is always
//! killed and reaped, also on error paths (a guard kills it on drop). Measurements of the same
//! wait mode run back to back, `--rounds` times with the transport order rotated every two rounds
//! and reversed every other round (each transport takes every position), and each row merges its
//! rounds (`--frames` is split evenly over them).

use std::cell::{Cell, RefCell};
use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use roadfuse_runtime::latency::LatencySet;
use roadfuse_runtime::transport::{WaitMode, ipc_config};

pub mod crossbeam;
pub mod frames;
pub mod harness;
pub mod layer;
pub mod peer;
pub mod peer_options;
pub mod raw;
pub mod report;
pub mod udp;

use harness::{Ctx, Interrupt};
pub use peer::peer;
pub use peer_options::PeerOptions;
pub use report::table;
use report::{IpcNames, Measurement, Report, build_report};
pub use udp::{UDP_DETECTION_BYTES, UDP_HEADER_BYTES, UDP_MAX_BYTES, decode, encode};

/// Sensor id of the ping frames.
const PING_SENSOR_ID: u16 = 1;
/// Sensor id of the echo frames.
const ECHO_SENSOR_ID: u16 = 2;
/// Sensor (service) name of the ping direction.
const PING_SENSOR: &str = "ping";
/// Sensor (service) name of the echo direction.
const ECHO_SENSOR: &str = "echo";
/// The project's bound on the roadfuse layer's one-way p99 over raw iceoryx2's.
pub const RATIO_LIMIT: f64 = 1.25;
/// Spins between two looks at the clock while busy-polling.
const SPINS_PER_CLOCK_CHECK: u32 = 256;
/// How often a long loop looks for Ctrl-C / SIGTERM (and asks the stop hook).
const INTERRUPT_CHECK_NS: i64 = 20_000_000;

/// A transport under test.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// iceoryx2 used directly.
    Raw,
    /// roadfuse's publisher/subscriber layer over iceoryx2.
    Roadfuse,
    /// A channel between two threads of one process.
    Crossbeam,
    /// UDP loopback between two processes, frames serialised.
    Udp,
}

impl Transport {
    /// Every transport, in the default order.
    pub const ALL: [Self; 4] = [Self::Raw, Self::Roadfuse, Self::Crossbeam, Self::Udp];

    /// The option value.
    pub fn name(self) -> &'static str {
        match self {
            Self::Raw => "raw",
            Self::Roadfuse => "roadfuse",
            Self::Crossbeam => "crossbeam",
            Self::Udp => "udp",
        }
    }

    /// The transport of an option value.
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| t.name() == s)
    }

    /// The table label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Raw => "raw iceoryx2",
            Self::Roadfuse => "roadfuse layer",
            Self::Crossbeam => "crossbeam (threads)",
            Self::Udp => "UDP loopback",
        }
    }
}

/// Options of the transport benchmark (the defaults are `roadfuse bench transport`'s).
#[derive(Debug, Clone)]
pub struct Options {
    /// Transports (one listed twice runs once).
    pub transports: Vec<Transport>,
    /// Wait modes (one listed twice runs once).
    pub wait: Vec<WaitMode>,
    /// Measured frames per row, all rounds together (split evenly over the rounds).
    pub frames: u64,
    /// Frames discarded at the start of every measurement (each round of each row).
    pub warmup: u64,
    /// Detections filled in each ping (0 to 128); the echo carries the same ones back.
    pub detections: u32,
    /// Pause between an echo and the next ping, µs (slept, not spun).
    pub gap_us: u64,
    /// Measurements per row; the transport order is rotated every two rounds and reversed
    /// every other round.
    pub rounds: u32,
    /// Longest wait for one echo (and for a peer to start or to exit), ms.
    pub timeout_ms: u64,
    /// Times a failed measurement is run again with a fresh peer.
    pub retries: u32,
    /// Fault injection for tests: the first raw-iceoryx2 peer does not answer its ping number
    /// N (0-based, warm-up included).
    pub fault_drop_ping: Option<u64>,
    /// The iceoryx2 configuration (the prefix and root folder are overridden per measurement).
    pub iceoryx2_config: PathBuf,
    /// Output folder (created) for transport.json, one .hgrm file per metric (each row's one
    /// way and round trip) and `one_way_percentiles.png`.
    pub out: PathBuf,
    /// The binary whose `bench-peer` subcommand runs [`peer`].
    pub peer_exe: PathBuf,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            transports: Transport::ALL.to_vec(),
            wait: vec![WaitMode::Poll, WaitMode::Event],
            frames: 60_000,
            warmup: 1000,
            detections: 32,
            gap_us: 100,
            rounds: 20,
            timeout_ms: 5000,
            retries: 2,
            fault_drop_ping: None,
            iceoryx2_config: PathBuf::from("config/iceoryx2.toml"),
            out: PathBuf::from("out/bench-transport"),
            peer_exe: PathBuf::from("roadfuse"),
        }
    }
}

/// What [`run`] reports while it runs.
#[derive(Debug)]
pub enum Progress<'a> {
    /// The schedule is ready.
    Plan {
        /// Measurements to run.
        measurements: usize,
        /// Transports (deduplicated).
        transports: &'a [Transport],
        /// Wait modes (deduplicated).
        waits: &'a [WaitMode],
        /// The options.
        options: &'a Options,
        /// The pattern of the iceoryx2 prefixes, when a transport uses iceoryx2.
        prefixes: Option<String>,
    },
    /// A measurement starts.
    Measuring {
        /// 0-based.
        index: usize,
        /// Measurements in all.
        of: usize,
        /// 0-based round.
        round: u32,
        /// The wait mode.
        wait: WaitMode,
        /// The transport.
        transport: Transport,
        /// Measured frames (warm-up not included).
        frames: u64,
        /// Rounds in all.
        rounds: u32,
        /// Warm-up frames before them.
        warmup: u64,
    },
    /// A measurement failed and runs again.
    Retry {
        /// Why.
        error: &'a anyhow::Error,
        /// 1-based retry.
        retry: u32,
        /// Retries allowed.
        of: u32,
    },
    /// A measurement is done.
    Measured(&'a Measurement),
    /// A measurement left iceoryx2 files behind (they were removed).
    LeftFiles {
        /// How many.
        count: usize,
        /// Its prefix.
        prefix: &'a str,
    },
}

impl fmt::Display for Progress<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Plan {
                measurements,
                transports,
                waits,
                options: o,
                prefixes,
            } => write!(
                f,
                "{measurements} measurement(s): {} × {} × {} round(s); {} detections per frame, \
                 warm-up {}, gap {} µs{}",
                transports
                    .iter()
                    .map(|t| t.name())
                    .collect::<Vec<_>>()
                    .join(","),
                waits.iter().map(|w| w.name()).collect::<Vec<_>>().join(","),
                o.rounds,
                o.detections,
                o.warmup,
                o.gap_us,
                prefixes
                    .as_ref()
                    .map_or_else(String::new, |p| format!(", iceoryx2 prefixes {p}"))
            ),
            Self::Measuring {
                index,
                of,
                round,
                wait,
                transport,
                frames,
                rounds,
                warmup,
            } => write!(
                f,
                "[{}/{of}] round {}/{rounds}, {wait}, {}: {frames} frames (+{warmup} warm-up)",
                index + 1,
                round + 1,
                transport.label(),
            ),
            Self::Retry { error, retry, of } => write!(
                f,
                "warning: {error:#}; running the measurement again (retry {retry} of {of})"
            ),
            Self::Measured(m) => write!(
                f,
                "       one-way p50 {:.2} µs, p99 {:.2} µs ({:.1} s)",
                m.one_way_p50_us, m.one_way_p99_us, m.seconds
            ),
            Self::LeftFiles { count, prefix } => write!(
                f,
                "warning: {count} iceoryx2 file(s) of prefix {prefix} were left and removed"
            ),
        }
    }
}

/// What [`run`] returns.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The report (also in `transport.json`).
    pub report: Report,
    /// `transport.json`'s text (without its final newline).
    pub json: String,
    /// Where it was written.
    pub json_path: PathBuf,
    /// `.hgrm` files written.
    pub hgrm_files: usize,
    /// The percentile plot of every row's one-way latency.
    pub figure: PathBuf,
}

fn dedup<T: PartialEq + Copy>(v: &[T]) -> Vec<T> {
    let mut out: Vec<T> = Vec::with_capacity(v.len());
    for x in v {
        if !out.contains(x) {
            out.push(*x);
        }
    }
    out
}

/// The order of the measurements: `(round, row)` per round, per wait mode, the transports,
/// rotated by one every two rounds and reversed every other round, so that each transport takes
/// every position and every neighbour in turn (the VM's state after a busy-polling row carries
/// into the next one). Row `wi * transports + ti` is wait mode `wi` with transport `ti`.
fn schedule(rounds: u32, waits: usize, transports: usize) -> Vec<(u32, usize)> {
    let mut schedule = Vec::new();
    for round in 0..rounds {
        for wi in 0..waits {
            let mut order: Vec<usize> = (0..transports).collect();
            order.rotate_left((round as usize / 2) % transports.max(1));
            if round % 2 == 1 {
                order.reverse();
            }
            for ti in order {
                schedule.push((round, wi * transports + ti));
            }
        }
    }
    schedule
}

/// Frames of round `round` (0-based) when `frames` are split over `rounds`.
fn round_frames(frames: u64, rounds: u32, round: u32) -> u64 {
    let rounds = u64::from(rounds);
    frames / rounds + u64::from(u64::from(round) < frames % rounds)
}

fn quantile_us(sorted: &[i64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i] as f64 / 1_000.0
}

/// Runs the benchmark: every measurement of the schedule, each retried up to
/// [`Options::retries`] times; writes the `.hgrm` files and `transport.json` into
/// [`Options::out`]. `stop` is asked between pings (and iceoryx2's SIGINT/SIGTERM capture too);
/// `progress` hears of every step.
pub fn run(
    args: &Options,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Outcome> {
    let transports = dedup(&args.transports);
    let waits = dedup(&args.wait);
    ensure!(!transports.is_empty(), "--transports: none given");
    ensure!(!waits.is_empty(), "--wait: none given");
    ensure!(
        args.frames >= u64::from(args.rounds),
        "--frames {} is fewer than --rounds {}: every round needs a frame",
        args.frames,
        args.rounds
    );
    ensure!(
        args.warmup.checked_add(args.frames).is_some(),
        "--warmup {} plus --frames {} overflows",
        args.warmup,
        args.frames
    );
    let uses_ipc = transports
        .iter()
        .any(|t| matches!(t, Transport::Raw | Transport::Roadfuse));
    let cfg_path = args.iceoryx2_config.canonicalize().with_context(|| {
        format!(
            "--iceoryx2-config {}: cannot open it",
            args.iceoryx2_config.display()
        )
    })?;
    let base_cfg = ipc_config(&cfg_path, None, None)
        .with_context(|| format!("--iceoryx2-config {}", args.iceoryx2_config.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("--out {}: cannot create it", args.out.display()))?;
    let ctx = Ctx {
        exe: args.peer_exe.clone(),
        cfg_path,
        detections: args.detections as usize,
        warmup: args.warmup,
        gap: Duration::from_micros(args.gap_us),
        timeout_ms: args.timeout_ms,
        interrupt: Interrupt::new(&base_cfg, stop)?,
        progress: RefCell::new(progress),
        pid: std::process::id(),
        counter: Cell::new(0),
        prefixes: RefCell::new(Vec::new()),
        roots: RefCell::new(Vec::new()),
        drop_ping: Cell::new(args.fault_drop_ping),
    };

    // Rows: wait modes outer, transports inner; two metrics per row.
    let rows: Vec<(WaitMode, Transport)> = waits
        .iter()
        .flat_map(|&w| transports.iter().map(move |&t| (w, t)))
        .collect();
    let names: Vec<String> = rows
        .iter()
        .flat_map(|(w, t)| {
            [
                format!("{}_{w}_one_way", t.name()),
                format!("{}_{w}_round_trip", t.name()),
            ]
        })
        .collect();
    let name_refs: Vec<&str> = names.iter().map(String::as_str).collect();
    let mut set = LatencySet::new(&name_refs);

    let schedule = schedule(args.rounds, waits.len(), transports.len());
    (ctx.progress.borrow_mut())(Progress::Plan {
        measurements: schedule.len(),
        transports: &transports,
        waits: &waits,
        options: args,
        prefixes: uses_ipc.then(|| format!("rfbt{}_<n>_", ctx.pid)),
    });
    let mut measurements = Vec::with_capacity(schedule.len());
    for (k, &(round, r)) in schedule.iter().enumerate() {
        let (wait, transport) = rows[r];
        let frames = round_frames(args.frames, args.rounds, round);
        (ctx.progress.borrow_mut())(Progress::Measuring {
            index: k,
            of: schedule.len(),
            round,
            wait,
            transport,
            frames,
            rounds: args.rounds,
            warmup: args.warmup,
        });
        let started = std::time::Instant::now();
        // A loaded machine can lose an echo or starve a peer past --timeout-ms; one such
        // measurement is run again (fresh peer, fresh services) instead of ending the bench.
        let mut retries = 0;
        let samples = loop {
            let result = match transport {
                Transport::Raw => raw::measure_raw(&ctx, wait, frames),
                Transport::Roadfuse => layer::measure_layer(&ctx, wait, frames),
                Transport::Crossbeam => crossbeam::measure_crossbeam(&ctx, wait, frames),
                Transport::Udp => udp::measure_udp(&ctx, wait, frames),
            }
            .with_context(|| format!("measuring {} in {wait} mode", transport.label()));
            match result {
                Ok(samples) => break samples,
                Err(e) if retries < args.retries && !ctx.interrupt.raised.get() => {
                    retries += 1;
                    (ctx.progress.borrow_mut())(Progress::Retry {
                        error: &e,
                        retry: retries,
                        of: args.retries,
                    });
                }
                Err(e) => {
                    return Err(e.context(format!(
                        "the measurement failed {} time(s) (--retries {})",
                        retries + 1,
                        args.retries
                    )));
                }
            }
        };
        for s in &samples {
            set.metric_mut(2 * r).record(s.one_way_ns);
            set.metric_mut(2 * r + 1).record(s.round_trip_ns);
        }
        let mut ow: Vec<i64> = samples.iter().map(|s| s.one_way_ns).collect();
        ow.sort_unstable();
        let m = Measurement {
            transport: transport.name(),
            wait: wait.name(),
            round: round + 1,
            frames,
            one_way_p50_us: quantile_us(&ow, 0.5),
            one_way_p99_us: quantile_us(&ow, 0.99),
            seconds: started.elapsed().as_secs_f64(),
            retries,
        };
        (ctx.progress.borrow_mut())(Progress::Measured(&m));
        measurements.push(m);
    }

    let hgrm = set
        .write_hgrm(&args.out)
        .with_context(|| format!("writing .hgrm files to {}", args.out.display()))?;
    let ipc = IpcNames {
        prefixes: ctx.prefixes.borrow().clone(),
        roots: ctx.roots.borrow().clone(),
    };
    let figure = args.out.join("one_way_percentiles.png");
    let chart = roadfuse_plot::PercentileChart {
        title: "roadfuse bench transport: one-way latency".into(),
        y_label: "one-way latency (µs)".into(),
        series: set
            .metrics()
            .iter()
            .step_by(2)
            .map(|m| {
                (
                    m.name().to_owned(),
                    crate::resolved_percentiles(m.histogram()),
                )
            })
            .collect(),
    };
    roadfuse_plot::percentile_plot(&figure, &chart)
        .with_context(|| format!("writing {}", figure.display()))?;
    let report = build_report(args, &rows, &set, &hgrm, &ipc, measurements);
    let json = crate::json_with_provenance(&report).context("serialising the report")?;
    let json_path = args.out.join("transport.json");
    std::fs::write(&json_path, format!("{json}\n"))
        .with_context(|| format!("writing {}", json_path.display()))?;
    Ok(Outcome {
        report,
        json,
        json_path,
        hgrm_files: hgrm.len(),
        figure,
    })
}
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_split_the_frames_exactly() {
        for (frames, rounds) in [(200, 2), (201, 2), (7, 3), (5, 5)] {
            let total: u64 = (0..rounds).map(|r| round_frames(frames, rounds, r)).sum();
            assert_eq!(total, frames);
        }
    }

    #[test]
    fn the_schedule_rotates_and_reverses_the_transports() {
        // One wait mode, three transports, four rounds: 012, 210, 120, 021.
        let s = schedule(4, 1, 3);
        let order: Vec<usize> = s.iter().map(|&(_, r)| r).collect();
        assert_eq!(order, [0, 1, 2, 2, 1, 0, 1, 2, 0, 0, 2, 1]);
        assert!(s.iter().take(3).all(|&(round, _)| round == 0));
        // Two wait modes: the second mode's rows follow the first's in every round.
        let s = schedule(1, 2, 2);
        assert_eq!(s, [(0, 0), (0, 1), (0, 2), (0, 3)]);
        for t in 0..3 {
            let firsts = (0..6)
                .filter(|&round| schedule(6, 1, 3)[3 * round].1 == t)
                .count();
            assert!(firsts > 0, "transport {t} goes first in some round");
        }
    }
}
