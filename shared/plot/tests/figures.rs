//! End-to-end tests of the four figure functions: each writes a decodable PNG of the requested
//! size and a well-formed SVG next to it, draws what it should (checked on the PNG's pixels
//! and on the SVG's elements), and survives hostile input (empty, NaN/inf, single points,
//! identical x, non-positive values on log axes) without panicking.

use std::path::{Path, PathBuf};

use roadfuse_plot::{
    BirdsEye, ErrorCloud, LineChart, PercentileChart, PlotError, PlotOptions, Series, birdseye,
    birdseye_with, error_clouds, error_clouds_with, line_chart, line_chart_with, percentile_plot,
    percentile_plot_with,
};

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// A decoded RGB image.
struct Image {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Image {
    fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * self.width + x) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Pixels in the window `[x0, x1) × [y0, y1)` satisfying `pred`.
    fn count(
        &self,
        (x0, y0, x1, y1): (u32, u32, u32, u32),
        pred: impl Fn([u8; 3]) -> bool,
    ) -> usize {
        let mut n = 0;
        for y in y0..y1.min(self.height) {
            for x in x0..x1.min(self.width) {
                if pred(self.pixel(x, y)) {
                    n += 1;
                }
            }
        }
        n
    }
}

/// Read `path`, check the PNG signature, decode it as 8-bit RGB.
fn decode(path: &Path) -> Image {
    let bytes = std::fs::read(path).expect("figure file exists");
    assert!(bytes.len() > 8, "{} is too short", path.display());
    assert_eq!(bytes[..8], PNG_SIGNATURE, "{} is not a PNG", path.display());
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("PNG header");
    let mut rgb = vec![0; reader.output_buffer_size().expect("buffer size")];
    let info = reader.next_frame(&mut rgb).expect("PNG data");
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert_eq!(info.bit_depth, png::BitDepth::Eight);
    rgb.truncate(info.buffer_size());
    Image {
        width: info.width,
        height: info.height,
        rgb,
    }
}

/// The SVG written next to the PNG `png`: exists, is an SVG document. Returns its text.
fn svg(png: &Path) -> String {
    let path = png.with_extension("svg");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{} next to the PNG: {e}", path.display()));
    assert!(
        text.trim_start().starts_with("<svg"),
        "{} is not an SVG",
        path.display()
    );
    assert!(
        text.trim_end().ends_with("</svg>"),
        "{} is not closed",
        path.display()
    );
    text
}

/// Decode the PNG and read the SVG of one figure.
fn figure(png: &Path) -> (Image, String) {
    (decode(png), svg(png))
}

/// `(attributes, content)` of every `<text>` element of an SVG.
fn svg_texts(svg: &str) -> Vec<(String, String)> {
    svg.split("<text")
        .skip(1)
        .filter_map(|rest| {
            let (attrs, body) = rest.split_once('>')?;
            let (content, _) = body.split_once("</text>")?;
            Some((attrs.to_owned(), content.trim().to_owned()))
        })
        .collect()
}

/// Value of attribute `name` in an element's attribute text.
fn attr(attrs: &str, name: &str) -> Option<String> {
    let key = format!(" {name}=\"");
    let start = attrs.find(&key)? + key.len();
    let end = attrs[start..].find('"')?;
    Some(attrs[start..start + end].to_owned())
}

/// Elements `<tag …>` of an SVG whose attributes contain `needle`.
fn count_elements(svg: &str, tag: &str, needle: &str) -> usize {
    svg.split(&format!("<{tag} "))
        .skip(1)
        .filter(|rest| {
            rest.split_once('>')
                .is_some_and(|(a, _)| a.contains(needle))
        })
        .count()
}

fn is_white(p: [u8; 3]) -> bool {
    p == [255, 255, 255]
}

/// Clearly blue (the first palette colour, `#1f77b4`, blended over white).
fn is_blue(p: [u8; 3]) -> bool {
    i32::from(p[2]) - i32::from(p[0]) > 60
}

fn out(dir: &tempfile::TempDir, name: &str) -> PathBuf {
    dir.path().join(name)
}

fn cloud(title: &str, points_m: Vec<(f64, f64)>) -> ErrorCloud {
    ErrorCloud {
        title: title.to_owned(),
        points_m,
    }
}

