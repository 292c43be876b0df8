//! The supervisor with `/bin/sh -c` children: process groups, logs, restart policies with
//! back-off and a limit, hooks before restarts, termination with a grace period, and no orphan
//! when the supervisor itself is killed with SIGKILL (this test binary re-runs itself as the
//! supervisor process). No test sleeps to synchronise: each waits for its condition with a
//! generous watchdog (the supervisor's own poll is non-blocking, so conditions are polled).

use std::cell::RefCell;
use std::path::PathBuf;
use std::rc::Rc;
use std::time::Duration;

use roadfuse_launcher::{
    ChildSpec, EventKind, ExitStatus, Restart, RestartPolicy, State, Supervisor, pid_alive,
};
use roadfuse_testkit::watchdog::{ChildGuard, wait_for};

const WATCHDOG: Duration = Duration::from_secs(30);

fn temp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("launcher-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn sh(name: &str, dir: &std::path::Path, script: &str) -> ChildSpec {
    ChildSpec::new(name, "/bin/sh", dir.join(format!("{name}.log"))).args(["-c", script])
}

/// Polls until `done` says so (collecting the events), failing after the watchdog with the
/// events seen.
fn poll_until(
    sup: &mut Supervisor,
    events: &mut Vec<roadfuse_launcher::Event>,
    what: &str,
    mut done: impl FnMut(&Supervisor, &[roadfuse_launcher::Event]) -> bool,
) {
    let settled = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        wait_for(what, WATCHDOG, || {
            events.extend(sup.poll());
            done(sup, events).then_some(())
        })
    }));
    assert!(settled.is_ok(), "watchdog: {what}; events {events:#?}");
}

/// Waits until the log `path` contains `needle`.
fn wait_for_log(path: &std::path::Path, needle: &str, what: &str) {
    wait_for(what, WATCHDOG, || {
        std::fs::read_to_string(path)
            .unwrap_or_default()
            .contains(needle)
            .then_some(())
    });
}

fn pgrp(pid: u32) -> i32 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("stat");
    let rest = stat.rsplit_once(')').expect("comm").1;
    // state ppid pgrp ...
    rest.split_whitespace()
        .nth(2)
        .expect("pgrp")
        .parse()
        .expect("number")
}

