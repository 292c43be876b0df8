//! Property tests of the typed track log (`roadfuse_data::track_record`): the writer produces
//! exactly the line the tracker node has always written (the columns of the header, each value
//! in Rust's `Display` form), reading written rows back gives them bit for bit, and reading any
//! bytes never panics.

use proptest::prelude::*;
use roadfuse_data::track_record::{
    TRACK_LOG_HEADER, TrackRecord, TrackRecordError, read_track_log, records,
};
use roadfuse_wire::TrackStatus;

/// Any f64, non-finite and subnormal included.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => proptest::num::f64::ANY,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-0.0),
    ]
}

fn any_record() -> impl Strategy<Value = TrackRecord> {
    (
        (any::<u64>(), any::<i64>(), any::<u64>(), any::<bool>()),
        proptest::collection::vec(any_f64(), 8),
        (any::<u32>(), any::<u32>()),
    )
        .prop_map(
            |((step, stamp_ns, id, confirmed), f, (hits, misses))| TrackRecord {
                step,
                stamp_ns,
                id,
                x_m: f[0],
                y_m: f[1],
                v_mps: f[2],
                yaw_rad: f[3],
                yaw_rate_radps: f[4],
                status: if confirmed {
                    TrackStatus::Confirmed
                } else {
                    TrackStatus::Tentative
                },
                hits,
                misses,
                p_xx_m2: f[5],
                p_xy_m2: f[6],
                p_yy_m2: f[7],
            },
        )
}

/// The line as the tracker node formatted it before the typed record existed.
fn legacy_line(r: &TrackRecord) -> String {
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
        r.step,
        r.stamp_ns,
        r.id,
        r.x_m,
        r.y_m,
        r.v_mps,
        r.yaw_rad,
        r.yaw_rate_radps,
        if r.status == TrackStatus::Confirmed {
            "confirmed"
        } else {
            "tentative"
        },
        r.hits,
        r.misses,
        r.p_xx_m2,
        r.p_xy_m2,
        r.p_yy_m2
    )
}

/// The values' bits (NaN payloads aside: the log writes every NaN as `NaN`).
fn bits(r: &TrackRecord) -> Vec<u64> {
    let floats = [
        r.x_m,
        r.y_m,
        r.v_mps,
        r.yaw_rad,
        r.yaw_rate_radps,
        r.p_xx_m2,
        r.p_xy_m2,
        r.p_yy_m2,
    ];
    let mut out = vec![
        r.step,
        r.stamp_ns as u64,
        r.id,
        u64::from(r.hits),
        u64::from(r.misses),
    ];
    out.push(r.status as u64);
    out.extend(
        floats
            .iter()
            .map(|v| if v.is_nan() { u64::MAX } else { v.to_bits() }),
    );
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn writes_the_legacy_line_and_reads_it_back(rows in proptest::collection::vec(any_record(), 0..20)) {
        let mut log = format!("{TRACK_LOG_HEADER}\n");
        for r in &rows {
            let mut line = String::new();
            r.write_line(&mut line).expect("write");
            prop_assert_eq!(&line, &legacy_line(r));
            log.push_str(&line);
        }
        let back = read_track_log(log.as_bytes()).expect("read");
        prop_assert_eq!(back.len(), rows.len());
        for (a, b) in back.iter().zip(&rows) {
            prop_assert_eq!(bits(a), bits(b));
        }
    }

    #[test]
    fn reading_any_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = read_track_log(&bytes);
        // The same bytes after a valid header reach the line parser.
        let mut log = format!("{TRACK_LOG_HEADER}\n").into_bytes();
        log.extend_from_slice(&bytes);
        let all: Vec<_> = records(&log).collect();
        // Only the last item can be an error.
        for r in all.iter().rev().skip(1) {
            prop_assert!(r.is_ok());
        }
    }

    #[test]
    fn a_damaged_line_is_an_error_naming_its_line(
        rows in proptest::collection::vec(any_record(), 1..8),
        pick in any::<prop::sample::Index>(),
        cut in any::<prop::sample::Index>(),
    ) {
        let lines: Vec<String> = rows.iter().map(legacy_line).collect();
        let k = pick.index(lines.len());
        // Cut the chosen line just before one of its commas: it loses fields.
        let commas: Vec<usize> = lines[k].match_indices(',').map(|(i, _)| i).collect();
        let at = commas[cut.index(commas.len())];
        let mut log = format!("{TRACK_LOG_HEADER}\n");
        for (i, l) in lines.iter().enumerate() {
            if i == k {
                log.push_str(&l[..at]);
                log.push('\n');
            } else {
                log.push_str(l);
            }
        }
        match read_track_log(log.as_bytes()) {
            Err(TrackRecordError::FieldCount { line, found }) => {
                prop_assert_eq!(line, k as u64 + 2);
                prop_assert!(found < 14);
            }
            other => prop_assert!(false, "{other:?}"),
        }
    }
}
