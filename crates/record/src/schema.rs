//! What a recording says about each topic's fields: their units, and the JSON Schema
//! that lets Foxglove and PlotJuggler show them by name.
//!
//! The schema of a topic is built from the JSON of one of its samples (the same JSON
//! `vsj echo <topic> --json` prints), so it cannot drift from the types; each field's
//! unit comes from [`unit_of`], which knows vsj's naming rules (`theta_*` rad, `*_ns`
//! ns, ...) and the few fields that need saying.

use serde_json::{Map, Value, json};
use vsj_bus::Topic;
use vsj_bus::{
    CycleTiming, ExternalTorque, Health, IoStatus, JointSetpoint, MotorReference, ProcessEntry, ProcessTable,
    SensorSample, SetpointStatus, SimFault, SimTruth, StiffnessEstimate, SwapRequest, SwapStatus, TorqueCommand,
};

/// The unit of a field, by its name in a sample's JSON (the last component of a nested
/// path such as `wait.lead_ns`): an SI unit (`rad`, `rad/s`, `N m`, `N`, `N m/rad`,
/// `N m s/rad`, `Hz`) or a time unit (`ns`, `us`, `s`), `""` for counts, ids, codes,
/// flags and text. `None` for a number whose unit vsj does not know: a test keeps every
/// field of every topic out of that case.
#[must_use]
pub fn unit_of(topic: Topic, field: &str) -> Option<&'static str> {
    // Fields whose names do not say their units.
    let special = match (topic, field) {
        (
            Topic::Stiffness,
            "force_model" | "position_model" | "online" | "force_model_std" | "position_model_std" | "online_std",
        ) => Some("N m/rad"),
        (Topic::SetpointStatus, "feasible_min" | "feasible_max" | "active_stiffness") => Some("N m/rad"),
        (Topic::SetpointStatus, "active_theta_j") => Some("rad"),
        (Topic::Setpoint, "stiffness") => Some("N m/rad"),
        (Topic::Health, "cycles") => Some(""),
        (Topic::Stiffness, "online_state") => Some(""),
        _ => None,
    };
    if special.is_some() {
        return special;
    }
    let f = field;
    let unit = if f.ends_with("_ns") {
        "ns"
    } else if f.ends_with("_us") {
        "us"
    } else if f.ends_with("_hz") {
        "Hz"
    } else if f.starts_with("theta") {
        "rad"
    } else if f.starts_with("omega") {
        "rad/s"
    } else if f.starts_with("torque") || f.starts_with("tau") {
        "N m"
    } else if f.starts_with("force") {
        "N"
    } else if f == "stiffness" {
        "N m/rad"
    } else if f == "damping" {
        "N m s/rad"
    } else if is_dimensionless(f) {
        ""
    } else {
        return None;
    };
    Some(unit)
}

/// Counts, ids, codes, flags and text: no unit.
fn is_dimensionless(f: &str) -> bool {
    const NAMES: &[&str] = &[
        "seq",
        "id",
        "pid",
        "name",
        "state",
        "mode",
        "kind",
        "valid",
        "missed",
        "hold",
        "items",
        "cycles",
        "count",
        "launcher_pid",
        "controller_id",
        "active_controller_id",
        "setpoint_id",
        "request_id",
        "new_controller_id",
        "switched_at_seq",
        "new_pid",
        "old_pid",
        "stage",
        "message",
        "process",
        "text",
        "role",
        "restarts",
        "health",
        "exit_code",
        "signal",
        "outcome",
        "accepted",
        "reason",
        "hold_active",
        "port_state",
        "safety",
        "rig_flags",
        "io_flags",
        "motors_enabled",
        "watchdog_tripped",
        "caught_polling",
        "fallbacks",
        "timed_sleeps",
        "frames_ok",
        "crc_errors",
        "resyncs",
        "decode_errors",
        "deadline_misses",
        "seq_gaps",
        "rx_errors",
        "commands_rejected",
        "stale_frames",
        "late_answers",
        "rig_restarts",
        "status",
        "last_exit",
        "last_exit_kind",
    ];
    NAMES.contains(&f)
}

