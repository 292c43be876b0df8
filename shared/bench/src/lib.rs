//! `roadfuse-bench`: the latency benchmarks a user runs on their own roadside unit, as a
//! library. Each harness takes a plain option struct and hooks (stop, progress) and returns a
//! typed report, with its text rendering beside it; the command line (`roadfuse bench …`) parses
//! the flags into the options and prints.
//!
//! - [`pipeline`]: the real processes (synthetic drivers, tracker, a probe on the tracks
//!   service), with the transport per sensor, scheduler wait, update loop and end-to-end
//!   percentiles, CPU time per process and the loss/late counters;
//! - [`transport`]: one-way latency and round trip of a `DetectionFrame` between two processes
//!   over raw iceoryx2, roadfuse's layer, a crossbeam channel and UDP loopback, in one harness;
//! - [`scaling`]: `Tracker::step` cost as tracks and detections grow.

pub mod pipeline;
pub mod scaling;
pub mod transport;

use hdrhistogram::Histogram;

/// `report` as pretty JSON with `provenance` (the build, the command line, the date and the
/// machine when the benchmark started: [`Provenance::at_start`]) added at its top level.
///
/// [`Provenance::at_start`]: roadfuse_runtime::provenance::Provenance::at_start
pub fn json_with_provenance(report: &impl serde::Serialize) -> serde_json::Result<String> {
    let mut v = serde_json::to_value(report)?;
    if let serde_json::Value::Object(m) = &mut v {
        m.insert(
            "provenance".into(),
            serde_json::to_value(roadfuse_runtime::provenance::Provenance::at_start())?,
        );
    }
    serde_json::to_string_pretty(&v)
}

/// `h`'s percentile distribution as `(percentile, µs)` points (HdrHistogram's iteration, 5
/// ticks per half distance), up to the percentile its sample count resolves: with n samples
/// the largest value is the 100·(1 − 1/n) percentile, so the curve ends there at the maximum
/// instead of running on to 99.9999 % on the same sample.
pub fn resolved_percentiles(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    let n = h.len();
    if n == 0 {
        return Vec::new();
    }
    let top = 1.0 - 1.0 / n as f64;
    let mut pts: Vec<(f64, f64)> = h
        .iter_quantiles(5)
        .map(|v| (v.quantile_iterated_to(), v.value_iterated_to()))
        .take_while(|&(q, _)| q < top)
        .map(|(q, v)| (q * 100.0, v as f64 / 1000.0))
        .collect();
    pts.push((top * 100.0, h.max() as f64 / 1000.0));
    pts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentile_curves_end_at_the_resolution_of_their_sample_count() {
        // 101 samples, 1..=101 µs: the maximum is the 100·(1 − 1/101) ≈ 99.01 percentile, so
        // nothing is drawn beyond it (before: lines to 99.9999 % on the same sample).
        let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).expect("bounds");
        for v in 1..=101u64 {
            h.record(v * 1000).expect("in range");
        }
        let pts = resolved_percentiles(&h);
        let &(p_last, v_last) = pts.last().expect("points");
        assert!((p_last - 100.0 * 100.0 / 101.0).abs() < 1e-9, "{p_last}");
        assert!((v_last - h.max() as f64 / 1000.0).abs() < 1e-9, "{v_last}");
        assert!(pts.iter().all(|&(p, _)| p <= p_last), "{pts:?}");
        assert!(
            pts.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 <= w[1].1),
            "{pts:?}"
        );
        // Iteration starts at the minimum, and the median sample is on the curve.
        assert!(pts[0].0 < 1.0 && (pts[0].1 - 1.0).abs() < 0.01, "{pts:?}");
        assert!(resolved_percentiles(&Histogram::<u64>::new(3).expect("empty")).is_empty());
        let mut one = Histogram::<u64>::new(3).expect("one");
        one.record(7).expect("in range");
        assert_eq!(
            resolved_percentiles(&one),
            [(0.0, one.max() as f64 / 1000.0)]
        );
    }
}