/// Deterministic pseudo-random points in `[-s, s]²` (no RNG dependency).
fn scatter(n: usize, s: f64) -> Vec<(f64, f64)> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    (0..n)
        .map(|_| (s * next() * next(), s * next() * next()))
        .collect()
}

#[test]
fn error_clouds_writes_png_of_default_and_requested_size() {
    let dir = tempfile::tempdir().unwrap();
    let panels: Vec<ErrorCloud> = ["radar", "EKF", "SEKF", "AEKF"]
        .iter()
        .map(|m| cloud(&format!("{m} — RMSE 1.00 m, n = 2000"), scatter(2000, 2.0)))
        .collect();
    let p = out(&dir, "clouds.png");
    error_clouds(&p, &panels).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (1000, 800));

    let p = out(&dir, "clouds_small.png");
    error_clouds_with(&p, &panels, &PlotOptions::new(640, 480)).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (640, 480));
}

#[test]
fn error_cloud_points_at_the_origin_are_drawn_at_the_panel_centre() {
    let dir = tempfile::tempdir().unwrap();
    let with = out(&dir, "with.png");
    let without = out(&dir, "without.png");
    error_clouds(&with, &[cloud("points", vec![(0.0, 0.0); 500])]).unwrap();
    error_clouds(&without, &[cloud("points", Vec::new())]).unwrap();
    let (a, _) = figure(&with);
    let (b, _) = figure(&without);
    assert_ne!(a.rgb, b.rgb, "points must change the figure");

    // The origin is the centre of the (single, symmetric) plot area, which sits slightly right
    // of and below the image centre because of the axis labels and title.
    let window = (440, 330, 620, 490);
    assert!(
        a.count(window, is_blue) > 10,
        "expected blue markers near the panel centre"
    );
    assert_eq!(b.count(window, is_blue), 0, "no markers without points");
    // Without points the figure is still not blank (axes, circles, "no data").
    assert!(b.count((0, 0, b.width, b.height), |p| !is_white(p)) > 1000);
}

#[test]
fn error_clouds_handle_hostile_input() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<ErrorCloud>)> = vec![
        ("empty_panel", vec![cloud("", Vec::new())]),
        (
            "nan_inf",
            vec![cloud(
                "bad values",
                vec![
                    (f64::NAN, 0.0),
                    (0.0, f64::INFINITY),
                    (f64::NEG_INFINITY, f64::NAN),
                ],
            )],
        ),
        ("single_point", vec![cloud("one", vec![(0.3, -0.2)])]),
        (
            "outliers",
            vec![cloud("far", vec![(0.0, 0.0), (1e9, -1e9), (50.0, 0.0)])],
        ),
        (
            "three_panels",
            vec![
                cloud("a", scatter(10, 1.0)),
                cloud("b", Vec::new()),
                cloud(&"very long title ".repeat(10), scatter(10, 1.0)),
            ],
        ),
        (
            "nine_panels",
            (0..9)
                .map(|i| cloud(&format!("m{i}"), scatter(100, 3.0)))
                .collect(),
        ),
    ];
    for (name, panels) in cases {
        let p = out(&dir, &format!("{name}.png"));
        error_clouds(&p, &panels).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (img, _) = figure(&p);
        assert_eq!((img.width, img.height), (1000, 800), "{name}");
    }
}

#[test]
fn error_clouds_with_tens_of_thousands_of_points() {
    let dir = tempfile::tempdir().unwrap();
    let panels: Vec<ErrorCloud> = (0..4)
        .map(|i| cloud(&format!("method {i}"), scatter(50_000, 1.0 + f64::from(i))))
        .collect();
    let p = out(&dir, "dense.png");
    error_clouds(&p, &panels).unwrap();
    figure(&p);
}

#[test]
fn error_clouds_without_panels_is_an_error_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = out(&dir, "none.png");
    let err = error_clouds(&p, &[]).unwrap_err();
    assert!(matches!(err, PlotError::InvalidInput { .. }), "{err:?}");
    assert_eq!(err.path(), p);
    assert!(err.to_string().contains("none.png"), "{err}");
    assert!(!p.exists(), "nothing written on error");
}

fn rate_chart(log_x: bool, log_y: bool, series: Vec<Series>) -> LineChart {
    LineChart {
        title: "RMSE against LiDAR rate".to_owned(),
        x_label: "LiDAR rate (Hz)".to_owned(),
        y_label: "RMSE (m)".to_owned(),
        log_x,
        log_y,
        series,
    }
}

