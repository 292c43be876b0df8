//! End-to-end tests of the four figure functions: each writes a decodable PNG of the requested
//! size, draws what it should, and survives hostile input (empty, NaN/inf, single points,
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
    let img = decode(&p);
    assert_eq!((img.width, img.height), (1000, 800));

    let p = out(&dir, "clouds_small.png");
    error_clouds_with(&p, &panels, &PlotOptions::new(640, 480)).unwrap();
    let img = decode(&p);
    assert_eq!((img.width, img.height), (640, 480));
}

#[test]
fn error_cloud_points_at_the_origin_are_drawn_at_the_panel_centre() {
    let dir = tempfile::tempdir().unwrap();
    let with = out(&dir, "with.png");
    let without = out(&dir, "without.png");
    error_clouds(&with, &[cloud("points", vec![(0.0, 0.0); 500])]).unwrap();
    error_clouds(&without, &[cloud("points", Vec::new())]).unwrap();
    let a = decode(&with);
    let b = decode(&without);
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
        let img = decode(&p);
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
    decode(&p);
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
    let img = decode(&p);
    assert_eq!((img.width, img.height), (1000, 800));
    // The first series is drawn in the first palette colour.
    assert!(img.count((0, 0, img.width, img.height), is_blue) > 200);

    let p = out(&dir, "rates_wide.png");
    line_chart_with(&p, &chart, &PlotOptions::new(1600, 600)).unwrap();
    let img = decode(&p);
    assert_eq!((img.width, img.height), (1600, 600));
}

#[test]
fn line_chart_log_axes_skip_non_positive_values() {
    let dir = tempfile::tempdir().unwrap();
    // Documented behaviour: x <= 0 or y <= 0 on a log axis is skipped, not an error.
    let chart = rate_chart(
        true,
        true,
        vec![series(
            "cost",
            vec![
                (0.0, 1.0),
                (-1.0, 2.0),
                (1.0, 0.0),
                (2.0, -3.0),
                (10.0, 100.0),
                (100.0, 1e4),
            ],
        )],
    );
    let p = out(&dir, "loglog_partial.png");
    line_chart(&p, &chart).unwrap();
    decode(&p);

    // Nothing positive at all: still a valid (empty) figure.
    let chart = rate_chart(
        true,
        true,
        vec![series("none", vec![(0.0, 0.0), (-1.0, -1.0)])],
    );
    let p = out(&dir, "loglog_empty.png");
    line_chart(&p, &chart).unwrap();
    decode(&p);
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
        decode(&p);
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
            decode(&p);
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
    }
}

#[test]
fn birdseye_writes_png() {
    let dir = tempfile::tempdir().unwrap();
    let p = out(&dir, "bev.png");
    birdseye(&p, &segment_view()).unwrap();
    let img = decode(&p);
    assert_eq!((img.width, img.height), (1000, 800));
    assert!(
        img.count((0, 0, img.width, img.height), is_blue) > 50,
        "radar markers"
    );

    let p = out(&dir, "bev_square.png");
    birdseye_with(&p, &segment_view(), &PlotOptions::new(800, 800)).unwrap();
    let img = decode(&p);
    assert_eq!((img.width, img.height), (800, 800));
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
        decode(&p);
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
    let img = decode(&p);
    assert_eq!((img.width, img.height), (1000, 800));
    assert!(img.count((0, 0, img.width, img.height), is_blue) > 200);

    let p = out(&dir, "pct_small.png");
    percentile_plot_with(&p, &chart, &PlotOptions::new(500, 400)).unwrap();
    let img = decode(&p);
    assert_eq!((img.width, img.height), (500, 400));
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
        decode(&p);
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
    decode(&p);
}
