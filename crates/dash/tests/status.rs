//! `vsj status` rendered from synthetic samples (`StatusSnapshot::from_samples`), text
//! and JSON: live values marked stale once the link is gone, the rig's status bits by
//! name, every safety state by name (and what the ones that need the operator say), the
//! rate check, the link counters, and the seq with the rig restart count.

use serde_json::Value;
use vsj_bus::{Instance, IoStatus, PortState, SafetyState, SensorSample};
use vsj_dash::status::{Node, Samples, StatusSnapshot};
use vsj_wire::StatusFlags;

const MS: u64 = 1_000_000;
/// The monotonic clock at the snapshot, ns.
const NOW: u64 = 50_000 * MS;

fn instance() -> Instance {
    Instance::new("status-render").expect("instance name")
}

fn nodes() -> Vec<Node> {
    vec![Node {
        name: "vsj-io".to_owned(),
        pid: Some(4242),
    }]
}

/// A sensor sample that arrived `age_ms` before [`NOW`].
fn sensor(age_ms: u64) -> SensorSample {
    SensorSample {
        seq: 4_294_971_553,
        rig_time_us: 4_258_000,
        host_rx_ns: NOW - age_ms * MS,
        theta_j: 0.1,
        rig_flags: (StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED).bits(),
        io_flags: SensorSample::MOTORS_ENABLED,
        ..SensorSample::default()
    }
}

/// vsj-io's status with its last frame `age_ms` before [`NOW`].
fn io(age_ms: u64) -> IoStatus {
    IoStatus {
        stamp_ns: NOW - 20 * MS,
        frames_ok: 4000,
        cycles: 4000,
        rate_hz: 1000.0,
        expected_rate_hz: 1000.0,
        latency_p50_ns: 42_000,
        latency_p99_ns: 99_000,
        port_state: PortState::Connected.code(),
        safety: SafetyState::Normal.code(),
        last_frame_ns: NOW - age_ms * MS,
        rig_flags: (StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED).bits(),
        rig_restarts: 1,
        seq_gaps: 3,
        rx_errors: 2,
        commands_rejected: 5,
        stale_frames: 483,
        late_answers: 7,
        ..IoStatus::default()
    }
}

fn snapshot(sensors: Option<SensorSample>, io: Option<IoStatus>) -> StatusSnapshot {
    let samples = Samples {
        sensors,
        io,
        ..Samples::default()
    };
    StatusSnapshot::from_samples(&instance(), nodes(), samples, NOW)
}

fn json(s: &StatusSnapshot) -> Value {
    serde_json::to_value(s).expect("status serializes")
}

fn line<'a>(text: &'a str, start: &str) -> &'a str {
    text.lines()
        .find(|l| l.starts_with(start))
        .unwrap_or_else(|| panic!("no line starting {start:?} in:\n{text}"))
}

#[test]
fn a_live_link_shows_current_values_with_names_and_counters() {
    let s = snapshot(Some(sensor(1)), Some(io(30)));
    let text = s.text();
    assert!(!text.contains("stale:"), "{text}");
    assert_eq!(
        line(&text, "sensors"),
        "sensors     seq 4294971553 (rig restarts 1)   rig time 4.258 s"
    );
    assert_eq!(
        line(&text, "io "),
        "io          port connected   safety normal   hold no   active controller 0"
    );
    assert_eq!(line(&text, "  rate"), "  rate      1000.0 Hz (expected 1000.0 Hz)");
    assert!(line(&text, "  latency").contains("p50 42.0 us   p99 99.0 us"), "{text}");
    assert_eq!(line(&text, "  rig "), "  rig       MOTOR_A_ENABLED|MOTOR_B_ENABLED");
    assert_eq!(line(&text, "  io "), "  io        MOTORS_ENABLED");
    assert_eq!(
        line(&text, "  link"),
        "  link      3 seq gaps, 2 rx errors, 5 rejected commands, 483 stale frames, 7 late answers, 1 rig restarts"
    );
    assert!(!text.contains("0x"), "bits by name, not hex:\n{text}");

    let v = json(&s);
    assert_eq!(v["stale"], false);
    assert_eq!(v["stale_reason"], Value::Null);
    assert!((v["last_frame_age_s"].as_f64().unwrap_or(f64::NAN) - 0.001).abs() < 1e-9);
    assert_eq!(v["sensors"]["seq"], 4_294_971_553_u64);
    assert_eq!(v["sensors"]["rig_restarts"], 1);
    assert_eq!(v["sensors"]["rig_flags"], 3, "the raw bits stay beside the names");
    assert_eq!(
        v["sensors"]["rig_flag_names"],
        serde_json::json!(["MOTOR_A_ENABLED", "MOTOR_B_ENABLED"])
    );
    assert_eq!(v["io"]["safety"], "normal");
    assert_eq!(v["io"]["awaits_arm"], false);
    assert_eq!(v["io"]["rate_mismatch"], false);
    for (key, n) in [
        ("seq_gaps", 3),
        ("rx_errors", 2),
        ("commands_rejected", 5),
        ("stale_frames", 483),
        ("late_answers", 7),
        ("rig_restarts", 1),
    ] {
        assert_eq!(v["io"][key], n, "{key}");
    }
    assert_eq!(v["loop"]["stale"], false);
}

