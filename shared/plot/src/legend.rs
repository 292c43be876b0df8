//! Legends: a boxed list of swatches (line and/or marker) and labels, placed automatically in
//! whichever corner or edge of the plot hides the fewest data pixels.

use plotters::style::{Color, RGBColor};

use crate::canvas::{Canvas, Rect};
use crate::error::Fail;
use crate::frame::Frame;
use crate::style::{INK, Marker, WHITE, size};
use crate::text::{HAlign, VAlign};

/// How an entry's line swatch is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum LineKind {
    Solid,
    /// Thick solid line (reference geometry).
    Thick,
}

/// One legend row.
#[derive(Debug, Clone)]
pub(crate) struct Entry {
    pub label: String,
    pub color: RGBColor,
    pub line: Option<LineKind>,
    pub marker: Option<Marker>,
}

/// Sample points every `step` canvas pixels along a polyline (for legend placement).
pub(crate) fn densify(pts: &[(f64, f64)], step: f64, out: &mut Vec<(f64, f64)>) {
    if let Some(first) = pts.first() {
        out.push(*first);
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        if !len.is_finite() {
            continue;
        }
        let n = (len / step).ceil().min(10_000.0) as usize;
        for i in 1..=n {
            let t = i as f64 / n as f64;
            out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
        }
    }
}

/// Draw the legend for `entries` inside `frame`'s plot, covering as few of the `occupied`
/// canvas pixels as possible and never overlapping the `avoid` box (e.g. corner notes) unless
/// there is no other place.
pub(crate) fn draw(
    cv: &Canvas<'_>,
    frame: &Frame,
    entries: &[Entry],
    occupied: &[(f64, f64)],
    avoid: Option<Rect>,
) -> Result<(), Fail> {
    if entries.is_empty() {
        return Ok(());
    }
    let ts = frame.ts;
    let l = |v: f64| cv.px(v * ts);
    let font = cv.font(size::LEGEND * ts, false, INK);
    let ext = cv.measure("Ag", &font);
    let row = ext.height() * 1.2;
    let pad = l(7.0);
    let swatch = l(30.0);
    let margin = l(8.0);
    let plot = frame.plot;

    // Fit as many rows as the plot height allows; summarise the rest.
    let max_rows = (((plot.h() - 2.0 * margin - 2.0 * pad) / row).floor() as usize).max(1);
    let mut shown: Vec<Entry> = entries.to_vec();
    if shown.len() > max_rows {
        let hidden = shown.len() - (max_rows - 1);
        shown.truncate(max_rows - 1);
        shown.push(Entry {
            label: format!("… and {hidden} more"),
            color: INK,
            line: None,
            marker: None,
        });
    }
    // Labels longer than about half the plot width are cut with "…".
    let max_text = (0.5 * plot.w()).max(l(60.0));
    for e in &mut shown {
        e.label = crate::frame::fit(cv, &e.label, &font, max_text);
    }
    let text_w = shown
        .iter()
        .map(|e| cv.measure(&e.label, &font).width)
        .fold(0.0, f64::max);
    let bw = (pad + swatch + l(6.0) + text_w + pad).min(plot.w() - 2.0 * margin);
    let bh = 2.0 * pad + row * shown.len() as f64;

    // Candidate positions, in order of preference on ties.
    let (xl, xr, xc) = (
        plot.x0 + margin,
        plot.x1 - margin - bw,
        0.5 * (plot.x0 + plot.x1 - bw),
    );
    let (yt, yb, yc) = (
        plot.y0 + margin,
        plot.y1 - margin - bh,
        0.5 * (plot.y0 + plot.y1 - bh),
    );
    let candidates = [
        (xr, yt),
        (xl, yt),
        (xr, yb),
        (xl, yb),
        (xc, yt),
        (xc, yb),
        (xr, yc),
        (xl, yc),
    ];
    let grow = l(4.0);
    let stride = (occupied.len() / 200_000).max(1);
    let score = |(x, y): (f64, f64)| {
        let r = Rect {
            x0: x - grow,
            y0: y - grow,
            x1: x + bw + grow,
            y1: y + bh + grow,
        };
        let hits = occupied
            .iter()
            .step_by(stride)
            .filter(|p| r.contains(**p))
            .count();
        let blocked =
            avoid.is_some_and(|a| a.x0 < r.x1 && r.x0 < a.x1 && a.y0 < r.y1 && r.y0 < a.y1);
        if blocked {
            hits + occupied.len() + 1
        } else {
            hits
        }
    };
    let mut best = candidates[0];
    let mut best_score = usize::MAX;
    for c in candidates {
        let s = score(c);
        if s < best_score {
            best = c;
            best_score = s;
        }
    }

    let bx = Rect {
        x0: best.0,
        y0: best.1,
        x1: best.0 + bw,
        y1: best.1 + bh,
    };
    cv.fill_rect(&bx, WHITE.mix(0.88))?;
    cv.stroke_rect(&bx, &cv.pen(RGBColor(0xbb, 0xbb, 0xbb).to_rgba(), 1.0))?;
    for (i, e) in shown.iter().enumerate() {
        let cy = bx.y0 + pad + row * (i as f64 + 0.5);
        let (sx0, sx1) = (bx.x0 + pad, bx.x0 + pad + swatch);
        match e.line {
            Some(LineKind::Solid) => {
                cv.polyline(
                    &[(sx0, cy), (sx1, cy)],
                    &cv.pen(e.color.to_rgba(), 2.0),
                    &cv.full,
                )?;
            }
            Some(LineKind::Thick) => {
                cv.polyline(
                    &[(sx0, cy), (sx1, cy)],
                    &cv.pen(e.color.to_rgba(), 5.0),
                    &cv.full,
                )?;
            }
            None => {}
        }
        if let Some(m) = e.marker {
            let edge = cv.pen(WHITE.to_rgba(), 0.8);
            cv.marker(
                (0.5 * (sx0 + sx1), cy),
                m,
                l(4.0),
                e.color.to_rgba(),
                Some(&edge),
            )?;
        }
        cv.text(
            &e.label,
            (sx1 + l(6.0), cy),
            &font,
            HAlign::Left,
            VAlign::Middle,
        )?;
    }
    Ok(())
}
