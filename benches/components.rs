//! Criterion benches of the pieces of a step (being built).
fn main() {}
