//! `roadfuse soak`: `roadfuse serve`'s deployment ([`crate::serve::Deployment`]) on simulated
//! traffic, with faults injected on a schedule of simulated time, reporting at each interval
//! what an operator would watch (issue 11, Build item 9).
//!
//! Faults, one every `--fault-every` simulated seconds, in turn:
//! 1. kill -9 of the tracker, then of each driver (the supervisor restarts them);
//! 2. a stalled reader: a second reader of the first sensor's detections (`probe
//!    --detections`) is stopped with SIGSTOP until the next fault (a live driver must not wait
//!    for it);
//! 3. a hostile frame: the first driver is restarted with `--hostile-frames` (far-future stamp,
//!    unknown sensor id, schema 99, count 100000, NaN position, stamp an hour back, before its
//!    first good frames); sent by the driver itself on its own service, since a detections
//!    service takes a single publisher;
//! 4. a clock jump: the last driver is restarted with `--stamp-offset-ms` (its stamps jump
//!    ahead, then back when it is next restarted without it).
//!
//! Every `--report-every` simulated seconds it prints one row: simulated time, the RSS of every
//! process (`VmRSS` of `/proc/<pid>/status`), the tracker's update-loop p99.9 over the row's
//! interval (from the intervals its `update_loop.hlog` gained since the last row, when the
//! tracker writes interval logs), its p99 and max over its last health interval (its status
//! file), restarts, and the frames received, accepted, late and invalid over all sensors (the
//! counters of the tracker instance running then). At the end it waits for every process to be back, prints a
//! summary and writes `<out>/soak.json`.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use roadfuse_launcher::{ChildId, EventKind};
use serde::Serialize;

use crate::serve::{DeployArgs, Deployment, stop_flag};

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

/// `90`, `90s`, `30m`, `12h`, `1d` → seconds.
fn parse_duration_s(s: &str) -> Result<f64, String> {
    let (num, unit) = match s.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&s[..i], c),
        _ => (s, 's'),
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: expected a number of seconds, or with s, m, h or d"))?;
    let f = match unit {
        's' => 1.0,
        'm' => 60.0,
        'h' => 3600.0,
        'd' => 86_400.0,
        _ => return Err(format!("{s:?}: unknown unit {unit:?} (s, m, h or d)")),
    };
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("{s:?}: must be > 0"));
    }
    Ok(v * f)
}

/// A fault of the rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// kill -9 of the tracker.
    KillTracker,
    /// kill -9 of driver `i`.
    KillDriver(usize),
    /// SIGSTOP of the extra reader until the next fault.
    StallReader,
    /// Driver 0 restarted with hostile frames.
    HostileFrames,
    /// The last driver restarted with a stamp offset.
    ClockJump,
}

/// One report row.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Simulated time since the start, s.
    pub sim_s: f64,
    /// Wall time since the start, s.
    pub wall_s: f64,
    /// RSS of every child, kB (`None`: not running at that moment).
    pub rss_kb: Vec<(String, Option<u64>)>,
    /// Update-loop p99.9 over the latency-log intervals since the previous row, µs.
    pub update_p999_us: Option<f64>,
    /// Update-loop p99 over the tracker's last health interval, µs.
    pub update_p99_us: Option<f64>,
    /// Update-loop maximum over that interval, µs.
    pub update_max_us: Option<f64>,
    /// Restarts of all children so far.
    pub restarts: u32,
    /// Faults injected so far.
    pub faults: usize,
    /// Frames received by the (current) tracker over all sensors.
    pub received: u64,
    /// Accepted.
    pub accepted: u64,
    /// Late.
    pub late: u64,
    /// Invalid (dropped at the input boundary).
    pub invalid: u64,
    /// Tracker steps.
    pub steps: u64,
}

/// The JSON report.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Simulated seconds run.
    pub duration_s: f64,
    /// Simulated seconds between faults.
    pub fault_every_s: f64,
    /// Simulated per wall time.
    pub speed: f64,
    /// The faults, with the simulated time they were injected at.
    pub faults: Vec<(f64, Fault)>,
    /// SIGKILLs sent (kills, hostile-frame and clock-jump restarts).
    pub kills: u32,
    /// Restarts per child at the end.
    pub restarts: Vec<(String, u32)>,
    /// Restarts in total.
    pub restarts_total: u32,
    /// Children given up by the supervisor.
    pub given_up: Vec<String>,
    /// Whether every child was running at the end.
    pub all_running_at_end: bool,
    /// The rows.
    pub rows: Vec<Row>,
    /// Update-loop p99.9 over the whole life of the last tracker instance (its latency log,
    /// written when it was stopped at the end), µs.
    pub last_tracker_update_p999_us: Option<f64>,
    /// The command line.
    pub command: String,
}

