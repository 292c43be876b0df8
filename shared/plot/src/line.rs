//! [`line_chart`]: a generic x/y line chart with per-point markers, optional ±σ error bars and a
//! legend, on linear or logarithmic axes (e.g. RMSE against LiDAR rate per method with the
//! per-segment spread, tracker step cost against the number of tracks on log-log axes).

use std::path::Path;

use plotters::backend::DrawingBackend;
use plotters::coord::Shift;
use plotters::drawing::DrawingArea;
use plotters::element::{ErrorBar, PathElement};
use plotters::series::LineSeries;
use plotters::style::Color;

use crate::axis::{self, Scale};
use crate::chart::{self, AxisReq, Occupancy, Spec, Style};
use crate::error::{Fail, PlotError};
use crate::render::{Figure, PlotOptions, render};
use crate::style::{MarkStyle, WHITE, marker, series_color, series_marker};

/// One named line of a [`LineChart`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    /// Legend label; series with an empty name get no legend entry.
    pub name: String,
    /// `(x, y)` points, joined in the given order.
    pub points: Vec<(f64, f64)>,
    /// Error bars: `errors[i]` is the ±σ drawn vertically around `points[i]` (e.g. the standard
    /// deviation behind a mean). Empty for none; missing, non-finite, zero or negative entries
    /// draw no bar at that point. On a log y axis a bar reaching `≤ 0` is cut at the axis.
    /// When several series have bars, each is drawn shifted sideways by a small fixed share of
    /// the x axis (dodged), so their bars at one x stand side by side.
    pub errors: Vec<f64>,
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

/// Write `chart` as `path` (PNG) and the same name with `.svg`, 1000×800.
pub fn line_chart(path: impl AsRef<Path>, chart: &LineChart) -> Result<(), PlotError> {
    line_chart_with(path, chart, &PlotOptions::default())
}

/// Write `chart` as `path` (PNG) and the same name with `.svg`, with the given size options.
pub fn line_chart_with(
    path: impl AsRef<Path>,
    chart: &LineChart,
    options: &PlotOptions,
) -> Result<(), PlotError> {
    render(path.as_ref(), options, chart)
}

/// Every point that can be shown, of every series.
fn valid(prepared: &[Prepared]) -> impl Iterator<Item = &(f64, f64)> {
    prepared.iter().flat_map(|p| p.points.iter().flatten())
}

/// Sideways shift between two dodged series with error bars, as a share of the x axis (all of
/// them together span at most 4 % of it).
const DODGE: f64 = 0.006;

/// Most points per series that still get individual markers.
const MAX_MARKED: usize = 80;
/// Most series listed in the legend; the rest are summarised in one line.
const MAX_LISTED: usize = 12;

/// One series after filtering: per input point its plot-space-valid `(x, y)` (data values) or
/// `None`, and its ±σ if it draws a bar.
struct Prepared {
    points: Vec<Option<(f64, f64)>>,
    errors: Vec<Option<f64>>,
}

