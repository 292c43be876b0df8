#!/usr/bin/env bash
# Runs a roadfuse fuzz target with coverage feedback on the stable toolchain (no cargo-fuzz and
# no nightly needed): the same LLVM SanitizerCoverage passes cargo-fuzz enables, without
# AddressSanitizer (that one needs nightly's -Zsanitizer; `cargo +nightly fuzz run <target>`
# adds it where a nightly toolchain is available).
#
#   fuzz/run.sh input_boundary -max_total_time=60
#   fuzz/run.sh dataset_reader -max_total_time=60
#
# Crashes are written to fuzz/artifacts/<target>/ and the corpus kept in fuzz/corpus/<target>/.
set -euo pipefail
cd "$(dirname "$0")"
target="${1:?usage: fuzz/run.sh <input_boundary|dataset_reader> [libFuzzer options]}"
shift
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-../target/fuzz}"
export RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares -Cdebug-assertions -Coverflow-checks"
# An explicit --target keeps RUSTFLAGS off the build scripts (they must not be instrumented).
host="$(rustc -vV | sed -n 's/^host: //p')"
cargo build --release --target "$host" --bin "$target"
mkdir -p "corpus/$target" "artifacts/$target"
exec "$CARGO_TARGET_DIR/$host/release/$target" -artifact_prefix="artifacts/$target/" "$@" "corpus/$target"