/// `VmRSS` of a process, kB.
pub fn rss_kb(pid: u32) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    text.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// The p99.9 of the intervals `update_loop.hlog` gained since the last call, µs; `seen` counts
/// the intervals read so far (reset when a restarted tracker started a new file).
fn interval_p999_us(path: &Path, seen: &mut usize) -> Option<f64> {
    let logs = roadfuse_runtime::latency::read_v2_log(path).ok()?;
    if logs.len() < *seen {
        *seen = 0;
    }
    let mut merged: Option<hdrhistogram::Histogram<u64>> = None;
    for (_, h) in &logs[*seen..] {
        match merged.as_mut() {
            Some(m) => {
                let _ = m.add(h);
            }
            None => merged = Some(h.clone()),
        }
    }
    *seen = logs.len();
    merged
        .filter(|h| !h.is_empty())
        .map(|h| h.value_at_quantile(0.999) as f64 / 1000.0)
}

fn row(dep: &Deployment, started: Instant, sim_s: f64, faults: usize, seen: &mut usize) -> Row {
    let hlog = dep.out.join("latency_live").join("update_loop.hlog");
    let status = dep.status();
    let (mut received, mut accepted, mut late, mut invalid) = (0, 0, 0, 0);
    if let Some(st) = &status {
        for s in &st.sensors {
            received += s.received;
            accepted += s.accepted;
            late += s.late;
            invalid += s.invalid_total();
        }
    }
    let children = dep.children();
    Row {
        sim_s,
        wall_s: started.elapsed().as_secs_f64(),
        rss_kb: children
            .iter()
            .map(|c| (c.name.clone(), c.pid.and_then(rss_kb)))
            .collect(),
        update_p999_us: interval_p999_us(&hlog, seen),
        update_p99_us: status.as_ref().and_then(|s| s.update_p99_us),
        update_max_us: status.as_ref().and_then(|s| s.update_max_us),
        restarts: children.iter().map(|c| c.restarts).sum(),
        faults,
        received,
        accepted,
        late,
        invalid,
        steps: status.as_ref().map_or(0, |s| s.steps),
    }
}

fn print_header(dep: &Deployment) {
    let mut s = format!("{:>9} {:>7}", "sim [s]", "wall[s]");
    for c in dep.children() {
        s.push_str(&format!(" {:>12}", short(&c.name)));
    }
    s.push_str(&format!(
        " {:>9} {:>9} {:>9} {:>4} {:>6} {:>9} {:>9} {:>6} {:>7}",
        "p99.9[µs]",
        "p99 [µs]",
        "max [µs]",
        "rst",
        "faults",
        "received",
        "accepted",
        "late",
        "invalid"
    ));
    println!("{s}\n{:>17} (RSS, kB)", "");
}

fn short(name: &str) -> String {
    let n = name.strip_prefix("synth-driver-").unwrap_or(name);
    n.chars().take(12).collect()
}

fn print_row(r: &Row) {
    let mut s = format!("{:>9.0} {:>7.1}", r.sim_s, r.wall_s);
    for (_, rss) in &r.rss_kb {
        match rss {
            Some(kb) => s.push_str(&format!(" {kb:>12}")),
            None => s.push_str(&format!(" {:>12}", "-")),
        }
    }
    let us = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1}"));
    s.push_str(&format!(
        " {:>9} {:>9} {:>9} {:>4} {:>6} {:>9} {:>9} {:>6} {:>7}",
        us(r.update_p999_us),
        us(r.update_p99_us),
        us(r.update_max_us),
        r.restarts,
        r.faults,
        r.received,
        r.accepted,
        r.late,
        r.invalid
    ));
    println!("{s}");
}

