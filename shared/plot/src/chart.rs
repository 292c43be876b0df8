//! Shared scaffolding on plotters' chart API: text styles and sizes scaled to the figure, one
//! panel's layout (title, label areas sized to the tick labels, optional equal aspect) built
//! with `ChartBuilder` and its mesh, in-plot notes, the plot frame, and choosing the plot corner
//! for the legend (`configure_series_labels`) and notes where they hide the least data.

use plotters::backend::DrawingBackend;
use plotters::chart::{ChartBuilder, ChartContext, SeriesLabelPosition};
use plotters::coord::Shift;
use plotters::coord::cartesian::Cartesian2d;
use plotters::drawing::DrawingArea;
use plotters::element::{MultiLineText, Rectangle, Text};
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{Color, FontDesc, FontFamily, FontStyle, RGBColor, TextStyle};

use crate::axis::{self, Axis, Scale};
use crate::error::Fail;
use crate::style::{GRID, GRID_MINOR, INK, MUTED, WHITE, size};

/// Font family name the embedded Noto Sans is registered under. It is also what SVG viewers
/// see: Noto Sans where installed, else their sans-serif.
pub(crate) const FAMILY: &str = "Noto Sans, sans-serif";

/// Which backend a figure is being drawn for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Target {
    Png,
    Svg,
}

/// Sizes for one drawing: backend pixels per logical pixel, and the backend.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Style {
    pub k: f64,
    pub target: Target,
}

impl Style {
    pub(crate) fn new(k: f64, target: Target) -> Style {
        Style { k, target }
    }

    /// The same backend with every size multiplied by `f` (small panels).
    pub(crate) fn scaled(&self, f: f64) -> Style {
        Style {
            k: self.k * f,
            ..*self
        }
    }

    /// Logical pixels → backend pixels.
    pub(crate) fn px(&self, logical: f64) -> f64 {
        logical * self.k
    }

    /// Logical pixels → whole backend pixels.
    pub(crate) fn ipx(&self, logical: f64) -> i32 {
        self.px(logical).round() as i32
    }

    /// A stroke width in logical pixels → whole backend pixels, at least 1.
    pub(crate) fn width(&self, logical: f64) -> u32 {
        self.px(logical).round().max(1.0) as u32
    }

    /// Embedded-font text with an em size of `size` logical pixels.
    pub(crate) fn font(&self, size: f64, bold: bool, color: RGBColor) -> TextStyle<'static> {
        // Plotters' `ab_glyph` text scales glyphs so that ascent-to-descent spans the given
        // size, which for Noto Sans is 1.36 em.
        const SIZE_PER_EM: f64 = 1.36;
        let style = if bold {
            FontStyle::Bold
        } else {
            FontStyle::Normal
        };
        TextStyle {
            font: FontDesc::new(FontFamily::Name(FAMILY), self.px(size) * SIZE_PER_EM, style),
            color: color.to_backend_color(),
            pos: Pos::new(HPos::Left, VPos::Top),
        }
    }
}

/// The chart type of every panel: data values on both axes.
pub(crate) type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<Axis, Axis>>;

/// One axis as requested by a figure.
pub(crate) struct AxisReq<'t> {
    /// Axis description with units; empty for none.
    pub label: &'t str,
    pub scale: Scale,
    /// Plot-space range before any equal-aspect widening.
    pub range: (f64, f64),
}

/// Everything a panel needs to lay itself out.
pub(crate) struct Spec<'t> {
    pub title: &'t str,
    pub x: AxisReq<'t>,
    pub y: AxisReq<'t>,
    /// One plot-space unit spans the same number of pixels on both axes.
    pub equal_aspect: bool,
}

/// Width of `text` in `style` on `area`, backend pixels (0 when it cannot be measured).
pub(crate) fn text_width<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    style: &TextStyle,
) -> f64 {
    area.estimate_text_size(text, style)
        .map(|(w, _)| f64::from(w))
        .unwrap_or(0.0)
}

