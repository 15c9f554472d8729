//! End to end: `vsj rig-check` against the real `vsj-rig-sim` on its pty, with the
//! stack down. The default simulator passes every rule; one run with its watchdog off
//! fails exactly the watchdog rule, one that applies out-of-order commands exactly the
//! out-of-order rule. Each test starts its own simulator on a unique instance, linked
//! in a temp dir, and kills it by pid on drop; one simulator at a time (2 cores).

mod common;

use std::io::{BufRead, BufReader};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, MutexGuard, mpsc};
use std::time::Duration;

use serde_json::Value;
use vsj_bus::Instance;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A running `vsj-rig-sim`, killed by pid and cleaned up on drop.
struct Sim {
    child: Child,
    instance: Instance,
    dir: PathBuf,
    link: PathBuf,
}

impl Sim {
    fn start(tag: &str, extra: &[&str]) -> Sim {
        let instance = Instance::unique(tag);
        let dir = std::env::temp_dir().join(format!("vsj-test-{instance}"));
        let link = dir.join("rig.pty");
        let mut child = Command::new(env!("CARGO_BIN_EXE_vsj-rig-sim"))
            .arg("--instance")
            .arg(instance.as_str())
            .arg("--link")
            .arg(&link)
            .arg("--rig")
            .arg(common::config("rig.toml"))
            .arg("--sim")
            .arg(common::config("sim.toml"))
            .args(extra)
            .env("VSJ_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn vsj-rig-sim");
        let stdout = child.stdout.take().expect("piped stdout");
        let sim = Sim {
            child,
            instance,
            dir,
            link,
        };
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(stdout).lines();
            if let Some(Ok(line)) = lines.next() {
                let _ = tx.send(line);
            }
            for _ in lines {}
        });
        let line = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("vsj-rig-sim printed no `pty ... link ...` line within 30 s");
        let words: Vec<&str> = line.split(' ').collect();
        assert!(
            words.len() == 4 && words[0] == "pty" && words[2] == "link" && Path::new(words[3]) == sim.link,
            "unexpected first line {line:?}"
        );
        sim
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self.dir);
        if let Err(e) = vsj_bus::remove_instance_files(&self.instance) {
            eprintln!("cleaning up instance {}: {e}", self.instance);
        }
    }
}

/// What one `vsj rig-check` run gave.
struct Run {
    ok: bool,
    stdout: String,
    stderr: String,
}

