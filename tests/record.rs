//! End to end, issue 13: `vsj record` and `vsj up --record` on the real stack. The
//! recordings are read back by vsj-record's `Recording` and by the Python `mcap`
//! package (python/examples/read_recording.py), and compared with what `vsj status` and
//! `vsj echo` saw live.

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use vsj_bus::{AnySample, Bus, CycleTiming, Instance};
use vsj_launch::{Signal, send_signal};
use vsj_record::Recording;

mod common;
use common::timing::*;
use common::*;

/// `vsj record FILE` on an instance, in its own process group, killed on drop.
struct Recorder {
    child: Child,
    file: PathBuf,
    log: PathBuf,
}

impl Recorder {
    /// Starts it and waits until it has subscribed (it creates the file then).
    fn start(instance: &Instance, file: &Path) -> Recorder {
        let _ = std::fs::remove_file(file);
        let log = file.with_extension("log");
        let err = std::fs::File::create(&log).expect("recorder log");
        let child = Command::new(VSJ)
            .arg("record")
            .arg(file)
            .arg("--instance")
            .arg(instance.as_str())
            .arg("--rig")
            .arg(config("rig.toml"))
            .env("VSJ_INSTANCE", instance.as_str())
            .env("VSJ_LOG", "info")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(err)
            .process_group(0)
            .spawn()
            .expect("spawn vsj record");
        let mut rec = Recorder {
            child,
            file: file.to_path_buf(),
            log,
        };
        wait_for(Duration::from_secs(30), "the recorder's file", || {
            assert!(
                rec.child.try_wait().expect("poll recorder").is_none(),
                "vsj record exited: {}",
                rec.output()
            );
            file.exists().then_some(())
        });
        rec
    }

    fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGTERM, and waits for it to finish the file; returns its stderr.
    fn stop(&mut self) -> String {
        send_signal(self.child.id(), Signal::Term).expect("SIGTERM to vsj record");
        let child = &mut self.child;
        let status = wait_for(Duration::from_secs(30), "vsj record to exit after SIGTERM", || {
            child.try_wait().expect("poll recorder")
        });
        let out = self.output();
        assert!(status.success(), "vsj record: {status}: {out}");
        out
    }

    fn kill9(&mut self) {
        send_signal(self.child.id(), Signal::Kill).expect("SIGKILL to vsj record");
        let _ = self.child.wait();
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = send_signal(self.child.id(), Signal::Kill);
            let _ = self.child.wait();
        }
        if std::thread::panicking() {
            eprintln!("---- vsj record ({}):\n{}", self.file.display(), self.output());
        }
    }
}

/// What python/examples/read_recording.py says about `file`: its summary, and the
/// messages of the `dump` channels.
fn python_read(file: &Path, dump: &[&str]) -> (Value, Vec<Value>) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/examples/read_recording.py");
    let mut cmd = Command::new("python3");
    cmd.arg(&script).arg(file);
    for d in dump {
        cmd.arg("--dump").arg(d);
    }
    let out = cmd
        .output()
        .expect("python3 (the test needs python3 with the mcap package)");
    assert!(
        out.status.success(),
        "read_recording.py failed (pip install mcap, python/requirements.txt): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    let summary = lines.pop().expect("the summary line");
    (summary, lines)
}

