//! Axis scales and ticks: maps data values into "plot space" (linear, log10, or the
//! HdrHistogram-style `1/(1−p)` percentile scale), pads data extents into axis ranges, picks
//! labelled major ticks and unlabelled minor ticks, and exposes a finished [`Axis`] to plotters
//! as a coordinate ([`Ranged`]) so the chart API draws the mesh, ticks and labels.
//!
//! Everything here is pure arithmetic on `f64`; it never panics on non-finite input, it reports
//! it (`None` or [`Fail::Input`]).

use std::ops::Range;

use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};

use crate::error::Fail;

/// How data values map onto an axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Scale {
    /// Plot space = data value.
    Linear,
    /// Plot space = `log10(value)`; non-positive values have no position.
    Log10,
    /// Data are percentiles `p` in `[0, 100)`; plot space = `log10(1 / (1 − p/100))`, so
    /// 0 % → 0, 90 % → 1, 99 % → 2, 99.9 % → 3, …  `p ≥ 100` has no position.
    Percentile,
}

impl Scale {
    /// Data value → plot-space coordinate, or `None` when the value cannot be shown on this scale
    /// (non-finite, non-positive on a log axis, outside `[0, 100)` on a percentile axis).
    pub(crate) fn forward(self, v: f64) -> Option<f64> {
        if !v.is_finite() {
            return None;
        }
        let t = match self {
            Scale::Linear => v,
            Scale::Log10 => {
                if v <= 0.0 {
                    return None;
                }
                v.log10()
            }
            Scale::Percentile => {
                if !(0.0..100.0).contains(&v) {
                    return None;
                }
                -(1.0 - v / 100.0).log10()
            }
        };
        t.is_finite().then_some(t)
    }
}

/// A finished axis: range in plot space plus ticks.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Axis {
    /// How data values map onto the axis.
    pub scale: Scale,
    /// Lower end of the axis in plot space.
    pub lo: f64,
    /// Upper end of the axis in plot space (`hi > lo`).
    pub hi: f64,
    /// Labelled ticks: plot-space position and label.
    pub major: Vec<(f64, String)>,
    /// Unlabelled ticks (light grid lines) in plot space.
    pub minor: Vec<f64>,
}

impl Scale {
    /// Plot-space coordinate → data value (inverse of [`Scale::forward`]).
    pub(crate) fn inverse(self, t: f64) -> f64 {
        match self {
            Scale::Linear => t,
            Scale::Log10 => 10f64.powf(t),
            Scale::Percentile => 100.0 * (1.0 - 10f64.powf(-t)),
        }
    }
}

impl Axis {
    /// The label of the major tick at data value `v` (empty if there is none).
    fn label_at(&self, v: f64) -> String {
        let Some(t) = self.scale.forward(v) else {
            return String::new();
        };
        let tol = 1e-6 * (self.hi - self.lo);
        self.major
            .iter()
            .find(|(m, _)| (m - t).abs() <= tol)
            .map(|(_, s)| s.clone())
            .unwrap_or_default()
    }
}

/// The axis as a plotters coordinate: values are data values (percentiles on a percentile
/// axis), key points are the ticks chosen here (bold = labelled majors, light = minors).
impl Ranged for Axis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        // Values without a position (≤ 0 on a log axis) sit at the low end; nothing is ever
        // mapped more than a few plot lengths outside, so no element explodes in size.
        let t = self.scale.forward(*value).unwrap_or(match self.scale {
            Scale::Percentile if *value >= 100.0 => self.hi,
            _ => self.lo,
        });
        let f = ((t - self.lo) / (self.hi - self.lo)).clamp(-4.0, 5.0);
        let f = if f.is_finite() { f } else { 0.0 };
        limit.0 + (f * f64::from(limit.1 - limit.0)).round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor.iter().map(|t| self.scale.inverse(*t)).collect()
        } else {
            self.major
                .iter()
                .map(|(t, _)| self.scale.inverse(*t))
                .collect()
        }
    }

    fn range(&self) -> Range<f64> {
        self.scale.inverse(self.lo)..self.scale.inverse(self.hi)
    }
}

impl ValueFormatter<f64> for Axis {
    fn format(value: &f64) -> String {
        format!("{value}")
    }

    fn format_ext(&self, value: &f64) -> String {
        self.label_at(*value)
    }
}

