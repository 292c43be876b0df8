//! Reading and writing the per-run CSV files (`radar.csv`, `lidar.csv`, `cv_gnss.csv`,
//! `target_gnss.csv`; format in `docs/dataset-format.md`).
//!
//! This module owns the file-level rules: the header must hold exactly [`Record::COLUMNS`] (in any
//! order; columns are matched by name), every data row must have one field per column that parses
//! as its column's type, every float must be finite, and the time column must never decrease (rows
//! of one scan or frame share a time, so equal times are fine). [`Mode::Strict`] returns the first
//! bad row as the error; [`Mode::Lenient`] skips bad rows, counts them by reason in a
//! [`ReadReport`] and keeps going. A bad header is fatal in both modes, since no row can be read
//! without it. The readers never panic, whatever the bytes.
//!
//! The writer emits the header `R::COLUMNS` in order and floats in their shortest round-trip form,
//! so reading a written file gives back bit-identical rows. It refuses rows that the strict reader
//! would reject, so it never produces a file the readers cannot load.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

use crate::records::Record;

/// Skip reason: wrong field count, a field that is not valid UTF-8, or a value that does not
/// parse as its column's type.
pub const REASON_MALFORMED: &str = "malformed";
/// Skip reason: a float column holds NaN or ±infinity.
pub const REASON_NON_FINITE: &str = "non-finite";
/// Skip reason: the time column is smaller than the previous accepted row's.
pub const REASON_TIME_BACKWARDS: &str = "time-backwards";
/// How many rejected rows a [`ReadReport`] keeps in [`ReadReport::first_errors`].
pub const MAX_KEPT_ERRORS: usize = 20;

/// What the reader does with a bad data row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// The first bad row is returned as the error.
    #[default]
    Strict,
    /// Bad rows are skipped and counted in the [`ReadReport`]; reading goes on.
    Lenient,
}

/// One rejected row (lenient mode) or the fatal error (strict mode).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvError {
    /// The file could not be opened or read.
    #[error("cannot read {path}: {message}")]
    Io {
        /// File (or stream origin) concerned.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The file could not be created or written.
    #[error("cannot write {path}: {message}")]
    Write {
        /// File (or stream origin) concerned.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The header row is absent, or does not hold exactly the expected columns. The message
    /// lists every missing, unknown and duplicated column and the expected header.
    #[error("{path}: bad header: {message}")]
    Header {
        /// File (or stream origin) concerned.
        path: String,
        /// Every problem with the header, and the expected header.
        message: String,
    },
    /// One data row is bad.
    #[error("{path}:{line}: {}{message}", field_prefix(field))]
    Row {
        /// File (or stream origin) concerned.
        path: String,
        /// 1-based line in the file where the row starts (the header is line 1).
        line: u64,
        /// Column concerned, if the problem is with one field.
        field: Option<String>,
        /// What is wrong with the row.
        message: String,
    },
}

/// "field `x`: " or nothing, for [`CsvError::Row`]'s message.
fn field_prefix(field: &Option<String>) -> String {
    match field {
        Some(name) => format!("field `{name}`: "),
        None => String::new(),
    }
}

/// What a read accepted and what it skipped (only lenient reads skip rows).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadReport {
    /// Data rows accepted (the length of the returned vector).
    pub rows_read: u64,
    /// Data rows rejected and skipped. `rows_read + rows_skipped` is the number of data rows in
    /// the file (blank lines are not rows).
    pub rows_skipped: u64,
    /// The first [`MAX_KEPT_ERRORS`] rejected rows, in file order.
    pub first_errors: Vec<CsvError>,
    /// Skipped rows per reason ([`REASON_MALFORMED`], [`REASON_NON_FINITE`],
    /// [`REASON_TIME_BACKWARDS`]); reasons with no skipped row are absent.
    pub skipped_by_reason: BTreeMap<String, u64>,
}

impl ReadReport {
    /// Records one skipped row.
    fn skip(&mut self, reason: &str, error: CsvError) {
        self.rows_skipped += 1;
        *self.skipped_by_reason.entry(reason.to_owned()).or_insert(0) += 1;
        if self.first_errors.len() < MAX_KEPT_ERRORS {
            self.first_errors.push(error);
        }
    }
}

