//! The axes frame of one chart panel: lays out the title, tick labels and axis descriptions
//! around a plot rectangle, builds both axes (optionally with equal aspect so that circles stay
//! round), draws grid, ticks and labels, maps plot-space coordinates to canvas pixels, and adds
//! in-plot notes ("no data", skipped-value counts).

use plotters::style::Color;

use crate::axis::{self, Axis, Scale};
use crate::canvas::{Canvas, Rect};
use crate::error::Fail;
use crate::style::{GRID, GRID_MINOR, INK, MUTED, WHITE, size};
use crate::text::{HAlign, TextStyle, VAlign};

/// One axis as requested by a figure.
pub(crate) struct AxisReq<'a> {
    /// Axis description ("east error (m)"); empty for none.
    pub label: &'a str,
    pub scale: Scale,
    /// Plot-space range before any equal-aspect widening.
    pub range: (f64, f64),
}

/// Everything a panel needs to lay itself out.
pub(crate) struct FrameSpec<'a> {
    pub title: &'a str,
    pub x: AxisReq<'a>,
    pub y: AxisReq<'a>,
    /// One plot-space unit spans the same number of pixels on both axes.
    pub equal_aspect: bool,
    /// Multiplier on all text sizes and spacings (small panels use < 1).
    pub text_scale: f64,
}

/// A laid-out, drawn panel frame.
pub(crate) struct Frame {
    /// Plot rectangle in canvas pixels.
    pub plot: Rect,
    pub x: Axis,
    pub y: Axis,
    /// Text scale the frame was laid out with.
    pub ts: f64,
}

impl Frame {
    /// Plot-space coordinates → canvas pixels.
    pub(crate) fn to_px(&self, (tx, ty): (f64, f64)) -> (f64, f64) {
        (
            self.plot.x0 + self.x.frac(tx) * self.plot.w(),
            self.plot.y1 - self.y.frac(ty) * self.plot.h(),
        )
    }

    /// Canvas pixels per plot-space unit along x.
    pub(crate) fn px_per_unit_x(&self) -> f64 {
        self.plot.w() / (self.x.hi - self.x.lo)
    }

    /// Draw the plot border (call after the data, so the border stays crisp).
    pub(crate) fn finish(&self, cv: &Canvas<'_>) -> Result<(), Fail> {
        cv.stroke_rect(&self.plot, &cv.pen(INK.to_rgba(), 1.0))
    }

    /// Large muted text in the middle of the plot ("no data").
    pub(crate) fn center_note(&self, cv: &Canvas<'_>, text: &str) -> Result<(), Fail> {
        let style = cv.font(size::LABEL * self.ts, false, MUTED);
        let c = (
            0.5 * (self.plot.x0 + self.plot.x1),
            0.5 * (self.plot.y0 + self.plot.y1),
        );
        cv.text(text, c, &style, HAlign::Center, VAlign::Middle)
    }

    /// Small muted lines in the lower-left corner of the plot, on a translucent white box;
    /// returns the box (for the legend to avoid).
    pub(crate) fn corner_notes(
        &self,
        cv: &Canvas<'_>,
        lines: &[String],
    ) -> Result<Option<Rect>, Fail> {
        if lines.is_empty() {
            return Ok(None);
        }
        let style = cv.font(size::NOTE * self.ts, false, MUTED);
        let pad = cv.px(5.0 * self.ts);
        let ext = cv.measure("Ag", &style);
        let row = ext.height() * 1.15;
        let w = lines
            .iter()
            .map(|l| cv.measure(l, &style).width)
            .fold(0.0, f64::max);
        let h = row * lines.len() as f64;
        let x0 = self.plot.x0 + pad;
        let y1 = self.plot.y1 - pad;
        let bg = Rect {
            x0,
            y0: y1 - h - pad,
            x1: x0 + w + 2.0 * pad,
            y1,
        };
        cv.fill_rect(&bg, WHITE.mix(0.8))?;
        for (i, line) in lines.iter().enumerate() {
            let y = bg.y0 + 0.5 * pad + row * i as f64;
            cv.text(line, (x0 + pad, y), &style, HAlign::Left, VAlign::Top)?;
        }
        Ok(Some(bg))
    }
}

/// `text`, cut at the end with "…" if it is wider than `max_w` canvas pixels.
pub(crate) fn fit(cv: &Canvas<'_>, text: &str, style: &TextStyle, max_w: f64) -> String {
    if cv.measure(text, style).width <= max_w {
        return text.to_owned();
    }
    let chars: Vec<char> = text.chars().collect();
    // Binary search for the longest prefix that fits together with the ellipsis.
    let (mut lo, mut hi) = (0usize, chars.len());
    while lo < hi {
        let mid = (lo + hi).div_ceil(2);
        let candidate: String = chars[..mid].iter().collect::<String>() + "…";
        if cv.measure(&candidate, style).width <= max_w {
            lo = mid;
        } else {
            hi = mid - 1;
        }
    }
    chars[..lo].iter().collect::<String>().trim_end().to_owned() + "…"
}

