//! Localization metrics (paper, "Evaluation Procedure" and Results): per segment, RMSE and MAE
//! over matched samples, match rate = matched / samples, drop rate = 1 − match rate; averaged
//! over segments with the standard deviation of the per-segment RMSE (the paper's primary
//! reporting format, which weights each segment equally), pooled over all samples, and per
//! motion bin.

use serde::Serialize;

use crate::matching::Match;

/// Metrics of a set of matched samples.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Metrics {
    /// Reference samples.
    pub samples: usize,
    /// Samples with a matched track.
    pub matched: usize,
    /// Root mean square position error over matched samples, m (NaN when none matched).
    pub rmse_m: f64,
    /// Mean absolute position error over matched samples, m (NaN when none matched).
    pub mae_m: f64,
    /// matched / samples (NaN when no samples).
    pub match_rate: f64,
    /// 1 − match rate.
    pub drop_rate: f64,
}

impl Metrics {
    /// Metrics of `samples` (optionally only those in motion bin `bin`).
    pub fn of(samples: &[Match], bin: Option<usize>) -> Self {
        let (mut n, mut k, mut sq, mut abs) = (0usize, 0usize, 0.0, 0.0);
        for s in samples.iter().filter(|s| bin.is_none_or(|b| s.bin == b)) {
            n += 1;
            if let Some((_, dx, dy)) = s.track {
                let d2 = dx * dx + dy * dy;
                k += 1;
                sq += d2;
                abs += d2.sqrt();
            }
        }
        let rate = if n == 0 {
            f64::NAN
        } else {
            k as f64 / n as f64
        };
        Self {
            samples: n,
            matched: k,
            rmse_m: if k == 0 {
                f64::NAN
            } else {
                (sq / k as f64).sqrt()
            },
            mae_m: if k == 0 { f64::NAN } else { abs / k as f64 },
            match_rate: rate,
            drop_rate: 1.0 - rate,
        }
    }
}

/// One segment's metrics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentMetrics {
    /// Segment label (e.g. `run07/approach`).
    pub label: String,
    /// All samples.
    pub overall: Metrics,
    /// Per motion bin: stationary, slow, moving.
    pub bins: [Metrics; 3],
}

/// Metrics of one segment's matches.
pub fn segment_metrics(label: &str, samples: &[Match]) -> SegmentMetrics {
    SegmentMetrics {
        label: label.to_owned(),
        overall: Metrics::of(samples, None),
        bins: [0, 1, 2].map(|b| Metrics::of(samples, Some(b))),
    }
}

/// Metrics over many segments.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    /// Segments aggregated.
    pub segments: usize,
    /// Mean over segments of the per-segment RMSE, m (segments without a match are left out).
    pub rmse_mean_m: f64,
    /// Population standard deviation of the per-segment RMSE, m.
    pub rmse_std_m: f64,
    /// Mean over segments of the per-segment MAE, m.
    pub mae_mean_m: f64,
    /// Mean over segments of the match rate.
    pub match_rate_mean: f64,
    /// Mean over segments of the drop rate.
    pub drop_rate_mean: f64,
    /// All samples of all segments together.
    pub pooled: Metrics,
    /// The pooled samples per motion bin (stationary, slow, moving): the paper's
    /// motion-conditioned figures.
    pub pooled_bins: [Metrics; 3],
}

fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let m = xs.iter().sum::<f64>() / n;
    (
        m,
        (xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt(),
    )
}

/// Averages per-segment metrics (the paper's primary figure) and pools the samples.
pub fn aggregate(segments: &[(SegmentMetrics, &[Match])]) -> Aggregate {
    let with = |f: fn(&Metrics) -> f64| -> Vec<f64> {
        segments
            .iter()
            .map(|(m, _)| f(&m.overall))
            .filter(|v| v.is_finite())
            .collect()
    };
    let (rmse_mean_m, rmse_std_m) = mean_std(&with(|m| m.rmse_m));
    let pooled: Vec<Match> = segments
        .iter()
        .flat_map(|(_, s)| s.iter().copied())
        .collect();
    Aggregate {
        segments: segments.len(),
        rmse_mean_m,
        rmse_std_m,
        mae_mean_m: mean_std(&with(|m| m.mae_m)).0,
        match_rate_mean: mean_std(&with(|m| m.match_rate)).0,
        drop_rate_mean: mean_std(&with(|m| m.drop_rate)).0,
        pooled: Metrics::of(&pooled, None),
        pooled_bins: [0, 1, 2].map(|b| Metrics::of(&pooled, Some(b))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(bin: usize, err: Option<(f64, f64)>) -> Match {
        Match {
            t_ns: 0,
            bin,
            track: err.map(|(dx, dy)| (1, dx, dy)),
        }
    }

    #[test]
    fn rmse_mae_and_rates_by_hand() {
        // Errors 3-4-5 (5 m) and 0.6-0.8 (1 m), one miss:
        // RMSE = sqrt((25 + 1) / 2) = sqrt(13); MAE = (5 + 1) / 2 = 3; match 2/3.
        let s = [m(2, Some((3.0, 4.0))), m(2, Some((0.6, 0.8))), m(0, None)];
        let x = Metrics::of(&s, None);
        assert_eq!((x.samples, x.matched), (3, 2));
        assert!((x.rmse_m - 13f64.sqrt()).abs() < 1e-12);
        assert!((x.mae_m - 3.0).abs() < 1e-12);
        assert!((x.match_rate - 2.0 / 3.0).abs() < 1e-12);
        assert!((x.drop_rate - 1.0 / 3.0).abs() < 1e-12);
        let seg = segment_metrics("a", &s);
        assert_eq!(seg.bins[0].samples, 1);
        assert_eq!(seg.bins[0].matched, 0);
        assert!(seg.bins[0].rmse_m.is_nan());
        assert_eq!(seg.bins[2].matched, 2);
        assert_eq!(seg.bins[1].samples, 0);
    }

    #[test]
    fn averaged_over_segments_differs_from_pooled() {
        // Segment A: 1 sample, error 3 m. Segment B: 3 samples, error 1 m each.
        // Averaged RMSE = (3 + 1) / 2 = 2, std = 1; pooled RMSE = sqrt((9 + 3) / 4) = sqrt(3).
        let a = [m(2, Some((3.0, 0.0)))];
        let b = [m(2, Some((1.0, 0.0))); 3];
        let agg = aggregate(&[
            (segment_metrics("a", &a), &a[..]),
            (segment_metrics("b", &b), &b[..]),
        ]);
        assert_eq!(agg.segments, 2);
        assert!((agg.rmse_mean_m - 2.0).abs() < 1e-12);
        assert!((agg.rmse_std_m - 1.0).abs() < 1e-12);
        assert!((agg.pooled.rmse_m - 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(agg.pooled_bins[2].matched, 4);
        assert_eq!(agg.pooled_bins[0].samples, 0);
        assert!((agg.match_rate_mean - 1.0).abs() < 1e-12);
    }
}
