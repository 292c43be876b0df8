//! One-way latency of a `DetectionFrame` between two processes, raw iceoryx2 beside roadfuse's
//! own publisher/subscriber layer, in one run of one harness (the subscriber busy-polls, the
//! publisher sleeps between frames, one frame every 200 µs or more, so that queueing does not
//! enter the figure).
//!
//! Run: `cargo bench --bench transport_latency`. The bench spawns itself as the publishing
//! child (`RF_BENCH_CHILD=raw|roadfuse`). Latency = receive − publish on CLOCK_MONOTONIC.

use std::path::Path;
use std::time::Duration;

use hdrhistogram::Histogram;
use iceoryx2::prelude::*;
use roadfuse_runtime::clock::monotonic_ns;
use roadfuse_runtime::transport::{
    DetectionSink, DetectionSource, Ipc, ipc_config, remove_prefix_files,
};
use roadfuse_wire::{Detection, DetectionFrame, services};

const FRAMES: u64 = 10_000;
const PERIOD_NS: i64 = 200_000;
const SITE: &str = "bench";

fn config(prefix: &str) -> Config {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/iceoryx2.toml");
    ipc_config(&shipped, Some(prefix), None).expect("iceoryx2 config")
}

/// Waits for the next send time, sleeping (not spinning) so that the publisher leaves a core to
/// the busy-polling subscriber; the publish stamp is taken after the wait.
fn pace(next: &mut i64) {
    let left = *next - monotonic_ns();
    if left > 0 {
        std::thread::sleep(Duration::from_nanos(left as u64));
    }
    *next = monotonic_ns().max(*next) + PERIOD_NS;
}

fn child(mode: &str, prefix: &str) {
    let cfg = config(prefix);
    match mode {
        "raw" => {
            let node = NodeBuilder::new()
                .config(&cfg)
                .create::<ipc::Service>()
                .expect("node");
            let factory = services::open_detections(&node, SITE, "raw").expect("service");
            let publisher = factory
                .publisher_builder()
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .create()
                .expect("publisher");
            while factory.dynamic_config().number_of_subscribers() == 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
            std::thread::sleep(Duration::from_millis(100));
            let mut next = monotonic_ns();
            for i in 0..FRAMES {
                pace(&mut next);
                let mut s = publisher.loan_uninit().expect("loan");
                let f = DetectionFrame::init_in_place(s.payload_mut(), 1, i, 0);
                f.push(Detection::at(1.0, 2.0)).expect("room");
                f.header.publish_mono_ns = monotonic_ns();
                // SAFETY: init_in_place initialised the payload.
                unsafe { s.assume_init() }.send().expect("send");
            }
            while factory.dynamic_config().number_of_subscribers() > 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        _ => {
            let node = Ipc::new(&cfg, "bench-pub", SITE).expect("node");
            let mut publisher = node.detection_publisher("roadfuse").expect("publisher");
            assert!(publisher.wait_for_subscriber(10_000, &|| false));
            let mut next = monotonic_ns();
            for i in 0..FRAMES {
                pace(&mut next);
                publisher
                    .send(&mut |f| {
                        f.header.sequence = i;
                        let _ = f.push(Detection::at(1.0, 2.0));
                    })
                    .expect("send");
            }
            while publisher.subscribers() > 0 {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

fn measure(mode: &str) -> Histogram<u64> {
    let prefix = format!("rfbench_{}_{mode}_", std::process::id());
    let cfg = config(&prefix);
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).expect("histogram");
    let mut child = std::process::Command::new(std::env::current_exe().expect("exe"))
        .env("RF_BENCH_CHILD", mode)
        .env("RF_BENCH_PREFIX", &prefix)
        .spawn()
        .expect("child");
    let mut record = |publish_mono_ns: i64| {
        let _ = hist.record((monotonic_ns() - publish_mono_ns).max(1) as u64);
    };
    if mode == "raw" {
        let node = NodeBuilder::new()
            .config(&cfg)
            .create::<ipc::Service>()
            .expect("node");
        let factory = services::open_detections(&node, SITE, "raw").expect("service");
        let sub = factory.subscriber_builder().create().expect("subscriber");
        let mut n = 0;
        while n < FRAMES {
            if let Some(s) = sub.receive().expect("receive") {
                record(s.payload().header.publish_mono_ns);
                n += 1;
            }
        }
    } else {
        let node = Ipc::new(&cfg, "bench-sub", SITE).expect("node");
        let mut sub = node.detection_subscriber("roadfuse").expect("subscriber");
        let mut n = 0;
        while n < FRAMES {
            if sub
                .try_recv(&mut |f| record(f.header.publish_mono_ns))
                .expect("receive")
            {
                n += 1;
            }
        }
    }
    let _ = child.wait();
    remove_prefix_files(&prefix);
    hist
}

fn main() {
    if let (Ok(mode), Ok(prefix)) = (
        std::env::var("RF_BENCH_CHILD"),
        std::env::var("RF_BENCH_PREFIX"),
    ) {
        child(&mode, &prefix);
        return;
    }
    if std::env::args().any(|a| a == "--list") {
        return; // `cargo test --benches` lists benches; nothing to list.
    }
    println!(
        "one-way DetectionFrame latency between two processes, busy-poll, {FRAMES} frames every {} µs",
        PERIOD_NS / 1000
    );
    println!(
        "{:<22} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "transport", "p50 µs", "p90 µs", "p99 µs", "p99.9 µs", "max µs"
    );
    let mut p99 = Vec::new();
    for mode in ["raw", "roadfuse"] {
        let h = measure(mode);
        let us = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
        println!(
            "{:<22} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2}",
            if mode == "raw" {
                "raw iceoryx2"
            } else {
                "roadfuse layer"
            },
            us(0.5),
            us(0.9),
            us(0.99),
            us(0.999),
            h.max() as f64 / 1000.0
        );
        p99.push(us(0.99));
    }
    println!("p99 ratio roadfuse / raw: {:.2}", p99[1] / p99[0]);
}