/// `text` shortened with an ellipsis so that it fits `max_w` backend pixels.
pub(crate) fn fit<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    style: &TextStyle,
    max_w: f64,
) -> String {
    if text_width(area, text, style) <= max_w {
        return text.to_owned();
    }
    let chars: Vec<char> = text.chars().collect();
    let (mut lo, mut hi) = (0usize, chars.len());
    while lo < hi {
        let mid = (lo + hi).div_ceil(2);
        let s: String = chars[..mid].iter().chain(['…'].iter()).collect();
        if text_width(area, &s, style) <= max_w {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    chars[..lo].iter().chain(['…'].iter()).collect()
}

/// Lay out and build one panel on `area`: title, axes from `spec` (widened for equal aspect),
/// mesh with tick labels and axis descriptions. The caller draws the data, then
/// [`finish`]es the panel.
pub(crate) fn build<'a, DB: DrawingBackend + 'a>(
    area: &DrawingArea<DB, Shift>,
    st: &Style,
    spec: &Spec<'_>,
) -> Result<Chart<'a, DB>, Fail> {
    let (aw, _) = area.dim_in_pixel();
    let inner = if spec.title.is_empty() {
        area.clone()
    } else {
        let style = st.font(size::TITLE, true, INK);
        let title = fit(area, spec.title, &style, f64::from(aw) - st.px(16.0));
        // Plotters' glyphs sit a little above their layout box: keep them off the top edge.
        area.margin(st.ipx(6.0), 0, 0, 0).titled(&title, style)?
    };
    let (w, h) = inner.dim_in_pixel();
    let (w, h) = (f64::from(w), f64::from(h));

    let tick = st.font(size::TICK, false, INK);
    let desc = st.font(size::LABEL, false, INK);
    let tick_mark = st.px(5.0);
    let (m_top, mut m_right, m_left, m_bottom) = (st.px(10.0), st.px(22.0), st.px(8.0), st.px(6.0));
    let desc_h = |label: &str| {
        if label.is_empty() {
            0.0
        } else {
            st.px(size::LABEL * 1.5)
        }
    };
    let x_area = 2.0 * tick_mark + st.px(size::TICK * 1.2) + desc_h(spec.x.label) + st.px(4.0);
    let plot_h = (h - m_top - m_bottom - x_area).max(20.0);
    let y_area = |y: &Axis| {
        let widest = y
            .major
            .iter()
            .map(|(_, s)| text_width(&inner, s, &tick))
            .fold(0.0, f64::max);
        2.0 * tick_mark + widest + st.px(6.0) + desc_h(spec.y.label)
    };
    let logical = |px: f64| px / st.k;
    let build_y = |range: (f64, f64)| {
        axis::build(
            spec.y.scale,
            range.0,
            range.1,
            logical(plot_h),
            size::Y_TICK_SPACING,
        )
    };
    let (mut xr, mut yr) = (spec.x.range, spec.y.range);
    let mut y = build_y(yr)?;
    let mut y_w = y_area(&y);
    if spec.equal_aspect {
        // The y labels' width depends on the y range, which depends on the plot width: two
        // rounds settle it (the label area only grows).
        for _ in 0..2 {
            let plot_w = (w - m_left - m_right - y_w).max(20.0);
            let (_, widened) = axis::equal_aspect(spec.x.range, spec.y.range, plot_w, plot_h);
            y = build_y(widened)?;
            y_w = y_w.max(y_area(&y));
        }
        let plot_w = (w - m_left - m_right - y_w).max(20.0);
        (xr, yr) = axis::equal_aspect(spec.x.range, spec.y.range, plot_w, plot_h);
        y = build_y(yr)?;
    }
    let build_x = |m_right: f64| {
        let plot_w = (w - m_left - m_right - y_w).max(20.0);
        axis::build(
            spec.x.scale,
            xr.0,
            xr.1,
            logical(plot_w),
            size::X_TICK_SPACING,
        )
    };
    // The right margin leaves room for half of a tick label at the axis' right end (not with
    // equal aspect: the ranges were fitted to this plot width).
    let mut x = build_x(m_right)?;
    let last_half = |x: &Axis| {
        x.major
            .last()
            .filter(|(t, _)| (x.hi - t) < 0.08 * (x.hi - x.lo))
            .map(|(_, s)| 0.5 * text_width(&inner, s, &tick) + st.px(4.0))
            .unwrap_or(0.0)
    };
    let wanted = m_right.max(last_half(&x));
    if wanted > m_right && !spec.equal_aspect {
        m_right = wanted;
        x = build_x(m_right)?;
    }

    let mut chart = ChartBuilder::on(&inner)
        .margin_top(m_top.round() as i32)
        .margin_right(m_right.round() as i32)
        .margin_left(m_left.round() as i32)
        .margin_bottom(m_bottom.round() as i32)
        .x_label_area_size(x_area.round() as i32)
        .y_label_area_size(y_w.round() as i32)
        .build_cartesian_2d(x, y)?;
    let mut mesh = chart.configure_mesh();
    mesh.bold_line_style(GRID.stroke_width(st.width(1.0)))
        .light_line_style(GRID_MINOR.stroke_width(st.width(1.0)))
        .axis_style(INK.stroke_width(st.width(1.2)))
        .label_style(tick)
        .axis_desc_style(desc)
        .set_all_tick_mark_size(tick_mark.round() as i32);
    if !spec.x.label.is_empty() {
        mesh.x_desc(spec.x.label);
    }
    if !spec.y.label.is_empty() {
        mesh.y_desc(spec.y.label);
    }
    mesh.draw()?;
    Ok(chart)
}

/// Size of the plot area, backend pixels.
pub(crate) fn plot_size<DB: DrawingBackend>(chart: &Chart<'_, DB>) -> (i32, i32) {
    let (w, h) = chart.plotting_area().dim_in_pixel();
    (w as i32, h as i32)
}

/// Data coordinate → pixel inside the plot area (origin at its top-left corner).
pub(crate) fn local<DB: DrawingBackend>(chart: &Chart<'_, DB>, p: (f64, f64)) -> (i32, i32) {
    let (bx, by) = chart.plotting_area().get_base_pixel();
    let (x, y) = chart.backend_coord(&p);
    (x - bx, y - by)
}

/// Draw the frame around the plot area (on top of the data).
pub(crate) fn finish<DB: DrawingBackend>(chart: &Chart<'_, DB>, st: &Style) -> Result<(), Fail> {
    let area = chart.plotting_area().strip_coord_spec();
    let (w, h) = plot_size(chart);
    area.draw(&Rectangle::new(
        [(0, 0), (w - 1, h - 1)],
        INK.stroke_width(st.width(1.2)),
    ))?;
    Ok(())
}

/// "no data" in the middle of the plot area.
pub(crate) fn center_note<DB: DrawingBackend>(
    chart: &Chart<'_, DB>,
    st: &Style,
    text: &str,
) -> Result<(), Fail> {
    let area = chart.plotting_area().strip_coord_spec();
    let (w, h) = plot_size(chart);
    let style = st
        .font(size::LABEL, false, MUTED)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw(&Text::new(text.to_owned(), (w / 2, h / 2), style))?;
    Ok(())
}

/// Which parts of the plot area hold data, on a coarse grid of cells: the legend and notes go
/// where they cover the fewest.
pub(crate) struct Occupancy {
    cell: i32,
    cols: i32,
    rows: i32,
    marked: Vec<bool>,
}

impl Occupancy {
    pub(crate) fn new<DB: DrawingBackend>(chart: &Chart<'_, DB>, st: &Style) -> Occupancy {
        let (w, h) = plot_size(chart);
        let cell = st.ipx(6.0).max(2);
        let (cols, rows) = (w / cell + 1, h / cell + 1);
        Occupancy {
            cell,
            cols,
            rows,
            marked: vec![false; (cols * rows).max(0) as usize],
        }
    }

    /// Mark the cell under a plot-area pixel.
    pub(crate) fn point(&mut self, (x, y): (i32, i32)) {
        let (c, r) = (x.div_euclid(self.cell), y.div_euclid(self.cell));
        if (0..self.cols).contains(&c) && (0..self.rows).contains(&r) {
            self.marked[(r * self.cols + c) as usize] = true;
        }
    }

    /// Mark the cells along a polyline of plot-area pixels.
    pub(crate) fn line(&mut self, pts: &[(i32, i32)]) {
        for seg in pts.windows(2) {
            let (a, b) = (seg[0], seg[1]);
            let len = f64::from(b.0 - a.0).hypot(f64::from(b.1 - a.1));
            let n = (2.0 * len / f64::from(self.cell)).ceil().min(4096.0) as i32;
            for i in 0..=n.max(1) {
                let t = f64::from(i) / f64::from(n.max(1));
                self.point((
                    a.0 + (t * f64::from(b.0 - a.0)).round() as i32,
                    a.1 + (t * f64::from(b.1 - a.1)).round() as i32,
                ));
            }
        }
        if let [only] = pts {
            self.point(*only);
        }
    }

    /// Marked cells inside the box `(x0, y0)`–`(x1, y1)`.
    fn cost(&self, (x0, y0, x1, y1): (i32, i32, i32, i32)) -> usize {
        let (c0, c1) = ((x0 / self.cell).max(0), (x1 / self.cell).min(self.cols - 1));
        let (r0, r1) = ((y0 / self.cell).max(0), (y1 / self.cell).min(self.rows - 1));
        let mut n = 0;
        for r in r0..=r1 {
            for c in c0..=c1 {
                n += usize::from(self.marked[(r * self.cols + c) as usize]);
            }
        }
        n
    }
}

/// A box `w`×`h` in one of the four plot corners (0 = upper right, 1 = upper left, 2 = lower
/// right, 3 = lower left), inset by `pad`.
fn corner_box(corner: usize, (pw, ph): (i32, i32), (w, h): (i32, i32), pad: i32) -> Rect4 {
    let x0 = if corner.is_multiple_of(2) {
        pw - w - pad
    } else {
        pad
    };
    let y0 = if corner < 2 { pad } else { ph - h - pad };
    (x0, y0, x0 + w, y0 + h)
}

/// `(x0, y0, x1, y1)` in plot-area pixels.
pub(crate) type Rect4 = (i32, i32, i32, i32);

fn overlaps(a: Rect4, b: Rect4) -> bool {
    a.0 < b.2 && b.0 < a.2 && a.1 < b.3 && b.1 < a.3
}

/// Where the legend and the notes go: the legend in the corner covering the least data
/// (ties: upper right, upper left, lower right, lower left), the notes in the best other one.
pub(crate) struct Placement {
    /// Legend box, plot-area pixels.
    pub legend: Option<Rect4>,
    /// Notes box, plot-area pixels.
    pub notes: Option<Rect4>,
}

/// Measured size of a block of `lines` in `style` with `line_h` pixels per line.
fn block_size<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    lines: &[String],
    style: &TextStyle,
    line_h: f64,
) -> (i32, i32) {
    let w = lines
        .iter()
        .map(|l| text_width(area, l, style))
        .fold(0.0, f64::max);
    (
        w.round() as i32,
        (line_h * lines.len() as f64).round() as i32,
    )
}