fn setpoint(instance: &Instance, deg: f64, k: f64) {
    let out = vsj(
        &[
            "setpoint",
            "--theta-j",
            &format!("{deg}deg"),
            "--stiffness",
            &k.to_string(),
            "--instance",
            instance.as_str(),
        ],
        Duration::from_secs(20),
    );
    assert!(
        out.status.success(),
        "setpoint: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

const ALL: [(&str, u64); 5] = [("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)];

fn running_stack(tag: &str) -> Stack {
    let mut stack = Stack::start(tag, &config("launch.toml"));
    stack.wait_running(&ALL, Duration::from_secs(60));
    wait_data_flowing(&mut stack, 0, Duration::from_secs(30));
    stack
}

fn io_counter(status: &Value, key: &str) -> u64 {
    status["io"][key]
        .as_u64()
        .unwrap_or_else(|| panic!("io.{key} in {status}"))
}

fn sensors_of(rec: &Recording) -> Vec<vsj_bus::SensorSample> {
    rec.messages()
        .filter_map(|m| match m.sample() {
            Ok(AnySample::Sensors(s)) => Some(s),
            _ => None,
        })
        .collect()
}

#[test]
fn a_live_recording_reads_in_python_as_status_and_echo_saw_it() {
    let mut stack = running_stack("rec-live");
    let file = stack.work.join("live.mcap");
    let mut recorder = Recorder::start(&stack.instance, &file);
    std::thread::sleep(Duration::from_millis(500));
    // The window: from one `vsj status` to another; each reports the counters of one
    // io-status sample, which the recording holds too (io-status is recorded whole).
    let s1 = stack.status().expect("status");
    setpoint(&stack.instance, 20.0, 9.0);
    let echo = vsj(
        &[
            "echo",
            "sensors",
            "--json",
            "--count",
            "120",
            "--instance",
            stack.instance.as_str(),
        ],
        Duration::from_secs(30),
    );
    assert!(echo.status.success(), "echo: {}", String::from_utf8_lossy(&echo.stderr));
    std::thread::sleep(Duration::from_secs(4));
    let s2 = stack.status().expect("status");
    std::thread::sleep(Duration::from_millis(500));
    let summary_text = recorder.stop();

    let (summary, msgs) = python_read(&file, &["vsj/sensors", "vsj/io-status"]);
    assert_eq!(summary["complete"], true, "{summary}");
    assert_eq!(summary["stopped"], Value::Null, "{summary}");
    assert_eq!(summary["attachments"], serde_json::json!(["rig.toml"]));
    assert_eq!(summary["metadata"]["instance"], stack.instance.as_str());
    // Named fields with their units, as Foxglove and PlotJuggler show them.
    let fields = &summary["channels"]["vsj/sensors"]["fields"];
    for (name, unit) in [
        ("seq", ""),
        ("theta_j", "rad"),
        ("omega_a", "rad/s"),
        ("torque_a", "N m"),
        ("force_a", "N"),
        ("host_rx_ns", "ns"),
    ] {
        let d = fields[name]
            .as_str()
            .unwrap_or_else(|| panic!("field {name} in {fields}"));
        assert!(unit.is_empty() || d.contains(unit), "{name}: {d:?}");
    }
    assert!(summary["channels"]["vsj/torque"]["fields"]["torque_a"].is_string());
    let topic_is = |m: &Value, t: &str| m["topic"] == t;
    let sensors: Vec<&Value> = msgs
        .iter()
        .filter(|m| topic_is(m, "vsj/sensors"))
        .map(|m| &m["sample"])
        .collect();
    let statuses: Vec<&Value> = msgs
        .iter()
        .filter(|m| topic_is(m, "vsj/io-status"))
        .map(|m| &m["sample"])
        .collect();

    // The count: every sensor frame vsj-io read and decoded (`frames_ok`) is published
    // as one sample, the older frames of a read flagged stale; `cycles` counts the
    // frames answered. Over the window of the two status snapshots, the sensor samples
    // received by vsj-io within it are those counted by frames_ok between the two.
    let (f1, f2) = (io_counter(&s1, "frames_ok"), io_counter(&s2, "frames_ok"));
    let (c1, c2) = (io_counter(&s1, "cycles"), io_counter(&s2, "cycles"));
    let stamp_of = |frames: u64| {
        statuses
            .iter()
            .find(|s| s["frames_ok"] == frames)
            .and_then(|s| s["stamp_ns"].as_u64())
            .unwrap_or_else(|| panic!("no recorded io-status with frames_ok {frames} (status saw it)"))
    };
    let (t1, t2) = (stamp_of(f1), stamp_of(f2));
    let in_window = sensors
        .iter()
        .filter(|s| s["host_rx_ns"].as_u64().is_some_and(|t| t > t1 && t <= t2))
        .count() as u64;
    let frames = f2 - f1;
    let tolerance = (frames as f64 * 0.001).ceil() as u64;
    eprintln!(
        "window {:.2} s: {in_window} sensor samples recorded, vsj-io counted {frames} frames ({} cycles, {} \
         stale); recorder: {}",
        (t2 - t1) as f64 * 1e-9,
        c2 - c1,
        frames - (c2 - c1),
        summary_text.lines().last().unwrap_or_default()
    );
    assert!(frames > 3000, "a window of several seconds: {frames} frames");
    assert!(
        in_window.abs_diff(frames) <= tolerance,
        "{in_window} sensor samples recorded in the window, vsj-io counted {frames} frames (0.1 %: {tolerance})"
    );

    // The values: what `vsj echo sensors --json` printed live, for the same seq.
    let by_seq: BTreeMap<u64, &Value> = sensors
        .iter()
        .filter_map(|s| s["seq"].as_u64().map(|q| (q, *s)))
        .collect();
    let echoed: Vec<Value> = String::from_utf8_lossy(&echo.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("echo JSON"))
        .collect();
    assert_eq!(echoed.len(), 120);
    for e in &echoed {
        let seq = e["seq"].as_u64().expect("seq");
        let recorded = by_seq
            .get(&seq)
            .unwrap_or_else(|| panic!("seq {seq} echoed but not recorded"));
        assert_eq!(*recorded, e, "seq {seq}: recorded vs echoed");
    }
    // The joint moved to the setpoint while recording.
    let thetas: Vec<f64> = sensors.iter().filter_map(|s| s["theta_j"].as_f64()).collect();
    let (lo, hi) = thetas
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &t| (lo.min(t), hi.max(t)));
    assert!(hi - lo > 0.2, "the joint moved {:.3} rad", hi - lo);
    // Rust reads the same.
    let rec = Recording::open(&file).expect("open");
    assert!(rec.is_complete());
    assert_eq!(sensors_of(&rec).len(), sensors.len());
}

#[test]
fn a_recorder_killed_with_sigkill_leaves_a_file_readable_to_its_last_chunk() {
    let stack = running_stack("rec-kill9");
    let file = stack.work.join("killed.mcap");
    let mut recorder = Recorder::start(&stack.instance, &file);
    let t0 = Instant::now();
    // A few chunks (one a second), then killed in the middle of the next.
    std::thread::sleep(Duration::from_millis(3500));
    recorder.kill9();
    let recorded_for = t0.elapsed();
    let rec = Recording::open(&file).expect("open");
    assert!(!rec.is_complete(), "a killed recorder leaves no summary");
    let mut msgs = rec.messages();
    let sensors: Vec<vsj_bus::SensorSample> = msgs
        .by_ref()
        .filter_map(|m| match m.sample() {
            Ok(AnySample::Sensors(s)) => Some(s),
            _ => None,
        })
        .collect();
    eprintln!(
        "killed after {recorded_for:?}: {} sensor samples read back, reading stopped: {:?}",
        sensors.len(),
        msgs.stopped()
    );
    let (first, last) = (sensors.first().expect("samples"), sensors.last().expect("samples"));
    assert!(
        last.host_rx_ns - first.host_rx_ns >= 1_000_000_000,
        "at least the first second: {} ms of samples",
        (last.host_rx_ns - first.host_rx_ns) / 1_000_000
    );
    let gaps = sensors.windows(2).filter(|w| w[1].seq != w[0].seq + 1).count();
    assert_eq!(gaps, 0, "the samples read back are contiguous");
    assert_eq!(
        rec.metadata().get("instance").map(String::as_str),
        Some(stack.instance.as_str())
    );
    // Python reads the same messages.
    let (summary, _) = python_read(&file, &[]);
    assert_eq!(summary["complete"], false);
    assert_eq!(
        summary["channels"]["vsj/sensors"]["messages"].as_u64(),
        Some(sensors.len() as u64),
        "{summary}"
    );
}

// ---- Judging the loop's missed cycles against the same run's background (as
// tests/swap.rs's twenty-swaps test does).

#[test]
fn the_background_allowance_is_poisson() {
    assert_eq!(
        hold_events(&[1, 2, 3, 10, 40, 42]),
        vec![vec![1, 2, 3], vec![10], vec![40, 42]]
    );
    assert_eq!(allowed_events(0, 3000, 2600), 8);
    assert_eq!(poisson_quantile_995(0.0), 0);
}

#[test]
fn recording_costs_the_loop_no_missed_deadline() {
    let stack = running_stack("rec-cost");
    setpoint(&stack.instance, 15.0, 8.0);
    let bus = Bus::open(&stack.instance, "test-timing").expect("bus");
    let timing = bus.subscriber::<CycleTiming>().expect("timing");
    let mut timings: Vec<CycleTiming> = Vec::new();
    let pump_for = |timings: &mut Vec<CycleTiming>, d: Duration| {
        let t0 = Instant::now();
        loop {
            timing.drain(|t| timings.push(t)).expect("timing");
            if t0.elapsed() >= d {
                break;
            }
            let _ = bus.sleep(Duration::from_millis(10));
        }
    };
    pump_for(&mut timings, Duration::from_secs(2));
    timings.clear();
    let next_seq = |timings: &[CycleTiming]| timings.last().map_or(0, |t| t.seq + 1);
    // Windows with a recorder (its start, its recording, its finish) interleaved with
    // windows as long without: a shared host takes the CPUs away in bursts of seconds,
    // which hit both kinds alike.
    let mut with = Vec::new();
    let mut without = Vec::new();
    for k in 0..8 {
        let from = next_seq(&timings);
        let t0 = Instant::now();
        let file = stack.work.join(format!("cost-{k}.mcap"));
        let mut recorder = Recorder::start(&stack.instance, &file);
        pump_for(&mut timings, Duration::from_secs(2));
        recorder.stop();
        pump_for(&mut timings, Duration::ZERO);
        let mid = next_seq(&timings);
        with.push(from..mid);
        pump_for(&mut timings, t0.elapsed());
        without.push(mid..next_seq(&timings));
    }
    let events = hold_events(&held_cycles(&timings));
    // Per window: its cycles and hold events. A host burst of a few seconds lands in one
    // or two windows whatever they hold; the worst window of each kind is left out, so
    // one burst does not decide. A recorder that cost the loop would show in every window
    // with it.
    let per_window = |windows: &[std::ops::Range<u64>]| -> Vec<(usize, usize)> {
        let mut v: Vec<(usize, usize)> = windows
            .iter()
            .map(|w| {
                let cycles = timings.iter().filter(|t| w.contains(&t.seq)).count();
                let n = events.iter().filter(|e| w.contains(&e[0])).count();
                (n, cycles)
            })
            .collect();
        v.sort_unstable();
        v
    };
    // The same, pair by pair in time order (each window with the recorder beside the one
    // without that followed it).
    let rate_in = |w: &std::ops::Range<u64>| -> f64 {
        let cycles = timings.iter().filter(|t| w.contains(&t.seq)).count().max(1);
        events.iter().filter(|e| w.contains(&e[0])).count() as f64 / cycles as f64
    };
    let worse_with = with
        .iter()
        .zip(&without)
        .filter(|(w, wo)| rate_in(w) > rate_in(wo))
        .count();
    let (rec_w, quiet_w) = (per_window(&with), per_window(&without));
    let trimmed = |v: &[(usize, usize)]| -> (usize, usize) {
        v[..v.len() - 1]
            .iter()
            .fold((0, 0), |(n, c), &(wn, wc)| (n + wn, c + wc))
    };
    let ((rec_events, rec_cycles), (quiet_events, quiet_cycles)) = (trimmed(&rec_w), trimmed(&quiet_w));
    let allowed = allowed_events(quiet_events, quiet_cycles, rec_cycles);
    eprintln!(
        "hold events per window (events, cycles): recording {rec_w:?}, without {quiet_w:?}; without the worst \
         window of each: {rec_events} in {rec_cycles} cycles recording, {quiet_events} in {quiet_cycles} without, \
         allowed {allowed}"
    );
    assert!(
        rec_cycles > 10_000 && quiet_cycles > 10_000,
        "{rec_cycles} / {quiet_cycles}"
    );
    // A cost shows as more events than the background allows *and* in (nearly) every
    // pair: a host whose steal comes in bursts of seconds (CI: 2 s windows of 1300 to
    // 2400 cycles) can exceed a Poisson allowance on its own, but not side with the
    // recorder in 7 of 8 pairs (a sign test: 3.5 % by chance).
    eprintln!(
        "pairs in which the window with the recorder had more hold events: {worse_with} of {}",
        with.len()
    );
    assert!(
        rec_events <= allowed || worse_with < 7,
        "missed cycles while recording: {rec_events} events in {rec_cycles} cycles (without: {quiet_events} in \
         {quiet_cycles} cycles, allowed {allowed}), and more with the recorder in {worse_with} of {} pairs; per \
         window {rec_w:?} vs {quiet_w:?}",
        with.len()
    );
}

/// A `vsj up --record FILE` in its own process group, torn down on drop (the launcher's
/// group, its children and the recorder by pid).
struct UpWithRecorder {
    instance: Instance,
    up: Child,
    pids: Vec<u32>,
    work: PathBuf,
    _turn: std::sync::MutexGuard<'static, ()>,
}

impl Drop for UpWithRecorder {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.up.id())])
            .stderr(Stdio::null())
            .status();
        let _ = self.up.wait();
        for &pid in &self.pids {
            if !gone(pid) && runs_in(pid, &self.instance) {
                let _ = send_signal(pid, Signal::Kill);
            }
        }
        if std::thread::panicking() {
            eprintln!(
                "---- vsj up:\n{}",
                std::fs::read_to_string(self.work.join("up.log")).unwrap_or_default()
            );
            let log = vsj_launch::log_file(&self.instance, "record");
            eprintln!("---- {}:\n{}", log.display(), vsj_launch::log_tail(&log, 30).join("\n"));
        }
        let _ = vsj_bus::remove_instance_files(&self.instance);
        let _ = std::fs::remove_dir_all(self.instance.runtime_dir());
        let _ = std::fs::remove_dir_all(&self.work);
    }
}

