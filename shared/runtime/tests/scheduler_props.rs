//! Properties of the deterministic scheduler (DESIGN §5): replay output is independent of the
//! arrival interleaving and equals an independently computed grouping; the hot path allocates
//! nothing.

use proptest::prelude::*;
use roadfuse_runtime::scheduler::{Mode, Offer, Scheduler, SchedulerConfig};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in};
use roadfuse_wire::{Detection, DetectionFrame, FLAG_END_OF_STREAM};

// Counting allocator: counts only on the current thread, inside `allocations_in`.
#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

// ---------------------------------------------------------------------------------------------
// Streams.

const STEP_NS: i64 = 100_000_000;
const UNIT_NS: i64 = 10_000_000;
/// Sensor ids in configured order (deliberately not sorted).
const IDS: [u16; 4] = [7, 3, 12, 1];

/// One data frame of the test stream.
#[derive(Debug, Clone)]
struct DataFrame {
    stamp_ns: i64,
    xs: Vec<f64>,
}

/// One sensor's stream: data frames in stamp order, then end of stream either on the last
/// data frame or as a separate marker.
#[derive(Debug, Clone)]
struct SensorStream {
    data: Vec<DataFrame>,
    eos_on_last: bool,
}

/// (t_k, [(sensor id, stamp, detection x values)]) per step.
type Emitted = Vec<(i64, Vec<(u16, i64, Vec<f64>)>)>;

/// Raw generated stream: start (units), frames (gap in units, ns jitter, detection count),
/// end-of-stream on the last frame.
type RawStream = (i64, Vec<(i64, i64, usize)>, bool);

fn build(raw: &[RawStream]) -> Vec<SensorStream> {
    raw.iter()
        .enumerate()
        .map(|(i, (start, frames, eos_on_last))| {
            let mut base = start * UNIT_NS;
            let data = frames
                .iter()
                .enumerate()
                .map(|(j, &(gap, jitter, n))| {
                    base += gap * UNIT_NS;
                    let xs = (0..n).map(|d| (i * 100_000 + j * 10 + d) as f64).collect();
                    DataFrame {
                        stamp_ns: base + jitter,
                        xs,
                    }
                })
                .collect();
            SensorStream {
                data,
                eos_on_last: *eos_on_last,
            }
        })
        .collect()
}

/// The wire frames each sensor publishes, in order.
fn wire_frames(streams: &[SensorStream]) -> Vec<Vec<Box<DetectionFrame>>> {
    streams
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let id = IDS[i];
            let mut out: Vec<Box<DetectionFrame>> = s
                .data
                .iter()
                .enumerate()
                .map(|(j, d)| {
                    let mut f = DetectionFrame::boxed(id, j as u64, d.stamp_ns);
                    for &x in &d.xs {
                        f.push(Detection::at(x, -x)).expect("valid detection");
                    }
                    f
                })
                .collect();
            match out.last_mut() {
                Some(last) if s.eos_on_last => last.header.flags |= FLAG_END_OF_STREAM,
                _ => {
                    let stamp = s.data.last().map_or(0, |d| d.stamp_ns);
                    let mut m = DetectionFrame::boxed(id, s.data.len() as u64, stamp);
                    m.header.flags |= FLAG_END_OF_STREAM;
                    out.push(m);
                }
            }
            out
        })
        .collect()
}

fn grid_ceiling(stamp_ns: i64) -> i64 {
    let floor = stamp_ns.div_euclid(STEP_NS) * STEP_NS;
    if floor < stamp_ns {
        floor + STEP_NS
    } else {
        floor
    }
}

