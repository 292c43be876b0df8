//! The recording side of the latency metrics: [`Metric`] (one preallocated histogram, its
//! per-interval histograms and kept samples, recording without allocating), its [`Summary`],
//! and [`LatencySet`], the fixed set of metrics of a process with its file stems, its kept
//! samples file and [`LatencySet::write_files`], which writes every report.

use std::collections::HashSet;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;

use super::{HIGHEST_NS, LOWEST_NS, SIGFIG};

/// One named latency metric.
///
/// Holds a preallocated `Histogram<u64>` with bounds [`LOWEST_NS`] ..= [`HIGHEST_NS`] and
/// [`SIGFIG`] significant digits, auto-resize off, plus counters of the values that had to be
/// clamped (negative) or saturated (above [`HIGHEST_NS`]).
#[derive(Debug, Clone)]
pub struct Metric {
    pub(super) name: String,
    pub(super) histogram: Histogram<u64>,
    clamped_negative: u64,
    saturated: u64,
    /// Raw values as recorded (after clamping), when kept ([`Metric::keep_samples`]).
    pub(super) samples: Vec<u64>,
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
    pub(super) metrics: Vec<Metric>,
    /// The per-period V2 logs, once [`LatencySet::start_interval_logs`] opened them.
    pub(super) logs: Option<IntervalLogs>,
    /// Whether per-period V2 logs were ever opened (then [`LatencySet::write_files`] leaves the
    /// `.hlog` files alone).
    pub(super) interval_logs_used: bool,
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

    /// File stems of the metrics, in order: [`file_stem`] of the name, made unique within the set
    /// by appending `_<index>` where two names sanitise to the same stem.
    pub fn file_stems(&self) -> Vec<String> {
        file_stems_of(&self.metrics)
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
}

/// The open per-period V2 interval logs of a [`LatencySet`], one per metric (written by
/// [`super::v2_log`]).
pub(super) struct IntervalLogs {
    /// Path and writer per metric, in metric order.
    pub(super) files: Vec<(PathBuf, BufWriter<File>)>,
    /// The logs' `StartTime`/`BaseTime`, Unix seconds.
    pub(super) base_unix_s: f64,
    /// When the current interval started, Unix seconds.
    pub(super) interval_start_unix_s: f64,
    pub(super) serializer: V2DeflateSerializer,
    /// One interval line as the hdrhistogram writer formats it (reused).
    pub(super) scratch: Vec<u8>,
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

/// [`LatencySet::file_stems`] of `metrics`.
pub(super) fn file_stems_of(metrics: &[Metric]) -> Vec<String> {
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
    fn file_stems_are_sanitised_and_unique() {
        assert_eq!(file_stem("update_loop"), "update_loop");
        assert_eq!(file_stem("transport radar/1.x"), "transport_radar_1_x");
        assert_eq!(file_stem("Ok-9_z"), "Ok-9_z");
        assert_eq!(file_stem("wait µs"), "wait__s");
        assert_eq!(file_stem(""), "metric");
        let set = LatencySet::new(&["a b", "a_b", "a.b", "c"]);
        assert_eq!(set.file_stems(), ["a_b", "a_b_1", "a_b_2", "c"]);
    }
}
