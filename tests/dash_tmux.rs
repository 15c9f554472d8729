//! End to end: `vsj-dash` attached to a real stack (`vsj up --headless`), inside a
//! detached tmux session of its own (`tmux -L <unique socket>`), read back with
//! `capture-pane`.
//!
//! The screen must show what `vsj status --json` reports (seq and frame counters that
//! move, the process names and pids, the joint angle within a tolerance), survive a
//! resize to 80x24, fall back to ASCII without a UTF-8 locale, and on `q` leave with
//! the terminal restored (alternate screen off, cursor shown) and the pane alive (the
//! dash runs under a shell).
//!
//! Teardown, pass or fail: the stack by process group and pid (`common::Stack`), the
//! dash by pid, the tmux server by its socket. Skipped, with a message, only when tmux
//! is not installed (CI installs it: `scripts/test`).

use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use vsj_bus::Instance;
use vsj_launch::{Signal, send_signal};

mod common;
use common::*;

const DASH: &str = env!("CARGO_BIN_EXE_vsj-dash");
const LONG: Duration = Duration::from_secs(60);

/// A tmux server on a socket of its own, killed (by socket) on drop, with the pids of
/// the dashboards started in it, killed by pid if still alive.
struct Tmux {
    socket: String,
    /// The socket file, removed after the server is killed.
    socket_path: Option<String>,
    instance: Instance,
    dashes: Vec<u32>,
}

impl Tmux {
    /// `None` if tmux is not installed.
    fn new(instance: &Instance) -> Option<Tmux> {
        let ok = Command::new("tmux")
            .arg("-V")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        ok.then(|| Tmux {
            socket: format!("vsj-{instance}"),
            socket_path: None,
            instance: instance.clone(),
            dashes: Vec::new(),
        })
    }

    fn run(&self, args: &[&str]) -> Output {
        Command::new("tmux")
            .arg("-L")
            .arg(&self.socket)
            .arg("-f")
            .arg("/dev/null")
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run tmux")
    }

