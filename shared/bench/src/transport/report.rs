//! The transport benchmark's results as data: the rows (one per transport and wait mode, all
//! rounds merged), the roadfuse-layer-against-raw verdicts, the measurements as run, the
//! `transport.json` document ([`Report`]) and its text table ([`table`]).

use std::path::PathBuf;

use roadfuse_runtime::latency::{LatencySet, Summary};
use roadfuse_runtime::transport::WaitMode;
use roadfuse_wire::DetectionFrame;
use serde::Serialize;

use super::udp::{UDP_DETECTION_BYTES, UDP_HEADER_BYTES};
use super::{Options, RATIO_LIMIT, Transport};

/// Percentiles of one figure, µs (nearest rank, as hdrhistogram's `value_at_quantile`).
#[derive(Debug, Clone, Serialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median, µs.
    pub p50_us: f64,
    /// 90th percentile, µs.
    pub p90_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
    /// 99.9th percentile, µs.
    pub p999_us: f64,
    /// 99.99th percentile, µs.
    pub p9999_us: f64,
    /// Maximum, µs.
    pub max_us: f64,
    /// Mean, µs.
    pub mean_us: f64,
}

impl From<Summary> for Percentiles {
    fn from(s: Summary) -> Self {
        let us = |ns: u64| ns as f64 / 1_000.0;
        Self {
            count: s.count,
            p50_us: us(s.p50_ns),
            p90_us: us(s.p90_ns),
            p99_us: us(s.p99_ns),
            p999_us: us(s.p999_ns),
            p9999_us: us(s.p9999_ns),
            max_us: us(s.max_ns),
            mean_us: s.mean_ns / 1_000.0,
        }
    }
}

/// One row of the report: a transport in a wait mode, all rounds merged.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The transport's option value.
    pub transport: &'static str,
    /// The transport's table label.
    pub label: &'static str,
    /// The wait mode.
    pub wait: &'static str,
    /// Measured frames requested (all rounds together).
    pub frames: u64,
    /// Frames recorded.
    pub count: u64,
    /// One-way latency.
    pub one_way: Percentiles,
    /// Round trip.
    pub round_trip: Percentiles,
    /// One-way p99 over raw iceoryx2's one-way p99 in the same wait mode (absent without a raw
    /// row).
    pub one_way_p99_vs_raw: Option<f64>,
    /// The one-way `.hgrm` file.
    pub hgrm_one_way: String,
    /// The round-trip `.hgrm` file.
    pub hgrm_round_trip: String,
}

/// The roadfuse layer against raw iceoryx2 in one wait mode.
#[derive(Debug, Clone, Serialize)]
pub struct Verdict {
    /// The wait mode.
    pub wait: &'static str,
    /// The layer's one-way p99, µs.
    pub roadfuse_one_way_p99_us: f64,
    /// Raw iceoryx2's one-way p99, µs.
    pub raw_one_way_p99_us: f64,
    /// The first over the second.
    pub ratio: f64,
    /// The project's bound on the ratio.
    pub limit: f64,
    /// Whether the ratio is within it.
    pub within_limit: bool,
}

/// `transport.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Always `"transport"`.
    pub benchmark: &'static str,
    /// Size of a [`DetectionFrame`], bytes.
    pub frame_bytes: usize,
    /// Size of a ping datagram, bytes.
    pub udp_ping_bytes: usize,
    /// Detections per ping.
    pub detections: u32,
    /// Frames discarded at the start of every measurement.
    pub warmup: u64,
    /// Pause between an echo and the next ping, µs.
    pub gap_us: u64,
    /// Measurements per row.
    pub rounds: u32,
    /// What one-way means.
    pub one_way_definition: &'static str,
    /// What round trip means.
    pub round_trip_definition: &'static str,
    /// The rows, wait modes outer, transports inner.
    pub rows: Vec<Row>,
    /// The layer against raw iceoryx2, per wait mode with both rows.
    pub roadfuse_vs_raw: Vec<Verdict>,
    /// Every measurement in the order run (to see drift between rounds).
    pub measurements: Vec<Measurement>,
    /// The iceoryx2 prefixes used (all removed afterwards).
    pub iceoryx2_prefixes: Vec<String>,
    /// The iceoryx2 root folders used (all removed afterwards).
    pub iceoryx2_roots: Vec<String>,
}

/// One measurement (a transport, a wait mode, a round) as run.
#[derive(Debug, Clone, Serialize)]
pub struct Measurement {
    /// The transport's option value.
    pub transport: &'static str,
    /// The wait mode.
    pub wait: &'static str,
    /// 1-based.
    pub round: u32,
    /// Measured frames (warm-up not included).
    pub frames: u64,
    /// One-way median, µs.
    pub one_way_p50_us: f64,
    /// One-way p99, µs.
    pub one_way_p99_us: f64,
    /// Wall time of the measurement, set-up and warm-up included.
    pub seconds: f64,
    /// Times the measurement was run again after a failure (`--retries`).
    pub retries: u32,
}

