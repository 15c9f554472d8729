//! End to end: `vsj up` supervising real processes in an isolated instance each.
//!
//! - The shipped launch file: the real `vsj-rig-sim` and `vsj-io` come up, data flows
//!   (`vsj status`, `vsj echo`), a `kill -9`ed vsj-io is restarted, and Ctrl-C (SIGINT)
//!   stops everything and leaves no dead iceoryx2 nodes.
//! - Small shell processes: reverse-order shutdown, SIGKILL after the stop timeout, a
//!   second launcher refused, start failures reported with the log file, and children
//!   stopped when the launcher itself is killed.
//!
//! `vsj up` runs in its own process group; a guard kills that group (by pgid) and the
//! children it knows of (by pid, after checking their `VSJ_INSTANCE`) on drop, pass or
//! fail, and removes the instance's files. Timeouts are generous; nothing is timed.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde_json::Value;
use std::time::Duration;

use vsj_bus::{Instance, NodeLiveness};
use vsj_launch::{Signal, send_signal};

mod common;
use common::*;

#[test]
fn stack_comes_up_restarts_a_killed_process_and_stops_cleanly() {
    let mut stack = Stack::start("launch", &config("launch.toml"));
    let long = Duration::from_secs(60);

    let status = stack.wait_running(&[("rig-sim", 0), ("io", 0)], long);
    assert_eq!(status["instance"], stack.instance.as_str());
    let seq = wait_data_flowing(&mut stack, 0, long);

    // `vsj echo`: five samples, one JSON object per line.
    let out = vsj(
        &[
            "echo",
            "sensors",
            "--count",
            "5",
            "--json",
            "--instance",
            stack.instance.as_str(),
        ],
        long,
    );
    assert!(
        out.status.success(),
        "vsj echo: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON object per line"))
        .collect();
    assert_eq!(lines.len(), 5);
    assert!(lines.iter().all(|l| l["seq"].as_u64().is_some()), "{lines:?}");

    // kill -9 vsj-io: it is restarted once and data flows again.
    let status = stack.status().expect("status");
    let old_io = Stack::process(&status, "io")
        .and_then(|p| p["pid"].as_u64())
        .expect("io pid");
    let old_io = u32::try_from(old_io).expect("pid");
    send_signal(old_io, Signal::Kill).expect("kill -9 vsj-io");
    let status = stack.wait_running(&[("rig-sim", 0), ("io", 1)], long);
    let new_io = Stack::process(&status, "io").and_then(|p| p["pid"].as_u64());
    assert_ne!(new_io, Some(u64::from(old_io)));
    assert!(gone(old_io));
    let before = seq_of(&status).unwrap_or(seq).max(seq);
    wait_data_flowing(&mut stack, before, long);

    // The loop's processes run real-time (SCHED_FIFO, launch.toml), the restarted one
    // too; without the privilege the launcher says so and they run at their niceness.
    let rig_sim = Stack::process(&status, "rig-sim")
        .and_then(|p| p["pid"].as_u64())
        .and_then(|p| u32::try_from(p).ok())
        .expect("rig-sim pid");
    let new_io = new_io.and_then(|p| u32::try_from(p).ok()).expect("io pid");
    if effective_uid() == Some(0) {
        assert_eq!(vsj_launch::realtime_priority_of(rig_sim), Some(70), "rig-sim");
        assert_eq!(vsj_launch::realtime_priority_of(new_io), Some(60), "restarted io");
    } else {
        assert!(stack.output().contains("real-time priority 60 (SCHED_FIFO) refused"));
    }

    // Human output names every section.
    let out = vsj(&["status", "--instance", stack.instance.as_str()], long);
    let text = String::from_utf8_lossy(&out.stdout);
    for section in ["processes", "sensors", "io", "truth", "rig-sim", "connected"] {
        assert!(text.contains(section), "{section} missing in:\n{text}");
    }

    // Ctrl-C: clean exit, every child gone, no dead nodes left.
    let launcher = stack.up.id();
    let children = stack.children.clone();
    let exit = stack.interrupt(long);
    assert!(exit.success(), "vsj up exited with {exit}:\n{}", stack.output());
    assert!(gone(launcher));
    for pid in children {
        assert!(gone(pid), "child {pid} still runs after vsj up exited");
    }
    let nodes = vsj_bus::list_nodes(&stack.instance).expect("list nodes");
    assert!(
        nodes.iter().all(|n| n.state != NodeLiveness::Dead),
        "dead nodes left: {nodes:?}"
    );
    assert!(
        nodes.iter().all(|n| n.state != NodeLiveness::Alive),
        "live nodes left: {nodes:?}"
    );
    let output = stack.output();
    assert!(output.contains("exited (killed by SIGKILL); restarting"), "{output}");

    // Nothing runs any more: status says so and fails.
    let out = vsj(&["status", "--instance", stack.instance.as_str()], long);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nothing is running"));
}

/// This process's effective user id, from /proc/self/status.
fn effective_uid() -> Option<u32> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("Uid:"))?;
    line.split_whitespace().nth(2)?.parse().ok()
}

/// Writes a launch file into `dir` and returns its path.
fn launch_file(dir: &Path, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir).expect("dir");
    let path = dir.join("launch.toml");
    let mut f = std::fs::File::create(&path).expect("launch file");
    f.write_all(text.as_bytes()).expect("write launch file");
    path
}

