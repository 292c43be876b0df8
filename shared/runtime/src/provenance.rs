//! Where a result comes from: the roadfuse version and commit, the command line, the date and
//! the machine (cores, kernel, load), recorded beside every report and benchmark result so a
//! figure can be traced to the build and the conditions that produced it.

use serde::Serialize;

/// The build and the run of a result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Provenance {
    /// roadfuse's version (the workspace's).
    pub version: String,
    /// The commit it was built from (12 hex digits), "unknown" outside a git checkout.
    pub commit: String,
    /// The command line, program first.
    pub command_line: Vec<String>,
    /// When the run started, UTC, RFC 3339 to the second.
    pub date_utc: String,
    /// The machine.
    pub machine: Machine,
}

/// The machine a result was measured on.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Machine {
    /// Cores available to the process.
    pub cores: usize,
    /// The kernel release (`/proc/sys/kernel/osrelease`), "unknown" where there is none.
    pub kernel: String,
    /// The 1-, 5- and 15-minute load averages (`/proc/loadavg`), `None` where there are none.
    pub load_avg: Option<[f64; 3]>,
}

impl Machine {
    /// This machine, now.
    pub fn now() -> Self {
        Self {
            cores: std::thread::available_parallelism().map_or(1, usize::from),
            kernel: std::fs::read_to_string("/proc/sys/kernel/osrelease")
                .map(|s| s.trim().to_owned())
                .unwrap_or_else(|_| "unknown".into()),
            load_avg: std::fs::read_to_string("/proc/loadavg")
                .ok()
                .and_then(|s| parse_loadavg(&s)),
        }
    }

    /// A warning when the 1-minute load average exceeds the cores: other work competes with
    /// what is measured, so latency figures are not the machine's own.
    pub fn busy_warning(&self) -> Option<String> {
        let load = self.load_avg?[0];
        (load > self.cores as f64).then(|| {
            format!(
                "the machine is busy: load average {load:.2} over {} cores; other work competes with the measurement",
                self.cores
            )
        })
    }
}

impl Provenance {
    /// The record taken the first time this is called in the process (call it when a
    /// measurement starts, so the load average is the machine's before it, not the
    /// measurement's own).
    pub fn at_start() -> &'static Provenance {
        static AT_START: std::sync::OnceLock<Provenance> = std::sync::OnceLock::new();
        AT_START.get_or_init(Provenance::now)
    }

    /// This process: its version, commit, command line, the time and the machine now.
    pub fn now() -> Self {
        Self {
            version: env!("CARGO_PKG_VERSION").to_owned(),
            commit: env!("ROADFUSE_COMMIT").to_owned(),
            command_line: std::env::args().collect(),
            date_utc: rfc3339_utc(std::time::SystemTime::now()),
            machine: Machine::now(),
        }
    }

    /// The record as Markdown lines (a report's provenance block).
    pub fn markdown(&self) -> String {
        let m = &self.machine;
        let load = m.load_avg.map_or("unknown".into(), |l| {
            format!("{:.2} / {:.2} / {:.2}", l[0], l[1], l[2])
        });
        format!(
            "- roadfuse {} (commit {})\n- command: `{}`\n- date: {}\n- machine: {} cores, kernel {}, load average (1/5/15 min) {load}\n",
            self.version,
            self.commit,
            self.command_line.join(" "),
            self.date_utc,
            m.cores,
            m.kernel
        )
    }
}

/// `/proc/loadavg`'s first three fields.
fn parse_loadavg(text: &str) -> Option<[f64; 3]> {
    let mut f = text.split_whitespace().map(str::parse::<f64>);
    Some([f.next()?.ok()?, f.next()?.ok()?, f.next()?.ok()?])
}

/// `t` as `YYYY-MM-DDTHH:MM:SSZ` (the civil-from-days conversion of the proleptic Gregorian
/// calendar; times before 1970 print as 1970-01-01T00:00:00Z).
pub fn rfc3339_utc(t: std::time::SystemTime) -> String {
    let secs = t
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3_600,
        rem % 3_600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn dates_are_rfc3339_utc() {
        let at = |s: u64| rfc3339_utc(UNIX_EPOCH + Duration::from_secs(s));
        assert_eq!(at(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day of a century leap year) 12:34:56.
        assert_eq!(at(951_827_696), "2000-02-29T12:34:56Z");
        // 2026-12-17 23:59:59, and the next second.
        assert_eq!(at(1_797_551_999), "2026-12-17T23:59:59Z");
        assert_eq!(at(1_797_552_000), "2026-12-18T00:00:00Z");
    }

    #[test]
    fn load_averages_are_read_and_a_busy_machine_is_flagged() {
        assert_eq!(
            parse_loadavg("2.50 1.00 0.25 3/400 12345\n"),
            Some([2.5, 1.0, 0.25])
        );
        assert_eq!(parse_loadavg("garbage"), None);
        let m = |load: f64| Machine {
            cores: 2,
            kernel: "k".into(),
            load_avg: Some([load, 0.0, 0.0]),
        };
        assert!(
            m(2.5)
                .busy_warning()
                .is_some_and(|w| w.contains("2.50 over 2 cores"))
        );
        assert_eq!(m(2.0).busy_warning(), None);
        assert_eq!(
            Machine {
                load_avg: None,
                ..m(0.0)
            }
            .busy_warning(),
            None
        );
    }
}
