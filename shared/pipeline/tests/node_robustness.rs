//! The tracker node against hostile or unlucky input (issue 11): a far-future stamp, frames of
//! unknown or other sensors, random bytes, a live sensor restarted after its end-of-stream, and
//! a node stalled for 3 s of wall time. Each test runs `run_tracker` on its own thread and waits
//! for it with a 60 s watchdog that only fails the test if the node never returns.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use roadfuse_fusion::config::{Method, bundled};
use roadfuse_pipeline::{Input, NodeOptions, TrackerReport, run_tracker};
use roadfuse_runtime::boundary::{BoundaryConfig, DropReason};
use roadfuse_runtime::clock::{Clock, MonotonicClock, SimClock};
use roadfuse_runtime::scheduler::{Mode, SchedulerConfig};
use roadfuse_runtime::transport::{
    ChannelDetectionReceiver, DetectionSink, DetectionSource, TrackSource, TransportError,
    channel_pair, track_channel_pair,
};
use roadfuse_wire::{Detection, DetectionFrame, FLAG_END_OF_STREAM};

const MS: i64 = 1_000_000;
const S: i64 = 1_000_000_000;
const WATCHDOG: Duration = Duration::from_secs(60);

/// Sensor ids of the bundled configuration: radar 1, lidar 2.
const RADAR: u16 = 1;
const LIDAR: u16 = 2;

/// A frame of `id` at `stamp_ns` with one detection at `x_m` (a target moving along x).
fn frame(id: u16, seq: u64, stamp_ns: i64, x_m: f64) -> Box<DetectionFrame> {
    let mut f = DetectionFrame::boxed(id, seq, stamp_ns);
    f.push(Detection::at(x_m, 5.0)).expect("valid");
    f
}

fn eos(id: u16, seq: u64, stamp_ns: i64) -> Box<DetectionFrame> {
    let mut f = DetectionFrame::boxed(id, seq, stamp_ns);
    f.header.flags |= FLAG_END_OF_STREAM;
    f
}

/// A transport queue whose frames become readable once the clock reaches their time.
struct Scripted {
    frames: std::collections::VecDeque<(i64, Box<DetectionFrame>)>,
    clock: Arc<SimClock>,
    delivered: Arc<AtomicUsize>,
}

impl DetectionSource for Scripted {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        match self.frames.front() {
            Some((at, _)) if *at <= self.clock.now_ns() => {
                let (_, f) = self.frames.pop_front().expect("front exists");
                read(&f);
                self.delivered.fetch_add(1, Ordering::SeqCst);
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    fn is_disconnected(&self) -> bool {
        false
    }
}

fn scripted(clock: &Arc<SimClock>, frames: Vec<(i64, Box<DetectionFrame>)>) -> Box<Scripted> {
    counted(clock, frames, Arc::new(AtomicUsize::new(0)))
}

fn counted(
    clock: &Arc<SimClock>,
    frames: Vec<(i64, Box<DetectionFrame>)>,
    delivered: Arc<AtomicUsize>,
) -> Box<Scripted> {
    Box::new(Scripted {
        frames: frames.into(),
        clock: Arc::clone(clock),
        delivered,
    })
}

fn input(sensor_id: u16, source: Box<dyn DetectionSource>) -> Input {
    Input {
        sensor_id,
        name: if sensor_id == RADAR { "radar" } else { "lidar" }.into(),
        source,
    }
}

/// Runs `run_tracker` on a thread with the inputs `make()` builds there, and returns its report
/// (failing the test if it does not return within the watchdog).
fn run_node<F>(
    sched: SchedulerConfig,
    boundary: BoundaryConfig,
    clock: Arc<dyn Clock>,
    stop: Arc<AtomicBool>,
    make: F,
) -> (TrackerReport, Vec<u8>)
where
    F: FnOnce() -> Vec<Input> + Send + 'static,
{
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
        let (mut tracks, _keep) = track_channel_pair("tracks", 16);
        let mut log = Vec::new();
        let should_stop = || stop.load(Ordering::SeqCst);
        let r = run_tracker(
            cfg,
            sched,
            make(),
            &mut tracks,
            &mut log,
            clock.as_ref(),
            &should_stop,
            &NodeOptions {
                boundary,
                ..NodeOptions::default()
            },
        );
        let _ = tx.send(r.map(|r| (r, log)));
    });
    rx.recv_timeout(WATCHDOG)
        .expect("run_tracker returned within the watchdog")
        .expect("run_tracker ended without error")
}

