//! Frame arrival times: when each frame of a sensor reached the roadside unit (`docs/dataset-format.md`,
//! "Arrival times"). This module owns the optional per-run, per-sensor file
//! `<run>/<sensor>_arrivals.csv` (`frame_t_ns,arrival_ns`, one row per frame of the sensor's
//! file, in frame order), its reader with every problem reported at once, and its writer.
//!
//! A dataset without the file delivers every frame at its stamp (arrival = stamp), so old
//! datasets need nothing. A frame lost on the way is absent from the sensor's file and from its
//! arrivals file alike: the tracker never sees it. A sensor's link is FIFO: arrivals never go
//! backwards in frame order (a delayed frame holds back the ones behind it).
//!
//! `frame_t_ns` is the frame's value of its sensor file's time column (`t_ns` of `lidar.csv`,
//! `t_radar_ns` of a radar file, on the radar's own clock); `arrival_ns` is on the common time
//! base. A frame's arrival can be compared with its stamp only when the two share a clock (the
//! LiDAR); a radar's stamp on the common base depends on the calibration θ, and
//! [`crate::recording`] delivers a radar frame whose calibrated stamp falls after its recorded
//! arrival at that stamp.

use std::io::Write;
use std::path::Path;

/// File name suffix of a sensor's arrivals file: `<run>/<sensor><ARRIVALS_SUFFIX>`.
pub const ARRIVALS_SUFFIX: &str = "_arrivals.csv";

/// The header of an arrivals file, in the order the writer emits it.
pub const ARRIVAL_COLUMNS: [&str; 2] = ["frame_t_ns", "arrival_ns"];

/// Most problems listed one by one in an [`ArrivalError::Invalid`]; the rest are counted.
pub const MAX_LISTED_PROBLEMS: usize = 50;

/// One row of an arrivals file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameArrival {
    /// The frame's time as its sensor file has it (the time column shared by its rows), ns.
    pub frame_t_ns: i64,
    /// When the frame reached the roadside unit, on the common time base, ns.
    pub arrival_ns: i64,
}

/// The arrivals file of `sensor` (`lidar` or a radar's name) in run `run_name`, relative to
/// the dataset folder.
pub fn arrivals_path(run_name: &str, sensor: &str) -> String {
    format!("{run_name}/{sensor}{ARRIVALS_SUFFIX}")
}

/// Why an arrivals file could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArrivalError {
    /// The file exists but could not be read, or could not be written.
    #[error("{path}: {message}")]
    Io {
        /// File concerned.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The file breaks the rules; every problem is listed, each naming its line and field.
    #[error("{path}: invalid arrival times ({} problem(s)):\n  {}", problems.len(), problems.join("\n  "))]
    Invalid {
        /// File concerned.
        path: String,
        /// Every problem, e.g. ``"line 7: field `arrival_ns`: 120 is before the frame's stamp 200"``.
        problems: Vec<String>,
    },
}

/// What the arrivals of a sensor are checked against.
#[derive(Debug, Clone, Copy)]
pub struct ArrivalCheck<'a> {
    /// The sensor's frames: the distinct values of its file's time column, in file order.
    pub frames: &'a [i64],
    /// The sensor file, for messages (e.g. `run01/lidar.csv`).
    pub sensor_file: &'a str,
    /// Whether `frame_t_ns` is on the common time base, so that an arrival before it is an
    /// error (the LiDAR: yes; a radar on its own clock: no).
    pub same_clock: bool,
}

/// Reads `path` when it exists and checks it against the sensor's frames: `Ok(None)` when
/// there is no such file (every frame arrives at its stamp), else one arrival per frame of
/// `check.frames`, in that order. Every problem is reported at once: a bad header (missing,
/// unknown or duplicated column), a row with the wrong field count or a field that is not an
/// integer, rows not in strictly increasing `frame_t_ns` (unsorted or duplicated), a row for a
/// frame the sensor file does not have, an arrival before the frame's stamp (same clock), an
/// arrival before the previous frame's (the link is FIFO), and frames without a row.
pub fn read_arrivals(
    path: &Path,
    check: &ArrivalCheck<'_>,
) -> Result<Option<Vec<i64>>, ArrivalError> {
    let origin = path.display().to_string();
    let text = match std::fs::read(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(ArrivalError::Io {
                path: origin,
                message: e.to_string(),
            });
        }
    };
    parse_arrivals(&text, &origin, check).map(Some)
}

