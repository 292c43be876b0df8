//! [`error_clouds`]: the "pooled localisation error clouds" figure — one panel per method in a
//! grid, each a scatter of (east, north) error in metres relative to the reference, on shared
//! equal-aspect axes with dashed range circles at 1, 2 and 5 m.

use std::path::Path;

use plotters::backend::DrawingBackend;
use plotters::coord::Shift;
use plotters::drawing::DrawingArea;
use plotters::element::{Rectangle, Text};
use plotters::series::DashedLineSeries;
use plotters::style::Color;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::axis::Scale;
use crate::chart::{self, AxisReq, Chart, Occupancy, Spec, Style, Target, text_width};
use crate::error::{Fail, PlotError};
use crate::render::{Figure, PlotOptions, render};
use crate::style::{INK, MUTED, Marker, REFERENCE, WHITE, marker, series_color, size};

/// One panel of [`error_clouds`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ErrorCloud {
    /// Panel title, e.g. `"SEKF — RMSE 0.84 m, n = 12 345"` (statistics are the caller's).
    pub title: String,
    /// `(east error, north error)` in metres, estimate minus reference.
    pub points_m: Vec<(f64, f64)>,
}

/// Radii of the dashed reference circles, metres.
pub const CIRCLE_RADII_M: [f64; 3] = [1.0, 2.0, 5.0];

/// Write the error-cloud figure for `panels` as `path` (PNG) and the same name with `.svg`,
/// 1000×800.
///
/// Panels are laid out in a near-square grid (2×2 for four methods). All panels share one
/// symmetric axis range, chosen to frame the smallest range circle that contains 99.5 % of all
/// pooled points (beyond 5 m: the 99.5th percentile itself); points outside the view are
/// counted in a note in that panel. Non-finite points are skipped and counted too. An empty
/// `panels` slice is an error ([`PlotError::InvalidInput`]); a panel without points shows
/// "no data". The SVG draws at most [`SVG_MAX_POINTS`] points per panel (an even subsample,
/// stated in a note) so that it stays a manageable file; the PNG draws them all.
pub fn error_clouds(path: impl AsRef<Path>, panels: &[ErrorCloud]) -> Result<(), PlotError> {
    error_clouds_with(path, panels, &PlotOptions::default())
}

/// [`error_clouds`] with the given size options.
pub fn error_clouds_with(
    path: impl AsRef<Path>,
    panels: &[ErrorCloud],
    options: &PlotOptions,
) -> Result<(), PlotError> {
    let path = path.as_ref();
    if panels.is_empty() {
        return Err(PlotError::InvalidInput {
            path: path.to_path_buf(),
            reason: "error_clouds needs at least one panel".to_owned(),
        });
    }
    render(path, options, &Clouds(panels))
}

/// Most points per panel the SVG draws.
pub const SVG_MAX_POINTS: usize = 5_000;

struct Clouds<'p>(&'p [ErrorCloud]);

/// Grid shape (rows, columns) for `n` panels.
fn grid_shape(n: usize) -> (usize, usize) {
    let cols = (n as f64).sqrt().ceil().max(1.0) as usize;
    (n.div_ceil(cols), cols)
}

/// Half-width of the shared view, metres.
fn view_extent(panels: &[ErrorCloud]) -> f64 {
    let mut radii: Vec<f64> = panels
        .iter()
        .flat_map(|p| &p.points_m)
        .filter(|(e, n)| e.is_finite() && n.is_finite())
        .map(|(e, n)| e.abs().max(n.abs()))
        .collect();
    if radii.is_empty() {
        return 5.5;
    }
    let k = ((radii.len() as f64 - 1.0) * 0.995).round() as usize;
    let k = k.min(radii.len() - 1);
    let (_, q, _) = radii.select_nth_unstable_by(k, f64::total_cmp);
    let q = *q;
    let frame_r = CIRCLE_RADII_M
        .iter()
        .copied()
        .find(|r| *r >= q)
        .unwrap_or(q);
    frame_r * 1.1
}

