//! The visual house style shared by every figure: colour palette, marker shapes (as plotters
//! elements), per-id track colours, and text sizes (in logical pixels of a 1000×800 figure).

use plotters::backend::DrawingBackend;
use plotters::element::{Drawable, PointCollection};
use plotters::style::{Color, RGBAColor, RGBColor, ShapeStyle};
use plotters_backend::{BackendCoord, DrawingErrorKind};

/// Series colours (the "tab10" palette): distinguishable, print- and colour-blind-friendlier
/// than pure RGB primaries.
pub(crate) const PALETTE: [RGBColor; 10] = [
    RGBColor(0x1f, 0x77, 0xb4), // blue
    RGBColor(0xff, 0x7f, 0x0e), // orange
    RGBColor(0x2c, 0xa0, 0x2c), // green
    RGBColor(0xd6, 0x27, 0x28), // red
    RGBColor(0x94, 0x67, 0xbd), // purple
    RGBColor(0x8c, 0x56, 0x4b), // brown
    RGBColor(0xe3, 0x77, 0xc2), // pink
    RGBColor(0x7f, 0x7f, 0x7f), // grey
    RGBColor(0xbc, 0xbd, 0x22), // olive
    RGBColor(0x17, 0xbe, 0xcf), // cyan
];

/// Colour of series `i`.
pub(crate) fn series_color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Text and axis colour.
pub(crate) const INK: RGBColor = RGBColor(0x22, 0x22, 0x22);
/// Secondary text (notes, circle labels).
pub(crate) const MUTED: RGBColor = RGBColor(0x66, 0x66, 0x66);
/// Major grid lines.
pub(crate) const GRID: RGBColor = RGBColor(0xdd, 0xdd, 0xdd);
/// Minor grid lines.
pub(crate) const GRID_MINOR: RGBColor = RGBColor(0xef, 0xef, 0xef);
/// Reference geometry (range circles, reference trajectory).
pub(crate) const REFERENCE: RGBColor = RGBColor(0x33, 0x33, 0x33);
/// The bird's-eye view's highlighted track (the target's): a red no track colour uses.
pub(crate) const HIGHLIGHT: RGBColor = RGBColor(0xe4, 0x1a, 0x1c);
/// Background.
pub(crate) const WHITE: RGBColor = RGBColor(0xff, 0xff, 0xff);

/// Text sizes and spacings, logical pixels (multiplied by the canvas scale when drawn).
pub(crate) mod size {
    /// Figure title.
    pub const TITLE: f64 = 20.0;
    /// Axis descriptions.
    pub const LABEL: f64 = 16.0;
    /// Tick labels.
    pub const TICK: f64 = 14.0;
    /// Legend entries.
    pub const LEGEND: f64 = 14.0;
    /// Notes inside the plot area.
    pub const NOTE: f64 = 12.5;
    /// Preferred distance between labelled ticks along x.
    pub const X_TICK_SPACING: f64 = 95.0;
    /// Preferred distance between labelled ticks along y.
    pub const Y_TICK_SPACING: f64 = 70.0;
}

/// Track colours, disjoint from the first sensor colours (blue, orange) so that tracks never
/// look like detections, and from [`HIGHLIGHT`].
const TRACK_PALETTE: [RGBColor; 10] = [
    RGBColor(0x94, 0x67, 0xbd), // purple
    RGBColor(0x2c, 0xa0, 0x2c), // green
    RGBColor(0x1b, 0x7f, 0x79), // teal
    RGBColor(0x17, 0xbe, 0xcf), // cyan
    RGBColor(0x8c, 0x56, 0x4b), // brown
    RGBColor(0xe3, 0x77, 0xc2), // pink
    RGBColor(0xbc, 0xbd, 0x22), // olive
    RGBColor(0x39, 0x3b, 0x79), // navy
    RGBColor(0x84, 0x3c, 0x39), // maroon
    RGBColor(0x63, 0x79, 0x39), // moss
];

/// Colour of the track whose id has rank `rank` among the distinct ids of one figure (ids
/// sorted ascending): the fixed track palette first, then hues spread by the golden angle.
pub(crate) fn track_color(rank: usize) -> RGBColor {
    match TRACK_PALETTE.get(rank) {
        Some(c) => *c,
        None => {
            let h = (rank as f64 * 0.618_033_988_749_895).fract() * 360.0;
            hsl(h, 0.7, 0.42)
        }
    }
}

/// HSL (degrees, 0..1, 0..1) to RGB.
fn hsl(h: f64, s: f64, l: f64) -> RGBColor {
    let c = (1.0 - (2.0 * l - 1.0).abs()) * s;
    let hp = (h / 60.0).rem_euclid(6.0);
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let to = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    RGBColor(to(r), to(g), to(b))
}

/// Marker shapes, cycled per series / sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Marker {
    Circle,
    Square,
    TriangleUp,
    Diamond,
    TriangleDown,
    Plus,
    Cross,
}

/// Marker of series `i`.
pub(crate) fn series_marker(i: usize) -> Marker {
    const ALL: [Marker; 7] = [
        Marker::Circle,
        Marker::Square,
        Marker::TriangleUp,
        Marker::Diamond,
        Marker::TriangleDown,
        Marker::Plus,
        Marker::Cross,
    ];
    ALL[i % ALL.len()]
}

