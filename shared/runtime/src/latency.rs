//! Allocation-free latency histograms and their reports (DESIGN §8).
//!
//! This module owns the latency metrics the tracker process records per step/frame (update loop,
//! transport per sensor, scheduler wait, end-to-end) and every report made from them:
//!
//! - [`Metric`]: one named HdrHistogram (1 ns ..= 600 s, 3 significant digits), preallocated at
//!   construction so that [`Metric::record`] never allocates; negative values (clock skew) are
//!   clamped to 0 and values above 600 s are saturated, both counted;
//! - [`LatencySet`]: the fixed set of metrics of a process, created once, with the percentile
//!   table printed on exit ([`LatencySet::table`]), `.hgrm` percentile distributions for the
//!   standard plotter ([`LatencySet::write_hgrm`]) and HdrHistogram V2 interval logs for tools:
//!   either one interval per run written at exit ([`LatencySet::write_v2_logs`]), or one
//!   interval per health period appended and flushed as the run goes
//!   ([`LatencySet::start_interval_logs`], [`LatencySet::close_interval`],
//!   [`LatencySet::finish_interval_logs`]), so that a crash loses at most one period;
//! - [`read_hgrm`], [`read_v2_log`] and [`read_v2_log_total`]: read those files back (tests,
//!   offline tooling; the total sums a multi-interval log into the whole run).
//!
//! Values are recorded in nanoseconds; the reports print microseconds.

use std::collections::HashSet;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, IntervalLogWriterError, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializeError, V2DeflateSerializer};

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

/// One named latency metric.
///
/// Holds a preallocated `Histogram<u64>` with bounds [`LOWEST_NS`] ..= [`HIGHEST_NS`] and
/// [`SIGFIG`] significant digits, auto-resize off, plus counters of the values that had to be
/// clamped (negative) or saturated (above [`HIGHEST_NS`]).
#[derive(Debug, Clone)]
pub struct Metric {
    name: String,
    histogram: Histogram<u64>,
    clamped_negative: u64,
    saturated: u64,
    /// Raw values as recorded (after clamping), when kept ([`Metric::keep_samples`]).
    samples: Vec<u64>,
    /// Values not kept because `samples` was full.
    samples_dropped: u64,
    /// The per-interval histograms, once intervals are on ([`Metric::start_intervals`]).
    intervals: Option<Box<Intervals>>,
}

/// The two per-interval histograms of a [`Metric`]: the one being recorded and the last closed.
#[derive(Debug, Clone)]
struct Intervals {
    /// Values recorded since the last [`Metric::close_interval`].
    current: Histogram<u64>,
    /// The values of the interval closed last (empty before the first close).
    last: Histogram<u64>,
}

/// An empty histogram with the metric bounds, auto-resize off (all memory allocated here).
fn metric_histogram() -> Histogram<u64> {
    let mut histogram = Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG)
        .expect("constant histogram bounds are valid");
    histogram.auto(false);
    histogram
}

impl Metric {
    /// Creates an empty metric; all memory the histogram will ever need is allocated here.
    pub fn new(name: &str) -> Self {
        Self {
            name: name.to_owned(),
            histogram: metric_histogram(),
            clamped_negative: 0,
            saturated: 0,
            samples: Vec::new(),
            samples_dropped: 0,
            intervals: None,
        }
    }

    /// Also keeps per-interval histograms from now on (allocated here; recording still never
    /// allocates): every value goes into the whole-run histogram and into the current interval,
    /// which [`Metric::close_interval`] closes. Calling it again changes nothing.
    pub fn start_intervals(&mut self) {
        if self.intervals.is_none() {
            self.intervals = Some(Box::new(Intervals {
                current: metric_histogram(),
                last: metric_histogram(),
            }));
        }
    }

    /// Closes the current interval: its values become [`Metric::last_interval`] and a new,
    /// empty interval starts. Never allocates. Does nothing before [`Metric::start_intervals`].
    pub fn close_interval(&mut self) {
        if let Some(iv) = self.intervals.as_deref_mut() {
            std::mem::swap(&mut iv.current, &mut iv.last);
            iv.current.reset();
        }
    }

    /// The values of the interval closed last (`None` before [`Metric::start_intervals`]; an
    /// empty histogram before the first close).
    pub fn last_interval(&self) -> Option<&Histogram<u64>> {
        self.intervals.as_deref().map(|iv| &iv.last)
    }

    /// The values recorded since the last close (`None` before [`Metric::start_intervals`]).
    pub fn current_interval(&self) -> Option<&Histogram<u64>> {
        self.intervals.as_deref().map(|iv| &iv.current)
    }

    /// Also keeps the first `capacity` raw values, in a buffer allocated here (recording still
    /// never allocates; values beyond it are counted in [`Metric::samples_dropped`]). For
    /// checking reports against a direct computation over the same samples.
    pub fn keep_samples(&mut self, capacity: usize) {
        self.samples = Vec::with_capacity(capacity);
    }

    /// The kept raw values (ns), in recording order.
    pub fn samples(&self) -> &[u64] {
        &self.samples
    }

    /// Values recorded while the sample buffer was full.
    pub fn samples_dropped(&self) -> u64 {
        self.samples_dropped
    }

