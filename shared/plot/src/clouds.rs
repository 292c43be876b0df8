//! [`error_clouds`]: the "pooled localisation error clouds" figure — one panel per method in a
//! grid, each a scatter of (east, north) error in metres relative to the reference, on shared
//! equal-aspect axes with dashed range circles at 1, 2 and 5 m.

use std::path::Path;

use plotters::style::Color;

use crate::axis::Scale;
use crate::canvas::{Canvas, PlotOptions, Rect, render};
use crate::error::{Fail, PlotError};
use crate::frame::{self, AxisReq, Frame, FrameSpec};
use crate::style::{INK, MUTED, Marker, REFERENCE, WHITE, series_color, size};
use crate::text::{HAlign, VAlign};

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

/// Write the error-cloud figure for `panels` as a PNG of the default size (1000×800) to `path`.
///
/// Panels are laid out in a near-square grid (2×2 for four methods). All panels share one
/// symmetric axis range, chosen to frame the smallest range circle that contains 99.5 % of all
/// pooled points (beyond 5 m: the 99.5th percentile itself); points outside the view are
/// counted in a note in that panel. Non-finite points are skipped and counted too. An empty
/// `panels` slice is an error ([`PlotError::InvalidInput`]); a panel without points shows
/// "no data".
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
    render(path, options, |cv| draw(cv, panels))
}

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

fn draw(cv: &Canvas<'_>, panels: &[ErrorCloud]) -> Result<(), Fail> {
    let (rows, cols) = grid_shape(panels.len());
    let cells = cv.full.grid(rows, cols);
    let e = view_extent(panels);
    for (i, (panel, cell)) in panels.iter().zip(cells).enumerate() {
        let ts = ((cell.w() / cv.px(500.0)).min(cell.h() / cv.px(400.0))).clamp(0.55, 1.0);
        let frame = frame::draw(
            cv,
            cell,
            &FrameSpec {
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
                text_scale: ts,
            },
        )?;
        draw_panel(cv, &frame, panel, i)?;
    }
    Ok(())
}

fn draw_panel(cv: &Canvas<'_>, frame: &Frame, panel: &ErrorCloud, i: usize) -> Result<(), Fail> {
    let ts = frame.ts;
    let finite: Vec<(f64, f64)> = panel
        .points_m
        .iter()
        .copied()
        .filter(|(e, n)| e.is_finite() && n.is_finite())
        .collect();
    let non_finite = panel.points_m.len() - finite.len();
    let (r, alpha) = marker_style(finite.len());
    let color = series_color(i).mix(alpha);
    let radius = cv.px(r * ts.sqrt());
    // Small cross marking the reference position, under the data.
    let (cx, cy) = frame.to_px((0.0, 0.0));
    cv.marker((cx, cy), Marker::Plus, cv.px(4.0 * ts), INK.to_rgba(), None)?;
    let mut outside = 0usize;
    for p in &finite {
        let q = frame.to_px(*p);
        if frame.plot.contains(q) {
            cv.marker(q, Marker::Circle, radius, color, None)?;
        } else {
            outside += 1;
        }
    }

    // Dashed range circles on top of the cloud, then inline labels at 45° on a white halo.
    let pen = cv.pen(REFERENCE.mix(0.9), 1.2 * ts.max(0.8));
    let label_font = cv.font(size::NOTE * ts, false, REFERENCE);
    let ppm = frame.px_per_unit_x();
    for rm in CIRCLE_RADII_M {
        let rp = rm * ppm;
        let n = ((rp * 0.5).ceil() as usize).clamp(48, 2000);
        let pts: Vec<(f64, f64)> = (0..=n)
            .map(|j| {
                let a = std::f64::consts::TAU * j as f64 / n as f64;
                (cx + rp * a.cos(), cy - rp * a.sin())
            })
            .collect();
        cv.dashed(&pts, &pen, cv.px(6.0 * ts), cv.px(4.0 * ts), &frame.plot)?;
    }
    let pad = cv.px(2.0 * ts);
    let centre_mark = cv.px(6.0 * ts);
    let mut taken = vec![Rect {
        x0: cx - centre_mark,
        y0: cy - centre_mark,
        x1: cx + centre_mark,
        y1: cy + centre_mark,
    }];
    for rm in CIRCLE_RADII_M {
        let d = std::f64::consts::FRAC_1_SQRT_2 * rm * ppm;
        let at = (cx + d, cy - d);
        let text = format!("{rm} m");
        let ext = cv.measure(&text, &label_font);
        let halo = Rect {
            x0: at.0 - 0.5 * ext.width - pad,
            y0: at.1 - 0.5 * ext.cap - pad,
            x1: at.0 + 0.5 * ext.width + pad,
            y1: at.1 + 0.5 * ext.cap + pad,
        };
        let inside = halo.x0 >= frame.plot.x0
            && halo.x1 <= frame.plot.x1
            && halo.y0 >= frame.plot.y0
            && halo.y1 <= frame.plot.y1;
        let overlaps = taken
            .iter()
            .any(|t| t.x0 < halo.x1 && halo.x0 < t.x1 && t.y0 < halo.y1 && halo.y0 < t.y1);
        if inside && !overlaps {
            cv.fill_rect(&halo, WHITE.mix(0.9))?;
            cv.text(&text, at, &label_font, HAlign::Center, VAlign::Middle)?;
            taken.push(halo);
        }
    }

    if finite.is_empty() {
        let style = cv.font(size::LABEL * ts, false, MUTED);
        let at = (
            0.5 * (frame.plot.x0 + frame.plot.x1),
            frame.plot.y0 + 0.25 * frame.plot.h(),
        );
        cv.text("no data", at, &style, HAlign::Center, VAlign::Middle)?;
    }
    frame.finish(cv)?;
    let mut notes = Vec::new();
    if outside > 0 {
        notes.push(format!("{outside} of {} points outside view", finite.len()));
    }
    if non_finite > 0 {
        notes.push(format!("{non_finite} non-finite points skipped"));
    }
    frame.corner_notes(cv, &notes)?;
    Ok(())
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
