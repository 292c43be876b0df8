//! The tracker node with late frames (issue 14): the LiDAR's frames reach the node 250 ms
//! after they were taken (a V2X link), the radar's on time. In real time with a 500 ms horizon
//! (deadline firing, and eager firing) every late frame is folded in and the track log holds
//! exactly the replay's lines for every step of the replay; without a horizon the same frames
//! are counted late and dropped, and the log differs. The published track frames carry the
//! revisions.
//!
//! The node runs on a simulated clock that its radar input moves forward by 1 ms each time it
//! is polled, so the run is deterministic and takes no wall time.

use std::sync::Arc;

use roadfuse_fusion::config::{Method, Timing, bundled};
use roadfuse_fusion::synthetic::{LaggedScene, LaggedSensor, SensorModel};
use roadfuse_pipeline::simulated::TICK_NS;
use roadfuse_pipeline::{Input, NodeOptions, TrackerReport, run_tracker};
use roadfuse_runtime::clock::{Clock, SimClock};
use roadfuse_runtime::scheduler::{Mode, SchedulerConfig};
use roadfuse_runtime::transport::{
    DetectionSource, TrackSource, TransportError, track_channel_pair,
};
use roadfuse_wire::{DetectionFrame, FLAG_END_OF_STREAM};

const MS: i64 = 1_000_000;
const STEP_NS: i64 = 100 * MS;

/// A sensor's frames, each readable from its arrival time on; `tick` moves the clock by 1 ms
/// per poll (the radar input's job).
struct Timed {
    frames: std::collections::VecDeque<(i64, Box<DetectionFrame>)>,
    clock: Arc<SimClock>,
    tick: bool,
}