    /// The name given at construction.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Records one value in nanoseconds. Never allocates.
    ///
    /// Negative values (clock skew between publisher and receiver) are recorded as 0 and counted
    /// in [`Metric::clamped_negative`]; values above [`HIGHEST_NS`] are recorded as
    /// [`HIGHEST_NS`] and counted in [`Metric::saturated`].
    #[inline]
    pub fn record(&mut self, value_ns: i64) {
        let value = match u64::try_from(value_ns) {
            Ok(v) if v > HIGHEST_NS => {
                self.saturated += 1;
                HIGHEST_NS
            }
            Ok(v) => v,
            Err(_) => {
                self.clamped_negative += 1;
                0
            }
        };
        // In range by construction, so this is a plain counter increment (no resize, no clamp).
        self.histogram.saturating_record(value);
        if let Some(iv) = self.intervals.as_deref_mut() {
            iv.current.saturating_record(value);
        }
        if self.samples.capacity() > 0 {
            if self.samples.len() < self.samples.capacity() {
                self.samples.push(value);
            } else {
                self.samples_dropped += 1;
            }
        }
    }

    /// Number of negative values recorded as 0.
    pub fn clamped_negative(&self) -> u64 {
        self.clamped_negative
    }

    /// Number of values above [`HIGHEST_NS`] recorded as [`HIGHEST_NS`].
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// The underlying histogram (nanoseconds).
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.histogram
    }

    /// Count, percentiles, max and mean, with hdrhistogram's `value_at_quantile` semantics
    /// (the highest value equivalent to the value at the quantile). All zero when empty.
    pub fn summary(&self) -> Summary {
        Summary::of(&self.histogram)
    }
}

/// Summary statistics of one [`Metric`] (or any nanosecond histogram), in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Number of recorded values.
    pub count: u64,
    /// 50th percentile.
    pub p50_ns: u64,
    /// 90th percentile.
    pub p90_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// 99.99th percentile.
    pub p9999_ns: u64,
    /// Highest recorded value (its highest equivalent value, as hdrhistogram's `max`).
    pub max_ns: u64,
    /// Mean of the recorded values (hdrhistogram's `mean`).
    pub mean_ns: f64,
}

impl Summary {
    /// The summary of a histogram, with hdrhistogram's `value_at_quantile` semantics (the
    /// highest value equivalent to the value of rank ⌈q·count⌉). All zero when empty.
    pub fn of(h: &Histogram<u64>) -> Self {
        Self {
            count: h.len(),
            p50_ns: h.value_at_quantile(0.5),
            p90_ns: h.value_at_quantile(0.9),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            p9999_ns: h.value_at_quantile(0.9999),
            max_ns: h.max(),
            mean_ns: h.mean(),
        }
    }
}

/// A fixed set of metrics, created once at start-up.
///
/// A clone copies the metrics and their histograms, never the open interval log files (the clone
/// has none).
#[derive(Debug)]
pub struct LatencySet {
    metrics: Vec<Metric>,
    /// The per-period V2 logs, once [`LatencySet::start_interval_logs`] opened them.
    logs: Option<IntervalLogs>,
    /// Whether per-period V2 logs were ever opened (then [`LatencySet::write_files`] leaves the
    /// `.hlog` files alone).
    interval_logs_used: bool,
}

impl Clone for LatencySet {
    fn clone(&self) -> Self {
        Self {
            metrics: self.metrics.clone(),
            logs: None,
            interval_logs_used: self.interval_logs_used,
        }
    }
}

/// The open per-period V2 interval logs of a [`LatencySet`], one per metric.
struct IntervalLogs {
    /// Path and writer per metric, in metric order.
    files: Vec<(PathBuf, BufWriter<File>)>,
    /// The logs' `StartTime`/`BaseTime`, Unix seconds.
    base_unix_s: f64,
    /// When the current interval started, Unix seconds.
    interval_start_unix_s: f64,
    serializer: V2DeflateSerializer,
    /// One interval line as the hdrhistogram writer formats it (reused).
    scratch: Vec<u8>,
}

impl std::fmt::Debug for IntervalLogs {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntervalLogs")
            .field(
                "files",
                &self.files.iter().map(|(p, _)| p).collect::<Vec<_>>(),
            )
            .field("base_unix_s", &self.base_unix_s)
            .field("interval_start_unix_s", &self.interval_start_unix_s)
            .finish_non_exhaustive()
    }
}

/// `t` Unix seconds as a [`Duration`] since the epoch, `InvalidInput` naming `what` if it is
/// negative or not finite.
fn unix_duration(what: &str, t: f64) -> io::Result<Duration> {
    Duration::try_from_secs_f64(t)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, format!("{what} {t}: {e}")))
}

/// The interval log tag of a metric: its name, or its file stem if the name cannot be a tag.
fn log_tag<'a>(name: &'a str, stem: &'a str) -> Option<Tag<'a>> {
    Tag::new(name)
        .filter(|t| !t.is_empty())
        .or_else(|| Tag::new(stem))
}

fn interval_error(e: IntervalLogWriterError<V2DeflateSerializeError>) -> io::Error {
    match e {
        IntervalLogWriterError::IoError(e) => e,
        IntervalLogWriterError::SerializeError(e) => io::Error::other(e),
    }
}

/// Writes the header of a V2 interval log: a comment naming the writer and the metric, the
/// format version, `StartTime` and `BaseTime` (both `start_time`), the legend line and the
/// `MaxValueDivisor` comment (interval maxima are in milliseconds).
fn write_v2_header(
    out: &mut impl Write,
    metric: &str,
    start_time: SystemTime,
    serializer: &mut V2DeflateSerializer,
) -> io::Result<()> {
    let mut header = IntervalLogWriterBuilder::new();
    header
        .add_comment(&format!(
            "[Logged with roadfuse-runtime {}, metric {}]",
            env!("CARGO_PKG_VERSION"),
            metric.replace(['\r', '\n'], " ")
        ))
        .add_comment("[Histogram log format version 1.3]")
        .with_start_time(start_time)
        .with_base_time(start_time);
    // Writes the headers; the returned writer is dropped to append the legend line. The
    // builder below then writes its `#[MaxValueDivisor: ...]` comment.
    header.begin_log_with(out, serializer)?;
    writeln!(
        out,
        "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\""
    )?;
    IntervalLogWriterBuilder::new()
        .with_max_value_divisor(NS_PER_MS)
        .begin_log_with(out, serializer)?;
    Ok(())
}

