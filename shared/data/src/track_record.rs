//! The tracker's CSV track log, typed: one [`TrackRecord`] per output track and step. This
//! module owns the log's column list ([`TRACK_LOG_HEADER`], the one place it is spelled), the
//! writer the tracker node uses ([`TrackRecord::write_line`]) and the reader the experiments use
//! ([`records`], [`read_track_log`]).
//!
//! The state columns are the CTRV mean `[px, py, v, ψ, ψ̇]` and the position block of its
//! covariance (paper, Methods, "Motion Model"); each value is written in Rust's shortest
//! round-trip decimal form, so reading a line back gives the same bits.
//!
//! The reader never panics: every problem is a [`TrackRecordError`] naming the 1-based line and,
//! for a bad value, the column.

use std::fmt;

use roadfuse_fusion::Track;
use roadfuse_fusion::motion::{PX, PY, V, YAW, YAW_RATE};
use roadfuse_wire::TrackStatus;

/// The header line of the track log (without the line terminator): the columns of
/// [`TrackRecord`], in order.
pub const TRACK_LOG_HEADER: &str = "step,stamp_ns,id,x_m,y_m,v_mps,yaw_rad,yaw_rate_radps,status,hits,misses,p_xx_m2,p_xy_m2,p_yy_m2";

/// Number of columns of a track-log line.
const COLUMNS: usize = 14;

/// At most this many characters of a bad value or header are quoted in an error.
const QUOTE_CHARS: usize = 80;

/// One track at one step, as the tracker node logs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackRecord {
    /// Scheduler step index `k`.
    pub step: u64,
    /// Step stamp `t_k`, ns (common time base).
    pub stamp_ns: i64,
    /// Track id.
    pub id: u64,
    /// Position east, m.
    pub x_m: f64,
    /// Position north, m.
    pub y_m: f64,
    /// Speed, m/s.
    pub v_mps: f64,
    /// Yaw (ENU, counter-clockwise from east), rad.
    pub yaw_rad: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Lifecycle state (`confirmed` or `tentative`).
    pub status: TrackStatus,
    /// Steps with an associated detection.
    pub hits: u32,
    /// Consecutive steps without one.
    pub misses: u32,
    /// Position covariance, east-east, m².
    pub p_xx_m2: f64,
    /// Position covariance, east-north, m².
    pub p_xy_m2: f64,
    /// Position covariance, north-north, m².
    pub p_yy_m2: f64,
}

impl TrackRecord {
    /// The row of `track` at step `step` stamped `stamp_ns`.
    pub fn of_track(step: u64, stamp_ns: i64, track: &Track) -> Self {
        let (x, p) = (&track.estimate.x, &track.estimate.p);
        Self {
            step,
            stamp_ns,
            id: track.id,
            x_m: x[PX],
            y_m: x[PY],
            v_mps: x[V],
            yaw_rad: x[YAW],
            yaw_rate_radps: x[YAW_RATE],
            status: track.status,
            hits: track.hits,
            misses: track.misses,
            p_xx_m2: p[(PX, PX)],
            p_xy_m2: p[(PX, PY)],
            p_yy_m2: p[(PY, PY)],
        }
    }

    /// Appends this row and a `\n` to `out`, in the order of [`TRACK_LOG_HEADER`]. Allocates
    /// nothing itself (a `String` with room for the line does not grow).
    ///
    /// # Errors
    /// Only what `out` returns (writing into a `String` cannot fail).
    pub fn write_line<W: fmt::Write>(&self, out: &mut W) -> fmt::Result {
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.step,
            self.stamp_ns,
            self.id,
            self.x_m,
            self.y_m,
            self.v_mps,
            self.yaw_rad,
            self.yaw_rate_radps,
            status_word(self.status),
            self.hits,
            self.misses,
            self.p_xx_m2,
            self.p_xy_m2,
            self.p_yy_m2
        )
    }
}

/// The `status` column's word for `status`.
pub fn status_word(status: TrackStatus) -> &'static str {
    match status {
        TrackStatus::Confirmed => "confirmed",
        TrackStatus::Tentative => "tentative",
    }
}