/// [`read_arrivals`] of text already read; `origin` names it in errors.
pub fn parse_arrivals(
    text: &[u8],
    origin: &str,
    check: &ArrivalCheck<'_>,
) -> Result<Vec<i64>, ArrivalError> {
    let mut problems = Vec::new();
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text);
    let mut records = reader.byte_records();
    let invalid = |problems: Vec<String>| ArrivalError::Invalid {
        path: origin.to_owned(),
        problems,
    };
    // The header: each expected column exactly once, nothing else.
    let header = match records.next() {
        Some(Ok(h)) => h,
        Some(Err(e)) => return Err(invalid(vec![format!("line 1: {e}")])),
        None => {
            return Err(invalid(vec![format!(
                "line 1: empty file, expected the header {}",
                ARRIVAL_COLUMNS.join(",")
            )]));
        }
    };
    let mut index = [None::<usize>; 2];
    for (i, name) in header.iter().enumerate() {
        let name = String::from_utf8_lossy(name);
        match ARRIVAL_COLUMNS.iter().position(|c| *c == name) {
            Some(c) if index[c].is_some() => {
                problems.push(format!("line 1: column `{name}` appears twice"));
            }
            Some(c) => index[c] = Some(i),
            None => problems.push(format!("line 1: unknown column `{name}`")),
        }
    }
    for (c, col) in ARRIVAL_COLUMNS.iter().enumerate() {
        if index[c].is_none() {
            problems.push(format!("line 1: missing column `{col}`"));
        }
    }
    let [Some(i_frame), Some(i_arrival)] = index else {
        return Err(invalid(problems));
    };
    if !problems.is_empty() {
        return Err(invalid(problems));
    }
    let width = header.len();
    let mut arrivals: Vec<Option<i64>> = vec![None; check.frames.len()];
    let mut last_frame: Option<i64> = None;
    let mut last_arrival: Option<(u64, i64)> = None;
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                let line = e.position().map_or(0, |p| p.line());
                problems.push(format!("line {line}: {e}"));
                continue;
            }
        };
        let line = record.position().map_or(0, |p| p.line());
        if record.len() == 1 && record.get(0).is_some_and(<[u8]>::is_empty) {
            continue;
        }
        if record.len() != width {
            problems.push(format!(
                "line {line}: {} field(s), expected {width}",
                record.len()
            ));
            continue;
        }
        let field = |i: usize, name: &str, problems: &mut Vec<String>| {
            let raw = record.get(i).unwrap_or_default();
            let text = String::from_utf8_lossy(raw);
            match text.trim().parse::<i64>() {
                Ok(v) => Some(v),
                Err(_) => {
                    problems.push(format!(
                        "line {line}: field `{name}`: {text:?} is not an integer (ns)"
                    ));
                    None
                }
            }
        };
        let frame = field(i_frame, ARRIVAL_COLUMNS[0], &mut problems);
        let arrival = field(i_arrival, ARRIVAL_COLUMNS[1], &mut problems);
        let Some(frame) = frame else {
            continue;
        };
        if let Some(prev) = last_frame
            && frame <= prev
        {
            problems.push(format!(
                "line {line}: field `frame_t_ns`: {frame} is not after the previous row's {prev} \
                 (one row per frame, in frame order)"
            ));
            continue;
        }
        last_frame = Some(frame);
        let Some(arrival) = arrival else {
            continue;
        };
        let Ok(k) = check.frames.binary_search(&frame) else {
            problems.push(format!(
                "line {line}: field `frame_t_ns`: {} has no frame at {frame}",
                check.sensor_file
            ));
            continue;
        };
        if check.same_clock && arrival < frame {
            problems.push(format!(
                "line {line}: field `arrival_ns`: {arrival} is before the frame's stamp {frame}"
            ));
        }
        if let Some((prev_line, prev)) = last_arrival
            && arrival < prev
        {
            problems.push(format!(
                "line {line}: field `arrival_ns`: {arrival} is before the previous frame's arrival \
                 {prev} (line {prev_line}): a sensor's frames arrive in frame order"
            ));
        }
        last_arrival = Some((line, arrival));
        arrivals[k] = Some(arrival);
    }
    let missing: Vec<i64> = check
        .frames
        .iter()
        .zip(&arrivals)
        .filter(|(_, a)| a.is_none())
        .map(|(f, _)| *f)
        .collect();
    if let Some(first) = missing.first() {
        problems.push(format!(
            "{} frame(s) of {} have no row (the first at {first}); a lost frame is absent from \
             both files",
            missing.len(),
            check.sensor_file
        ));
    }
    if !problems.is_empty() {
        let total = problems.len();
        if total > MAX_LISTED_PROBLEMS {
            problems.truncate(MAX_LISTED_PROBLEMS);
            problems.push(format!("… and {} more", total - MAX_LISTED_PROBLEMS));
        }
        return Err(invalid(problems));
    }
    Ok(arrivals.into_iter().flatten().collect())
}

/// Writes an arrivals file (creating its folder), rows in the given order.
pub fn write_arrivals(path: &Path, rows: &[FrameArrival]) -> Result<(), ArrivalError> {
    let io = |e: &dyn std::fmt::Display| ArrivalError::Io {
        path: path.display().to_string(),
        message: format!("cannot write: {e}"),
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(&e))?;
    }
    let mut text = String::with_capacity(24 * (rows.len() + 1));
    text.push_str(&ARRIVAL_COLUMNS.join(","));
    text.push('\n');
    for r in rows {
        text.push_str(&format!("{},{}\n", r.frame_t_ns, r.arrival_ns));
    }
    let mut f = std::fs::File::create(path).map_err(|e| io(&e))?;
    f.write_all(text.as_bytes()).map_err(|e| io(&e))
}