/// Marker radius (logical px) and alpha for a panel with `n` points.
fn marker_style(n: usize) -> (f64, f64) {
    let n = n.max(1) as f64;
    let r = if n <= 2_000.0 {
        2.2
    } else if n <= 20_000.0 {
        1.6
    } else {
        1.25
    };
    let alpha = (0.85 * (500.0 / n).sqrt()).clamp(0.07, 0.85);
    (r, alpha)
}

impl Figure for Clouds<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        st: &Style,
    ) -> Result<(), Fail> {
        let panels = self.0;
        let (rows, cols) = grid_shape(panels.len());
        let cells = root.split_evenly((rows, cols));
        let e = view_extent(panels);
        for (i, (panel, cell)) in panels.iter().zip(&cells).enumerate() {
            let (w, h) = cell.dim_in_pixel();
            let ts = (f64::from(w) / st.px(500.0))
                .min(f64::from(h) / st.px(400.0))
                .clamp(0.55, 1.0);
            let pst = st.scaled(ts);
            let chart = chart::build(
                cell,
                &pst,
                &Spec {
                    title: &panel.title,
                    x: AxisReq {
                        label: "east error (m)",
                        scale: Scale::Linear,
                        range: (-e, e),
                    },
                    y: AxisReq {
                        label: "north error (m)",
                        scale: Scale::Linear,
                        range: (-e, e),
                    },
                    equal_aspect: true,
                },
            )?;
            draw_panel(chart, &pst, panel, i)?;
        }
        Ok(())
    }
}

/// Is `p` inside the chart's view?
fn in_view<DB: DrawingBackend>(chart: &Chart<'_, DB>, (x, y): (f64, f64)) -> bool {
    let (xr, yr) = (chart.x_range(), chart.y_range());
    x >= xr.start && x <= xr.end && y >= yr.start && y <= yr.end
}