/// Why a track log could not be read. Lines are 1-based; the header is line 1.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TrackRecordError {
    /// The first line is not [`TRACK_LOG_HEADER`] (or the log is empty).
    #[error("track log line 1: expected the header {TRACK_LOG_HEADER:?}, found {found:?}")]
    Header {
        /// The first line (at most 80 characters of it, lossily decoded).
        found: String,
    },
    /// A line is not UTF-8.
    #[error("track log line {line}: not UTF-8")]
    NotUtf8 {
        /// The line.
        line: u64,
    },
    /// A line has too few or too many fields.
    #[error("track log line {line}: {found} fields, expected {COLUMNS}")]
    FieldCount {
        /// The line.
        line: u64,
        /// How many comma-separated fields it has.
        found: usize,
    },
    /// A field does not hold a value of its column's type.
    #[error("track log line {line}: field `{field}`: {value:?} is not {expected}")]
    Field {
        /// The line.
        line: u64,
        /// The column (a name of [`TRACK_LOG_HEADER`]).
        field: &'static str,
        /// The field's text (at most 80 characters of it).
        value: String,
        /// What the column holds, e.g. "an integer".
        expected: &'static str,
    },
}

/// The rows of a whole track log (header first), in order; the first problem ends the read.
///
/// # Errors
/// The first [`TrackRecordError`].
pub fn read_track_log(log: &[u8]) -> Result<Vec<TrackRecord>, TrackRecordError> {
    records(log).collect()
}

/// The rows of a track log (header first) one at a time, without collecting them. After the
/// first error the iterator ends.
pub fn records(log: &[u8]) -> Records<'_> {
    Records {
        rest: Some(log),
        line: 0,
        done: false,
    }
}

/// Iterator over the rows of a track log; see [`records`].
#[derive(Debug, Clone)]
pub struct Records<'a> {
    /// What follows the last line taken (`None` once the input is used up).
    rest: Option<&'a [u8]>,
    /// 1-based number of the last line taken.
    line: u64,
    done: bool,
}

impl Iterator for Records<'_> {
    type Item = Result<TrackRecord, TrackRecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let result = self.advance();
        if !matches!(result, Some(Ok(_))) {
            self.done = true;
        }
        result
    }
}

impl<'a> Records<'a> {
    /// The next line without its terminator; the empty text after the last `\n` is no line,
    /// a last line without one (torn) is.
    fn next_line(&mut self) -> Option<&'a [u8]> {
        let rest = self.rest?;
        self.line += 1;
        match rest.iter().position(|&b| b == b'\n') {
            Some(i) => {
                self.rest = Some(&rest[i + 1..]);
                Some(strip_cr(&rest[..i]))
            }
            None => {
                self.rest = None;
                (!rest.is_empty()).then_some(strip_cr(rest))
            }
        }
    }

    fn advance(&mut self) -> Option<Result<TrackRecord, TrackRecordError>> {
        if self.line == 0 {
            let first = self.next_line().unwrap_or_default();
            if first != TRACK_LOG_HEADER.as_bytes() {
                return Some(Err(TrackRecordError::Header {
                    found: quote(&String::from_utf8_lossy(first)),
                }));
            }
        }
        let raw = self.next_line()?;
        Some(parse_line(raw, self.line))
    }
}

/// A line without its `\r` (a log that went through a CRLF tool).
fn strip_cr(line: &[u8]) -> &[u8] {
    line.strip_suffix(b"\r").unwrap_or(line)
}

/// At most [`QUOTE_CHARS`] characters of `s`.
fn quote(s: &str) -> String {
    s.chars().take(QUOTE_CHARS).collect()
}