/// The iceoryx2 prefixes and root folders a run used.
#[derive(Debug, Clone, Default)]
pub struct IpcNames {
    /// Prefixes.
    pub prefixes: Vec<String>,
    /// Root folders.
    pub roots: Vec<PathBuf>,
}

/// The report of a run: the rows (`rows[r]` has its one-way figures in metric `2r` of `set`
/// and its round trips in `2r + 1`; `hgrm` their files in the same order), the verdicts and the
/// measurements as run.
pub fn build_report(
    opts: &Options,
    rows: &[(WaitMode, Transport)],
    set: &LatencySet,
    hgrm: &[PathBuf],
    ipc: &IpcNames,
    measurements: Vec<Measurement>,
) -> Report {
    let metrics = set.metrics();
    let path_of = |i: usize| {
        hgrm.get(i)
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    };
    let raw_p99 = |w: WaitMode| {
        rows.iter()
            .position(|&(rw, rt)| rw == w && rt == Transport::Raw)
            .map(|r| metrics[2 * r].summary().p99_ns)
            .filter(|&p| p > 0)
    };
    let out_rows: Vec<Row> = rows
        .iter()
        .enumerate()
        .map(|(r, &(w, t))| {
            let one_way = metrics[2 * r].summary();
            let round_trip = metrics[2 * r + 1].summary();
            Row {
                transport: t.name(),
                label: t.label(),
                wait: w.name(),
                frames: opts.frames,
                count: one_way.count,
                one_way_p99_vs_raw: raw_p99(w).map(|raw| one_way.p99_ns as f64 / raw as f64),
                one_way: one_way.into(),
                round_trip: round_trip.into(),
                hgrm_one_way: path_of(2 * r),
                hgrm_round_trip: path_of(2 * r + 1),
            }
        })
        .collect();
    let verdicts = out_rows
        .iter()
        .filter(|row| row.transport == Transport::Roadfuse.name())
        .filter_map(|row| {
            let raw = out_rows
                .iter()
                .find(|r| r.wait == row.wait && r.transport == Transport::Raw.name())?;
            let ratio = row.one_way_p99_vs_raw?;
            Some(Verdict {
                wait: row.wait,
                roadfuse_one_way_p99_us: row.one_way.p99_us,
                raw_one_way_p99_us: raw.one_way.p99_us,
                ratio,
                limit: RATIO_LIMIT,
                within_limit: ratio <= RATIO_LIMIT,
            })
        })
        .collect();
    Report {
        benchmark: "transport",
        frame_bytes: size_of::<DetectionFrame>(),
        udp_ping_bytes: UDP_HEADER_BYTES + opts.detections as usize * UDP_DETECTION_BYTES,
        detections: opts.detections,
        warmup: opts.warmup,
        gap_us: opts.gap_us,
        rounds: opts.rounds,
        one_way_definition: "the peer's receive time (frame in hand: sample returned, datagram \
                             decoded) minus the time just before the ping's send call \
                             (CLOCK_MONOTONIC on both sides)",
        round_trip_definition: "the echo in hand minus the time just before the ping's send call",
        rows: out_rows,
        roadfuse_vs_raw: verdicts,
        measurements,
        iceoryx2_prefixes: ipc.prefixes.clone(),
        iceoryx2_roots: ipc.roots.iter().map(|p| p.display().to_string()).collect(),
    }
}

