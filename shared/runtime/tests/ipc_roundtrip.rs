//! iceoryx2 transport between two nodes and between two processes: frames arrive complete and
//! in order, with the publish stamp set, and the cross-process replay loses nothing although
//! the publisher outruns the subscriber (back-pressure once connected).

use std::path::Path;

use roadfuse_runtime::transport::{
    DetectionSink, DetectionSource, Ipc, ipc_config, remove_prefix_files,
};
use roadfuse_testkit::watchdog::{ChildGuard, WATCHDOG, wait_for};
use roadfuse_wire::Detection;

#[test]
fn frames_cross_between_nodes_in_order() {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml");
    let prefix = format!("rfit_{}_", std::process::id());
    let root = std::env::temp_dir().join(format!("rf-iox-{}", std::process::id()));
    let cfg = ipc_config(&shipped, Some(&prefix), Some(&root)).expect("config");
    let rx_node = Ipc::new(&cfg, "rx", "it").expect("node");
    let mut sub = rx_node.detection_subscriber("radar").expect("subscriber");
    let tx_node = Ipc::new(&cfg, "tx", "it").expect("node");
    let mut publ = tx_node.detection_publisher("radar").expect("publisher");
    assert_eq!(publ.subscribers(), 1);
    // One thread: send in chunks smaller than the subscriber buffer, drain after each.
    let mut got = Vec::new();
    for chunk in 0..20u64 {
        for i in chunk * 25..(chunk + 1) * 25 {
            publ.send(&mut |f| {
                f.header.sequence = i;
                f.push(Detection::at(i as f64, 1.0)).expect("room");
            })
            .expect("send");
        }
        let mut spins = 0;
        while got.len() < ((chunk + 1) * 25) as usize {
            let _ = sub
                .try_recv(&mut |f| {
                    got.push((
                        f.header.sequence,
                        f.detections()[0].x_m,
                        f.header.publish_mono_ns,
                    ))
                })
                .expect("receive");
            spins += 1;
            assert!(
                spins < 1_000_000,
                "chunk {chunk}: only {} frames arrived",
                got.len()
            );
        }
    }
    drop(publ);
    for (i, (seq, x, mono)) in got.iter().enumerate() {
        assert_eq!((*seq, *x), (i as u64, i as f64));
        assert!(*mono > 0);
    }
    drop((sub, rx_node, tx_node));
    remove_prefix_files(&prefix);
    let _ = std::fs::remove_dir_all(&root);
}

/// The publishing half of `frames_cross_between_processes`, run in a child process.
#[test]
fn child_publisher() {
    let Ok(prefix) = std::env::var("RF_CHILD_PREFIX") else {
        return; // only meaningful as the child of the test below
    };
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml");
    let cfg = ipc_config(&shipped, Some(&prefix), None).expect("config");
    let node = Ipc::new(&cfg, "child", "itp").expect("node");
    let mut publ = node.detection_publisher("radar").expect("publisher");
    assert!(
        publ.wait_for_subscriber(20_000, &|| false),
        "parent subscribed"
    );
    for i in 0..1000u64 {
        publ.send(&mut |f| {
            f.header.sequence = i;
        })
        .expect("send");
    }
    wait_for("the parent unsubscribes", WATCHDOG, || {
        (publ.subscribers() == 0).then_some(())
    });
}

#[test]
fn frames_cross_between_processes_without_loss() {
    let prefix = format!("rfxp_{}_", std::process::id());
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml");
    let cfg = ipc_config(&shipped, Some(&prefix), None).expect("config");
    let node = Ipc::new(&cfg, "parent", "itp").expect("node");
    let mut sub = node.detection_subscriber("radar").expect("subscriber");
    let mut child = ChildGuard::spawn(
        std::process::Command::new(std::env::current_exe().expect("exe"))
            .args(["--exact", "child_publisher", "--nocapture"])
            .env("RF_CHILD_PREFIX", &prefix),
    );
    let mut seqs = Vec::new();
    wait_for("1,000 frames from the child", WATCHDOG, || {
        while sub
            .try_recv(&mut |f| seqs.push(f.header.sequence))
            .expect("receive")
        {}
        (seqs.len() >= 1000).then_some(())
    });
    drop((sub, node));
    let status = child.wait_with_deadline("the child publisher exits", WATCHDOG);
    assert!(status.success(), "child publisher: {status:?}");
    remove_prefix_files(&prefix);
    assert_eq!(seqs.len(), 1000, "received {} of 1000", seqs.len());
    assert!(seqs.iter().enumerate().all(|(i, s)| *s == i as u64));
}
