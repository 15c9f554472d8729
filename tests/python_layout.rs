//! python/vsj_types.py against the Rust types: every mirror's size, alignment, iceoryx2
//! type name, field names (in order) and offsets, and every topic's service name,
//! payload and QoS. A field added, removed, moved or resized on one side fails here.
//!
//! Field lists on the Rust side are checked exhaustively at compile time (a struct
//! pattern without `..`), and compared with the names serde gives the fields, so a
//! field added in Rust must be added here and in Python too.

use core::mem::{align_of, offset_of, size_of, size_of_val};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::Value;
use vsj_bus::{
    CycleTiming, ExternalTorque, Health, IoStatus, JointSetpoint, Message, MotorReference, ProcessEntry, ProcessTable,
    SensorSample, SetpointStatus, SimFault, SimTruth, StiffnessEstimate, SwapRequest, SwapStatus, Topic, TorqueCommand,
    WaitReport,
};

struct RustLayout {
    name: &'static str,
    rust_path: &'static str,
    size: usize,
    align: usize,
    /// (name, offset, size)
    fields: Vec<(&'static str, usize, usize)>,
    /// The serde field names of `T::default()` (empty for types that serialize as
    /// something else than an object).
    serde_names: Vec<String>,
}

macro_rules! rust_layout {
    ($ty:ident { $($field:ident),* $(,)? }) => {{
        let value = <$ty>::default();
        // Exhaustive: a field added in Rust and not listed here does not compile.
        let $ty { $($field: _),* } = value;
        let serde_names = match serde_json::to_value(value).expect("serialize") {
            Value::Object(map) => map.keys().cloned().collect(),
            _ => Vec::new(),
        };
        RustLayout {
            name: stringify!($ty),
            rust_path: core::any::type_name::<$ty>(),
            size: size_of::<$ty>(),
            align: align_of::<$ty>(),
            fields: vec![$((stringify!($field), offset_of!($ty, $field), size_of_val(&value.$field))),*],
            serde_names,
        }
    }};
}

fn rust_layouts() -> Vec<RustLayout> {
    vec![
        rust_layout!(SensorSample {
            seq,
            rig_time_us,
            host_rx_ns,
            theta_a,
            theta_b,
            omega_a,
            omega_b,
            force_a,
            force_b,
            theta_j,
            omega_j,
            torque_a,
            torque_b,
            controller_id,
            rig_flags,
            io_flags,
        }),
        rust_layout!(TorqueCommand {
            seq,
            controller_id,
            torque_a,
            torque_b,
            sent_ns,
        }),
        rust_layout!(MotorReference {
            seq,
            stamp_ns,
            setpoint_id,
            theta_a_ref,
            theta_b_ref,
            omega_a_ref,
            omega_b_ref,
            tau_ff_a,
            tau_ff_b,
        }),
        rust_layout!(CycleTiming {
            seq,
            rx_ns,
            published_ns,
            command_ns,
            encoded_ns,
            tx_ns,
            missed,
            hold,
            reserved,
        }),
        rust_layout!(JointSetpoint {
            id,
            theta_j,
            stiffness,
            tau_e,
            stamp_ns,
        }),
        rust_layout!(SetpointStatus {
            setpoint_id,
            stamp_ns,
            feasible_min,
            feasible_max,
            active_theta_j,
            active_stiffness,
            reason,
            accepted,
            reserved,
        }),
        rust_layout!(StiffnessEstimate {
            seq,
            stamp_ns,
            theta_j,
            force_model,
            position_model,
            online,
            force_model_std,
            position_model_std,
            online_std,
            valid,
            online_state,
            reserved,
        }),
        rust_layout!(SimTruth {
            seq,
            rig_time_us,
            sent_ns,
            theta_j,
            omega_j,
            stiffness,
            damping,
            theta_a,
            theta_b,
            omega_a,
            omega_b,
            torque_a,
            torque_b,
            tau_e,
            motors_enabled,
            watchdog_tripped,
            reserved,
        }),
        rust_layout!(ExternalTorque { stamp_ns, tau_e }),
        rust_layout!(SimFault {
            id,
            kind,
            reserved,
            duration_us,
        }),
        rust_layout!(IoStatus {
            stamp_ns,
            frames_ok,
            crc_errors,
            resyncs,
            decode_errors,
            deadline_misses,
            cycles,
            active_controller_id,
            latency_p50_ns,
            latency_p99_ns,
            rate_hz,
            hold_active,
            port_state,
            safety,
            reserved,
            seq_gaps,
            rx_errors,
            commands_rejected,
            stale_frames,
            late_answers,
            rig_restarts,
            last_frame_ns,
            rig_flags,
            reserved2,
            expected_rate_hz,
        }),
        rust_layout!(WaitReport {
            mode,
            reserved,
            items,
            caught_polling,
            fallbacks,
            spin_ns,
            timed_sleeps,
            lateness_ns,
            lead_ns,
            jitter_ns,
        }),
        rust_layout!(Health {
            name,
            pid,
            state,
            reserved,
            cycles,
            stamp_ns,
            controller_id,
            wait,
        }),
        rust_layout!(ProcessEntry {
            name,
            pid,
            restarts,
            last_exit,
            state,
            role,
            last_exit_kind,
            health,
            started_ns,
        }),
        rust_layout!(ProcessTable {
            stamp_ns,
            launcher_pid,
            count,
            entries,
        }),
        rust_layout!(SwapRequest {
            id,
            stamp_ns,
            process,
            mode,
            text_len,
            text,
        }),
        rust_layout!(SwapStatus {
            request_id,
            stamp_ns,
            new_controller_id,
            switched_at_seq,
            new_pid,
            old_pid,
            stage,
            message_len,
            message,
        }),
    ]
}

/// Fields whose serde name differs from the field, or that serde leaves out (besides
/// `reserved*`): the types with a hand-written JSON form.
const SERDE_EXCEPTIONS: &[(&str, &[&str], &[&str])] = &[
    // (type, fields serde leaves out, serde names that are no field)
    ("ProcessTable", &["count", "entries"], &["processes"]),
    ("SwapRequest", &["stamp_ns", "text_len"], &[]),
    ("SwapStatus", &["stamp_ns", "message_len"], &[]),
];

/// The `#[type_name("...")]` of every struct in crates/bus/src/types, by struct name.
fn declared_type_names() -> BTreeMap<String, String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("crates/bus/src/types");
    let mut names = BTreeMap::new();
    for entry in std::fs::read_dir(&dir).expect("types dir").flatten() {
        let text = std::fs::read_to_string(entry.path()).expect("types source");
        let mut pending: Option<String> = None;
        for line in text.lines().map(str::trim) {
            if let Some(rest) = line.strip_prefix("#[type_name(\"") {
                pending = rest.split('"').next().map(str::to_owned);
            } else if let Some(rest) = line.strip_prefix("pub struct ") {
                let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                if let Some(type_name) = pending.take() {
                    names.insert(name, type_name);
                }
            }
        }
    }
    names
}