/// The contract, computed directly: group the frames by window, keep per sensor and window the
/// first `slots` frames (the rest arrive after their window fired), sort by (stamp, sensor
/// order). An end-of-stream frame without detections is a marker, not data.
fn expected(streams: &[SensorStream], slots: usize) -> (Emitted, Vec<u64>) {
    let mut late = vec![0u64; streams.len()];
    let data = |s: &SensorStream| -> Vec<DataFrame> {
        let mut v = s.data.clone();
        if s.eos_on_last && v.last().is_some_and(|d| d.xs.is_empty()) {
            v.pop();
        }
        v
    };
    let per_sensor: Vec<Vec<DataFrame>> = streams.iter().map(data).collect();
    let Some(first) = per_sensor.iter().flatten().map(|d| d.stamp_ns).min() else {
        return (Vec::new(), late);
    };
    let t0 = grid_ceiling(first);
    let window = |stamp: i64| ((grid_ceiling(stamp) - t0) / STEP_NS) as usize;
    let last = per_sensor
        .iter()
        .flatten()
        .map(|d| window(d.stamp_ns))
        .max()
        .unwrap_or(0);
    let mut groups: Vec<Vec<(i64, usize, DataFrame)>> = vec![Vec::new(); last + 1];
    for (i, frames) in per_sensor.iter().enumerate() {
        let mut count = vec![0usize; last + 1];
        for d in frames {
            let k = window(d.stamp_ns);
            if count[k] < slots {
                count[k] += 1;
                groups[k].push((d.stamp_ns, i, d.clone()));
            } else {
                late[i] += 1;
            }
        }
    }
    let emitted = groups
        .into_iter()
        .enumerate()
        .map(|(k, mut g)| {
            g.sort_by_key(|(stamp, i, _)| (*stamp, *i));
            let batches = g
                .into_iter()
                .map(|(stamp, i, d)| (IDS[i], stamp, d.xs))
                .collect();
            (t0 + k as i64 * STEP_NS, batches)
        })
        .collect();
    (emitted, late)
}

