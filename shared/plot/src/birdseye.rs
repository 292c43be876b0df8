//! [`birdseye`]: bird's-eye view of one road segment in a local ENU frame (metres, equal
//! aspect) — the reference trajectory as a thick black line, detections per sensor as scatter
//! markers with a distinct colour and shape each, the target's matched track highlighted, the
//! other tracks thin and muted, decluttered `#id` labels, and a legend.

use std::collections::BTreeMap;
use std::path::Path;

use plotters::backend::DrawingBackend;
use plotters::coord::Shift;
use plotters::drawing::DrawingArea;
use plotters::element::{PathElement, Text};
use plotters::series::LineSeries;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{Color, RGBAColor, ShapeStyle};

use crate::axis::{self, Scale};
use crate::chart::{self, AxisReq, Chart, Occupancy, Rect4, Spec, Style, text_width};
use crate::error::{Fail, PlotError};
use crate::render::{Figure, PlotOptions, render};
use crate::style::{
    HIGHLIGHT, INK, MarkStyle, Marker, WHITE, legend_glyph, marker, series_color, series_marker,
    size, track_color,
};

/// A bird's-eye view of one segment; all coordinates are `(east, north)` in metres.
///
/// Non-finite coordinates are skipped (and counted in a note); a line is broken at a skipped
/// point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BirdsEye {
    /// Figure title (empty for none).
    pub title: String,
    /// Reference (ground-truth) trajectory, drawn as a thick black line.
    pub reference: Vec<(f64, f64)>,
    /// `(sensor name, detections)` per sensor, e.g. `("radar", …)`, `("LiDAR", …)`.
    pub detections: Vec<(String, Vec<(f64, f64)>)>,
    /// `(track id, positions)` per track stretch. Entries with the same id are one track drawn
    /// in several stretches: they share a colour and get one `#id` label, at the end of the
    /// id's last stretch. Colours go to the distinct ids in ascending order (a fixed palette,
    /// then evenly spread hues), so tracks of one figure never share a colour and never use the
    /// first two sensor colours or the highlight colour. Labels that would overlap a label
    /// already placed are dropped (the highlighted track's first, then by ascending id).
    pub tracks: Vec<(u64, Vec<(f64, f64)>)>,
    /// The target's track (e.g. the one matched to the reference): drawn thick in a red of its
    /// own on top of the reference and named in the legend; the other tracks are drawn thin
    /// and muted. `None` (or an id not in `tracks`): every track drawn alike.
    pub highlight: Option<u64>,
}

/// Write `view` as `path` (PNG) and the same name with `.svg`, 1000×800.
pub fn birdseye(path: impl AsRef<Path>, view: &BirdsEye) -> Result<(), PlotError> {
    birdseye_with(path, view, &PlotOptions::default())
}

/// Write `view` as `path` (PNG) and the same name with `.svg`, with the given size options.
pub fn birdseye_with(
    path: impl AsRef<Path>,
    view: &BirdsEye,
    options: &PlotOptions,
) -> Result<(), PlotError> {
    render(path.as_ref(), options, view)
}

/// Tracks listed one by one in the legend up to this many; beyond, one summary entry.
const MAX_LISTED_TRACKS: usize = 6;
/// Label candidates considered at most (the greedy placement is quadratic).
const MAX_LABEL_CANDIDATES: usize = 400;

fn finite(p: &(f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// Runs of consecutive finite points.
fn runs(pts: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    pts.split(|p| !finite(p)).filter(|r| !r.is_empty())
}

/// Greedy, deterministic label decluttering: keep each box (in candidate order) unless it
/// leaves `bounds` or overlaps a box already kept. Returns the kept indices.
pub(crate) fn declutter(boxes: &[Rect4], bounds: (i32, i32)) -> Vec<usize> {
    let mut kept: Vec<usize> = Vec::new();
    for (i, b) in boxes.iter().enumerate() {
        let inside = b.0 >= 0 && b.1 >= 0 && b.2 <= bounds.0 && b.3 <= bounds.1;
        let clear = kept.iter().all(|&k| {
            let t = boxes[k];
            !(t.0 < b.2 && b.0 < t.2 && t.1 < b.3 && b.1 < t.3)
        });
        if inside && clear {
            kept.push(i);
        }
    }
    kept
}

/// Draw `pts` as lines (one per run of finite points) and mark them occupied.
fn line<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    occupied: &mut Occupancy,
    pts: &[(f64, f64)],
    style: ShapeStyle,
) -> Result<(), Fail> {
    for run in runs(pts) {
        chart.draw_series(LineSeries::new(run.iter().copied(), style))?;
        let px: Vec<(i32, i32)> = run.iter().map(|p| chart::local(chart, *p)).collect();
        occupied.line(&px);
    }
    Ok(())
}

/// A legend-only entry: `label` with a line glyph in `color`.
fn entry<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    st: &Style,
    label: String,
    color: RGBAColor,
    width: f64,
) -> Result<(), Fail> {
    let style = color.stroke_width(st.width(width));
    let len = st.ipx(26.0);
    chart
        .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
        .label(label)
        .legend(move |p| legend_glyph(p, len, Some(style), None));
    Ok(())
}