fn series(name: &str, points: Vec<(f64, f64)>) -> Series {
    Series {
        name: name.to_owned(),
        points,
        errors: Vec::new(),
    }
}

#[test]
fn line_chart_writes_png_with_log_x() {
    let dir = tempfile::tempdir().unwrap();
    let rates = [10.0, 5.0, 2.0, 1.0, 0.5];
    let chart = rate_chart(
        true,
        false,
        vec![
            series("EKF", rates.iter().map(|r| (*r, 1.0 / r + 0.5)).collect()),
            series("SEKF", rates.iter().map(|r| (*r, 0.8 / r + 0.4)).collect()),
        ],
    );
    let p = out(&dir, "rates.png");
    line_chart(&p, &chart).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (1000, 800));
    // The first series is drawn in the first palette colour.
    assert!(img.count((0, 0, img.width, img.height), is_blue) > 200);

    let p = out(&dir, "rates_wide.png");
    line_chart_with(&p, &chart, &PlotOptions::new(1600, 600)).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (1600, 600));
}

/// The first palette colour as the SVG writes it.
const BLUE_SVG: &str = "#1F77B4";

#[test]
fn line_chart_log_axes_skip_non_positive_values() {
    let dir = tempfile::tempdir().unwrap();
    // Documented behaviour: x <= 0 or y <= 0 on a log axis is skipped, not an error.
    let points = vec![
        (0.0, 1.0),
        (-1.0, 2.0),
        (1.0, 0.0),
        (2.0, -3.0),
        (10.0, 100.0),
        (100.0, 1e4),
    ];
    let positive = points.iter().filter(|(x, y)| *x > 0.0 && *y > 0.0).count();
    let skipped = points.len() - positive;
    let chart = rate_chart(true, true, vec![series("cost", points)]);
    let p = out(&dir, "loglog_partial.png");
    line_chart(&p, &chart).unwrap();
    let (_, svg) = figure(&p);
    // The note states how many were skipped …
    let note = format!("{skipped} points not shown");
    assert!(
        svg_texts(&svg).iter().any(|(_, t)| t.starts_with(&note)),
        "no note {note:?} in {:?}",
        svg_texts(&svg)
    );
    // … and only the positive points got a marker (plus the one in the legend).
    let markers = count_elements(&svg, "circle", &format!("fill=\"{BLUE_SVG}\""));
    assert_eq!(markers, positive + 1);

    // Nothing positive at all: still a valid (empty) figure, saying so.
    let chart = rate_chart(
        true,
        true,
        vec![series("none", vec![(0.0, 0.0), (-1.0, -1.0)])],
    );
    let p = out(&dir, "loglog_empty.png");
    line_chart(&p, &chart).unwrap();
    let (_, svg) = figure(&p);
    let texts = svg_texts(&svg);
    assert!(texts.iter().any(|(_, t)| t == "no data"), "{texts:?}");
    assert!(
        texts
            .iter()
            .any(|(_, t)| t.starts_with("2 points not shown"))
    );
}

#[test]
fn line_chart_draws_error_bars_where_given() {
    let dir = tempfile::tempdir().unwrap();
    let blue_line = format!("stroke=\"{BLUE_SVG}\"");
    let mut s = series("EKF", vec![(1.0, 1.0), (2.0, 1.5), (5.0, 1.2), (10.0, 0.9)]);
    // Two usable σ; zero and NaN draw no bar.
    s.errors = vec![0.2, 0.3, 0.0, f64::NAN];
    let bars = s
        .errors
        .iter()
        .filter(|e| e.is_finite() && **e > 0.0)
        .count();
    let p = out(&dir, "bars.png");
    line_chart(&p, &rate_chart(true, false, vec![s.clone()])).unwrap();
    let (img, svg) = figure(&p);
    // Each bar is a vertical stroke and two caps in the series colour.
    assert_eq!(count_elements(&svg, "line", &blue_line), 3 * bars);

    let mut plain = s.clone();
    plain.errors.clear();
    let p0 = out(&dir, "no_bars.png");
    line_chart(&p0, &rate_chart(true, false, vec![plain])).unwrap();
    let (img0, svg0) = figure(&p0);
    assert_eq!(count_elements(&svg0, "line", &blue_line), 0);
    // The bars add series-coloured pixels to the PNG too.
    let all = (0, 0, img.width, img.height);
    assert!(img.count(all, is_blue) > img0.count(all, is_blue) + 20);

    // `errors` shorter than `points`: the points past its end get no bar.
    let mut short = s.clone();
    short.errors = vec![0.2];
    let p1 = out(&dir, "one_bar.png");
    line_chart(&p1, &rate_chart(true, false, vec![short])).unwrap();
    let (_, svg1) = figure(&p1);
    assert_eq!(count_elements(&svg1, "line", &blue_line), 3);
}

