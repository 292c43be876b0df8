//! The `record` process (`roadfuse record`): writes every detection frame of every configured
//! sensor, every track frame and the tracker's health counters to an MCAP recording
//! ([`roadfuse_record`], rotated by size or time), without ever slowing the pipeline.
//!
//! **Never in the way.** Detection frames are read from the sensors' taps
//! ([`roadfuse_runtime::transport::Ipc::detection_tap_subscriber`]), whose queues overflow, and
//! track frames from the tracks service, which overflows too: a recorder that falls behind, is
//! stopped or dies costs the drivers and the tracker nothing. What it missed is counted: the
//! gaps in each sensor's frame `sequence` (`missed.<sensor>`), and frames the file writer could
//! not take in time (`queue_full`). Reading and writing are split: the main thread only drains
//! the iceoryx2 queues (stamping each frame's arrival, CLOCK_MONOTONIC) into a bounded channel,
//! and a writer thread encodes and writes, so a slow disk delays the file, not the reading.
//!
//! **Health.** With `--status FILE` (a tracker's `status_<run>.json`) the file is read whenever
//! it changes (checked every `--status-interval-s`) and its counters are recorded on `/health`,
//! flattened to `name → integer` (`steps`, `sensor.<name>.accepted`, …). The recorder's own
//! counters (`recorder.*`) are recorded with each snapshot and once at the end.
//!
//! **The reference and the site.** With `--dataset DIR --run NAME` (a replay of that dataset
//! run) the run's target reference (`target_gnss.csv` in the site frame,
//! [`roadfuse_record::dataset_run`]) is recorded on `/reference` when the recorder starts,
//! every point stamped with that arrival time, and the dataset's site and the run's name and
//! segments go into the recording's metadata, so that `roadfuse export` can write the dataset
//! back. Without them the site origin of the sensors file (`[site]`), when it has one, is
//! recorded (a live deployment).
//!
//! **Ending.** SIGINT/SIGTERM, or with `--until-tracker-exits` (a batch replay) once the
//! tracker's publisher has come and gone and every queue is drained. The recording is always
//! closed with its summary; the counters go to `--counters FILE` (`key = value` lines) if
//! given.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use anyhow::{Context, Result, bail};
use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError, bounded};
use roadfuse_record::{Recorder, RecorderOptions, RecordingInfo, ReferencePoint, SiteInfo};
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{
    DetectionSource, Ipc, IpcDetectionSubscriber, IpcTrackSubscriber, IpcWake, MAX_WAIT,
    TrackSource, WaitMode, Wake, idle,
};
use roadfuse_wire::{DetectionFrame, TrackFrame};

use crate::health::{Status, read_status};
use crate::process::ProcessArgs;

/// Frames queued between the reader and the writer thread before new ones are dropped
/// (counted as `queue_full`): about 100 s of a 10 Hz unit with four sensors.
const QUEUE_FRAMES: usize = 4096;

