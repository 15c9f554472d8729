//! Shared by the end-to-end tests: run `vsj` commands and a whole `vsj up` stack in an
//! isolated instance, torn down by process group and pid on drop, pass or fail.
#![allow(dead_code)]

use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use vsj_bus::Instance;
use vsj_launch::{Signal, is_alive, send_signal};

pub mod timing;

pub const VSJ: &str = env!("CARGO_BIN_EXE_vsj");

pub fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config").join(name)
}

/// Whether `pid` is gone: no such process, or a zombie nobody has reaped yet (an
/// orphan whose reaper is slow).
pub fn gone(pid: u32) -> bool {
    if !is_alive(pid) {
        return true;
    }
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| s.rsplit(')').next().map(|rest| rest.trim_start().starts_with('Z')))
        .unwrap_or(true)
}

/// Whether process `pid` runs in `instance` (its environment says so), so that a pid
/// reused by an unrelated process is never killed.
pub fn runs_in(pid: u32, instance: &Instance) -> bool {
    let wanted = format!("VSJ_INSTANCE={instance}");
    std::fs::read(format!("/proc/{pid}/environ"))
        .map(|env| env.split(|&b| b == 0).any(|kv| kv == wanted.as_bytes()))
        .unwrap_or(false)
}

/// Polls `f` every 100 ms until it returns `Some`, for at most `timeout`.
pub fn wait_for<T>(timeout: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(t0.elapsed() < timeout, "timed out after {timeout:?} waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Runs `vsj <args>`, killing it if it takes longer than `timeout`.
pub fn vsj(args: &[&str], timeout: Duration) -> Output {
    let mut child = Command::new(VSJ)
        .args(args)
        .env("VSJ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn vsj");
    let pid = child.id();
    let t0 = Instant::now();
    while child.try_wait().expect("poll vsj").is_none() {
        if t0.elapsed() > timeout {
            let _ = send_signal(pid, Signal::Kill);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("vsj output")
}

/// A `vsj up` in its own process group, torn down on drop.
pub struct Stack {
    pub instance: Instance,
    pub up: Child,
    pub pgid: u32,
    /// Every child pid seen in a process table.
    pub children: Vec<u32>,
    pub log: PathBuf,
    pub work: PathBuf,
    /// Leave the instance's files on drop (another stack takes the instance over).
    pub keep_files: bool,
    /// One stack at a time per test binary (see [`STACKS`]); `None` for a second stack
    /// of the same test.
    _turn: Option<std::sync::MutexGuard<'static, ()>>,
}

/// The tests of one binary run in parallel threads, but a 2-core machine cannot run
/// several real-time stacks at once without them missing deadlines: each `Stack` holds
/// this lock for its lifetime, so stacks of one test binary run one after the other.
pub static STACKS: std::sync::Mutex<()> = std::sync::Mutex::new(());

thread_local! {
    /// Whether this thread already holds [`STACKS`] (a test with two stacks).
    static HOLDS_STACKS: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

impl Stack {
    pub fn start(tag: &str, launch: &Path) -> Stack {
        Stack::start_instance(Instance::unique(tag), launch)
    }

    /// `vsj up` on a given instance.
    pub fn start_instance(instance: Instance, launch: &Path) -> Stack {
        Stack::start_on_rig(instance, launch, &config("rig.toml"))
    }

    /// `vsj up` on a given instance with another rig file.
    pub fn start_on_rig(instance: Instance, launch: &Path, rig: &Path) -> Stack {
        let turn = if HOLDS_STACKS.with(std::cell::Cell::get) {
            None
        } else {
            let guard = STACKS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            HOLDS_STACKS.with(|h| h.set(true));
            Some(guard)
        };
        let work = std::env::temp_dir().join(format!("vsj-test-{instance}"));
        std::fs::create_dir_all(&work).expect("work dir");
        let log = work.join("vsj-up.log");
        let out = std::fs::File::create(&log).expect("log file");
        let up = Command::new(VSJ)
            .arg("up")
            .arg("--headless")
            .arg("--instance")
            .arg(instance.as_str())
            .arg("--launch")
            .arg(launch)
            .arg("--rig")
            .arg(rig)
            .env("VSJ_LOG", "info")
            .stdin(Stdio::null())
            .stdout(out.try_clone().expect("log file"))
            .stderr(out)
            .process_group(0)
            .spawn()
            .expect("spawn vsj up");
        let pgid = up.id();
        Stack {
            instance,
            up,
            pgid,
            children: Vec::new(),
            log,
            work,
            keep_files: false,
            _turn: turn,
        }
    }

    pub fn status(&mut self) -> Option<Value> {
        let out = vsj(
            &["status", "--json", "--instance", self.instance.as_str()],
            Duration::from_secs(20),
        );
        if !out.status.success() {
            return None;
        }
        let v: Value = serde_json::from_slice(&out.stdout).ok()?;
        for p in v["processes"].as_array().into_iter().flatten() {
            if let Some(pid) = p["pid"].as_u64().and_then(|p| u32::try_from(p).ok())
                && pid != 0
                && !self.children.contains(&pid)
            {
                self.children.push(pid);
            }
        }
        Some(v)
    }

    pub fn process<'a>(status: &'a Value, name: &str) -> Option<&'a Value> {
        status["processes"].as_array()?.iter().find(|p| p["name"] == name)
    }

    /// Waits until every named process is running (with the given restart count).
    pub fn wait_running(&mut self, names: &[(&str, u64)], timeout: Duration) -> Value {
        wait_for(timeout, &format!("{names:?} running"), || {
            let s = self.status()?;
            let ok = names.iter().all(|(n, restarts)| {
                Self::process(&s, n).is_some_and(|p| p["state"] == "running" && p["restarts"] == *restarts)
            });
            ok.then_some(s)
        })
    }

    /// Sends SIGINT to `vsj up` and waits for it to exit.
    pub fn interrupt(&mut self, timeout: Duration) -> ExitStatus {
        send_signal(self.up.id(), Signal::Int).expect("SIGINT to vsj up");
        let up = &mut self.up;
        wait_for(timeout, "vsj up to exit after SIGINT", || {
            up.try_wait().expect("poll vsj up")
        })
    }

    pub fn output(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        if self._turn.is_some() {
            HOLDS_STACKS.with(|h| h.set(false));
        }
        // The launcher's whole group, by pgid; then its children (own groups) by pid.
        let _ = Command::new("kill")
            .args(["-KILL", "--", &format!("-{}", self.pgid)])
            .stderr(Stdio::null())
            .status();
        let _ = self.up.wait();
        for &pid in &self.children {
            if !gone(pid) && runs_in(pid, &self.instance) {
                let _ = send_signal(pid, Signal::Kill);
            }
        }
        let t0 = Instant::now();
        while self.children.iter().any(|&p| !gone(p)) && t0.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(50));
        }
        if std::thread::panicking() {
            eprintln!("---- vsj up output ({}):\n{}", self.log.display(), self.output());
            let logs = self.instance.runtime_dir().join("logs");
            for entry in std::fs::read_dir(&logs).into_iter().flatten().flatten() {
                let tail = vsj_launch::log_tail(&entry.path(), 30).join("\n");
                eprintln!("---- {}:\n{tail}", entry.path().display());
            }
        }
        if self.keep_files {
            let _ = std::fs::remove_dir_all(&self.work);
            return;
        }
        let mut removed = vsj_bus::remove_instance_files(&self.instance);
        for _ in 0..20 {
            if removed.is_ok() {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
            removed = vsj_bus::remove_instance_files(&self.instance);
        }
        if let Err(e) = removed {
            eprintln!("cleanup of {}: {e}", self.instance);
        }
        let _ = std::fs::remove_dir_all(self.instance.runtime_dir());
        let _ = std::fs::remove_dir_all(&self.work);
    }
}

pub fn seq_of(status: &Value) -> Option<u64> {
    status["sensors"]["seq"].as_u64()
}

/// Waits until two status snapshots show `sensors.seq` increasing past `after`, with
/// vsj-io connected to the port; returns the last seq.
pub fn wait_data_flowing(stack: &mut Stack, after: u64, timeout: Duration) -> u64 {
    let mut first = None;
    wait_for(timeout, "sensors.seq increasing and io.port connected", || {
        let s = stack.status()?;
        let seq = seq_of(&s)?;
        if s["io"]["port"] != "connected" || seq <= after {
            return None;
        }
        match first {
            Some(f) if seq > f => Some(seq),
            _ => {
                first = Some(seq);
                None
            }
        }
    })
}

/// A launch file like the shipped one, with extra arguments for the simulator.
pub fn launch_with_sim_args(dir: &Path, extra: &[&str]) -> PathBuf {
    let text = std::fs::read_to_string(config("launch.toml")).expect("launch.toml");
    let marker = "args = [\"--rig\", \"{rig}\", \"--sim\", \"{launch_dir}/sim.toml\"]";
    assert!(text.contains(marker), "launch.toml layout changed");
    let extra: Vec<String> = extra.iter().map(|a| format!(", \"{a}\"")).collect();
    let replaced = text.replace(
        marker,
        &format!(
            "args = [\"--rig\", \"{{rig}}\", \"--sim\", \"{}/sim.toml\"{}]",
            config("").display(),
            extra.concat()
        ),
    );
    let replaced = replaced.replace("{launch_dir}", &config("").display().to_string());
    let path = dir.join("launch.toml");
    std::fs::write(&path, replaced).expect("write launch file");
    path
}

/// `text` with `key = <old>` in `[table]` replaced by `key = value` (comments dropped).
pub fn set_toml_key(text: &str, table: &str, key: &str, value: &str) -> String {
    let mut out = String::new();
    let mut in_table = false;
    let mut done = false;
    for line in text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            in_table = t.trim_end().trim_end_matches(|c: char| c != ']') == format!("[{table}]");
        }
        if in_table && !done && t.split('=').next().is_some_and(|k| k.trim() == key) {
            out.push_str(&format!("{key} = {value}\n"));
            done = true;
        } else {
            out.push_str(line);
            out.push('\n');
        }
    }
    assert!(done, "no {key} in [{table}]");
    out
}

/// The shipped launch file with the simulator in lockstep (`vsj-rig-sim --lockstep`):
/// rig time waits for the host, so a host stall slows the simulation instead of
/// leaving the motors on their last torque until the watchdog trips. For the tests that
/// judge what the controller, the inverter or an experiment does; the tests of the
/// rig boundary's timing (safety, io_faults, rig_clock) keep the free-running rig.
/// Written once per test binary under cargo's target tmp directory (cargo runs the
/// test binaries one after the other, and every one writes the same text).
pub fn lockstep_launch() -> PathBuf {
    static PATH: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    PATH.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("lockstep");
        std::fs::create_dir_all(&dir).expect("lockstep launch dir");
        launch_with_sim_args(&dir, &["--lockstep"])
    })
    .clone()
}