fn python_layout() -> Value {
    let module = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/vsj_types.py");
    let out = Command::new("python3")
        .arg(&module)
        .arg("--layout-json")
        .output()
        .expect("python3 must be installed (scripts/test installs python/requirements.txt)");
    assert!(
        out.status.success(),
        "python3 {} --layout-json failed: {}",
        module.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("layout JSON")
}

#[test]
fn python_types_match_rust_layouts() {
    let py = python_layout();
    let py_types = py["types"].as_object().expect("types");
    let declared = declared_type_names();
    let layouts = rust_layouts();
    let mut problems = Vec::new();

    for r in &layouts {
        let Some(p) = py_types.get(r.name) else {
            problems.push(format!("{}: no mirror in python/vsj_types.py", r.name));
            continue;
        };
        // The iceoryx2 type name: the #[type_name] attribute, else the Rust path.
        let type_name = declared.get(r.name).map_or(r.rust_path, String::as_str);
        if p["type_name"] != type_name {
            problems.push(format!(
                "{}: type_name {} in Python, {type_name} in Rust",
                r.name, p["type_name"]
            ));
        }
        if p["size"] != r.size || p["align"] != r.align {
            problems.push(format!(
                "{}: size/align {}/{} in Python, {}/{} in Rust",
                r.name, p["size"], p["align"], r.size, r.align
            ));
        }
        let py_fields: Vec<(String, u64, u64)> = p["fields"]
            .as_array()
            .expect("fields")
            .iter()
            .map(|f| {
                (
                    f["name"].as_str().unwrap_or_default().to_owned(),
                    f["offset"].as_u64().unwrap_or(u64::MAX),
                    f["size"].as_u64().unwrap_or(u64::MAX),
                )
            })
            .collect();
        let mut rust_fields: Vec<(String, u64, u64)> = r
            .fields
            .iter()
            .map(|&(n, o, s)| (n.to_owned(), o as u64, s as u64))
            .collect();
        // Declaration order is offset order in a #[repr(C)] struct.
        rust_fields.sort_by_key(|f| f.1);
        if py_fields != rust_fields {
            problems.push(format!(
                "{}: fields (name, offset, size) differ\n  Python: {py_fields:?}\n  Rust:   {rust_fields:?}",
                r.name
            ));
        }

        // Serde's names: every field, except reserved ones and the known exceptions.
        let (skipped, extra) = SERDE_EXCEPTIONS
            .iter()
            .find(|(t, ..)| *t == r.name)
            .map_or((&[][..], &[][..]), |(_, s, e)| (*s, *e));
        let expected: Vec<&str> = r
            .fields
            .iter()
            .map(|f| f.0)
            .filter(|n| !n.starts_with("reserved") && !skipped.contains(n))
            .chain(extra.iter().copied())
            .collect();
        let mut expected_sorted = expected.clone();
        expected_sorted.sort_unstable();
        let mut serde_sorted: Vec<&str> = r.serde_names.iter().map(String::as_str).collect();
        serde_sorted.sort_unstable();
        if serde_sorted != expected_sorted {
            problems.push(format!(
                "{}: serde fields {serde_sorted:?}, expected {expected_sorted:?} (a field added in Rust must be \
                 added to python/vsj_types.py and to this test)",
                r.name
            ));
        }
    }
    if py_types.len() != layouts.len() {
        let known: Vec<&str> = layouts.iter().map(|l| l.name).collect();
        let unknown: Vec<&String> = py_types.keys().filter(|k| !known.contains(&k.as_str())).collect();
        problems.push(format!("Python mirrors with no Rust type here: {unknown:?}"));
    }
    assert!(
        problems.is_empty(),
        "python/vsj_types.py drifted:\n{}",
        problems.join("\n")
    );
}

fn topic_payload(topic: Topic) -> &'static str {
    macro_rules! payloads {
        ($($ty:ident),*) => {{
            $(if <$ty as Message>::TOPIC == topic { return stringify!($ty); })*
            panic!("topic {topic} has no payload type in this test");
        }};
    }
    payloads!(
        SensorSample,
        TorqueCommand,
        MotorReference,
        JointSetpoint,
        SetpointStatus,
        StiffnessEstimate,
        IoStatus,
        SimTruth,
        Health,
        ExternalTorque,
        ProcessTable,
        CycleTiming,
        SwapRequest,
        SwapStatus,
        SimFault
    )
}