/// Appends one interval line to `out`: the hdrhistogram writer formats it into `scratch` (after
/// the `MaxValueDivisor` comment its builder always writes first, which is skipped), so every
/// interval has exactly the layout of [`LatencySet::write_v2_logs`]'s.
fn write_v2_interval(
    out: &mut impl Write,
    h: &Histogram<u64>,
    start: Duration,
    duration: Duration,
    tag: Option<Tag<'_>>,
    serializer: &mut V2DeflateSerializer,
    scratch: &mut Vec<u8>,
) -> io::Result<()> {
    scratch.clear();
    let mut log = IntervalLogWriterBuilder::new()
        .with_max_value_divisor(NS_PER_MS)
        .begin_log_with(scratch, serializer)?;
    log.write_histogram(h, start, duration, tag)
        .map_err(interval_error)?;
    let line_start = scratch
        .iter()
        .position(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    out.write_all(&scratch[line_start..])
}

impl LatencySet {
    /// Creates one empty [`Metric`] per name, in order. Names should be unique:
    /// [`LatencySet::index`] finds the first metric of a name.
    pub fn new(names: &[&str]) -> Self {
        Self {
            metrics: names.iter().map(|n| Metric::new(n)).collect(),
            logs: None,
            interval_logs_used: false,
        }
    }

    /// Turns on the per-interval histograms of every metric ([`Metric::start_intervals`])
    /// without opening log files: [`LatencySet::close_interval`] then only closes the interval
    /// (for [`LatencySet::interval_value_at_quantile_ns`]).
    pub fn start_intervals(&mut self) {
        for m in &mut self.metrics {
            m.start_intervals();
        }
    }

    /// Opens per metric `<dir>/<file_stem>.hlog` (see [`LatencySet::file_stems`]; truncating an
    /// existing file) and writes its V2 interval log headers, with `StartTime` and `BaseTime`
    /// `start_unix_s`, and turns the per-interval histograms on. From then on each
    /// [`LatencySet::close_interval`] appends one interval per metric and flushes the files, and
    /// [`LatencySet::write_files`] no longer writes `.hlog` files (finish with
    /// [`LatencySet::finish_interval_logs`]). Values recorded before this call are in the
    /// whole-run histograms but in no interval. Creates `dir` if needed. Returns the paths.
    ///
    /// # Errors
    /// `InvalidInput` if `start_unix_s` is negative or not finite (nothing is opened), and any
    /// I/O error.
    pub fn start_interval_logs(
        &mut self,
        dir: &Path,
        start_unix_s: f64,
    ) -> io::Result<Vec<PathBuf>> {
        let start_time = UNIX_EPOCH + unix_duration("start_unix_s", start_unix_s)?;
        std::fs::create_dir_all(dir)?;
        let mut serializer = V2DeflateSerializer::new();
        let mut files = Vec::with_capacity(self.metrics.len());
        for (m, stem) in self.metrics.iter().zip(self.file_stems()) {
            let path = dir.join(format!("{stem}.hlog"));
            let mut out = BufWriter::new(File::create(&path)?);
            write_v2_header(&mut out, &m.name, start_time, &mut serializer)?;
            out.flush()?;
            files.push((path, out));
        }
        let paths = files.iter().map(|(p, _)| p.clone()).collect();
        self.start_intervals();
        self.logs = Some(IntervalLogs {
            files,
            base_unix_s: start_unix_s,
            interval_start_unix_s: start_unix_s,
            serializer,
            scratch: Vec::new(),
        });
        self.interval_logs_used = true;
        Ok(paths)
    }

    /// Closes the current interval of every metric ([`Metric::close_interval`]): with interval
    /// logs open, first appends to each metric's log the values recorded since the previous
    /// close (or since [`LatencySet::start_interval_logs`]) as one V2 interval from then to
    /// `now_unix_s` (a clock that went back gives a zero-length interval), then flushes every
    /// log. The whole-run histograms keep accumulating. May allocate (once per period).
    ///
    /// # Errors
    /// `InvalidInput` if `now_unix_s` is not finite, and any I/O error; the intervals are closed
    /// even then, so one failed write loses one interval of the logs, never the health figures.
    pub fn close_interval(&mut self, now_unix_s: f64) -> io::Result<()> {
        let written = self.write_interval(now_unix_s);
        for m in &mut self.metrics {
            m.close_interval();
        }
        written
    }

    /// The interval lines of [`LatencySet::close_interval`].
    fn write_interval(&mut self, now_unix_s: f64) -> io::Result<()> {
        let Some(logs) = self.logs.as_mut() else {
            return Ok(());
        };
        if !now_unix_s.is_finite() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("now_unix_s {now_unix_s}: not finite"),
            ));
        }
        let start_s = (logs.interval_start_unix_s - logs.base_unix_s).max(0.0);
        let duration_s = (now_unix_s - logs.interval_start_unix_s).max(0.0);
        logs.interval_start_unix_s = now_unix_s.max(logs.interval_start_unix_s);
        let start = Duration::from_secs_f64(start_s);
        let duration = Duration::from_secs_f64(duration_s);
        let stems = file_stems_of(&self.metrics);
        let mut first_error = None;
        for ((m, stem), (_, out)) in self.metrics.iter().zip(&stems).zip(&mut logs.files) {
            let Some(h) = m.current_interval() else {
                continue;
            };
            let written = write_v2_interval(
                out,
                h,
                start,
                duration,
                log_tag(&m.name, stem),
                &mut logs.serializer,
                &mut logs.scratch,
            )
            .and_then(|()| out.flush());
            if let Err(e) = written {
                first_error.get_or_insert(e);
            }
        }
        first_error.map_or(Ok(()), Err)
    }

    /// Closes the last interval at `now_unix_s` ([`LatencySet::close_interval`]) and closes the
    /// interval logs. Does nothing when none are open.
    ///
    /// # Errors
    /// As [`LatencySet::close_interval`]; the files are closed even then.
    pub fn finish_interval_logs(&mut self, now_unix_s: f64) -> io::Result<()> {
        if self.logs.is_none() {
            return Ok(());
        }
        let closed = self.close_interval(now_unix_s);
        self.logs = None;
        closed
    }

    /// Whether interval logs are open ([`LatencySet::start_interval_logs`], not yet finished).
    pub fn interval_logs_open(&self) -> bool {
        self.logs.is_some()
    }

    /// The value at quantile `q` (0..=1, hdrhistogram's `value_at_quantile`) of metric `metric`
    /// over the interval closed last, ns. `None` if the index is out of range, intervals are
    /// off, or that interval recorded nothing.
    pub fn interval_value_at_quantile_ns(&self, metric: usize, q: f64) -> Option<u64> {
        let h = self.metrics.get(metric)?.last_interval()?;
        (!h.is_empty()).then(|| h.value_at_quantile(q))
    }

    /// The [`Summary`] of metric `metric` over the interval closed last (`None` as for
    /// [`LatencySet::interval_value_at_quantile_ns`]).
    pub fn interval_summary(&self, metric: usize) -> Option<Summary> {
        let h = self.metrics.get(metric)?.last_interval()?;
        (!h.is_empty()).then(|| Summary::of(h))
    }

    /// Index of the (first) metric called `name`; look it up once, then record through
    /// [`LatencySet::metric_mut`].
    pub fn index(&self, name: &str) -> Option<usize> {
        self.metrics.iter().position(|m| m.name == name)
    }

    /// The metric at index `i`.
    ///
    /// # Panics
    /// If `i` is out of range.
    pub fn metric_mut(&mut self, i: usize) -> &mut Metric {
        &mut self.metrics[i]
    }

    /// All metrics, in construction order.
    pub fn metrics(&self) -> &[Metric] {
        &self.metrics
    }

    /// The percentile table printed on exit.
    ///
    /// A header row with units, then one row per metric: name (left-aligned), count, p50, p90,
    /// p99, p99.9 and max, in microseconds with 1 decimal, right-aligned in 10 columns
    /// (e.g. `"      12.3"`). Columns are separated by at least one space.
    pub fn table(&self) -> String {
        let width = self
            .metrics
            .iter()
            .map(|m| m.name.chars().count())
            .chain(std::iter::once("metric".len()))
            .max()
            .unwrap_or(0);
        let mut out = format!(
            "{:<width$} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n",
            "metric", "count", "p50[us]", "p90[us]", "p99[us]", "p99.9[us]", "max[us]"
        );
        for m in &self.metrics {
            let s = m.summary();
            out.push_str(&format!(
                "{:<width$} {:>10} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n",
                m.name,
                s.count,
                ns_to_us(s.p50_ns),
                ns_to_us(s.p90_ns),
                ns_to_us(s.p99_ns),
                ns_to_us(s.p999_ns),
                ns_to_us(s.max_ns),
            ));
        }
        out
    }

    /// File stems of the metrics, in order: [`file_stem`] of the name, made unique within the set
    /// by appending `_<index>` where two names sanitise to the same stem.
    pub fn file_stems(&self) -> Vec<String> {
        file_stems_of(&self.metrics)
    }

    /// Writes per metric `<dir>/<file_stem>.hgrm` (see [`LatencySet::file_stems`]): the
    /// HdrHistogram percentile distribution in the format of the reference
    /// `outputPercentileDistribution` (5 ticks per half distance, values in microseconds),
    /// readable by the standard plotter. Creates `dir` if needed. Returns the paths written.
    pub fn write_hgrm(&self, dir: &Path) -> io::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir)?;
        let mut paths = Vec::with_capacity(self.metrics.len());
        for (m, stem) in self.metrics.iter().zip(self.file_stems()) {
            let path = dir.join(format!("{stem}.hgrm"));
            let text =
                percentile_distribution(&m.histogram, HGRM_TICKS_PER_HALF_DISTANCE, NS_PER_US);
            std::fs::write(&path, text)?;
            paths.push(path);
        }
        Ok(paths)
    }

    /// Keeps the first `capacity` raw values of every metric ([`Metric::keep_samples`]).
    pub fn keep_samples(&mut self, capacity: usize) {
        for m in &mut self.metrics {
            m.keep_samples(capacity);
        }
    }

    /// Writes per metric that keeps samples `<dir>/<file_stem>.samples`: one recorded value in
    /// ns per line, in recording order. Returns the paths written.
    pub fn write_samples(&self, dir: &Path) -> io::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir)?;
        let mut paths = Vec::new();
        for (m, stem) in self.metrics.iter().zip(self.file_stems()) {
            if m.samples.capacity() == 0 {
                continue;
            }
            let path = dir.join(format!("{stem}.samples"));
            let mut out = BufWriter::new(File::create(&path)?);
            for v in &m.samples {
                writeln!(out, "{v}")?;
            }
            out.flush()?;
            paths.push(path);
        }
        Ok(paths)
    }

    /// Writes every report file of the set into `dir`: the `.hgrm` distributions
    /// ([`Self::write_hgrm`]), the V2 interval logs ([`Self::write_v2_logs`]: one interval for
    /// the whole run; skipped when per-period logs were opened with
    /// [`Self::start_interval_logs`], which already hold every period) and, for metrics that keep
    /// them, the raw samples ([`Self::write_samples`]).
    pub fn write_files(&self, dir: &Path, start_unix_s: f64, duration_s: f64) -> io::Result<()> {
        self.write_hgrm(dir)?;
        if !self.interval_logs_used {
            self.write_v2_logs(dir, start_unix_s, duration_s)?;
        }
        self.write_samples(dir)?;
        Ok(())
    }

    /// Writes per metric `<dir>/<file_stem>.hlog` (see [`LatencySet::file_stems`]): an
    /// HdrHistogram interval log with a `#[StartTime: ...]` and a `#[BaseTime: ...]` header (both
    /// `start_unix_s`) and one interval, starting at 0 s after BaseTime and lasting `duration_s`,
    /// covering the whole run, tagged with the metric name (with the file stem instead if the name
    /// contains a character a tag cannot hold: `,`, space, CR, LF).
    ///
    /// Histograms are encoded as V2 + DEFLATE ("compressed V2", what the Java
    /// `HistogramLogWriter` writes and what its `HistogramLogReader`, `HistogramLogProcessor` and
    /// HistogramLogAnalyzer accept); the interval max column is in milliseconds, as Java's default.
    /// Creates `dir` if needed. Returns the paths written.
    ///
    /// # Errors
    /// `InvalidInput` if `start_unix_s` or `duration_s` is negative or not finite, and any I/O
    /// error.
    pub fn write_v2_logs(
        &self,
        dir: &Path,
        start_unix_s: f64,
        duration_s: f64,
    ) -> io::Result<Vec<PathBuf>> {
        let start = unix_duration("start_unix_s", start_unix_s)?;
        let duration = unix_duration("duration_s", duration_s)?;
        let start_time: SystemTime = UNIX_EPOCH + start;

        std::fs::create_dir_all(dir)?;
        let mut paths = Vec::with_capacity(self.metrics.len());
        let mut serializer = V2DeflateSerializer::new();
        let mut scratch = Vec::new();
        for (m, stem) in self.metrics.iter().zip(self.file_stems()) {
            let path = dir.join(format!("{stem}.hlog"));
            let mut out = BufWriter::new(File::create(&path)?);
            write_v2_header(&mut out, &m.name, start_time, &mut serializer)?;
            write_v2_interval(
                &mut out,
                &m.histogram,
                Duration::ZERO,
                duration,
                log_tag(&m.name, &stem),
                &mut serializer,
                &mut scratch,
            )?;
            out.flush()?;
            paths.push(path);
        }
        Ok(paths)
    }
}

