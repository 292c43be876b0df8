//! Random frames (structured and raw bytes) through the input boundary, the scheduler and
//! `Tracker::step`, driven like the tracker node drives them (at most 32 steps per round, empty
//! gaps skipped on an empty tracker): no panic, bounded work, and every track state finite and
//! near the site (issue 11, "Must show": a bounded property test in CI).

use proptest::prelude::*;
use roadfuse_fusion::Tracker;
use roadfuse_fusion::config::{Method, bundled};
use roadfuse_runtime::boundary::{BoundaryConfig, DropReason, InputGuard, Verdict};
use roadfuse_runtime::scheduler::{Mode, Scheduler, SchedulerConfig};
use roadfuse_wire::{Detection, DetectionFrame, FLAG_END_OF_STREAM, MAX_DETECTIONS};

const IDS: [u16; 2] = [1, 2];
const STEP_NS: i64 = 100_000_000;

/// One frame to offer: on which input, and how to build it.
#[derive(Debug, Clone)]
enum Gen {
    /// A mostly sensible frame: header fields perturbed, a stamp delta, detections from a
    /// mixture of plausible and hostile values.
    Structured {
        input: usize,
        wrong_id: Option<u16>,
        schema: u32,
        count_over: Option<u32>,
        delta_ns: i64,
        eos: bool,
        dets: Vec<(f64, f64, f64, f64, f64)>,
    },
    /// Raw bytes copied into a zeroed frame (header and the first detections).
    Raw { input: usize, bytes: Vec<u8> },
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -2_500.0..2_500.0f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(1e300),
        1 => Just(-0.0),
        1 => any::<f64>(),
    ]
}

fn delta() -> impl Strategy<Value = i64> {
    prop_oneof![
        8 => 0..200_000_000i64,
        1 => -5_000_000_000..0i64,
        1 => Just(100_000_000_000_000_000i64),
        1 => Just(i64::MAX / 2),
        1 => 2_000_000_000..20_000_000_000i64,
    ]
}

fn frame_gen() -> impl Strategy<Value = Gen> {
    let structured = (
        0..2usize,
        prop::option::weighted(0.05, any::<u16>()),
        prop_oneof![20 => Just(roadfuse_wire::SCHEMA_VERSION), 1 => any::<u32>()],
        prop::option::weighted(0.05, 129..u32::MAX),
        delta(),
        prop::bool::weighted(0.03),
        prop::collection::vec((value(), value(), value(), value(), value()), 0..6),
    )
        .prop_map(
            |(input, wrong_id, schema, count_over, delta_ns, eos, dets)| Gen::Structured {
                input,
                wrong_id,
                schema,
                count_over,
                delta_ns,
                eos,
                dets,
            },
        );
    let raw = (
        0..2usize,
        prop::collection::vec(any::<u8>(), 0..40 + 64 * 4),
    )
        .prop_map(|(input, bytes)| Gen::Raw { input, bytes });
    prop_oneof![9 => structured, 1 => raw]
}

