//! [`percentile_plot`]: latency percentile distributions in the HdrHistogram style — the x axis
//! is the percentile on a `1/(1−p)` log scale labelled 0 %, 90 %, 99 %, 99.9 %, …, ending at the
//! first such label at or beyond the largest percentile present; the y axis is a logarithmic
//! latency axis; one line per series.

use std::path::Path;

use plotters::backend::DrawingBackend;
use plotters::coord::Shift;
use plotters::drawing::DrawingArea;
use plotters::element::PathElement;
use plotters::series::LineSeries;
use plotters::style::Color;

use crate::axis::{self, Scale};
use crate::chart::{self, AxisReq, Occupancy, Spec, Style};
use crate::error::{Fail, PlotError};
use crate::render::{Figure, PlotOptions, render};
use crate::style::{MarkStyle, WHITE, legend_glyph, marker, series_color, series_marker};

/// A latency percentile chart.
///
/// Each series is a list of `(percentile, value)` with the percentile in `0..100`; points are
/// sorted by percentile before drawing. Only pass the percentiles the sample count resolves
/// (e.g. none beyond 99.9 % from a thousand samples): the x axis ends at the first whole
/// "nines" label at or beyond the largest percentile given. Points that cannot be placed are
/// skipped and counted in a note: NaN/infinite or non-positive values (the y axis is
/// logarithmic), percentiles below 0, and percentiles of 100 or more (which lie at infinity on
/// a `1/(1−p)` axis — pass e.g. `99.9999` for the maximum instead).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PercentileChart {
    /// Figure title (empty for none).
    pub title: String,
    /// y-axis description, e.g. `"latency (µs)"`.
    pub y_label: String,
    /// `(name, points)` per line; `points` are `(percentile 0..100, value)`.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
}

/// Write `chart` as `path` (PNG) and the same name with `.svg`, 1000×800.
pub fn percentile_plot(path: impl AsRef<Path>, chart: &PercentileChart) -> Result<(), PlotError> {
    percentile_plot_with(path, chart, &PlotOptions::default())
}

/// Write `chart` as `path` (PNG) and the same name with `.svg`, with the given size options.
pub fn percentile_plot_with(
    path: impl AsRef<Path>,
    chart: &PercentileChart,
    options: &PlotOptions,
) -> Result<(), PlotError> {
    render(path.as_ref(), options, chart)
}

/// Most points per series that still get individual markers.
const MAX_MARKED: usize = 40;

impl Figure for PercentileChart {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        st: &Style,
    ) -> Result<(), Fail> {
        let mut skipped = 0usize;
        let series: Vec<Vec<(f64, f64)>> = self
            .series
            .iter()
            .map(|(_, pts)| {
                let mut v: Vec<(f64, f64)> = pts
                    .iter()
                    .copied()
                    .filter(|&(p, y)| {
                        let ok = Scale::Percentile.forward(p).is_some()
                            && Scale::Log10.forward(y).is_some();
                        skipped += usize::from(!ok);
                        ok
                    })
                    .collect();
                v.sort_by(|a, b| a.0.total_cmp(&b.0));
                v
            })
            .collect();
        let all = || series.iter().flatten();
        let x_range = axis::padded(
            Scale::Percentile,
            axis::extent(all().filter_map(|p| Scale::Percentile.forward(p.0))),
            0.0,
        );
        let y_range = axis::padded(
            Scale::Log10,
            axis::extent(all().filter_map(|p| Scale::Log10.forward(p.1))),
            0.06,
        );
        let mut chart = chart::build(
            root,
            st,
            &Spec {
                title: &self.title,
                x: AxisReq {
                    label: "percentile",
                    scale: Scale::Percentile,
                    range: x_range,
                },
                y: AxisReq {
                    label: &self.y_label,
                    scale: Scale::Log10,
                    range: y_range,
                },
                equal_aspect: false,
            },
        )?;

        let mut occupied = Occupancy::new(&chart, st);
        let mut legend = Vec::new();
        let line_w = st.width(2.0);
        let r = st.ipx(3.5);
        let edge = WHITE.stroke_width(st.width(0.8));
        for (i, (pts, (name, _))) in series.iter().zip(&self.series).enumerate() {
            let color = series_color(i);
            let shape = series_marker(i);
            chart.draw_series(LineSeries::new(
                pts.iter().copied(),
                color.stroke_width(line_w),
            ))?;
            let px: Vec<(i32, i32)> = pts.iter().map(|q| chart::local(&chart, *q)).collect();
            occupied.line(&px);
            let marked = pts.len() <= MAX_MARKED;
            if marked {
                chart.draw_series(
                    pts.iter()
                        .map(|q| marker(*q, shape, r, color.to_rgba(), Some(edge))),
                )?;
            }
            if !name.is_empty() {
                let len = st.ipx(26.0);
                let style = color.stroke_width(line_w);
                chart
                    .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                    .label(name.clone())
                    .legend(move |p| {
                        let mark = marked.then_some(MarkStyle {
                            shape,
                            r,
                            fill: color.to_rgba(),
                            edge: Some(edge),
                        });
                        legend_glyph(p, len, Some(style), mark)
                    });
                legend.push(name.clone());
            }
        }
        if all().next().is_none() {
            chart::center_note(&chart, st, "no data")?;
        }
        let why = "non-finite or ≤ 0, or percentile outside 0 ≤ p < 100";
        chart::close(&mut chart, st, &occupied, &legend, (skipped, why))
    }
}