/// One sample of `topic` with every field present (a process table with one entry), to
/// build the schema from.
#[must_use]
pub fn example_sample(topic: Topic) -> Value {
    let v = match topic {
        Topic::Sensors => serde_json::to_value(SensorSample::default()),
        Topic::Torque => serde_json::to_value(TorqueCommand::default()),
        Topic::Reference => serde_json::to_value(MotorReference::default()),
        Topic::Setpoint => serde_json::to_value(JointSetpoint::default()),
        Topic::SetpointStatus => serde_json::to_value(SetpointStatus::default()),
        Topic::Stiffness => serde_json::to_value(StiffnessEstimate::default()),
        Topic::IoStatus => serde_json::to_value(IoStatus::default()),
        Topic::SimTruth => serde_json::to_value(SimTruth::default()),
        Topic::Health => serde_json::to_value(Health::default()),
        Topic::ExternalTorque => serde_json::to_value(ExternalTorque::default()),
        Topic::Processes => {
            let mut table = ProcessTable::default();
            table.push(ProcessEntry::default());
            serde_json::to_value(table)
        }
        Topic::CycleTiming => serde_json::to_value(CycleTiming::default()),
        Topic::SwapRequest => serde_json::to_value(SwapRequest::default()),
        Topic::SwapStatus => serde_json::to_value(SwapStatus::default()),
        Topic::SimFault => serde_json::to_value(SimFault::default()),
    };
    // The types serialize with derived or hand-written impls that cannot fail.
    v.unwrap_or(Value::Null)
}

/// The JSON Schema (draft 2020-12) of `topic`'s messages: every field by name, with
/// its type and, in `description`, its unit.
#[must_use]
pub fn json_schema(topic: Topic) -> Value {
    let mut schema = schema_of(topic, &example_sample(topic));
    if let Value::Object(m) = &mut schema {
        m.insert("$schema".into(), json!("https://json-schema.org/draft/2020-12/schema"));
        m.insert("title".into(), json!(schema_name(topic)));
        m.insert(
            "description".into(),
            json!(format!(
                "vsj topic {} (service {})",
                topic.as_str(),
                topic.service_name()
            )),
        );
    }
    schema
}

/// The schema's name: the topic's Rust type, as in `vsj::SensorSample`.
#[must_use]
pub fn schema_name(topic: Topic) -> String {
    let ty = match topic {
        Topic::Sensors => "SensorSample",
        Topic::Torque => "TorqueCommand",
        Topic::Reference => "MotorReference",
        Topic::Setpoint => "JointSetpoint",
        Topic::SetpointStatus => "SetpointStatus",
        Topic::Stiffness => "StiffnessEstimate",
        Topic::IoStatus => "IoStatus",
        Topic::SimTruth => "SimTruth",
        Topic::Health => "Health",
        Topic::ExternalTorque => "ExternalTorque",
        Topic::Processes => "ProcessTable",
        Topic::CycleTiming => "CycleTiming",
        Topic::SwapRequest => "SwapRequest",
        Topic::SwapStatus => "SwapStatus",
        Topic::SimFault => "SimFault",
    };
    format!("vsj::{ty}")
}