/// The `x1` of every vertical `<line>` (an error bar's stroke) in `stroke`'s colour.
fn bar_columns(svg: &str, stroke: &str) -> Vec<f64> {
    let attr = |tag: &str, name: &str| -> Option<f64> {
        let (_, rest) = tag.split_once(&format!(" {name}=\""))?;
        rest.split('"').next()?.parse().ok()
    };
    svg.split("<line ")
        .skip(1)
        .filter_map(|rest| rest.split_once('>').map(|(a, _)| format!(" {a}")))
        .filter(|a| a.contains(&format!("stroke=\"{stroke}\"")))
        .filter_map(|a| {
            let (x1, x2) = (attr(&a, "x1")?, attr(&a, "x2")?);
            (x1 == x2).then_some(x1)
        })
        .collect()
}

#[test]
fn error_bars_of_series_at_one_x_stand_side_by_side() {
    // Two series with the same points and bars: drawn on the same x, the second's bars would
    // hide the first's. They are dodged apart, by the same small shift at every point.
    let dir = tempfile::tempdir().unwrap();
    let pts = vec![(1.0, 1.0), (10.0, 2.0)];
    let mut a = series("a", pts.clone());
    a.errors = vec![0.3, 0.3];
    let mut b = series("b", pts);
    b.errors = vec![0.3, 0.3];
    let p = out(&dir, "dodged.png");
    line_chart(&p, &rate_chart(true, false, vec![a.clone(), b])).unwrap();
    let (_, svg) = figure(&p);
    let (xa, xb) = (bar_columns(&svg, BLUE_SVG), bar_columns(&svg, "#FF7F0E"));
    assert_eq!((xa.len(), xb.len()), (2, 2), "{xa:?} {xb:?}");
    let shifts: Vec<f64> = xa.iter().zip(&xb).map(|(a, b)| b - a).collect();
    assert!(shifts.iter().all(|d| *d >= 3.0), "apart: {shifts:?}");
    assert!(
        (shifts[0] - shifts[1]).abs() <= 1.0,
        "same shift: {shifts:?}"
    );
    // One series alone is not moved: its bars stand where its undodged points are.
    let p1 = out(&dir, "alone.png");
    line_chart(&p1, &rate_chart(true, false, vec![a])).unwrap();
    let (_, svg1) = figure(&p1);
    let alone = bar_columns(&svg1, BLUE_SVG);
    assert!(
        alone.iter().zip(&xa).all(|(s, d)| s > d),
        "{alone:?} {xa:?}"
    );
}

#[test]
fn log_y_error_bars_reaching_zero_stop_at_the_axis() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = series("cost", vec![(1.0, 1.0), (10.0, 10.0), (100.0, 100.0)]);
    s.errors = vec![5.0, 20.0, 1e6];
    let p = out(&dir, "log_bars.png");
    line_chart(&p, &rate_chart(true, true, vec![s])).unwrap();
    let (img, svg) = figure(&p);
    assert_eq!(
        count_elements(&svg, "line", &format!("stroke=\"{BLUE_SVG}\"")),
        9
    );
    assert_eq!((img.width, img.height), (1000, 800));
}

#[test]
fn text_is_drawn_from_the_embedded_font() {
    let dir = tempfile::tempdir().unwrap();
    let p = out(&dir, "title.png");
    line_chart(
        &p,
        &rate_chart(
            false,
            false,
            vec![series("a", vec![(0.0, 1.0), (1.0, 2.0)])],
        ),
    )
    .unwrap();
    let (img, svg) = figure(&p);
    // The title's glyphs darken the top band of the PNG (no system font was needed for it).
    let dark = |p: [u8; 3]| p.iter().all(|c| *c < 100);
    assert!(img.count((300, 0, 700, 40), dark) > 100);
    // The SVG names the embedded family.
    let texts = svg_texts(&svg);
    let (attrs, _) = texts
        .iter()
        .find(|(_, t)| t == "RMSE against LiDAR rate")
        .expect("title text");
    assert_eq!(
        attr(attrs, "font-family").as_deref(),
        Some("Noto Sans, sans-serif")
    );
}