impl Figure for LineChart {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        st: &Style,
    ) -> Result<(), Fail> {
        let xs = if self.log_x {
            Scale::Log10
        } else {
            Scale::Linear
        };
        let ys = if self.log_y {
            Scale::Log10
        } else {
            Scale::Linear
        };
        let mut prepared: Vec<Prepared> = self
            .series
            .iter()
            .map(|s| {
                let points: Vec<Option<(f64, f64)>> = s
                    .points
                    .iter()
                    .map(|&(x, y)| {
                        (xs.forward(x).is_some() && ys.forward(y).is_some()).then_some((x, y))
                    })
                    .collect();
                let errors = points
                    .iter()
                    .enumerate()
                    .map(|(i, p)| {
                        let e = *s.errors.get(i)?;
                        (p.is_some() && e.is_finite() && e > 0.0).then_some(e)
                    })
                    .collect();
                Prepared { points, errors }
            })
            .collect();
        let skipped = prepared
            .iter()
            .flat_map(|p| &p.points)
            .filter(|p| p.is_none())
            .count();
        let x_range = axis::padded(
            xs,
            axis::extent(valid(&prepared).filter_map(|p| xs.forward(p.0))),
            0.05,
        );
        // Series with error bars are dodged: each is drawn shifted sideways by a fraction of
        // the x axis, so bars of several series at one x stand side by side, not on top of
        // each other (the shift is in plot space, the same on a log axis at every decade).
        let with_bars: Vec<usize> = (0..prepared.len())
            .filter(|&i| prepared[i].errors.iter().any(Option::is_some))
            .collect();
        if with_bars.len() > 1 {
            let step = (x_range.1 - x_range.0) * DODGE.min(0.04 / with_bars.len() as f64);
            let mid = (with_bars.len() - 1) as f64 / 2.0;
            for (k, &i) in with_bars.iter().enumerate() {
                let dx = (k as f64 - mid) * step;
                for (x, _) in prepared[i].points.iter_mut().flatten() {
                    if let Some(t) = xs.forward(*x) {
                        *x = xs.inverse(t + dx);
                    }
                }
            }
        }
        // y extent includes the bar ends that can be shown.
        let bar_ends = prepared.iter().flat_map(|p| {
            p.points
                .iter()
                .zip(&p.errors)
                .flat_map(|(pt, e)| match (pt, e) {
                    (Some((_, y)), Some(e)) => vec![y - e, y + e],
                    _ => Vec::new(),
                })
        });
        let y_range = axis::padded(
            ys,
            axis::extent(
                valid(&prepared)
                    .map(|p| p.1)
                    .chain(bar_ends)
                    .filter_map(|v| ys.forward(v)),
            ),
            0.06,
        );
        let mut chart = chart::build(
            root,
            st,
            &Spec {
                title: &self.title,
                x: AxisReq {
                    label: &self.x_label,
                    scale: xs,
                    range: x_range,
                },
                y: AxisReq {
                    label: &self.y_label,
                    scale: ys,
                    range: y_range,
                },
                equal_aspect: false,
            },
        )?;
        // Lower end of the y axis, where bars that would reach ≤ 0 on a log axis stop.
        let y_floor = chart.y_range().start;

        let mut occupied = Occupancy::new(&chart, st);
        let mut legend = Vec::new();
        let line_w = st.width(2.0);
        let marker_r = st.ipx(4.5);
        let edge = WHITE.stroke_width(st.width(0.8));
        let cap = st.width(8.0);
        for (i, (p, src)) in prepared.iter().zip(&self.series).enumerate() {
            let color = series_color(i);
            let shape = series_marker(i);
            for run in p.points.split(|q| q.is_none()) {
                let run: Vec<(f64, f64)> = run.iter().flatten().copied().collect();
                if run.len() >= 2 {
                    chart.draw_series(LineSeries::new(
                        run.iter().copied(),
                        color.stroke_width(line_w),
                    ))?;
                }
                let px: Vec<(i32, i32)> = run.iter().map(|q| chart::local(&chart, *q)).collect();
                occupied.line(&px);
            }
            let bars = p.points.iter().zip(&p.errors).filter_map(|(q, e)| {
                let ((x, y), e) = (q.as_ref()?, e.as_ref()?);
                let lo = if ys == Scale::Log10 && y - e <= 0.0 {
                    y_floor
                } else {
                    y - e
                };
                Some(ErrorBar::new_vertical(
                    *x,
                    lo,
                    *y,
                    y + e,
                    color.mix(0.8).stroke_width(st.width(1.6)),
                    cap,
                ))
            });
            chart.draw_series(bars)?;
            let n_valid = p.points.iter().flatten().count();
            let marked = n_valid <= MAX_MARKED;
            if marked {
                let pts: Vec<(f64, f64)> = p.points.iter().flatten().copied().collect();
                chart.draw_series(
                    pts.iter()
                        .map(|q| marker(*q, shape, marker_r, color.to_rgba(), Some(edge))),
                )?;
            }
            if src.name.is_empty() {
                continue;
            }
            if legend.len() < MAX_LISTED {
                let glyph_len = st.ipx(26.0);
                let style = color.stroke_width(line_w);
                chart
                    .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                    .label(src.name.clone())
                    .legend(move |p| {
                        let mark = marked.then_some(MarkStyle {
                            shape,
                            r: marker_r,
                            fill: color.to_rgba(),
                            edge: Some(edge),
                        });
                        crate::style::legend_glyph(p, glyph_len, Some(style), mark)
                    });
                legend.push(src.name.clone());
            }
        }
        let named = self.series.iter().filter(|s| !s.name.is_empty()).count();
        if named > legend.len() {
            let more = format!("… and {} more", named - legend.len());
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                .label(more.clone());
            legend.push(more);
        }

        if valid(&prepared).next().is_none() {
            chart::center_note(&chart, st, "no data")?;
        }
        let why = if self.log_x || self.log_y {
            "non-finite or ≤ 0 on a log axis"
        } else {
            "non-finite"
        };
        chart::close(&mut chart, st, &occupied, &legend, (skipped, why))
    }
}
