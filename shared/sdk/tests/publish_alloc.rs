//! The SDK's publish path allocates nothing in steady state: frames filled through the checked
//! closure, heartbeats, refused frames and a streaming source run by `Publisher::run`, over the
//! in-process channel, counted by a global allocator armed on the publishing thread only (the
//! iceoryx2 transport under the same loop is held to iceoryx2's own allocations by the
//! pipeline's `publish_alloc` test).

use std::cell::Cell;

use roadfuse_sdk::transport::{DetectionSource, channel_pair};
use roadfuse_sdk::{
    Detection, Ending, FrameSource, Next, Publisher, PublisherOptions, SampleClock, SdkError,
};
use roadfuse_testkit::alloc::{CountingAllocator, allocations_in as counted};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const MS: i64 = 1_000_000;

/// More frames than any test sends: the publisher never waits for the consumer (crossbeam's
/// blocking path allocates lazily, at moments the scheduler chooses, not our loop).
const NEVER_FULL: usize = 8000;

/// A consumer thread counting frames and detections until it has seen `frames` frames.
fn consume(
    mut rx: roadfuse_sdk::transport::ChannelDetectionReceiver,
    frames: usize,
) -> std::thread::JoinHandle<(usize, usize)> {
    std::thread::spawn(move || {
        let (mut n, mut detections) = (0, 0);
        while n < frames {
            if rx
                .try_recv(&mut |f| {
                    n += 1;
                    detections += f.detections().len();
                })
                .expect("receive")
            {
                continue;
            }
            std::thread::yield_now();
        }
        (n, detections)
    })
}

/// One pass of a live driver's loop: 1,000 periods of 10 ms; the vehicle is in view (3
/// detections) in 600 of them, out of view (a heartbeat) in the others, except that in 10 of
/// those a bad detection is refused instead (nothing sent, the loop goes on): 990 frames.
fn pass(p: &mut Publisher<roadfuse_sdk::transport::ChannelDetectionSender>, start_ns: i64) {
    for k in 0..1_000i64 {
        let t = start_ns + k * 10 * MS;
        if k % 100 == 7 {
            let e = p
                .publish(t, |f| f.push(Detection::at(f64::NAN, 0.0)))
                .expect_err("refused");
            assert!(matches!(e, SdkError::Detection { index: 0, .. }));
        } else if k % 10 < 6 {
            let x = k as f64 * 0.1;
            p.publish(t, |f| {
                for lane in 0..3 {
                    f.push(Detection::at(x, lane as f64 * 3.5).with_motion(10.0, 0.0))?;
                }
                Ok(())
            })
            .expect("publish");
        } else {
            assert!(p.idle(t).expect("idle"), "a heartbeat each idle period");
        }
    }
}

#[test]
fn the_checked_publish_path_and_heartbeats_allocate_nothing() {
    let (tx, rx) = channel_pair("other", NEVER_FULL);
    // Two passes of 990 frames (10 refused each).
    let consumer = consume(rx, 2 * 990);
    let opts = PublisherOptions {
        heartbeat_hz: Some(100.0),
        ..PublisherOptions::default()
    };
    let mut p = Publisher::new(3, tx, opts);
    pass(&mut p, 0);
    let (allocs, ()) = counted(|| pass(&mut p, 10_000 * MS));
    assert_eq!(
        allocs, 0,
        "{allocs} allocations publishing 990 checked frames"
    );
    assert_eq!(p.heartbeats(), 2 * 390);
    let (frames, detections) = consumer.join().expect("consumer");
    assert_eq!((frames, detections), (2 * 990, 2 * 600 * 3));
}

/// A live source: a scan every 5th call, idle answers between them (the clock moves 2 ms per
/// call), `scans` scans in all, then the end.
struct Scans<'a> {
    clock: &'a Tick,
    calls: u64,
    scans: u64,
}

struct Tick(Cell<i64>);

impl SampleClock for Tick {
    fn now_ns(&self) -> i64 {
        self.0.get()
    }
    fn wait_until(&self, stamp_ns: i64, _stop: &dyn Fn() -> bool) -> bool {
        self.0.set(self.0.get().max(stamp_ns));
        true
    }
}

impl FrameSource for Scans<'_> {
    fn next(&mut self, out: &mut [Detection]) -> Next {
        if self.scans == 0 {
            return Next::End;
        }
        self.calls += 1;
        self.clock.0.set(self.clock.0.get() + 2 * MS);
        if !self.calls.is_multiple_of(5) {
            return Next::Idle;
        }
        self.scans -= 1;
        for (i, d) in out[..4].iter_mut().enumerate() {
            *d = Detection::at(i as f64, self.calls as f64 * 0.01);
        }
        Next::Frame {
            stamp_ns: self.clock.0.get(),
            count: 4,
        }
    }
}

#[test]
fn running_a_streaming_source_allocates_nothing() {
    let (tx, rx) = channel_pair("other", NEVER_FULL);
    let clock = Tick(Cell::new(0));
    // Heartbeats every 4 ms: between two scans 10 ms apart, the idle answers at +2, +4, +6,
    // +8 ms send one at +4 and one at +8 ms.
    let mut p = Publisher::new(
        3,
        tx,
        PublisherOptions {
            heartbeat_hz: Some(250.0),
            ..PublisherOptions::default()
        },
    );
    let mut warm = Scans {
        clock: &clock,
        calls: 0,
        scans: 100,
    };
    // The warm-up must not end the stream: stop it after its scans instead.
    let warm_stop = Cell::new(0u32);
    let stop = || {
        warm_stop.set(warm_stop.get() + 1);
        warm_stop.get() > 500
    };
    assert_eq!(
        p.run(&mut warm, &clock, &stop).expect("warm-up"),
        Ending::Stopped
    );
    let before = p.stats();
    let mut src = Scans {
        clock: &clock,
        calls: 0,
        scans: 1_000,
    };
    let (allocs, ending) = counted(|| p.run(&mut src, &clock, &|| false).expect("run"));
    assert_eq!(ending, Ending::SourceEnded);
    assert_eq!(allocs, 0, "{allocs} allocations running 1,000 scans");
    let frames = p.stats().frames - before.frames;
    // 1,000 scans, two heartbeats between two scans (1,000 gaps, the first after the warm-up),
    // end-of-stream.
    assert_eq!(frames, 1_000 + 2 * 1_000 + 1);
    let consumer = consume(rx, (before.frames + frames) as usize);
    let (_, detections) = consumer.join().expect("consumer");
    assert_eq!(detections, 4 * 1_100);
}