#[test]
fn line_chart_handles_degenerate_input() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, LineChart)> = vec![
        ("no_series", rate_chart(false, false, Vec::new())),
        (
            "empty_series",
            rate_chart(true, false, vec![series("a", Vec::new())]),
        ),
        (
            "single_point",
            rate_chart(false, false, vec![series("a", vec![(1.0, 2.0)])]),
        ),
        (
            "single_point_log",
            rate_chart(true, true, vec![series("a", vec![(5.0, 2.0)])]),
        ),
        (
            "identical_x",
            rate_chart(
                false,
                false,
                vec![series("a", vec![(3.0, 1.0), (3.0, 2.0), (3.0, 5.0)])],
            ),
        ),
        (
            "identical_everything",
            rate_chart(false, false, vec![series("a", vec![(0.0, 0.0); 3])]),
        ),
        (
            "nan_inf",
            rate_chart(
                false,
                false,
                vec![
                    series(
                        "a",
                        vec![
                            (f64::NAN, 1.0),
                            (1.0, f64::INFINITY),
                            (2.0, 3.0),
                            (3.0, 4.0),
                        ],
                    ),
                    series("", vec![(f64::NAN, f64::NAN)]),
                ],
            ),
        ),
        (
            "many_series",
            rate_chart(
                false,
                false,
                (0..40)
                    .map(|i| {
                        series(
                            &format!("s{i}"),
                            vec![(0.0, f64::from(i)), (1.0, f64::from(i) + 1.0)],
                        )
                    })
                    .collect(),
            ),
        ),
        (
            "tiny_span",
            rate_chart(
                false,
                false,
                vec![series("a", vec![(1.0, 1e9), (2.0, 1e9 + 1e-3)])],
            ),
        ),
    ];
    for (name, chart) in cases {
        let p = out(&dir, &format!("{name}.png"));
        line_chart(&p, &chart).unwrap_or_else(|e| panic!("{name}: {e}"));
        figure(&p);
    }
}

#[test]
fn values_too_large_to_span_are_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let chart = rate_chart(
        false,
        false,
        vec![series("a", vec![(-f64::MAX, 0.0), (f64::MAX, 1.0)])],
    );
    let p = out(&dir, "overflow.png");
    match line_chart(&p, &chart) {
        Ok(()) => {
            figure(&p);
        }
        Err(e) => {
            assert!(matches!(e, PlotError::InvalidInput { .. }), "{e:?}");
            assert_eq!(e.path(), p);
        }
    }
}

fn segment_view() -> BirdsEye {
    let reference: Vec<(f64, f64)> = (0..50)
        .map(|i| (f64::from(i), 0.05 * f64::from(i)))
        .collect();
    BirdsEye {
        title: "segment".to_owned(),
        detections: vec![
            (
                "radar".to_owned(),
                reference.iter().map(|(x, y)| (x + 0.5, y - 0.4)).collect(),
            ),
            (
                "LiDAR".to_owned(),
                reference
                    .iter()
                    .step_by(5)
                    .map(|(x, y)| (x - 0.1, y + 0.1))
                    .collect(),
            ),
        ],
        tracks: vec![
            (
                1,
                reference.iter().map(|(x, y)| (x + 0.2, y + 0.1)).collect(),
            ),
            (
                42,
                reference
                    .iter()
                    .skip(20)
                    .map(|(x, y)| (x + 0.1, y + 3.5))
                    .collect(),
            ),
        ],
        reference,
        highlight: None,
    }
}

#[test]
fn birdseye_writes_png() {
    let dir = tempfile::tempdir().unwrap();
    let p = out(&dir, "bev.png");
    birdseye(&p, &segment_view()).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (1000, 800));
    assert!(
        img.count((0, 0, img.width, img.height), is_blue) > 50,
        "radar markers"
    );

    let p = out(&dir, "bev_square.png");
    birdseye_with(&p, &segment_view(), &PlotOptions::new(800, 800)).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (800, 800));
}

