//! The off-screen canvas every figure draws on: figure size options, a 2× supersampled RGB
//! buffer rasterised through plotters' bitmap backend, primitives clipped to rectangles
//! (polylines, dashes, markers, rectangles, text), then a box-filter downsample (which gives
//! anti-aliased lines), PNG encoding and writing the file.

use std::path::Path;

use plotters::backend::BitMapBackend;
use plotters::coord::Shift;
use plotters::drawing::{DrawingArea, IntoDrawingArea};
use plotters::element::{Circle, PathElement, Polygon, Rectangle};
use plotters::style::{Color, RGBAColor, RGBColor, ShapeStyle};

use crate::error::{Fail, PlotError};
use crate::style::{Marker, WHITE};
use crate::text::{Extent, Fonts, HAlign, TextStyle, VAlign, fonts};

/// Supersampling factor: figures are rendered at this multiple of the requested size and
/// box-filtered down.
const SUPERSAMPLE: u32 = 2;

/// Drawing area over the whole (supersampled) canvas, in canvas pixels.
pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Output size of a figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlotOptions {
    /// Width in pixels, [`PlotOptions::MIN_SIDE`]..=[`PlotOptions::MAX_SIDE`].
    pub width: u32,
    /// Height in pixels, [`PlotOptions::MIN_SIDE`]..=[`PlotOptions::MAX_SIDE`].
    pub height: u32,
}

impl PlotOptions {
    /// Smallest accepted width or height.
    pub const MIN_SIDE: u32 = 200;
    /// Largest accepted width or height.
    pub const MAX_SIDE: u32 = 5000;

    /// Options for a `width`×`height` pixel figure.
    pub fn new(width: u32, height: u32) -> Self {
        PlotOptions { width, height }
    }

    fn validate(&self) -> Result<(), String> {
        let ok = |v: u32| (Self::MIN_SIDE..=Self::MAX_SIDE).contains(&v);
        if ok(self.width) && ok(self.height) {
            Ok(())
        } else {
            Err(format!(
                "size {}x{} outside {}..={} pixels per side",
                self.width,
                self.height,
                Self::MIN_SIDE,
                Self::MAX_SIDE
            ))
        }
    }
}

impl Default for PlotOptions {
    /// 1000×800 pixels.
    fn default() -> Self {
        PlotOptions {
            width: 1000,
            height: 800,
        }
    }
}

/// Axis-aligned rectangle in canvas pixels (`x0 <= x1`, `y0 <= y1`, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub(crate) fn w(&self) -> f64 {
        self.x1 - self.x0
    }

    pub(crate) fn h(&self) -> f64 {
        self.y1 - self.y0
    }

    pub(crate) fn contains(&self, (x, y): (f64, f64)) -> bool {
        x >= self.x0 && x <= self.x1 && y >= self.y0 && y <= self.y1
    }

    /// Shrink by the given amounts on each side (never inverting).
    pub(crate) fn inset(&self, left: f64, top: f64, right: f64, bottom: f64) -> Rect {
        let x0 = self.x0 + left;
        let y0 = self.y0 + top;
        let x1 = (self.x1 - right).max(x0 + 1.0);
        let y1 = (self.y1 - bottom).max(y0 + 1.0);
        Rect { x0, y0, x1, y1 }
    }

    /// Split into a `rows`×`cols` grid, row-major.
    pub(crate) fn grid(&self, rows: usize, cols: usize) -> Vec<Rect> {
        let (rows, cols) = (rows.max(1), cols.max(1));
        let (cw, ch) = (self.w() / cols as f64, self.h() / rows as f64);
        (0..rows * cols)
            .map(|i| {
                let (r, c) = ((i / cols) as f64, (i % cols) as f64);
                Rect {
                    x0: self.x0 + c * cw,
                    y0: self.y0 + r * ch,
                    x1: self.x0 + (c + 1.0) * cw,
                    y1: self.y0 + (r + 1.0) * ch,
                }
            })
            .collect()
    }
}

/// Stroke colour and width (canvas pixels).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pen {
    pub color: RGBAColor,
    pub width: f64,
}

impl Pen {
    fn style(&self) -> ShapeStyle {
        ShapeStyle {
            color: self.color,
            filled: false,
            stroke_width: self.width.round().max(1.0) as u32,
        }
    }
}

/// The canvas handed to figure code.
pub(crate) struct Canvas<'a> {
    area: Area<'a>,
    fonts: &'static Fonts,
    /// Canvas pixels per logical pixel (supersampling × figure-size scale).
    pub k: f64,
    /// The whole canvas.
    pub full: Rect,
}

fn to_px((x, y): (f64, f64)) -> (i32, i32) {
    (x.round() as i32, y.round() as i32)
}

