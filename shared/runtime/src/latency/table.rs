//! The percentile table a process prints on exit ([`LatencySet::table`]).

use super::{LatencySet, NS_PER_US};

impl LatencySet {
    /// The percentile table printed on exit.
    ///
    /// A header row with units, then one row per metric: name (left-aligned), count, p50, p90,
    /// p99, p99.9 and max, in microseconds with 1 decimal, right-aligned in 10 columns
    /// (e.g. `"      12.3"`). Columns are separated by at least one space.
    pub fn table(&self) -> String {
        let width = self
            .metrics
            .iter()
            .map(|m| m.name.chars().count())
            .chain(std::iter::once(HEADER.chars().count()))
            .max()
            .unwrap_or(0);
        // The unit once, in the first column's header, as `roadfuse bench` prints it.
        let mut out = format!(
            "{HEADER:<width$} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}\n",
            "count", "p50", "p90", "p99", "p99.9", "max"
        );
        for m in &self.metrics {
            let s = m.summary();
            out.push_str(&format!(
                "{:<width$} {:>10} {:>10.1} {:>10.1} {:>10.1} {:>10.1} {:>10.1}\n",
                m.name,
                s.count,
                ns_to_us(s.p50_ns),
                ns_to_us(s.p90_ns),
                ns_to_us(s.p99_ns),
                ns_to_us(s.p999_ns),
                ns_to_us(s.max_ns),
            ));
        }
        out
    }
}

/// The first column's header: the metric, and the unit of every figure in the row.
const HEADER: &str = "metric [µs]";

fn ns_to_us(ns: u64) -> f64 {
    ns as f64 / NS_PER_US
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_has_one_row_per_metric_with_count_and_p50() {
        let mut set = LatencySet::new(&["update_loop", "transport radar-1"]);
        for us in 1..=100_i64 {
            set.metric_mut(0).record(us * 1_000);
        }
        set.metric_mut(1).record(12_300);
        set.metric_mut(1).record(12_300);
        let table = set.table();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 3, "{table}");
        assert!(lines[0].starts_with("metric [µs]"), "{table}");
        assert!(
            lines[0].contains("p50") && lines[0].contains("max") && !lines[0].contains("[us]"),
            "{table}"
        );
        for (line, m) in lines[1..].iter().zip(set.metrics()) {
            assert!(line.starts_with(m.name()), "{table}");
            // The six numeric columns are the last ones (names may contain spaces).
            let cols: Vec<&str> = line.split_whitespace().rev().take(6).collect();
            let s = m.summary();
            assert_eq!(cols[5], s.count.to_string(), "{table}");
            assert_eq!(
                cols[4],
                format!("{:.1}", s.p50_ns as f64 / 1000.0),
                "{table}"
            );
        }
        // p50 of 1..=100 µs: the 50th value, 50_000 ns, lies in the 32-ns-wide bucket
        // [49_984, 50_015]; 12_300 ns in the 8-ns-wide bucket [12_296, 12_303].
        assert!(lines[1].contains("      50.0 "), "{table}");
        assert!(lines[2].contains("      12.3 "), "{table}");
    }
}
