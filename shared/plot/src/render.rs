//! Turning a figure into files: figure size options, the embedded font registered with
//! plotters, drawing one figure on plotters' bitmap backend (an RGB buffer, 2× supersampled and
//! box-filtered down for smooth edges) and on its SVG backend, PNG encoding, and writing
//! `name.png` next to `name.svg`.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::backend::{BitMapBackend, DrawingBackend, SVGBackend};
use plotters::coord::Shift;
use plotters::drawing::{DrawingArea, IntoDrawingArea};
use plotters::style::{FontStyle, register_font};

use crate::chart::{FAMILY, Style, Target};
use crate::error::{Fail, PlotError};
use crate::style::WHITE;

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

    /// Supersampling factor of the PNG: 2, or 1 for figures so large that the 4× buffer would
    /// be unreasonable (their pixels are small enough anyway).
    fn supersample(&self) -> u32 {
        if u64::from(self.width) * u64::from(self.height) <= 2500 * 2000 {
            2
        } else {
            1
        }
    }

    /// Backend pixels per logical pixel (logical pixels are those of a 1000×800 figure).
    fn scale(&self) -> f64 {
        (f64::from(self.width) / 1000.0)
            .min(f64::from(self.height) / 800.0)
            .clamp(0.6, 4.0)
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

/// A figure that can draw itself on any plotters backend.
pub(crate) trait Figure {
    /// Draw on `root` (already filled white); sizes come from `st`.
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        st: &Style,
    ) -> Result<(), Fail>;
}

static FONTS: OnceLock<bool> = OnceLock::new();

/// Register the embedded Noto Sans (regular and bold) with plotters, once. Plotters' `ab_glyph`
/// text knows only registered fonts, so no system font is ever looked up.
pub(crate) fn register_fonts() -> Result<(), Fail> {
    let ok = *FONTS.get_or_init(|| {
        [FAMILY, "sans-serif"].iter().all(|name| {
            register_font(name, FontStyle::Normal, notosans::REGULAR_TTF).is_ok()
                && register_font(name, FontStyle::Bold, notosans::BOLD_TTF).is_ok()
        })
    });
    if ok {
        Ok(())
    } else {
        Err(Fail::Draw(
            "embedded Noto Sans font failed to parse".to_owned(),
        ))
    }
}

/// The SVG written next to the PNG `path`: same directory and stem, extension `svg`.
pub(crate) fn svg_path(path: &Path) -> PathBuf {
    path.with_extension("svg")
}

/// Draw `fig` on `root`, including the white background and the final flush.
fn draw_on<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    fig: &impl Figure,
    st: &Style,
) -> Result<(), Fail> {
    root.fill(&WHITE)?;
    fig.draw(&root, st)?;
    root.present()?;
    Ok(())
}

/// Render `fig`: validate the options, draw it as PNG and as SVG, then write `path` and its
/// [`svg_path`] (creating missing parent directories). Nothing is written when drawing fails.
pub(crate) fn render(
    path: &Path,
    options: &PlotOptions,
    fig: &impl Figure,
) -> Result<(), PlotError> {
    options
        .validate()
        .map_err(|reason| PlotError::InvalidOptions {
            path: path.to_path_buf(),
            reason,
        })?;
    let svg_path = svg_path(path);
    if svg_path == path {
        return Err(PlotError::InvalidInput {
            path: path.to_path_buf(),
            reason: "the output path must not end in .svg (the SVG is written next to the PNG)"
                .to_owned(),
        });
    }
    register_fonts().map_err(|e| e.at(path))?;

    let ss = options.supersample();
    let (w, h) = (options.width * ss, options.height * ss);
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    let png_style = Style::new(options.scale() * f64::from(ss), Target::Png);
    draw_on(
        BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area(),
        fig,
        &png_style,
    )
    .map_err(|e| e.at(path))?;
    let rgb = downsample(&buf, w as usize, h as usize, ss as usize);
    drop(buf);
    let png =
        encode_png(&rgb, options.width, options.height).map_err(|source| PlotError::Encode {
            path: path.to_path_buf(),
            source,
        })?;

    let mut svg = String::new();
    draw_on(
        SVGBackend::with_string(&mut svg, (options.width, options.height)).into_drawing_area(),
        fig,
        &Style::new(options.scale(), Target::Svg),
    )
    .map_err(|e| e.at(&svg_path))?;

    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |source| PlotError::Io { path: p, source }
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io(path))?;
    }
    std::fs::write(path, png).map_err(io(path))?;
    std::fs::write(&svg_path, svg).map_err(io(&svg_path))
}

/// Average `f`×`f` blocks of an RGB buffer (`f = 1`: a copy).
fn downsample(buf: &[u8], w: usize, h: usize, f: usize) -> Vec<u8> {
    if f <= 1 {
        return buf.to_vec();
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use plotters::style::{FontDesc, FontFamily};

    #[test]
    fn downsample_averages_blocks() {
        let buf = [0u8, 0, 0, 255, 255, 255, 255, 255, 255, 255, 255, 255];
        assert_eq!(downsample(&buf, 2, 2, 2), vec![191, 191, 191]);
        assert_eq!(downsample(&buf, 4, 1, 1), buf.to_vec());
    }

    #[test]
    fn options_are_validated() {
        assert!(PlotOptions::default().validate().is_ok());
        assert!(PlotOptions::new(0, 800).validate().is_err());
        assert!(PlotOptions::new(1000, 100_000).validate().is_err());
        assert_eq!(PlotOptions::default().supersample(), 2);
        assert_eq!(PlotOptions::new(5000, 5000).supersample(), 1);
    }

    #[test]
    fn svg_goes_next_to_the_png() {
        assert_eq!(
            svg_path(Path::new("out/figures/a.png")),
            Path::new("out/figures/a.svg")
        );
        assert_eq!(svg_path(Path::new("fig")), Path::new("fig.svg"));
    }

    /// Text comes only from fonts registered with plotters: the embedded faces measure, while a
    /// family nobody registered is unavailable — there is no fallback to system fonts.
    #[test]
    fn text_uses_only_the_embedded_font() {
        register_fonts().unwrap();
        let ours = FontDesc::new(FontFamily::Name(FAMILY), 20.0, FontStyle::Normal);
        let (w, h) = ours.box_size("latency (µs) 99.9 %").unwrap();
        assert!(w > 100 && w < 260 && h > 10, "{w}×{h}");
        let bold = FontDesc::new(FontFamily::Name(FAMILY), 20.0, FontStyle::Bold);
        assert!(bold.box_size("latency (µs) 99.9 %").unwrap().0 > w);
        for family in [
            FontFamily::Serif,
            FontFamily::Monospace,
            FontFamily::Name("Arial"),
        ] {
            let f = FontDesc::new(family, 20.0, FontStyle::Normal);
            assert!(f.box_size("x").is_err(), "{} resolved", family.as_str());
        }
    }
}