#[test]
fn python_topics_match_rust_topics() {
    let py = python_layout();
    let topics = py["topics"].as_object().expect("topics");
    let py_order: Vec<&str> = topics.keys().map(String::as_str).collect();
    let rust_order: Vec<&str> = Topic::ALL.iter().map(|t| t.as_str()).collect();
    // serde_json's map keeps insertion order only with preserve_order; compare as sets
    // and check each topic.
    let mut a = py_order.clone();
    a.sort_unstable();
    let mut b = rust_order.clone();
    b.sort_unstable();
    assert_eq!(a, b, "topics in Python vs Rust");
    let mut problems = Vec::new();
    for t in Topic::ALL {
        let p = &topics[t.as_str()];
        if p["service_name"] != t.service_name() {
            problems.push(format!(
                "{t}: service name {} vs {}",
                p["service_name"],
                t.service_name()
            ));
        }
        if p["payload"] != topic_payload(t) {
            problems.push(format!("{t}: payload {} vs {}", p["payload"], topic_payload(t)));
        }
        let q = t.qos();
        // Exhaustive: a QoS setting added in Rust and not compared here does not compile.
        let vsj_bus::Qos {
            max_publishers: _,
            max_subscribers: _,
            max_nodes: _,
            subscriber_max_buffer_size: _,
            subscriber_max_borrowed_samples: _,
            history_size: _,
            enable_safe_overflow: _,
            max_listeners: _,
            max_notifiers: _,
        } = q;
        let rust_qos: [(&str, Value); 9] = [
            ("max_publishers", q.max_publishers.into()),
            ("max_subscribers", q.max_subscribers.into()),
            ("max_nodes", q.max_nodes.into()),
            ("subscriber_max_buffer_size", q.subscriber_max_buffer_size.into()),
            (
                "subscriber_max_borrowed_samples",
                q.subscriber_max_borrowed_samples.into(),
            ),
            ("history_size", q.history_size.into()),
            ("enable_safe_overflow", q.enable_safe_overflow.into()),
            ("max_listeners", q.max_listeners.into()),
            ("max_notifiers", q.max_notifiers.into()),
        ];
        let py_qos = p["qos"].as_object().expect("qos");
        if py_qos.len() != rust_qos.len() {
            problems.push(format!(
                "{t}: Python QoS has {} keys, Rust {}",
                py_qos.len(),
                rust_qos.len()
            ));
        }
        for (k, v) in rust_qos {
            if py_qos.get(k) != Some(&v) {
                problems.push(format!("{t}: QoS {k} {:?} in Python, {v} in Rust", py_qos.get(k)));
            }
        }
    }
    assert!(
        problems.is_empty(),
        "python/vsj_types.py topics drifted:\n{}",
        problems.join("\n")
    );
}
