//! [`line_chart`]: a generic x/y line chart with per-point markers and a legend, on linear or
//! logarithmic axes (e.g. RMSE against LiDAR rate per method, tracker step cost against the
//! number of tracks on log-log axes).

use std::path::Path;

use plotters::style::Color;

use crate::axis::{self, Scale};
use crate::canvas::{Canvas, PlotOptions, render};
use crate::error::{Fail, PlotError};
use crate::frame::{self, AxisReq, FrameSpec};
use crate::legend::{self, Entry, LineKind};
use crate::style::{WHITE, series_color, series_marker};

/// One named line of a [`LineChart`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend label; series with an empty name get no legend entry.
    pub name: String,
    /// `(x, y)` points, joined in the given order.
    pub points: Vec<(f64, f64)>,
}

/// An x/y line chart.
///
/// Points that cannot be shown are skipped and counted in a note inside the plot: NaN or
/// infinite coordinates, and values `<= 0` on a logarithmic axis. The line is broken at a
/// skipped point rather than bridged across it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LineChart {
    /// Figure title (empty for none).
    pub title: String,
    /// x-axis description, including units.
    pub x_label: String,
    /// y-axis description, including units.
    pub y_label: String,
    /// Logarithmic x axis.
    pub log_x: bool,
    /// Logarithmic y axis.
    pub log_y: bool,
    /// Lines, drawn in order with the fixed palette's colours and markers.
    pub series: Vec<Series>,
}

/// Write `chart` as a PNG of the default size (1000×800) to `path`.
pub fn line_chart(path: impl AsRef<Path>, chart: &LineChart) -> Result<(), PlotError> {
    line_chart_with(path, chart, &PlotOptions::default())
}

/// Write `chart` as a PNG to `path` with the given size options.
pub fn line_chart_with(
    path: impl AsRef<Path>,
    chart: &LineChart,
    options: &PlotOptions,
) -> Result<(), PlotError> {
    render(path.as_ref(), options, |cv| draw(cv, chart))
}

/// Most points per series that still get individual markers.
const MAX_MARKED: usize = 80;

fn draw(cv: &Canvas<'_>, chart: &LineChart) -> Result<(), Fail> {
    let xs = if chart.log_x {
        Scale::Log10
    } else {
        Scale::Linear
    };
    let ys = if chart.log_y {
        Scale::Log10
    } else {
        Scale::Linear
    };
    let series: Vec<Vec<Option<(f64, f64)>>> = chart
        .series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .map(|&(x, y)| Some((xs.forward(x)?, ys.forward(y)?)))
                .collect()
        })
        .collect();
    let valid = || series.iter().flatten().flatten();
    let skipped = series.iter().flatten().filter(|p| p.is_none()).count();
    let x_range = axis::padded(xs, axis::extent(valid().map(|p| p.0)), 0.05);
    let y_range = axis::padded(ys, axis::extent(valid().map(|p| p.1)), 0.06);

    let frame = frame::draw(
        cv,
        cv.full,
        &FrameSpec {
            title: &chart.title,
            x: AxisReq {
                label: &chart.x_label,
                scale: xs,
                range: x_range,
            },
            y: AxisReq {
                label: &chart.y_label,
                scale: ys,
                range: y_range,
            },
            equal_aspect: false,
            text_scale: 1.0,
        },
    )?;

    let mut occupied = Vec::new();
    let mut entries = Vec::new();
    let line_pen_w = 2.0;
    for (i, (pts, src)) in series.iter().zip(&chart.series).enumerate() {
        let color = series_color(i);
        let marker = series_marker(i);
        let pen = cv.pen(color.to_rgba(), line_pen_w);
        // Runs of consecutive valid points.
        for run in pts.split(|p| p.is_none()) {
            let px: Vec<(f64, f64)> = run.iter().flatten().map(|p| frame.to_px(*p)).collect();
            cv.polyline(&px, &pen, &frame.plot)?;
            legend::densify(&px, cv.px(4.0), &mut occupied);
        }
        let n_valid = pts.iter().flatten().count();
        let marked = n_valid <= MAX_MARKED;
        if marked {
            let edge = cv.pen(WHITE.to_rgba(), 0.8);
            for p in pts.iter().flatten() {
                let q = frame.to_px(*p);
                cv.marker(q, marker, cv.px(4.5), color.to_rgba(), Some(&edge))?;
            }
        }
        if !src.name.is_empty() {
            entries.push(Entry {
                label: src.name.clone(),
                color,
                line: Some(LineKind::Solid),
                marker: marked.then_some(marker),
            });
        }
    }

    if valid().next().is_none() {
        frame.center_note(cv, "no data")?;
    }
    frame.finish(cv)?;
    let mut notes = Vec::new();
    if skipped > 0 {
        let why = if chart.log_x || chart.log_y {
            "non-finite or ≤ 0 on a log axis"
        } else {
            "non-finite"
        };
        notes.push(format!(
            "{skipped} point{} not shown ({why})",
            if skipped == 1 { "" } else { "s" }
        ));
    }
    let notes_box = frame.corner_notes(cv, &notes)?;
    legend::draw(cv, &frame, &entries, &occupied, notes_box)
}