/// Runs `roadfuse soak`.
pub fn soak(config_dir: &Path, args: &SoakArgs) -> Result<()> {
    let mut problems = args.deploy.problems();
    if !args.clock_jump_ms.is_finite() {
        problems.push(format!(
            "--clock-jump-ms {}: must be finite",
            args.clock_jump_ms
        ));
    }
    if args.fault_every > args.duration {
        problems.push(format!(
            "--fault-every {} s exceeds --duration {} s: no fault would be injected",
            args.fault_every, args.duration
        ));
    }
    if !problems.is_empty() {
        bail!("nothing was started:\n  - {}", problems.join("\n  - "));
    }
    let report_every = args.report_every.unwrap_or(args.fault_every);
    // The supervisor counts restarts in wall time, the schedule is in simulated time: at high
    // speed the injected faults alone would look like a crash loop (and be given up, with
    // back-off growing to its maximum). Restarts are therefore counted per fault interval of
    // wall time (at most one injected kill per child per interval), so a child that crash-loops
    // by itself is still given up.
    let mut deploy = args.deploy.clone();
    let interval_wall_s = args.fault_every / deploy.speed;
    if interval_wall_s < deploy.restart_window_s {
        println!(
            "roadfuse soak: restart window {} s → {interval_wall_s:.3} s (one fault interval of wall time)",
            deploy.restart_window_s
        );
        deploy.restart_window_s = interval_wall_s;
    }
    let stop = stop_flag()?;
    let mut dep = Deployment::start(config_dir, &deploy)?;
    let reader_sensor = dep.drivers[0].0.clone();
    let reader_out = dep.out.join("reader");
    let reader = dep.add_child(
        &format!("reader-{reader_sensor}"),
        &[
            "probe".to_owned(),
            "--detections".into(),
            reader_sensor.clone(),
            "--out".into(),
            reader_out.display().to_string(),
        ],
    )?;
    let mut rotation = vec![Fault::KillTracker];
    rotation.extend((0..dep.drivers.len()).map(Fault::KillDriver));
    rotation.extend([Fault::StallReader, Fault::HostileFrames, Fault::ClockJump]);
    let speed = args.deploy.speed;
    println!(
        "roadfuse soak: {} simulated s at ×{speed} (~{:.0} s wall), a fault every {} simulated s ({} in turn), tracker + {} driver(s) + a reader; iceoryx2 prefix {}, root {}",
        args.duration,
        args.duration / speed,
        args.fault_every,
        rotation.len(),
        dep.drivers.len(),
        dep.prefix,
        dep.root.display()
    );
    let started = Instant::now();
    let t0 = dep.anchor.1;
    let sim_s = |dep: &Deployment| ((dep.sample_now_ns() - t0) as f64 * 1e-9).max(0.0);
    let mut faults: Vec<(f64, Fault)> = Vec::new();
    let mut kills = 0u32;
    let mut stalled = false;
    let mut rows = Vec::new();
    let mut next_fault = args.fault_every;
    let mut next_row = 0.0;
    let mut given_up = Vec::new();
    let mut hlog_seen = 0usize;
    print_header(&dep);
    // The base arguments of a driver with a fault option added.
    let with = |dep: &Deployment, i: usize, extra: &[String]| {
        let mut a = dep.driver_args[i].clone();
        a.extend(extra.iter().cloned());
        a
    };
    let mut kill = |dep: &mut Deployment, id: ChildId, args: Option<Vec<String>>| -> Result<()> {
        if let Some(a) = args {
            dep.sup.set_args(id, a)?;
        }
        if dep.sup.signal(id, libc::SIGKILL) {
            kills += 1;
        }
        Ok(())
    };
    let interrupted = loop {
        if stop.load(Ordering::SeqCst) {
            break true;
        }
        let now = sim_s(&dep);
        if now >= args.duration {
            break false;
        }
        for ev in dep.poll() {
            if let EventKind::GaveUp { .. } = ev.kind {
                given_up.push(ev.name.clone());
            }
            println!("  {:>9.1} {ev}", sim_s(&dep));
        }
        if now >= next_row {
            let r = row(&dep, started, now, faults.len(), &mut hlog_seen);
            print_row(&r);
            rows.push(r);
            next_row += report_every;
        }
        if now >= next_fault {
            next_fault += args.fault_every;
            if stalled {
                dep.sup.signal(reader, libc::SIGCONT);
                stalled = false;
            }
            let fault = rotation[faults.len() % rotation.len()];
            let last = dep.drivers.len() - 1;
            match fault {
                Fault::KillTracker => {
                    let id = dep.tracker;
                    kill(&mut dep, id, None)?
                }
                Fault::KillDriver(i) => {
                    // Back to the base arguments (a clock jump or hostile frames end here).
                    let a = with(&dep, i, &[]);
                    let id = dep.drivers[i].1;
                    kill(&mut dep, id, Some(a))?;
                }
                Fault::StallReader => {
                    stalled = dep.sup.signal(reader, libc::SIGSTOP);
                }
                Fault::HostileFrames => {
                    let a = with(
                        &dep,
                        0,
                        &["--hostile-frames".into(), args.hostile_frames.to_string()],
                    );
                    let id = dep.drivers[0].1;
                    kill(&mut dep, id, Some(a))?;
                }
                Fault::ClockJump => {
                    let a = with(
                        &dep,
                        last,
                        &["--stamp-offset-ms".into(), args.clock_jump_ms.to_string()],
                    );
                    let id = dep.drivers[last].1;
                    kill(&mut dep, id, Some(a))?;
                }
            }
            println!("  {now:>9.1} fault: {fault:?}");
            faults.push((now, fault));
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    if stalled {
        dep.sup.signal(reader, libc::SIGCONT);
    }
    // Every process back (restarts still pending are waited for), then a last row.
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut all_running = false;
    while Instant::now() < deadline && !interrupted {
        for ev in dep.poll() {
            if let EventKind::GaveUp { .. } = ev.kind {
                given_up.push(ev.name.clone());
            }
            println!("  {:>9.1} {ev}", sim_s(&dep));
        }
        let children = dep.children();
        if children.iter().all(|c| c.pid.is_some()) {
            all_running = true;
            break;
        }
        if dep.sup.settled() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let last = row(&dep, started, sim_s(&dep), faults.len(), &mut hlog_seen);
    print_row(&last);
    rows.push(last);
    let restarts: Vec<(String, u32)> = dep
        .children()
        .into_iter()
        .map(|c| (c.name, c.restarts))
        .collect();
    let restarts_total = restarts.iter().map(|(_, n)| n).sum();
    let json = args
        .json
        .clone()
        .unwrap_or_else(|| dep.out.join("soak.json"));
    let hlog = dep.out.join("latency_live").join("update_loop.hlog");
    let (events, left) = dep.stop();
    for ev in events {
        tracing::debug!("{ev}");
    }
    let last_tracker_update_p999_us = roadfuse_runtime::latency::read_v2_log_total(&hlog)
        .ok()
        .filter(|(_, h)| !h.is_empty())
        .map(|(_, h)| h.value_at_quantile(0.999) as f64 / 1000.0);
    let report = Report {
        duration_s: args.duration,
        fault_every_s: args.fault_every,
        speed,
        faults,
        kills,
        restarts,
        restarts_total,
        given_up,
        all_running_at_end: all_running,
        rows,
        last_tracker_update_p999_us,
        command: std::env::args().collect::<Vec<_>>().join(" "),
    };
    std::fs::write(
        &json,
        serde_json::to_vec_pretty(&report).context("serialising the soak report")?,
    )
    .with_context(|| format!("writing {}", json.display()))?;
    // Start: the first row with a latency figure; end: the last row.
    let end = &report.rows[report.rows.len() - 1];
    let first = report
        .rows
        .iter()
        .find(|r| r.update_p99_us.is_some())
        .unwrap_or(&report.rows[0]);
    let rss = |r: &Row| {
        r.rss_kb
            .iter()
            .map(|(n, kb)| {
                format!(
                    "{} {}",
                    short(n),
                    kb.map_or("-".into(), |k| format!("{k} kB"))
                )
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "\nsoak summary: {:.0} simulated s in {:.0} s wall",
        end.sim_s, end.wall_s
    );
    println!(
        "  faults {} (SIGKILLs {kills}), restarts {restarts_total}, given up {:?}, all running at the end: {all_running}",
        report.faults.len(),
        report.given_up
    );
    println!("  RSS at start: {}", rss(first));
    println!("  RSS at end:   {}", rss(end));
    let us = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1} µs"));
    println!(
        "  update loop p99.9 (row interval): start {}, end {}; p99 (health interval): start {}, end {}; max: start {}, end {}",
        us(first.update_p999_us),
        us(end.update_p999_us),
        us(first.update_p99_us),
        us(end.update_p99_us),
        us(first.update_max_us),
        us(end.update_max_us)
    );
    println!(
        "  update loop p99.9 over the last tracker's life: {}",
        us(report.last_tracker_update_p999_us)
    );
    println!(
        "  frames (current tracker): received {}, accepted {}, late {}, invalid {}",
        end.received, end.accepted, end.late, end.invalid
    );
    if !left.is_empty() {
        println!("  iceoryx2 files left behind and removed: {left:?}");
    }
    println!("  report: {}", json.display());
    if interrupted {
        bail!("interrupted by a signal");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_take_units() {
        assert_eq!(parse_duration_s("90"), Ok(90.0));
        assert_eq!(parse_duration_s("90s"), Ok(90.0));
        assert_eq!(parse_duration_s("3m"), Ok(180.0));
        assert_eq!(parse_duration_s("1d"), Ok(86_400.0));
        assert!(parse_duration_s("0").is_err());
        assert!(parse_duration_s("5y").is_err());
    }
}
