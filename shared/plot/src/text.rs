//! Text: the embedded Noto Sans faces (TTF bytes from the `notosans` crate, parsed once with
//! `ab_glyph`), measuring strings, and drawing them anti-aliased either horizontally or rotated
//! 90° to read bottom-to-top (y-axis labels). No system fonts are ever consulted.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use plotters::style::{Color, RGBColor};

use crate::canvas::Area;
use crate::error::Fail;

/// One parsed face plus its vertical metrics in em units.
struct Face {
    font: FontRef<'static>,
    /// `ab_glyph` scale per em: `PxScale` is the ascent-to-descent height, not the em size.
    height_per_em: f32,
    ascent_em: f32,
    descent_em: f32,
    cap_em: f32,
}

impl Face {
    fn parse(bytes: &'static [u8]) -> Option<Face> {
        let font = FontRef::try_from_slice(bytes).ok()?;
        let upem = font.units_per_em()?;
        let cap = font
            .outline(font.glyph_id('H'))
            .map(|o| o.bounds.max.y.abs().max(o.bounds.min.y.abs()))
            .unwrap_or(0.7 * upem);
        Some(Face {
            height_per_em: font.height_unscaled() / upem,
            ascent_em: font.ascent_unscaled() / upem,
            descent_em: -font.descent_unscaled() / upem,
            cap_em: cap / upem,
            font,
        })
    }
}

/// The two embedded faces.
pub(crate) struct Fonts {
    regular: Face,
    bold: Face,
}

static FONTS: OnceLock<Option<Fonts>> = OnceLock::new();

/// The embedded fonts, parsed on first use.
pub(crate) fn fonts() -> Result<&'static Fonts, Fail> {
    FONTS
        .get_or_init(|| {
            Some(Fonts {
                regular: Face::parse(notosans::REGULAR_TTF)?,
                bold: Face::parse(notosans::BOLD_TTF)?,
            })
        })
        .as_ref()
        .ok_or_else(|| Fail::Draw("embedded Noto Sans font failed to parse".to_owned()))
}

/// Size, weight and colour of a piece of text.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TextStyle {
    /// Em size in canvas pixels.
    pub size: f64,
    /// Bold face instead of regular.
    pub bold: bool,
    /// Text colour.
    pub color: RGBColor,
}

/// Horizontal anchor (along the reading direction).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum HAlign {
    Left,
    Center,
    Right,
}

/// Vertical anchor (across the reading direction).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum VAlign {
    /// Ascender line at the anchor.
    Top,
    /// Middle of the capital height at the anchor (visually centred digits and capitals).
    Middle,
    /// Descender line at the anchor.
    Bottom,
}

/// Measured extent of a string, in canvas pixels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Extent {
    /// Advance width.
    pub width: f64,
    /// Ascender above the baseline.
    pub ascent: f64,
    /// Descender below the baseline (positive).
    pub descent: f64,
    /// Capital height above the baseline.
    pub cap: f64,
}

impl Extent {
    /// Line height (ascender + descender).
    pub(crate) fn height(&self) -> f64 {
        self.ascent + self.descent
    }
}

impl Fonts {
    fn face(&self, bold: bool) -> &Face {
        if bold { &self.bold } else { &self.regular }
    }

    /// Width and vertical metrics of `text` in `style`.
    pub(crate) fn measure(&self, text: &str, style: &TextStyle) -> Extent {
        let face = self.face(style.bold);
        let size = style.size as f32;
        let scaled = face
            .font
            .as_scaled(PxScale::from(size * face.height_per_em));
        let mut width = 0f32;
        let mut prev = None;
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(p) = prev {
                width += scaled.kern(p, id);
            }
            width += scaled.h_advance(id);
            prev = Some(id);
        }
        Extent {
            width: f64::from(width),
            ascent: f64::from(face.ascent_em * size),
            descent: f64::from(face.descent_em * size),
            cap: f64::from(face.cap_em * size),
        }
    }

    /// Draw `text` anchored at `(x, y)` (canvas pixels). With `rotated`, the text reads
    /// bottom-to-top and the anchors apply in the text's own frame (so `HAlign::Center` centres
    /// it vertically on the canvas and `VAlign::Top` puts its ascender line at `x`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn draw(
        &self,
        area: &Area<'_>,
        text: &str,
        (x, y): (f64, f64),
        style: &TextStyle,
        h: HAlign,
        v: VAlign,
        rotated: bool,
    ) -> Result<(), Fail> {
        if text.is_empty() {
            return Ok(());
        }
        let ext = self.measure(text, style);
        let face = self.face(style.bold);
        let scale = PxScale::from(style.size as f32 * face.height_per_em);
        let scaled = face.font.as_scaled(scale);
        // Baseline origin relative to the anchor, in the text's own frame (u right, v down).
        let bu = match h {
            HAlign::Left => 0.0,
            HAlign::Center => -0.5 * ext.width,
            HAlign::Right => -ext.width,
        };
        let bv = match v {
            VAlign::Top => ext.ascent,
            VAlign::Middle => 0.5 * ext.cap,
            VAlign::Bottom => -ext.descent,
        };
        // Unrotated text is laid out directly in canvas coordinates (sub-pixel exact);
        // rotated text in anchor-relative coordinates, then turned pixel by pixel.
        let (ox, oy) = if rotated { (bu, bv) } else { (x + bu, y + bv) };
        let (ax, ay) = (x.round() as i32, y.round() as i32);
        let mut caret = 0f32;
        let mut prev = None;
        let mut failure: Option<Fail> = None;
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(p) = prev {
                caret += scaled.kern(p, id);
            }
            prev = Some(id);
            let glyph = id.with_scale_and_position(scale, point(ox as f32 + caret, oy as f32));
            caret += scaled.h_advance(id);
            let Some(outline) = face.font.outline_glyph(glyph) else {
                continue;
            };
            let b = outline.px_bounds();
            let (bx, by) = (b.min.x as i32, b.min.y as i32);
            outline.draw(|gx, gy, cov| {
                if failure.is_some() || cov < 1.0 / 255.0 {
                    return;
                }
                let (lx, ly) = (bx + gx as i32, by + gy as i32);
                let p = if rotated {
                    (ax + ly, ay - lx - 1)
                } else {
                    (lx, ly)
                };
                let color = style.color.mix(f64::from(cov.min(1.0)));
                if let Err(e) = area.draw_pixel(p, &color) {
                    failure = Some(Fail::from(e));
                }
            });
            if let Some(e) = failure.take() {
                return Err(e);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_fonts_parse_and_measure() {
        let f = fonts().unwrap();
        let style = TextStyle {
            size: 20.0,
            bold: false,
            color: RGBColor(0, 0, 0),
        };
        let e = f.measure("latency (µs) 99.9%", &style);
        assert!(e.width > 100.0 && e.width < 250.0, "{}", e.width);
        assert!(e.cap > 10.0 && e.cap < e.ascent, "{e:?}");
        assert!(e.descent > 0.0);
        let bold = f.measure(
            "latency (µs) 99.9%",
            &TextStyle {
                bold: true,
                ..style
            },
        );
        assert!(bold.width > e.width);
        assert_eq!(f.measure("", &style).width, 0.0);
    }

    #[test]
    fn glyphs_used_in_labels_exist() {
        let f = fonts().unwrap();
        for c in "µ−×—…≤#%".chars() {
            assert_ne!(f.regular.font.glyph_id(c).0, 0, "missing glyph {c:?}");
        }
    }
}