/// The highlight red as the SVG writes it, and its pixels in the PNG.
const HIGHLIGHT_SVG: &str = "#E41A1C";

fn is_highlight(p: [u8; 3]) -> bool {
    p[0] > 180 && p[1] < 80 && p[2] < 80
}

#[test]
fn birdseye_highlights_the_target_track_and_labels_each_id_once() {
    let dir = tempfile::tempdir().unwrap();
    let mut view = segment_view();
    // Track 42 is the target's, broken into five stretches along the reference.
    let stretches: Vec<(u64, Vec<(f64, f64)>)> = (0..5)
        .map(|k| {
            let pts = view
                .reference
                .iter()
                .skip(k * 10)
                .take(8)
                .map(|(x, y)| (x + 0.1, y - 0.1))
                .collect();
            (42, pts)
        })
        .collect();
    view.tracks = vec![(1, view.tracks[0].1.clone())];
    view.tracks.extend(stretches);
    view.highlight = Some(42);
    let p = out(&dir, "bev_highlight.png");
    birdseye(&p, &view).unwrap();
    let (img, svg) = figure(&p);
    // Every stretch of the highlighted track is drawn in the highlight colour …
    assert_eq!(
        count_elements(&svg, "polyline", &format!("stroke=\"{HIGHLIGHT_SVG}\"")),
        5 + 1, // and the legend glyph
    );
    assert!(img.count((0, 0, img.width, img.height), is_highlight) > 200);
    // … the track is named in the legend, and its id is labelled exactly once.
    let texts = svg_texts(&svg);
    let count = |s: &str| texts.iter().filter(|(_, t)| t == s).count();
    assert_eq!(count("#42"), 1, "{texts:?}");
    assert_eq!(count("#1"), 1, "{texts:?}");
    assert!(
        texts.iter().any(|(_, t)| t.contains("track #42")),
        "{texts:?}"
    );

    // Without a highlight, nothing is drawn in the highlight colour.
    view.highlight = None;
    let p = out(&dir, "bev_plain.png");
    birdseye(&p, &view).unwrap();
    let (img, svg) = figure(&p);
    assert_eq!(
        count_elements(&svg, "polyline", &format!("stroke=\"{HIGHLIGHT_SVG}\"")),
        0
    );
    assert_eq!(img.count((0, 0, img.width, img.height), is_highlight), 0);
    assert_eq!(
        svg_texts(&svg).iter().filter(|(_, t)| t == "#42").count(),
        1
    );
}

#[test]
fn birdseye_drops_overlapping_labels() {
    let dir = tempfile::tempdir().unwrap();
    // 30 tracks ending at the same place: their labels would all overlap, so one is kept.
    let view = BirdsEye {
        tracks: (0..30u64)
            .map(|id| (id, vec![(-10.0 - id as f64, -5.0), (0.0, 0.0)]))
            .collect(),
        ..BirdsEye::default()
    };
    let p = out(&dir, "bev_crowded.png");
    birdseye(&p, &view).unwrap();
    let (_, svg) = figure(&p);
    let labels = svg_texts(&svg)
        .into_iter()
        .filter(|(_, t)| t.starts_with('#'))
        .count();
    assert_eq!(labels, 1);
}

#[test]
fn birdseye_handles_degenerate_input() {
    let dir = tempfile::tempdir().unwrap();
    let mut many_tracks = segment_view();
    many_tracks.tracks = (0..100u64)
        .map(|id| {
            (
                id * 7,
                vec![(f64::from(id as u32), 0.0), (f64::from(id as u32), 5.0)],
            )
        })
        .collect();
    let cases: Vec<(&str, BirdsEye)> = vec![
        ("empty", BirdsEye::default()),
        (
            "nan",
            BirdsEye {
                reference: vec![
                    (f64::NAN, 0.0),
                    (1.0, 1.0),
                    (2.0, f64::INFINITY),
                    (3.0, 3.0),
                ],
                detections: vec![("radar".to_owned(), vec![(f64::NAN, f64::NAN)])],
                tracks: vec![(7, vec![(f64::NAN, 1.0)])],
                ..BirdsEye::default()
            },
        ),
        (
            "single_point",
            BirdsEye {
                detections: vec![("".to_owned(), vec![(10.0, 10.0)])],
                ..BirdsEye::default()
            },
        ),
        (
            "vertical_line",
            BirdsEye {
                reference: vec![(5.0, 0.0), (5.0, 100.0)],
                ..BirdsEye::default()
            },
        ),
        ("many_tracks", many_tracks),
    ];
    for (name, view) in cases {
        let p = out(&dir, &format!("{name}.png"));
        birdseye(&p, &view).unwrap_or_else(|e| panic!("{name}: {e}"));
        figure(&p);
    }
}