/// Legend label font.
pub(crate) fn legend_font(st: &Style) -> TextStyle<'static> {
    st.font(size::LEGEND, false, INK)
}

/// Note font.
fn note_font(st: &Style) -> TextStyle<'static> {
    st.font(size::NOTE, false, MUTED)
}

/// Legend geometry, backend pixels: glyph area width, inner margin.
fn legend_metrics(st: &Style) -> (i32, i32) {
    (st.ipx(34.0), st.ipx(7.0))
}

pub(crate) fn place<DB: DrawingBackend>(
    chart: &Chart<'_, DB>,
    st: &Style,
    occupied: &Occupancy,
    legend: &[String],
    notes: &[String],
) -> Placement {
    let area = chart.plotting_area().strip_coord_spec();
    let dims = plot_size(chart);
    let pad = st.ipx(6.0);
    let lf = legend_font(st);
    let legend_size = (!legend.is_empty()).then(|| {
        let (glyph, margin) = legend_metrics(st);
        let (w, h) = block_size(&area, legend, &lf, st.px(size::LEGEND) * 1.25);
        (w + glyph + 2 * margin, h + 2 * margin)
    });
    let notes_size = (!notes.is_empty()).then(|| {
        let (w, h) = block_size(&area, notes, &note_font(st), st.px(size::NOTE) * 1.3);
        (w + st.ipx(8.0), h + st.ipx(6.0))
    });
    let best = |size: (i32, i32), taken: Option<Rect4>| {
        (0..4)
            .map(|c| corner_box(c, dims, size, pad))
            .filter(|b| taken.is_none_or(|t| !overlaps(*b, t)))
            .min_by_key(|b| occupied.cost(*b))
            .or_else(|| Some(corner_box(1, dims, size, pad)))
    };
    let legend = legend_size.and_then(|s| best(s, None));
    let notes = notes_size.and_then(|s| best(s, legend));
    Placement { legend, notes }
}