fn draw_panel<DB: DrawingBackend>(
    mut chart: Chart<'_, DB>,
    st: &Style,
    panel: &ErrorCloud,
    i: usize,
) -> Result<(), Fail> {
    let finite: Vec<(f64, f64)> = panel
        .points_m
        .iter()
        .copied()
        .filter(|(e, n)| e.is_finite() && n.is_finite())
        .collect();
    let non_finite = panel.points_m.len() - finite.len();
    let visible: Vec<(f64, f64)> = finite
        .iter()
        .copied()
        .filter(|p| in_view(&chart, *p))
        .collect();
    let outside = finite.len() - visible.len();
    // Small cross marking the reference position, under the data.
    chart.draw_series(std::iter::once(marker(
        (0.0, 0.0),
        Marker::Plus,
        st.ipx(4.0),
        INK.to_rgba(),
        None,
    )))?;
    let stride = if st.target == Target::Svg && visible.len() > SVG_MAX_POINTS {
        visible.len().div_ceil(SVG_MAX_POINTS)
    } else {
        1
    };
    // A thinned SVG cloud keeps the PNG's look: marker style for the points it draws.
    let (r, alpha) = marker_style(finite.len() / stride);
    let color = series_color(i).mix(alpha);
    let radius = st.ipx(r).max(1);
    let drawn = visible.iter().step_by(stride);
    let n_drawn = drawn.clone().count();
    chart.draw_series(drawn.map(|p| marker(*p, Marker::Circle, radius, color, None)))?;

    // Dashed range circles on top of the cloud (only their parts inside the view), then
    // inline labels at 45° on a white halo where they fit.
    let pen = REFERENCE.mix(0.9).stroke_width(st.width(1.2));
    for rm in CIRCLE_RADII_M {
        let n = 720;
        let ring: Vec<(f64, f64)> = (0..=n)
            .map(|j| {
                let a = std::f64::consts::TAU * f64::from(j) / f64::from(n);
                (rm * a.cos(), rm * a.sin())
            })
            .collect();
        let (xr, yr) = (chart.x_range(), chart.y_range());
        let visible_at = |(x, y): &(f64, f64)| xr.contains(x) && yr.contains(y);
        for run in ring.split(|p| !visible_at(p)) {
            if run.len() >= 2 {
                chart.draw_series(DashedLineSeries::new(
                    run.iter().copied(),
                    st.ipx(6.0).max(1),
                    st.ipx(4.0).max(1),
                    pen,
                ))?;
            }
        }
    }
    let area = chart.plotting_area().strip_coord_spec();
    let (pw, ph) = chart::plot_size(&chart);
    let label_font = st.font(size::NOTE, false, REFERENCE);
    let pad = st.ipx(2.0);
    let (cx, cy) = chart::local(&chart, (0.0, 0.0));
    let mark = st.ipx(6.0);
    let mut taken = vec![(cx - mark, cy - mark, cx + mark, cy + mark)];
    for rm in CIRCLE_RADII_M {
        let d = std::f64::consts::FRAC_1_SQRT_2 * rm;
        let (x, y) = chart::local(&chart, (d, d));
        let text = format!("{rm} m");
        let half_w = (0.5 * text_width(&area, &text, &label_font)).round() as i32 + pad;
        let half_h = (0.5 * st.px(size::NOTE)).round() as i32 + pad;
        let halo = (x - half_w, y - half_h, x + half_w, y + half_h);
        let inside = halo.0 >= 0 && halo.1 >= 0 && halo.2 < pw && halo.3 < ph;
        let clear = taken
            .iter()
            .all(|t| !(t.0 < halo.2 && halo.0 < t.2 && t.1 < halo.3 && halo.1 < t.3));
        if inside && clear {
            area.draw(&Rectangle::new(
                [(halo.0, halo.1), (halo.2, halo.3)],
                WHITE.mix(0.9).filled(),
            ))?;
            area.draw(&Text::new(
                text,
                (x, y),
                label_font.pos(Pos::new(HPos::Center, VPos::Center)),
            ))?;
            taken.push(halo);
        }
    }

    if finite.is_empty() {
        let style = st
            .font(size::LABEL, false, MUTED)
            .pos(Pos::new(HPos::Center, VPos::Center));
        area.draw(&Text::new("no data", (pw / 2, ph / 4), style))?;
    }
    let mut notes = Vec::new();
    if outside > 0 {
        notes.push(format!("{outside} of {} points outside view", finite.len()));
    }
    if non_finite > 0 {
        notes.push(format!("{non_finite} non-finite points skipped"));
    }
    if n_drawn < visible.len() {
        notes.push(format!(
            "SVG shows every {stride}th point ({n_drawn} of {})",
            visible.len()
        ));
    }
    // Notes go in the corner the cloud (centred) and the circle labels cover least.
    let mut occupied = Occupancy::new(&chart, st);
    for p in visible.iter().step_by(visible.len().div_ceil(5000).max(1)) {
        occupied.point(chart::local(&chart, *p));
    }
    for t in &taken {
        occupied.line(&[(t.0, t.1), (t.2, t.3)]);
    }
    let placement = chart::place(&chart, st, &occupied, &[], &notes);
    chart::draw_notes(&chart, st, &placement, &notes)?;
    chart::finish(&chart, st)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_is_near_square() {
        assert_eq!(grid_shape(1), (1, 1));
        assert_eq!(grid_shape(2), (1, 2));
        assert_eq!(grid_shape(3), (2, 2));
        assert_eq!(grid_shape(4), (2, 2));
        assert_eq!(grid_shape(5), (2, 3));
        assert_eq!(grid_shape(9), (3, 3));
    }

    #[test]
    fn extent_frames_the_next_circle() {
        let cloud = |r: f64| ErrorCloud {
            title: String::new(),
            points_m: (0..1000)
                .map(|i| (r * f64::from(i) / 1000.0, 0.0))
                .collect(),
        };
        assert!((view_extent(&[cloud(0.5)]) - 1.1).abs() < 1e-9);
        assert!((view_extent(&[cloud(1.7)]) - 2.2).abs() < 1e-9);
        assert!((view_extent(&[cloud(3.0)]) - 5.5).abs() < 1e-9);
        assert!(view_extent(&[cloud(20.0)]) > 20.0);
        assert!((view_extent(&[]) - 5.5).abs() < 1e-9);
        let nan = ErrorCloud {
            title: String::new(),
            points_m: vec![(f64::NAN, 1.0)],
        };
        assert!((view_extent(&[nan]) - 5.5).abs() < 1e-9);
    }
}