fn rig_check(port: &Path, extra: &[&str]) -> Run {
    let port = port.to_str().expect("utf-8 path");
    let mut args = vec!["rig-check", "--port", port, "--rig"];
    let rig = common::config("rig.toml");
    args.push(rig.to_str().expect("utf-8 path"));
    args.extend(extra);
    let out = common::vsj(&args, Duration::from_secs(60));
    Run {
        ok: out.status.success(),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// `vsj rig-check --json`: the report, and the verdict of each rule by name.
fn check_json(sim: &Sim) -> (Run, Value, Vec<(String, String)>) {
    let run = rig_check(&sim.link, &["--json"]);
    let report: Value = serde_json::from_str(run.stdout.trim())
        .unwrap_or_else(|e| panic!("rig-check printed no JSON ({e}): {}\n{}", run.stdout, run.stderr));
    let verdicts = report["rules"]
        .as_array()
        .expect("rules")
        .iter()
        .map(|r| {
            (
                r["rule"].as_str().unwrap_or_default().to_owned(),
                r["verdict"].as_str().unwrap_or_default().to_owned(),
            )
        })
        .collect();
    (run, report, verdicts)
}

fn failed(verdicts: &[(String, String)]) -> Vec<&str> {
    verdicts
        .iter()
        .filter(|(_, v)| v == "fail")
        .map(|(r, _)| r.as_str())
        .collect()
}

const RULES: [&str; 11] = [
    "frames",
    "reserved-bits",
    "rate",
    "sequence",
    "disarmed-when-unanswered",
    "rx-error",
    "enable-refused-while-disarmed",
    "arm-handshake",
    "last-command-seq",
    "out-of-order-ignored",
    "watchdog",
];

#[test]
fn the_default_simulator_passes_every_rule() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigcheck-ok", &[]);
    let (run, report, verdicts) = check_json(&sim);
    let names: Vec<&str> = verdicts.iter().map(|(r, _)| r.as_str()).collect();
    assert_eq!(names, RULES);
    assert!(
        verdicts.iter().all(|(_, v)| v == "pass"),
        "not all pass: {}",
        serde_json::to_string_pretty(&report).unwrap_or_default()
    );
    assert!(run.ok, "exit status: {}", run.stderr);
    assert_eq!(report["passed"], true);
    assert_eq!(report["expected_rate_hz"], 1000.0);
    let rate = report["rules"][2]["detail"].as_str().unwrap_or_default();
    assert!(rate.contains("rig clock 1000.0 Hz"), "{rate}");
    assert_eq!(report["rules"][10]["section"], "§12");

    // The text report: one line per rule, verdict, name, section, detail; then a summary.
    let text = rig_check(&sim.link, &[]);
    assert!(text.ok, "{}\n{}", text.stdout, text.stderr);
    let lines: Vec<&str> = text.stdout.lines().collect();
    assert_eq!(lines.len(), RULES.len() + 1, "{}", text.stdout);
    for (line, rule) in lines.iter().zip(RULES) {
        let words: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(words.first(), Some(&"PASS"), "{line}");
        assert_eq!(words.get(1), Some(&rule), "{line}");
        assert!(line.contains('§'), "{line}");
    }
    assert!(
        lines[RULES.len()].contains("11 pass, 0 fail, 0 skip"),
        "{}",
        text.stdout
    );
}

#[test]
fn a_simulator_without_watchdog_fails_exactly_the_watchdog_rule() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigcheck-nowd", &["--no-watchdog"]);
    let (run, report, verdicts) = check_json(&sim);
    assert_eq!(
        failed(&verdicts),
        ["watchdog"],
        "{}",
        serde_json::to_string_pretty(&report).unwrap_or_default()
    );
    assert!(!run.ok, "a failed rule must give a nonzero exit status");
    assert!(
        run.stderr.contains("rules failed") && run.stderr.contains("watchdog"),
        "{}",
        run.stderr
    );
    assert_eq!(report["passed"], false);
    let detail = report["rules"][10]["detail"].as_str().unwrap_or_default();
    assert!(detail.starts_with("still armed"), "{detail}");
}

#[test]
fn a_simulator_that_applies_out_of_order_commands_fails_exactly_that_rule() {
    let _one = one_at_a_time();
    let sim = Sim::start("rigcheck-ooo", &["--accept-out-of-order"]);
    let (run, report, verdicts) = check_json(&sim);
    assert_eq!(
        failed(&verdicts),
        ["out-of-order-ignored"],
        "{}",
        serde_json::to_string_pretty(&report).unwrap_or_default()
    );
    assert!(!run.ok, "a failed rule must give a nonzero exit status");
    let detail = report["rules"][9]["detail"].as_str().unwrap_or_default();
    assert!(detail.contains("was applied"), "{detail}");
}

#[test]
fn a_missing_port_or_a_silent_one_is_a_clear_error_naming_it() {
    let missing = std::env::temp_dir().join(format!("vsj-test-no-such-port-{}", std::process::id()));
    let run = rig_check(&missing, &[]);
    assert!(!run.ok);
    assert!(run.stdout.is_empty(), "{}", run.stdout);
    assert!(
        run.stderr.contains("cannot open") && run.stderr.contains(&*missing.to_string_lossy()),
        "{}",
        run.stderr
    );

    // A pty nobody writes to: no frames within 2 s.
    let (master, slave) = serial2::SerialPort::pair().expect("pty pair");
    let path = std::fs::read_link(format!("/proc/self/fd/{}", slave.as_raw_fd())).expect("slave name");
    let run = rig_check(&path, &[]);
    drop((master, slave));
    assert!(!run.ok);
    assert!(
        run.stderr.contains("no sensor frame from") && run.stderr.contains(&*path.to_string_lossy()),
        "{}",
        run.stderr
    );
    assert!(run.stderr.contains("within 2 s"), "{}", run.stderr);
}