fn latency_series(name: &str, scale: f64) -> (String, Vec<(f64, f64)>) {
    let pts = (0..=60)
        .map(|i| {
            let t = f64::from(i) / 10.0;
            let p = 100.0 * (1.0 - 10f64.powf(-t));
            (p, scale * (1.0 + t * t))
        })
        .collect();
    (name.to_owned(), pts)
}

#[test]
fn percentile_plot_writes_png() {
    let dir = tempfile::tempdir().unwrap();
    let chart = PercentileChart {
        title: "latency".to_owned(),
        y_label: "latency (µs)".to_owned(),
        series: vec![
            latency_series("iceoryx2", 3.0),
            latency_series("channel", 7.0),
        ],
    };
    let p = out(&dir, "pct.png");
    percentile_plot(&p, &chart).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (1000, 800));
    assert!(img.count((0, 0, img.width, img.height), is_blue) > 200);

    let p = out(&dir, "pct_small.png");
    percentile_plot_with(&p, &chart, &PlotOptions::new(500, 400)).unwrap();
    let (img, _) = figure(&p);
    assert_eq!((img.width, img.height), (500, 400));
}

/// The tick labels of one axis of a percentile plot's SVG: `(label, position)` where the
/// position is the `y` (left axis) or `x` (bottom axis) attribute.
fn axis_labels(svg: &str, left: bool) -> Vec<(String, f64)> {
    svg_texts(svg)
        .into_iter()
        .filter(|(a, _)| {
            if left {
                attr(a, "text-anchor").as_deref() == Some("end")
            } else {
                attr(a, "text-anchor").as_deref() == Some("middle")
                    && attr(a, "dy").as_deref() == Some("0.76em")
            }
        })
        .filter_map(|(a, t)| {
            let pos = attr(&a, if left { "y" } else { "x" })?.parse().ok()?;
            Some((t, pos))
        })
        .collect()
}

#[test]
fn percentile_plot_has_a_log_latency_axis() {
    let dir = tempfile::tempdir().unwrap();
    let chart = PercentileChart {
        title: "latency".to_owned(),
        y_label: "latency (µs)".to_owned(),
        series: vec![latency_series("a", 3.0), latency_series("b", 7.0)],
    };
    let p = out(&dir, "pct_log.png");
    percentile_plot(&p, &chart).unwrap();
    let (_, svg) = figure(&p);
    let ticks: Vec<(f64, f64)> = axis_labels(&svg, true)
        .into_iter()
        .filter_map(|(t, y)| Some((t.parse::<f64>().ok()?, y)))
        .collect();
    assert!(ticks.len() >= 3, "{ticks:?}");
    // Equal ratios are equal distances: pixels per decade are the same between any two ticks.
    let (v0, y0) = ticks[0];
    let per_decade: Vec<f64> = ticks[1..]
        .iter()
        .map(|(v, y)| (y0 - y) / (v / v0).log10())
        .collect();
    for k in &per_decade {
        assert!(
            (k - per_decade[0]).abs() < 2.0,
            "{ticks:?} → {per_decade:?}"
        );
    }
    // … which a linear axis would not give: the values span more than a decade.
    assert!(ticks.last().unwrap().0 / v0 >= 10.0, "{ticks:?}");
}

