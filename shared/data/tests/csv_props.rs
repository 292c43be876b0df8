//! Property tests of the CSV readers and writer (`roadfuse_data::csvio`): reading never panics on
//! any bytes, for every record type and both modes, and keeps its invariants; writing arbitrary
//! finite rows and reading them back gives the same rows, bit for bit.

use proptest::prelude::*;
use roadfuse_data::csvio::{
    CsvError, MAX_KEPT_ERRORS, Mode, ReadReport, read_records_from, write_records_to,
};
use roadfuse_data::records::{CvPose, LidarDetection, RadarObject, Record, TargetFix};

/// Reads `bytes` as `R` in both modes and checks what a successful read promises.
fn check_read<R: Record>(bytes: &[u8]) {
    for mode in [Mode::Strict, Mode::Lenient] {
        let Ok((rows, report)) = read_records_from::<R, _>(bytes, "prop.csv", mode) else {
            continue;
        };
        check_report(&report, rows.len(), mode);
        let mut previous = i64::MIN;
        for row in &rows {
            assert!(row.time_ns() >= previous, "accepted rows go back in time");
            previous = row.time_ns();
            for (column, value) in row.floats() {
                assert!(value.is_finite(), "accepted non-finite {column}");
            }
        }
    }
    // Lenient never fails on a row, so whenever strict succeeds, lenient gives the same rows.
    if let Ok((strict, _)) = read_records_from::<R, _>(bytes, "prop.csv", Mode::Strict) {
        let lenient = read_records_from::<R, _>(bytes, "prop.csv", Mode::Lenient);
        let bits = |rows: &[R]| -> Vec<(i64, Vec<u64>)> {
            rows.iter()
                .map(|r| {
                    (
                        r.time_ns(),
                        r.floats().iter().map(|(_, v)| v.to_bits()).collect(),
                    )
                })
                .collect()
        };
        match lenient {
            Ok((rows, report)) => {
                assert_eq!(bits(&rows), bits(&strict));
                assert_eq!(report.rows_skipped, 0);
            }
            Err(e) => panic!("strict read succeeded but lenient failed: {e}"),
        }
    }
}

fn check_report(report: &ReadReport, returned: usize, mode: Mode) {
    assert_eq!(report.rows_read, returned as u64);
    assert!(report.first_errors.len() <= MAX_KEPT_ERRORS);
    assert_eq!(
        report.skipped_by_reason.values().sum::<u64>(),
        report.rows_skipped
    );
    assert_eq!(
        report.first_errors.len() as u64,
        report.rows_skipped.min(MAX_KEPT_ERRORS as u64)
    );
    assert!(
        report
            .first_errors
            .iter()
            .all(|e| matches!(e, CsvError::Row { line, .. } if *line >= 2))
    );
    if mode == Mode::Strict {
        assert_eq!(report.rows_skipped, 0);
    }
}

fn check_all_types(bytes: &[u8]) {
    check_read::<RadarObject>(bytes);
    check_read::<LidarDetection>(bytes);
    check_read::<CvPose>(bytes);
    check_read::<TargetFix>(bytes);
}

/// One field's text: mostly plausible numbers, plus the things that break parsers.
fn token() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        4 => any::<i64>().prop_map(|v| v.to_string().into_bytes()),
        4 => any::<f64>().prop_map(|v| v.to_string().into_bytes()),
        2 => (0u32..1000).prop_map(|v| v.to_string().into_bytes()),
        1 => Just(b"NaN".to_vec()),
        1 => Just(b"-inf".to_vec()),
        1 => Just(Vec::new()),
        1 => Just(b"  12 ".to_vec()),
        1 => Just(b"\"3.5\"".to_vec()),
        1 => Just(b"\"a,\n\"\"b\"".to_vec()),
        1 => Just(b"\"unterminated".to_vec()),
        1 => Just(b"0x1f".to_vec()),
        1 => Just(b"\xEF\xBB\xBF".to_vec()),
        1 => proptest::collection::vec(any::<u8>(), 0..6),
    ]
}

/// A field that parses as any column's type (small non-negative integers), or now and then a
/// float or a non-finite value.
fn numeric_token() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        8 => (0u32..1000).prop_map(|v| v.to_string().into_bytes()),
        1 => (-1e3..1e3f64).prop_map(|v| v.to_string().into_bytes()),
        1 => Just(b"inf".to_vec()),
    ]
}

/// A row and a line ending: either 0..10 arbitrary tokens, or 6 or 7 (the column counts of the
/// record types) mostly valid numbers, so that rows get accepted as well as rejected.
fn row() -> impl Strategy<Value = Vec<u8>> {
    let fields = prop_oneof![
        proptest::collection::vec(token(), 0..10),
        proptest::collection::vec(numeric_token(), 6..=7),
    ];
    (
        fields,
        prop_oneof![Just(&b"\n"[..]), Just(&b"\r\n"[..]), Just(&b""[..])],
    )
        .prop_map(|(fields, end)| {
            let mut out = fields.join(&b","[..]);
            out.extend_from_slice(end);
            out
        })
}

