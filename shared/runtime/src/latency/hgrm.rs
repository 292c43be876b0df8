//! `.hgrm` percentile distributions: written in the format of the reference
//! `outputPercentileDistribution` ([`LatencySet::write_hgrm`]) for the standard plotter, and
//! read back ([`read_hgrm`]).

use std::io;
use std::path::{Path, PathBuf};

use hdrhistogram::Histogram;

use super::{HGRM_TICKS_PER_HALF_DISTANCE, LatencySet, NS_PER_US, invalid_data};

impl LatencySet {
    /// Writes per metric `<dir>/<file_stem>.hgrm` (see [`LatencySet::file_stems`]): the
    /// HdrHistogram percentile distribution in the format of the reference
    /// `outputPercentileDistribution` (5 ticks per half distance, values in microseconds),
    /// readable by the standard plotter. Creates `dir` if needed. Returns the paths written.
    pub fn write_hgrm(&self, dir: &Path) -> io::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir)?;
        let mut paths = Vec::with_capacity(self.metrics.len());
        for (m, stem) in self.metrics.iter().zip(self.file_stems()) {
            let path = dir.join(format!("{stem}.hgrm"));
            let text = percentile_distribution(
                &m.histogram,
                HGRM_TICKS_PER_HALF_DISTANCE,
                NS_PER_US,
                "us",
            );
            std::fs::write(&path, text)?;
            paths.push(path);
        }
        Ok(paths)
    }
}

