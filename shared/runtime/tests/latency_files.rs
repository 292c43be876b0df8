//! Latency reports written to disk and read back (`.hgrm` percentile distributions, V2 interval
//! logs, one interval per run or one per period), the printed table against the summaries, and
//! the zero-allocation guarantee of `Metric::record`, with and without per-period intervals
//! (checked with a counting global allocator armed on the current thread only).

use std::io;
use std::path::PathBuf;

use hdrhistogram::Histogram;
use roadfuse_runtime::latency::{
    HIGHEST_NS, LOWEST_NS, LatencySet, Metric, SIGFIG, read_hgrm, read_v2_log, read_v2_log_total,
};
use roadfuse_testkit::alloc::CountingAllocator;

// ---------------------------------------------------------------------------------------------
// Counting allocator
// ---------------------------------------------------------------------------------------------

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Number of allocations `f` makes on the current thread.
fn allocations_in(f: impl FnOnce()) -> u64 {
    roadfuse_testkit::alloc::allocations_in(f).0
}

#[test]
fn allocation_counter_sees_an_allocation() {
    let n = allocations_in(|| {
        let v = std::hint::black_box(vec![0u8; 10]);
        drop(v);
    });
    assert!(n >= 1, "the counting allocator missed vec![0u8; 10]");
}

#[test]
fn record_does_not_allocate() {
    let mut metric = Metric::new("update_loop");
    // Values spanning the whole range: negative (clamped), 0, ns to minutes, above 600 s
    // (saturated), from a fixed LCG so the run is reproducible.
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let n = allocations_in(|| {
        for i in 0..100_000_u64 {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let magnitude = (state >> 58) as u32; // 0..=63
            let value = (state >> 1) as i64 >> magnitude.min(62);
            let value = if i % 97 == 0 { -value } else { value };
            std::hint::black_box(&mut metric).record(std::hint::black_box(value));
        }
    });
    assert_eq!(
        n, 0,
        "Metric::record allocated {n} times in 100_000 records"
    );
    assert_eq!(metric.histogram().len(), 100_000);
    assert!(metric.clamped_negative() > 0);
    assert!(metric.saturated() > 0);
}

// ---------------------------------------------------------------------------------------------
// Files
// ---------------------------------------------------------------------------------------------

/// A fresh directory unique to this process and test.
fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "roadfuse-latency-files-{}-{test}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create temp dir");
    dir
}

/// update_loop: 1..=10_000 µs, one value each; "transport radar/1": a few values (its name is
/// not a valid file stem nor a valid interval log tag); empty: nothing.
fn sample_set() -> LatencySet {
    let mut set = LatencySet::new(&["update_loop", "transport radar/1", "empty"]);
    for us in 1..=10_000_i64 {
        set.metric_mut(0).record(us * 1_000);
    }
    for ns in [-3_i64, 850, 1_200, 48_000, 48_100, 700_000_000_000] {
        set.metric_mut(1).record(ns);
    }
    set
}

/// The file names of `paths`.
fn file_names(paths: &[PathBuf]) -> Vec<String> {
    paths
        .iter()
        .map(|p| {
            p.file_name()
                .expect("file name")
                .to_string_lossy()
                .into_owned()
        })
        .collect()
}

fn us3(ns: u64) -> String {
    format!("{:.3}", ns as f64 / 1000.0)
}