/// How a marker looks: shape, "radius" in backend pixels, fill, optional outline.
#[derive(Debug, Clone, Copy)]
pub(crate) struct MarkStyle {
    pub shape: Marker,
    pub r: i32,
    pub fill: RGBAColor,
    pub edge: Option<ShapeStyle>,
}

/// A plotters element: a marker at a data coordinate (in a series) or a legend glyph at a
/// pixel (a short line and/or a marker in its middle). One type for every shape, drawn with
/// the backend's primitives, so that a series of mixed markers needs no boxed elements.
#[derive(Debug, Clone)]
pub(crate) struct Glyph<C> {
    at: C,
    /// Line to the right of `at`: length in pixels and style.
    line: Option<(i32, ShapeStyle)>,
    mark: Option<MarkStyle>,
    /// Marker centre's offset right of `at`, pixels.
    mark_dx: i32,
}

/// A marker of `shape` centred at `at` with "radius" `r` backend pixels, filled with `fill`,
/// optionally outlined by `edge`.
pub(crate) fn marker<C>(
    at: C,
    shape: Marker,
    r: i32,
    fill: RGBAColor,
    edge: Option<ShapeStyle>,
) -> Glyph<C> {
    Glyph {
        at,
        line: None,
        mark: Some(MarkStyle {
            shape,
            r,
            fill,
            edge,
        }),
        mark_dx: 0,
    }
}

/// A legend glyph at `p` (pixels, the left end): a `len`-pixel line in `line` and/or a marker
/// in its middle.
pub(crate) fn legend_glyph(
    p: (i32, i32),
    len: i32,
    line: Option<ShapeStyle>,
    mark: Option<MarkStyle>,
) -> Glyph<(i32, i32)> {
    Glyph {
        at: p,
        line: line.map(|s| (len, s)),
        mark,
        mark_dx: len / 2,
    }
}

impl<'a, C> PointCollection<'a, C> for &'a Glyph<C> {
    type Point = &'a C;
    type IntoIter = std::iter::Once<&'a C>;

    fn point_iter(self) -> Self::IntoIter {
        std::iter::once(&self.at)
    }
}

impl<C, DB: DrawingBackend> Drawable<DB> for Glyph<C> {
    fn draw<I: Iterator<Item = BackendCoord>>(
        &self,
        mut pos: I,
        backend: &mut DB,
        _: (u32, u32),
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        let Some((x, y)) = pos.next() else {
            return Ok(());
        };
        if let Some((len, style)) = &self.line {
            backend.draw_path(vec![(x, y), (x + len, y)], style)?;
        }
        if let Some(m) = &self.mark {
            draw_mark(backend, (x + self.mark_dx, y), m)?;
        }
        Ok(())
    }
}

fn draw_mark<DB: DrawingBackend>(
    backend: &mut DB,
    (x, y): BackendCoord,
    m: &MarkStyle,
) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
    let r = m.r.max(1);
    let rf = f64::from(r);
    let pts = |v: &[(f64, f64)]| -> Vec<BackendCoord> {
        v.iter()
            .map(|(dx, dy)| (x + (dx * rf).round() as i32, y + (dy * rf).round() as i32))
            .collect()
    };
    let fill = m.fill.filled();
    let polygon = |backend: &mut DB, v: Vec<BackendCoord>| {
        backend.fill_polygon(v.iter().copied(), &fill)?;
        if let Some(e) = &m.edge {
            let mut closed = v.clone();
            closed.extend(v.first().copied());
            backend.draw_path(closed, e)?;
        }
        Ok(())
    };
    match m.shape {
        Marker::Circle => {
            backend.draw_circle((x, y), r as u32, &fill, true)?;
            if let Some(e) = &m.edge {
                backend.draw_circle((x, y), r as u32, e, false)?;
            }
            Ok(())
        }
        Marker::Square => polygon(
            backend,
            pts(&[(-0.9, -0.9), (0.9, -0.9), (0.9, 0.9), (-0.9, 0.9)]),
        ),
        Marker::TriangleUp => polygon(backend, pts(&[(0.0, -1.25), (1.08, 0.62), (-1.08, 0.62)])),
        Marker::TriangleDown => {
            polygon(backend, pts(&[(0.0, 1.25), (1.08, -0.62), (-1.08, -0.62)]))
        }
        Marker::Diamond => polygon(
            backend,
            pts(&[(0.0, -1.25), (1.0, 0.0), (0.0, 1.25), (-1.0, 0.0)]),
        ),
        Marker::Plus | Marker::Cross => {
            let (a, b) = if m.shape == Marker::Plus {
                (
                    pts(&[(-1.2, 0.0), (1.2, 0.0)]),
                    pts(&[(0.0, -1.2), (0.0, 1.2)]),
                )
            } else {
                (
                    pts(&[(-0.95, -0.95), (0.95, 0.95)]),
                    pts(&[(-0.95, 0.95), (0.95, -0.95)]),
                )
            };
            let pen = m.fill.stroke_width((rf * 0.55).round().max(1.0) as u32);
            backend.draw_path(a, &pen)?;
            backend.draw_path(b, &pen)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn track_colours_are_distinct_and_avoid_sensor_colours() {
        for i in 0..30 {
            for j in 0..i {
                assert_ne!(track_color(i), track_color(j), "{i} vs {j}");
            }
            assert_ne!(track_color(i), series_color(0));
            assert_ne!(track_color(i), series_color(1));
            assert_ne!(track_color(i), HIGHLIGHT);
        }
    }
}