fn schema_of(topic: Topic, v: &Value) -> Value {
    match v {
        Value::Object(fields) => {
            let mut props = Map::new();
            for (name, value) in fields {
                let mut s = schema_of(topic, value);
                if let (Value::Object(m), Some(unit)) = (&mut s, unit_of(topic, name))
                    && !unit.is_empty()
                {
                    m.insert("description".into(), json!(format!("unit: {unit}")));
                }
                props.insert(name.clone(), s);
            }
            let required: Vec<Value> = fields.keys().map(|k| json!(k)).collect();
            json!({"type": "object", "properties": props, "required": required})
        }
        Value::Array(items) => match items.first() {
            Some(first) => json!({"type": "array", "items": schema_of(topic, first)}),
            None => json!({"type": "array"}),
        },
        Value::Number(n) if n.is_f64() => json!({"type": "number"}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::Null => json!({}),
    }
}

/// Every leaf field of a sample's JSON as a dotted path (`wait.lead_ns`,
/// `processes.0.name`), in order, with its value.
#[must_use]
pub fn flatten(v: &Value) -> Vec<(String, Value)> {
    let mut out = Vec::new();
    flatten_into(String::new(), v, &mut out);
    out
}

fn flatten_into(prefix: String, v: &Value, out: &mut Vec<(String, Value)>) {
    let join = |k: &str| {
        if prefix.is_empty() {
            k.to_owned()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        Value::Object(m) => {
            for (k, v) in m {
                flatten_into(join(k), v, out);
            }
        }
        Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                flatten_into(join(&i.to_string()), v, out);
            }
        }
        other => out.push((prefix, other.clone())),
    }
}

/// The unit of a flattened field path (its last named component).
#[must_use]
pub fn unit_of_path(topic: Topic, path: &str) -> Option<&'static str> {
    let last = path.rsplit('.').find(|c| c.parse::<usize>().is_err()).unwrap_or(path);
    unit_of(topic, last)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_of_every_topic_has_a_unit() {
        let mut missing = Vec::new();
        for topic in Topic::ALL {
            let sample = example_sample(topic);
            assert!(sample.is_object(), "{topic}: {sample}");
            for (path, _) in flatten(&sample) {
                if unit_of_path(topic, &path).is_none() {
                    missing.push(format!("{topic}.{path}"));
                }
            }
        }
        assert!(
            missing.is_empty(),
            "no unit for {missing:?} (add a naming rule or a special case in unit_of)"
        );
    }

    #[test]
    fn units_follow_the_naming_rules() {
        assert_eq!(unit_of(Topic::Sensors, "theta_a"), Some("rad"));
        assert_eq!(unit_of(Topic::Sensors, "omega_j"), Some("rad/s"));
        assert_eq!(unit_of(Topic::Sensors, "torque_b"), Some("N m"));
        assert_eq!(unit_of(Topic::Sensors, "force_a"), Some("N"));
        assert_eq!(unit_of(Topic::Sensors, "host_rx_ns"), Some("ns"));
        assert_eq!(unit_of(Topic::Sensors, "rig_time_us"), Some("us"));
        assert_eq!(unit_of(Topic::Stiffness, "online"), Some("N m/rad"));
        assert_eq!(unit_of(Topic::SimTruth, "damping"), Some("N m s/rad"));
        assert_eq!(unit_of(Topic::Sensors, "seq"), Some(""));
        assert_eq!(unit_of(Topic::Sensors, "mystery_value"), None);
        assert_eq!(unit_of_path(Topic::Processes, "processes.0.pid"), Some(""));
        assert_eq!(unit_of_path(Topic::Health, "wait.lead_ns"), Some("ns"));
    }

    #[test]
    fn the_schema_names_every_field_with_its_type_and_unit() {
        let s = json_schema(Topic::Sensors);
        assert_eq!(s["type"], "object");
        assert_eq!(s["title"], "vsj::SensorSample");
        assert_eq!(s["properties"]["theta_a"]["type"], "number");
        assert_eq!(s["properties"]["theta_a"]["description"], "unit: rad");
        assert_eq!(s["properties"]["seq"]["type"], "integer");
        let fields = s["properties"].as_object().map_or(0, Map::len);
        assert_eq!(fields, flatten(&example_sample(Topic::Sensors)).len());
        let p = json_schema(Topic::Processes);
        assert_eq!(p["properties"]["processes"]["type"], "array");
        assert!(p["properties"]["processes"]["items"]["properties"].is_object());
    }
}
