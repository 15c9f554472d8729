//! The operator's side of issue 12, end to end under `vsj up`: what `vsj arm` prints and
//! how it exits (no vsj-io, nothing to arm, refused while the E-stop is pressed, armed
//! once released), and what `vsj status` says meanwhile (the safety state by name, the
//! rig's status bits by name, the instruction to arm, and live values marked stale once
//! the rig stops sending).

use std::process::Output;
use std::time::Duration;

use serde_json::Value;
use vsj_bus::Instance;

mod common;
use common::*;

const LONG: Duration = Duration::from_secs(60);
const CMD: Duration = Duration::from_secs(20);

fn run(instance: &Instance, args: &[&str]) -> Output {
    let mut all = args.to_vec();
    all.extend_from_slice(&["--instance", instance.as_str()]);
    vsj(&all, CMD)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `vsj status --json` until `f` accepts it.
fn wait_status(stack: &mut Stack, what: &str, f: impl Fn(&Value) -> bool) -> Value {
    wait_for(LONG, what, || stack.status().filter(|s| f(s)))
}

fn status_text(instance: &Instance) -> String {
    let out = run(instance, &["status"]);
    assert!(out.status.success(), "vsj status: {}", stderr(&out));
    stdout(&out)
}

/// Sends `signal` (`STOP`, `CONT`) to process `pid`.
fn signal(pid: u32, signal: &str) -> bool {
    std::process::Command::new("kill")
        .args([format!("-{signal}"), pid.to_string()])
        .status()
        .is_ok_and(|s| s.success())
}

/// SIGCONT on drop, so a failed assertion never leaves the simulator stopped.
struct Continue(u32);

impl Drop for Continue {
    fn drop(&mut self) {
        let _ = signal(self.0, "CONT");
    }
}

#[test]
fn arm_without_a_stack_says_no_vsj_io_runs() {
    let instance = Instance::unique("armnone");
    for args in [&["arm"][..], &["arm", "--json"][..]] {
        let out = run(&instance, args);
        assert!(!out.status.success(), "{args:?} succeeded: {}", stdout(&out));
        assert!(
            stderr(&out).contains(&format!("no vsj-io is running in instance {instance}")),
            "{args:?}: {}",
            stderr(&out)
        );
        assert!(stdout(&out).is_empty(), "{}", stdout(&out));
    }
    let out = run(&instance, &["arm", "--timeout", "0"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--timeout must be between"), "{}", stderr(&out));
    let _ = vsj_bus::remove_instance_files(&instance);
    let _ = std::fs::remove_dir_all(instance.runtime_dir());
}

#[test]
fn arm_status_and_the_e_stop_as_the_operator_sees_them() {
    let mut stack = Stack::start("operator", &config("launch.toml"));
    stack.wait_running(&[("rig-sim", 0), ("io", 0), ("pid", 0)], LONG);
    let i = stack.instance.clone();

    // Normal: current values, the state by name, nothing to arm.
    let s = wait_status(&mut stack, "safety normal", |s| s["io"]["safety"] == "normal");
    assert_eq!(s["stale"], false, "{s}");
    assert_eq!(s["io"]["expected_rate_hz"], 1000.0, "{s}");
    let names = s["io"]["rig_flag_names"].as_array().cloned().unwrap_or_default();
    assert!(names.iter().any(|n| n == "MOTOR_A_ENABLED"), "{s}");
    // (The state may have moved on since: an end stop, a re-enable.)
    let text = status_text(&i);
    assert!(text.contains("io          port connected   safety "), "{text}");
    assert!(!text.contains("stale:"), "{text}");
    let out = run(&i, &["arm"]);
    assert!(out.status.success(), "vsj arm: {}", stderr(&out));
    assert_eq!(stdout(&out), "nothing to arm: the motors are not latched off\n");
    let out = run(&i, &["arm", "--json"]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
    assert_eq!(
        (v["outcome"].as_str(), v["accepted"].as_bool()),
        (Some("not-required"), Some(true)),
        "{v}"
    );

    // E-stop pressed: status says so by name and tells how to arm; arming is refused.
    let out = run(&i, &["fault", "--estop", "press"]);
    assert!(out.status.success(), "vsj fault: {}", stderr(&out));
    let s = wait_status(&mut stack, "safety e-stop", |s| s["io"]["safety"] == "e-stop");
    assert_eq!(s["io"]["awaits_arm"], true, "{s}");
    let text = status_text(&i);
    assert!(text.contains("safety e-stop"), "{text}");
    assert!(
        text.contains("ESTOP") && text.contains("DISARMED"),
        "bits by name:\n{text}"
    );
    assert!(text.contains("run `vsj arm`"), "{text}");
    let out = run(&i, &["arm"]);
    assert!(!out.status.success(), "arm with the E-stop pressed succeeded");
    assert!(
        stderr(&out).contains("refused: the E-stop is still pressed"),
        "{}",
        stderr(&out)
    );
    let out = run(&i, &["arm", "--json"]);
    assert!(!out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_default();
    assert_eq!(
        (v["outcome"].as_str(), v["accepted"].as_bool()),
        (Some("e-stop-active"), Some(false)),
        "{v}"
    );

    // Released: still latched off for the operator, until `vsj arm`.
    let out = run(&i, &["fault", "--estop", "release"]);
    assert!(out.status.success(), "vsj fault: {}", stderr(&out));
    wait_status(&mut stack, "ESTOP cleared by the rig", |s| {
        s["io"]["rig_flag_names"]
            .as_array()
            .is_some_and(|n| !n.iter().any(|f| f == "ESTOP"))
    });
    let s = stack.status().expect("status");
    assert_eq!(s["io"]["safety"], "e-stop", "released is not armed: {s}");
    let out = run(&i, &["arm"]);
    assert!(out.status.success(), "vsj arm: {}", stderr(&out));
    assert_eq!(stdout(&out), "armed: re-enabling\n");
    wait_status(&mut stack, "the latch released by the arm", |s| {
        s["io"]["safety"] != "e-stop" && s["io"]["awaits_arm"] == false
    });

    // The rig stops sending (simulator stopped): live values are stale, not current.
    let sim = Stack::process(&stack.status().expect("status"), "rig-sim")
        .and_then(|p| p["pid"].as_u64())
        .and_then(|p| u32::try_from(p).ok())
        .expect("rig-sim pid");
    assert!(runs_in(sim, &i), "rig-sim {sim} is not of this instance");
    assert!(signal(sim, "STOP"), "SIGSTOP to rig-sim {sim}");
    let cont = Continue(sim);
    let s = wait_status(&mut stack, "stale values", |s| s["stale"] == true);
    let reason = s["stale_reason"].as_str().unwrap_or_default().to_owned();
    assert!(
        reason.starts_with("no frame for ") || reason.starts_with("port "),
        "{reason}: {s}"
    );
    // A sample read at all (the topic keeps no history) is marked stale too.
    assert!(s["sensors"].is_null() || s["sensors"]["stale"] == true, "{s}");
    assert_eq!(
        (&s["io"]["stale"], &s["loop"]["stale"]),
        (&Value::Bool(true), &Value::Bool(true)),
        "{s}"
    );
    let text = status_text(&i);
    assert!(text.contains("  latency   stale: "), "{text}");
    assert!(text.contains("  rate      stale: "), "{text}");
    drop(cont);
}