/// [`run_node`] in replay with the default boundary on a radar and a LiDAR channel.
fn replay_radar_and_lidar(
    radar_rx: ChannelDetectionReceiver,
    lidar_rx: ChannelDetectionReceiver,
) -> (TrackerReport, Vec<u8>) {
    run_node(
        SchedulerConfig::default(),
        BoundaryConfig::default(),
        Arc::new(MonotonicClock),
        Arc::new(AtomicBool::new(false)),
        move || {
            vec![
                input(RADAR, Box::new(radar_rx)),
                input(LIDAR, Box::new(lidar_rx)),
            ]
        },
    )
}

#[test]
fn a_far_future_frame_is_dropped_and_every_good_frame_is_fused() {
    let (mut radar_tx, radar_rx) = channel_pair("radar", 8);
    let (mut lidar_tx, lidar_rx) = channel_pair("lidar", 8);
    let n = 50u64;
    let driver = std::thread::spawn(move || {
        for k in 0..n {
            let stamp = (k as i64 + 1) * 100 * MS;
            let x = k as f64;
            radar_tx
                .send(&mut |f| {
                    f.reset(RADAR, k, stamp);
                    f.push(Detection::at(x, 5.0)).expect("valid");
                })
                .expect("send radar");
            if k == 20 {
                // A bad GNSS/PTP clock: +1e17 ns.
                radar_tx
                    .send(&mut |f| {
                        f.reset(RADAR, 1_000, stamp + 100_000_000_000_000_000);
                        f.push(Detection::at(x, 5.0)).expect("valid");
                    })
                    .expect("send the bad frame");
            }
            lidar_tx
                .send(&mut |f| {
                    f.reset(LIDAR, k, stamp + 10 * MS);
                    f.push(Detection::at(x + 0.1, 5.0)).expect("valid");
                })
                .expect("send lidar");
        }
        for (tx, id) in [(&mut radar_tx, RADAR), (&mut lidar_tx, LIDAR)] {
            tx.send(&mut |f| {
                f.reset(id, n + 1, 0);
                f.header.flags |= FLAG_END_OF_STREAM;
            })
            .expect("send eos");
        }
    });
    let (report, log) = replay_radar_and_lidar(radar_rx, lidar_rx);
    driver.join().expect("driver");
    assert!(!report.interrupted);
    assert_eq!(report.received[0].1, n + 2, "50 good + 1 bad + eos");
    assert_eq!(report.boundary[0].count(DropReason::StampFuture), 1);
    assert_eq!(report.boundary[0].frames_dropped(), 1);
    for i in 0..2 {
        let c = &report.scheduler.sensors[i];
        assert_eq!(c.accepted, n + 1, "every good frame and the eos accepted");
        assert_eq!(c.late + c.overflow, 0);
    }
    // The steps end at the last good frame (lidar, 5.01 s: step 5.1 s), not at +1e17 ns.
    assert_eq!(report.scheduler.steps, n + 1);
    assert_eq!(report.scheduler.skipped_steps, 0);
    assert_eq!(report.step_errors, 0);
    assert!(report.track_rows > 0, "tracks were fused");
    assert!(log.ends_with(b"\n"), "whole lines");
}