/// Reads a CSV file of `R` rows. Errors name `path`.
pub fn read_records<R: Record>(path: &Path, mode: Mode) -> Result<(Vec<R>, ReadReport), CsvError> {
    let origin = path.display().to_string();
    let file = File::open(path).map_err(|e| CsvError::Io {
        path: origin.clone(),
        message: e.to_string(),
    })?;
    read_records_from(std::io::BufReader::new(file), &origin, mode)
}

/// Reads CSV text of `R` rows from any reader; `origin` stands for the path in errors.
///
/// Fatal in both modes: an I/O error, an empty input (no header row) and a header that is not
/// exactly `R::COLUMNS` in some order. A header-only input gives no rows.
pub fn read_records_from<R: Record, Rd: Read>(
    reader: Rd,
    origin: &str,
    mode: Mode,
) -> Result<(Vec<R>, ReadReport), CsvError> {
    let mut csv_reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(LineTap::new(reader));
    let mut record = csv::ByteRecord::new();

    if next_row(&mut csv_reader, &mut record, origin)?.is_none() {
        return Err(CsvError::Header {
            path: origin.to_owned(),
            message: format!(
                "empty file: no header row; expected header: {}",
                R::COLUMNS.join(",")
            ),
        });
    }
    // `file_index[c]` = position in the file of column `R::COLUMNS[c]`.
    let file_index = map_header::<R>(&record, origin)?;
    let columns = csv::StringRecord::from(R::COLUMNS.to_vec());

    let mut rows: Vec<R> = Vec::new();
    let mut report = ReadReport::default();
    let mut ordered = csv::StringRecord::new();
    while let Some(line) = next_row(&mut csv_reader, &mut record, origin)? {
        let previous = rows.last().map(Record::time_ns);
        match parse_row::<R>(&record, &file_index, &columns, &mut ordered, origin, line)
            .and_then(|row| check_row(row, previous, origin, line))
        {
            Ok(row) => rows.push(row),
            Err((reason, error)) => match mode {
                Mode::Strict => return Err(error),
                Mode::Lenient => report.skip(reason, error),
            },
        }
    }
    report.rows_read = rows.len() as u64;
    Ok((rows, report))
}

/// Passes bytes through to the CSV parser and keeps the ones it has not yet accounted for, so
/// that a record's line can be found: the parser reports where it *started looking* for the record
/// (before any empty lines it skipped), not where the record starts.
struct LineTap<Rd> {
    inner: Rd,
    /// Bytes read from `inner` from offset `base` on.
    kept: VecDeque<u8>,
    /// Offset in the input of `kept[0]`.
    base: u64,
}

impl<Rd: Read> LineTap<Rd> {
    fn new(inner: Rd) -> Self {
        Self {
            inner,
            kept: VecDeque::new(),
            base: 0,
        }
    }

    /// Forgets the bytes before `offset` and counts the line feeds in the run of `\r`/`\n`
    /// bytes (empty lines, or the `\n` of a CRLF) starting at `offset`.
    fn line_feeds_from(&mut self, offset: u64) -> u64 {
        let drop = usize::try_from(offset.saturating_sub(self.base))
            .unwrap_or(usize::MAX)
            .min(self.kept.len());
        self.kept.drain(..drop);
        self.base += drop as u64;
        self.kept
            .iter()
            .take_while(|b| matches!(b, b'\r' | b'\n'))
            .filter(|b| **b == b'\n')
            .count() as u64
    }
}

impl<Rd: Read> Read for LineTap<Rd> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.kept.extend(buf.get(..n).unwrap_or_default());
        Ok(n)
    }
}

/// The 1-based line (counted by line feeds) on which `record`, just read, starts.
fn record_line<Rd: Read>(reader: &mut csv::Reader<LineTap<Rd>>, record: &csv::ByteRecord) -> u64 {
    let (line, byte) = record.position().map_or((0, 0), |p| (p.line(), p.byte()));
    line + reader.get_mut().line_feeds_from(byte)
}

/// Reads the next non-blank row into `record` and returns the line it starts on; `None` at the
/// end of the input. A line of only whitespace counts as blank.
fn next_row<Rd: Read>(
    reader: &mut csv::Reader<LineTap<Rd>>,
    record: &mut csv::ByteRecord,
    origin: &str,
) -> Result<Option<u64>, CsvError> {
    loop {
        let more = reader.read_byte_record(record).map_err(|e| CsvError::Io {
            path: origin.to_owned(),
            message: e.to_string(),
        })?;
        if !more {
            return Ok(None);
        }
        let line = record_line(reader, record);
        let blank = record.len() == 1 && record.get(0).is_some_and(<[u8]>::is_empty);
        if !blank {
            return Ok(Some(line));
        }
    }
}