/// The text table of a report (what `roadfuse bench transport` prints).
pub fn table(r: &Report) -> String {
    let mut out = format!(
        "DetectionFrame one-way and round trip between two processes (crossbeam: two threads): \
         {} detections ({} B frame, {} B UDP datagram), warm-up {} per measurement, gap {} µs, \
         {} round(s)\n",
        r.detections, r.frame_bytes, r.udp_ping_bytes, r.warmup, r.gap_us, r.rounds
    );
    let retried: Vec<String> = r
        .measurements
        .iter()
        .filter(|m| m.retries > 0)
        .map(|m| {
            format!(
                "{} {} round {} ×{}",
                m.transport, m.wait, m.round, m.retries
            )
        })
        .collect();
    if !retried.is_empty() {
        out.push_str(&format!(
            "measurements run again after a failure (--retries): {}\n",
            retried.join(", ")
        ));
    }
    out.push_str(&format!(
        "{:<20} {:<5} {:>7} | {:>8} {:>8} {:>8} {:>8} {:>9} | {:>8} {:>8} | {:>10}\n",
        "transport",
        "wait",
        "count",
        "1way p50",
        "p90",
        "p99",
        "p99.9",
        "max [µs]",
        "rtt p50",
        "p99 [µs]",
        "p99 / raw"
    ));
    for row in &r.rows {
        let o = &row.one_way;
        out.push_str(&format!(
            "{:<20} {:<5} {:>7} | {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2} | {:>8.2} {:>8.2} | {:>10}\n",
            row.label,
            row.wait,
            row.count,
            o.p50_us,
            o.p90_us,
            o.p99_us,
            o.p999_us,
            o.max_us,
            row.round_trip.p50_us,
            row.round_trip.p99_us,
            row.one_way_p99_vs_raw
                .map_or_else(|| "-".to_owned(), |x| format!("{x:.3}×")),
        ));
    }
    for v in &r.roadfuse_vs_raw {
        out.push_str(&format!(
            "{}: roadfuse layer one-way p99 {:.2} µs / raw iceoryx2 p99 {:.2} µs = {:.3}× \
             (limit {:.2}×: {})\n",
            v.wait,
            v.roadfuse_one_way_p99_us,
            v.raw_one_way_p99_us,
            v.ratio,
            v.limit,
            if v.within_limit { "within" } else { "EXCEEDED" }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> Options {
        Options {
            detections: 4,
            frames: 3,
            warmup: 1,
            gap_us: 10,
            rounds: 1,
            ..Options::default()
        }
    }

    /// Raw and the layer in poll mode, with one-way samples 100, 200, 300 ns (raw) and 200, 400,
    /// 600 ns (layer), round trips twice those (all below 2048 ns: exact in the histograms).
    fn fixed_report() -> Report {
        let rows = [
            (WaitMode::Poll, Transport::Raw),
            (WaitMode::Poll, Transport::Roadfuse),
        ];
        let mut set = LatencySet::new(&["a", "b", "c", "d"]);
        for (r, scale) in [(0, 1), (1, 2)] {
            for k in 1..=3i64 {
                set.metric_mut(2 * r).record(k * 100 * scale);
                set.metric_mut(2 * r + 1).record(2 * k * 100 * scale);
            }
        }
        let m = Measurement {
            transport: "raw",
            wait: "poll",
            round: 1,
            frames: 3,
            one_way_p50_us: 0.2,
            one_way_p99_us: 0.3,
            seconds: 0.5,
            retries: 1,
        };
        let hgrm: Vec<PathBuf> = ["a", "b", "c", "d"].iter().map(PathBuf::from).collect();
        build_report(
            &options(),
            &rows,
            &set,
            &hgrm,
            &IpcNames::default(),
            vec![m],
        )
    }

    #[test]
    fn rows_verdicts_and_sizes_come_from_the_measurement() {
        let r = fixed_report();
        assert_eq!(r.rows.len(), 2);
        // Nearest rank of 100, 200, 300 ns: p50 = 0.2 µs, p99 = 0.3 µs.
        assert_eq!(
            (r.rows[0].one_way.p50_us, r.rows[0].one_way.p99_us),
            (0.2, 0.3)
        );
        assert_eq!(r.rows[1].round_trip.p99_us, 1.2);
        assert_eq!(r.rows[0].one_way_p99_vs_raw, Some(1.0));
        assert_eq!(r.rows[1].one_way_p99_vs_raw, Some(2.0));
        assert_eq!(r.roadfuse_vs_raw.len(), 1);
        let v = &r.roadfuse_vs_raw[0];
        assert_eq!(
            (v.ratio, v.limit, v.within_limit),
            (2.0, RATIO_LIMIT, false)
        );
        assert_eq!(r.udp_ping_bytes, UDP_HEADER_BYTES + 4 * UDP_DETECTION_BYTES);
        assert_eq!(r.rows[1].hgrm_round_trip, "d");
        let json: serde_json::Value =
            serde_json::from_str(&serde_json::to_string(&r).expect("serialises")).expect("JSON");
        assert_eq!(json["rows"][1]["one_way"]["p99_us"], 0.6);
        assert_eq!(json["roadfuse_vs_raw"][0]["within_limit"], false);
        assert_eq!(json["measurements"][0]["retries"], 1);
    }

    #[test]
    fn the_table_shows_rows_retries_and_the_verdict() {
        let t = table(&fixed_report());
        assert!(
            t.contains("measurements run again after a failure (--retries): raw poll round 1 ×1"),
            "{t}"
        );
        let layer = t
            .lines()
            .find(|l| l.starts_with("roadfuse layer"))
            .expect("row");
        let cols: Vec<&str> = layer.split_whitespace().collect();
        assert_eq!(
            cols,
            [
                "roadfuse", "layer", "poll", "3", "|", "0.40", "0.60", "0.60", "0.60", "0.60", "|",
                "0.80", "1.20", "|", "2.000×"
            ]
        );
        assert!(
            t.contains(
                "poll: roadfuse layer one-way p99 0.60 µs / raw iceoryx2 p99 0.30 µs = 2.000× \
                 (limit 1.25×: EXCEEDED)"
            ),
            "{t}"
        );
    }
}