/// Liang–Barsky clip of segment `a`–`b` to `r`.
fn clip_segment(a: (f64, f64), b: (f64, f64), r: &Rect) -> Option<((f64, f64), (f64, f64))> {
    if !(a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite()) {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let mut t0 = 0.0f64;
    let mut t1 = 1.0f64;
    for (p, q) in [
        (-dx, a.0 - r.x0),
        (dx, r.x1 - a.0),
        (-dy, a.1 - r.y0),
        (dy, r.y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
            if t0 > t1 {
                return None;
            }
        }
    }
    Some((
        (a.0 + t0 * dx, a.1 + t0 * dy),
        (a.0 + t1 * dx, a.1 + t1 * dy),
    ))
}

impl<'a> Canvas<'a> {
    /// Logical pixels → canvas pixels.
    pub(crate) fn px(&self, logical: f64) -> f64 {
        logical * self.k
    }

    /// Text style with a size in logical pixels.
    pub(crate) fn font(&self, size: f64, bold: bool, color: RGBColor) -> TextStyle {
        TextStyle {
            size: self.px(size),
            bold,
            color,
        }
    }

    /// A pen with a width in logical pixels.
    pub(crate) fn pen(&self, color: RGBAColor, width: f64) -> Pen {
        Pen {
            color,
            width: self.px(width),
        }
    }

    pub(crate) fn measure(&self, text: &str, style: &TextStyle) -> Extent {
        self.fonts.measure(text, style)
    }

    pub(crate) fn text(
        &self,
        text: &str,
        at: (f64, f64),
        style: &TextStyle,
        h: HAlign,
        v: VAlign,
    ) -> Result<(), Fail> {
        self.fonts.draw(&self.area, text, at, style, h, v, false)
    }

    /// Text reading bottom-to-top; anchors apply in the text's frame.
    pub(crate) fn text_up(
        &self,
        text: &str,
        at: (f64, f64),
        style: &TextStyle,
        h: HAlign,
        v: VAlign,
    ) -> Result<(), Fail> {
        self.fonts.draw(&self.area, text, at, style, h, v, true)
    }

    /// Extent of a tick label, where `base^exp` renders `exp` as a superscript.
    pub(crate) fn measure_label(&self, text: &str, style: &TextStyle) -> Extent {
        match text.split_once('^') {
            None => self.measure(text, style),
            Some((base, exp)) => {
                let b = self.measure(base, style);
                let e = self.measure(exp, &superscript_style(style));
                Extent {
                    width: b.width + e.width,
                    ascent: b.ascent.max(e.ascent + SUPERSCRIPT_RISE * style.size),
                    ..b
                }
            }
        }
    }

    /// Draw a tick label (see [`Canvas::measure_label`]).
    pub(crate) fn label(
        &self,
        text: &str,
        (x, y): (f64, f64),
        style: &TextStyle,
        h: HAlign,
        v: VAlign,
    ) -> Result<(), Fail> {
        let Some((base, exp)) = text.split_once('^') else {
            return self.text(text, (x, y), style, h, v);
        };
        let total = self.measure_label(text, style).width;
        let left = match h {
            HAlign::Left => x,
            HAlign::Center => x - 0.5 * total,
            HAlign::Right => x - total,
        };
        let b = self.measure(base, style);
        self.text(base, (left, y), style, HAlign::Left, v)?;
        let baseline = match v {
            VAlign::Top => y + b.ascent,
            VAlign::Middle => y + 0.5 * b.cap,
            VAlign::Bottom => y - b.descent,
        };
        let sup = superscript_style(style);
        let e = self.measure(exp, &sup);
        let exp_baseline = baseline - SUPERSCRIPT_RISE * style.size;
        self.text(
            exp,
            (left + b.width, exp_baseline + e.descent),
            &sup,
            HAlign::Left,
            VAlign::Bottom,
        )
    }

    pub(crate) fn fill_rect(&self, r: &Rect, color: RGBAColor) -> Result<(), Fail> {
        let style = ShapeStyle {
            color,
            filled: true,
            stroke_width: 1,
        };
        self.area.draw(&Rectangle::new(
            [to_px((r.x0, r.y0)), to_px((r.x1, r.y1))],
            style,
        ))?;
        Ok(())
    }

    pub(crate) fn stroke_rect(&self, r: &Rect, pen: &Pen) -> Result<(), Fail> {
        let pts = vec![
            to_px((r.x0, r.y0)),
            to_px((r.x1, r.y0)),
            to_px((r.x1, r.y1)),
            to_px((r.x0, r.y1)),
            to_px((r.x0, r.y0)),
        ];
        self.area.draw(&PathElement::new(pts, pen.style()))?;
        Ok(())
    }

    fn path(&self, run: &[(f64, f64)], pen: &Pen) -> Result<(), Fail> {
        let mut pts: Vec<(i32, i32)> = Vec::with_capacity(run.len());
        for p in run.iter().map(|p| to_px(*p)) {
            if pts.last() != Some(&p) {
                pts.push(p);
            }
        }
        if pts.len() >= 2 {
            self.area.draw(&PathElement::new(pts, pen.style()))?;
        }
        Ok(())
    }

    /// Polyline through `pts` (canvas pixels), clipped to `clip`.
    pub(crate) fn polyline(&self, pts: &[(f64, f64)], pen: &Pen, clip: &Rect) -> Result<(), Fail> {
        let mut run: Vec<(f64, f64)> = Vec::new();
        for seg in pts.windows(2) {
            match clip_segment(seg[0], seg[1], clip) {
                Some((a, b)) => {
                    let continues = run
                        .last()
                        .is_some_and(|l| (l.0 - a.0).abs() < 1e-6 && (l.1 - a.1).abs() < 1e-6);
                    if !continues {
                        self.path(&run, pen)?;
                        run.clear();
                        run.push(a);
                    }
                    run.push(b);
                }
                None => {
                    self.path(&run, pen)?;
                    run.clear();
                }
            }
        }
        self.path(&run, pen)
    }

    /// Dashed polyline: `on` drawn, `off` skipped (canvas pixels along the line), clipped.
    pub(crate) fn dashed(
        &self,
        pts: &[(f64, f64)],
        pen: &Pen,
        on: f64,
        off: f64,
        clip: &Rect,
    ) -> Result<(), Fail> {
        let (on, off) = (on.max(1.0), off.max(1.0));
        let mut drawing = true;
        let mut left = on;
        let mut dash: Vec<(f64, f64)> = Vec::new();
        for seg in pts.windows(2) {
            let (mut a, b) = (seg[0], seg[1]);
            let mut len = (b.0 - a.0).hypot(b.1 - a.1);
            if !len.is_finite() {
                continue;
            }
            if drawing && dash.is_empty() {
                dash.push(a);
            }
            while len > left {
                let t = left / len;
                let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                if drawing {
                    dash.push(p);
                    self.polyline(&dash, pen, clip)?;
                    dash.clear();
                } else {
                    dash.push(p);
                }
                drawing = !drawing;
                len -= left;
                left = if drawing { on } else { off };
                a = p;
            }
            left -= len;
            if drawing {
                dash.push(b);
            }
        }
        if drawing {
            self.polyline(&dash, pen, clip)?;
        }
        Ok(())
    }

    /// Marker centred at `p` (canvas pixels) with "radius" `r` (canvas pixels).
    pub(crate) fn marker(
        &self,
        p: (f64, f64),
        shape: Marker,
        r: f64,
        fill: RGBAColor,
        edge: Option<&Pen>,
    ) -> Result<(), Fail> {
        let (x, y) = p;
        let filled = ShapeStyle {
            color: fill,
            filled: true,
            stroke_width: 1,
        };
        let poly = |pts: &[(f64, f64)]| -> Vec<(i32, i32)> {
            pts.iter().map(|(dx, dy)| to_px((x + dx, y + dy))).collect()
        };
        let outline = |pts: Vec<(i32, i32)>| -> Result<(), Fail> {
            if let Some(pen) = edge {
                let mut closed = pts;
                if let Some(first) = closed.first().copied() {
                    closed.push(first);
                }
                self.area.draw(&PathElement::new(closed, pen.style()))?;
            }
            Ok(())
        };
        match shape {
            Marker::Circle => {
                let c = to_px(p);
                let radius = r.round().max(1.0) as u32;
                self.area.draw(&Circle::new(c, radius, filled))?;
                if let Some(pen) = edge {
                    self.area.draw(&Circle::new(c, radius, pen.style()))?;
                }
            }
            Marker::Square => {
                let s = r * 0.9;
                let pts = poly(&[(-s, -s), (s, -s), (s, s), (-s, s)]);
                self.area.draw(&Polygon::new(pts.clone(), filled))?;
                outline(pts)?;
            }
            Marker::TriangleUp | Marker::TriangleDown => {
                let sgn = if shape == Marker::TriangleUp {
                    1.0
                } else {
                    -1.0
                };
                let s = r * 1.25;
                let pts = poly(&[
                    (0.0, -sgn * s),
                    (0.866 * s, sgn * 0.5 * s),
                    (-0.866 * s, sgn * 0.5 * s),
                ]);
                self.area.draw(&Polygon::new(pts.clone(), filled))?;
                outline(pts)?;
            }
            Marker::Diamond => {
                let s = r * 1.25;
                let pts = poly(&[(0.0, -s), (0.8 * s, 0.0), (0.0, s), (-0.8 * s, 0.0)]);
                self.area.draw(&Polygon::new(pts.clone(), filled))?;
                outline(pts)?;
            }
            Marker::Plus | Marker::Cross => {
                let s = r * 1.2;
                let pen = Pen {
                    color: fill,
                    width: (r * 0.55).max(1.0),
                };
                let (a, b) = if shape == Marker::Plus {
                    ([(-s, 0.0), (s, 0.0)], [(0.0, -s), (0.0, s)])
                } else {
                    let d = s * 0.8;
                    ([(-d, -d), (d, d)], [(-d, d), (d, -d)])
                };
                self.area.draw(&PathElement::new(poly(&a), pen.style()))?;
                self.area.draw(&PathElement::new(poly(&b), pen.style()))?;
            }
        }
        Ok(())
    }
}

/// Superscript baseline rise, in ems of the base text.
const SUPERSCRIPT_RISE: f64 = 0.42;

fn superscript_style(style: &TextStyle) -> TextStyle {
    TextStyle {
        size: style.size * 0.72,
        ..*style
    }
}

/// Average `f`×`f` blocks of an RGB buffer.
fn downsample(buf: &[u8], w: usize, h: usize, f: usize) -> Vec<u8> {
    let (ow, oh) = (w / f, h / f);
    let mut out = vec![0u8; ow * oh * 3];
    let n = (f * f) as u32;
    for oy in 0..oh {
        for ox in 0..ow {
            for c in 0..3 {
                let mut sum = 0u32;
                for dy in 0..f {
                    let row = (oy * f + dy) * w;
                    for dx in 0..f {
                        sum += u32::from(buf[(row + ox * f + dx) * 3 + c]);
                    }
                }
                out[(oy * ow + ox) * 3 + c] = ((sum + n / 2) / n) as u8;
            }
        }
    }
    out
}

fn encode_png(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()?;
    }
    Ok(out)
}

