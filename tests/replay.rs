//! End to end: `vsj replay` of a recording of a live stack whose joint moves (two
//! setpoints), into fresh instances.
//!
//! (a) `vsj echo sensors --json` on the replay prints the recorded samples: every field
//!     as recorded, the host stamp moved onto this host's clock; `vsj status` says it
//!     is a replay and of which file.
//! (b) `vsj dash` attached to the replay in tmux shows the recorded joint moving: the
//!     joint angle on the screen changes between captures and stays in the recorded range.
//! (c) vsj-io refuses an instance with a replay in it, and `vsj replay` refuses an
//!     instance with a live vsj-io.
//! (d) `--speed 2` replays the recording's span in half: the republished stamps span
//!     half the recorded span (a check of the replay's own message times, not a timed
//!     assert on the host).
//!
//! The recording is made with `vsj record --duration`.
//! Teardown, pass or fail: the stack by process group (`common::Stack`), replays, echo
//! and vsj-io by pid, the tmux server by its socket; each instance's files.

use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use vsj_bus::{Instance, Topic};
use vsj_launch::{Signal, send_signal};
use vsj_record::Recording;

mod common;
use common::*;

const LONG: Duration = Duration::from_secs(60);
const VSJ_IO: &str = env!("CARGO_BIN_EXE_vsj-io");

/// A child process, killed by pid on drop if still running.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = send_signal(self.0.id(), Signal::Kill);
        }
        let _ = self.0.wait();
    }
}

/// An instance whose files are removed on drop (after its processes were ended).
struct Scratch(Instance);