/// The process's options.
#[derive(clap::Args, Debug, Clone)]
pub struct Args {
    /// The recording's first file (`F.mcap`; rotation files are `F.1.mcap`, `F.2.mcap`, …).
    /// It must not exist.
    #[arg(long, conflicts_with = "out_dir", required_unless_present = "out_dir")]
    pub out: Option<PathBuf>,
    /// Instead of `--out`: a folder in which each start of the recorder begins a new recording
    /// named after the UTC time (`rec-YYYYMMDDTHHMMSSZ.mcap`), for a supervised recorder that
    /// may be restarted.
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Rotate to a new file past this many MiB of messages (0: never by size).
    #[arg(long, default_value_t = 0)]
    pub max_mb: u64,
    /// Rotate to a new file after this many seconds of arrival time (0: never by time).
    #[arg(long, default_value_t = 0.0)]
    pub max_duration_s: f64,
    /// A tracker status file (`status_<run>.json`) whose counters are recorded on `/health`.
    #[arg(long)]
    pub status: Option<PathBuf>,
    /// How often the status file is looked at, s.
    #[arg(long, default_value_t = 1.0)]
    pub status_interval_s: f64,
    /// End once the tracker's track publisher has come and gone and every queue is drained (a
    /// batch replay); otherwise run until SIGINT/SIGTERM.
    #[arg(long)]
    pub until_tracker_exits: bool,
    /// With `--until-tracker-exits`: give up when no tracker publishes within this time, s.
    #[arg(long, default_value_t = 60.0)]
    pub wait_for_tracker_s: f64,
    /// Write the recorder's counters here at the end (`key = value` lines).
    #[arg(long)]
    pub counters: Option<PathBuf>,
    /// Created (empty) once every subscription is open, so that a launcher can start the
    /// publishers after it and nothing is missed.
    #[arg(long)]
    pub ready_file: Option<PathBuf>,
    /// The dataset folder whose run `--run` is being replayed: the run's target reference is
    /// recorded on `/reference` at the start, and the dataset's site and the run's segments go
    /// into the recording's metadata (for `roadfuse export`).
    #[arg(long, requires = "run", value_name = "DIR")]
    pub dataset: Option<PathBuf>,
    /// With `--dataset`: the run being replayed.
    #[arg(long, requires = "dataset", value_name = "NAME")]
    pub run: Option<String>,
    /// Configuration folder, iceoryx2 and real-time options.
    #[command(flatten)]
    pub process: ProcessArgs,
}

/// The checked rotation settings and status period.
fn options(args: &Args) -> Result<(RecorderOptions, Duration)> {
    let mut problems = Vec::new();
    if !args.max_duration_s.is_finite() || args.max_duration_s < 0.0 {
        problems.push(format!(
            "--max-duration-s must be finite and >= 0, got {}",
            args.max_duration_s
        ));
    }
    if !args.status_interval_s.is_finite()
        || args.status_interval_s <= 0.0
        || args.status_interval_s > 3600.0
    {
        problems.push(format!(
            "--status-interval-s must be in (0, 3600], got {}",
            args.status_interval_s
        ));
    }
    if !args.wait_for_tracker_s.is_finite() || args.wait_for_tracker_s <= 0.0 {
        problems.push(format!(
            "--wait-for-tracker-s must be finite and > 0, got {}",
            args.wait_for_tracker_s
        ));
    }
    if args.max_mb > u64::MAX / (1024 * 1024) {
        problems.push(format!("--max-mb is too large: {}", args.max_mb));
    }
    if !problems.is_empty() {
        bail!("record options: {}", problems.join("; "));
    }
    let rotation = RecorderOptions {
        max_bytes: (args.max_mb > 0).then(|| args.max_mb * 1024 * 1024),
        max_duration_ns: (args.max_duration_s > 0.0).then_some((args.max_duration_s * 1e9) as u64),
    };
    Ok((rotation, Duration::from_secs_f64(args.status_interval_s)))
}

/// The recording's first file: `--out`, or a new name in `--out-dir`.
fn recording_path(args: &Args) -> Result<PathBuf> {
    if let Some(out) = &args.out {
        return Ok(out.clone());
    }
    let dir = args.out_dir.as_deref().context("--out or --out-dir")?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // `2026-12-18T05:15:34Z` → `20261218T051534Z`.
    let stamp: String = roadfuse_runtime::provenance::rfc3339_utc(SystemTime::now())
        .chars()
        .filter(|c| !matches!(c, '-' | ':'))
        .collect();
    let mut path = dir.join(format!("rec-{stamp}.mcap"));
    let mut n = 1;
    while path.exists() {
        // A restart within the same second.
        path = dir.join(format!("rec-{stamp}-{n}.mcap"));
        n += 1;
    }
    Ok(path)
}