#[test]
fn values_are_stale_once_no_frame_came_for_100_ms() {
    let s = snapshot(Some(sensor(3200)), Some(io(3200)));
    let text = s.text();
    assert!(
        line(&text, "sensors").starts_with("sensors     stale: no frame for 3.2 s; last sample, not current: seq"),
        "{text}"
    );
    assert_eq!(
        line(&text, "  rate"),
        "  rate      stale: no frame for 3.2 s (last measured 1000.0 Hz; expected 1000.0 Hz)"
    );
    assert_eq!(line(&text, "  latency"), "  latency   stale: no frame for 3.2 s");
    assert!(!text.contains("p50 42.0"), "latency shown as current:\n{text}");

    let v = json(&s);
    assert_eq!(v["stale"], true);
    assert_eq!(v["stale_reason"], "no frame for 3.2 s");
    assert!((v["last_frame_age_s"].as_f64().unwrap_or(f64::NAN) - 3.2).abs() < 1e-9);
    for part in ["sensors", "io", "loop"] {
        assert_eq!(v[part]["stale"], true, "{part}");
    }

    // 100 ms is still current, 101 ms is not.
    assert!(!snapshot(Some(sensor(100)), Some(io(100))).stale);
    assert!(snapshot(Some(sensor(101)), Some(io(101))).stale);
    // A sample newer than the status report (published every 100 ms) counts.
    assert!(!snapshot(Some(sensor(2)), Some(io(150))).stale);
}

#[test]
fn no_frame_yet_a_lost_port_and_no_link_are_stale() {
    let mut first = io(0);
    first.last_frame_ns = 0;
    let s = snapshot(None, Some(first));
    assert_eq!(json(&s)["last_frame_age_s"], Value::Null);
    assert_eq!(
        line(&s.text(), "  rate"),
        "  rate      stale: no frame yet (last measured 1000.0 Hz; expected 1000.0 Hz)"
    );
    assert!(s.text().contains("(no frame yet)"), "{}", s.text());

    let mut lost = io(1);
    lost.port_state = PortState::Lost.code();
    let s = snapshot(Some(sensor(1)), Some(lost));
    assert_eq!(json(&s)["stale_reason"], "port lost");
    assert!(line(&s.text(), "  latency").contains("stale: port lost"));

    let mut no_link = io(1);
    no_link.safety = SafetyState::NoLink.code();
    let s = snapshot(Some(sensor(1)), Some(no_link));
    assert_eq!(json(&s)["stale_reason"], "vsj-io reports no link");
    assert!(s.text().contains("safety no-link"), "{}", s.text());
}

#[test]
fn rig_bits_by_name_lowest_first_reserved_as_hex() {
    let mut st = io(1);
    st.rig_flags = (StatusFlags::DISARMED | StatusFlags::WATCHDOG_TRIPPED).bits();
    let mut x = sensor(1);
    x.rig_flags = st.rig_flags | 0x8000_0000;
    let s = snapshot(Some(x), Some(st));
    let text = s.text();
    assert_eq!(
        line(&text, "  rig "),
        "  rig       WATCHDOG_TRIPPED|DISARMED|0x80000000"
    );
    assert!(
        text.contains("  rig       WATCHDOG_TRIPPED|DISARMED   (last frame 0.001 s ago)"),
        "{text}"
    );
    let v = json(&s);
    assert_eq!(v["io"]["rig_flags"], 0x404);
    assert_eq!(
        v["io"]["rig_flag_names"],
        serde_json::json!(["WATCHDOG_TRIPPED", "DISARMED"])
    );
}

#[test]
fn every_safety_state_by_name_and_the_operator_told_to_arm() {
    for &state in SafetyState::ALL {
        let mut st = io(1);
        st.safety = state.code();
        let s = snapshot(Some(sensor(1)), Some(st));
        let text = s.text();
        assert!(
            line(&text, "io ").contains(&format!("safety {}", state.name())),
            "{state}:\n{text}"
        );
        assert_eq!(json(&s)["io"]["safety"], state.name());
        let note = text.lines().find(|l| l.starts_with("  note"));
        assert_eq!(note.is_none(), state == SafetyState::Normal, "{state}:\n{text}");
        let arm = matches!(state, SafetyState::Estop | SafetyState::WatchdogAwaitingArm);
        assert_eq!(json(&s)["io"]["awaits_arm"], arm, "{state}");
        assert_eq!(
            note.is_some_and(|n| n.ends_with("run `vsj arm`")),
            arm,
            "{state}:\n{text}"
        );
    }
    let mut st = io(1);
    st.safety = SafetyState::Estop.code();
    assert_eq!(
        line(&snapshot(None, Some(st)).text(), "  note"),
        "  note      motors off until the operator arms them (E-stop released?); run `vsj arm`"
    );
    st.safety = 200;
    assert!(snapshot(None, Some(st)).text().contains("safety unknown"));
}

#[test]
fn a_rate_off_by_more_than_2_percent_is_a_warning() {
    let mut st = io(1);
    st.rate_hz = 500.0;
    let s = snapshot(Some(sensor(1)), Some(st));
    assert_eq!(
        line(&s.text(), "  rate"),
        "  rate      500.0 Hz (expected 1000.0 Hz)   WARNING: 50.0 % off the expected rate (more than 2 %)"
    );
    assert_eq!(json(&s)["io"]["rate_mismatch"], true);
    st.rate_hz = 1015.0;
    let s = snapshot(Some(sensor(1)), Some(st));
    assert!(!s.text().contains("WARNING"), "{}", s.text());
    assert_eq!(json(&s)["io"]["rate_mismatch"], false);
    // A stale rate is not judged.
    st.rate_hz = 500.0;
    let s = snapshot(
        None,
        Some(IoStatus {
            last_frame_ns: NOW - 5000 * MS,
            ..st
        }),
    );
    assert!(!s.text().contains("WARNING"), "{}", s.text());
    assert_eq!(json(&s)["io"]["rate_mismatch"], false);
}
