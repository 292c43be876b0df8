//! Fuzz target: arbitrary bytes as a received `DetectionFrame` (copied into a zeroed frame),
//! through the input boundary and the scheduler, as the tracker node runs them.
//!
//! Run (needs a nightly toolchain and `cargo install cargo-fuzz`), from the repository root:
//! ```text
//! cargo +nightly fuzz run input_boundary            # until stopped or a crash
//! cargo +nightly fuzz run input_boundary -- -max_total_time=60
//! ```
//! The `fuzz/` folder is its own workspace, so `cargo test --workspace` and clippy of the
//! roadfuse workspace never build it. The first byte picks the input (sensor service) the frame
//! arrives on; the rest is the frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use roadfuse_runtime::boundary::{BoundaryConfig, InputGuard, Verdict};
use roadfuse_runtime::scheduler::{Scheduler, SchedulerConfig};
use roadfuse_wire::DetectionFrame;

fuzz_target!(|data: &[u8]| {
    let ids = [1u16, 2];
    let (Ok(mut guard), Ok(mut sched)) = (
        InputGuard::new(BoundaryConfig::default(), &ids),
        Scheduler::new(SchedulerConfig::default(), &ids),
    ) else {
        return;
    };
    let Some((&first, rest)) = data.split_first() else {
        return;
    };
    let input = usize::from(first % 2);
    let mut frame = DetectionFrame::boxed(0, 0, 0);
    // SAFETY: every field of the frame is an integer or a float, for which any bit pattern is
    // valid; `n` stays within the frame.
    unsafe {
        let p = (&mut *frame as *mut DetectionFrame).cast::<u8>();
        let n = rest.len().min(size_of::<DetectionFrame>());
        std::ptr::copy_nonoverlapping(rest.as_ptr(), p, n);
    }
    for round in 0..3i64 {
        let now = round * 1_000_000;
        if let v @ Verdict::Accept { .. } = guard.check(input, &frame, now) {
            let _ = sched.offer_with(&frame, now, |j, _| v.keep(j));
        }
        sched.skip_idle_steps(now, true, 32);
        for _ in 0..32 {
            if sched.poll(now).is_none() {
                break;
            }
            sched.with_batches(|b, _| assert!(b.iter().all(|b| b.detections.len() <= 128)));
            sched.finish_step();
        }
    }
});