/// The recording's metadata and reference: from `--dataset`/`--run` (the dataset's site, the
/// run's name, segments and target reference), else the sensors file's site, if any.
fn recording_context(
    args: &Args,
    sensors_site: Option<&roadfuse_fusion::config::SiteOrigin>,
) -> Result<(RecordingInfo, Vec<ReferencePoint>)> {
    if let (Some(dataset), Some(run)) = (&args.dataset, &args.run) {
        let d = roadfuse_record::dataset_run(dataset, run).with_context(|| {
            format!(
                "--dataset {} --run {run}: reading the run's site, segments and reference",
                dataset.display()
            )
        })?;
        return Ok((d.info, d.reference));
    }
    let site = sensors_site.map(|s| SiteInfo {
        name: None,
        origin_lat_deg: s.origin_lat_deg,
        origin_lon_deg: s.origin_lon_deg,
        origin_alt_m: s.origin_alt_m,
        boresight_deg: None,
    });
    Ok((
        RecordingInfo {
            site,
            ..RecordingInfo::default()
        },
        Vec::new(),
    ))
}

/// One message from the reader to the writer thread.
enum Msg {
    Detection(i64, Box<DetectionFrame>),
    Track(i64, Box<TrackFrame>),
    /// The reader's counters, for the next health snapshot and the end.
    Counters(BTreeMap<String, u64>),
}

/// One sensor's tap and what was seen of it.
struct Tap {
    name: String,
    sub: IpcDetectionSubscriber,
    frames: u64,
    missed: u64,
    next_sequence: Option<u64>,
}

/// What the reader counted.
#[derive(Default)]
struct ReadCounts {
    tracks: u64,
    queue_full: u64,
}

/// The reader's counters as recorded (`recorder.*`).
fn reader_counters(taps: &[Tap], counts: &ReadCounts) -> BTreeMap<String, u64> {
    let mut c = BTreeMap::new();
    for t in taps {
        c.insert(format!("recorder.detections.{}", t.name), t.frames);
        c.insert(format!("recorder.missed.{}", t.name), t.missed);
    }
    c.insert("recorder.tracks".to_owned(), counts.tracks);
    c.insert("recorder.queue_full".to_owned(), counts.queue_full);
    c
}

/// Flattens a tracker status snapshot into recorded counters: integers only (a value in µs or
/// Hz is recorded in ns or mHz).
pub fn status_counters(status: &Status) -> BTreeMap<String, u64> {
    let mut c = BTreeMap::new();
    c.insert("steps".to_owned(), status.steps);
    c.insert("steps_interval".to_owned(), status.steps_interval);
    c.insert("confirmed_tracks".to_owned(), status.confirmed_tracks);
    c.insert("warnings".to_owned(), status.warnings.len() as u64);
    if let Some(p) = status.update_p99_us {
        c.insert("update_p99_ns".to_owned(), (p.max(0.0) * 1e3) as u64);
    }
    if let Some(p) = status.update_max_us {
        c.insert("update_max_ns".to_owned(), (p.max(0.0) * 1e3) as u64);
    }
    for s in &status.sensors {
        let k = |what: &str| format!("sensor.{}.{what}", s.name);
        c.insert(k("received"), s.received);
        c.insert(k("accepted"), s.accepted);
        c.insert(k("late"), s.late);
        c.insert(k("folded"), s.folded);
        c.insert(k("overflow"), s.overflow);
        c.insert(k("restarts"), s.restarts);
        c.insert(k("invalid"), s.invalid_total());
        c.insert(k("rate_mhz"), (s.rate_hz.max(0.0) * 1e3) as u64);
    }
    c
}