#[test]
fn stop_is_honoured_while_a_huge_gap_is_pending() {
    // The boundary is opened wide so that the +1e17 ns frame reaches the scheduler: the node
    // must neither spin through 10^9 steps nor ignore the stop flag.
    let boundary = BoundaryConfig {
        max_future_ns: i64::MAX / 4,
        ..BoundaryConfig::default()
    };
    let clock = Arc::new(SimClock::new(0));
    let mut frames: Vec<(i64, Box<DetectionFrame>)> = (0..20)
        .map(|k| (0, frame(RADAR, k, (k as i64 + 1) * 100 * MS, k as f64)))
        .collect();
    frames.push((0, frame(RADAR, 20, 100_000_000_000_000_000, 20.0)));
    frames.push((
        0,
        frame(RADAR, 21, 100_000_000_000_000_000 + 100 * MS, 20.0),
    ));
    let stop = Arc::new(AtomicBool::new(false));
    let c = Arc::clone(&clock);
    let (tx, rx) = std::sync::mpsc::channel();
    let stop2 = Arc::clone(&stop);
    std::thread::spawn(move || {
        let cfg = bundled::tracker_config(Method::Radar, "full").expect("config");
        let (mut tracks, mut track_rx) = track_channel_pair("tracks", 1024);
        let mut log = Vec::new();
        let should_stop = || stop2.load(Ordering::SeqCst);
        // Stop once the step holding the far frame was published (or at once if it never is:
        // then the watchdog below decides).
        let watcher_stop = Arc::clone(&stop2);
        let (seen_tx, seen_rx) = std::sync::mpsc::channel::<()>();
        let probe = std::thread::spawn(move || {
            let _ = seen_rx.recv();
            watcher_stop.store(true, Ordering::SeqCst);
        });
        let mut seen_tx = Some(seen_tx);
        let mut sink = Watch {
            inner: &mut tracks,
            on_far: &mut || {
                if let Some(t) = seen_tx.take() {
                    let _ = t.send(());
                }
            },
        };
        let r = run_tracker(
            cfg,
            SchedulerConfig::default(),
            vec![input(RADAR, scripted(&c, frames))],
            &mut sink,
            &mut log,
            c.as_ref(),
            &should_stop,
            &NodeOptions {
                boundary,
                ..NodeOptions::default()
            },
        );
        while track_rx.try_recv(&mut |_| {}).unwrap_or(false) {}
        let _ = probe.join();
        let _ = tx.send(r.map(|r| (r, log)));
    });
    let (report, _log) = rx
        .recv_timeout(WATCHDOG)
        .expect("run_tracker returned within the watchdog")
        .expect("no error");
    assert!(stop.load(Ordering::SeqCst));
    assert!(
        report.interrupted,
        "ended by the stop flag (the sensor never ended)"
    );
    assert!(
        report.scheduler.skipped_steps > 900_000_000,
        "the gap was skipped, not fired: {:?}",
        report.scheduler
    );
    assert_eq!(report.scheduler.sensors[0].accepted, 22);
}

/// A track sink that calls `on_far` once a step stamped ≥ 1e17 ns is published.
struct Watch<'a> {
    inner: &'a mut dyn roadfuse_runtime::transport::TrackSink,
    on_far: &'a mut dyn FnMut(),
}

impl roadfuse_runtime::transport::TrackSink for Watch<'_> {
    fn send(
        &mut self,
        build: &mut dyn FnMut(&mut roadfuse_wire::TrackFrame),
    ) -> Result<(), TransportError> {
        let mut far = false;
        let r = self.inner.send(&mut |f| {
            build(f);
            far = f.header.stamp_ns >= 100_000_000_000_000_000;
        });
        if far {
            (self.on_far)();
        }
        r
    }
}

#[test]
fn unknown_and_wrong_sensor_ids_and_random_bytes_do_not_end_the_node() {
    let clock = Arc::new(SimClock::new(0));
    let mut radar = Vec::new();
    let mut seq = 0;
    let push = |f: Box<DetectionFrame>, v: &mut Vec<(i64, Box<DetectionFrame>)>| {
        v.push((0, f));
    };
    for k in 0..10 {
        push(frame(RADAR, seq, (k + 1) * 100 * MS, k as f64), &mut radar);
        seq += 1;
        if k == 3 {
            // Not configured at all.
            push(frame(9, seq, (k + 1) * 100 * MS + 1, 0.0), &mut radar);
            // The lidar's id on the radar's service.
            push(frame(LIDAR, seq, (k + 1) * 100 * MS + 2, 0.0), &mut radar);
            // Random bytes.
            let mut junk = DetectionFrame::boxed(0, 0, 0);
            let mut state = 0x9e37_79b9_7f4a_7c15u64;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            junk.header.schema_version = next() as u32;
            junk.header.sensor_id = next() as u16;
            junk.header.count = next() as u32;
            junk.header.stamp_ns = next() as i64;
            for d in junk.detections.iter_mut() {
                d.x_m = f64::from_bits(next());
                d.y_m = f64::from_bits(next());
            }
            push(junk, &mut radar);
        }
    }
    radar.push((0, eos(RADAR, seq, 0)));
    let lidar: Vec<_> = (0..10)
        .map(|k| {
            (
                0,
                frame(LIDAR, k as u64, (k + 1) * 100 * MS + 5 * MS, k as f64),
            )
        })
        .chain([(0, eos(LIDAR, 10, 0))])
        .collect();
    let c = Arc::clone(&clock);
    let (report, _) = run_node(
        SchedulerConfig::default(),
        BoundaryConfig::default(),
        clock,
        Arc::new(AtomicBool::new(false)),
        move || {
            vec![
                input(RADAR, scripted(&c, radar)),
                input(LIDAR, scripted(&c, lidar)),
            ]
        },
    );
    let b = &report.boundary[0];
    assert_eq!(b.count(DropReason::SensorId), 2, "{b:?}");
    assert_eq!(b.frames_dropped(), 3, "{b:?}");
    assert_eq!(report.scheduler.sensors[0].accepted, 11);
    assert_eq!(report.scheduler.sensors[1].accepted, 11);
    assert_eq!(report.scheduler.steps, 11, "steps 0.1 s .. 1.1 s");
}