/// The distinct values of a time column, in order (the frames of a sensor file whose rows of
/// one frame share a time).
pub fn frame_times(times: impl IntoIterator<Item = i64>) -> Vec<i64> {
    let mut out: Vec<i64> = Vec::new();
    for t in times {
        if out.last() != Some(&t) {
            out.push(t);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(frames: &[i64], same_clock: bool) -> ArrivalCheck<'_> {
        ArrivalCheck {
            frames,
            sensor_file: "run01/lidar.csv",
            same_clock,
        }
    }

    fn problems(text: &str, frames: &[i64], same_clock: bool) -> Vec<String> {
        match parse_arrivals(text.as_bytes(), "a.csv", &check(frames, same_clock)) {
            Err(ArrivalError::Invalid { problems, .. }) => problems,
            other => panic!("expected problems, got {other:?}"),
        }
    }

    #[test]
    fn a_valid_file_gives_one_arrival_per_frame_in_order() {
        let text = "frame_t_ns,arrival_ns\n100,150\n200,260\n300,300\n";
        let got = parse_arrivals(text.as_bytes(), "a.csv", &check(&[100, 200, 300], true));
        assert_eq!(got, Ok(vec![150, 260, 300]));
        // Columns by name, in any order.
        let text = "arrival_ns,frame_t_ns\n150,100\n260,200\n";
        let got = parse_arrivals(text.as_bytes(), "a.csv", &check(&[100, 200], true));
        assert_eq!(got, Ok(vec![150, 260]));
    }

    #[test]
    fn every_problem_is_reported_with_its_line_and_field() {
        let text = "frame_t_ns,arrival_ns\n\
                    100,90\n\
                    200,x\n\
                    150,400\n\
                    250,500\n\
                    300,600\n\
                    400,450\n\
                    500,1,2\n";
        let p = problems(text, &[100, 200, 300, 400, 500, 600], true);
        assert_eq!(
            p,
            vec![
                "line 2: field `arrival_ns`: 90 is before the frame's stamp 100".to_owned(),
                "line 3: field `arrival_ns`: \"x\" is not an integer (ns)".to_owned(),
                "line 4: field `frame_t_ns`: 150 is not after the previous row's 200 (one row per \
                 frame, in frame order)"
                    .to_owned(),
                "line 5: field `frame_t_ns`: run01/lidar.csv has no frame at 250".to_owned(),
                "line 7: field `arrival_ns`: 450 is before the previous frame's arrival 600 (line \
                 6): a sensor's frames arrive in frame order"
                    .to_owned(),
                "line 8: 3 field(s), expected 2".to_owned(),
                "3 frame(s) of run01/lidar.csv have no row (the first at 200); a lost frame is \
                 absent from both files"
                    .to_owned(),
            ]
        );
    }

    #[test]
    fn the_arrival_goes_backwards_note_names_the_previous_accepted_row() {
        // Equal arrivals are fine (a frame held back by the one before it); going back is not.
        let text = "frame_t_ns,arrival_ns\n100,500\n200,500\n300,450\n";
        let p = problems(text, &[100, 200, 300], true);
        assert_eq!(
            p,
            vec![
                "line 4: field `arrival_ns`: 450 is before the previous frame's arrival 500 (line \
                 3): a sensor's frames arrive in frame order"
                    .to_owned()
            ]
        );
    }

    #[test]
    fn another_clock_is_not_compared_with_the_stamp() {
        let text = "frame_t_ns,arrival_ns\n1000,10\n2000,20\n";
        let got = parse_arrivals(text.as_bytes(), "a.csv", &check(&[1000, 2000], false));
        assert_eq!(got, Ok(vec![10, 20]));
    }

    #[test]
    fn header_problems_are_all_listed() {
        let p = problems("frame_t_ns,frame_t_ns,late\n1,2,3\n", &[1], true);
        assert_eq!(
            p,
            vec![
                "line 1: column `frame_t_ns` appears twice".to_owned(),
                "line 1: unknown column `late`".to_owned(),
                "line 1: missing column `arrival_ns`".to_owned(),
            ]
        );
        assert_eq!(
            problems("", &[1], true),
            vec!["line 1: empty file, expected the header frame_t_ns,arrival_ns".to_owned()]
        );
    }

    #[test]
    fn a_missing_file_means_arrival_at_the_stamp_and_the_writer_round_trips() {
        let dir = std::env::temp_dir().join(format!("rf-arrivals-{}", std::process::id()));
        let path = dir.join("run01").join("lidar_arrivals.csv");
        let c = check(&[100, 200], true);
        assert_eq!(read_arrivals(&path, &c), Ok(None));
        let rows = [
            FrameArrival {
                frame_t_ns: 100,
                arrival_ns: 180,
            },
            FrameArrival {
                frame_t_ns: 200,
                arrival_ns: 200,
            },
        ];
        write_arrivals(&path, &rows).expect("write");
        assert_eq!(read_arrivals(&path, &c), Ok(Some(vec![180, 200])));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn frame_times_are_the_distinct_times_in_order() {
        assert_eq!(frame_times([1, 1, 2, 5, 5, 5, 7]), vec![1, 2, 5, 7]);
        assert!(frame_times([]).is_empty());
    }
}