/// Runs the process with `args` until a termination request (or the tracker's end).
pub fn run(args: &Args) -> Result<()> {
    let (rotation, status_every) = options(args)?;
    let path = recording_path(args)?;
    let started = args.process.start("record")?;
    let (info, reference) = recording_context(args, started.config.sensors.site.as_ref())?;
    let mut recorder = Recorder::create_with(&path, rotation, &info)
        .with_context(|| format!("starting the recording {}", path.display()))?;
    let at = monotonic_ns();
    for point in &reference {
        recorder
            .write_reference(at, point)
            .with_context(|| format!("recording the reference in {}", path.display()))?;
    }
    let sensors: Vec<(u16, String)> = started
        .config
        .sensors
        .sensor
        .iter()
        .map(|s| (s.id, s.name.clone()))
        .collect();
    for (id, name) in &sensors {
        recorder
            .add_sensor(*id, name)
            .with_context(|| format!("sensor {name} in {}", path.display()))?;
    }
    let node = started.node("record")?;
    let wake = match started.rt.wait {
        WaitMode::Event => Some(node.detection_wake()?),
        WaitMode::Poll => None,
    };
    let mut taps = Vec::new();
    for (_, name) in &sensors {
        taps.push(Tap {
            name: name.clone(),
            sub: node.detection_tap_subscriber(name)?,
            frames: 0,
            missed: 0,
            next_sequence: None,
        });
    }
    let mut tracks = node.track_subscriber()?;
    if let Some(ready) = &args.ready_file {
        std::fs::write(ready, b"").with_context(|| format!("writing {}", ready.display()))?;
    }
    tracing::info!(
        recording = %path.display(),
        sensors = sensors.len(),
        reference_points = reference.len(),
        site = info.site.is_some(),
        "recording"
    );
    let (tx, rx) = bounded::<Msg>(QUEUE_FRAMES);
    let status_file = args.status.clone();
    let writer = std::thread::Builder::new()
        .name("record-writer".to_owned())
        .spawn(move || write_loop(recorder, &rx, status_file.as_deref(), status_every))
        .context("starting the writer thread")?;
    let mut counts = ReadCounts::default();
    let read = read_loop(
        args,
        &node,
        wake.as_ref(),
        &mut taps,
        &mut tracks,
        &tx,
        &mut counts,
    );
    // The last counters, then the end of the queue: the writer closes the file.
    let _ = tx.send(Msg::Counters(reader_counters(&taps, &counts)));
    drop(tx);
    let written = writer
        .join()
        .map_err(|_| anyhow::anyhow!("the writer thread panicked"))?;
    let files = written.with_context(|| format!("writing the recording {}", path.display()))?;
    read?;
    let counters = reader_counters(&taps, &counts);
    if let Some(p) = &args.counters {
        let text: String = counters
            .iter()
            .map(|(k, v)| format!("{k} = {v}\n"))
            .chain(std::iter::once(format!("files = {}\n", files.len())))
            .collect();
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
    }
    let frames: u64 = taps.iter().map(|t| t.frames).sum();
    let missed: u64 = taps.iter().map(|t| t.missed).sum();
    println!(
        "record: {} ({} file(s)): {frames} detection frames, {} track frames, {missed} missed, {} dropped (writer behind)",
        path.display(),
        files.len(),
        counts.tracks,
        counts.queue_full
    );
    Ok(())
}

/// One bounded pass over every queue: up to 64 frames per tap and 16 track frames, each
/// stamped with its arrival and handed to the writer. Returns whether anything was read.
fn read_pass(
    taps: &mut [Tap],
    tracks: &mut IpcTrackSubscriber,
    tx: &Sender<Msg>,
    counts: &mut ReadCounts,
) -> Result<bool> {
    let mut got = false;
    for tap in taps.iter_mut() {
        for _ in 0..64 {
            let mut frame = None;
            if !tap.sub.try_recv(&mut |f| {
                frame = Some((monotonic_ns(), Box::new(f.clone())));
            })? {
                break;
            }
            got = true;
            let Some((arrival, f)) = frame else { break };
            let seq = f.header.sequence;
            if let Some(next) = tap.next_sequence
                && seq > next
            {
                tap.missed += seq - next;
            }
            tap.next_sequence = Some(seq.wrapping_add(1));
            tap.frames += 1;
            if let Err(TrySendError::Full(_)) = tx.try_send(Msg::Detection(arrival, f)) {
                counts.queue_full += 1;
            }
        }
    }
    for _ in 0..16 {
        let mut frame = None;
        if !tracks.try_recv(&mut |f| {
            frame = Some((monotonic_ns(), Box::new(f.clone())));
        })? {
            break;
        }
        got = true;
        let Some((arrival, f)) = frame else { break };
        counts.tracks += 1;
        if let Err(TrySendError::Full(_)) = tx.try_send(Msg::Track(arrival, f)) {
            counts.queue_full += 1;
        }
    }
    Ok(got)
}