#[test]
fn live_sensor_restarted_after_end_of_stream_is_fused_again() {
    let clock = Arc::new(SimClock::new(1_000 * S));
    let mut radar: Vec<(i64, Box<DetectionFrame>)> = Vec::new();
    for k in 0..10 {
        radar.push((0, frame(RADAR, k, (k as i64 + 1) * 100 * MS, k as f64)));
    }
    radar.push((0, eos(RADAR, 10, 1_000 * MS)));
    // The restarted driver counts from 0 again.
    for k in 0..10 {
        radar.push((
            0,
            frame(RADAR, k, (k as i64 + 11) * 100 * MS, (k + 10) as f64),
        ));
    }
    radar.push((0, eos(RADAR, 10, 2_000 * MS)));
    let lidar = vec![
        (0, frame(LIDAR, 0, 2_500 * MS, 19.0)),
        (0, eos(LIDAR, 1, 2_500 * MS)),
    ];
    let sched = SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 50 * MS,
        },
        ..SchedulerConfig::default()
    };
    // The clock stands still: no step is ever due by deadline, only by watermark and at the end.
    let c = Arc::clone(&clock);
    let (report, _) = run_node(
        sched,
        BoundaryConfig::default(),
        clock,
        Arc::new(AtomicBool::new(false)),
        move || {
            vec![
                input(RADAR, scripted(&c, radar)),
                input(LIDAR, scripted(&c, lidar)),
            ]
        },
    );
    let r = &report.scheduler.sensors[0];
    assert_eq!(r.restarts, 1, "{r:?}");
    assert_eq!(r.accepted, 22, "both runs of the radar accepted: {r:?}");
    assert_eq!(r.late, 0, "{r:?}");
    assert!(r.end_of_stream);
    assert_eq!(report.scheduler.steps, 25, "steps 0.1 s .. 2.5 s");
}

#[test]
fn a_stalled_node_reads_its_queued_frames_before_closing_windows_by_deadline() {
    let t0 = 1_000 * S;
    let clock = Arc::new(SimClock::new(t0));
    // Frame j (stamp j·100 ms) arrives at t0 + its stamp; frame 0 anchors the wall clock.
    let mut radar: Vec<(i64, Box<DetectionFrame>)> = (0..=40)
        .map(|j| {
            (
                t0 + j * 100 * MS,
                frame(RADAR, j as u64, j * 100 * MS, j as f64),
            )
        })
        .collect();
    radar.push((t0 + 4 * S, eos(RADAR, 41, 4 * S)));
    let sched = SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 50 * MS,
        },
        ..SchedulerConfig::default()
    };
    let c = Arc::clone(&clock);
    let c2 = Arc::clone(&clock);
    let delivered = Arc::new(AtomicUsize::new(0));
    let seen = Arc::clone(&delivered);
    // Once the node has read frame 0 (the wall anchor), it is "not polled" for 4 s: the clock
    // jumps by 4 s at once and frames 1..=40 are all queued when the node next looks.
    let stall = std::thread::spawn(move || {
        let give_up = std::time::Instant::now() + WATCHDOG;
        while seen.load(Ordering::SeqCst) == 0 {
            assert!(std::time::Instant::now() < give_up, "frame 0 never read");
            std::thread::yield_now();
        }
        c2.set(t0 + 4 * S);
    });
    let (report, _) = run_node(
        sched,
        BoundaryConfig::default(),
        clock,
        Arc::new(AtomicBool::new(false)),
        move || vec![input(RADAR, counted(&c, radar, delivered))],
    );
    stall.join().expect("stall thread");
    let r = &report.scheduler.sensors[0];
    assert_eq!(
        r.late, 0,
        "no queued frame dropped as late: {:?}",
        report.scheduler
    );
    assert_eq!(r.accepted, 42);
    assert_eq!(report.scheduler.steps, 41, "steps 0 .. 4.0 s");
}