/// Render a figure: validate options, draw with `draw` on a fresh white canvas, encode and
/// write `path` (creating missing parent directories). Nothing is written on failure.
pub(crate) fn render(
    path: &Path,
    options: &PlotOptions,
    draw: impl FnOnce(&Canvas<'_>) -> Result<(), Fail>,
) -> Result<(), PlotError> {
    options
        .validate()
        .map_err(|reason| PlotError::InvalidOptions {
            path: path.to_path_buf(),
            reason,
        })?;
    let fonts = fonts().map_err(|e| e.at(path))?;
    let (w, h) = (options.width * SUPERSAMPLE, options.height * SUPERSAMPLE);
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let area = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let scale = (f64::from(options.width) / 1000.0)
            .min(f64::from(options.height) / 800.0)
            .clamp(0.6, 4.0);
        let canvas = Canvas {
            area,
            fonts,
            k: f64::from(SUPERSAMPLE) * scale,
            full: Rect {
                x0: 0.0,
                y0: 0.0,
                x1: f64::from(w),
                y1: f64::from(h),
            },
        };
        let drawn = canvas
            .area
            .fill(&WHITE.to_rgba())
            .map_err(Fail::from)
            .and_then(|()| draw(&canvas))
            .and_then(|()| canvas.area.present().map_err(Fail::from));
        drawn.map_err(|e| e.at(path))?;
    }
    let small = downsample(&buf, w as usize, h as usize, SUPERSAMPLE as usize);
    let bytes =
        encode_png(&small, options.width, options.height).map_err(|source| PlotError::Encode {
            path: path.to_path_buf(),
            source,
        })?;
    let io = |source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io)?;
    }
    std::fs::write(path, bytes).map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_keeps_inside_and_cuts_crossing_segments() {
        let r = Rect {
            x0: 0.0,
            y0: 0.0,
            x1: 10.0,
            y1: 10.0,
        };
        assert_eq!(
            clip_segment((1.0, 1.0), (2.0, 2.0), &r),
            Some(((1.0, 1.0), (2.0, 2.0)))
        );
        assert_eq!(
            clip_segment((-5.0, 5.0), (15.0, 5.0), &r),
            Some(((0.0, 5.0), (10.0, 5.0)))
        );
        assert_eq!(clip_segment((-5.0, -5.0), (-1.0, 20.0), &r), None);
        assert_eq!(clip_segment((f64::NAN, 0.0), (1.0, 1.0), &r), None);
    }

    #[test]
    fn downsample_averages_blocks() {
        let buf = [0u8, 0, 0, 255, 255, 255, 255, 255, 255, 255, 255, 255];
        assert_eq!(downsample(&buf, 2, 2, 2), vec![191, 191, 191]);
    }

    #[test]
    fn options_are_validated() {
        assert!(PlotOptions::default().validate().is_ok());
        assert!(PlotOptions::new(0, 800).validate().is_err());
        assert!(PlotOptions::new(1000, 100_000).validate().is_err());
    }
}