#[test]
fn vsj_up_record_holds_the_whole_run_and_finishes_the_file_on_ctrl_c() {
    let turn = STACKS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let instance = Instance::unique("rec-up");
    let work = std::env::temp_dir().join(format!("vsj-test-{instance}"));
    std::fs::create_dir_all(&work).expect("work dir");
    let file = work.join("up.mcap");
    let log = std::fs::File::create(work.join("up.log")).expect("log");
    let up = Command::new(VSJ)
        .args(["up", "--headless", "--instance", instance.as_str(), "--launch"])
        .arg(config("launch.toml"))
        .arg("--rig")
        .arg(config("rig.toml"))
        .arg("--record")
        .arg(&file)
        .env("VSJ_LOG", "info")
        .stdin(Stdio::null())
        .stdout(log.try_clone().expect("log"))
        .stderr(log)
        .process_group(0)
        .spawn()
        .expect("spawn vsj up --record");
    let mut g = UpWithRecorder {
        instance: instance.clone(),
        up,
        pids: Vec::new(),
        work,
        _turn: turn,
    };
    let status = |g: &mut UpWithRecorder| -> Option<Value> {
        let out = vsj(
            &["status", "--json", "--instance", g.instance.as_str()],
            Duration::from_secs(20),
        );
        let v: Value = serde_json::from_slice(&out.stdout).ok()?;
        for p in v["processes"].as_array().into_iter().flatten() {
            if let Some(pid) = p["pid"].as_u64().and_then(|p| u32::try_from(p).ok())
                && pid != 0
                && !g.pids.contains(&pid)
            {
                g.pids.push(pid);
            }
        }
        for n in v["nodes"].as_array().into_iter().flatten() {
            if n["name"] == "vsj-record"
                && let Some(pid) = n["pid"].as_u64().and_then(|p| u32::try_from(p).ok())
                && !g.pids.contains(&pid)
            {
                g.pids.push(pid);
            }
        }
        Some(v)
    };
    wait_for(Duration::from_secs(60), "the stack running and data flowing", || {
        let s = status(&mut g)?;
        let running = ALL
            .iter()
            .all(|(n, _)| Stack::process(&s, n).is_some_and(|p| p["state"] == "running"));
        (running && s["io"]["port"] == "connected" && seq_of(&s).is_some_and(|q| q > 1000)).then_some(())
    });
    setpoint(&instance, -15.0, 8.0);
    std::thread::sleep(Duration::from_secs(2));
    send_signal(g.up.id(), Signal::Int).expect("SIGINT to vsj up");
    let up = &mut g.up;
    let exit = wait_for(Duration::from_secs(60), "vsj up to exit after SIGINT", || {
        up.try_wait().expect("poll vsj up")
    });
    assert!(exit.success(), "vsj up --record: {exit}");
    let rec = Recording::open(&file).expect("open");
    assert!(rec.is_complete(), "the recorder finished its file");
    let mut tables = Vec::new();
    let mut sensors = Vec::new();
    for m in rec.messages() {
        match m.sample() {
            Ok(AnySample::Processes(t)) => tables.push(t),
            Ok(AnySample::Sensors(s)) => sensors.push(s),
            _ => {}
        }
    }
    let states = |t: &vsj_bus::ProcessTable| -> Vec<&'static str> {
        t.processes()
            .iter()
            .map(|e| vsj_bus::ProcessState::name_of(e.state))
            .collect()
    };
    let (first, last) = (tables.first().expect("tables"), tables.last().expect("tables"));
    eprintln!(
        "{} process tables, first {:?}, last {:?}; {} sensor samples",
        tables.len(),
        states(first),
        states(last),
        sensors.len()
    );
    // From before the stack was up to after it stopped.
    assert!(
        states(first).iter().any(|s| *s != "running"),
        "the first table recorded is from the start: {:?}",
        states(first)
    );
    assert!(
        states(last).iter().all(|s| *s == "stopped"),
        "the last table recorded is the stopped stack: {:?}",
        states(last)
    );
    assert!(sensors.len() > 1000);
    let gaps = sensors.windows(2).filter(|w| w[1].seq != w[0].seq + 1).count();
    assert_eq!(gaps, 0, "every sensor sample of the run recorded");
}

