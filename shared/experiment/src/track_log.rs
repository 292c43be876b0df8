//! Reading the tracker's track log back for scoring: the confirmed tracks per step stamp.
//!
//! This parses the CSV by hand (columns 1–4: stamp, id, x, y); it is one function on purpose,
//! to be replaced by the typed track-log record of `roadfuse-data` when that lands.

use std::collections::BTreeMap;

use roadfuse_eval::TrackPoint;

use crate::{ExperimentError, Result};

/// Confirmed tracks per step stamp, parsed back from a track log (header line first).
pub fn tracks_by_step(log: &[u8]) -> Result<BTreeMap<i64, Vec<TrackPoint>>> {
    let text = std::str::from_utf8(log).map_err(|e| ExperimentError::TrackLog {
        context: "track log is not UTF-8".into(),
        source: Some(Box::new(e)),
    })?;
    let mut out: BTreeMap<i64, Vec<TrackPoint>> = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let field = |k: usize| {
            f.get(k).copied().ok_or_else(|| ExperimentError::TrackLog {
                context: format!("track log line {}: field {k} missing", i + 1),
                source: None,
            })
        };
        let bad = |e: Box<dyn std::error::Error + Send + Sync>| ExperimentError::TrackLog {
            context: format!("track log line {}", i + 1),
            source: Some(e),
        };
        let stamp: i64 = field(1)?.parse().map_err(|e| bad(Box::new(e)))?;
        let id: u64 = field(2)?.parse().map_err(|e| bad(Box::new(e)))?;
        let x: f64 = field(3)?.parse().map_err(|e| bad(Box::new(e)))?;
        let y: f64 = field(4)?.parse().map_err(|e| bad(Box::new(e)))?;
        out.entry(stamp)
            .or_default()
            .push(TrackPoint { id, x_m: x, y_m: y });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_rows_by_stamp_and_names_the_bad_line() {
        let log = b"seq,stamp,id,x,y\n0,100,1,1.5,2.5\n1,100,2,3,4\n2,200,1,5,6\n";
        let t = tracks_by_step(log).expect("parses");
        assert_eq!(t.len(), 2);
        assert_eq!(t[&100].len(), 2);
        assert_eq!(
            (t[&200][0].id, t[&200][0].x_m, t[&200][0].y_m),
            (1, 5.0, 6.0)
        );
        let e = tracks_by_step(b"h\n0,100,1,x,2\n").expect_err("bad x");
        assert_eq!(e.to_string(), "track log line 2");
        let e = tracks_by_step(b"h\n0,100\n").expect_err("short row");
        assert_eq!(e.to_string(), "track log line 2: field 2 missing");
    }
}