impl Drop for Scratch {
    fn drop(&mut self) {
        for _ in 0..30 {
            if vsj_bus::remove_instance_files(&self.0).is_ok() {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let _ = std::fs::remove_dir_all(self.0.runtime_dir());
    }
}

/// `vsj replay FILE --instance I <extra>` in the background, its stderr to a file.
fn start_replay(file: &Path, instance: &Instance, extra: &[&str], err: &Path) -> Proc {
    let child = Command::new(VSJ)
        .arg("replay")
        .arg(file)
        .args(["--instance", instance.as_str()])
        .args(extra)
        .env("VSJ_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(err).expect("stderr file"))
        .process_group(0)
        .spawn()
        .expect("spawn vsj replay");
    Proc(child)
}

fn status_json(instance: &Instance) -> Option<Value> {
    let out = vsj(&["status", "--json", "--instance", instance.as_str()], LONG);
    out.status.success().then(|| serde_json::from_slice(&out.stdout).ok())?
}

fn setpoint(instance: &Instance, deg: f64) -> Output {
    vsj(
        &[
            "setpoint",
            "--theta-j",
            &format!("{deg}deg"),
            "--stiffness",
            "7",
            "--instance",
            instance.as_str(),
        ],
        Duration::from_secs(20),
    )
}

fn text(o: &Output) -> String {
    format!(
        "exit {:?}\nstdout: {}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The recorded sensor samples as JSON (what `vsj echo --json` prints), in order.
fn recorded_sensors(file: &Path) -> Vec<Value> {
    let rec = Recording::open(file).expect("open recording");
    rec.messages()
        .filter(|m| m.topic == Topic::Sensors)
        .map(|m| m.value().expect("json"))
        .collect()
}

/// A tmux server on a socket of its own, killed on drop, with the dash's pid.
struct Tmux {
    socket: String,
    dash: Option<u32>,
}

impl Tmux {
    fn available() -> bool {
        Command::new("tmux")
            .arg("-V")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    }

    fn ok(&self, args: &[&str]) -> String {
        let out = Command::new("tmux")
            .args(["-L", &self.socket, "-f", "/dev/null"])
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("run tmux");
        assert!(
            out.status.success(),
            "tmux {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn capture(&self) -> String {
        self.ok(&["capture-pane", "-p", "-t", "dash:main"])
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let out = Command::new("tmux")
                .args(["-L", &self.socket, "capture-pane", "-p", "-t", "dash:main"])
                .output();
            if let Ok(o) = out {
                eprintln!("---- dash screen:\n{}", String::from_utf8_lossy(&o.stdout));
            }
        }
        let _ = Command::new("tmux")
            .args(["-L", &self.socket, "kill-server"])
            .stderr(Stdio::null())
            .status();
        if let Some(pid) = self.dash
            && !gone(pid)
        {
            let _ = send_signal(pid, Signal::Kill);
        }
    }
}

/// The number right after the first `key` on the screen.
fn number_after(screen: &str, key: &str) -> Option<f64> {
    let rest = screen[screen.find(key)? + key.len()..].trim_start();
    let end = rest
        .char_indices()
        .find(|&(i, c)| !(c.is_ascii_digit() || c == '.' || ((c == '+' || c == '-') && i == 0)))
        .map_or(rest.len(), |(i, _)| i);
    rest[..end].parse().ok()
}

#[test]
fn a_recording_replays_into_a_fresh_instance_and_never_beside_vsj_io() {
    let dir = std::env::temp_dir().join(format!("vsj-replay-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let file = dir.join("run.mcap");

    // A recording of a live stack while the joint moves.
    let mut stack = Stack::start("rec", &config("launch.toml"));
    stack.wait_running(&[("rig-sim", 0), ("io", 0), ("inverter", 0), ("pid", 0)], LONG);
    wait_data_flowing(&mut stack, 0, LONG);
    let recorder = Command::new(VSJ)
        .arg("record")
        .arg(&file)
        .args(["--duration", "7", "--instance", stack.instance.as_str()])
        .env("VSJ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn vsj record");
    let mut recorder = Proc(recorder);
    // It subscribes to every topic before it creates the file.
    wait_for(LONG, "vsj record to start", || file.exists().then_some(()));
    std::thread::sleep(Duration::from_millis(500));
    for deg in [20.0, -20.0] {
        wait_for(LONG, "the setpoint accepted", || {
            let out = setpoint(&stack.instance, deg);
            out.status.success().then_some(())
        });
        std::thread::sleep(Duration::from_millis(2500));
    }
    let done = wait_for(LONG, "vsj record to end", || {
        recorder.0.try_wait().expect("poll vsj record")
    });
    let mut record_err = String::new();
    let _ = std::io::Read::read_to_string(recorder.0.stderr.as_mut().expect("stderr"), &mut record_err);
    assert!(done.success(), "vsj record: {record_err}");
    drop(recorder);

    // (c) vsj replay refuses an instance with a live vsj-io.
    let out = vsj(
        &[
            "replay",
            file.to_str().expect("path"),
            "--instance",
            stack.instance.as_str(),
        ],
        LONG,
    );
    assert!(!out.status.success(), "a replay beside a live vsj-io: {}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("live vsj-io"),
        "{}",
        text(&out)
    );
    drop(stack);

    let sensors = recorded_sensors(&file);
    assert!(sensors.len() > 3000, "{} sensor samples recorded", sensors.len());
    let thetas: Vec<f64> = sensors
        .iter()
        .map(|s| s["theta_j"].as_f64().expect("theta_j").to_degrees())
        .collect();
    let (lo, hi) = thetas
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &t| (l.min(t), h.max(t)));
    assert!(hi - lo > 15.0, "the recorded joint moved: {lo:.2} to {hi:.2} deg");
    let stamp = |s: &Value| s["host_rx_ns"].as_u64().expect("host_rx_ns");
    let recorded_span_ns = stamp(sensors.last().expect("last")) - stamp(&sensors[0]);

    // A looping replay at the recorded rate.
    let inst = Scratch(Instance::unique("replay"));
    let err = dir.join("replay.err");
    let replay = start_replay(&file, &inst.0, &["--loop"], &err);
    let status = wait_for(LONG, "vsj status to show the replay with sensors", || {
        let s = status_json(&inst.0)?;
        (s["replay"].is_object() && s["sensors"]["seq"].is_u64()).then_some(s)
    });
    let abs = std::path::absolute(&file).expect("absolute").display().to_string();
    assert_eq!(status["replay"]["file"], abs.as_str(), "{status}");
    assert_eq!(status["replay"]["pid"], replay.0.id(), "{status}");
    assert!(status["processes"].is_null(), "no recorded process table: {status}");
    let out = vsj(&["status", "--instance", inst.0.as_str()], LONG);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains(&format!("replay      of {abs}")), "{stdout}");

    // (a) vsj echo shows the recorded samples.
    let out = vsj(
        &[
            "echo",
            "sensors",
            "--json",
            "--count",
            // `vsj` reads its output at the end: stay within a pipe's 64 KiB.
            "100",
            "--instance",
            inst.0.as_str(),
        ],
        LONG,
    );
    assert!(out.status.success(), "{}", text(&out));
    let echoed: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert_eq!(echoed.len(), 100);
    let mut previous: Option<(&Value, &Value)> = None;
    for e in &echoed {
        let r = sensors
            .iter()
            .find(|r| r["seq"] == e["seq"])
            .unwrap_or_else(|| panic!("seq {} was not recorded", e["seq"]));
        let (mut e2, mut r2) = (e.clone(), r.clone());
        let (te, tr) = (stamp(e), stamp(r));
        e2["host_rx_ns"] = Value::Null;
        r2["host_rx_ns"] = Value::Null;
        assert_eq!(e2, r2, "every field but the host stamp as recorded");
        assert!(te > tr, "the stamp is later than recorded");
        // Within a pass the stamps keep their recorded spacing (a message republished
        // after a later one of another topic may be a few ms off).
        if let Some((pe, pr)) = previous
            && e["seq"].as_u64() > pe["seq"].as_u64()
        {
            let de = i128::from(te) - i128::from(stamp(pe));
            let dr = i128::from(tr) - i128::from(stamp(pr));
            assert!(
                (de - dr).abs() < 50_000_000,
                "spacing {de} ns replayed, {dr} ns recorded"
            );
        }
        previous = Some((e, r));
    }

    // (b) vsj dash attached to the replay shows the recorded joint moving.
    if Tmux::available() {
        let mut tmux = Tmux {
            socket: format!("vsj-{}", inst.0),
            dash: None,
        };
        let cmd = format!(
            "env LANG=C.UTF-8 '{VSJ}' dash --instance {} 2>/dev/null; echo \"vsj dash exited $?\"; exec sh",
            inst.0
        );
        tmux.ok(&[
            "new-session",
            "-d",
            "-s",
            "dash",
            "-n",
            "main",
            "-x",
            "120",
            "-y",
            "36",
            &cmd,
        ]);
        let shell: u32 = tmux
            .ok(&["display-message", "-p", "-t", "dash:main", "#{pane_pid}"])
            .trim()
            .parse()
            .expect("pane pid");
        tmux.dash = Some(wait_for(Duration::from_secs(10), "the dash process", || {
            let children = std::fs::read_to_string(format!("/proc/{shell}/task/{shell}/children")).ok()?;
            children.split_whitespace().find_map(|p| p.parse::<u32>().ok())
        }));
        let screen = wait_for(LONG, "the dash to show the replay, live", || {
            let s = tmux.capture();
            (s.contains("REPLAY") && s.contains("LIVE") && s.contains("replay of")).then_some(s)
        });
        assert!(screen.contains("recorded data, no rig"), "{screen}");
        let mut seen: Vec<f64> = Vec::new();
        let t0 = Instant::now();
        while t0.elapsed() < LONG {
            if let Some(theta) = number_after(&tmux.capture(), "Joint ") {
                assert!(
                    theta >= lo - 0.5 && theta <= hi + 0.5,
                    "joint {theta} deg on the screen, recorded {lo:.2} to {hi:.2} deg"
                );
                if !seen.iter().any(|s| (s - theta).abs() < 1e-9) {
                    seen.push(theta);
                }
                let spread = seen.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                    - seen.iter().copied().fold(f64::INFINITY, f64::min);
                if seen.len() >= 3 && spread > 5.0 {
                    break;
                }
            }
            std::thread::sleep(Duration::from_millis(250));
        }
        let spread =
            seen.iter().copied().fold(f64::NEG_INFINITY, f64::max) - seen.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            seen.len() >= 3 && spread > 5.0,
            "the joint angle on the screen moved: {seen:?}"
        );
    } else {
        eprintln!("SKIPPED the dash part: tmux is not installed (CI installs it: apt-get install tmux)");
    }

    // (c) vsj-io refuses an instance with a replay in it.
    let io = Command::new(VSJ_IO)
        .args(["--instance", inst.0.as_str(), "--port", "sim", "--rig"])
        .arg(config("rig.toml"))
        .env("VSJ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn vsj-io");
    let mut io = Proc(io);
    let status = wait_for(LONG, "vsj-io to refuse", || io.0.try_wait().expect("poll vsj-io"));
    let mut stderr = String::new();
    std::io::Read::read_to_string(io.0.stderr.as_mut().expect("stderr"), &mut stderr).expect("read");
    assert!(!status.success(), "vsj-io beside a replay: {stderr}");
    assert!(stderr.contains(&format!("replay of {abs}")), "{stderr}");
    drop(io);

    send_signal(replay.0.id(), Signal::Int).expect("SIGINT to the replay");
    let mut replay = replay;
    let exit = wait_for(LONG, "the replay to stop on SIGINT", || {
        replay.0.try_wait().expect("poll replay")
    });
    let replay_err = std::fs::read_to_string(&err).unwrap_or_default();
    assert!(exit.success(), "{replay_err}");
    assert!(replay_err.contains("replaying"), "progress on stderr: {replay_err}");
    assert!(
        replay_err.contains(&vsj_bus::iceoryx2_config_path(&inst.0).display().to_string()),
        "the iceoryx2 config for iox2 and Python: {replay_err}"
    );
    drop(replay);
    drop(inst);

    // (d) --speed 2: the republished stamps span half the recording.
    let inst = Scratch(Instance::unique("replay-x2"));
    let echo_out = dir.join("echo-x2.jsonl");
    let echo = Command::new(VSJ)
        .args(["echo", "sensors", "--json", "--instance", inst.0.as_str(), "--count"])
        .arg(sensors.len().to_string())
        .env("VSJ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&echo_out).expect("echo file"))
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn vsj echo");
    let mut echo = Proc(echo);
    wait_for(LONG, "vsj echo subscribed", || {
        let nodes = vsj_bus::live_nodes_named(&inst.0, "vsj-echo").ok()?;
        (!nodes.is_empty()).then_some(())
    });
    std::thread::sleep(Duration::from_millis(300));
    let out = vsj(
        &[
            "replay",
            file.to_str().expect("path"),
            "--speed",
            "2",
            "--json",
            "--instance",
            inst.0.as_str(),
        ],
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", text(&out));
    let summary: Value = serde_json::from_slice(&out.stdout).expect("replay --json");
    let rec_span = summary["recording_span_s"].as_f64().expect("span");
    let rep_span = summary["replay_span_s"].as_f64().expect("span");
    assert!(
        (rep_span / rec_span - 0.5).abs() < 0.02,
        "replayed over {rep_span} s, recorded {rec_span} s: {summary}"
    );
    // It cannot finish before its schedule (it may finish later on a busy host).
    assert!(
        summary["wall_s"].as_f64().expect("wall") >= 0.95 * rep_span,
        "{summary}"
    );
    // Echo ends once it has every sample; if it missed some, it is ended here.
    let t0 = Instant::now();
    while echo.0.try_wait().ok().flatten().is_none() && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(echo);
    let echoed: Vec<Value> = std::fs::read_to_string(&echo_out)
        .expect("echo output")
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert!(
        echoed.len() as f64 > 0.9 * sensors.len() as f64,
        "{} of {} samples echoed",
        echoed.len(),
        sensors.len()
    );
    let first = echoed.first().expect("echoed");
    let last = echoed.last().expect("echoed");
    let replay_span_ns = stamp(last) - stamp(first);
    let (s0, s1) = (first["seq"].as_u64().expect("seq"), last["seq"].as_u64().expect("seq"));
    let i0 = sensors.iter().position(|r| r["seq"] == s0).expect("first recorded");
    let i1 = sensors.iter().position(|r| r["seq"] == s1).expect("last recorded");
    let same_span_recorded = stamp(&sensors[i1]) - stamp(&sensors[i0]);
    let ratio = replay_span_ns as f64 / same_span_recorded as f64;
    assert!(
        (ratio - 0.5).abs() < 0.05,
        "x2: the samples' stamps span {replay_span_ns} ns for {same_span_recorded} ns recorded ({ratio:.3}); \
         recording {recorded_span_ns} ns"
    );
    drop(inst);
    let _ = std::fs::remove_dir_all(&dir);
}
