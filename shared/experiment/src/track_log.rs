//! Reading the tracker's track log back for scoring: the confirmed tracks per step stamp,
//! through the typed record of `roadfuse-data` ([`roadfuse_data::track_record`]), whose errors
//! name the line and field.

use std::collections::BTreeMap;

use roadfuse_data::track_record::records;
use roadfuse_eval::TrackPoint;

use crate::{ExperimentError, Result};

/// Confirmed tracks per step stamp, read back from a track log (the node logs only the tracks
/// `Tracker::step` returns, i.e. confirmed ones).
pub fn tracks_by_step(log: &[u8]) -> Result<BTreeMap<i64, Vec<TrackPoint>>> {
    let mut out: BTreeMap<i64, Vec<TrackPoint>> = BTreeMap::new();
    for r in records(log) {
        let r = r.map_err(|e| ExperimentError::TrackLog {
            context: e.to_string(),
            source: None,
        })?;
        out.entry(r.stamp_ns).or_default().push(TrackPoint {
            id: r.id,
            x_m: r.x_m,
            y_m: r.y_m,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use roadfuse_data::track_record::TRACK_LOG_HEADER;

    fn row(step: u64, stamp: i64, id: u64, x: &str, y: &str) -> String {
        format!("{step},{stamp},{id},{x},{y},1,0,0,confirmed,1,0,1,0,1\n")
    }

    #[test]
    fn groups_rows_by_stamp_and_names_the_bad_line() {
        let log = format!(
            "{TRACK_LOG_HEADER}\n{}{}{}",
            row(0, 100, 1, "1.5", "2.5"),
            row(0, 100, 2, "3", "4"),
            row(1, 200, 1, "5", "6")
        );
        let t = tracks_by_step(log.as_bytes()).expect("parses");
        assert_eq!(t.len(), 2);
        assert_eq!(t[&100].len(), 2);
        assert_eq!(
            (t[&200][0].id, t[&200][0].x_m, t[&200][0].y_m),
            (1, 5.0, 6.0)
        );
        let bad = format!("{TRACK_LOG_HEADER}\n{}", row(0, 100, 1, "x", "2"));
        let e = tracks_by_step(bad.as_bytes()).expect_err("bad x");
        assert!(e.to_string().contains("line 2"), "{e}");
        assert!(e.to_string().contains("x_m"), "{e}");
        let short = format!("{TRACK_LOG_HEADER}\n0,100\n");
        let e = tracks_by_step(short.as_bytes()).expect_err("short row");
        assert!(e.to_string().contains("line 2"), "{e}");
    }
}