/// A valid header for `R` (columns permuted by `order`) followed by random rows.
fn text_with_header<R: Record>(order: &[usize], rows: &[Vec<u8>]) -> Vec<u8> {
    let mut columns: Vec<&str> = R::COLUMNS.to_vec();
    for (i, &j) in order.iter().enumerate() {
        let (i, j) = (i % columns.len(), j % columns.len());
        columns.swap(i, j);
    }
    let mut out = columns.join(",").into_bytes();
    out.push(b'\n');
    for row in rows {
        out.extend_from_slice(row);
        if !row.ends_with(b"\n") {
            out.push(b'\n');
        }
    }
    out
}

fn finite() -> impl Strategy<Value = f64> {
    use proptest::num::f64::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
    prop_oneof![
        3 => POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO,
        1 => -180.0..180.0f64,
        1 => Just(-0.0),
        1 => Just(0.1 + 0.2),
    ]
}

/// Non-decreasing times: a start and non-negative steps (zero steps are shared scan times).
fn times(len: usize) -> impl Strategy<Value = Vec<i64>> {
    (
        any::<i64>(),
        proptest::collection::vec(prop_oneof![Just(0u64), 0u64..200_000_000], len),
    )
        .prop_map(|(start, steps)| {
            let mut t = start;
            steps
                .into_iter()
                .map(|s| {
                    t = t.saturating_add_unsigned(s);
                    t
                })
                .collect()
        })
}

fn radar_rows() -> impl Strategy<Value = Vec<RadarObject>> {
    (0usize..40).prop_flat_map(|n| {
        (
            times(n),
            proptest::collection::vec((any::<u32>(), finite(), finite(), finite(), finite()), n),
        )
            .prop_map(|(ts, vals)| {
                ts.into_iter()
                    .zip(vals)
                    .map(|(t, (id, a, b, c, d))| RadarObject {
                        t_radar_ns: t,
                        object_id: id,
                        lat_deg: a,
                        lon_deg: b,
                        speed_mps: c,
                        heading_deg: d,
                    })
                    .collect()
            })
    })
}

/// Up to 39 rows on non-decreasing times, each built by `row` from its time and `floats` finite
/// values (the row types whose other columns are all floating-point).
fn rows_of<R: std::fmt::Debug>(
    floats: usize,
    row: fn(i64, &[f64]) -> R,
) -> impl Strategy<Value = Vec<R>> {
    (0usize..40).prop_flat_map(move |n| {
        (
            times(n),
            proptest::collection::vec(proptest::collection::vec(finite(), floats), n),
        )
            .prop_map(move |(ts, vals)| ts.into_iter().zip(vals).map(|(t, v)| row(t, &v)).collect())
    })
}

fn lidar_rows() -> impl Strategy<Value = Vec<LidarDetection>> {
    rows_of(6, |t, v| LidarDetection {
        t_ns: t,
        x_m: v[0],
        y_m: v[1],
        yaw_rad: v[2],
        length_m: v[3],
        width_m: v[4],
        confidence: v[5],
    })
}

fn cv_rows() -> impl Strategy<Value = Vec<CvPose>> {
    rows_of(5, |t, v| CvPose {
        t_ns: t,
        lat_deg: v[0],
        lon_deg: v[1],
        alt_m: v[2],
        heading_deg: v[3],
        speed_mps: v[4],
    })
}

fn target_rows() -> impl Strategy<Value = Vec<TargetFix>> {
    rows_of(5, |t, v| TargetFix {
        t_ns: t,
        lat_deg: v[0],
        lon_deg: v[1],
        alt_m: v[2],
        vel_east_mps: v[3],
        vel_north_mps: v[4],
    })
}

/// Writes `rows`, reads them back strictly, and compares bit for bit.
fn round_trip<R: Record + PartialEq + std::fmt::Debug>(rows: &[R]) -> Result<(), TestCaseError> {
    let mut text = Vec::new();
    write_records_to(&mut text, rows).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let (back, report) = read_records_from::<R, _>(text.as_slice(), "rt.csv", Mode::Strict)
        .map_err(|e| TestCaseError::fail(e.to_string()))?;
    prop_assert_eq!(&back, &rows.to_vec());
    for (a, b) in rows.iter().zip(&back) {
        let bits = |r: &R| -> Vec<u64> { r.floats().iter().map(|(_, v)| v.to_bits()).collect() };
        prop_assert_eq!(bits(a), bits(b));
    }
    prop_assert_eq!(report.rows_read, rows.len() as u64);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        check_all_types(&bytes);
    }

    #[test]
    fn valid_header_random_rows_never_panic(
        order in proptest::collection::vec(0usize..8, 0..8),
        rows in proptest::collection::vec(row(), 0..30),
    ) {
        check_read::<RadarObject>(&text_with_header::<RadarObject>(&order, &rows));
        check_read::<LidarDetection>(&text_with_header::<LidarDetection>(&order, &rows));
        check_read::<CvPose>(&text_with_header::<CvPose>(&order, &rows));
        check_read::<TargetFix>(&text_with_header::<TargetFix>(&order, &rows));
    }

    #[test]
    fn round_trip_radar(rows in radar_rows()) {
        round_trip(&rows)?;
    }

    #[test]
    fn round_trip_lidar(rows in lidar_rows()) {
        round_trip(&rows)?;
    }

    #[test]
    fn round_trip_cv_pose(rows in cv_rows()) {
        round_trip(&rows)?;
    }

    #[test]
    fn round_trip_target_fix(rows in target_rows()) {
        round_trip(&rows)?;
    }
}
