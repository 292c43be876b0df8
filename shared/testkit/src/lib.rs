//! The roadfuse test kit: what several test binaries need and must not each write again. Used
//! only as a dev-dependency; never published.
//!
//! - [`alloc`]: the counting global allocator, armed per thread, for the zero-allocation tests
//!   of the hot paths;
//! - [`dataset`] (feature `datasets`): small simulated datasets generated once per test binary
//!   and shared by its tests;
//! - [`watchdog`]: child processes killed and reaped on drop, waited for on their exit event
//!   with a deadline, and bounded waits for conditions that have no event.

pub mod alloc;
#[cfg(feature = "datasets")]
pub mod dataset;
pub mod watchdog;

/// This crate's own unit tests count with the allocator they test.
#[cfg(test)]
#[global_allocator]
static GLOBAL: alloc::CountingAllocator = alloc::CountingAllocator;
