//! From Python, with iceoryx2's Python package and python/vsj_types.py: a subscriber on a
//! live stack reads the same samples as `vsj echo`, at the rig's rate; and a Python
//! client that creates a vsj topic with other QoS before the stack gets a `vsj up`
//! error that names the topic, the QoS values and the client.
//!
//! Needs `python3 -m pip install -r python/requirements.txt` (scripts/test does it).

mod common;

use std::io::{BufRead as _, BufReader};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use common::{Stack, config, wait_data_flowing, wait_for};
use serde_json::Value;
use vsj_bus::Instance;
use vsj_launch::{Signal, send_signal};

fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("python/examples").join(name)
}

/// A Python process in its own process group, killed on drop; its stdout lines arrive
/// on `lines`.
struct Python {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Python {
    fn start(script: &Path, args: &[&str]) -> Python {
        let mut child = Command::new("python3")
            .arg(script)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .expect("python3 must be installed (scripts/test installs python/requirements.txt)");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Python { child, lines }
    }

    fn next_line(&self, timeout: Duration, what: &str) -> String {
        self.lines
            .recv_timeout(timeout)
            .unwrap_or_else(|e| panic!("no {what} from python within {timeout:?}: {e}"))
    }
}

impl Drop for Python {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = send_signal(self.child.id(), Signal::Kill);
        }
        let _ = self.child.wait();
    }
}

/// A child killed (by pid) on drop unless it has exited.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = send_signal(self.0.id(), Signal::Kill);
        }
        let _ = self.0.wait();
    }
}

/// The rig's frame rate from config/rig.toml (`frame_rate_hz = ...`), Hz.
fn rig_rate_hz() -> f64 {
    let text = std::fs::read_to_string(config("rig.toml")).expect("rig.toml");
    text.lines()
        .find_map(|l| {
            l.trim()
                .strip_prefix("frame_rate_hz")?
                .trim()
                .strip_prefix('=')?
                .split('#')
                .next()?
                .trim()
                .parse()
                .ok()
        })
        .expect("frame_rate_hz in rig.toml")
}

fn same_value(a: &Value, b: &Value) -> bool {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => match (x.as_u64(), y.as_u64()) {
            (Some(x), Some(y)) => x == y,
            _ => x.as_f64() == y.as_f64(),
        },
        _ => a == b,
    }
}

