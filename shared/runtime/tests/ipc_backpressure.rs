//! No reader can stall a writer (issue 11, defect 4). A detection publisher keeps back-pressure
//! towards a reader that keeps up, but gives up on one whose queue stays full beyond the send
//! timeout: a second subscriber in a child process that stops reading (it never reads again,
//! it is SIGSTOPped, or it is killed -9) costs the publisher one timeout, every frame still
//! reaches the tracker-side subscriber in order, and the counters say how many frames the stuck
//! reader did not get. Before the fix (`RetryUntilDelivered` without a bound) the publisher
//! blocked forever on the 65th frame.
//!
//! No wall-clock bound is asserted: the watchdogs (60 s) only fail a test whose awaited event
//! never happens. The publisher and the tracker side run on threads of their own; the main
//! thread is the watchdog.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{ChildStdout, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use roadfuse_runtime::transport::{
    DetectionSink, DetectionSource, Ipc, SendPolicy, ipc_config, remove_prefix_files,
};
use roadfuse_testkit::watchdog::{ChildGuard, wait_for};
use roadfuse_wire::services::{DETECTIONS, TAP};

const SITE: &str = "bp";
const SENSOR: &str = "radar";
const WATCHDOG: Duration = Duration::from_secs(60);
/// The test's send timeout: short, so that the tests are quick; the behaviour does not depend
/// on it.
const SEND_TIMEOUT_MS: u64 = 50;

fn shipped() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml")
}

/// This test's own prefix and root, removed on drop, with the child reader killed first.
struct Scope {
    prefix: String,
    root: PathBuf,
    child: Option<ChildGuard>,
}

impl Scope {
    fn new(tag: &str) -> Self {
        let prefix = format!("rfbp{}{tag}_", std::process::id());
        let root = std::env::temp_dir().join(format!("rf-bp-{}-{tag}", std::process::id()));
        Self {
            prefix,
            root,
            child: None,
        }
    }

    /// Starts the reader child (`child_reader` below) and waits for its `READY` line.
    fn spawn_reader(&mut self, mode: &str, report_at: &str) -> BufReader<ChildStdout> {
        let mut child = ChildGuard::spawn(
            Command::new(std::env::current_exe().expect("exe"))
                .args(["--exact", "child_reader", "--nocapture", "--test-threads=1"])
                .env("RF_BP_PREFIX", &self.prefix)
                .env("RF_BP_ROOT", &self.root)
                .env("RF_BP_MODE", mode)
                .env("RF_BP_REPORT_AT", report_at)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped()),
        );
        let stdout = child.child_mut().and_then(|c| c.stdout.take());
        let mut out = BufReader::new(stdout.expect("stdout"));
        self.child = Some(child);
        wait_line(&mut out, "READY");
        out
    }

    fn pid(&self) -> i32 {
        self.child.as_ref().expect("child").id() as i32
    }

    /// SIGKILLs the reader child and reaps it.
    fn kill_reader(&mut self) {
        drop(self.child.take());
    }
}