/// Smallest and largest finite value, if any.
pub(crate) fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Default plot-space range of an axis with no data at all.
pub(crate) fn default_range(scale: Scale) -> (f64, f64) {
    match scale {
        Scale::Linear => (0.0, 1.0),
        Scale::Log10 => (0.0, 1.0),
        Scale::Percentile => (0.0, 3.0),
    }
}

/// Turn a data extent (plot space) into an axis range: pads by `frac` of the span on each side
/// and widens degenerate (zero-width) extents so that a single value sits in the middle.
pub(crate) fn padded(scale: Scale, ext: Option<(f64, f64)>, frac: f64) -> (f64, f64) {
    let Some((lo, hi)) = ext else {
        return default_range(scale);
    };
    if scale == Scale::Percentile {
        // Always start at 0 % and end on the first whole "nines" decade at or above the largest
        // percentile present (never further), at least 90 %.
        let top = (hi - 1e-9).ceil().max(1.0);
        return (0.0, top);
    }
    let span = hi - lo;
    let mag = lo.abs().max(hi.abs());
    if span <= mag * 1e-9 || span <= f64::MIN_POSITIVE {
        let half = match scale {
            Scale::Log10 => 0.5,
            _ => {
                if mag > 0.0 {
                    mag * 0.1
                } else {
                    1.0
                }
            }
        };
        return (lo - half, hi + half);
    }
    (lo - span * frac, hi + span * frac)
}

/// Expand two ranges about their centres so that one plot-space unit spans the same number of
/// pixels on both axes (`w_px`, `h_px`: plot area size).
pub(crate) fn equal_aspect(
    x: (f64, f64),
    y: (f64, f64),
    w_px: f64,
    h_px: f64,
) -> ((f64, f64), (f64, f64)) {
    let (w_px, h_px) = (w_px.max(1.0), h_px.max(1.0));
    let per_px = ((x.1 - x.0) / w_px).max((y.1 - y.0) / h_px);
    let grow = |r: (f64, f64), px: f64| {
        let c = 0.5 * (r.0 + r.1);
        let half = 0.5 * per_px * px;
        (c - half, c + half)
    };
    (grow(x, w_px), grow(y, h_px))
}

/// "Nice" step (1, 2 or 5 × 10^k) no smaller than `raw`.
fn nice_step(raw: f64) -> f64 {
    let e = raw.log10().floor();
    let base = 10f64.powf(e);
    let m = raw / base;
    let n = if m <= 1.0 + 1e-9 {
        1.0
    } else if m <= 2.0 + 1e-9 {
        2.0
    } else if m <= 5.0 + 1e-9 {
        5.0
    } else {
        10.0
    };
    n * base
}

/// Replace ASCII hyphen-minus with a typographic minus sign.
fn typographic_minus(s: String) -> String {
    if s.contains('-') {
        s.replace('-', "\u{2212}")
    } else {
        s
    }
}

/// Format `v` in scientific notation with `decimals` mantissa decimals, trailing zeros trimmed:
/// `1.5e6`, `2e-5`.
fn fmt_sci(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$e}");
    match s.split_once('e') {
        Some((mant, exp)) => {
            let mant = if mant.contains('.') {
                mant.trim_end_matches('0').trim_end_matches('.')
            } else {
                mant
            };
            format!("{mant}e{exp}")
        }
        None => s,
    }
}

/// Label for a linear tick `v` on an axis with tick spacing `step` and largest magnitude `mag`.
fn fmt_linear(v: f64, step: f64, mag: f64) -> String {
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    let s = if !(1e-4..1e6).contains(&mag) {
        if v == 0.0 {
            return "0".to_owned();
        }
        let digits = (mag.log10().floor() - step.log10().floor()).max(0.0) as usize;
        fmt_sci(v, digits.min(12))
    } else {
        let decimals = (-(step.log10() + 1e-9).floor()).clamp(0.0, 12.0) as usize;
        format!("{v:.decimals$}")
    };
    typographic_minus(s)
}

/// Label for `m × 10^e` (m in 1..=9) on a log axis: a plain number, or `10⁻³` / `2×10⁵`.
fn fmt_log(m: u32, e: i32, plain: bool) -> String {
    if plain {
        if e >= 0 {
            let v = f64::from(m) * 10f64.powi(e);
            format!("{v:.0}")
        } else {
            let decimals = e.unsigned_abs() as usize;
            let v = f64::from(m) * 10f64.powi(e);
            format!("{v:.decimals$}")
        }
    } else if m == 1 {
        format!("10{}", superscript(e))
    } else {
        format!("{m}×10{}", superscript(e))
    }
}