/// Draw the series legend (the labelled series, in drawing order) in `placement.legend`.
/// Ends a panel: a note saying how many points were `skipped` and `why` (none when nothing
/// was), the legend and the notes placed where they hide the least of `occupied`, the frame.
pub(crate) fn close<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    st: &Style,
    occupied: &Occupancy,
    legend: &[String],
    (skipped, why): (usize, &str),
) -> Result<(), Fail> {
    let notes: Vec<String> = (skipped > 0)
        .then(|| format!("{skipped} point{} not shown ({why})", plural(skipped)))
        .into_iter()
        .collect();
    let placement = place(chart, st, occupied, legend, &notes);
    draw_notes(chart, st, &placement, &notes)?;
    finish(chart, st)?;
    draw_legend(chart, st, &placement)
}

pub(crate) fn draw_legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    st: &Style,
    placement: &Placement,
) -> Result<(), Fail> {
    let Some((x0, y0, _, _)) = placement.legend else {
        return Ok(());
    };
    let (glyph, margin) = legend_metrics(st);
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::Coordinate(x0, y0))
        .legend_area_size(glyph)
        .margin(margin)
        .label_font(legend_font(st))
        .background_style(WHITE.mix(0.88).filled())
        .border_style(GRID.stroke_width(st.width(1.0)))
        .draw()?;
    Ok(())
}

/// Draw `notes` (one per line) in `placement.notes` on a white backing.
pub(crate) fn draw_notes<DB: DrawingBackend>(
    chart: &Chart<'_, DB>,
    st: &Style,
    placement: &Placement,
    notes: &[String],
) -> Result<(), Fail> {
    let Some((x0, y0, x1, y1)) = placement.notes else {
        return Ok(());
    };
    let area = chart.plotting_area().strip_coord_spec();
    area.draw(&Rectangle::new(
        [(x0, y0), (x1, y1)],
        WHITE.mix(0.88).filled(),
    ))?;
    let font = note_font(st);
    let mut text = MultiLineText::<_, &str>::new((x0 + st.ipx(4.0), y0 + st.ipx(3.0)), &font);
    text.set_line_height(1.3);
    for n in notes {
        text.push_line(n.as_str());
    }
    area.draw(&text)?;
    Ok(())
}

/// Plural suffix.
fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}