#[test]
fn v2_logs_round_trip() {
    let dir = temp_dir("v2");
    let set = sample_set();
    let paths = set
        .write_v2_logs(&dir, 1_700_000_000.25, 12.5)
        .expect("write logs");
    let names = file_names(&paths);
    assert_eq!(
        names,
        ["update_loop.hlog", "transport_radar_1.hlog", "empty.hlog"]
    );

    let expected_tags = ["update_loop", "transport_radar_1", "empty"];
    for ((path, metric), tag) in paths.iter().zip(set.metrics()).zip(expected_tags) {
        let text = std::fs::read_to_string(path).expect("read log");
        assert!(
            text.contains("#[StartTime: 1700000000.250 (seconds since epoch)]"),
            "{text}"
        );
        assert!(
            text.contains("#[BaseTime: 1700000000.250 (seconds since epoch)]"),
            "{text}"
        );
        assert!(text.contains(&format!("Tag={tag},0.000,12.500,")), "{text}");

        assert_eq!(
            text.matches("#[MaxValueDivisor: 1000000.000]").count(),
            1,
            "{text}"
        );
        assert!(
            text.contains("\n\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"\n"),
            "{text}"
        );

        let entries = read_v2_log(path).expect("read back");
        assert_eq!(entries.len(), 1, "one interval covers the whole run");
        let (read_tag, h) = &entries[0];
        assert_eq!(read_tag.as_deref(), Some(tag));
        let original = metric.histogram();
        assert_eq!(h.len(), original.len());
        for q in [0.5, 0.9, 0.99, 0.999] {
            assert_eq!(
                h.value_at_quantile(q),
                original.value_at_quantile(q),
                "q {q}"
            );
        }
        assert_eq!(h.max(), original.max());
        assert!(h == original, "decoded histogram differs from the original");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn v2_logs_reject_bad_times() {
    let dir = temp_dir("v2-bad-times");
    let set = sample_set();
    for (start, duration) in [(-1.0, 1.0), (1.0, f64::NAN), (f64::INFINITY, 1.0)] {
        let err = set
            .write_v2_logs(&dir, start, duration)
            .expect_err("invalid time accepted");
        assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn hgrm_rows_footer_and_p99() {
    let dir = temp_dir("hgrm");
    let set = sample_set();
    let paths = set.write_hgrm(&dir).expect("write hgrm");
    let names = file_names(&paths);
    assert_eq!(
        names,
        ["update_loop.hgrm", "transport_radar_1.hgrm", "empty.hgrm"]
    );

    for (path, metric) in paths.iter().zip(set.metrics()) {
        let hgrm = read_hgrm(path).expect("read back");
        let h = metric.histogram();
        let summary = metric.summary();
        assert_eq!(hgrm.total_count, summary.count);
        assert_eq!(format!("{:.3}", hgrm.max_us), us3(summary.max_ns));
        assert!((hgrm.mean_us - summary.mean_ns / 1000.0).abs() <= 0.0005);
        for pair in hgrm.rows.windows(2) {
            let ((v0, p0, c0), (v1, p1, c1)) = (pair[0], pair[1]);
            assert!(v0 <= v1 && p0 <= p1 && c0 <= c1, "{pair:?} in {path:?}");
        }
        if summary.count == 0 {
            assert!(hgrm.rows.is_empty(), "an empty histogram prints no rows");
            continue;
        }
        // The last row is the 100th percentile: the max, every value counted.
        let &(v_last, p_last, c_last) = hgrm.rows.last().expect("rows");
        assert_eq!(p_last, 1.0);
        assert_eq!(c_last, summary.count);
        assert_eq!(format!("{v_last:.3}"), us3(summary.max_ns));
        // Every row prints the top of the bucket where its iteration level is reached, i.e.
        // `value_at_quantile(level)` (already a highest-equivalent value). The level is printed
        // rounded to 12 decimals, so bracket it by the quantiles half a unit either side (this
        // matters where level · count is an integer, e.g. 0.3 · 10_000).
        for &(v, p, _) in &hgrm.rows {
            let lo = h.value_at_quantile(p - 5e-13) as f64 / 1000.0;
            let hi = h.value_at_quantile(p + 5e-13) as f64 / 1000.0;
            assert!(
                lo - 5e-4 <= v && v <= hi + 5e-4,
                "level {p}: {v} not in [{lo}, {hi}]"
            );
        }
    }

    // update_loop by hand. Iteration levels step by 1/640 between 1 - 1/64 and 1 - 1/128, so
    // no row sits at exactly 0.99: the first row at or above it is level 0.990625, reached by
    // the 9907th value (9_907_000 ns), whose 8192-ns-wide bucket [9_904_128, 9_912_319] holds
    // values up to the 9912th. The summary's p99 (the 9900th value's bucket top, 9_904_127 ns)
    // lies between that row and the previous one (level 0.9890625: 9_895_935 ns).
    let hgrm = read_hgrm(&paths[0]).expect("read back");
    let first = hgrm
        .rows
        .iter()
        .position(|&(_, p, _)| p >= 0.99)
        .expect("a row at or above 0.99");
    let (v, p, c) = hgrm.rows[first];
    assert_eq!(
        (format!("{v:.3}"), format!("{p:.6}"), c),
        ("9912.319".to_owned(), "0.990625".to_owned(), 9912)
    );
    let (v_prev, p_prev, _) = hgrm.rows[first - 1];
    assert_eq!(
        (format!("{v_prev:.3}"), format!("{p_prev:.7}")),
        ("9895.935".to_owned(), "0.9890625".to_owned())
    );
    let p99 = set.metrics()[0].summary().p99_ns;
    assert_eq!(us3(p99), "9904.127");
    assert!(v_prev <= p99 as f64 / 1000.0 && p99 as f64 / 1000.0 <= v);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn table_matches_summaries() {
    let set = sample_set();
    let table = set.table();
    let lines: Vec<&str> = table.lines().collect();
    assert_eq!(lines.len(), 1 + set.metrics().len(), "{table}");
    for (line, metric) in lines[1..].iter().zip(set.metrics()) {
        assert!(line.starts_with(metric.name()), "{table}");
        let s = metric.summary();
        // Last six columns: count p50 p90 p99 p99.9 max (the name may contain spaces).
        let cols: Vec<&str> = line.split_whitespace().collect();
        let cols = &cols[cols.len() - 6..];
        let us1 = |ns: u64| format!("{:.1}", ns as f64 / 1000.0);
        assert_eq!(cols[0], s.count.to_string(), "{table}");
        assert_eq!(cols[1], us1(s.p50_ns), "{table}");
        assert_eq!(cols[3], us1(s.p99_ns), "{table}");
        assert_eq!(cols[5], us1(s.max_ns), "{table}");
    }
    // By hand: update_loop's p50 is the top of 5_000_000 ns's 4096-ns bucket, 5_001_215 ns.
    let cols: Vec<&str> = lines[1].split_whitespace().collect();
    assert_eq!(cols[2], "5001.2", "{table}");
    assert_eq!(cols[4], "9904.1", "{table}");
}

#[test]
fn malformed_hgrm_is_invalid_data_with_line_number() {
    let dir = temp_dir("hgrm-bad");
    let header = "       Value     Percentile TotalCount 1/(1-Percentile)\n\n";
    let footer = "#[Mean    =        1.000, StdDeviation   =        0.000]\n\
                  #[Max     =        1.000, Total count    =            1]\n\
                  #[Buckets =           30, SubBuckets     =         2048]\n";
    let cases = [
        (
            format!(
                "{header}       1.000 0.000000000000          1           1.00\nabc 0.5 1 2.00\n{footer}"
            ),
            "line 4",
        ),
        (
            format!("{header}       1.000 1.5          1\n{footer}"),
            "line 3",
        ),
        (format!("{header}       1.000 0.5\n{footer}"), "line 3"),
        (format!("bogus\n{footer}"), "line 1"),
        (
            format!(
                "{header}       1.000 1.000000000000          1\n#[Max     = x, Total count = 1]\n"
            ),
            "line 4",
        ),
        (
            format!("{header}       1.000 1.000000000000          1\n"),
            "line 4",
        ),
    ];
    for (i, (text, line)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.hgrm"));
        std::fs::write(&path, text).expect("write");
        let err = read_hgrm(&path).expect_err("malformed file accepted");
        assert_eq!(err.kind(), io::ErrorKind::InvalidData, "case {i}");
        assert!(err.to_string().contains(line), "case {i}: {err}");
    }
    let ok = dir.join("ok.hgrm");
    std::fs::write(
        &ok,
        format!("{header}       1.000 1.000000000000          1\n{footer}"),
    )
    .expect("write");
    let hgrm = read_hgrm(&ok).expect("well-formed file");
    assert_eq!(hgrm.rows, [(1.0, 1.0, 1)]);
    assert_eq!((hgrm.mean_us, hgrm.max_us, hgrm.total_count), (1.0, 1.0, 1));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn malformed_v2_log_is_invalid_data_with_line_number() {
    let dir = temp_dir("v2-bad");
    let bad_line = dir.join("bad-line.hlog");
    std::fs::write(
        &bad_line,
        "#comment\n#[StartTime: 1.000 (seconds since epoch)]\nnot an interval\n",
    )
    .expect("write");
    let err = read_v2_log(&bad_line).expect_err("malformed log accepted");
    assert_eq!(err.kind(), io::ErrorKind::InvalidData);
    assert!(err.to_string().contains("line 3"), "{err}");

    let bad_histogram = dir.join("bad-histogram.hlog");
    std::fs::write(
        &bad_histogram,
        "#comment\nTag=x,0.000,1.000,0.000,AAAAAAAA\n",
    )
    .expect("write");
    let err = read_v2_log(&bad_histogram).expect_err("undecodable histogram accepted");
    assert_eq!(err.kind(), io::ErrorKind::InvalidData);
    assert!(err.to_string().contains("line 2"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// Per-period interval logs
// ---------------------------------------------------------------------------------------------

/// A plain hdrhistogram of `values` with the metric bounds (built without the latency module).
fn reference(values: &[i64]) -> Histogram<u64> {
    let mut h = Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG).expect("bounds");
    for &v in values {
        h.record(v.clamp(0, HIGHEST_NS as i64) as u64)
            .expect("in range");
    }
    h
}

/// Per period, the values recorded into "update_loop" and "transport radar/1".
fn periods() -> [(Vec<i64>, Vec<i64>); 3] {
    [
        ((1..=100).map(|us| us * 1_000).collect(), vec![5_000, 7_000]),
        ((1..=10).map(|us| us * 20_000).collect(), vec![]),
        (vec![3_000_000, 9_000, 1], vec![-4, 700_000_000_000, 12]),
    ]
}

#[test]
fn interval_logs_hold_one_interval_per_close() {
    let dir = temp_dir("intervals");
    let mut set = LatencySet::new(&["update_loop", "transport radar/1"]);
    // Before the logs open: in the whole run, in no interval.
    set.metric_mut(0).record(42_000_000);
    let paths = set
        .start_interval_logs(&dir, 1_700_000_000.0)
        .expect("open logs");
    assert!(set.interval_logs_open());
    let closes = [1_700_000_005.0, 1_700_000_010.0, 1_700_000_015.5];
    for (i, ((a, b), close)) in periods().iter().zip(closes).enumerate() {
        for &v in a {
            set.metric_mut(0).record(v);
        }
        for &v in b {
            set.metric_mut(1).record(v);
        }
        set.close_interval(close).expect("close");
        // Flushed at each close: a reader (or a crash) sees every closed interval now.
        let on_disk = read_v2_log(&paths[0]).expect("read while open");
        assert_eq!(on_disk.len(), i + 1, "after close {i}");
        // The health figure is the interval's, not the run's.
        let want = reference(a);
        assert_eq!(
            set.interval_value_at_quantile_ns(0, 0.99),
            Some(want.value_at_quantile(0.99)),
            "close {i}"
        );
        assert_eq!(
            set.interval_summary(0).map(|s| (s.count, s.max_ns)),
            Some((want.len(), want.max()))
        );
        if b.is_empty() {
            assert_eq!(set.interval_value_at_quantile_ns(1, 0.99), None);
        }
    }
    set.finish_interval_logs(1_700_000_016.0)
        .expect("finish (an empty last interval)");
    assert!(!set.interval_logs_open());

    let periods = periods();
    let want_starts = [
        "0.000,5.000,",
        "5.000,5.000,",
        "10.000,5.500,",
        "15.500,0.500,",
    ];
    for (k, (path, tag)) in paths
        .iter()
        .zip(["update_loop", "transport_radar_1"])
        .enumerate()
    {
        let text = std::fs::read_to_string(path).expect("read");
        assert_eq!(
            text.matches("#[StartTime: 1700000000.000").count(),
            1,
            "{text}"
        );
        assert_eq!(
            text.matches("#[MaxValueDivisor: 1000000.000]").count(),
            1,
            "{text}"
        );
        for start in want_starts {
            assert!(
                text.contains(&format!("Tag={tag},{start}")),
                "{start} in {text}"
            );
        }
        let intervals = read_v2_log(path).expect("read back");
        assert_eq!(intervals.len(), 4, "3 closes and the finish");
        for (i, (read_tag, h)) in intervals.iter().enumerate() {
            assert_eq!(read_tag.as_deref(), Some(tag));
            let values: &[i64] = match (i, k) {
                (3, _) => &[],
                (_, 0) => &periods[i].0,
                (_, _) => &periods[i].1,
            };
            let want = reference(values);
            assert_eq!(h.len(), values.len() as u64, "metric {k} interval {i}");
            assert_eq!(h.max(), want.max(), "metric {k} interval {i}");
            assert!(*h == want, "metric {k} interval {i} differs");
        }
        // Summed, the intervals are the whole run from the open on (42 ms came before it).
        let (_, total) = read_v2_log_total(path).expect("total");
        let all: Vec<i64> = periods
            .iter()
            .flat_map(|(a, b)| if k == 0 { a.clone() } else { b.clone() })
            .collect();
        assert!(total == reference(&all), "metric {k} total");
    }
    assert_eq!(set.metrics()[0].histogram().len(), 1 + 100 + 10 + 3);
    // The exit report leaves the per-period logs alone (it would replace them by one interval).
    set.write_files(&dir, 1_700_000_000.0, 16.0).expect("files");
    assert_eq!(read_v2_log(&paths[0]).expect("read").len(), 4);
    assert!(dir.join("update_loop.hgrm").is_file());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn interval_logs_refuse_bad_times() {
    let dir = temp_dir("intervals-bad");
    let mut set = LatencySet::new(&["update_loop"]);
    let err = set
        .start_interval_logs(&dir, -1.0)
        .expect_err("negative start accepted");
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    assert!(!set.interval_logs_open());
    set.start_interval_logs(&dir, 100.0).expect("open");
    set.metric_mut(0).record(1_000);
    let err = set.close_interval(f64::NAN).expect_err("NaN accepted");
    assert_eq!(err.kind(), io::ErrorKind::InvalidInput);
    // The interval still closed (the health figure is not lost with the log line).
    assert_eq!(set.interval_summary(0).map(|s| s.count), Some(1));
    // A clock stepping back gives a zero-length interval, not an error.
    set.close_interval(50.0).expect("clock back");
    let text = std::fs::read_to_string(dir.join("update_loop.hlog")).expect("read");
    assert!(text.contains("Tag=update_loop,0.000,0.000,"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_single_interval_log_totals_to_itself() {
    let dir = temp_dir("total-single");
    let set = sample_set();
    let paths = set.write_v2_logs(&dir, 1.0, 2.0).expect("write");
    let (tag, total) = read_v2_log_total(&paths[0]).expect("total");
    assert_eq!(tag.as_deref(), Some("update_loop"));
    assert!(&total == set.metrics()[0].histogram());
    let empty = dir.join("none.hlog");
    std::fs::write(&empty, "#[StartTime: 1.000 (seconds since epoch)]\n").expect("write");
    let err = read_v2_log_total(&empty).expect_err("no interval accepted");
    assert_eq!(err.kind(), io::ErrorKind::InvalidData);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn recording_between_closes_does_not_allocate() {
    let dir = temp_dir("intervals-alloc");
    let mut set = LatencySet::new(&["update_loop", "e2e"]);
    set.start_interval_logs(&dir, 1_000.0).expect("open");
    let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
    for period in 0..3_u32 {
        let n = allocations_in(|| {
            for _ in 0..20_000 {
                state = state
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                let value = (state >> 24) as i64 - (1 << 30);
                let set = std::hint::black_box(&mut set);
                set.metric_mut(0).record(value);
                set.metric_mut(1).record(value / 3);
            }
        });
        assert_eq!(n, 0, "period {period}: record allocated {n} times");
        // Closing is outside the hot path (once per period) and may allocate.
        set.close_interval(1_001.0 + f64::from(period))
            .expect("close");
        assert_eq!(set.interval_summary(0).map(|s| s.count), Some(20_000));
    }
    set.finish_interval_logs(1_010.0).expect("finish");
    assert_eq!(read_v2_log(&dir.join("e2e.hlog")).expect("read").len(), 4);
    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------------------
// The systemd watchdog tick (this is the runtime's allocation-counting test binary)
// ---------------------------------------------------------------------------------------------

#[test]
fn watchdog_tick_does_not_allocate() {
    use roadfuse_runtime::sdnotify::Notifier;
    use std::os::unix::net::UnixDatagram;
    let dir = temp_dir("sdnotify-alloc");
    let sock = dir.join("notify.sock");
    let server = UnixDatagram::bind(&sock).expect("bind");
    server.set_nonblocking(true).expect("nonblocking");
    let mut n = Notifier::from_vars(
        Some(sock.as_os_str()),
        Some(std::ffi::OsStr::new("1000")),
        None,
        std::process::id(),
    )
    .expect("notifier");
    let (mut sent, mut received) = (0, 0);
    let mut buf = [0_u8; 32];
    let allocations = allocations_in(|| {
        // 1 ms watchdog: a WATCHDOG=1 every 500 µs of the simulated clock, ticked every 100 µs;
        // the "systemd" end reads as it goes (a unix datagram queue holds only a few messages).
        for i in 0..1_000_i64 {
            if std::hint::black_box(&mut n).tick(i * 100_000) {
                sent += 1;
            }
            while let Ok(len) = server.recv(&mut buf) {
                assert_eq!(&buf[..len], b"WATCHDOG=1");
                received += 1;
            }
        }
    });
    assert_eq!(
        allocations, 0,
        "Notifier::tick allocated {allocations} times"
    );
    assert_eq!((sent, received, n.send_errors()), (200, 200, 0));
    let _ = std::fs::remove_dir_all(&dir);
}