/// `e` in superscript digits (`−3` → `⁻³`).
fn superscript(e: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let mut s = String::new();
    if e < 0 {
        s.push('⁻');
    }
    for c in e.unsigned_abs().to_string().chars() {
        s.push(DIGITS[c.to_digit(10).unwrap_or(0) as usize]);
    }
    s
}

/// Label for a whole-decade percentile tick: 0 → `0 %`, 1 → `90 %`, 2 → `99 %`, 3 → `99.9 %`, …
pub(crate) fn percentile_label(decade: u32) -> String {
    match decade {
        0 => "0 %".to_owned(),
        1 => "90 %".to_owned(),
        2 => "99 %".to_owned(),
        n => format!("99.{} %", "9".repeat(n as usize - 2)),
    }
}

/// Build an axis over `[lo, hi]` (plot space) that is `len_px` logical pixels long, aiming for
/// roughly one labelled tick per `spacing_px`.
pub(crate) fn build(
    scale: Scale,
    lo: f64,
    hi: f64,
    len_px: f64,
    spacing_px: f64,
) -> Result<Axis, Fail> {
    let span = hi - lo;
    if !lo.is_finite() || !hi.is_finite() || !span.is_finite() || span <= 0.0 {
        return Err(Fail::Input(format!(
            "axis range [{lo}, {hi}] cannot be drawn (values too large or degenerate)"
        )));
    }
    let target = (len_px / spacing_px).clamp(2.0, 12.0);
    let (major, minor) = match scale {
        Scale::Linear => (linear_ticks(lo, hi, target), Vec::new()),
        Scale::Log10 => log_ticks(lo, hi, len_px, spacing_px, target),
        Scale::Percentile => percentile_ticks(lo, hi, len_px),
    };
    Ok(Axis {
        scale,
        lo,
        hi,
        major,
        minor,
    })
}

/// Nice linear ticks within `[lo, hi]`.
fn linear_ticks(lo: f64, hi: f64, target: f64) -> Vec<(f64, String)> {
    let mut step = nice_step((hi - lo) / target);
    if !(step.is_finite() && step > 0.0) {
        return Vec::new();
    }
    // Guard against absurd tick counts (e.g. when the span is tiny relative to the magnitude).
    while (hi - lo) / step > 50.0 {
        step = nice_step(step * 1.5);
    }
    let mag = lo.abs().max(hi.abs());
    let i0 = (lo / step - 1e-9).ceil();
    let i1 = (hi / step + 1e-9).floor();
    if !(i0.is_finite() && i1.is_finite()) || i1 < i0 {
        return Vec::new();
    }
    let mut ticks = Vec::new();
    let mut i = i0;
    while i <= i1 && ticks.len() < 64 {
        let v = i * step;
        ticks.push((v, fmt_linear(v, step, mag)));
        i += 1.0;
    }
    ticks
}

/// Log-axis ticks; positions are `log10` of the tick values.
fn log_ticks(
    lo: f64,
    hi: f64,
    len_px: f64,
    spacing_px: f64,
    target: f64,
) -> (Vec<(f64, String)>, Vec<f64>) {
    let span = hi - lo;
    if span < 1.0 {
        // Less than a decade: nice linear values, placed logarithmically.
        let (vlo, vhi) = (10f64.powf(lo), 10f64.powf(hi));
        let major = linear_ticks(vlo, vhi, target)
            .into_iter()
            .filter(|(v, _)| *v > 0.0)
            .map(|(v, s)| (v.log10(), s))
            .collect();
        return (major, Vec::new());
    }
    let px_per_decade = len_px / span;
    let (d0, d1) = (lo.floor() as i32 - 1, hi.ceil() as i32 + 1);
    let inside = |t: f64| t >= lo - 1e-9 && t <= hi + 1e-9;
    // Plain numbers when every visible value is comfortably readable that way.
    let plain = lo >= -3.0 - 1e-9 && hi <= 5.0 + 1e-9;
    let mut major = Vec::new();
    let mut minor = Vec::new();
    if px_per_decade * 2f64.log10() >= spacing_px * 0.7 {
        // 1, 2, 5 labelled; 3, 4, 6, 7, 8, 9 as minor ticks.
        for e in d0..=d1 {
            for m in 1..=9u32 {
                let t = f64::from(m).log10() + f64::from(e);
                if !inside(t) {
                    continue;
                }
                if matches!(m, 1 | 2 | 5) {
                    major.push((t, fmt_log(m, e, plain)));
                } else {
                    minor.push(t);
                }
            }
        }
    } else {
        let stride = if px_per_decade >= spacing_px * 0.7 {
            1
        } else {
            let need = (spacing_px * 0.7 / px_per_decade).ceil() as i32;
            [2, 3, 5, 10, 20, 50, 100]
                .into_iter()
                .find(|s| *s >= need)
                .unwrap_or(need)
        };
        for e in d0..=d1 {
            let t = f64::from(e);
            if inside(t) {
                if e.rem_euclid(stride) == 0 {
                    major.push((t, fmt_log(1, e, plain)));
                } else {
                    minor.push(t);
                }
            }
            if px_per_decade >= 40.0 {
                for m in 2..=9u32 {
                    let t = f64::from(m).log10() + f64::from(e);
                    if inside(t) {
                        minor.push(t);
                    }
                }
            }
        }
    }
    (major, minor)
}