/// Lay out and draw a panel frame inside `outer` (canvas pixels).
pub(crate) fn draw(cv: &Canvas<'_>, outer: Rect, spec: &FrameSpec<'_>) -> Result<Frame, Fail> {
    let ts = spec.text_scale;
    let l = |v: f64| cv.px(v * ts);
    let mut area = outer.inset(l(12.0), l(10.0), l(16.0), l(10.0));

    // Title (drawn once the plot is placed, centred over it), shrunk to fit if needed.
    let mut title_style = cv.font(size::TITLE * ts, true, INK);
    let title_y = area.y0;
    let mut title = spec.title.to_owned();
    if !title.is_empty() {
        let w = cv.measure(&title, &title_style).width;
        if w > area.w() {
            title_style.size *= (area.w() / w).max(0.7);
        }
        title = fit(cv, &title, &title_style, area.w());
        let ext = cv.measure(&title, &title_style);
        area = area.inset(0.0, ext.height() + l(8.0), 0.0, 0.0);
    }

    let tick_font = cv.font(size::TICK * ts, false, INK);
    let label_font = cv.font(size::LABEL * ts, false, INK);
    let tick_ext = cv.measure("0", &tick_font);
    let label_ext = cv.measure("Ag", &label_font);
    let tick_len = l(5.0);
    let gap = l(4.0);
    let x_area = tick_len
        + gap
        + tick_ext.height()
        + if spec.x.label.is_empty() {
            0.0
        } else {
            gap + label_ext.height()
        };
    let y_desc = if spec.y.label.is_empty() {
        0.0
    } else {
        label_ext.height() + 2.0 * gap
    };
    let top = 0.5 * tick_ext.height() + l(2.0);

    let mut y_tick_w = cv.measure("0.0", &tick_font).width;
    let mut right = l(4.0);
    let mut built = None;
    for _ in 0..4 {
        let plot = area.inset(tick_len + gap + y_tick_w + y_desc, top, right, x_area);
        let (xr, yr) = if spec.equal_aspect {
            axis::equal_aspect(spec.x.range, spec.y.range, plot.w(), plot.h())
        } else {
            (spec.x.range, spec.y.range)
        };
        let xa = axis::build(
            spec.x.scale,
            xr.0,
            xr.1,
            plot.w() / l(1.0),
            size::X_TICK_SPACING,
        )?;
        // Equal-aspect axes share one tick spacing, so both get the same step.
        let y_spacing = if spec.equal_aspect {
            size::X_TICK_SPACING
        } else {
            size::Y_TICK_SPACING
        };
        let ya = axis::build(spec.y.scale, yr.0, yr.1, plot.h() / l(1.0), y_spacing)?;
        let new_w = ya
            .major
            .iter()
            .map(|(_, s)| cv.measure_label(s, &tick_font).width)
            .fold(0.0, f64::max);
        // The last x label is centred on the right edge at most: keep half of it inside.
        let new_right = xa
            .major
            .last()
            .filter(|(t, _)| xa.frac(*t) > 0.9)
            .map(|(_, s)| 0.5 * cv.measure_label(s, &tick_font).width)
            .unwrap_or(0.0)
            .max(l(4.0));
        let settled = (new_w - y_tick_w).abs() < 0.5 && (new_right - right).abs() < 0.5;
        built = Some((plot, xa, ya));
        if settled {
            break;
        }
        y_tick_w = new_w;
        right = new_right;
    }
    let Some((plot, x, y)) = built else {
        return Err(Fail::Draw("axis layout did not run".to_owned()));
    };
    let frame = Frame { plot, x, y, ts };
    if !title.is_empty() {
        let half = 0.5 * cv.measure(&title, &title_style).width;
        // Centred over the plot, but kept inside the panel when it is nearly as wide.
        let (lo, hi) = (area.x0 + half, area.x1 - half);
        let cx = if lo > hi {
            0.5 * (area.x0 + area.x1)
        } else {
            (0.5 * (plot.x0 + plot.x1)).max(lo).min(hi)
        };
        cv.text(
            &title,
            (cx, title_y),
            &title_style,
            HAlign::Center,
            VAlign::Top,
        )?;
    }

    // Grid: minor, then major.
    let minor_pen = cv.pen(GRID_MINOR.to_rgba(), 1.0);
    let major_pen = cv.pen(GRID.to_rgba(), 1.0);
    let vline = |t: f64| {
        let (px, _) = frame.to_px((t, frame.y.lo));
        [(px, plot.y0), (px, plot.y1)]
    };
    let hline = |t: f64| {
        let (_, py) = frame.to_px((frame.x.lo, t));
        [(plot.x0, py), (plot.x1, py)]
    };
    let inside_x = |t: f64| t > frame.x.lo && t < frame.x.hi;
    let inside_y = |t: f64| t > frame.y.lo && t < frame.y.hi;
    for &t in frame.x.minor.iter().filter(|t| inside_x(**t)) {
        cv.polyline(&vline(t), &minor_pen, &cv.full)?;
    }
    for &t in frame.y.minor.iter().filter(|t| inside_y(**t)) {
        cv.polyline(&hline(t), &minor_pen, &cv.full)?;
    }
    for &(t, _) in frame.x.major.iter().filter(|(t, _)| inside_x(*t)) {
        cv.polyline(&vline(t), &major_pen, &cv.full)?;
    }
    for &(t, _) in frame.y.major.iter().filter(|(t, _)| inside_y(*t)) {
        cv.polyline(&hline(t), &major_pen, &cv.full)?;
    }

    // Ticks and tick labels.
    let tick_pen = cv.pen(INK.to_rgba(), 1.0);
    let within = |f: f64| (-1e-9..=1.0 + 1e-9).contains(&f);
    for (t, s) in frame
        .x
        .major
        .iter()
        .filter(|(t, _)| within(frame.x.frac(*t)))
    {
        let (px, _) = frame.to_px((*t, frame.y.lo));
        cv.polyline(
            &[(px, plot.y1), (px, plot.y1 + tick_len)],
            &tick_pen,
            &cv.full,
        )?;
        let at = (px, plot.y1 + tick_len + gap);
        cv.label(s, at, &tick_font, HAlign::Center, VAlign::Top)?;
    }
    for (t, s) in frame
        .y
        .major
        .iter()
        .filter(|(t, _)| within(frame.y.frac(*t)))
    {
        let (_, py) = frame.to_px((frame.x.lo, *t));
        cv.polyline(
            &[(plot.x0 - tick_len, py), (plot.x0, py)],
            &tick_pen,
            &cv.full,
        )?;
        let at = (plot.x0 - tick_len - gap, py);
        cv.label(s, at, &tick_font, HAlign::Right, VAlign::Middle)?;
    }

    // Axis descriptions.
    if !spec.x.label.is_empty() {
        let at = (
            0.5 * (plot.x0 + plot.x1),
            plot.y1 + tick_len + gap + tick_ext.height() + gap,
        );
        cv.text(spec.x.label, at, &label_font, HAlign::Center, VAlign::Top)?;
    }
    if !spec.y.label.is_empty() {
        let at = (
            plot.x0 - tick_len - gap - y_tick_w - y_desc + gap,
            0.5 * (plot.y0 + plot.y1),
        );
        cv.text_up(spec.y.label, at, &label_font, HAlign::Center, VAlign::Top)?;
    }
    Ok(frame)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::canvas::{PlotOptions, render};

    #[test]
    fn equal_aspect_frames_have_the_same_scale_on_both_axes() {
        let dir = tempfile::tempdir().unwrap();
        for (w, h) in [(1000, 800), (600, 1200), (1600, 400), (200, 200)] {
            let mut ratio = None;
            render(&dir.path().join("f.png"), &PlotOptions::new(w, h), |cv| {
                let f = draw(
                    cv,
                    cv.full,
                    &FrameSpec {
                        title: "title",
                        x: AxisReq {
                            label: "east (m)",
                            scale: Scale::Linear,
                            range: (-3.0, 7.0),
                        },
                        y: AxisReq {
                            label: "north (m)",
                            scale: Scale::Linear,
                            range: (-1.0, 1.0),
                        },
                        equal_aspect: true,
                        text_scale: 1.0,
                    },
                )?;
                let per_y = f.plot.h() / (f.y.hi - f.y.lo);
                ratio = Some(f.px_per_unit_x() / per_y);
                // The requested ranges stay visible.
                assert!(f.x.lo <= -3.0 && f.x.hi >= 7.0 && f.y.lo <= -1.0 && f.y.hi >= 1.0);
                Ok(())
            })
            .unwrap();
            let ratio = ratio.unwrap();
            assert!((ratio - 1.0).abs() < 1e-9, "{w}x{h}: {ratio}");
        }
    }
}