/// Builds the frame of `g`; `stamps[input]` is the input's running stamp.
fn build(g: &Gen, stamps: &mut [i64; 2], seq: &mut u64) -> (usize, Box<DetectionFrame>) {
    *seq += 1;
    match g {
        Gen::Structured {
            input,
            wrong_id,
            schema,
            count_over,
            delta_ns,
            eos,
            dets,
        } => {
            stamps[*input] = stamps[*input].saturating_add(*delta_ns);
            let id = wrong_id.unwrap_or(IDS[*input]);
            let mut f = DetectionFrame::boxed(id, *seq, stamps[*input]);
            for (k, &(x, y, speed, cov, conf)) in dets.iter().enumerate() {
                // Bypass `push` (it validates): the wire carries whatever the driver wrote.
                let d = &mut f.detections[k];
                *d = Detection::at(x, y);
                if k % 2 == 1 {
                    d.speed_mps = speed;
                    d.heading_rad = conf;
                }
                if k % 3 == 2 {
                    d.cov_xx_m2 = cov;
                    d.cov_xy_m2 = 0.0;
                    d.cov_yy_m2 = cov;
                }
                if k % 4 == 3 {
                    d.confidence = conf as f32;
                }
            }
            f.header.count = count_over.unwrap_or(dets.len() as u32);
            f.header.schema_version = *schema;
            if *eos {
                f.header.flags |= FLAG_END_OF_STREAM;
            }
            (*input, f)
        }
        Gen::Raw { input, bytes } => {
            let mut f = DetectionFrame::boxed(0, 0, 0);
            // SAFETY: every field of the frame is an integer or a float, for which any bit
            // pattern is a valid value; `n` stays within the frame's size.
            unsafe {
                let p = (&mut *f as *mut DetectionFrame).cast::<u8>();
                let n = bytes.len().min(size_of::<DetectionFrame>());
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), p, n);
            }
            (*input, f)
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_frames_never_panic_and_tracks_stay_finite_and_on_site(
        gens in prop::collection::vec(frame_gen(), 1..60),
        realtime in any::<bool>(),
    ) {
        let cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
        let mut tracker = Tracker::new(cfg).expect("tracker");
        let mode = if realtime {
            Mode::RealTime { speed: 1.0, slack_ns: 50_000_000 }
        } else {
            Mode::Replay
        };
        let mut sched = Scheduler::new(
            SchedulerConfig { mode, ..SchedulerConfig::default() },
            &IDS,
        )
        .expect("scheduler");
        let boundary = BoundaryConfig {
            pace: realtime.then_some(1.0),
            ..BoundaryConfig::default()
        };
        let radius = boundary.site_radius_m;
        let mut guard = InputGuard::new(boundary, &IDS).expect("guard");
        let mut stamps = [1_000_000_000i64; 2];
        let mut seq = 0;
        let mut now = 0i64;
        let mut total_steps = 0u64;
        let check = |tracker: &Tracker| {
            for t in tracker.all_tracks() {
                let x = &t.estimate.x;
                prop_assert!(x.iter().all(|v| v.is_finite()), "non-finite state {x:?}");
                prop_assert!(t.estimate.p.iter().all(|v| v.is_finite()), "non-finite covariance");
                // Tracks coast at most a few steps of Δ beyond the last detection inside the
                // site at a plausible speed before they are deleted.
                prop_assert!(x[0].hypot(x[1]) <= radius + 1_000.0, "track off site {x:?}");
            }
            Ok(())
        };
        // Offer every frame, then drain: rounds of at most 32 steps, like the node.
        for (round, g) in gens.iter().enumerate() {
            let (input, f) = build(g, &mut stamps, &mut seq);
            now += 10_000_000;
            if let v @ Verdict::Accept { .. } = guard.check(input, &f, now) {
                let _ = sched.offer_with(&f, now, |j, _| v.keep(j));
            }
            let last = round + 1 == gens.len();
            let rounds = if last { 200 } else { 1 };
            for _ in 0..rounds {
                if tracker.all_tracks().is_empty() {
                    sched.skip_idle_steps(now, true, 32);
                }
                let mut fired = 0;
                while fired < 32 {
                    let Some(step) = sched.poll_due(now, true) else { break };
                    let r = sched.with_batches(|b, _| tracker.step(step.t_k_ns, b).map(|_| ()));
                    prop_assert!(r.is_ok(), "{r:?}");
                    sched.finish_step();
                    check(&tracker)?;
                    fired += 1;
                }
                total_steps += fired as u64;
            }
        }
        // Bounded work: never more steps than rounds allow.
        prop_assert!(total_steps <= 32 * (gens.len() as u64 + 200));
        let st = guard.all_stats();
        for s in st {
            prop_assert!(s.accepted + s.frames_dropped() == s.checked);
        }
        let _ = (STEP_NS, MAX_DETECTIONS, DropReason::ALL);
    }
}

