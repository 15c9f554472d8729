//! `vsj echo <topic>`: print a topic's samples as they arrive, like `ros2 topic echo`.

use std::fmt::Write as _;
use std::io::Write as _;
use std::time::Duration;

use clap::Args;
use serde_json::Value;
use vsj_bus::{AnySample, Bus, Instance, Topic, WaitOutcome};

use crate::args::Output;

#[derive(Debug, Args)]
pub struct EchoArgs {
    /// The topic (`vsj echo --help` lists them; an unknown name is answered with the
    /// list): sensors, torque, reference, setpoint, setpoint-status, stiffness, io-status,
    /// sim-truth, health, external-torque, processes, cycle-timing, swap-request or
    /// swap-status.
    topic: String,
    /// Stop after this many samples (default: until Ctrl-C).
    #[arg(long, value_name = "N")]
    count: Option<u64>,
}

pub fn echo(instance: &Instance, args: &EchoArgs, out: Output) -> anyhow::Result<()> {
    let topic: Topic = args.topic.parse().map_err(|_| {
        anyhow::anyhow!(
            "unknown topic {:?}; valid topics: {}",
            args.topic,
            Topic::ALL.map(Topic::as_str).join(", ")
        )
    })?;
    if args.count == Some(0) {
        return Ok(());
    }
    let bus = Bus::open(instance, "vsj-echo")?;
    let subscriber = bus.subscribe_any(topic)?;
    let waiter = subscriber.waiter()?;
    let mut printed = 0u64;
    let mut stdout = std::io::stdout().lock();
    loop {
        // Drain even without a wake-up: state topics hand late subscribers the last
        // sample without notifying, and health is published without notification.
        let mut write_error = None;
        let mut done = false;
        subscriber.drain(|sample| {
            if done || write_error.is_some() {
                return;
            }
            let line = format_sample(&sample, out.json);
            if let Err(e) = writeln!(stdout, "{line}").and_then(|()| stdout.flush()) {
                write_error = Some(e);
                return;
            }
            printed += 1;
            done = args.count.is_some_and(|n| printed >= n);
        })?;
        if let Some(e) = write_error {
            // The reader went away (`vsj echo sensors | head`): that is the end.
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                return Ok(());
            }
            return Err(e.into());
        }
        if done {
            return Ok(());
        }
        if waiter.wait(Duration::from_millis(50))? == WaitOutcome::Interrupted {
            return Ok(());
        }
    }
}

/// One sample as a line: a JSON object of its fields, or `key=value` pairs.
fn format_sample(sample: &AnySample, json: bool) -> String {
    let value = sample_value(sample);
    if json {
        return value.to_string();
    }
    let mut line = String::new();
    flatten("", &value, &mut line);
    line
}

/// The sample's fields (without the topic tag), with NUL-padded name bytes as strings.
fn sample_value(sample: &AnySample) -> Value {
    let mut value = serde_json::to_value(sample).unwrap_or(Value::Null);
    let mut inner = value.get_mut("sample").map(Value::take).unwrap_or(Value::Null);
    names_as_strings(&mut inner);
    inner
}

/// `name: [118, 115, 106, 0, ...]` (a byte array) becomes `name: "vsj"`.
fn names_as_strings(value: &mut Value) {
    match value {
        Value::Object(map) => {
            for (key, v) in map.iter_mut() {
                if key == "name"
                    && let Value::Array(items) = v
                    && let Some(bytes) = items
                        .iter()
                        .map(|b| b.as_u64().and_then(|b| u8::try_from(b).ok()))
                        .collect::<Option<Vec<u8>>>()
                {
                    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                    *v = Value::String(String::from_utf8_lossy(&bytes[..end]).into_owned());
                } else {
                    names_as_strings(v);
                }
            }
        }
        Value::Array(items) => items.iter_mut().for_each(names_as_strings),
        _ => {}
    }
}

/// Appends `key=value` pairs: nested objects as `a.b=`, arrays of objects as `a[0].b=`,
/// arrays of plain values as `a=[1,2]`.
fn flatten(prefix: &str, value: &Value, out: &mut String) {
    let mut push = |k: &str, v: &str| {
        if !out.is_empty() {
            out.push(' ');
        }
        let _ = write!(out, "{k}={v}");
    };
    match value {
        Value::Object(map) => {
            for (k, v) in map {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&key, v, out);
            }
        }
        Value::Array(items) if items.iter().any(|v| v.is_object() || v.is_array()) => {
            for (i, v) in items.iter().enumerate() {
                flatten(&format!("{prefix}[{i}]"), v, out);
            }
        }
        Value::String(s) => push(prefix, s),
        other => push(prefix, &other.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsj_bus::{Health, ProcessEntry, ProcessTable, SensorSample};

    #[test]
    fn sensor_sample_lines() {
        let s = AnySample::Sensors(SensorSample {
            seq: 7,
            theta_j: 0.5,
            ..SensorSample::default()
        });
        let text = format_sample(&s, false);
        assert!(text.starts_with("seq=7 "), "{text}");
        assert!(text.contains(" theta_j=0.5"), "{text}");
        let json: Value = serde_json::from_str(&format_sample(&s, true)).unwrap();
        assert_eq!(json["seq"], 7);
    }

    #[test]
    fn names_print_as_strings() {
        let h = AnySample::Health(Health::new("vsj-io", vsj_bus::HealthState::Running));
        assert!(format_sample(&h, false).starts_with("name=vsj-io pid="));
        let json: Value = serde_json::from_str(&format_sample(&h, true)).unwrap();
        assert_eq!(json["name"], "vsj-io");

        let mut table = ProcessTable::default();
        let mut e = ProcessEntry::default();
        e.set_name("rig-sim");
        table.push(e);
        let text = format_sample(&AnySample::Processes(table), false);
        assert!(text.contains("processes[0].name=rig-sim"), "{text}");
        assert!(!text.contains("processes[1]"), "{text}");
    }
}
