//! The soak test (`roadfuse soak`): the live deployment ([`crate::serve::Deployment`]) on simulated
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
//! Every `--report-every` simulated seconds it reports one row ([`Row`]): simulated time, the RSS of every
//! process (`VmRSS` of `/proc/<pid>/status`), the tracker's update-loop p99.9 over the row's
//! interval (from the intervals its `update_loop.hlog` gained since the last row, when the
//! tracker writes interval logs), its p99 and max over its last health interval (its status
//! file), restarts, and the frames received, accepted, late and invalid over all sensors (the
//! counters of the tracker instance running then). At the end it waits for every process to be
//! back and writes `<out>/soak.json`; [`summary`] is the closing text.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;

use crate::serve::{ChildRow, DeployOptions, Deployment};
use crate::{ChildId, Event, EventKind, LaunchError};

/// Options of the soak test; the messages of a bad option name its command-line flag.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The deployment (`speed` sets how much faster than the wall clock simulated time runs).
    pub deploy: DeployOptions,
    /// Simulated time to run, s.
    pub duration: f64,
    /// Simulated time between two faults, s.
    pub fault_every: f64,
    /// Simulated time between two report rows, s (`None`: `fault_every`).
    pub report_every: Option<f64>,
    /// The clock jump of the clock-jump fault, ms of sample time.
    pub clock_jump_ms: f64,
    /// Hostile frames sent by the hostile-frame fault.
    pub hostile_frames: u32,
    /// The JSON report (`None`: `<out>/soak.json`).
    pub json: Option<PathBuf>,
}

impl SoakOptions {
    /// Every problem of the options, the deployment's included, each naming its flag.
    pub fn problems(&self) -> Vec<String> {
        let mut problems = self.deploy.problems();
        if !self.clock_jump_ms.is_finite() {
            problems.push(format!(
                "--clock-jump-ms {}: must be finite",
                self.clock_jump_ms
            ));
        }
        if self.fault_every > self.duration {
            problems.push(format!(
                "--fault-every {} s exceeds --duration {} s: no fault would be injected",
                self.fault_every, self.duration
            ));
        }
        problems
    }

    /// The supervisor counts restarts in wall time, the schedule is in simulated time: at high
    /// speed the injected faults alone would look like a crash loop (and be given up, with
    /// back-off growing to its maximum). Restarts are therefore counted per fault interval of
    /// wall time (at most one injected kill per child per interval), so a child that
    /// crash-loops by itself is still given up. Returns the shortened window, s, when it is
    /// shorter than the deployment's.
    pub fn restart_window_s(&self) -> Option<f64> {
        let interval_wall_s = self.fault_every / self.deploy.speed;
        (interval_wall_s < self.deploy.restart_window_s).then_some(interval_wall_s)
    }
}

/// The faults in the order they are injected, for a deployment of `drivers` drivers: the
/// tracker's kill, each driver's, the stalled reader, the hostile frames, the clock jump.
pub fn rotation(drivers: usize) -> Vec<Fault> {
    let mut rotation = vec![Fault::KillTracker];
    rotation.extend((0..drivers).map(Fault::KillDriver));
    rotation.extend([Fault::StallReader, Fault::HostileFrames, Fault::ClockJump]);
    rotation
}