/// Checks the header and maps each of `R::COLUMNS` to its position in the file.
fn map_header<R: Record>(header: &csv::ByteRecord, origin: &str) -> Result<Vec<usize>, CsvError> {
    let header_error = |message: String| CsvError::Header {
        path: origin.to_owned(),
        message,
    };
    let mut names: Vec<String> = Vec::with_capacity(header.len());
    for (i, raw) in header.iter().enumerate() {
        // A UTF-8 byte-order mark may precede the first column name.
        let raw = if i == 0 {
            raw.strip_prefix(b"\xEF\xBB\xBF".as_slice()).unwrap_or(raw)
        } else {
            raw
        };
        let name = std::str::from_utf8(raw).map_err(|_| {
            header_error(format!(
                "column {} is not valid UTF-8; expected header: {}",
                i + 1,
                R::COLUMNS.join(",")
            ))
        })?;
        names.push(name.trim().to_owned());
    }

    let missing: Vec<&str> = R::COLUMNS
        .iter()
        .copied()
        .filter(|c| !names.iter().any(|n| n == c))
        .collect();
    let mut unknown: Vec<&str> = Vec::new();
    let mut duplicated: Vec<&str> = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let first = names.iter().position(|n| n == name) == Some(i);
        if !R::COLUMNS.contains(&name.as_str()) {
            if first {
                unknown.push(name);
            }
        } else if !first && !duplicated.contains(&name.as_str()) {
            duplicated.push(name);
        }
    }
    if missing.is_empty() && unknown.is_empty() && duplicated.is_empty() {
        return Ok(R::COLUMNS
            .iter()
            .map(|c| names.iter().position(|n| n == c).unwrap_or(0))
            .collect());
    }
    let list = |cols: &[&str]| {
        cols.iter()
            .map(|c| format!("`{c}`"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let mut parts = Vec::new();
    if !missing.is_empty() {
        parts.push(format!("missing column(s) {}", list(&missing)));
    }
    if !unknown.is_empty() {
        parts.push(format!("unknown column(s) {}", list(&unknown)));
    }
    if !duplicated.is_empty() {
        parts.push(format!("duplicated column(s) {}", list(&duplicated)));
    }
    Err(header_error(format!(
        "{}; expected header: {}",
        parts.join("; "),
        R::COLUMNS.join(",")
    )))
}

/// A rejected row: its skip reason and the error.
type Rejection = (&'static str, CsvError);

/// Parses one data row (field count, UTF-8, types).
fn parse_row<R: Record>(
    record: &csv::ByteRecord,
    file_index: &[usize],
    columns: &csv::StringRecord,
    ordered: &mut csv::StringRecord,
    origin: &str,
    line: u64,
) -> Result<R, Rejection> {
    let malformed = |field: Option<&str>, message: String| {
        (
            REASON_MALFORMED,
            CsvError::Row {
                path: origin.to_owned(),
                line,
                field: field.map(str::to_owned),
                message,
            },
        )
    };
    if record.len() != R::COLUMNS.len() {
        return Err(malformed(
            None,
            format!(
                "expected {} fields ({}), found {}",
                R::COLUMNS.len(),
                R::COLUMNS.join(","),
                record.len()
            ),
        ));
    }
    ordered.clear();
    for (column, &index) in R::COLUMNS.iter().zip(file_index) {
        let raw = record.get(index).unwrap_or_default();
        let text = std::str::from_utf8(raw)
            .map_err(|_| malformed(Some(column), "not valid UTF-8".to_owned()))?;
        ordered.push_field(text);
    }
    ordered.deserialize::<R>(Some(columns)).map_err(|e| {
        let index = match e.kind() {
            csv::ErrorKind::Deserialize { err, .. } => err.field(),
            _ => None,
        };
        let column = index.and_then(|i| R::COLUMNS.get(usize::try_from(i).ok()?).copied());
        match column {
            Some(column) => {
                let text = ordered.get(R::COLUMNS.iter().position(|c| *c == column).unwrap_or(0));
                let detail = match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => err.kind().to_string(),
                    other => format!("{other:?}"),
                };
                malformed(
                    Some(column),
                    format!("cannot parse {:?}: {detail}", text.unwrap_or_default()),
                )
            }
            None => malformed(None, e.to_string()),
        }
    })
}

/// Checks a parsed row: finite floats, time not before `previous`.
fn check_row<R: Record>(
    row: R,
    previous: Option<i64>,
    origin: &str,
    line: u64,
) -> Result<R, Rejection> {
    if let Some((column, value)) = row.floats().into_iter().find(|(_, v)| !v.is_finite()) {
        return Err((
            REASON_NON_FINITE,
            CsvError::Row {
                path: origin.to_owned(),
                line,
                field: Some(column.to_owned()),
                message: format!("value must be finite, got {value}"),
            },
        ));
    }
    if let Some(previous) = previous
        && row.time_ns() < previous
    {
        return Err((
            REASON_TIME_BACKWARDS,
            CsvError::Row {
                path: origin.to_owned(),
                line,
                field: Some(R::TIME_COLUMN.to_owned()),
                message: format!(
                    "time went backwards: {} = {} after {previous} on the previous accepted row",
                    R::TIME_COLUMN,
                    row.time_ns()
                ),
            },
        ));
    }
    Ok(row)
}

/// Writes `rows` to `path` (header `R::COLUMNS`), creating parent folders. The rows are checked
/// first (finite floats, non-decreasing time) and nothing is written if one is bad; the error is
/// the [`CsvError::Row`] the strict reader would report for the file.
pub fn write_records<R: Record>(path: &Path, rows: &[R]) -> Result<(), CsvError> {
    let origin = path.display().to_string();
    check_rows(rows, &origin)?;
    let io_error = |e: std::io::Error| CsvError::Write {
        path: origin.clone(),
        message: e.to_string(),
    };
    if let Some(parent) = path.parent()
        && !parent.as_os_str().is_empty()
    {
        std::fs::create_dir_all(parent).map_err(io_error)?;
    }
    let file = File::create(path).map_err(io_error)?;
    write_unchecked(file, rows, &origin)
}

/// Writes `rows` as CSV to any writer (header `R::COLUMNS`). The rows are checked first and
/// nothing is written if one is bad, as for [`write_records`]; errors name `<writer>`.
pub fn write_records_to<R: Record, W: Write>(writer: W, rows: &[R]) -> Result<(), CsvError> {
    let origin = "<writer>";
    check_rows(rows, origin)?;
    write_unchecked(writer, rows, origin)
}

/// The checks of the strict reader, applied to rows about to be written.
fn check_rows<R: Record>(rows: &[R], origin: &str) -> Result<(), CsvError> {
    let mut previous = None;
    for (i, row) in rows.iter().enumerate() {
        // The header is line 1, so row `i` lands on line `i + 2`.
        let line = i as u64 + 2;
        check_row(*row, previous, origin, line).map_err(|(_, e)| e)?;
        previous = Some(row.time_ns());
    }
    Ok(())
}

/// Writes the header and the rows without checking them.
fn write_unchecked<R: Record, W: Write>(
    writer: W,
    rows: &[R],
    origin: &str,
) -> Result<(), CsvError> {
    let write_error = |e: csv::Error| CsvError::Write {
        path: origin.to_owned(),
        message: e.to_string(),
    };
    let mut csv_writer = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(writer);
    csv_writer.write_record(R::COLUMNS).map_err(write_error)?;
    for row in rows {
        csv_writer.serialize(row).map_err(write_error)?;
    }
    csv_writer.flush().map_err(|e| CsvError::Write {
        path: origin.to_owned(),
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{CvPose, LidarDetection, RadarObject, TargetFix};

    const RADAR_HEADER: &str = "t_radar_ns,object_id,lat_deg,lon_deg,speed_mps,heading_deg";
    const CV_HEADER: &str = "t_ns,lat_deg,lon_deg,alt_m,heading_deg,speed_mps";

    fn read<R: Record>(text: &[u8], mode: Mode) -> Result<(Vec<R>, ReadReport), CsvError> {
        read_records_from::<R, _>(text, "test.csv", mode)
    }

    fn write<R: Record>(rows: &[R]) -> Vec<u8> {
        let mut out = Vec::new();
        assert_eq!(write_records_to(&mut out, rows), Ok(()));
        out
    }

    /// Bitwise equality of the float fields plus ordinary equality (so -0.0 ≠ 0.0).
    fn assert_bitwise<R: Record + PartialEq + std::fmt::Debug>(a: &[R], b: &[R]) {
        assert_eq!(a, b);
        for (x, y) in a.iter().zip(b) {
            let bits =
                |r: &R| -> Vec<u64> { r.floats().iter().map(|(_, v)| v.to_bits()).collect() };
            assert_eq!(bits(x), bits(y), "{x:?} vs {y:?}");
        }
    }

    fn row_error(line: u64, field: Option<&str>, message: &str) -> CsvError {
        CsvError::Row {
            path: "test.csv".to_owned(),
            line,
            field: field.map(str::to_owned),
            message: message.to_owned(),
        }
    }

    const AWKWARD: [f64; 8] = [
        1e-300,
        -0.0,
        0.1 + 0.2,
        60.186_592_345_678_91,
        24.828_413_978_654_32,
        -179.999_999_999_999_97,
        f64::MIN_POSITIVE,
        1.797_693_134_862_315_7e308,
    ];

    #[test]
    fn round_trip_radar_bitwise() {
        let rows: Vec<RadarObject> = (0..AWKWARD.len())
            .map(|i| RadarObject {
                t_radar_ns: -5 + (i as i64 / 2) * 100_000_000,
                object_id: if i == 0 { u32::MAX } else { i as u32 },
                lat_deg: AWKWARD[i],
                lon_deg: AWKWARD[(i + 1) % AWKWARD.len()],
                speed_mps: AWKWARD[(i + 2) % AWKWARD.len()],
                heading_deg: AWKWARD[(i + 3) % AWKWARD.len()],
            })
            .collect();
        let text = write(&rows);
        let (back, report) = read::<RadarObject>(&text, Mode::Strict).expect("reads back");
        assert_bitwise(&rows, &back);
        assert_eq!(report.rows_read, rows.len() as u64);
        assert_eq!(report.rows_skipped, 0);
    }

    #[test]
    fn round_trip_lidar_bitwise() {
        let rows: Vec<LidarDetection> = (0..AWKWARD.len())
            .map(|i| LidarDetection {
                t_ns: i64::MIN + i as i64,
                x_m: AWKWARD[i],
                y_m: AWKWARD[(i + 1) % AWKWARD.len()],
                yaw_rad: AWKWARD[(i + 2) % AWKWARD.len()],
                length_m: AWKWARD[(i + 3) % AWKWARD.len()],
                width_m: AWKWARD[(i + 4) % AWKWARD.len()],
                confidence: AWKWARD[(i + 5) % AWKWARD.len()],
            })
            .collect();
        let (back, _) = read::<LidarDetection>(&write(&rows), Mode::Strict).expect("reads back");
        assert_bitwise(&rows, &back);
    }

    #[test]
    fn round_trip_cv_pose_bitwise() {
        let rows: Vec<CvPose> = (0..AWKWARD.len())
            .map(|i| CvPose {
                t_ns: 1_700_000_000_000_000_000 + i as i64 * 20_000_000,
                lat_deg: AWKWARD[(i + 3) % AWKWARD.len()],
                lon_deg: AWKWARD[(i + 4) % AWKWARD.len()],
                alt_m: AWKWARD[i],
                heading_deg: AWKWARD[(i + 1) % AWKWARD.len()],
                speed_mps: AWKWARD[(i + 2) % AWKWARD.len()],
            })
            .collect();
        let (back, _) = read::<CvPose>(&write(&rows), Mode::Strict).expect("reads back");
        assert_bitwise(&rows, &back);
    }

    #[test]
    fn round_trip_target_fix_bitwise() {
        let rows: Vec<TargetFix> = (0..AWKWARD.len())
            .map(|i| TargetFix {
                t_ns: i64::MAX,
                lat_deg: AWKWARD[(i + 5) % AWKWARD.len()],
                lon_deg: AWKWARD[(i + 6) % AWKWARD.len()],
                alt_m: AWKWARD[(i + 7) % AWKWARD.len()],
                vel_east_mps: AWKWARD[i],
                vel_north_mps: AWKWARD[(i + 1) % AWKWARD.len()],
            })
            .collect();
        let (back, _) = read::<TargetFix>(&write(&rows), Mode::Strict).expect("reads back");
        assert_bitwise(&rows, &back);
    }

    #[test]
    fn writer_header_is_columns_in_order() {
        let text = String::from_utf8(write::<CvPose>(&[])).expect("utf8");
        assert_eq!(text, format!("{CV_HEADER}\n"));
        let one = CvPose {
            t_ns: 7,
            lat_deg: 0.5,
            lon_deg: -0.0,
            alt_m: 1e-300,
            heading_deg: 0.1 + 0.2,
            speed_mps: 3.0,
        };
        let text = String::from_utf8(write(&[one])).expect("utf8");
        // Shortest round-trip text of each float, hand-written.
        assert_eq!(
            text,
            format!("{CV_HEADER}\n7,0.5,-0.0,1e-300,0.30000000000000004,3.0\n")
        );
    }

    #[test]
    fn columns_in_any_order_and_whitespace_trimmed() {
        let text = b"\xEF\xBB\xBF speed_mps , heading_deg,t_radar_ns,lat_deg,lon_deg,object_id\n\
                     1.5 ,  90 ,100, 60.25,24.5 , 3\n\
                     \n   \n";
        let (rows, report) = read::<RadarObject>(text, Mode::Strict).expect("reads");
        assert_eq!(
            rows,
            vec![RadarObject {
                t_radar_ns: 100,
                object_id: 3,
                lat_deg: 60.25,
                lon_deg: 24.5,
                speed_mps: 1.5,
                heading_deg: 90.0,
            }]
        );
        assert_eq!(report.rows_read, 1);
    }

    #[test]
    fn header_only_is_empty_ok() {
        let text = format!("{RADAR_HEADER}\n");
        let (rows, report) = read::<RadarObject>(text.as_bytes(), Mode::Strict).expect("ok");
        assert!(rows.is_empty());
        assert_eq!(report, ReadReport::default());
    }

    #[test]
    fn empty_input_is_header_error() {
        for text in [&b""[..], b"\n\n", b"  \n"] {
            for mode in [Mode::Strict, Mode::Lenient] {
                let err = read::<CvPose>(text, mode).expect_err("no header");
                assert!(
                    matches!(&err, CsvError::Header { message, .. } if message.contains("empty file")),
                    "{err}"
                );
            }
        }
    }

    #[test]
    fn header_error_lists_every_problem_in_both_modes() {
        let text = b"t_ns,lat_deg,lat_deg,altitude,heading_deg,speed_mps,extra\n1,2,3,4,5,6,7\n";
        for mode in [Mode::Strict, Mode::Lenient] {
            let err = read::<CvPose>(text, mode).expect_err("bad header");
            assert_eq!(
                err,
                CsvError::Header {
                    path: "test.csv".to_owned(),
                    message: format!(
                        "missing column(s) `lon_deg`, `alt_m`; unknown column(s) `altitude`, \
                         `extra`; duplicated column(s) `lat_deg`; expected header: {CV_HEADER}"
                    ),
                }
            );
        }
    }

    #[test]
    fn header_invalid_utf8_is_header_error() {
        let err = read::<CvPose>(b"t_ns,\xFF\xFE\n", Mode::Lenient).expect_err("bad header");
        assert!(matches!(err, CsvError::Header { .. }), "{err}");
    }

    #[test]
    fn wrong_field_count_names_line() {
        let text = format!("{CV_HEADER}\n1,2,3,4,5,6\n2,2,3,4,5\n");
        let err = read::<CvPose>(text.as_bytes(), Mode::Strict).expect_err("short row");
        assert_eq!(
            err,
            row_error(
                3,
                None,
                &format!("expected 6 fields ({CV_HEADER}), found 5")
            )
        );
        assert_eq!(
            err.to_string(),
            format!("test.csv:3: expected 6 fields ({CV_HEADER}), found 5")
        );
    }

    #[test]
    fn unparsable_number_names_line_and_field() {
        // Columns reordered: the error must name the column, not a position.
        let text = b"lat_deg,t_ns,lon_deg,alt_m,heading_deg,speed_mps\n\
                     1,10,2,3,4,5\n\n1,20,2,abc,4,5\n";
        let err = read::<CvPose>(text, Mode::Strict).expect_err("bad float");
        match &err {
            CsvError::Row {
                path, line, field, ..
            } => {
                assert_eq!(path, "test.csv");
                // Header line 1, row line 2, blank line 3, bad row line 4.
                assert_eq!(*line, 4);
                assert_eq!(field.as_deref(), Some("alt_m"));
            }
            other => panic!("{other:?}"),
        }
        assert!(
            err.to_string()
                .starts_with("test.csv:4: field `alt_m`: cannot parse \"abc\"")
        );

        let text = format!("{RADAR_HEADER}\n10,-1,1,2,3,4\n");
        let err = read::<RadarObject>(text.as_bytes(), Mode::Strict).expect_err("negative id");
        assert!(
            matches!(&err, CsvError::Row { line: 2, field: Some(f), .. } if f == "object_id"),
            "{err:?}"
        );
        let text = format!("{RADAR_HEADER}\n1.5,1,1,2,3,4\n");
        let err = read::<RadarObject>(text.as_bytes(), Mode::Strict).expect_err("float time");
        assert!(
            matches!(&err, CsvError::Row { line: 2, field: Some(f), .. } if f == "t_radar_ns"),
            "{err:?}"
        );
    }

    #[test]
    fn line_numbers_count_blank_lines_and_crlf() {
        // Lines: 1 blank, 2 header, 3 row, 4 blank, 5 spaces, 6 bad row.
        let text = format!("\r\n{CV_HEADER}\r\n1,2,3,4,5,6\r\n\r\n   \r\n0,2,3,4,5,6\r\n\r\n");
        let err = read::<CvPose>(text.as_bytes(), Mode::Strict).expect_err("backwards");
        assert!(
            matches!(&err, CsvError::Row { line: 6, field: Some(f), .. } if f == "t_ns"),
            "{err:?}"
        );
        let text = format!("\n\n{CV_HEADER}\n\n\n1,2,3,4,5\n");
        let err = read::<CvPose>(text.as_bytes(), Mode::Strict).expect_err("short");
        assert!(matches!(&err, CsvError::Row { line: 6, .. }), "{err:?}");
    }

    #[test]
    fn invalid_utf8_field_is_row_error() {
        let mut text = format!("{CV_HEADER}\n1,2,3,4,5,6\n").into_bytes();
        text.extend_from_slice(b"2,\xC3\x28,3,4,5,6\n");
        let err = read::<CvPose>(&text, Mode::Strict).expect_err("bad utf8");
        assert_eq!(err, row_error(3, Some("lat_deg"), "not valid UTF-8"));
    }

    #[test]
    fn non_finite_names_column() {
        let text = format!("{CV_HEADER}\n1,2,3,4,5,6\n2,2,3,4,NaN,6\n");
        let err = read::<CvPose>(text.as_bytes(), Mode::Strict).expect_err("nan");
        assert_eq!(
            err,
            row_error(3, Some("heading_deg"), "value must be finite, got NaN")
        );
        let text = format!("{CV_HEADER}\n1,2,3,-inf,5,6\n");
        let err = read::<CvPose>(text.as_bytes(), Mode::Strict).expect_err("inf");
        assert_eq!(
            err,
            row_error(2, Some("alt_m"), "value must be finite, got -inf")
        );
    }

    #[test]
    fn time_backwards_names_both_times_and_repeats_are_fine() {
        let text = format!("{RADAR_HEADER}\n100,1,1,2,3,4\n100,2,1,2,3,4\n90,3,1,2,3,4\n");
        let err = read::<RadarObject>(text.as_bytes(), Mode::Strict).expect_err("backwards");
        assert_eq!(
            err,
            row_error(
                4,
                Some("t_radar_ns"),
                "time went backwards: t_radar_ns = 90 after 100 on the previous accepted row"
            )
        );
    }

    #[test]
    fn lenient_skips_and_counts_by_reason() {
        let text = format!(
            "{CV_HEADER}\n\
             10,1,2,3,4,5\n\
             20,1,2,3,4\n\
             20,1,2,x,4,5\n\
             30,1,2,3,inf,5\n\
             5,1,2,3,4,5\n\
             30,1,2,3,4,5\n\
             30,1,2,3,4,5\n"
        );
        let (rows, report) = read::<CvPose>(text.as_bytes(), Mode::Lenient).expect("lenient");
        let times: Vec<i64> = rows.iter().map(|r| r.t_ns).collect();
        assert_eq!(times, vec![10, 30, 30]);
        assert_eq!(report.rows_read, 3);
        assert_eq!(report.rows_skipped, 4);
        let expected: BTreeMap<String, u64> = [
            (REASON_MALFORMED.to_owned(), 2),
            (REASON_NON_FINITE.to_owned(), 1),
            (REASON_TIME_BACKWARDS.to_owned(), 1),
        ]
        .into_iter()
        .collect();
        assert_eq!(report.skipped_by_reason, expected);
        let lines: Vec<u64> = report
            .first_errors
            .iter()
            .map(|e| match e {
                CsvError::Row { line, .. } => *line,
                _ => 0,
            })
            .collect();
        assert_eq!(lines, vec![3, 4, 5, 6]);
        // Strict stops at the first bad row, line 3.
        let err = read::<CvPose>(text.as_bytes(), Mode::Strict).expect_err("strict");
        assert!(matches!(err, CsvError::Row { line: 3, .. }), "{err:?}");
    }

    #[test]
    fn lenient_keeps_at_most_twenty_errors() {
        let mut text = format!("{CV_HEADER}\n");
        for _ in 0..50 {
            text.push_str("bad\n");
        }
        text.push_str("1,2,3,4,5,6\n");
        let (rows, report) = read::<CvPose>(text.as_bytes(), Mode::Lenient).expect("lenient");
        assert_eq!(rows.len(), 1);
        assert_eq!(report.rows_skipped, 50);
        assert_eq!(report.first_errors.len(), MAX_KEPT_ERRORS);
        assert_eq!(
            report.first_errors[0],
            row_error(
                2,
                None,
                &format!("expected 6 fields ({CV_HEADER}), found 1")
            )
        );
    }

    #[test]
    fn quoted_multiline_field_line_numbers() {
        // The bad row starts on line 2 and spans two lines; the next row is on line 4.
        let text = format!("{CV_HEADER}\n1,\"2\nx\",3,4,5,6\n2,2,3,4,5,NaN\n");
        let (rows, report) = read::<CvPose>(text.as_bytes(), Mode::Lenient).expect("lenient");
        assert!(rows.is_empty());
        let lines: Vec<(u64, Option<String>)> = report
            .first_errors
            .iter()
            .map(|e| match e {
                CsvError::Row { line, field, .. } => (*line, field.clone()),
                _ => (0, None),
            })
            .collect();
        assert_eq!(
            lines,
            vec![
                (2, Some("lat_deg".to_owned())),
                (4, Some("speed_mps".to_owned()))
            ]
        );
    }

    #[test]
    fn writer_refuses_rows_the_reader_would_reject() {
        let ok = CvPose {
            t_ns: 10,
            lat_deg: 1.0,
            lon_deg: 2.0,
            alt_m: 3.0,
            heading_deg: 4.0,
            speed_mps: 5.0,
        };
        let nan = CvPose {
            speed_mps: f64::NAN,
            ..ok
        };
        let early = CvPose { t_ns: 9, ..ok };
        let mut out = Vec::new();
        assert_eq!(
            write_records_to(&mut out, &[ok, nan]),
            Err(CsvError::Row {
                path: "<writer>".to_owned(),
                line: 3,
                field: Some("speed_mps".to_owned()),
                message: "value must be finite, got NaN".to_owned(),
            })
        );
        assert!(out.is_empty());
        assert!(matches!(
            write_records_to(&mut out, &[ok, ok, early]),
            Err(CsvError::Row { line: 4, .. })
        ));
        assert!(out.is_empty());
    }

    #[test]
    fn file_round_trip_creates_parent_dirs() {
        let dir = std::env::temp_dir().join(format!("roadfuse-csvio-test-{}", std::process::id()));
        let path = dir.join("a").join("b").join(TargetFix::FILE);
        let rows = [TargetFix {
            t_ns: 1,
            lat_deg: 60.1,
            lon_deg: 24.9,
            alt_m: 20.0,
            vel_east_mps: -0.0,
            vel_north_mps: 1e-300,
        }];
        assert_eq!(write_records(&path, &rows), Ok(()));
        let (back, _) = read_records::<TargetFix>(&path, Mode::Strict).expect("reads");
        assert_bitwise(&rows, &back);
        let missing = dir.join("nope.csv");
        let err = read_records::<TargetFix>(&missing, Mode::Lenient).expect_err("missing");
        assert!(
            matches!(&err, CsvError::Io { path, .. } if *path == missing.display().to_string()),
            "{err:?}"
        );
        assert!(err.to_string().starts_with("cannot read "));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
