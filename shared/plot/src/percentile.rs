//! [`percentile_plot`]: latency percentile distributions in the HdrHistogram style — the x axis
//! is the percentile on a `1/(1−p)` log scale labelled 0 %, 90 %, 99 %, 99.9 %, …, the y axis a
//! linear latency axis starting at zero, one line per series.

use std::path::Path;

use plotters::style::Color;

use crate::axis::{self, Scale};
use crate::canvas::{Canvas, PlotOptions, render};
use crate::error::{Fail, PlotError};
use crate::frame::{self, AxisReq, FrameSpec};
use crate::legend::{self, Entry, LineKind};
use crate::style::{WHITE, series_color, series_marker};

/// A latency percentile chart.
///
/// Each series is a list of `(percentile, value)` with the percentile in `0..100`; points are
/// sorted by percentile before drawing. Points that cannot be placed are skipped and counted in
/// a note: NaN/infinite values, percentiles below 0, and percentiles of 100 or more (which lie
/// at infinity on a `1/(1−p)` axis — pass e.g. `99.9999` for the maximum instead).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PercentileChart {
    /// Figure title (empty for none).
    pub title: String,
    /// y-axis description, e.g. `"latency (µs)"`.
    pub y_label: String,
    /// `(name, points)` per line; `points` are `(percentile 0..100, value)`.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
}

/// Write `chart` as a PNG of the default size (1000×800) to `path`.
pub fn percentile_plot(path: impl AsRef<Path>, chart: &PercentileChart) -> Result<(), PlotError> {
    percentile_plot_with(path, chart, &PlotOptions::default())
}

/// Write `chart` as a PNG to `path` with the given size options.
pub fn percentile_plot_with(
    path: impl AsRef<Path>,
    chart: &PercentileChart,
    options: &PlotOptions,
) -> Result<(), PlotError> {
    render(path.as_ref(), options, |cv| draw(cv, chart))
}

/// Most points per series that still get individual markers.
const MAX_MARKED: usize = 40;

fn draw(cv: &Canvas<'_>, chart: &PercentileChart) -> Result<(), Fail> {
    let mut skipped = 0usize;
    let series: Vec<Vec<(f64, f64)>> = chart
        .series
        .iter()
        .map(|(_, pts)| {
            let mut v: Vec<(f64, f64)> = pts
                .iter()
                .filter_map(|&(p, y)| {
                    let t = Scale::Percentile.forward(p);
                    match (t, y.is_finite()) {
                        (Some(t), true) => Some((t, y)),
                        _ => {
                            skipped += 1;
                            None
                        }
                    }
                })
                .collect();
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            v
        })
        .collect();
    let all = || series.iter().flatten();
    let x_range = axis::padded(Scale::Percentile, axis::extent(all().map(|p| p.0)), 0.0);
    let y_range = match axis::extent(all().map(|p| p.1)) {
        None => (0.0, 1.0),
        Some((lo, hi)) => {
            let lo = lo.min(0.0);
            if hi - lo <= hi.abs().max(lo.abs()) * 1e-9 {
                axis::padded(Scale::Linear, Some((lo, hi)), 0.05)
            } else {
                (lo, hi + 0.06 * (hi - lo))
            }
        }
    };

    let frame = frame::draw(
        cv,
        cv.full,
        &FrameSpec {
            title: &chart.title,
            x: AxisReq {
                label: "percentile",
                scale: Scale::Percentile,
                range: x_range,
            },
            y: AxisReq {
                label: &chart.y_label,
                scale: Scale::Linear,
                range: y_range,
            },
            equal_aspect: false,
            text_scale: 1.0,
        },
    )?;

    let mut occupied = Vec::new();
    let mut entries = Vec::new();
    for (i, (pts, (name, _))) in series.iter().zip(&chart.series).enumerate() {
        let color = series_color(i);
        let marker = series_marker(i);
        let px: Vec<(f64, f64)> = pts.iter().map(|p| frame.to_px(*p)).collect();
        cv.polyline(&px, &cv.pen(color.to_rgba(), 2.0), &frame.plot)?;
        legend::densify(&px, cv.px(4.0), &mut occupied);
        let marked = pts.len() <= MAX_MARKED;
        if marked {
            let edge = cv.pen(WHITE.to_rgba(), 0.8);
            for q in &px {
                cv.marker(*q, marker, cv.px(3.5), color.to_rgba(), Some(&edge))?;
            }
        }
        if !name.is_empty() {
            entries.push(Entry {
                label: name.clone(),
                color,
                line: Some(LineKind::Solid),
                marker: marked.then_some(marker),
            });
        }
    }
    if all().next().is_none() {
        frame.center_note(cv, "no data")?;
    }
    frame.finish(cv)?;
    let mut notes = Vec::new();
    if skipped > 0 {
        notes.push(format!(
            "{skipped} point{} not shown (non-finite, or percentile outside 0 ≤ p < 100)",
            if skipped == 1 { "" } else { "s" }
        ));
    }
    let notes_box = frame.corner_notes(cv, &notes)?;
    legend::draw(cv, &frame, &entries, &occupied, notes_box)
}