/// Most passes of the final drain after a termination request (what the queues can hold, many
/// times over: it ends when they are empty).
const FINAL_DRAIN_PASSES: usize = 1024;

/// Drains the taps and the tracks service into `tx` until the end (see the module doc); on a
/// termination request, what is queued already is still read.
fn read_loop(
    args: &Args,
    node: &Ipc,
    wake: Option<&IpcWake>,
    taps: &mut [Tap],
    tracks: &mut IpcTrackSubscriber,
    tx: &Sender<Msg>,
    counts: &mut ReadCounts,
) -> Result<()> {
    let t0 = monotonic_ns();
    let mut seen_tracker = false;
    let mut quiet_since: Option<i64> = None;
    let mut last_counters = t0;
    loop {
        if node.termination_requested() {
            for _ in 0..FINAL_DRAIN_PASSES {
                if !read_pass(taps, tracks, tx, counts)? {
                    break;
                }
            }
            return Ok(());
        }
        let got = read_pass(taps, tracks, tx, counts)?;
        let now = monotonic_ns();
        if now - last_counters >= 1_000_000_000 {
            last_counters = now;
            let _ = tx.try_send(Msg::Counters(reader_counters(taps, counts)));
        }
        if got {
            quiet_since = None;
            continue;
        }
        if args.until_tracker_exits {
            if tracks.has_publisher() {
                seen_tracker = true;
            } else if seen_tracker {
                // The tracker has gone: finish once nothing more arrived for 200 ms.
                let since = *quiet_since.get_or_insert(now);
                if now - since > 200_000_000 {
                    return Ok(());
                }
            } else if (now - t0) as f64 * 1e-9 > args.wait_for_tracker_s {
                bail!(
                    "record: no tracker published on the tracks service within {} s",
                    args.wait_for_tracker_s
                );
            }
        }
        idle(wake.map(|w| w as &dyn Wake), MAX_WAIT)?;
    }
}

/// Whether a write error stops the recording (the file's I/O), rather than refusing one frame.
fn fatal(e: &roadfuse_record::RecordError) -> bool {
    use roadfuse_record::RecordError as E;
    matches!(e, E::Io { .. } | E::Mcap { .. } | E::Stopped { .. })
}

