//! `Tracker::step` allocates nothing in steady state: 1,000 steps with 32 targets and 2×32
//! detections per step (plus radar clutter), counted by a global allocator.
//!
//! The counter only counts on the thread that armed it, so the test harness's own threads
//! cannot disturb the figure.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use roadfuse_fusion::config::{Method, bundled};
use roadfuse_fusion::synthetic::{Scene, SceneConfig};
use roadfuse_fusion::{SensorBatch, Tracker};
use roadfuse_wire::Detection;

struct Counting;

// Both the flag and the count are per thread: tests run in parallel threads, and a shared
// count would let one test's allocations leak into another's figure.
thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn note() {
    let _ = ARMED.try_with(|a| {
        if a.get() {
            let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Counts allocations made by `f` on this thread.
fn count<R>(f: impl FnOnce() -> R) -> (usize, R) {
    ALLOCATIONS.with(|n| n.set(0));
    ARMED.with(|a| a.set(true));
    let r = f();
    ARMED.with(|a| a.set(false));
    (ALLOCATIONS.with(Cell::get), r)
}

/// Pre-generates `steps` frames of the scene: (stamp, radar, lidar).
fn frames(steps: usize) -> Vec<(i64, Vec<Detection>, Vec<Detection>)> {
    let mut cfg = SceneConfig::paper_like(32, 11);
    cfg.radar.detection_prob = 1.0; // 32 radar detections (+1 clutter) per step
    cfg.lidar.detection_prob = 1.0; // 32 LiDAR detections per step
    let mut scene = Scene::new(cfg);
    (0..steps)
        .map(|_| {
            let (mut r, mut l) = (Vec::with_capacity(64), Vec::with_capacity(64));
            let stamp = scene.observe_and_advance(&mut r, &mut l);
            (stamp, r, l)
        })
        .collect()
}

#[test]
fn the_counter_sees_allocations() {
    // Guards the guard: a counter that never counts would pass everything below.
    let (n, v) = count(|| vec![1u8; 100]);
    assert!(n >= 1, "allocation not counted");
    drop(v);
}

#[test]
fn steady_state_steps_allocate_nothing() {
    const WARMUP: usize = 100;
    const MEASURED: usize = 1000;
    let data = frames(WARMUP + MEASURED);
    // Each method with brute-force association and with spatial gating on every batch.
    for (method, spatial) in [Method::Sekf, Method::Aekf, Method::Lidar, Method::Radar]
        .into_iter()
        .flat_map(|m| [(m, false), (m, true)])
    {
        let mut cfg = bundled::tracker_config(method, "full").expect("valid");
        cfg.association.spatial_min_pairs = if spatial { 0 } else { usize::MAX };
        let mut tracker = Tracker::new(cfg).expect("valid");
        let run = |tracker: &mut Tracker, range: std::ops::Range<usize>| {
            let mut confirmed = 0usize;
            for (stamp, r, l) in &data[range] {
                let batches = [
                    SensorBatch {
                        sensor_id: 1,
                        stamp_ns: *stamp,
                        detections: r,
                    },
                    SensorBatch {
                        sensor_id: 2,
                        stamp_ns: *stamp,
                        detections: l,
                    },
                ];
                confirmed += tracker.step(*stamp, &batches).expect("step").len();
            }
            confirmed
        };
        run(&mut tracker, 0..WARMUP);
        let tracks_before = tracker.all_tracks().len();
        let (allocs, confirmed) = count(|| run(&mut tracker, WARMUP..WARMUP + MEASURED));
        assert!(
            tracks_before >= 32,
            "{method}: {tracks_before} tracks in steady state"
        );
        assert!(
            confirmed >= 32 * MEASURED,
            "{method}: the steps did real work"
        );
        assert_eq!(
            allocs, 0,
            "{method} (spatial gating {spatial}): {allocs} allocations in {MEASURED} steps"
        );
    }
}