/// A shell process that notes its SIGTERM in `order` and exits.
fn polite(name: &str, after: &[&str], order: &Path) -> String {
    format!(
        r#"
[[process]]
name = "{name}"
bin = "sh"
args = ["-c", "trap 'echo {name} >> {order}; exit 0' TERM; echo up; while :; do sleep 0.05; done"]
after = {after:?}
ready = "started"
stop_timeout_ms = 5000
"#,
        order = order.display()
    )
}

#[test]
fn shutdown_runs_in_reverse_order_and_kills_what_ignores_sigterm() {
    let dir = std::env::temp_dir().join(format!("vsj-test-order-{}", std::process::id()));
    let order = dir.join("order.txt");
    let mut text = String::new();
    text += &polite("a", &[], &order);
    text += &polite("b", &["a"], &order);
    text += &polite("c", &["b"], &order);
    text += r#"
[[process]]
name = "stubborn"
bin = "sh"
args = ["-c", "trap '' TERM; while :; do sleep 0.05; done"]
after = ["c"]
ready = "started"
stop_timeout_ms = 300
"#;
    let launch = launch_file(&dir, &text);
    let mut stack = Stack::start("order", &launch);
    let long = Duration::from_secs(30);
    stack.wait_running(&[("a", 0), ("b", 0), ("c", 0), ("stubborn", 0)], long);

    // A second launcher of the same instance is refused.
    let second = vsj(
        &[
            "up",
            "--headless",
            "--instance",
            stack.instance.as_str(),
            "--launch",
            launch.to_str().expect("utf-8 path"),
        ],
        long,
    );
    assert!(!second.status.success());
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("already runs instance"), "{err}");

    let exit = stack.interrupt(long);
    assert!(exit.success(), "vsj up exited with {exit}:\n{}", stack.output());
    let stopped = std::fs::read_to_string(&order).expect("order file");
    assert_eq!(stopped.lines().collect::<Vec<_>>(), ["c", "b", "a"]);
    let output = stack.output();
    assert!(output.contains("stubborn"), "{output}");
    assert!(output.contains("sending SIGKILL"), "{output}");
    for &pid in &stack.children {
        assert!(gone(pid), "child {pid} still runs");
    }
    drop(stack);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn start_failures_name_the_process_and_its_log() {
    let dir = std::env::temp_dir().join(format!("vsj-test-fail-{}", std::process::id()));
    let long = Duration::from_secs(30);

    // Exits at once: the error names it, its status and its log, and shows the log.
    let launch = launch_file(
        &dir,
        r#"
[[process]]
name = "fine"
bin = "sleep"
args = ["1000"]
ready = "started"

[[process]]
name = "boom"
bin = "sh"
args = ["-c", "echo the reason is here; exit 3"]
after = ["fine"]
"#,
    );
    let mut stack = Stack::start("fail", &launch);
    let up = &mut stack.up;
    let exit = wait_for(long, "vsj up to give up", || up.try_wait().expect("poll"));
    assert!(!exit.success());
    let output = stack.output();
    assert!(
        output.contains("process boom exited while starting (exit status 3); see its log"),
        "{output}"
    );
    assert!(output.contains("boom.log"), "{output}");
    assert!(output.contains("the reason is here"), "{output}");
    assert!(output.contains("stopped fine"), "{output}");
    drop(stack);

    // Never reports health: the ready timeout names it.
    let launch = launch_file(
        &dir,
        r#"
[[process]]
name = "silent"
bin = "sleep"
args = ["1000"]
ready_timeout_ms = 300
"#,
    );
    let mut stack = Stack::start("fail", &launch);
    let up = &mut stack.up;
    let exit = wait_for(long, "vsj up to give up", || up.try_wait().expect("poll"));
    assert!(!exit.success());
    let output = stack.output();
    assert!(
        output.contains("process silent was not ready within 300 ms"),
        "{output}"
    );
    assert!(output.contains("silent.log"), "{output}");
    drop(stack);

    // A bad launch file: file, key and reason.
    let launch = launch_file(
        &dir,
        "[[process]]\nname = \"x\"\nbin = \"sleep\"\nafter = [\"nobody\"]\n",
    );
    let instance = Instance::unique("bad-file");
    let out = vsj(
        &[
            "up",
            "--headless",
            "--instance",
            instance.as_str(),
            "--launch",
            launch.to_str().expect("utf-8 path"),
        ],
        long,
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("launch.toml: key `process[0].after[0]`: unknown process \"nobody\""),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn children_stop_when_the_launcher_is_killed() {
    let dir = std::env::temp_dir().join(format!("vsj-test-orphan-{}", std::process::id()));
    let launch = launch_file(
        &dir,
        "[[process]]\nname = \"child\"\nbin = \"sleep\"\nargs = [\"1000\"]\nready = \"started\"\n",
    );
    let mut stack = Stack::start("orphan", &launch);
    let long = Duration::from_secs(30);
    let status = stack.wait_running(&[("child", 0)], long);
    let child = Stack::process(&status, "child")
        .and_then(|p| p["pid"].as_u64())
        .and_then(|p| u32::try_from(p).ok())
        .expect("child pid");
    send_signal(stack.up.id(), Signal::Kill).expect("kill -9 vsj up");
    let _ = stack.up.wait();
    // The kernel sends the child SIGTERM when its parent dies.
    wait_for(long, "the child to exit", || gone(child).then_some(()));
    drop(stack);
    let _ = std::fs::remove_dir_all(&dir);
}