/// The writer thread: writes what the reader sends, and a health snapshot whenever the status
/// file changed; closes the recording when the reader is done.
fn write_loop(
    mut recorder: Recorder,
    rx: &Receiver<Msg>,
    status: Option<&Path>,
    status_every: Duration,
) -> Result<Vec<PathBuf>> {
    let mut refused = 0u64;
    let mut last_status_check = std::time::Instant::now();
    let mut last_status_mtime: Option<SystemTime> = None;
    let mut reader = BTreeMap::new();
    loop {
        match rx.recv_timeout(status_every) {
            Ok(Msg::Detection(arrival, f)) => {
                if let Err(e) = recorder.write_detection(arrival, &f) {
                    if fatal(&e) {
                        return Err(e.into());
                    }
                    refused += 1;
                    tracing::debug!("detection frame not recorded: {e}");
                }
            }
            Ok(Msg::Track(arrival, f)) => {
                if let Err(e) = recorder.write_track(arrival, &f) {
                    if fatal(&e) {
                        return Err(e.into());
                    }
                    refused += 1;
                    tracing::debug!("track frame not recorded: {e}");
                }
            }
            Ok(Msg::Counters(c)) => reader = c,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        if let Some(path) = status
            && last_status_check.elapsed() >= status_every
        {
            last_status_check = std::time::Instant::now();
            let mtime = std::fs::metadata(path).and_then(|m| m.modified()).ok();
            if mtime.is_some() && mtime != last_status_mtime {
                last_status_mtime = mtime;
                match read_status(path) {
                    Ok(s) => {
                        let mut counters = status_counters(&s);
                        counters.extend(reader.clone());
                        counters.insert("recorder.refused".to_owned(), refused);
                        recorder.write_health(monotonic_ns(), &counters)?;
                    }
                    Err(e) => tracing::debug!("status file not recorded: {e}"),
                }
            }
        }
    }
    let mut last = reader;
    last.insert("recorder.refused".to_owned(), refused);
    recorder.write_health(monotonic_ns(), &last)?;
    Ok(recorder.finish()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    #[test]
    fn every_bad_option_is_listed_and_good_ones_convert() {
        let ok = Cli::parse_from(["record", "--out", "f.mcap", "--max-mb", "2"]).args;
        let (r, every) = options(&ok).expect("valid");
        assert_eq!(r.max_bytes, Some(2 * 1024 * 1024));
        assert_eq!(r.max_duration_ns, None);
        assert_eq!(every, Duration::from_secs(1));
        let bad = Cli::parse_from([
            "record",
            "--out",
            "f.mcap",
            "--max-duration-s=-1",
            "--status-interval-s",
            "0",
            "--wait-for-tracker-s",
            "nan",
        ])
        .args;
        let e = options(&bad).expect_err("refused").to_string();
        for flag in [
            "--max-duration-s",
            "--status-interval-s",
            "--wait-for-tracker-s",
        ] {
            assert!(e.contains(flag), "{e}");
        }
        assert!(
            Cli::try_parse_from(["record"]).is_err(),
            "--out or --out-dir"
        );
        assert!(
            Cli::try_parse_from(["record", "--out", "a", "--out-dir", "b"]).is_err(),
            "not both"
        );
        for half in [["--dataset", "d"], ["--run", "r"]] {
            assert!(
                Cli::try_parse_from(["record", "--out", "a", half[0], half[1]]).is_err(),
                "{half:?} needs the other"
            );
        }
        let both =
            Cli::parse_from(["record", "--out", "a", "--dataset", "d", "--run", "eval-01"]).args;
        assert_eq!(both.dataset.as_deref(), Some(Path::new("d")));
        assert_eq!(both.run.as_deref(), Some("eval-01"));
    }

    #[test]
    fn a_status_snapshot_flattens_to_integer_counters() {
        let status = Status {
            version: crate::health::STATUS_VERSION,
            process: "tracker".into(),
            run: "r".into(),
            pid: 1,
            unix_time_s: 0.0,
            uptime_s: 1.0,
            interval_s: 5.0,
            steps: 42,
            steps_interval: 10,
            confirmed_tracks: 3,
            update_p99_us: Some(12.5),
            update_max_us: None,
            sensors: vec![crate::health::SensorStatus {
                name: "radar".into(),
                id: 1,
                state: crate::health::SensorState::Live,
                rate_hz: 10.0,
                received: 7,
                accepted: 6,
                late: 1,
                folded: 2,
                overflow: 0,
                invalid: vec![("nan".into(), 2), ("range".into(), 3)],
                restarts: 0,
                newest_stamp_ns: None,
                silent_s: None,
            }],
            warnings: vec!["w".into()],
        };
        let c = status_counters(&status);
        assert_eq!(c["steps"], 42);
        assert_eq!(c["update_p99_ns"], 12_500);
        assert!(!c.contains_key("update_max_ns"));
        assert_eq!(c["sensor.radar.invalid"], 5);
        assert_eq!(c["sensor.radar.rate_mhz"], 10_000);
        assert_eq!(c["sensor.radar.folded"], 2);
        assert_eq!(c["warnings"], 1);
    }
}
