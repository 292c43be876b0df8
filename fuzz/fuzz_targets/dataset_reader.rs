//! Fuzz target: arbitrary bytes as a dataset CSV file, read as every record type in both modes
//! (`roadfuse_data::csvio`), as `radar-driver`, `cv-bridge` and the experiments read recordings.
//! A read either fails with an error naming the file, line and field, or returns rows that are
//! finite and in time order; it never panics.
//!
//! Run (needs a nightly toolchain and `cargo install cargo-fuzz`), from the repository root:
//! ```text
//! cargo +nightly fuzz run dataset_reader -- -max_total_time=60
//! ```
//! `shared/data/tests/csv_props.rs` runs the same properties as a bounded proptest in CI.
#![no_main]

use libfuzzer_sys::fuzz_target;
use roadfuse_data::csvio::{Mode, read_records_from};
use roadfuse_data::records::{CvPose, LidarDetection, RadarObject, Record, TargetFix};

fn check<R: Record>(data: &[u8]) {
    for mode in [Mode::Strict, Mode::Lenient] {
        if let Ok((rows, _)) = read_records_from::<R, _>(data, "fuzz.csv", mode) {
            let mut previous = i64::MIN;
            for row in &rows {
                assert!(row.time_ns() >= previous, "accepted rows go back in time");
                previous = row.time_ns();
                assert!(
                    row.floats().iter().all(|(_, v)| v.is_finite()),
                    "non-finite row"
                );
            }
        }
    }
}

fuzz_target!(|data: &[u8]| {
    check::<RadarObject>(data);
    check::<LidarDetection>(data);
    check::<CvPose>(data);
    check::<TargetFix>(data);
});