impl Drop for Scope {
    fn drop(&mut self) {
        self.kill_reader();
        remove_prefix_files(&self.prefix);
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// Reads the child's stdout until a line containing `what` and returns it, trimmed (the
/// harness prints others, and `test child_reader ... ` before the child's first line).
fn read_line_with(out: &mut BufReader<ChildStdout>, what: &str) -> String {
    let mut line = String::new();
    loop {
        line.clear();
        let n = out.read_line(&mut line).expect("child stdout");
        assert!(n > 0, "the reader child ended before printing {what:?}");
        if line.contains(what) {
            return line.trim().to_owned();
        }
    }
}

/// [`read_line_with`], the line itself not needed.
fn wait_line(out: &mut BufReader<ChildStdout>, what: &str) {
    read_line_with(out, what);
}

/// The reader half, run as a child process: subscribes, receives once (which connects it to
/// the publisher that exists already), prints `READY`; then, per `RF_BP_MODE`, never reads
/// again (`stuck`) or reads continuously and prints `GOT <n>` when it has read each of the
/// counts in `RF_BP_REPORT_AT` (`reading`).
#[test]
fn child_reader() {
    let Ok(prefix) = std::env::var("RF_BP_PREFIX") else {
        return; // only meaningful as the child of the tests below
    };
    let root = PathBuf::from(std::env::var("RF_BP_ROOT").expect("root"));
    let mode = std::env::var("RF_BP_MODE").expect("mode");
    let report_at: Vec<u64> = std::env::var("RF_BP_REPORT_AT")
        .unwrap_or_default()
        .split(',')
        .filter_map(|s| s.parse().ok())
        .collect();
    let cfg = ipc_config(&shipped(), Some(&prefix), Some(&root)).expect("config");
    let node = Ipc::new(&cfg, "reader-child", SITE).expect("node");
    let mut sub = if mode == "tap" {
        node.detection_tap_subscriber(SENSOR)
            .expect("tap subscriber")
    } else {
        node.detection_subscriber(SENSOR).expect("subscriber")
    };
    let mut got = 0u64;
    let _ = sub.try_recv(&mut |_| got += 1).expect("receive");
    println!("READY");
    if mode == "tap" {
        // An observer that reads nothing until told (and is SIGSTOPped meanwhile), then drains
        // its queue once and reports what it held.
        let mut s = String::new();
        let _ = std::io::stdin().read_line(&mut s);
        let mut seqs = Vec::new();
        while sub
            .try_recv(&mut |f| seqs.push(f.header.sequence))
            .expect("receive")
        {}
        let first = seqs.first().copied().unwrap_or(u64::MAX);
        let contiguous = seqs.windows(2).all(|w| w[1] == w[0] + 1);
        println!(
            "TAP count={} first={first} contiguous={contiguous}",
            seqs.len()
        );
        return;
    }
    if mode == "stuck" {
        // Never reads again: blocks until the parent kills it.
        let mut s = String::new();
        let _ = std::io::stdin().read_line(&mut s);
        return;
    }
    loop {
        if sub.try_recv(&mut |_| got += 1).expect("receive") {
            if report_at.contains(&got) {
                println!("GOT {got}");
            }
        } else {
            std::thread::yield_now();
        }
    }
}

/// The tracker side: a subscriber on its own thread that reads until it has `n` frames (or
/// the watchdog), returning their sequence numbers.
fn tracker_side(
    scope: &Scope,
    n: usize,
) -> (
    mpsc::Receiver<Vec<u64>>,
    mpsc::Receiver<()>,
    std::thread::JoinHandle<()>,
) {
    let (tx, rx) = mpsc::channel();
    let (ready_tx, ready_rx) = mpsc::channel();
    let cfg = ipc_config(&shipped(), Some(&scope.prefix), Some(&scope.root)).expect("config");
    let handle = std::thread::spawn(move || {
        let node = Ipc::new(&cfg, "tracker-side", SITE).expect("node");
        let mut sub = node.detection_subscriber(SENSOR).expect("subscriber");
        let _ = ready_tx.send(());
        let mut seqs = Vec::with_capacity(n);
        let deadline = Instant::now() + WATCHDOG;
        while seqs.len() < n && Instant::now() < deadline {
            if !sub
                .try_recv(&mut |f| seqs.push(f.header.sequence))
                .expect("receive")
            {
                std::thread::yield_now();
            }
        }
        let _ = tx.send(seqs);
    });
    (rx, ready_rx, handle)
}

/// What the publisher thread reports after sending.
#[derive(Debug)]
struct Sent {
    undelivered: u64,
    given_up: u64,
    reached_none: u64,
    stuck: usize,
    subscribers: usize,
}

/// A publisher on its own thread: created at once (`created` fires), then for each batch size
/// received on the returned channel sends that many frames (sequence numbers continue) and
/// reports its counters.
fn publisher(
    scope: &Scope,
) -> (
    mpsc::Sender<u64>,
    mpsc::Receiver<Sent>,
    mpsc::Receiver<()>,
    std::thread::JoinHandle<()>,
) {
    let (batch_tx, batch_rx) = mpsc::channel::<u64>();
    let (sent_tx, sent_rx) = mpsc::channel();
    let (created_tx, created_rx) = mpsc::channel();
    let cfg = ipc_config(&shipped(), Some(&scope.prefix), Some(&scope.root)).expect("config");
    let handle = std::thread::spawn(move || {
        let node = Ipc::new(&cfg, "driver", SITE).expect("node");
        let mut publ = node
            .detection_publisher_with(SENSOR, SendPolicy::from_ms(SEND_TIMEOUT_MS))
            .expect("publisher");
        let _ = created_tx.send(());
        let mut seq = 0u64;
        while let Ok(n) = batch_rx.recv() {
            for _ in 0..n {
                publ.send(&mut |f| f.header.sequence = seq).expect("send");
                seq += 1;
            }
            let _ = sent_tx.send(Sent {
                undelivered: publ.undelivered(),
                given_up: publ.given_up(),
                reached_none: publ.reached_none(),
                stuck: publ.stuck_readers(),
                subscribers: publ.subscribers(),
            });
        }
    });
    (batch_tx, sent_rx, created_rx, handle)
}

/// Ends the publisher thread and waits for both threads, so that their nodes are gone before
/// the scope removes the files.
fn finish(batch: mpsc::Sender<u64>, threads: [std::thread::JoinHandle<()>; 2]) {
    drop(batch);
    for t in threads {
        t.join().expect("thread");
    }
}

fn watch<T>(rx: &mpsc::Receiver<T>, what: &str) -> T {
    rx.recv_timeout(WATCHDOG)
        .unwrap_or_else(|_| panic!("watchdog: {what} did not happen within {WATCHDOG:?}"))
}

fn assert_in_order(seqs: &[u64], n: usize) {
    assert_eq!(
        seqs.len(),
        n,
        "the tracker side received {} of {n}",
        seqs.len()
    );
    assert!(
        seqs.iter().enumerate().all(|(i, s)| *s == i as u64),
        "in order, none lost"
    );
}

/// Waits until the process `pid` is in the stopped state (`T` in /proc/<pid>/stat).
fn wait_stopped(pid: i32) {
    wait_for(&format!("{pid} stops"), WATCHDOG, || {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
        let state = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.trim_start().chars().next());
        (state == Some('T')).then_some(())
    });
}

#[test]
fn a_reader_that_stops_reading_costs_one_timeout_and_is_counted() {
    let n = 300u64;
    let queue = DETECTIONS.subscriber_max_buffer_size as u64;
    let mut scope = Scope::new("stuck");
    let (seqs_rx, tracker_ready, tracker) = tracker_side(&scope, n as usize);
    watch(&tracker_ready, "tracker-side subscriber");
    let (batch, sent, created, driver) = publisher(&scope);
    watch(&created, "publisher creation");
    let _out = scope.spawn_reader("stuck", "");
    // Measured for the log line below only: no bound is asserted on it.
    let t0 = Instant::now();
    batch.send(n).expect("publisher thread");
    let s = watch(
        &sent,
        "publishing 300 frames past a reader that never reads",
    );
    // A figure for the record, not an assertion: about one send timeout.
    eprintln!(
        "published {n} frames past a stuck reader in {:?} (send timeout {SEND_TIMEOUT_MS} ms)",
        t0.elapsed()
    );
    assert_in_order(&watch(&seqs_rx, "tracker side"), n as usize);
    // The stuck reader's queue took the first `queue` frames; every later one was dropped for
    // it, after one timeout.
    assert_eq!(s.undelivered, n - queue, "{s:?}");
    assert_eq!((s.given_up, s.stuck, s.reached_none), (1, 1, 0), "{s:?}");
    assert_eq!(s.subscribers, 2, "both readers still attached: {s:?}");
    finish(batch, [driver, tracker]);
}

#[test]
fn a_sigstopped_reader_is_given_up_on_and_waited_for_again_once_it_reads() {
    let n = 200u64;
    let queue = DETECTIONS.subscriber_max_buffer_size as u64;
    let mut scope = Scope::new("stop");
    let (seqs_rx, tracker_ready, tracker) = tracker_side(&scope, (n + 20) as usize);
    watch(&tracker_ready, "tracker-side subscriber");
    let (batch, sent, created, driver) = publisher(&scope);
    watch(&created, "publisher creation");
    let mut out = scope.spawn_reader("reading", &format!("{queue},{}", queue + 20));
    let pid = scope.pid();
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    wait_stopped(pid);
    batch.send(n).expect("publisher thread");
    let s = watch(&sent, "publishing past a stopped reader");
    assert_eq!(s.undelivered, n - queue, "{s:?}");
    assert_eq!((s.given_up, s.stuck), (1, 1), "{s:?}");
    // Resumed, it reads what its queue held; then it is a normal reader again: the next frames
    // reach it (it reports reading all 20) and nothing more is counted.
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    wait_line(&mut out, &format!("GOT {queue}"));
    batch.send(20).expect("publisher thread");
    let s2 = watch(&sent, "publishing after the reader resumed");
    assert_eq!(
        (s2.undelivered, s2.given_up, s2.stuck),
        (n - queue, 1, 0),
        "{s2:?}"
    );
    wait_line(&mut out, &format!("GOT {}", queue + 20));
    assert_in_order(&watch(&seqs_rx, "tracker side"), (n + 20) as usize);
    finish(batch, [driver, tracker]);
}

#[test]
fn a_killed_reader_is_cleaned_up_and_no_longer_waited_for() {
    let n = 300u64;
    let queue = DETECTIONS.subscriber_max_buffer_size as u64;
    let mut scope = Scope::new("kill");
    let (seqs_rx, tracker_ready, tracker) = tracker_side(&scope, n as usize);
    watch(&tracker_ready, "tracker-side subscriber");
    let (batch, sent, created, driver) = publisher(&scope);
    watch(&created, "publisher creation");
    let _out = scope.spawn_reader("stuck", "");
    scope.kill_reader();
    batch.send(n).expect("publisher thread");
    let s = watch(&sent, "publishing past a killed reader");
    assert_in_order(&watch(&seqs_rx, "tracker side"), n as usize);
    // Its queue filled once, it was given up on once, and iceoryx2's dead-node cleanup then
    // removed its port: it is no longer a subscriber and no later frame was counted for it.
    assert_eq!(s.given_up, 1, "{s:?}");
    assert!(
        (1..n - queue).contains(&s.undelivered),
        "the blockage did not persist: {s:?}"
    );
    assert_eq!((s.subscribers, s.stuck), (1, 0), "{s:?}");
    finish(batch, [driver, tracker]);
}

#[test]
fn a_stopped_observer_on_the_tap_costs_the_driver_nothing_and_keeps_the_newest_frames() {
    let n = 1_000u64;
    let tap_queue = TAP.subscriber_max_buffer_size as u64;
    let mut scope = Scope::new("tap");
    let (seqs_rx, tracker_ready, tracker) = tracker_side(&scope, n as usize);
    watch(&tracker_ready, "tracker-side subscriber");
    let (batch, sent, created, driver) = publisher(&scope);
    watch(&created, "publisher creation");
    let mut out = scope.spawn_reader("tap", "");
    let pid = scope.pid();
    // SAFETY: plain kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    wait_stopped(pid);
    batch.send(n).expect("publisher thread");
    let s = watch(&sent, "publishing past a stopped observer");
    // The observer is not a reader of the detections service: nothing waited, nothing was
    // given up on, and the tracker side got every frame in order.
    assert_eq!(
        (
            s.undelivered,
            s.given_up,
            s.stuck,
            s.reached_none,
            s.subscribers
        ),
        (0, 0, 0, 0, 1),
        "{s:?}"
    );
    assert_in_order(&watch(&seqs_rx, "tracker side"), n as usize);
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    use std::io::Write;
    let stdin = scope
        .child
        .as_mut()
        .and_then(|c| c.child_mut())
        .and_then(|c| c.stdin.as_mut())
        .expect("stdin");
    writeln!(stdin, "drain").expect("tell the observer");
    // Its overflowing queue kept the newest `tap_queue` frames, contiguous.
    let line = read_line_with(&mut out, "TAP ");
    assert_eq!(
        line,
        format!(
            "TAP count={tap_queue} first={} contiguous=true",
            n - tap_queue
        )
    );
    finish(batch, [driver, tracker]);
}
