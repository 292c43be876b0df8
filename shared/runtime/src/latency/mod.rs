//! Allocation-free latency histograms and their reports (DESIGN §8).
//!
//! This module owns the latency metrics the tracker process records per step/frame (update loop,
//! transport per sensor, scheduler wait, end-to-end) and every report made from them, one file
//! per concern:
//!
//! - `recorder`: [`Metric`], one named HdrHistogram (1 ns ..= 600 s, 3
//!   significant digits), preallocated at construction so that [`Metric::record`] never
//!   allocates; negative values (clock skew) are clamped to 0 and values above 600 s are
//!   saturated, both counted; and [`LatencySet`], the fixed set of metrics of a process, created
//!   once, with its per-interval histograms, kept raw samples and file stems;
//! - `table`: the percentile table printed on exit ([`LatencySet::table`]);
//! - `hgrm`: `.hgrm` percentile distributions for the standard plotter
//!   ([`LatencySet::write_hgrm`]) and [`read_hgrm`];
//! - `v2_log`: HdrHistogram V2 interval logs for tools, either one interval per run written at
//!   exit ([`LatencySet::write_v2_logs`]), or one interval per health period appended and
//!   flushed as the run goes ([`LatencySet::start_interval_logs`],
//!   [`LatencySet::close_interval`], [`LatencySet::finish_interval_logs`]), so that a crash
//!   loses at most one period; and [`read_v2_log`] and [`read_v2_log_total`] to read them back
//!   (tests, offline tooling; the total sums a multi-interval log into the whole run).
//!
//! Values are recorded in nanoseconds; the reports print microseconds.

use std::io;
use std::path::Path;

mod hgrm;
mod recorder;
mod table;
mod v2_log;

pub use hgrm::{Hgrm, read_hgrm};
pub use recorder::{LatencySet, Metric, Summary, file_stem};
pub use v2_log::{read_v2_log, read_v2_log_total};

/// Lowest discernible value of every metric histogram, in nanoseconds.
pub const LOWEST_NS: u64 = 1;
/// Highest trackable value of every metric histogram, in nanoseconds (600 s). Larger values are
/// recorded as this value and counted as saturated.
pub const HIGHEST_NS: u64 = 600_000_000_000;
/// Significant decimal digits kept by every metric histogram.
pub const SIGFIG: u8 = 3;
/// Percentile ticks per half distance of the `.hgrm` percentile distribution (as the reference's
/// `outputPercentileDistribution` default).
pub const HGRM_TICKS_PER_HALF_DISTANCE: u32 = 5;

/// Nanoseconds per microsecond: the `.hgrm` and table output unit scaling ratio.
const NS_PER_US: f64 = 1_000.0;
/// Nanoseconds per millisecond: the interval log's max value divisor (the Java
/// `HistogramLogWriter` default).
const NS_PER_MS: f64 = 1_000_000.0;

/// An `InvalidData` error naming `path` and the 1-based `line` (the readers' errors).
fn invalid_data(path: &Path, line: usize, msg: impl std::fmt::Display) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: line {line}: {msg}", path.display()),
    )
}