/// One data line, numbered `line`.
fn parse_line(raw: &[u8], line: u64) -> Result<TrackRecord, TrackRecordError> {
    let text = std::str::from_utf8(raw).map_err(|_| TrackRecordError::NotUtf8 { line })?;
    let found = text.split(',').count();
    if found != COLUMNS {
        return Err(TrackRecordError::FieldCount { line, found });
    }
    let mut fields = Fields {
        values: text.split(','),
        names: TRACK_LOG_HEADER.split(','),
        line,
    };
    Ok(TrackRecord {
        step: fields.parse("an unsigned integer")?,
        stamp_ns: fields.parse("an integer")?,
        id: fields.parse("an unsigned integer")?,
        x_m: fields.parse("a number")?,
        y_m: fields.parse("a number")?,
        v_mps: fields.parse("a number")?,
        yaw_rad: fields.parse("a number")?,
        yaw_rate_radps: fields.parse("a number")?,
        status: fields.status()?,
        hits: fields.parse("an unsigned 32-bit integer")?,
        misses: fields.parse("an unsigned 32-bit integer")?,
        p_xx_m2: fields.parse("a number")?,
        p_xy_m2: fields.parse("a number")?,
        p_yy_m2: fields.parse("a number")?,
    })
}

/// The fields of one line, each taken with its column name.
struct Fields<'a> {
    values: std::str::Split<'a, char>,
    names: std::str::Split<'static, char>,
    line: u64,
}

impl<'a> Fields<'a> {
    /// The next field and its column name (the count was checked, so both exist; an empty
    /// value stands in otherwise and fails to parse).
    fn next(&mut self) -> (&'static str, &'a str) {
        (
            self.names.next().unwrap_or(""),
            self.values.next().unwrap_or(""),
        )
    }

    fn bad(&self, field: &'static str, value: &str, expected: &'static str) -> TrackRecordError {
        TrackRecordError::Field {
            line: self.line,
            field,
            value: quote(value),
            expected,
        }
    }

    fn parse<T: std::str::FromStr>(
        &mut self,
        expected: &'static str,
    ) -> Result<T, TrackRecordError> {
        let (field, value) = self.next();
        value.parse().map_err(|_| self.bad(field, value, expected))
    }