/// [`LatencySet::file_stems`] of `metrics`.
fn file_stems_of(metrics: &[Metric]) -> Vec<String> {
    let mut used = HashSet::new();
    metrics
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut stem = file_stem(&m.name);
            while used.contains(&stem) {
                stem = format!("{stem}_{i}");
            }
            used.insert(stem.clone());
            stem
        })
        .collect()
}

/// The file stem of a metric name: every character outside `[A-Za-z0-9_-]` replaced by `_`
/// (`"metric"` for an empty name).
pub fn file_stem(name: &str) -> String {
    if name.is_empty() {
        return "metric".to_owned();
    }
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn ns_to_us(ns: u64) -> f64 {
    ns as f64 / NS_PER_US
}

/// The reference `outputPercentileDistribution` text (non-CSV), values divided by `scale`.
fn percentile_distribution(h: &Histogram<u64>, ticks_per_half_distance: u32, scale: f64) -> String {
    let mut out = format!(
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let mut total_count: u64 = 0;
    for v in h.iter_quantiles(ticks_per_half_distance) {
        total_count = total_count.saturating_add(v.count_since_last_iteration());
        let value = v.value_iterated_to() as f64 / scale;
        let percentile = v.quantile_iterated_to();
        #[allow(clippy::float_cmp)] // the reference compares against exactly 100 %
        let last = percentile == 1.0;
        if last {
            out.push_str(&format!(
                "{value:12.3} {percentile:2.12} {total_count:10}\n"
            ));
        } else {
            let inverse = 1.0 / (1.0 - percentile);
            out.push_str(&format!(
                "{value:12.3} {percentile:2.12} {total_count:10} {inverse:14.2}\n"
            ));
        }
    }
    out.push_str(&format!(
        "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]\n",
        h.mean() / scale,
        h.stdev() / scale
    ));
    out.push_str(&format!(
        "#[Max     = {:12.3}, Total count    = {:12}]\n",
        h.max() as f64 / scale,
        h.len()
    ));
    out.push_str(&format!(
        "#[Buckets = {:12}, SubBuckets     = {:12}]\n",
        h.buckets(),
        sub_bucket_count(h.sigfig())
    ));
    out
}

/// The reference's `subBucketCount`: `2^ceil(log2(2 * 10^sigfig))`, at least 2.
fn sub_bucket_count(sigfig: u8) -> u64 {
    (2 * 10_u64.pow(u32::from(sigfig)))
        .next_power_of_two()
        .max(2)
}

/// A `.hgrm` file read back by [`read_hgrm`].
#[derive(Debug, Clone, PartialEq)]
pub struct Hgrm {
    /// The percentile rows: (value in µs, percentile in 0..=1, total count up to the value).
    pub rows: Vec<(f64, f64, u64)>,
    /// The footer's mean, in µs.
    pub mean_us: f64,
    /// The footer's max, in µs.
    pub max_us: f64,
    /// The footer's total count.
    pub total_count: u64,
}

fn invalid_data(path: &Path, line: usize, msg: impl std::fmt::Display) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidData,
        format!("{}: line {line}: {msg}", path.display()),
    )
}