/// Runs a stream through scheduler and tracker, skipping empty gaps on an empty tracker when
/// `skip` is set; returns (stamp, id, x, y) of every confirmed track of every step.
fn fused(frames: &[(usize, i64, Vec<f64>)], skip: bool) -> (Vec<(i64, u64, u64, u64)>, u64) {
    let cfg = bundled::tracker_config(Method::Aekf, "full").expect("config");
    let mut tracker = Tracker::new(cfg).expect("tracker");
    let mut sched = Scheduler::new(SchedulerConfig::default(), &IDS).expect("scheduler");
    let mut out = Vec::new();
    let mut seq = [0u64; 2];
    let drain = |sched: &mut Scheduler, tracker: &mut Tracker, out: &mut Vec<_>| loop {
        if skip && tracker.all_tracks().is_empty() {
            sched.skip_idle_steps(0, true, 32);
        }
        let Some(step) = sched.poll(0) else { break };
        sched.with_batches(|b, _| {
            let tracks = tracker.step(step.t_k_ns, b).expect("step");
            for t in tracks {
                out.push((
                    step.t_k_ns,
                    t.id,
                    t.estimate.x[0].to_bits(),
                    t.estimate.x[1].to_bits(),
                ));
            }
        });
        sched.finish_step();
    };
    for (input, stamp, xs) in frames {
        let mut f = DetectionFrame::boxed(IDS[*input], seq[*input], *stamp);
        seq[*input] += 1;
        for &x in xs {
            f.push(Detection::at(x, 3.0)).expect("valid");
        }
        sched.offer(&f, 0);
        drain(&mut sched, &mut tracker, &mut out);
    }
    for (i, id) in IDS.iter().enumerate() {
        let mut e = DetectionFrame::boxed(*id, seq[i], 0);
        e.header.flags |= FLAG_END_OF_STREAM;
        sched.offer(&e, 0);
    }
    drain(&mut sched, &mut tracker, &mut out);
    (out, sched.stats().skipped_steps)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Skipping empty gaps on an empty tracker changes no track of any step: the output equals
    /// firing every step.
    #[test]
    fn skipping_empty_gaps_on_an_empty_tracker_changes_no_track(
        raw in prop::collection::vec(
            (0..2usize, prop_oneof![8 => 1..150_000_000i64, 1 => 3_000_000_000..30_000_000_000i64],
             prop::collection::vec(-50.0..50.0f64, 0..3)),
            1..80,
        ),
    ) {
        let mut stamps = [0i64; 2];
        let frames: Vec<(usize, i64, Vec<f64>)> = raw
            .into_iter()
            .map(|(i, d, xs)| {
                stamps[i] += d;
                (i, stamps[i], xs)
            })
            .collect();
        prop_assert_eq!(fused(&frames, true).0, fused(&frames, false).0);
    }
}

#[test]
fn a_long_gap_is_skipped_with_the_same_tracks() {
    let mut frames = Vec::new();
    for k in 0..20i64 {
        frames.push((0, (k + 1) * STEP_NS, vec![k as f64 * 0.5]));
        frames.push((1, (k + 1) * STEP_NS + 1, vec![k as f64 * 0.5 + 0.1]));
    }
    // A minute without data, then the target again.
    for k in 0..20i64 {
        let t = 60_000_000_000 + (k + 1) * STEP_NS;
        frames.push((0, t, vec![k as f64 * 0.5]));
        frames.push((1, t + 1, vec![k as f64 * 0.5 + 0.1]));
    }
    let (with, skipped) = fused(&frames, true);
    let (without, none) = fused(&frames, false);
    assert!(skipped > 500, "the gap was skipped: {skipped}");
    assert_eq!(none, 0);
    assert_eq!(with, without);
    assert!(!with.is_empty());
}
