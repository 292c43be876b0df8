//! roadfuse plots: PNG and SVG figures for the evaluation report and the latency benchmarks.
//!
//! Four figure functions, each a pure function of plain data:
//!
//! * [`error_clouds`] — pooled localisation error clouds, one equal-aspect panel per method
//!   with dashed 1/2/5 m range circles;
//! * [`line_chart`] — generic x/y lines with markers, optional ±σ error bars and a legend,
//!   linear or log axes;
//! * [`birdseye`] — bird's-eye view of a segment in a local ENU frame: reference trajectory,
//!   detections per sensor, the target's track highlighted among the others, decluttered id
//!   labels;
//! * [`percentile_plot`] — latency percentile distribution on the HdrHistogram-style
//!   `1/(1−p)` axis (0 %, 90 %, 99 %, 99.9 %, …) against a log latency axis.
//!
//! **Every figure is written twice, side by side:** the caller passes `…/name.png`; the
//! function writes the PNG there and the same figure as SVG to `…/name.svg` in the same
//! directory. Every function has a `*_with` variant taking [`PlotOptions`] (size; default
//! 1000×800).
//!
//! Figures are drawn with `plotters`' chart API (`ChartBuilder`, mesh, axis descriptions,
//! series legends, line series, error bars) on its bitmap backend — into an RGB buffer at 2×
//! supersampling, box-filtered down, encoded with `png` — and on its SVG backend. Text uses
//! Noto Sans embedded at compile time (from the `notosans` crate), registered with plotters'
//! pure-Rust `ab_glyph` text: no system fonts are looked up, no native libraries are needed.
//! (SVG text names the font family; viewers use Noto Sans where installed, else their
//! sans-serif.)
//!
//! Inputs are never trusted: empty series, NaN/infinite values (skipped and counted in a note
//! inside the plot), single points and identical values all give a valid figure; the functions
//! do not panic. Failures are a [`PlotError`] naming the output path. Missing parent
//! directories of the output path are created.
//!
//! ```no_run
//! use roadfuse_plot::{LineChart, Series, line_chart};
//!
//! let chart = LineChart {
//!     title: "Position RMSE against LiDAR rate".into(),
//!     x_label: "LiDAR rate (Hz)".into(),
//!     y_label: "RMSE (m)".into(),
//!     log_x: true,
//!     log_y: false,
//!     series: vec![Series {
//!         name: "SEKF".into(),
//!         points: vec![(10.0, 0.8), (5.0, 0.9), (2.0, 1.1), (1.0, 1.3), (0.5, 1.6)],
//!         errors: vec![0.1, 0.1, 0.15, 0.2, 0.3],
//!     }],
//! };
//! // Writes out/figures/rmse_vs_rate.png and out/figures/rmse_vs_rate.svg.
//! line_chart("out/figures/rmse_vs_rate.png", &chart)?;
//! # Ok::<(), roadfuse_plot::PlotError>(())
//! ```
//!
//! `cargo run -p roadfuse-plot --example gallery` renders one example of each figure to
//! `/tmp/plot-examples/`.

#![forbid(unsafe_code)]

mod axis;
mod birdseye;
mod chart;
mod clouds;
mod error;
mod line;
mod percentile;
mod render;
mod style;

pub use birdseye::{BirdsEye, birdseye, birdseye_with};
pub use clouds::{CIRCLE_RADII_M, ErrorCloud, SVG_MAX_POINTS, error_clouds, error_clouds_with};
pub use error::PlotError;
pub use line::{LineChart, Series, line_chart, line_chart_with};
pub use percentile::{PercentileChart, percentile_plot, percentile_plot_with};
pub use render::PlotOptions;