    fn ok(&self, args: &[&str]) -> String {
        let out = self.run(args);
        assert!(
            out.status.success(),
            "tmux {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Starts the dash in window `name` (a new session for the first), under a shell
    /// that reports its exit status and stays, with `env` prepended.
    fn start_dash(&mut self, name: &str, env: &str, args: &str, size: (u16, u16)) {
        let inst = self.instance.as_str();
        let cmd = format!(
            "env {env} VSJ_INSTANCE={inst} '{DASH}' --instance {inst} {args} 2>>'{err}'; \
             echo \"vsj-dash exited $?\"; exec sh",
            err = std::env::temp_dir().join(format!("vsj-dash-{inst}.err")).display()
        );
        let (w, h) = (size.0.to_string(), size.1.to_string());
        if self.dashes.is_empty() {
            self.ok(&["new-session", "-d", "-s", "dash", "-n", name, "-x", &w, "-y", &h, &cmd]);
            self.socket_path = Some(self.display("dash", "#{socket_path}"));
        } else {
            self.ok(&["new-window", "-d", "-t", "dash", "-n", name, &cmd]);
        }
        // The pane runs the shell; the dash is its child.
        let target = format!("dash:{name}");
        let shell: u32 = self.display(&target, "#{pane_pid}").parse().expect("pane pid");
        let dash = wait_for(Duration::from_secs(10), "the dash process", || {
            let children = std::fs::read_to_string(format!("/proc/{shell}/task/{shell}/children")).ok()?;
            children.split_whitespace().find_map(|p| p.parse::<u32>().ok())
        });
        self.dashes.push(dash);
    }

    fn capture(&self, target: &str) -> String {
        self.ok(&["capture-pane", "-p", "-t", target])
    }

    fn display(&self, target: &str, format: &str) -> String {
        self.ok(&["display-message", "-p", "-t", target, format])
            .trim()
            .to_owned()
    }

    /// Waits until the pane shows `what`; returns the screen.
    fn wait_screen(&self, target: &str, what: &str, timeout: Duration) -> String {
        let t0 = Instant::now();
        loop {
            let screen = self.capture(target);
            if screen.contains(what) {
                return screen;
            }
            assert!(
                t0.elapsed() < timeout,
                "timed out after {timeout:?} waiting for {what:?} on the screen:\n{screen}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        if std::thread::panicking() {
            for name in ["main", "ascii"] {
                let out = self.run(&["capture-pane", "-p", "-t", &format!("dash:{name}")]);
                eprintln!("---- tmux window {name}:\n{}", String::from_utf8_lossy(&out.stdout));
            }
            let err = std::env::temp_dir().join(format!("vsj-dash-{}.err", self.instance));
            eprintln!(
                "---- vsj-dash stderr:\n{}",
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        let _ = self.run(&["kill-server"]);
        if let Some(path) = &self.socket_path {
            let _ = std::fs::remove_file(path);
        }
        for &pid in &self.dashes {
            if !gone(pid) && runs_in(pid, &self.instance) {
                let _ = send_signal(pid, Signal::Kill);
            }
        }
        let _ = std::fs::remove_file(std::env::temp_dir().join(format!("vsj-dash-{}.err", self.instance)));
    }
}

/// The number right after the first `key` on the screen (`"seq "` -> 12345).
fn number_after(screen: &str, key: &str) -> Option<f64> {
    let rest = &screen[screen.find(key)? + key.len()..];
    let rest = rest.trim_start();
    let end = rest
        .char_indices()
        .find(|&(i, c)| !(c.is_ascii_digit() || c == '.' || ((c == '+' || c == '-') && i == 0)))
        .map_or(rest.len(), |(i, _)| i);
    rest[..end].parse().ok()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Checks the screen against two status snapshots taken around its capture.
fn matches_status(screen: &str, before: &Value, after: &Value) -> Result<(), String> {
    let seq = number_after(screen, "seq ").ok_or("no seq on the screen")?;
    let (s0, s1) = (f(&before["sensors"]["seq"]), f(&after["sensors"]["seq"]));
    // The dash draws at 30 Hz; it may show a sample from a little before `before`.
    if !(seq >= s0 - 1000.0 && seq <= s1) {
        return Err(format!("seq {seq} on the screen, status said {s0}..{s1}"));
    }
    let frames = number_after(screen, "frames ").ok_or("no frame counter on the screen")?;
    let (f0, f1) = (f(&before["io"]["frames_ok"]), f(&after["io"]["frames_ok"]));
    if !(frames >= f0 - 2000.0 && frames <= f1) {
        return Err(format!("frames {frames} on the screen, status said {f0}..{f1}"));
    }
    let theta = number_after(screen, "Joint ").ok_or("no joint angle on the screen")?;
    let (t0, t1) = (
        f(&before["sensors"]["theta_j"]).to_degrees(),
        f(&after["sensors"]["theta_j"]).to_degrees(),
    );
    let tol = 5.0;
    if !(theta >= t0.min(t1) - tol && theta <= t0.max(t1) + tol) {
        return Err(format!(
            "joint {theta} deg on the screen, status said {t0:.2} and {t1:.2} deg"
        ));
    }
    for p in after["processes"].as_array().into_iter().flatten() {
        let name = p["name"].as_str().unwrap_or_default();
        if !screen.contains(name) {
            return Err(format!("process {name} is not on the screen"));
        }
        let pid = p["pid"].as_u64().unwrap_or(0);
        if pid != 0 && !screen.contains(&pid.to_string()) {
            return Err(format!("pid {pid} of {name} is not on the screen"));
        }
    }
    Ok(())
}

#[test]
fn dash_shows_the_live_stack_resizes_and_restores_the_terminal() {
    let Some(probe) = Tmux::new(&Instance::unique("probe")) else {
        eprintln!("SKIPPED dash_shows_the_live_stack...: tmux is not installed (CI installs it: apt-get install tmux)");
        return;
    };
    drop(probe);
    let mut stack = Stack::start("dash", &config("launch.toml"));
    let status = stack.wait_running(&[("rig-sim", 0), ("io", 0)], LONG);
    let names: Vec<String> = status["processes"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| p["name"].as_str().map(str::to_owned))
        .collect();
    wait_for(LONG, "every process running", || {
        let s = stack.status()?;
        let running = names
            .iter()
            .all(|n| Stack::process(&s, n).is_some_and(|p| p["state"] == "running"));
        running.then_some(())
    });
    wait_data_flowing(&mut stack, 0, LONG);

    let mut tmux = Tmux::new(&stack.instance).expect("tmux");
    tmux.start_dash("main", "LANG=C.UTF-8", "", (100, 30));
    let main = "dash:main";
    tmux.wait_screen(main, "LIVE", LONG);
    assert_eq!(
        tmux.display(main, "#{alternate_on}"),
        "1",
        "the dash uses the alternate screen"
    );

    // The screen shows what `vsj status` reports.
    let mut last = String::new();
    let mut matched = None;
    for _ in 0..20 {
        let before = stack.status().expect("status");
        let screen = tmux.capture(main);
        let after = stack.status().expect("status");
        match matches_status(&screen, &before, &after) {
            Ok(()) => {
                matched = Some(screen);
                break;
            }
            Err(e) => last = format!("{e}:\n{screen}"),
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let screen = matched.unwrap_or_else(|| panic!("the screen never matched vsj status: {last}"));
    assert!(
        screen.contains('│') || screen.contains('─'),
        "a UTF-8 locale gets box lines:\n{screen}"
    );
    for name in &names {
        assert!(screen.contains(name.as_str()), "{name} missing:\n{screen}");
    }
    // The counters move.
    let seq0 = number_after(&screen, "seq ").expect("seq");
    let frames0 = number_after(&screen, "frames ").expect("frames");
    wait_for(LONG, "seq and frames to move on the screen", || {
        let s = tmux.capture(main);
        let moved = number_after(&s, "seq ")? > seq0 && number_after(&s, "frames ")? > frames0;
        moved.then_some(())
    });

    // Resize to 80x24: it follows and still shows the essentials.
    tmux.ok(&["resize-window", "-t", main, "-x", "80", "-y", "24"]);
    let screen = wait_for(LONG, "an 80x24 screen", || {
        let s = tmux.capture(main);
        let lines: Vec<&str> = s.lines().collect();
        let fits = lines.len() == 24 && lines.iter().all(|l| l.chars().count() <= 80);
        // The right border of the top panels sits in column 80 once redrawn.
        (fits && lines.get(1).is_some_and(|l| l.chars().count() == 80) && s.contains("q quit")).then_some(s)
    });
    for what in [
        "LIVE",
        "Joint",
        "Stiffness",
        "Motors",
        "frames",
        "Processes",
        "Events",
        "q quit  p pause",
    ] {
        assert!(screen.contains(what), "{what} missing at 80x24:\n{screen}");
    }
    let seq1 = number_after(&screen, "seq ").expect("seq at 80x24");
    wait_for(LONG, "seq to move at 80x24", || {
        (number_after(&tmux.capture(main), "seq ")? > seq1).then_some(())
    });

    // --control: `s` swaps the controller through the launcher, and the event log
    // shows the launcher's answer.
    let pid_of = |s: &Value| Stack::process(s, "pid").and_then(|p| p["pid"].as_u64());
    let before = pid_of(&stack.status().expect("status")).expect("pid's pid");
    tmux.start_dash("ctl", "LANG=C.UTF-8", "--control", (100, 30));
    tmux.wait_screen("dash:ctl", "LIVE", LONG);
    tmux.ok(&["send-keys", "-t", "dash:ctl", "s"]);
    // (The event line is cut at the panel's width: `swap: pid: controller ... active from cycle ...`.)
    let screen = tmux.wait_screen("dash:ctl", "swap: pid: controller", LONG);
    assert!(!screen.contains("swap failed"), "{screen}");
    let s = stack.status().expect("status");
    assert_ne!(pid_of(&s), Some(before), "a new controller process runs");
    assert_eq!(Stack::process(&s, "pid").expect("pid")["health"], "active");
    tmux.ok(&["send-keys", "-t", "dash:ctl", "q"]);
    tmux.wait_screen("dash:ctl", "vsj-dash exited 0", LONG);

    // Without a UTF-8 locale: plain ASCII.
    tmux.start_dash("ascii", "LANG=C LC_ALL=C", "", (100, 30));
    let ascii = tmux.wait_screen("dash:ascii", "LIVE", LONG);
    assert!(ascii.is_ascii(), "non-ASCII without a UTF-8 locale:\n{ascii}");
    assert!(ascii.contains("+-"), "ASCII borders:\n{ascii}");
    tmux.ok(&["send-keys", "-t", "dash:ascii", "q"]);
    tmux.wait_screen("dash:ascii", "vsj-dash exited 0", LONG);

    // q: the dash exits 0, the terminal is restored, the pane (its shell) lives on.
    tmux.ok(&["send-keys", "-t", main, "q"]);
    let screen = tmux.wait_screen(main, "vsj-dash exited 0", LONG);
    assert_eq!(
        tmux.display(main, "#{alternate_on}"),
        "0",
        "alternate screen left:\n{screen}"
    );
    assert_eq!(tmux.display(main, "#{cursor_flag}"), "1", "cursor shown");
    assert_eq!(tmux.display(main, "#{pane_dead}"), "0", "the pane is alive");
    assert!(
        !screen.contains("Processes"),
        "the dashboard is gone from the screen:\n{screen}"
    );
    let dash = tmux.dashes[0];
    wait_for(LONG, "the dash process to be gone", || gone(dash).then_some(()));
}