/// Reads back a `.hgrm` percentile distribution (as written by [`LatencySet::write_hgrm`] or any
/// reference implementation's non-CSV output).
///
/// # Errors
/// I/O errors, and `InvalidData` naming the line number for malformed content: a missing header,
/// a row that does not have 3 or 4 numeric fields or whose percentile is outside 0..=1, a
/// malformed footer line, or a missing `Mean`, `Max` or `Total count` footer.
pub fn read_hgrm(path: &Path) -> io::Result<Hgrm> {
    let text = std::fs::read_to_string(path)?;
    let mut rows = Vec::new();
    let mut header_seen = false;
    let mut mean_us = None;
    let mut max_us = None;
    let mut total_count = None;
    let mut last_line = 0;
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        last_line = n;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if !header_seen {
            if line.split_whitespace().next() != Some("Value") {
                return Err(invalid_data(
                    path,
                    n,
                    "expected the `Value Percentile ...` header",
                ));
            }
            header_seen = true;
            continue;
        }
        if let Some(footer) = line.strip_prefix("#[") {
            let footer = footer
                .strip_suffix(']')
                .ok_or_else(|| invalid_data(path, n, "footer line does not end with `]`"))?;
            for field in footer.split(',') {
                let (key, value) = field
                    .split_once('=')
                    .ok_or_else(|| invalid_data(path, n, format!("footer field `{field}`")))?;
                let (key, value) = (key.trim(), value.trim());
                let bad = || invalid_data(path, n, format!("footer {key} value `{value}`"));
                match key {
                    "Mean" => mean_us = Some(value.parse::<f64>().map_err(|_| bad())?),
                    "Max" => max_us = Some(value.parse::<f64>().map_err(|_| bad())?),
                    "Total count" => total_count = Some(value.parse::<u64>().map_err(|_| bad())?),
                    _ => {}
                }
            }
            continue;
        }
        if line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if !(3..=4).contains(&fields.len()) {
            return Err(invalid_data(
                path,
                n,
                format!("expected 3 or 4 fields, found {}", fields.len()),
            ));
        }
        let value: f64 = fields[0]
            .parse()
            .map_err(|_| invalid_data(path, n, format!("value `{}`", fields[0])))?;
        let percentile: f64 = fields[1]
            .parse()
            .map_err(|_| invalid_data(path, n, format!("percentile `{}`", fields[1])))?;
        let count: u64 = fields[2]
            .parse()
            .map_err(|_| invalid_data(path, n, format!("total count `{}`", fields[2])))?;
        if let Some(inv) = fields.get(3) {
            inv.parse::<f64>()
                .map_err(|_| invalid_data(path, n, format!("1/(1-percentile) `{inv}`")))?;
        }
        if !value.is_finite() || !(0.0..=1.0).contains(&percentile) {
            return Err(invalid_data(path, n, "value or percentile out of range"));
        }
        rows.push((value, percentile, count));
    }
    let end = last_line + 1;
    if !header_seen {
        return Err(invalid_data(path, end, "no header (empty file)"));
    }
    Ok(Hgrm {
        rows,
        mean_us: mean_us.ok_or_else(|| invalid_data(path, end, "missing `#[Mean` footer"))?,
        max_us: max_us.ok_or_else(|| invalid_data(path, end, "missing `#[Max` footer"))?,
        total_count: total_count
            .ok_or_else(|| invalid_data(path, end, "missing `Total count` footer"))?,
    })
}

