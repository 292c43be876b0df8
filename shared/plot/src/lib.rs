//! roadfuse plots: PNG figures for reports and benchmarks (work in progress).
