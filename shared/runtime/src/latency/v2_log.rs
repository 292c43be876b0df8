//! HdrHistogram V2 interval logs (`.hlog`, V2 + DEFLATE, as the Java `HistogramLogWriter`
//! writes them): one interval per run written at exit ([`LatencySet::write_v2_logs`]), or one
//! interval per period appended and flushed as the run goes
//! ([`LatencySet::start_interval_logs`], [`LatencySet::close_interval`],
//! [`LatencySet::finish_interval_logs`]); and the readers ([`read_v2_log`],
//! [`read_v2_log_total`]). The hdrhistogram crate writes the lines; the histograms are read
//! back with the `base64` crate's standard alphabet.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use base64::Engine as _;
use base64::engine::{GeneralPurpose, GeneralPurposeConfig};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, IntervalLogWriterError, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializeError, V2DeflateSerializer};

use super::recorder::{IntervalLogs, file_stems_of};
use super::{LatencySet, NS_PER_MS, invalid_data};

/// Standard-alphabet base64 with the `=` padding canonical when present (what the writers
/// produce) and optional (what the reference readers accept); trailing bits are not checked.
const fn histogram_base64(padding: base64::engine::DecodePaddingMode) -> GeneralPurpose {
    GeneralPurpose::new(
        &base64::alphabet::STANDARD,
        GeneralPurposeConfig::new()
            .with_decode_padding_mode(padding)
            .with_decode_allow_trailing_bits(true),
    )
}

/// Decodes an interval's histogram ([`histogram_base64`]).
fn decode_histogram_base64(encoded: &[u8]) -> Result<Vec<u8>, base64::DecodeError> {
    use base64::engine::DecodePaddingMode::{RequireCanonical, RequireNone};
    const PADDED: GeneralPurpose = histogram_base64(RequireCanonical);
    const UNPADDED: GeneralPurpose = histogram_base64(RequireNone);
    if encoded.ends_with(b"=") {
        PADDED.decode(encoded)
    } else {
        UNPADDED.decode(encoded)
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

    /// The interval lines of [`LatencySet::close_interval`].
    pub(super) fn write_interval(&mut self, now_unix_s: f64) -> io::Result<()> {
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
        let raw = decode_histogram_base64(encoded.as_bytes())
            .map_err(|e| invalid_data(path, line, format!("histogram is not valid base64: {e}")))?;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_base64_accepts_padded_and_unpadded_standard_alphabet() {
        let decode = |s: &str| decode_histogram_base64(s.as_bytes()).ok();
        assert_eq!(decode("").as_deref(), Some(&b""[..]));
        assert_eq!(decode("TWFu").as_deref(), Some(&b"Man"[..]));
        assert_eq!(decode("TWE=").as_deref(), Some(&b"Ma"[..]));
        assert_eq!(decode("TQ==").as_deref(), Some(&b"M"[..]));
        assert_eq!(decode("TQ").as_deref(), Some(&b"M"[..]));
        assert_eq!(decode("T"), None);
        assert_eq!(decode("TQ="), None);
        assert_eq!(decode("T!=="), None);
        assert_eq!(
            decode("TR==").as_deref(),
            Some(&b"M"[..]),
            "trailing bits ignored"
        );
        // What the writer produces decodes to the same bytes.
        let raw: Vec<u8> = (0..=255).collect();
        let encoded = base64::engine::general_purpose::STANDARD.encode(&raw);
        assert_eq!(decode(&encoded), Some(raw));
    }
}