/// A track log that remembers, at every flush, whether what was written so far ends a line.
struct FlushProbe {
    bytes: Vec<u8>,
    flushes_at_line_end: usize,
    flushes_mid_line: usize,
}

impl std::io::Write for FlushProbe {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.bytes.extend_from_slice(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if self.bytes.is_empty() || self.bytes.ends_with(b"\n") {
            self.flushes_at_line_end += 1;
        } else {
            self.flushes_mid_line += 1;
        }
        Ok(())
    }
}

#[test]
fn health_snapshots_ticks_and_whole_line_flushes() {
    let clock = Arc::new(SimClock::new(0));
    // One radar frame per 100 ms of wall time; the clock is moved by the source itself, one
    // frame's worth per frame read, so the run covers 6 s of wall time.
    struct Paced {
        inner: Scripted,
    }
    impl DetectionSource for Paced {
        fn try_recv(
            &mut self,
            read: &mut dyn FnMut(&DetectionFrame),
        ) -> Result<bool, TransportError> {
            let got = self.inner.try_recv(read)?;
            if got {
                self.inner.clock.advance(100 * MS);
            }
            Ok(got)
        }
        fn is_disconnected(&self) -> bool {
            false
        }
    }
    let mut frames: Vec<(i64, Box<DetectionFrame>)> = (0..60)
        .map(|k| (0, frame(RADAR, k, (k as i64 + 1) * 100 * MS, k as f64)))
        .collect();
    frames.push((0, eos(RADAR, 60, 0)));
    let source = Paced {
        inner: Scripted {
            frames: frames.into(),
            clock: Arc::clone(&clock),
            delivered: Arc::new(AtomicUsize::new(0)),
        },
    };
    let cfg = bundled::tracker_config(Method::Radar, "full").expect("config");
    let (mut tracks, _rx) = track_channel_pair("tracks", 16);
    let mut log = FlushProbe {
        bytes: Vec::new(),
        flushes_at_line_end: 0,
        flushes_mid_line: 0,
    };
    let snapshots = std::sync::Mutex::new(Vec::new());
    let ticks = AtomicUsize::new(0);
    let on_health = |s: &roadfuse_pipeline::health::Status| {
        snapshots.lock().expect("lock").push(s.clone());
    };
    let tick = |_now: i64| {
        ticks.fetch_add(1, Ordering::SeqCst);
    };
    let report = run_tracker(
        cfg,
        SchedulerConfig::default(),
        vec![input(RADAR, Box::new(source))],
        &mut tracks,
        &mut log,
        clock.as_ref(),
        &|| false,
        &NodeOptions {
            health_interval_ns: S,
            flush_interval_ns: 500 * MS,
            on_health: Some(&on_health),
            tick: Some(&tick),
            run: "t",
            ..NodeOptions::default()
        },
    )
    .expect("run");
    let snaps = snapshots.into_inner().expect("lock");
    // 6 s of wall time (1.6 s per loop iteration: 16 frames read) at 1 s per snapshot, plus
    // the final one.
    assert!(snaps.len() >= 3, "{} snapshots", snaps.len());
    let last = snaps.last().expect("final snapshot");
    assert_eq!(last.run, "t");
    assert_eq!(last.steps, report.scheduler.steps);
    assert_eq!(last.sensors.len(), 1);
    assert_eq!(last.sensors[0].name, "radar");
    assert_eq!(last.sensors[0].accepted, 61);
    assert_eq!(
        last.sensors[0].state,
        roadfuse_pipeline::health::SensorState::Ended
    );
    let mid = &snaps[0];
    assert!(
        mid.steps_interval > 0 && mid.sensors[0].rate_hz > 0.0,
        "{mid:?}"
    );
    assert!(ticks.load(Ordering::SeqCst) > 0);
    assert!(
        log.flushes_at_line_end >= 3,
        "flushed while running, not only at the end: {}",
        log.flushes_at_line_end
    );
    assert_eq!(log.flushes_mid_line, 0, "never a flush mid-line");
}