    fn status(&mut self) -> Result<TrackStatus, TrackRecordError> {
        let (field, value) = self.next();
        match value {
            "confirmed" => Ok(TrackStatus::Confirmed),
            "tentative" => Ok(TrackStatus::Tentative),
            _ => Err(self.bad(field, value, "`confirmed` or `tentative`")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> TrackRecord {
        TrackRecord {
            step: 3,
            stamp_ns: -250_000_000,
            id: 17,
            x_m: 12.5,
            y_m: -0.1,
            v_mps: 1.0,
            yaw_rad: 1e-7,
            yaw_rate_radps: -0.0,
            status: TrackStatus::Confirmed,
            hits: 4,
            misses: 0,
            p_xx_m2: 1e21,
            p_xy_m2: f64::NAN,
            p_yy_m2: f64::INFINITY,
        }
    }

    const LINE: &str =
        "3,-250000000,17,12.5,-0.1,1,0.0000001,-0,confirmed,4,0,1000000000000000000000,NaN,inf\n";

    fn log(lines: &[&str]) -> Vec<u8> {
        let mut s = format!("{TRACK_LOG_HEADER}\n");
        for l in lines {
            s.push_str(l);
        }
        s.into_bytes()
    }

    #[test]
    fn the_line_is_the_header_s_columns_in_display_form() {
        let mut out = String::new();
        record().write_line(&mut out).expect("write");
        assert_eq!(out, LINE);
        assert_eq!(
            LINE.trim_end().split(',').count(),
            TRACK_LOG_HEADER.split(',').count()
        );
        assert_eq!(TRACK_LOG_HEADER.split(',').count(), COLUMNS);
        let tentative = TrackRecord {
            status: TrackStatus::Tentative,
            ..record()
        };
        out.clear();
        tentative.write_line(&mut out).expect("write");
        assert!(out.contains(",tentative,"));
    }

    #[test]
    fn a_written_log_reads_back_bit_for_bit() {
        let mut text = format!("{TRACK_LOG_HEADER}\n");
        let second = TrackRecord {
            step: 4,
            status: TrackStatus::Tentative,
            ..record()
        };
        record().write_line(&mut text).expect("write");
        second.write_line(&mut text).expect("write");
        let rows = read_track_log(text.as_bytes()).expect("read");
        assert_eq!(rows.len(), 2);
        // Display is the shortest form that reads back to the same value, so writing the rows
        // read gives the same text exactly when every value came back bit for bit.
        let mut again = format!("{TRACK_LOG_HEADER}\n");
        for r in &rows {
            r.write_line(&mut again).expect("write");
        }
        assert_eq!(again, text);
        assert!(rows[0].p_xy_m2.is_nan() && rows[0].yaw_rate_radps.is_sign_negative());
        assert_eq!(
            (rows[0].step, rows[0].stamp_ns, rows[0].id),
            (3, -250_000_000, 17)
        );
        assert_eq!((rows[0].hits, rows[0].misses), (4, 0));
        assert_eq!(rows[0].status, TrackStatus::Confirmed);
        assert_eq!((rows[1].step, rows[1].status), (4, TrackStatus::Tentative));
        // A header-only log (a run without output) has no rows; CRLF line ends are accepted.
        assert_eq!(read_track_log(&log(&[])), Ok(Vec::new()));
        let crlf = text.replace('\n', "\r\n");
        assert_eq!(read_track_log(crlf.as_bytes()).map(|r| r.len()), Ok(2));
    }

    #[test]
    fn the_header_must_be_the_track_log_s() {
        for bad in [&b""[..], b"\n", b"step,stamp_ns,id\n1,2,3\n", b"\xff\xfe\n"] {
            assert!(
                matches!(read_track_log(bad), Err(TrackRecordError::Header { .. })),
                "{bad:?}"
            );
        }
        let long = "h".repeat(10_000);
        let Err(TrackRecordError::Header { found }) = read_track_log(long.as_bytes()) else {
            panic!("accepted a bad header");
        };
        assert_eq!(found.len(), QUOTE_CHARS, "quotes are bounded");
    }

    #[test]
    fn hostile_lines_are_errors_naming_line_and_field() {
        let truncated = &LINE[..20];
        assert_eq!(
            read_track_log(&log(&[LINE, truncated])),
            Err(TrackRecordError::FieldCount { line: 3, found: 4 })
        );
        let extra = format!("{},9\n", LINE.trim_end());
        assert_eq!(
            read_track_log(&log(&[&extra])),
            Err(TrackRecordError::FieldCount { line: 2, found: 15 })
        );
        assert_eq!(
            read_track_log(&log(&[LINE, "\n", LINE])),
            Err(TrackRecordError::FieldCount { line: 3, found: 1 })
        );
        let not_a_number = LINE.replace("12.5", "12.5x");
        let err = read_track_log(&log(&[&not_a_number])).expect_err("accepted");
        assert_eq!(
            err,
            TrackRecordError::Field {
                line: 2,
                field: "x_m",
                value: "12.5x".into(),
                expected: "a number"
            }
        );
        assert_eq!(
            err.to_string(),
            "track log line 2: field `x_m`: \"12.5x\" is not a number"
        );
        let negative_id = LINE.replace(",17,", ",-17,");
        assert!(matches!(
            read_track_log(&log(&[&negative_id])),
            Err(TrackRecordError::Field { field: "id", .. })
        ));
        let big_hits = LINE.replace(",4,0,", ",4294967296,0,");
        assert!(matches!(
            read_track_log(&log(&[&big_hits])),
            Err(TrackRecordError::Field { field: "hits", .. })
        ));
        let status = LINE.replace("confirmed", "deleted");
        assert!(matches!(
            read_track_log(&log(&[&status])),
            Err(TrackRecordError::Field {
                field: "status",
                ..
            })
        ));
        let mut bytes = log(&[LINE]);
        bytes.extend_from_slice(b"3,\xff,17\n");
        assert_eq!(
            read_track_log(&bytes),
            Err(TrackRecordError::NotUtf8 { line: 3 })
        );
    }

    #[test]
    fn the_iterator_yields_the_rows_before_the_first_error_then_ends() {
        let bytes = log(&[LINE, LINE, "junk\n", LINE]);
        let got: Vec<_> = records(&bytes).collect();
        assert_eq!(got.len(), 3);
        assert!(got[0].is_ok() && got[1].is_ok());
        assert_eq!(
            got[2],
            Err(TrackRecordError::FieldCount { line: 4, found: 1 })
        );
        // A last line without its terminator is still a line.
        let torn = log(&[LINE, LINE.trim_end()]);
        assert_eq!(read_track_log(&torn).map(|r| r.len()), Ok(2));
    }
}