/// Percentile-axis ticks: labelled whole "nines" decades, minor ticks at `1/(1−p) = m·10^k`.
fn percentile_ticks(lo: f64, hi: f64, len_px: f64) -> (Vec<(f64, String)>, Vec<f64>) {
    let mut major = Vec::new();
    let mut minor = Vec::new();
    let first = lo.ceil().max(0.0) as u32;
    let last = hi.floor().max(0.0) as u32;
    let px_per_decade = len_px / (hi - lo);
    for d in first..=last.min(30) {
        major.push((f64::from(d), percentile_label(d)));
    }
    if px_per_decade >= 40.0 {
        for d in (lo.floor().max(0.0) as u32)..=(hi.ceil().max(0.0) as u32).min(30) {
            for m in 2..=9u32 {
                let t = f64::from(d) + f64::from(m).log10();
                if t > lo && t < hi {
                    minor.push(t);
                }
            }
        }
    }
    (major, minor)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(a: &Axis) -> Vec<&str> {
        a.major.iter().map(|(_, s)| s.as_str()).collect()
    }

    #[test]
    fn scale_forward_rejects_unplottable_values() {
        assert_eq!(Scale::Linear.forward(f64::NAN), None);
        assert_eq!(Scale::Linear.forward(f64::INFINITY), None);
        assert_eq!(Scale::Log10.forward(0.0), None);
        assert_eq!(Scale::Log10.forward(-1.0), None);
        assert_eq!(Scale::Log10.forward(100.0), Some(2.0));
        assert_eq!(Scale::Percentile.forward(100.0), None);
        assert_eq!(Scale::Percentile.forward(-0.1), None);
        assert_eq!(Scale::Percentile.forward(0.0), Some(0.0));
        let t = Scale::Percentile.forward(99.9).unwrap();
        assert!((t - 3.0).abs() < 1e-9);
    }

    #[test]
    fn linear_ticks_are_nice() {
        let a = build(Scale::Linear, -0.3, 10.4, 800.0, 90.0).unwrap();
        assert_eq!(labels(&a), ["0", "2", "4", "6", "8", "10"]);
        let a = build(Scale::Linear, -5.5, 5.5, 400.0, 70.0).unwrap();
        assert_eq!(labels(&a), ["\u{2212}4", "\u{2212}2", "0", "2", "4"]);
        let a = build(Scale::Linear, 0.0, 1.0, 500.0, 90.0).unwrap();
        assert_eq!(labels(&a), ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
        let a = build(Scale::Linear, 0.0, 3.0e6, 500.0, 90.0).unwrap();
        assert_eq!(labels(&a), ["0", "1e6", "2e6", "3e6"]);
    }

    #[test]
    fn log_ticks_cover_lidar_rates() {
        let (lo, hi) = padded(Scale::Log10, extent([0.5f64.log10(), 1.0]), 0.05);
        let a = build(Scale::Log10, lo, hi, 800.0, 90.0).unwrap();
        assert_eq!(labels(&a), ["0.5", "1", "2", "5", "10"]);
        assert!(!a.minor.is_empty());
        // Many decades: whole decades only, superscript form outside the plain range.
        let a = build(Scale::Log10, 0.0, 8.0, 600.0, 90.0).unwrap();
        assert!(labels(&a).contains(&"10⁸"), "{:?}", labels(&a));
        let a = build(Scale::Log10, -9.0, -1.0, 600.0, 90.0).unwrap();
        assert!(labels(&a).contains(&"10⁻⁸"), "{:?}", labels(&a));
        assert!(a.major.iter().all(|(t, _)| t.fract() == 0.0));
    }

    #[test]
    fn narrow_log_range_falls_back_to_linear_values() {
        let a = build(Scale::Log10, 5f64.log10(), 6f64.log10(), 800.0, 90.0).unwrap();
        assert!(a.major.len() >= 2, "{:?}", a.major);
    }

    #[test]
    fn percentile_axis_labels_nines() {
        let (lo, hi) = padded(Scale::Percentile, extent([0.0, 4.2]), 0.0);
        assert_eq!((lo, hi), (0.0, 5.0));
        let a = build(Scale::Percentile, lo, hi, 800.0, 90.0).unwrap();
        assert_eq!(
            labels(&a),
            ["0 %", "90 %", "99 %", "99.9 %", "99.99 %", "99.999 %"]
        );
        assert!(!a.minor.is_empty());
        // 99.9 % is exactly the third decade: the axis ends there, not at 99.99 %.
        let t = Scale::Percentile.forward(99.9).unwrap();
        assert_eq!(padded(Scale::Percentile, extent([0.0, t]), 0.0), (0.0, 3.0));
        assert_eq!(padded(Scale::Percentile, extent([0.0]), 0.0), (0.0, 1.0));
    }

    #[test]
    fn axis_maps_data_values_and_offers_its_ticks_as_key_points() {
        let a = build(Scale::Log10, 0.0, 2.0, 600.0, 90.0).unwrap();
        assert_eq!(a.map(&1.0, (0, 200)), 0);
        assert_eq!(a.map(&10.0, (0, 200)), 100);
        assert_eq!(a.map(&100.0, (0, 200)), 200);
        // No position (≤ 0 on a log axis, NaN): the low end, never a panic.
        assert_eq!(a.map(&0.0, (0, 200)), 0);
        assert_eq!(a.map(&f64::NAN, (0, 200)), 0);
        // Far outside: clamped to a few plot lengths.
        assert!(a.map(&1e300, (0, 200)) <= 1000);
        let bold = a.key_points(plotters::coord::ranged1d::BoldPoints(10));
        assert!(bold.iter().any(|v| (v - 10.0).abs() < 1e-9), "{bold:?}");
        assert_eq!(a.format_ext(&10.0), "10");
        let p = build(Scale::Percentile, 0.0, 3.0, 600.0, 90.0).unwrap();
        assert_eq!(p.map(&99.0, (0, 300)), 200);
        assert_eq!(p.format_ext(&99.9), "99.9 %");
    }

    #[test]
    fn degenerate_extents_are_widened() {
        let (lo, hi) = padded(Scale::Linear, Some((5.0, 5.0)), 0.05);
        assert!(lo < 5.0 && hi > 5.0);
        let (lo, hi) = padded(Scale::Linear, Some((0.0, 0.0)), 0.05);
        assert_eq!((lo, hi), (-1.0, 1.0));
        let (lo, hi) = padded(Scale::Log10, Some((1.0, 1.0)), 0.05);
        assert_eq!((lo, hi), (0.5, 1.5));
        assert_eq!(padded(Scale::Linear, None, 0.05), (0.0, 1.0));
    }

    #[test]
    fn equal_aspect_matches_units_per_pixel() {
        let (x, y) = equal_aspect((-1.0, 1.0), (-1.0, 1.0), 400.0, 200.0);
        let ux = (x.1 - x.0) / 400.0;
        let uy = (y.1 - y.0) / 200.0;
        assert!((ux - uy).abs() < 1e-12);
        assert!(x.0 <= -1.0 && x.1 >= 1.0 && y.0 <= -1.0 && y.1 >= 1.0);
    }

    #[test]
    fn huge_spans_are_an_error_not_a_panic() {
        assert!(build(Scale::Linear, -f64::MAX, f64::MAX, 500.0, 90.0).is_err());
        assert!(build(Scale::Linear, 1.0, 1.0, 500.0, 90.0).is_err());
        let a = build(Scale::Linear, 1e300, 1.0000001e300, 500.0, 90.0).unwrap();
        assert!(a.major.len() <= 64);
    }
}