/// Reads back an HdrHistogram interval log: every interval histogram in it, with its tag, in file
/// order. Both V2 and V2 + DEFLATE encodings are accepted.
///
/// # Errors
/// I/O errors, and `InvalidData` naming the line number for a line that is neither a comment,
/// the legend nor an interval, or an interval whose histogram does not decode.
pub fn read_v2_log(path: &Path) -> io::Result<Vec<(Option<String>, Histogram<u64>)>> {
    let bytes = std::fs::read(path)?;
    let line_of = |offset: usize| {
        bytes[..offset.min(bytes.len())]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1
    };
    let mut deserializer = Deserializer::new();
    let mut out = Vec::new();
    for entry in IntervalLogIterator::new(&bytes) {
        let entry = entry.map_err(|e| {
            let hdrhistogram::serialization::interval_log::LogIteratorError::ParseError { offset } =
                e;
            invalid_data(
                path,
                line_of(offset),
                "not a comment, legend or interval line",
            )
        })?;
        let LogEntry::Interval(interval) = entry else {
            continue;
        };
        let encoded = interval.encoded_histogram();
        let offset = encoded.as_ptr() as usize - bytes.as_ptr() as usize;
        let line = line_of(offset);
        let raw = base64_decode(encoded.as_bytes())
            .ok_or_else(|| invalid_data(path, line, "histogram is not valid base64"))?;
        let histogram: Histogram<u64> = deserializer
            .deserialize(&mut raw.as_slice())
            .map_err(|e| invalid_data(path, line, format!("histogram does not decode: {e}")))?;
        out.push((interval.tag().map(|t| t.as_str().to_owned()), histogram));
    }
    Ok(out)
}