#[test]
fn percentile_axis_ends_at_the_data() {
    let dir = tempfile::tempdir().unwrap();
    let labels_for = |top: f64, name: &str| {
        let pts: Vec<(f64, f64)> = (0..=30)
            .map(|i| {
                let p = 100.0 * (1.0 - 10f64.powf(-top * f64::from(i) / 30.0));
                (p, 1.0 + f64::from(i))
            })
            .collect();
        let chart = PercentileChart {
            series: vec![("a".to_owned(), pts)],
            ..PercentileChart::default()
        };
        let p = out(&dir, name);
        percentile_plot(&p, &chart).unwrap();
        let (_, svg) = figure(&p);
        axis_labels(&svg, false)
            .into_iter()
            .map(|(t, _)| t)
            .collect::<Vec<_>>()
    };
    // Data up to 99.9 % (three nines): the axis stops there.
    assert_eq!(
        labels_for(3.0, "p999.png"),
        ["0 %", "90 %", "99 %", "99.9 %"]
    );
    // Up to 99.95 %: the next label, 99.99 %, ends the axis.
    let l = labels_for(-(0.0005f64.log10()), "p9995.png");
    assert_eq!(l.last().map(String::as_str), Some("99.99 %"), "{l:?}");
    assert!(!l.iter().any(|s| s == "99.999 %"), "{l:?}");
}

#[test]
fn percentile_plot_handles_degenerate_input() {
    let dir = tempfile::tempdir().unwrap();
    let chart = |series: Vec<(String, Vec<(f64, f64)>)>| PercentileChart {
        title: String::new(),
        y_label: "latency (µs)".to_owned(),
        series,
    };
    let cases: Vec<(&str, PercentileChart)> = vec![
        ("no_series", chart(Vec::new())),
        ("empty_series", chart(vec![("a".to_owned(), Vec::new())])),
        (
            "single_point",
            chart(vec![("a".to_owned(), vec![(50.0, 10.0)])]),
        ),
        (
            // p = 100 and p < 0 cannot be placed on a 1/(1-p) axis: skipped.
            "out_of_range_percentiles",
            chart(vec![(
                "a".to_owned(),
                vec![
                    (-1.0, 1.0),
                    (0.0, 2.0),
                    (99.0, 3.0),
                    (100.0, 4.0),
                    (150.0, 5.0),
                ],
            )]),
        ),
        (
            "nan_inf",
            chart(vec![(
                "a".to_owned(),
                vec![
                    (f64::NAN, 1.0),
                    (50.0, f64::NAN),
                    (90.0, f64::INFINITY),
                    (99.0, 2.0),
                ],
            )]),
        ),
        (
            "constant",
            chart(vec![("a".to_owned(), vec![(0.0, 5.0), (99.99, 5.0)])]),
        ),
        (
            "unsorted",
            chart(vec![(
                "a".to_owned(),
                vec![(99.9, 9.0), (0.0, 1.0), (90.0, 3.0)],
            )]),
        ),
    ];
    for (name, c) in cases {
        let p = out(&dir, &format!("{name}.png"));
        percentile_plot(&p, &c).unwrap_or_else(|e| panic!("{name}: {e}"));
        figure(&p);
    }
}

#[test]
fn invalid_options_are_an_error_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let p = out(&dir, "tiny.png");
    let err = line_chart_with(&p, &LineChart::default(), &PlotOptions::new(0, 0)).unwrap_err();
    assert!(matches!(err, PlotError::InvalidOptions { .. }), "{err:?}");
    assert!(err.to_string().contains("tiny.png"));
    assert!(!p.exists());
}

#[test]
fn unwritable_path_is_an_io_error_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    // The output path is an existing directory.
    let err = percentile_plot(dir.path(), &PercentileChart::default()).unwrap_err();
    assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    assert_eq!(err.path(), dir.path());
    // A parent that is a file.
    let file = out(&dir, "file");
    std::fs::write(&file, b"x").unwrap();
    let p = file.join("fig.png");
    let err = birdseye(&p, &BirdsEye::default()).unwrap_err();
    assert!(matches!(err, PlotError::Io { .. }), "{err:?}");
    assert!(err.to_string().contains("fig.png"), "{err}");
}

#[test]
fn missing_parent_directories_are_created() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a").join("b").join("fig.png");
    line_chart(
        &p,
        &rate_chart(
            false,
            false,
            vec![series("a", vec![(0.0, 1.0), (1.0, 2.0)])],
        ),
    )
    .unwrap();
    figure(&p);
}

#[test]
fn an_svg_output_path_is_an_error_not_an_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    // The SVG goes next to the PNG under the same stem; a `.svg` path would collide with it.
    let p = out(&dir, "fig.svg");
    let err = line_chart(&p, &LineChart::default()).unwrap_err();
    assert!(matches!(err, PlotError::InvalidInput { .. }), "{err:?}");
    assert_eq!(err.path(), p);
    assert!(!p.exists());
}