impl Figure for BirdsEye {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        st: &Style,
    ) -> Result<(), Fail> {
        let everything = || {
            self.reference
                .iter()
                .chain(self.detections.iter().flat_map(|(_, d)| d))
                .chain(self.tracks.iter().flat_map(|(_, t)| t))
        };
        let skipped = everything().filter(|p| !finite(p)).count();
        let x_range = axis::padded(
            Scale::Linear,
            axis::extent(everything().filter(|p| finite(p)).map(|p| p.0)),
            0.04,
        );
        let y_range = axis::padded(
            Scale::Linear,
            axis::extent(everything().filter(|p| finite(p)).map(|p| p.1)),
            0.04,
        );
        let mut chart = chart::build(
            root,
            st,
            &Spec {
                title: &self.title,
                x: AxisReq {
                    label: "east (m)",
                    scale: Scale::Linear,
                    range: x_range,
                },
                y: AxisReq {
                    label: "north (m)",
                    scale: Scale::Linear,
                    range: y_range,
                },
                equal_aspect: true,
            },
        )?;

        let mut ids: Vec<u64> = self.tracks.iter().map(|(id, _)| *id).collect();
        ids.sort_unstable();
        ids.dedup();
        let color_of = |id: u64| track_color(ids.binary_search(&id).unwrap_or(0));
        let highlight = self.highlight.filter(|h| ids.binary_search(h).is_ok());
        let mut occupied = Occupancy::new(&chart, st);
        let mut legend = Vec::new();
        let glyph_len = st.ipx(26.0);

        // Other tracks first, thin and muted, each with a small ring at its start.
        let muted = highlight.is_some();
        let (other_w, other_alpha) = if muted { (1.4, 0.6) } else { (2.2, 1.0) };
        for (id, pts) in self.tracks.iter().filter(|(id, _)| Some(*id) != highlight) {
            let color = color_of(*id).mix(other_alpha);
            line(
                &mut chart,
                &mut occupied,
                pts,
                color.stroke_width(st.width(other_w)),
            )?;
            if let Some(first) = pts.iter().find(|p| finite(p)) {
                chart.draw_series(std::iter::once(marker(
                    *first,
                    Marker::Circle,
                    st.ipx(2.6),
                    WHITE.to_rgba(),
                    Some(color.stroke_width(st.width(1.3))),
                )))?;
            }
        }

        // Detections per sensor.
        for (i, (name, dets)) in self.detections.iter().enumerate() {
            let color = series_color(i);
            let shape = series_marker(i);
            let pts: Vec<(f64, f64)> = dets.iter().copied().filter(finite).collect();
            let (r, alpha) = match pts.len() {
                0..=300 => (3.5, 0.85),
                301..=3000 => (2.6, 0.6),
                _ => (1.8, 0.4),
            };
            let edge = (pts.len() <= 300).then(|| WHITE.stroke_width(st.width(0.6)));
            let r = st.ipx(r);
            let fill = color.mix(alpha);
            chart.draw_series(pts.iter().map(|p| marker(*p, shape, r, fill, edge)))?;
            for p in &pts {
                occupied.point(chart::local(&chart, *p));
            }
            let label = if name.is_empty() {
                format!("sensor {}", i + 1)
            } else {
                name.clone()
            };
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                .label(label.clone())
                .legend(move |p| {
                    legend_glyph(
                        p,
                        glyph_len,
                        None,
                        Some(MarkStyle {
                            shape,
                            r,
                            fill,
                            edge,
                        }),
                    )
                });
            legend.push(label);
        }

        // The reference, prominent, then the highlighted track on top of it.
        if self.reference.iter().any(finite) {
            let style = INK.stroke_width(st.width(4.5));
            line(&mut chart, &mut occupied, &self.reference, style)?;
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                .label("reference")
                .legend(move |p| legend_glyph(p, glyph_len, Some(style), None));
            legend.push("reference".to_owned());
        }
        if let Some(h) = highlight {
            let style = HIGHLIGHT.stroke_width(st.width(2.6));
            for (_, pts) in self.tracks.iter().filter(|(id, _)| *id == h) {
                line(&mut chart, &mut occupied, pts, style)?;
            }
            let label = format!("target's track #{h}");
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())?
                .label(label.clone())
                .legend(move |p| legend_glyph(p, glyph_len, Some(style), None));
            legend.push(label);
        }
        // Legend entries for the other tracks.
        let others: Vec<u64> = ids
            .iter()
            .copied()
            .filter(|id| Some(*id) != highlight)
            .collect();
        match others.len() {
            0 => {}
            n if n <= MAX_LISTED_TRACKS => {
                for id in &others {
                    let label = format!("track #{id}");
                    entry(
                        &mut chart,
                        st,
                        label.clone(),
                        color_of(*id).mix(other_alpha),
                        other_w,
                    )?;
                    legend.push(label);
                }
            }
            n => {
                let label = if muted {
                    format!("{n} other tracks (colour by id)")
                } else {
                    format!("{n} tracks (colour by id)")
                };
                entry(
                    &mut chart,
                    st,
                    label.clone(),
                    color_of(others[0]).mix(other_alpha),
                    other_w,
                )?;
                legend.push(label);
            }
        }

        // One `#id` label per track id, at the end of its last stretch; overlapping ones dropped.
        let mut last_end: BTreeMap<u64, (f64, f64)> = BTreeMap::new();
        for (id, pts) in &self.tracks {
            if let Some(p) = pts.iter().rev().find(|p| finite(p)) {
                last_end.insert(*id, *p);
            }
        }
        let mut order: Vec<u64> = highlight.into_iter().collect();
        order.extend(ids.iter().copied().filter(|id| Some(*id) != highlight));
        order.retain(|id| last_end.contains_key(id));
        order.truncate(MAX_LABEL_CANDIDATES);
        let area = chart.plotting_area().strip_coord_spec();
        let dims = chart::plot_size(&chart);
        let label_style = |id: u64| {
            if Some(id) == highlight {
                st.font(size::NOTE, true, HIGHLIGHT)
            } else {
                st.font(size::NOTE, true, color_of(id))
            }
        };
        let (dx, dy) = (st.ipx(4.0), st.ipx(3.0));
        let text_h = st.px(size::NOTE).round() as i32;
        let labels: Vec<(u64, String, (i32, i32), Rect4)> = order
            .iter()
            .map(|&id| {
                let text = format!("#{id}");
                let (x, y) = chart::local(&chart, last_end[&id]);
                let w = text_width(&area, &text, &label_style(id)).round() as i32;
                let at = (x + dx, y - dy);
                (id, text, at, (at.0, at.1 - text_h, at.0 + w, at.1))
            })
            .collect();
        let boxes: Vec<_> = labels.iter().map(|l| l.3).collect();
        for k in declutter(&boxes, dims) {
            let (id, text, at, b) = &labels[k];
            area.draw(&Text::new(
                text.clone(),
                *at,
                label_style(*id).pos(Pos::new(HPos::Left, VPos::Bottom)),
            ))?;
            occupied.line(&[(b.0, b.1), (b.2, b.3)]);
        }

        let lines_empty = !self.reference.iter().any(finite)
            && self.tracks.iter().all(|(_, t)| !t.iter().any(finite));
        if lines_empty && self.detections.iter().all(|(_, d)| !d.iter().any(finite)) {
            chart::center_note(&chart, st, "no data")?;
        }
        chart::close(&mut chart, st, &occupied, &legend, (skipped, "non-finite"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn declutter_keeps_the_first_of_overlapping_labels_and_drops_outside_ones() {
        let boxes = [
            (10, 10, 40, 20),
            (30, 15, 60, 25), // overlaps the first
            (50, 30, 80, 40), // clear
            (90, 0, 130, 10), // leaves the 100-wide area
            (45, 18, 55, 28), // overlaps only the dropped second: kept
        ];
        assert_eq!(declutter(&boxes, (100, 100)), vec![0, 2, 4]);
        assert!(declutter(&[], (10, 10)).is_empty());
    }
}