/// What [`run`] reports while it runs.
#[derive(Debug)]
pub enum Progress<'a> {
    /// The restart window was shortened to one fault interval of wall time.
    Window {
        /// The deployment's window, s.
        from_s: f64,
        /// The window used, s.
        to_s: f64,
    },
    /// The deployment runs.
    Started {
        /// It.
        deployment: &'a Deployment,
        /// Faults in the rotation.
        rotation: usize,
    },
    /// A supervisor event at simulated time `sim_s`.
    Event(f64, &'a Event),
    /// A report row.
    Row(&'a Row),
    /// A fault was injected at simulated time `sim_s`.
    Fault(f64, Fault),
}

/// What [`run`] returns.
#[derive(Debug)]
pub struct Outcome {
    /// The report (also written as JSON).
    pub report: Report,
    /// Where the JSON report is.
    pub json: PathBuf,
    /// iceoryx2 files left behind (removed).
    pub left: Vec<String>,
    /// Whether the stop hook ended the soak.
    pub interrupted: bool,
}

/// `90`, `90s`, `30m`, `12h`, `1d` → seconds.
pub fn parse_duration_s(s: &str) -> Result<f64, String> {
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

/// The header of the row table for these children (two lines).
pub fn header(children: &[ChildRow]) -> String {
    let mut s = format!("{:>9} {:>7}", "sim [s]", "wall[s]");
    for c in children {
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
    format!("{s}\n{:>17} (RSS, kB)", "")
}

/// A child's column name: its name without `synth-driver-`, at most 12 characters.
pub fn short(name: &str) -> String {
    let n = name.strip_prefix("synth-driver-").unwrap_or(name);
    n.chars().take(12).collect()
}

/// One row of the table.
pub fn row_line(r: &Row) -> String {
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
    s
}

/// Runs the soak test: starts the deployment and a second reader, injects the faults, reports
/// the rows, waits for every child to be back, stops the deployment and writes the JSON report.
/// `stop` ends it early (the report is still written).
pub fn run(
    config_dir: &Path,
    args: &SoakOptions,
    stop: &dyn Fn() -> bool,
    progress: &mut dyn FnMut(Progress<'_>),
) -> Result<Outcome> {
    let problems = args.problems();
    if !problems.is_empty() {
        return Err(LaunchError::Refused(problems).into());
    }
    let report_every = args.report_every.unwrap_or(args.fault_every);
    let mut deploy = args.deploy.clone();
    if let Some(to_s) = args.restart_window_s() {
        progress(Progress::Window {
            from_s: deploy.restart_window_s,
            to_s,
        });
        deploy.restart_window_s = to_s;
    }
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
    let rotation = rotation(dep.drivers.len());
    let speed = args.deploy.speed;
    progress(Progress::Started {
        deployment: &dep,
        rotation: rotation.len(),
    });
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
        if stop() {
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
            progress(Progress::Event(sim_s(&dep), &ev));
        }
        if now >= next_row {
            let r = row(&dep, started, now, faults.len(), &mut hlog_seen);
            progress(Progress::Row(&r));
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
            progress(Progress::Fault(now, fault));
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
            progress(Progress::Event(sim_s(&dep), &ev));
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
    progress(Progress::Row(&last));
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
    Ok(Outcome {
        report,
        json,
        left,
        interrupted,
    })
}

/// The closing summary of a soak (what `roadfuse soak` prints after the last row).
pub fn summary(o: &Outcome) -> String {
    use std::fmt::Write as _;
    let report = &o.report;
    let mut out = String::new();
    let Some(end) = report.rows.last() else {
        return out;
    };
    // Start: the first row with a latency figure; end: the last row.
    let first = report
        .rows
        .iter()
        .find(|r| r.update_p99_us.is_some())
        .unwrap_or(end);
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
    let _ = writeln!(
        out,
        "\nsoak summary: {:.0} simulated s in {:.0} s wall",
        end.sim_s, end.wall_s
    );
    let _ = writeln!(
        out,
        "  faults {} (SIGKILLs {}), restarts {}, given up {:?}, all running at the end: {}",
        report.faults.len(),
        report.kills,
        report.restarts_total,
        report.given_up,
        report.all_running_at_end
    );
    let _ = writeln!(out, "  RSS at start: {}", rss(first));
    let _ = writeln!(out, "  RSS at end:   {}", rss(end));
    let us = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1} µs"));
    let _ = writeln!(
        out,
        "  update loop p99.9 (row interval): start {}, end {}; p99 (health interval): start {}, end {}; max: start {}, end {}",
        us(first.update_p999_us),
        us(end.update_p999_us),
        us(first.update_p99_us),
        us(end.update_p99_us),
        us(first.update_max_us),
        us(end.update_max_us)
    );
    let _ = writeln!(
        out,
        "  update loop p99.9 over the last tracker's life: {}",
        us(report.last_tracker_update_p999_us)
    );
    let _ = writeln!(
        out,
        "  frames (current tracker): received {}, accepted {}, late {}, invalid {}",
        end.received, end.accepted, end.late, end.invalid
    );
    if !o.left.is_empty() {
        let _ = writeln!(
            out,
            "  iceoryx2 files left behind and removed: {:?}",
            o.left
        );
    }
    let _ = writeln!(out, "  report: {}", o.json.display());
    out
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

    #[test]
    fn the_fault_schedule_kills_every_process_then_the_three_others() {
        assert_eq!(
            rotation(2),
            [
                Fault::KillTracker,
                Fault::KillDriver(0),
                Fault::KillDriver(1),
                Fault::StallReader,
                Fault::HostileFrames,
                Fault::ClockJump
            ]
        );
        assert_eq!(rotation(1).len(), 5);
    }

    fn options() -> SoakOptions {
        SoakOptions {
            deploy: crate::serve::tests::options(),
            duration: 600.0,
            fault_every: 180.0,
            report_every: None,
            clock_jump_ms: 5000.0,
            hostile_frames: 6,
            json: None,
        }
    }

    #[test]
    fn the_restart_window_shrinks_to_one_fault_interval_of_wall_time() {
        // 180 simulated s at ×1 is 180 s of wall time: longer than the 60 s window.
        assert_eq!(options().restart_window_s(), None);
        let mut fast = options();
        fast.deploy.speed = 20.0;
        assert_eq!(fast.restart_window_s(), Some(9.0));
    }

    #[test]
    fn a_fault_interval_past_the_duration_is_refused_with_the_deployments_problems() {
        let mut o = options();
        o.fault_every = 900.0;
        o.clock_jump_ms = f64::INFINITY;
        o.deploy.targets = 0;
        let p = o.problems();
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(
            p.iter()
                .any(|m| m.starts_with("--fault-every 900 s exceeds --duration 600 s"))
        );
        assert!(p.iter().any(|m| m.starts_with("--clock-jump-ms inf")));
        assert!(p.iter().any(|m| m.starts_with("--targets 0")));
    }

    #[test]
    fn rows_print_dashes_for_missing_figures() {
        let r = Row {
            sim_s: 180.0,
            wall_s: 9.5,
            rss_kb: vec![
                ("tracker".into(), Some(5120)),
                ("synth-driver-radar0".into(), None),
            ],
            update_p999_us: Some(12.34),
            update_p99_us: None,
            update_max_us: None,
            restarts: 2,
            faults: 1,
            received: 10,
            accepted: 9,
            late: 1,
            invalid: 0,
            steps: 100,
        };
        let cols: Vec<String> = row_line(&r).split_whitespace().map(String::from).collect();
        assert_eq!(
            cols,
            [
                "180", "9.5", "5120", "-", "12.3", "-", "-", "2", "1", "10", "9", "1", "0"
            ]
        );
        assert_eq!(short("synth-driver-radar0"), "radar0");
    }
}