#[test]
fn a_time_base_that_went_back_for_good_restarts_the_grid_and_the_tracker() {
    let clock = Arc::new(SimClock::new(0));
    // 10 s of frames, then the driver's clock starts over at 0.1 s for good.
    let mut frames: Vec<(i64, Box<DetectionFrame>)> = (0..100)
        .map(|k| (0, frame(RADAR, k, (k as i64 + 1) * 100 * MS, 10.0)))
        .collect();
    frames.extend((0..100).map(|k| (0, frame(RADAR, k, (k as i64 + 1) * 100 * MS, 10.0))));
    frames.push((0, eos(RADAR, 100, 0)));
    let c = Arc::clone(&clock);
    let (report, log) = run_node(
        SchedulerConfig::default(),
        BoundaryConfig::default(),
        clock,
        Arc::new(AtomicBool::new(false)),
        move || vec![input(RADAR, scripted(&c, frames))],
    );
    let b = &report.boundary[0];
    assert_eq!(b.count(DropReason::StampBackwards), 50, "{b:?}");
    assert_eq!(b.clock_resyncs, 1);
    assert_eq!(report.tracker_resets, 1);
    assert_eq!(report.scheduler.rebases, 1);
    assert_eq!(report.step_errors, 0);
    // 100 + the 50 frames from the resync on (5.1 s .. 10.0 s) + eos.
    assert_eq!(report.scheduler.sensors[0].accepted, 151);
    assert_eq!(report.scheduler.sensors[0].late, 0);
    let text = String::from_utf8(log).expect("utf-8");
    assert!(
        text.lines()
            .any(|l| l.split(',').nth(1) == Some("5100000000")),
        "tracks again on the new time base"
    );
}

/// A replay waits for every sensor's end of stream. A driver that leaves without sending it
/// (it died, or a stuck tracker was not given it) is not waited for: once the sensor's
/// publisher is gone and its queue is empty, the sensor is ended at its newest stamp and
/// reported (`publisher_gone`), instead of being waited for until the scheduler's sensor
/// timeout calls it absent; the run finishes with everything that arrived fused.
#[test]
fn a_replay_sensor_whose_publisher_leaves_without_end_of_stream_is_ended() {
    let (mut radar_tx, radar_rx) = channel_pair("radar", 8);
    let (mut lidar_tx, lidar_rx) = channel_pair("lidar", 8);
    let n = 30u64;
    let driver = std::thread::spawn(move || {
        for k in 0..n {
            let stamp = (k as i64 + 1) * 100 * MS;
            let x = k as f64;
            radar_tx
                .send(&mut |f| {
                    f.reset(RADAR, k, stamp);
                    f.push(Detection::at(x, 5.0)).expect("valid");
                })
                .expect("send radar");
            // The LiDAR driver publishes its first 10 frames, then goes away.
            if k < 10 {
                lidar_tx
                    .send(&mut |f| {
                        f.reset(LIDAR, k, stamp + 10 * MS);
                        f.push(Detection::at(x + 0.1, 5.0)).expect("valid");
                    })
                    .expect("send lidar");
            }
        }
        drop(lidar_tx);
        radar_tx
            .send(&mut |f| {
                f.reset(RADAR, n + 1, 0);
                f.header.flags |= FLAG_END_OF_STREAM;
            })
            .expect("send eos");
    });
    let (report, _log) = replay_radar_and_lidar(radar_rx, lidar_rx);
    driver.join().expect("driver");
    assert!(!report.interrupted);
    assert_eq!(
        report.publisher_gone,
        vec![("radar".to_owned(), false), ("lidar".to_owned(), true)]
    );
    assert_eq!(report.received[1].1, 10, "every LiDAR frame that was sent");
    assert_eq!(
        report.scheduler.sensors[1].accepted,
        10 + 1,
        "10 frames and the end"
    );
    assert_eq!(report.scheduler.sensors[0].accepted, n + 1);
    // Every radar frame still gets its step: 30 frames, 100 ms apart.
    assert_eq!(report.scheduler.steps, n);
    assert!(report.track_rows > 0, "tracks were fused");
}