/// splitmix64.
fn next_random(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn record(s: &mut Scheduler, out: &mut Emitted) -> bool {
    let Some(step) = s.poll(0) else {
        return false;
    };
    let batches = s.with_batches(|b, meta| {
        assert_eq!(b.len(), step.n_frames);
        assert_eq!(meta.len(), b.len());
        b.iter()
            .zip(meta)
            .map(|(b, m)| {
                assert_eq!((m.sensor_id, m.stamp_ns), (b.sensor_id, b.stamp_ns));
                let xs = b.detections.iter().map(|d| d.x_m).collect();
                (b.sensor_id, b.stamp_ns, xs)
            })
            .collect()
    });
    out.push((step.t_k_ns, batches));
    s.finish_step();
    true
}

/// Replays the frames through a scheduler with a random cross-sensor interleaving (each
/// sensor's own order kept, a full sensor held back as a back-pressured transport would).
/// `poll_one_in`: poll after about one delivery in that many (0 = only when stuck).
fn run(
    frames: &[Vec<Box<DetectionFrame>>],
    slots: usize,
    seed: u64,
    poll_one_in: u64,
) -> (Emitted, Vec<u64>) {
    let cfg = SchedulerConfig {
        max_pending_per_sensor: slots,
        ..SchedulerConfig::default()
    };
    let mut s = Scheduler::new(cfg, &IDS[..frames.len()]).expect("valid config");
    let mut next = vec![0usize; frames.len()];
    let mut rng = seed;
    let mut out = Emitted::new();
    loop {
        let ready: Vec<usize> = (0..frames.len())
            .filter(|&i| next[i] < frames[i].len() && s.can_accept(i))
            .collect();
        let remaining = (0..frames.len()).any(|i| next[i] < frames[i].len());
        if !remaining {
            break;
        }
        let want_poll = poll_one_in > 0 && next_random(&mut rng).is_multiple_of(poll_one_in);
        if ready.is_empty() || want_poll {
            let fired = record(&mut s, &mut out);
            assert!(
                fired || !ready.is_empty(),
                "stalled: no sensor can deliver and no step is due"
            );
            if fired || ready.is_empty() {
                continue;
            }
        }
        let i = ready[(next_random(&mut rng) % ready.len() as u64) as usize];
        let r = s.offer(&frames[i][next[i]], 0);
        assert!(matches!(r, Offer::Accepted | Offer::Late), "{r:?}");
        next[i] += 1;
    }
    while record(&mut s, &mut out) {}
    assert!(s.is_done());
    let st = s.stats();
    assert_eq!(st.steps as usize, out.len());
    assert!(
        st.sensors
            .iter()
            .all(|c| c.overflow == 0 && c.end_of_stream)
    );
    assert_eq!(st.deadline_steps, 0);
    let late = st.sensors.iter().map(|c| c.late).collect();
    (out, late)
}

fn raw_stream() -> impl Strategy<Value = RawStream> {
    (
        -60i64..60,
        prop::collection::vec((1i64..=15, -1i64..=1, 0usize..5), 0..14),
        any::<bool>(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn replay_output_is_independent_of_interleaving(
        raw in prop::collection::vec(raw_stream(), 2..=4),
        slots in 1usize..=4,
        seeds in prop::collection::vec(any::<u64>(), 4),
    ) {
        let streams = build(&raw);
        let frames = wire_frames(&streams);
        let (want, want_late) = expected(&streams, slots);
        for (n, &seed) in seeds.iter().enumerate() {
            let (got, late) = run(&frames, slots, seed, [0, 1, 3, 8][n % 4]);
            prop_assert_eq!(&got, &want, "seed {} slots {}", seed, slots);
            prop_assert_eq!(&late, &want_late);
        }
    }
}

#[test]
fn enough_slots_means_nothing_is_late() {
    let raw: Vec<RawStream> = vec![
        (0, vec![(3, 0, 2), (4, 1, 1), (10, 0, 0), (2, -1, 3)], true),
        (-5, vec![(5, 0, 1), (5, 0, 1), (5, 0, 1), (5, 0, 4)], false),
    ];
    let streams = build(&raw);
    let frames = wire_frames(&streams);
    let (want, late) = expected(&streams, 64);
    assert!(late.iter().all(|&l| l == 0));
    assert_eq!(want.first().map(|s| s.0), Some(0));
    for seed in 0..20 {
        assert_eq!(run(&frames, 64, seed, seed % 5).0, want);
    }
}

// ---------------------------------------------------------------------------------------------
// Zero allocation after construction.

fn set_frame(f: &mut DetectionFrame, sequence: u64, stamp_ns: i64, count: u32) {
    f.header.sequence = sequence;
    f.header.stamp_ns = stamp_ns;
    f.header.publish_mono_ns = stamp_ns;
    f.header.count = count;
}

fn filled(sensor_id: u16) -> Box<DetectionFrame> {
    let mut f = DetectionFrame::boxed(sensor_id, 0, 0);
    for d in 0..5 {
        f.push(Detection::at(
            f64::from(sensor_id) * 10.0 + f64::from(d),
            1.0,
        ))
        .expect("valid detection");
    }
    f
}

#[test]
fn offer_poll_batches_finish_allocate_nothing() {
    // Real time: two punctual sensors, a third that lags (late frames) and goes silent
    // (absent transitions), deadline and watermark steps.
    let cfg = SchedulerConfig {
        mode: Mode::RealTime {
            speed: 1.0,
            slack_ns: 5_000_000,
        },
        sensor_timeout_ns: 250_000_000,
        max_pending_per_sensor: 4,
        ..SchedulerConfig::default()
    };
    let mut rt = Scheduler::new(cfg, &[1, 2, 3]).expect("valid config");
    let mut replay = Scheduler::new(SchedulerConfig::default(), &[1, 2]).expect("valid config");
    let mut frames = [filled(1), filled(2), filled(3)];
    let mut checksum = 0.0f64;

    let mut cycle = |c: u64, checksum: &mut f64| {
        let t = c as i64 * STEP_NS;
        for (i, f) in frames.iter_mut().enumerate() {
            let (stamp, send) = match i {
                0 => (t - 30_000_000, true),
                1 => (t, true),
                _ => (t - 2 * STEP_NS, c % 50 < 25),
            };
            if send {
                set_frame(f, c, stamp, (c % 6) as u32);
                rt.offer(f, t + 1_000);
            }
            if i < 2 {
                replay.offer(f, t);
            }
        }
        for s in [&mut rt, &mut replay] {
            while let Some(step) = s.poll(t + 10_000_000) {
                *checksum += s.with_batches(|b, m| {
                    b.iter().map(|b| b.detections.len() as f64).sum::<f64>()
                        + m.iter().map(|m| m.recv_mono_ns as f64).sum::<f64>()
                        + step.t_k_ns as f64
                });
                s.finish_step();
            }
            let _ = s.next_deadline_mono_ns();
        }
    };

    for c in 0..100 {
        cycle(c, &mut checksum);
    }
    let (allocations, ()) = allocations_in(|| {
        for c in 100..2_100 {
            cycle(c, &mut checksum);
        }
    });

    assert_eq!(allocations, 0, "allocations in the hot path");
    assert!(checksum > 0.0);
    let st = rt.stats();
    assert!(st.steps >= 2_000, "{st:?}");
    assert!(st.deadline_steps > 0 && st.watermark_steps > 0, "{st:?}");
    assert!(st.sensors[2].late > 0, "{st:?}");
    assert!(st.sensors[2].absent_transitions > 0, "{st:?}");
    assert!(st.sensors.iter().all(|c| c.overflow == 0), "{st:?}");
    let st = replay.stats();
    assert!(
        st.steps >= 2_000 && st.watermark_steps == st.steps,
        "{st:?}"
    );
}