#[test]
fn python_subscriber_reads_what_vsj_echo_prints() {
    let mut stack = Stack::start("py-sub", &config("launch.toml"));
    wait_data_flowing(&mut stack, 0, Duration::from_secs(60));
    let instance = stack.instance.to_string();

    let count = 3000;
    let py = Python::start(
        &script("subscribe.py"),
        &[
            "--instance",
            &instance,
            "--topic",
            "sensors",
            "--count",
            &count.to_string(),
            "--timeout",
            "20",
        ],
    );
    // The Python subscriber exists once it printed a sample; then vsj echo reads a part
    // of the same stream.
    let mut py_lines = vec![py.next_line(Duration::from_secs(30), "first sample")];
    // To a file: 500 JSON lines are more than a pipe holds while nobody reads it.
    let echo_file = stack.work.join("echo.jsonl");
    let mut echo = Killed(
        Command::new(common::VSJ)
            .args(["echo", "sensors", "--json", "--count", "500", "--instance", &instance])
            .env("VSJ_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(&echo_file).expect("echo file"))
            .spawn()
            .expect("spawn vsj echo"),
    );
    let status = wait_for(Duration::from_secs(30), "vsj echo --count 500", || {
        echo.0.try_wait().expect("poll vsj echo")
    });
    assert!(status.success(), "vsj echo failed: {status}");
    let echo_out = std::fs::read_to_string(&echo_file).expect("echo output");
    for _ in 1..count {
        py_lines.push(py.next_line(Duration::from_secs(30), "samples"));
    }

    let parse = |line: &str| -> serde_json::Map<String, Value> {
        match serde_json::from_str(line) {
            Ok(Value::Object(map)) => map,
            other => panic!("not a JSON object: {line:?} ({other:?})"),
        }
    };
    let py_samples: Vec<_> = py_lines.iter().map(|l| parse(l)).collect();
    let by_seq: std::collections::HashMap<u64, &serde_json::Map<String, Value>> = py_samples
        .iter()
        .map(|s| (s["seq"].as_u64().expect("seq"), s))
        .collect();

    // The same seq has the same fields with the same values.
    let echoed: Vec<_> = echo_out.lines().map(parse).collect();
    assert_eq!(echoed.len(), 500, "vsj echo printed {} samples", echoed.len());
    let mut compared = 0;
    for e in &echoed {
        let seq = e["seq"].as_u64().expect("seq");
        let Some(p) = by_seq.get(&seq) else {
            panic!("seq {seq} printed by vsj echo was not read by the Python subscriber");
        };
        let mut e_keys: Vec<&String> = e.keys().collect();
        let mut p_keys: Vec<&String> = p.keys().collect();
        e_keys.sort();
        p_keys.sort();
        assert_eq!(e_keys, p_keys, "fields of seq {seq}: vsj echo vs Python");
        for (k, v) in e {
            assert!(
                same_value(v, &p[k]),
                "seq {seq} field {k}: vsj echo {v}, Python {}",
                p[k]
            );
        }
        compared += 1;
    }

    // Sequence numbers advance at the rig's rate: one per frame on the rig's clock, and
    // (almost) no frame missing for the subscriber.
    let seqs: Vec<u64> = py_samples.iter().map(|s| s["seq"].as_u64().expect("seq")).collect();
    assert!(seqs.windows(2).all(|w| w[1] > w[0]), "Python saw seq go backwards");
    let (first, last) = (&py_samples[0], &py_samples[py_samples.len() - 1]);
    let span = (seqs[seqs.len() - 1] - seqs[0]) as f64;
    let missing = span + 1.0 - seqs.len() as f64;
    let rig_s = (last["rig_time_us"].as_u64().expect("rig time") - first["rig_time_us"].as_u64().expect("rig time"))
        as f64
        * 1e-6;
    let host_s = (last["host_rx_ns"].as_u64().expect("host time") - first["host_rx_ns"].as_u64().expect("host time"))
        as f64
        * 1e-9;
    let rate = rig_rate_hz();
    println!(
        "compared {compared} samples with vsj echo; Python read {} samples over seq {}..{} ({missing} missing): \
         {:.1} Hz on the rig's clock, {:.1} Hz on the host's (rig file: {rate} Hz)",
        seqs.len(),
        seqs[0],
        seqs[seqs.len() - 1],
        span / rig_s,
        span / host_s
    );
    assert!(
        ((span / rig_s) / rate - 1.0).abs() < 1e-3,
        "seq advances at {} Hz of rig time, not {rate}",
        span / rig_s
    );
    assert!(
        missing <= span * 0.01,
        "the Python subscriber missed {missing} of {span} samples"
    );
}

#[test]
fn a_client_that_created_a_topic_with_other_qos_is_named_by_vsj_up() {
    let instance = Instance::unique("wrong-qos");
    // Declared first, dropped last: the instance's files are removed once the client is gone.
    let mut stack: Option<Stack> = None;
    let client = Python::start(
        &script("wrong_qos.py"),
        &["--instance", instance.as_str(), "--topic", "sensors"],
    );
    assert_eq!(client.next_line(Duration::from_secs(30), "'created'"), "created");

    let s = stack.insert(Stack::start_instance(instance.clone(), &config("launch.toml")));
    let status = wait_for(Duration::from_secs(60), "vsj up to give up", || {
        s.up.try_wait().expect("poll vsj up")
    });
    let out = s.output();
    assert!(!status.success(), "vsj up started on a topic with other QoS:\n{out}");
    let pid = client.child.id();
    for wanted in [
        "topic sensors".to_owned(),
        "vsj/sensors".to_owned(),
        "max_publishers 2 (vsj: 4)".to_owned(),
        "subscriber_max_buffer_size 2 (vsj: 1024)".to_owned(),
        format!("wrong-qos-client (pid {pid})"),
        "open()".to_owned(),
    ] {
        assert!(out.contains(&wanted), "vsj up's error does not say {wanted:?}:\n{out}");
    }
    assert!(
        !out.contains("different vsj versions"),
        "the types are the same, yet versions are blamed:\n{out}"
    );
    println!(
        "{}",
        out.lines()
            .filter(|l| l.contains("error"))
            .collect::<Vec<_>>()
            .join("\n")
    );
    drop(client);
}
