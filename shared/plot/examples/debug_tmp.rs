//! scratch
fn main() {
    use roadfuse_plot::*;
    let o = PlotOptions::new(500, 400);
    let pct = PercentileChart { title: "small latency".into(), y_label: "latency (µs)".into(), series: vec![
        ("a".into(), vec![(0.0, 1.0), (50.0, 2.0), (90.0, 3.0), (99.0, 5.0), (99.9, 9.0), (100.0, 20.0)]),
        ("b".into(), vec![(0.0, 2.0), (50.0, 2.5), (90.0, 4.0), (99.0, 7.0), (99.9, 15.0), (f64::NAN, 1.0)])]};
    percentile_plot_with("/tmp/plot-debug/pct_small.png", &pct, &o).unwrap();
    let lc = LineChart { title: "log with junk".into(), x_label: "x".into(), y_label: "y".into(), log_x: true, log_y: false,
        series: vec![Series { name: "s".into(), points: vec![(0.0, 1.0), (1.0, 2.0), (2.0, 2.5), (5.0, 3.0)] },
                     Series { name: "a really long series name that goes on and on and on and on".into(), points: vec![(1.0, 1.0), (5.0, 1.5)] }]};
    line_chart_with("/tmp/plot-debug/line_small.png", &lc, &o).unwrap();
    line_chart_with("/tmp/plot-debug/line_wide.png", &lc, &PlotOptions::new(1800, 500)).unwrap();
    let empty = BirdsEye::default();
    birdseye("/tmp/plot-debug/bev_empty.png", &empty).unwrap();
}
