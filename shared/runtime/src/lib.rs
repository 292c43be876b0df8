//! The roadfuse runtime: everything between the wire samples and the fusion core that the
//! processes share.
//!
//! - [`clock`]: CLOCK_MONOTONIC nanoseconds (system-wide, so stamps of different processes
//!   compare) behind a `Clock` trait with a simulated implementation for tests;
//! - [`config_set`]: the one configuration loader (sensors, tracker, methods, runtime, iceoryx2);
//! - [`boundary`]: the input boundary, checking every received frame before the scheduler;
//! - [`scheduler`]: the deterministic fixed-step scheduler (DESIGN §5);
//! - [`engine`]: the scheduler driving the tracker, with the rollback that folds late frames
//!   in (revisions, final outputs);
//! - [`latency`]: allocation-free latency histograms and their reports;
//! - [`sdnotify`]: systemd readiness, status and watchdog notifications;
//! - [`transport`]: detection and track publishers/subscribers over iceoryx2 or crossbeam;
//! - [`rt`]: real-time options of a process (CPU pinning, SCHED_FIFO, wait mode);
//! - [`secure`]: the deployment's private iceoryx2 root, prefix and shared memory.

pub mod boundary;
pub mod clock;
pub mod config_set;
pub mod engine;
pub mod latency;
pub mod provenance;
pub mod rt;
pub mod scheduler;
pub mod sdnotify;
pub mod secure;
pub mod transport;