#[test]
fn a_child_runs_in_its_own_group_and_logs_stdout_and_stderr() {
    let dir = temp("group");
    let mut sup = Supervisor::new();
    let id = sup
        .spawn(sh("c", &dir, "echo to-out; echo to-err >&2; exec sleep 60"))
        .expect("spawn");
    let pid = sup.pid(id).expect("running");
    assert_eq!(pgrp(pid), pid as i32, "the child leads a group of its own");
    // SAFETY: getpgrp(2) has no preconditions.
    assert_ne!(pgrp(pid), unsafe { libc::getpgrp() });
    let log = dir.join("c.log");
    wait_for_log(&log, "to-err", "nothing logged");
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(text.contains("to-out") && text.contains("to-err"), "{text}");
    let events = sup.terminate_all(Duration::from_secs(5));
    assert!(
        events
            .iter()
            .any(|e| matches!(&e.kind, EventKind::Exited(x) if x.status == ExitStatus::Signal(libc::SIGTERM))),
        "{events:?}"
    );
    assert!(!pid_alive(pid));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_failing_child_backs_off_exponentially_then_is_given_up_while_others_keep_running() {
    let dir = temp("giveup");
    let mut sup = Supervisor::new();
    let steady = sup
        .spawn(sh("steady", &dir, "exec sleep 60"))
        .expect("spawn");
    let steady_pid = sup.pid(steady).expect("running");
    let hook_calls = Rc::new(RefCell::new(Vec::<ExitStatus>::new()));
    let calls = Rc::clone(&hook_calls);
    let policy = RestartPolicy {
        restart: Restart::OnFailure,
        initial_backoff: Duration::from_millis(10),
        max_backoff: Duration::from_millis(40),
        max_restarts: 4,
        window: Duration::from_secs(600),
    };
    // The hook counts exits in a file; each run prints the count it finds, so the log shows
    // whether the hook of the previous exit ran before the restart.
    let count = dir.join("hooks");
    std::fs::write(&count, "0").expect("count");
    let script = format!("echo run $(cat {}); exit 3", count.display());
    let hook_file = count.clone();
    let flaky = sup
        .spawn(
            sh("flaky", &dir, &script)
                .policy(policy)
                .on_exit(move |_, e| {
                    calls.borrow_mut().push(e.status);
                    std::fs::write(&hook_file, calls.borrow().len().to_string()).expect("hook");
                }),
        )
        .expect("spawn");
    let mut events = Vec::new();
    poll_until(&mut sup, &mut events, "flaky given up", |sup, _| {
        sup.state(flaky) == Some(State::GaveUp)
    });
    let delays: Vec<u128> = events
        .iter()
        .filter(|e| e.child == flaky)
        .filter_map(|e| match e.kind {
            EventKind::Restarting { delay } => Some(delay.as_millis()),
            _ => None,
        })
        .collect();
    assert_eq!(delays, [10, 20, 40, 40], "doubling, capped at the maximum");
    assert_eq!(sup.restarts(flaky), 4);
    assert!(
        events
            .iter()
            .any(|e| e.child == flaky && e.kind == EventKind::GaveUp { restarts: 4 }),
        "{events:?}"
    );
    assert_eq!(
        *hook_calls.borrow(),
        vec![ExitStatus::Code(3); 5],
        "a hook per exit"
    );
    // Run n found n hooks done: each hook ran before the next start. The restarts appended to
    // the log.
    let log = std::fs::read_to_string(dir.join("flaky.log")).expect("log");
    let runs: Vec<&str> = log.lines().filter(|l| l.starts_with("run ")).collect();
    assert_eq!(runs, ["run 0", "run 1", "run 2", "run 3", "run 4"], "{log}");
    assert_eq!(
        log.matches("roadfuse-launcher: restart").count(),
        4,
        "{log}"
    );
    // The other child was never touched.
    assert_eq!(sup.pid(steady), Some(steady_pid));
    assert!(pid_alive(steady_pid));
    assert_eq!(sup.restarts(steady), 0);
    sup.terminate_all(Duration::from_secs(5));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn policies_decide_which_exits_restart() {
    let dir = temp("policies");
    let mut sup = Supervisor::new();
    let quick = RestartPolicy {
        initial_backoff: Duration::from_millis(1),
        max_backoff: Duration::from_millis(1),
        max_restarts: 2,
        ..RestartPolicy::always()
    };
    let never = sup
        .spawn(sh("never", &dir, "exit 1").policy(RestartPolicy::never()))
        .expect("spawn");
    let ok_on_failure = sup
        .spawn(sh("ok", &dir, "exit 0").policy(RestartPolicy {
            restart: Restart::OnFailure,
            ..quick
        }))
        .expect("spawn");
    let always = sup
        .spawn(sh("always", &dir, "exit 0").policy(quick))
        .expect("spawn");
    let mut events = Vec::new();
    poll_until(&mut sup, &mut events, "all settled", |sup, _| sup.settled());
    assert_eq!(sup.state(never), Some(State::Exited(ExitStatus::Code(1))));
    assert_eq!(sup.restarts(never), 0);
    assert_eq!(
        sup.state(ok_on_failure),
        Some(State::Exited(ExitStatus::Code(0)))
    );
    assert_eq!(sup.restarts(ok_on_failure), 0);
    assert_eq!(sup.state(always), Some(State::GaveUp));
    assert_eq!(
        sup.restarts(always),
        2,
        "a success restarts too under always"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_child_is_restarted_with_a_new_pid() {
    let dir = temp("kill9");
    let mut sup = Supervisor::new();
    let id = sup
        .spawn(sh("svc", &dir, "exec sleep 60").policy(RestartPolicy {
            initial_backoff: Duration::from_millis(20),
            ..RestartPolicy::always()
        }))
        .expect("spawn");
    let first = sup.pid(id).expect("running");
    assert!(sup.signal(id, libc::SIGKILL));
    let mut events = Vec::new();
    poll_until(&mut sup, &mut events, "restarted", |sup, _| {
        sup.pid(id).is_some_and(|p| p != first)
    });
    assert!(events.iter().any(|e| matches!(&e.kind, EventKind::Exited(x) if x.pid == first && x.status == ExitStatus::Signal(libc::SIGKILL))), "{events:?}");
    assert_eq!(sup.restarts(id), 1);
    let second = sup.pid(id).expect("running");
    assert_eq!(pgrp(second), second as i32);
    sup.terminate_all(Duration::from_secs(5));
    assert!(!pid_alive(second));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn terminate_all_escalates_to_sigkill_after_the_grace_and_cancels_restarts() {
    let dir = temp("term");
    let mut sup = Supervisor::new();
    // Exits on SIGTERM.
    let polite = sup
        .spawn(sh("polite", &dir, "exec sleep 60").policy(RestartPolicy::always()))
        .expect("spawn");
    // Ignores SIGTERM (and so does its sleep, which inherits the disposition).
    let stubborn = sup
        .spawn(
            sh(
                "stubborn",
                &dir,
                "trap '' TERM; echo ready; sleep 60; echo never",
            )
            .policy(RestartPolicy::always()),
        )
        .expect("spawn");
    wait_for_log(
        &dir.join("stubborn.log"),
        "ready",
        "stubborn never got ready",
    );
    let pids = (
        sup.pid(polite).expect("pid"),
        sup.pid(stubborn).expect("pid"),
    );
    let events = sup.terminate_all(Duration::from_millis(300));
    let status = |id| {
        events
            .iter()
            .find_map(|e| match &e.kind {
                EventKind::Exited(x) if e.child == id => Some(x.status),
                _ => None,
            })
            .expect("an exit event")
    };
    assert_eq!(status(polite), ExitStatus::Signal(libc::SIGTERM));
    assert_eq!(status(stubborn), ExitStatus::Signal(libc::SIGKILL));
    assert!(!pid_alive(pids.0) && !pid_alive(pids.1));
    assert!(sup.settled(), "no restart after terminate_all");
    assert!(sup.poll().is_empty());
    assert_eq!(sup.running(), 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn set_args_applies_at_the_next_start() {
    let dir = temp("args");
    let mut sup = Supervisor::new();
    let id = sup
        .spawn(
            sh("a", &dir, "echo first; exec sleep 60").policy(RestartPolicy {
                initial_backoff: Duration::from_millis(1),
                ..RestartPolicy::always()
            }),
        )
        .expect("spawn");
    sup.set_args(id, ["-c", "echo second; exec sleep 60"])
        .expect("id");
    let first = sup.pid(id).expect("pid");
    sup.signal(id, libc::SIGKILL);
    let mut events = Vec::new();
    poll_until(&mut sup, &mut events, "restarted", |sup, _| {
        sup.pid(id).is_some_and(|p| p != first)
    });
    wait_for_log(
        &dir.join("a.log"),
        "second",
        "the new arguments were not used",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Run as the supervisor process by the test below: start a child, print its pid, wait.
fn supervisor_process(dir: &str) -> ! {
    let dir = PathBuf::from(dir);
    let mut sup = Supervisor::new();
    let id = sup
        .spawn(sh("orphan-candidate", &dir, "exec sleep 120").policy(RestartPolicy::always()))
        .expect("spawn");
    let pid = sup.pid(id).expect("pid");
    std::fs::write(dir.join("child.pid.tmp"), pid.to_string()).expect("write");
    std::fs::rename(dir.join("child.pid.tmp"), dir.join("child.pid")).expect("rename");
    // The supervisor process's own loop, paced (not a synchronisation): the test kills it.
    loop {
        sup.poll();
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn a_supervisor_killed_with_sigkill_leaves_no_child() {
    if let Ok(dir) = std::env::var("LAUNCHER_TEST_SUPERVISOR_DIR") {
        supervisor_process(&dir);
    }
    let dir = temp("orphan");
    let me = ChildGuard::spawn(
        std::process::Command::new(std::env::current_exe().expect("exe"))
            .args([
                "--exact",
                "a_supervisor_killed_with_sigkill_leaves_no_child",
                "--nocapture",
                "--test-threads=1",
            ])
            .env("LAUNCHER_TEST_SUPERVISOR_DIR", &dir)
            .stdout(std::process::Stdio::null()),
    );
    let pid_file = dir.join("child.pid");
    let child: u32 = wait_for("the supervisor process starts its child", WATCHDOG, || {
        std::fs::read_to_string(&pid_file).ok()?.trim().parse().ok()
    });
    assert!(pid_alive(child));
    // SIGKILL the supervisor and reap it.
    drop(me);
    wait_for(
        &format!("child {child} dies with its supervisor"),
        WATCHDOG,
        || (!pid_alive(child)).then_some(()),
    );
    let _ = std::fs::remove_dir_all(&dir);
}