impl DetectionSource for Timed {
    fn try_recv(&mut self, read: &mut dyn FnMut(&DetectionFrame)) -> Result<bool, TransportError> {
        if self.tick {
            self.clock.advance(MS);
        }
        match self.frames.front() {
            Some((at, _)) if *at <= self.clock.now_ns() => {
                if let Some((_, f)) = self.frames.pop_front() {
                    read(&f);
                }
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    fn is_disconnected(&self) -> bool {
        false
    }
}

/// 50 radar and 50 LiDAR frames of 4 vehicles, each with its arrival time: radar sampled
/// 0–60 ms before each 100 ms mark and on time, LiDAR 20–99 ms before it and `lidar_delay_ns`
/// late. Each sensor's end of stream comes with its last frame.
fn streams(lidar_delay_ns: i64) -> [Vec<(i64, Box<DetectionFrame>)>; 2] {
    let mut scene = LaggedScene::lanes(4, 4.0, 11.0, 77);
    let model = |sensor_id, sigma_m, reports_motion| SensorModel {
        sensor_id,
        sigma_m,
        detection_prob: 0.9,
        clutter_per_frame: 0,
        reports_motion,
    };
    let radar = LaggedSensor {
        model: model(1, 1.0, true),
        lag_ns: [0, 60 * MS],
    };
    let lidar = LaggedSensor {
        model: model(2, 0.2, false),
        lag_ns: [20 * MS, 99 * MS],
    };
    let mut out = [Vec::new(), Vec::new()];
    let mut buf = Vec::new();
    for i in 0..50u64 {
        let mark = 1_000 * MS + i as i64 * STEP_NS;
        for (n, s) in [&radar, &lidar].into_iter().enumerate() {
            let stamp = scene.observe(s, mark, &mut buf);
            let mut f = DetectionFrame::boxed(s.model.sensor_id, i, stamp);
            for d in &buf {
                f.push(*d).expect("fits");
            }
            let delay = if n == 1 { lidar_delay_ns } else { 0 };
            f.header.publish_mono_ns = stamp + delay;
            out[n].push((stamp + delay, f));
        }
    }
    for v in &mut out {
        let (at, last) = v.last().map(|(a, f)| (*a, f.header)).expect("frames");
        let mut eos = DetectionFrame::boxed(last.sensor_id, last.sequence + 1, last.stamp_ns);
        eos.header.flags = FLAG_END_OF_STREAM;
        v.push((at, eos));
    }
    out
}

struct Run {
    report: TrackerReport,
    log: String,
    /// (step, revision) of every published track frame.
    published: Vec<(u64, u32)>,
}

fn run(sched: SchedulerConfig, lidar_delay_ns: i64, realtime: bool) -> Run {
    let clock = Arc::new(SimClock::new(0));
    let [radar, lidar] = streams(lidar_delay_ns);
    let inputs = vec![
        Input {
            sensor_id: 1,
            name: "radar".into(),
            source: Box::new(Timed {
                frames: radar.into(),
                clock: Arc::clone(&clock),
                tick: realtime,
            }),
        },
        Input {
            sensor_id: 2,
            name: "lidar".into(),
            source: Box::new(Timed {
                frames: lidar.into(),
                clock: Arc::clone(&clock),
                tick: false,
            }),
        },
    ];
    let mut cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
    cfg.fusion.timing = Timing::Exact;
    let (mut sink, mut source) = track_channel_pair("tracks", 2_000);
    let mut log = Vec::new();
    // Replay reads every frame at once: its clock stays put, past every arrival.
    if !realtime {
        clock.set(i64::MAX / 2);
    }
    let node_clock: Arc<dyn Clock> = clock;
    // A watchdog on simulated time (the data ends at about 6 s) and on loop iterations.
    let polls = std::sync::atomic::AtomicU64::new(0);
    let stop = || {
        polls.fetch_add(1, std::sync::atomic::Ordering::Relaxed) > 10_000_000
            || (realtime && node_clock.now_ns() > 60_000 * MS)
    };
    let report = run_tracker(
        cfg,
        sched,
        inputs,
        &mut sink,
        &mut log,
        node_clock.as_ref(),
        &stop,
        &NodeOptions {
            health_interval_ns: 0,
            ..NodeOptions::default()
        },
    )
    .expect("run");
    assert!(!report.interrupted, "the run did not finish: {report:?}");
    let mut published = Vec::new();
    while source
        .try_recv(&mut |f| published.push((f.header.step, f.header.revision)))
        .expect("recv")
    {}
    Run {
        report,
        log: String::from_utf8(log).expect("utf-8"),
        published,
    }
}

fn realtime(horizon_ms: i64, eager: bool) -> SchedulerConfig {
    SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 5 * MS,
        },
        horizon_ns: horizon_ms * MS,
        eager,
        ..SchedulerConfig::default()
    }
}

/// The log's lines of steps ≤ `last_step` (a live run goes on firing steps by deadline
/// after the data ends, until every sensor's end of stream is in).
fn upto(log: &str, last_step: u64) -> Vec<&str> {
    log.lines()
        .filter(|l| {
            l.split(',')
                .next()
                .and_then(|s| s.parse::<u64>().ok())
                .is_none_or(|k| k <= last_step)
        })
        .collect()
}

#[test]
fn late_lidar_frames_are_folded_in_and_the_log_is_the_replays() {
    let replay = run(SchedulerConfig::default(), 250 * MS, false);
    let last = replay.report.scheduler.steps - 1;
    assert!(
        replay.report.track_rows > 100,
        "{}",
        replay.report.track_rows
    );
    let expected = upto(&replay.log, last);

    for eager in [false, true] {
        let live = run(realtime(500, eager), 250 * MS, true);
        let s = &live.report.scheduler.sensors;
        assert_eq!((s[0].late, s[1].late), (0, 0), "eager {eager}: {s:?}");
        assert_eq!(
            s[1].folded, 50,
            "eager {eager}: every LiDAR frame came late"
        );
        assert!(
            live.report.engine.rollbacks >= 50,
            "{:?}",
            live.report.engine
        );
        assert_eq!(upto(&live.log, last), expected, "eager {eager}");
        // Revisions were published: some step went out more than once, with rising numbers.
        let revised = live.published.iter().filter(|(_, r)| *r > 0).count();
        assert!(revised >= 50, "eager {eager}: {revised} revisions");
        for w in live.published.windows(2) {
            if w[0].0 == w[1].0 {
                assert_eq!(w[1].1, w[0].1 + 1, "revisions of one step count up");
            }
        }
    }

    // No horizon: the same late frames are dropped and counted, and the log differs.
    let dropped = run(realtime(0, false), 250 * MS, true);
    assert_eq!(dropped.report.scheduler.sensors[1].late, 50);
    assert_eq!(dropped.report.engine.rollbacks, 0);
    assert_ne!(upto(&dropped.log, last), expected);
}

/// The same frames as `SensorStream`s (arrival times in the frames) for `run_simulated_live`.
fn sensor_streams(lidar_delay_ns: i64) -> Vec<roadfuse_pipeline::SensorStream> {
    streams(lidar_delay_ns)
        .into_iter()
        .zip(["radar", "lidar"])
        .map(|(frames, name)| {
            let frames: Vec<_> = frames
                .iter()
                .filter(|(_, f)| f.header.flags & FLAG_END_OF_STREAM == 0)
                .map(|(arrival, f)| roadfuse_data::convert::SensorFrame {
                    sensor_id: f.header.sensor_id,
                    stamp_ns: f.header.stamp_ns,
                    arrival_ns: *arrival,
                    detections: f.detections().to_vec(),
                })
                .collect();
            roadfuse_pipeline::SensorStream {
                sensor_id: frames[0].sensor_id,
                name: name.into(),
                frames,
            }
        })
        .collect()
}

#[test]
fn a_simulated_live_run_folds_late_frames_into_the_replays_log_or_drops_them() {
    let replay = run(SchedulerConfig::default(), 250 * MS, false);
    let last = replay.report.scheduler.steps - 1;
    let expected = upto(&replay.log, last);
    let mut cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
    cfg.fusion.timing = Timing::Exact;
    let live = |sched| {
        let mut log = Vec::new();
        let r = roadfuse_pipeline::run_simulated_live(
            cfg.clone(),
            sched,
            sensor_streams(250 * MS),
            &mut log,
            &|| false,
        )
        .expect("run");
        (r, String::from_utf8(log).expect("utf-8"))
    };
    let (folded, log) = live(realtime(500, true));
    assert_eq!(folded.scheduler.sensors[1].folded, 50);
    assert_eq!(upto(&log, last), expected);
    // The simulated clock measures how long after its newest frame a step's revision is out:
    // eager firing and rollbacks put every one within a few ticks of its frame's arrival (the
    // simulation's resolution: a frame is read in the node iteration after the tick that made
    // it readable).
    let metric = |r: &TrackerReport, name: &str| {
        let i = r.latency.index(name).expect("metric");
        r.latency.metrics()[i].histogram().clone()
    };
    let e2e = metric(&folded, "track_published");
    assert!(e2e.len() > 100);
    assert!(e2e.max() <= 5 * TICK_NS as u64, "{}", e2e.max());
    let (dropped, log) = live(realtime(0, false));
    assert_eq!(dropped.scheduler.sensors[1].late, 50);
    assert_ne!(upto(&log, last), expected);
    // The deadline scheduler publishes a step only at its deadline, ~a step after its frames.
    let e2e = metric(&dropped, "track_published");
    assert!(e2e.value_at_quantile(0.5) > 20 * MS as u64);
}