/// The reference `outputPercentileDistribution` text (non-CSV), values divided by `scale`.
fn percentile_distribution(
    h: &Histogram<u64>,
    ticks_per_half_distance: u32,
    scale: f64,
    unit: &str,
) -> String {
    let mut out = format!(
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let mut total_count: u64 = 0;
    for v in h.iter_quantiles(ticks_per_half_distance) {
        total_count = total_count.saturating_add(v.count_since_last_iteration());
        let value = v.value_iterated_to() as f64 / scale;
        let percentile = v.quantile_iterated_to();
        #[allow(clippy::float_cmp)] // the reference compares against exactly 100 %
        let last = percentile == 1.0;
        if last {
            out.push_str(&format!(
                "{value:12.3} {percentile:2.12} {total_count:10}\n"
            ));
        } else {
            let inverse = 1.0 / (1.0 - percentile);
            out.push_str(&format!(
                "{value:12.3} {percentile:2.12} {total_count:10} {inverse:14.2}\n"
            ));
        }
    }
    out.push_str(&format!(
        "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]\n",
        h.mean() / scale,
        h.stdev() / scale
    ));
    out.push_str(&format!(
        "#[Max     = {:12.3}, Total count    = {:12}]\n",
        h.max() as f64 / scale,
        h.len()
    ));
    out.push_str(&format!(
        "#[Buckets = {:12}, SubBuckets     = {:12}]\n",
        h.buckets(),
        sub_bucket_count(h.sigfig())
    ));
    // The unit of the Value column and the footers, a footer line of its own after the
    // reference's (readers skip `#[` lines they do not know).
    out.push_str(&format!("#[Unit    = {:>12}]\n", unit));
    out
}

/// The reference's `subBucketCount`: `2^ceil(log2(2 * 10^sigfig))`, at least 2.
fn sub_bucket_count(sigfig: u8) -> u64 {
    (2 * 10_u64.pow(u32::from(sigfig)))
        .next_power_of_two()
        .max(2)
}

/// A `.hgrm` file read back by [`read_hgrm`].
#[derive(Debug, Clone, PartialEq)]
pub struct Hgrm {
    /// The percentile rows: (value in µs, percentile in 0..=1, total count up to the value).
    pub rows: Vec<(f64, f64, u64)>,
    /// The footer's mean, in µs.
    pub mean_us: f64,
    /// The footer's max, in µs.
    pub max_us: f64,
    /// The footer's total count.
    pub total_count: u64,
}

/// Reads back a `.hgrm` percentile distribution (as written by [`LatencySet::write_hgrm`] or any
/// reference implementation's non-CSV output).
///
/// # Errors
/// I/O errors, and `InvalidData` naming the line number for malformed content: a missing header,
/// a row that does not have 3 or 4 numeric fields or whose percentile is outside 0..=1, a
/// malformed footer line, or a missing `Mean`, `Max` or `Total count` footer.
pub fn read_hgrm(path: &Path) -> io::Result<Hgrm> {
    let text = std::fs::read_to_string(path)?;
    let mut rows = Vec::new();
    let mut header_seen = false;
    let mut mean_us = None;
    let mut max_us = None;
    let mut total_count = None;
    let mut last_line = 0;
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        last_line = n;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if !header_seen {
            if line.split_whitespace().next() != Some("Value") {
                return Err(invalid_data(
                    path,
                    n,
                    "expected the `Value Percentile ...` header",
                ));
            }
            header_seen = true;
            continue;
        }
        if let Some(footer) = line.strip_prefix("#[") {
            let footer = footer
                .strip_suffix(']')
                .ok_or_else(|| invalid_data(path, n, "footer line does not end with `]`"))?;
            for field in footer.split(',') {
                let (key, value) = field
                    .split_once('=')
                    .ok_or_else(|| invalid_data(path, n, format!("footer field `{field}`")))?;
                let (key, value) = (key.trim(), value.trim());
                let bad = || invalid_data(path, n, format!("footer {key} value `{value}`"));
                match key {
                    "Mean" => mean_us = Some(value.parse::<f64>().map_err(|_| bad())?),
                    "Max" => max_us = Some(value.parse::<f64>().map_err(|_| bad())?),
                    "Total count" => total_count = Some(value.parse::<u64>().map_err(|_| bad())?),
                    _ => {}
                }
            }
            continue;
        }
        if line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        if !(3..=4).contains(&fields.len()) {
            return Err(invalid_data(
                path,
                n,
                format!("expected 3 or 4 fields, found {}", fields.len()),
            ));
        }
        let value: f64 = fields[0]
            .parse()
            .map_err(|_| invalid_data(path, n, format!("value `{}`", fields[0])))?;
        let percentile: f64 = fields[1]
            .parse()
            .map_err(|_| invalid_data(path, n, format!("percentile `{}`", fields[1])))?;
        let count: u64 = fields[2]
            .parse()
            .map_err(|_| invalid_data(path, n, format!("total count `{}`", fields[2])))?;
        if let Some(inv) = fields.get(3) {
            inv.parse::<f64>()
                .map_err(|_| invalid_data(path, n, format!("1/(1-percentile) `{inv}`")))?;
        }
        if !value.is_finite() || !(0.0..=1.0).contains(&percentile) {
            return Err(invalid_data(path, n, "value or percentile out of range"));
        }
        rows.push((value, percentile, count));
    }
    let end = last_line + 1;
    if !header_seen {
        return Err(invalid_data(path, end, "no header (empty file)"));
    }
    Ok(Hgrm {
        rows,
        mean_us: mean_us.ok_or_else(|| invalid_data(path, end, "missing `#[Mean` footer"))?,
        max_us: max_us.ok_or_else(|| invalid_data(path, end, "missing `#[Max` footer"))?,
        total_count: total_count
            .ok_or_else(|| invalid_data(path, end, "missing `Total count` footer"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::latency::Metric;

    #[test]
    fn hgrm_text_follows_the_reference_layout() {
        let mut m = Metric::new("x");
        for v in [1_000_i64, 2_000, 3_000] {
            m.record(v);
        }
        let text = percentile_distribution(m.histogram(), 5, 1000.0, "us");
        // By hand: 1000 and 2000 ns sit in 1-ns buckets, 3000 ns in the 2-ns bucket
        // [3000, 3001] (printed as its top). Iteration levels step by 0.1 up to 0.5, then by 0.05;
        // a level is printed at the first value whose cumulative fraction (1/3, 2/3, 1) reaches
        // it; once the last value is reached the iteration jumps to 1.0, whose row has no
        // 1/(1-p) column. Mean and deviation use bucket medians: 1000, 2000, 3001.
        let expected = [
            "       Value     Percentile TotalCount 1/(1-Percentile)",
            "",
            "       1.000 0.000000000000          1           1.00",
            "       1.000 0.100000000000          1           1.11",
            "       1.000 0.200000000000          1           1.25",
            "       1.000 0.300000000000          1           1.43",
            "       2.000 0.400000000000          2           1.67",
            "       2.000 0.500000000000          2           2.00",
            "       2.000 0.550000000000          2           2.22",
            "       2.000 0.600000000000          2           2.50",
            "       2.000 0.650000000000          2           2.86",
            "       3.001 0.700000000000          3           3.33",
            "       3.001 1.000000000000          3",
            "#[Mean    =        2.000, StdDeviation   =        0.817]",
            "#[Max     =        3.001, Total count    =            3]",
        ];
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[..lines.len() - 2], expected, "{text}");
        assert_eq!(
            lines[lines.len() - 1],
            "#[Unit    =           us]",
            "{text}"
        );
        // The reference's bucketCount for 600 s at 1 ns: 1 + the doublings of 2048 needed to
        // exceed 6e11 (2048 · 2^29 ≈ 1.1e12), i.e. 30; subBucketCount 2^ceil(log2 2000) = 2048.
        assert_eq!(
            lines[lines.len() - 2..],
            [
                "#[Buckets =           30, SubBuckets     =         2048]",
                "#[Unit    =           us]"
            ]
        );
        assert!(text.ends_with("]\n"));
    }
}