/// Reads back an HdrHistogram interval log as one histogram: the sum of all its intervals (a
/// per-period log of [`LatencySet::start_interval_logs`] summed is the whole run, as one interval
/// of [`LatencySet::write_v2_logs`]), with the tag of the first interval.
///
/// # Errors
/// As [`read_v2_log`], and `InvalidData` if the log holds no interval.
pub fn read_v2_log_total(path: &Path) -> io::Result<(Option<String>, Histogram<u64>)> {
    let mut intervals = read_v2_log(path)?.into_iter();
    let Some((tag, mut total)) = intervals.next() else {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            format!("{}: no interval", path.display()),
        ));
    };
    // Sums never fail on range: the total grows to hold what a foreign log recorded.
    total.auto(true);
    for (_, h) in intervals {
        total.add(&h).map_err(|e| {
            io::Error::new(
                io::ErrorKind::InvalidData,
                format!("{}: intervals do not add up: {e:?}", path.display()),
            )
        })?;
    }
    Ok((tag, total))
}

/// Standard-alphabet base64 with optional `=` padding (the interval log encoding).
fn base64_decode(input: &[u8]) -> Option<Vec<u8>> {
    fn sextet(c: u8) -> Option<u32> {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        };
        Some(u32::from(v))
    }
    let padding = input.iter().rev().take_while(|&&c| c == b'=').count();
    if padding > 2 || (padding > 0 && !input.len().is_multiple_of(4)) {
        return None;
    }
    let data = &input[..input.len() - padding];
    if data.len() % 4 == 1 {
        return None;
    }
    let mut out = Vec::with_capacity(data.len() / 4 * 3 + 2);
    for chunk in data.chunks(4) {
        let mut acc = 0_u32;
        for &c in chunk {
            acc = (acc << 6) | sextet(c)?;
        }
        acc <<= 6 * (4 - chunk.len() as u32);
        let bytes = acc.to_be_bytes();
        out.extend_from_slice(&bytes[1..chunk.len()]);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1..=10_000 µs, one value each.
    fn uniform() -> Metric {
        let mut m = Metric::new("uniform");
        for us in 1..=10_000_i64 {
            m.record(us * 1_000);
        }
        m
    }

    #[test]
    fn uniform_percentiles_within_three_digits() {
        let s = uniform().summary();
        assert_eq!(s.count, 10_000);
        let close = |got: u64, want: u64| got.abs_diff(want) as f64 <= want as f64 * 1e-3;
        assert!(close(s.p50_ns, 5_000_000), "{s:?}");
        assert!(close(s.p90_ns, 9_000_000), "{s:?}");
        assert!(close(s.p99_ns, 9_900_000), "{s:?}");
        assert!(close(s.max_ns, 10_000_000), "{s:?}");
        assert!((s.mean_ns - 5_000_500.0).abs() < 5_000.0, "{s:?}");
        // Exact values by hand: above 2^22 ns the bucket width is 4096 ns, above 2^23 ns 8192 ns,
        // and `value_at_quantile` reports the top of the bucket holding the ceil(q·N)-th value.
        assert_eq!(s.p50_ns, 1220 * 4096 + 4095); // 5_000_000 ∈ [1220·4096, 1221·4096)
        assert_eq!(s.p90_ns, 1098 * 8192 + 8191); // 9_000_000
        assert_eq!(s.p99_ns, 1208 * 8192 + 8191); // 9_900_000
        assert_eq!(s.max_ns, 1220 * 8192 + 8191); // 10_000_000
    }

    #[test]
    fn kept_samples_are_the_recorded_values_up_to_the_capacity() {
        let mut m = Metric::new("kept");
        m.keep_samples(3);
        for v in [5, -2, 7, 9] {
            m.record(v);
        }
        assert_eq!(
            m.samples(),
            &[5, 0, 7],
            "clamped like the histogram, in order"
        );
        assert_eq!(m.samples_dropped(), 1);
        assert_eq!(
            m.histogram().len(),
            4,
            "the histogram still has every value"
        );
        let mut set = LatencySet::new(&["a b", "c"]);
        set.keep_samples(4);
        set.metric_mut(0).record(12);
        set.metric_mut(0).record(3);
        let dir = std::env::temp_dir().join(format!("rf-samples-{}", std::process::id()));
        let paths = set.write_samples(&dir).expect("write");
        assert_eq!(paths.len(), 2);
        assert_eq!(
            std::fs::read_to_string(dir.join("a_b.samples")).expect("read"),
            "12\n3\n"
        );
        assert_eq!(
            std::fs::read_to_string(dir.join("c.samples")).expect("read"),
            ""
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn negative_values_are_clamped_and_counted() {
        let mut m = Metric::new("skew");
        m.record(-5);
        m.record(i64::MIN);
        m.record(0);
        m.record(7);
        assert_eq!(m.clamped_negative(), 2);
        assert_eq!(m.saturated(), 0);
        assert_eq!(m.histogram().len(), 4);
        assert_eq!(m.histogram().count_at(0), 3);
        assert_eq!(m.summary().max_ns, 7);
    }

    #[test]
    fn values_above_600_s_are_saturated_and_counted() {
        let mut m = Metric::new("stall");
        m.record(600_000_000_000);
        m.record(600_000_000_001);
        m.record(i64::MAX);
        assert_eq!(m.saturated(), 2);
        assert_eq!(m.clamped_negative(), 0);
        let h = m.histogram();
        assert_eq!(h.len(), 3);
        assert_eq!(h.count_at(HIGHEST_NS), 3);
        assert_eq!(h.max(), h.highest_equivalent(HIGHEST_NS));
        assert!(!h.is_auto_resize());
        assert_eq!(h.high(), HIGHEST_NS);
    }

    #[test]
    fn empty_metric_summary_is_zero() {
        let s = Metric::new("empty").summary();
        assert_eq!(
            s,
            Summary {
                count: 0,
                p50_ns: 0,
                p90_ns: 0,
                p99_ns: 0,
                p999_ns: 0,
                p9999_ns: 0,
                max_ns: 0,
                mean_ns: 0.0,
            }
        );
    }

    #[test]
    fn set_index_and_metric_mut() {
        let mut set = LatencySet::new(&["update_loop", "transport/radar-1", "e2e"]);
        assert_eq!(set.index("transport/radar-1"), Some(1));
        assert_eq!(set.index("nope"), None);
        set.metric_mut(2).record(1_000);
        assert_eq!(set.metrics()[2].name(), "e2e");
        assert_eq!(set.metrics()[2].summary().count, 1);
        assert_eq!(set.metrics()[0].summary().count, 0);
    }

    #[test]
    fn table_has_one_row_per_metric_with_count_and_p50() {
        let mut set = LatencySet::new(&["update_loop", "transport radar-1"]);
        for us in 1..=100_i64 {
            set.metric_mut(0).record(us * 1_000);
        }
        set.metric_mut(1).record(12_300);
        set.metric_mut(1).record(12_300);
        let table = set.table();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3, "{table}");
        assert!(lines[0].starts_with("metric"), "{table}");
        assert!(
            lines[0].contains("p50[us]") && lines[0].contains("max[us]"),
            "{table}"
        );
        for (line, m) in lines[1..].iter().zip(set.metrics()) {
            assert!(line.starts_with(m.name()), "{table}");
            // The six numeric columns are the last ones (names may contain spaces).
            let cols: Vec<&str> = line.split_whitespace().rev().take(6).collect();
            let s = m.summary();
            assert_eq!(cols[5], s.count.to_string(), "{table}");
            assert_eq!(
                cols[4],
                format!("{:.1}", s.p50_ns as f64 / 1000.0),
                "{table}"
            );
        }
        // p50 of 1..=100 µs: the 50th value, 50_000 ns, lies in the 32-ns-wide bucket
        // [49_984, 50_015]; 12_300 ns in the 8-ns-wide bucket [12_296, 12_303].
        assert!(lines[1].contains("      50.0 "), "{table}");
        assert!(lines[2].contains("      12.3 "), "{table}");
    }

    #[test]
    fn file_stems_are_sanitised_and_unique() {
        assert_eq!(file_stem("update_loop"), "update_loop");
        assert_eq!(file_stem("transport radar/1.x"), "transport_radar_1_x");
        assert_eq!(file_stem("Ok-9_z"), "Ok-9_z");
        assert_eq!(file_stem("wait µs"), "wait__s");
        assert_eq!(file_stem(""), "metric");
        let set = LatencySet::new(&["a b", "a_b", "a.b", "c"]);
        assert_eq!(set.file_stems(), ["a_b", "a_b_1", "a_b_2", "c"]);
    }

    #[test]
    fn hgrm_text_follows_the_reference_layout() {
        let mut m = Metric::new("x");
        for v in [1_000_i64, 2_000, 3_000] {
            m.record(v);
        }
        let text = percentile_distribution(m.histogram(), 5, 1000.0);
        // By hand: 1000 and 2000 ns sit in 1-ns buckets, 3000 ns in the 2-ns bucket
        // [3000, 3001] (printed as its top). Iteration levels step by 0.1 up to 0.5, then by 0.05;
        // a level is printed at the first value whose cumulative fraction (1/3, 2/3, 1) reaches
        // it; once the last value is reached the iteration jumps to 1.0, whose row has no
        // 1/(1-p) column. Mean and deviation use bucket medians: 1000, 2000, 3001.
        let expected = [
            "       Value     Percentile TotalCount 1/(1-Percentile)",
            "",
            "       1.000 0.000000000000          1           1.00",
            "       1.000 0.100000000000          1           1.11",
            "       1.000 0.200000000000          1           1.25",
            "       1.000 0.300000000000          1           1.43",
            "       2.000 0.400000000000          2           1.67",
            "       2.000 0.500000000000          2           2.00",
            "       2.000 0.550000000000          2           2.22",
            "       2.000 0.600000000000          2           2.50",
            "       2.000 0.650000000000          2           2.86",
            "       3.001 0.700000000000          3           3.33",
            "       3.001 1.000000000000          3",
            "#[Mean    =        2.000, StdDeviation   =        0.817]",
            "#[Max     =        3.001, Total count    =            3]",
        ];
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[..lines.len() - 1], expected, "{text}");
        // The reference's bucketCount for 600 s at 1 ns: 1 + the doublings of 2048 needed to
        // exceed 6e11 (2048 · 2^29 ≈ 1.1e12), i.e. 30; subBucketCount 2^ceil(log2 2000) = 2048.
        assert_eq!(
            lines[lines.len() - 1],
            "#[Buckets =           30, SubBuckets     =         2048]"
        );
        assert!(text.ends_with("]\n"));
    }

    #[test]
    fn base64_round_trip_lengths() {
        assert_eq!(base64_decode(b"").as_deref(), Some(&b""[..]));
        assert_eq!(base64_decode(b"TWFu").as_deref(), Some(&b"Man"[..]));
        assert_eq!(base64_decode(b"TWE=").as_deref(), Some(&b"Ma"[..]));
        assert_eq!(base64_decode(b"TQ==").as_deref(), Some(&b"M"[..]));
        assert_eq!(base64_decode(b"TQ").as_deref(), Some(&b"M"[..]));
        assert_eq!(base64_decode(b"T"), None);
        assert_eq!(base64_decode(b"TQ=="[..3].as_ref()), None);
        assert_eq!(base64_decode(b"T!=="), None);
    }
}