#[test]
fn a_recording_survives_the_stack_restarting() {
    let mut first = running_stack("rec-restart");
    let instance = first.instance.clone();
    let file = first.work.join("restart.mcap");
    let mut recorder = Recorder::start(&instance, &file);
    std::thread::sleep(Duration::from_secs(2));
    let first_up = first.up.id();
    let exit = first.interrupt(Duration::from_secs(60));
    assert!(exit.success(), "first vsj up: {exit}");
    first.children.clear();
    first.keep_files = true;
    std::thread::sleep(Duration::from_secs(1));
    let mut second = Stack::start_instance(instance.clone(), &config("launch.toml"));
    second.wait_running(&ALL, Duration::from_secs(60));
    wait_data_flowing(&mut second, 0, Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(2));
    let second_up = second.up.id();
    let text = recorder.stop();
    let rec = Recording::open(&file).expect("open");
    assert!(rec.is_complete());
    let mut launchers = Vec::new();
    let mut runs: Vec<Vec<u64>> = Vec::new();
    for m in rec.messages() {
        match m.sample() {
            Ok(AnySample::Processes(t)) if !launchers.contains(&t.launcher_pid) => launchers.push(t.launcher_pid),
            Ok(AnySample::Sensors(s)) => match runs.last_mut() {
                Some(r) if r.last().is_some_and(|&l| s.seq > l) => r.push(s.seq),
                _ => runs.push(vec![s.seq]),
            },
            _ => {}
        }
    }
    let sizes: Vec<usize> = runs.iter().map(Vec::len).collect();
    eprintln!(
        "launchers {launchers:?} (first {first_up}, second {second_up}); sensor runs {sizes:?}; recorder: {}",
        text.lines().last().unwrap_or_default()
    );
    assert!(
        launchers.contains(&first_up) && launchers.contains(&second_up),
        "both runs' process tables recorded"
    );
    assert_eq!(sizes.len(), 2, "two runs of sensor samples: {sizes:?}");
    assert!(sizes.iter().all(|&n| n > 1000), "samples of both runs: {sizes:?}");
    drop(second);
    drop(first);
}
