//! What the operator is told about vsj-io's safety and the rig link, the same way in
//! `vsj status` and the dashboard: whether the live values are current ([`freshness`]),
//! the rig's status bits and vsj-io's sample bits by name ([`rig_flag_names`],
//! [`io_flag_names`]), whether the measured frame rate is off the expected one
//! ([`rate_off`]), and what each [`SafetyState`] means for the motors
//! ([`safety_hint`], [`awaits_arm`]).

use vsj_bus::{IoStatus, PortState, SafetyState, SensorSample};
use vsj_wire::StatusFlags;

/// Live values (rate, latencies, sensor readings) are stale once no sensor frame arrived
/// for longer than this, ns (vsj-io's own threshold for `no-link`).
pub const FRAME_STALE_NS: u64 = 100_000_000;

/// Largest relative difference between the measured and the expected frame rate before
/// it is flagged (vsj-io's tolerance: it refuses to enable the motors beyond it).
pub const RATE_TOLERANCE: f64 = 0.02;

/// Names of [`SensorSample::io_flags`] bits, lowest bit first.
pub const IO_FLAGS: &[(&str, u32)] = &[
    ("HOLD_ACTIVE", SensorSample::HOLD_ACTIVE),
    ("MOTORS_ENABLED", SensorSample::MOTORS_ENABLED),
    ("CONTROLLER_LOST", SensorSample::CONTROLLER_LOST),
    ("TORQUE_CLAMPED", SensorSample::TORQUE_CLAMPED),
    ("SENSOR_INVALID", SensorSample::SENSOR_INVALID),
    ("REENABLING", SensorSample::REENABLING),
    ("MOTORS_HELD_OFF", SensorSample::MOTORS_HELD_OFF),
    ("STALE", SensorSample::STALE),
];

/// Whether the live values are current, and if not, why.
#[derive(Debug, Clone, PartialEq)]
pub struct Freshness {
    /// Seconds since the newest sensor frame arrived, if one ever did.
    pub last_frame_age_s: Option<f64>,
    /// Why the live values are not current (`None`: they are): `no frame for 3.2 s`,
    /// `no frame yet`, `port lost`, `vsj-io reports no link`.
    pub stale: Option<String>,
}

impl Freshness {
    /// Whether the live values are stale.
    #[must_use]
    pub fn is_stale(&self) -> bool {
        self.stale.is_some()
    }

    /// `stale: <why>` for a stale value, `None` for a current one.
    #[must_use]
    pub fn label(&self) -> Option<String> {
        self.stale.as_ref().map(|why| format!("stale: {why}"))
    }
}

/// Whether vsj-io's live values are current at `now_ns` (`CLOCK_MONOTONIC`, as
/// [`vsj_bus::monotonic_ns`]). The newest frame is the later of `io.last_frame_ns` and
/// `sensor_rx_ns` (a sample's `host_rx_ns`; vsj-io publishes its status only every
/// 100 ms). They are stale when no frame ever arrived, the newest is more than
/// [`FRAME_STALE_NS`] old, the port is not connected, or vsj-io reports `no-link`.
#[must_use]
pub fn freshness(io: Option<&IoStatus>, sensor_rx_ns: Option<u64>, now_ns: u64) -> Freshness {
    let last = io
        .map(|i| i.last_frame_ns)
        .into_iter()
        .chain(sensor_rx_ns)
        .filter(|&t| t != 0)
        .max();
    let age_ns = last.map(|t| now_ns.saturating_sub(t));
    let last_frame_age_s = age_ns.map(|ns| ns as f64 * 1e-9);
    let stale = match age_ns {
        None => Some("no frame yet".to_owned()),
        Some(ns) if ns > FRAME_STALE_NS => Some(format!("no frame for {:.1} s", ns as f64 * 1e-9)),
        Some(_) => io.and_then(|i| {
            if i.port_state != PortState::Connected.code() {
                Some(format!("port {}", PortState::name_of(i.port_state)))
            } else if i.safety == SafetyState::NoLink.code() {
                Some("vsj-io reports no link".to_owned())
            } else {
                None
            }
        }),
    };
    Freshness {
        last_frame_age_s,
        stale,
    }
}

/// The names of the rig status bits set in `bits` ([`StatusFlags::NAMED`]), lowest bit
/// first; reserved bits as one hex value.
#[must_use]
pub fn rig_flag_list(bits: u32) -> Vec<String> {
    let flags = StatusFlags::from_bits(bits);
    let mut names: Vec<String> = flags.names().map(str::to_owned).collect();
    let known = StatusFlags::NAMED.iter().fold(0u32, |a, (_, f)| a | f.bits());
    let reserved = bits & !known;
    if reserved != 0 {
        names.push(format!("{reserved:#x}"));
    }
    names
}

/// The rig status bits by name, `|`-separated (`DISARMED|WATCHDOG_TRIPPED`); `none` for 0.
#[must_use]
pub fn rig_flag_names(bits: u32) -> String {
    join_or_none(rig_flag_list(bits))
}

/// The names of the vsj-io bits set in a sample's `io_flags` ([`IO_FLAGS`]), lowest bit
/// first; unknown bits as one hex value.
#[must_use]
pub fn io_flag_list(bits: u32) -> Vec<String> {
    let mut names: Vec<String> = IO_FLAGS
        .iter()
        .filter(|(_, f)| bits & f != 0)
        .map(|(n, _)| (*n).to_owned())
        .collect();
    let known = IO_FLAGS.iter().fold(0u32, |a, (_, f)| a | f);
    let unknown = bits & !known;
    if unknown != 0 {
        names.push(format!("{unknown:#x}"));
    }
    names
}

/// A sample's vsj-io bits by name, `|`-separated; `none` for 0.
#[must_use]
pub fn io_flag_names(bits: u32) -> String {
    join_or_none(io_flag_list(bits))
}

fn join_or_none(names: Vec<String>) -> String {
    if names.is_empty() {
        "none".to_owned()
    } else {
        names.join("|")
    }
}

/// How far the measured rate is off the expected one (relative, `0.5` = 50 %), when it
/// is off by more than [`RATE_TOLERANCE`]. `None` when it is within, or when either rate
/// is unknown (expected 0: no rate stated; measured 0: not measured yet).
#[must_use]
pub fn rate_off(measured_hz: f64, expected_hz: f64) -> Option<f64> {
    if !(measured_hz.is_finite() && expected_hz.is_finite()) || measured_hz <= 0.0 || expected_hz <= 0.0 {
        return None;
    }
    let off = (measured_hz - expected_hz).abs() / expected_hz;
    (off > RATE_TOLERANCE).then_some(off)
}

/// Whether the motors stay off until the operator arms them (`vsj arm`, or `a` in the
/// dashboard): after an E-stop, or a watchdog trip the rig file leaves to the operator.
#[must_use]
pub fn awaits_arm(state: SafetyState) -> bool {
    matches!(state, SafetyState::Estop | SafetyState::WatchdogAwaitingArm)
}

/// Whether the state is one in which the motors are not driven at all (off, latched or
/// not enabled), as opposed to held or re-enabling.
#[must_use]
pub fn motors_off(state: SafetyState) -> bool {
    matches!(
        state,
        SafetyState::Estop
            | SafetyState::WatchdogAwaitingArm
            | SafetyState::SensorFaultOff
            | SafetyState::RateMismatch
            | SafetyState::NoLink
            | SafetyState::Disarmed
            | SafetyState::CheckingLink
            | SafetyState::Stopping
    )
}

/// What a safety state means for the motors, for a person; `None` for `normal`.
#[must_use]
pub fn safety_hint(state: SafetyState) -> Option<&'static str> {
    Some(match state {
        SafetyState::Normal => return None,
        SafetyState::Disarmed => "the rig is disarmed; vsj-io re-arms it",
        SafetyState::Reenabling => "re-enabling: hold law while the controllers re-initialise",
        SafetyState::SensorFault => "the rig flags its sensors faulty: torques frozen",
        SafetyState::SensorFaultOff => "the sensor fault lasted too long: motors off until it clears",
        SafetyState::Estop => "motors off until the operator arms them (E-stop released?)",
        SafetyState::WatchdogAwaitingArm => "the rig's watchdog tripped: motors off until the operator arms them",
        SafetyState::EndStop => {
            "the joint is at an end stop: hold law, then the controller with torques limited to the hold limit"
        }
        SafetyState::RateMismatch => "the frame rate is not the expected one: motors not enabled",
        SafetyState::CheckingLink => "new link: checking the frames before enabling the motors",
        SafetyState::Stopping => "vsj-io is stopping: motors off",
        SafetyState::NoLink => "no frames from the rig",
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn io(last_frame_ns: u64) -> IoStatus {
        IoStatus {
            last_frame_ns,
            port_state: PortState::Connected.code(),
            ..IoStatus::default()
        }
    }

    #[test]
    fn fresh_within_100_ms_stale_after() {
        let now = 10_000 * MS;
        assert!(!freshness(Some(&io(now - 100 * MS)), None, now).is_stale());
        let f = freshness(Some(&io(now - 3_200 * MS)), None, now);
        assert_eq!(f.label().as_deref(), Some("stale: no frame for 3.2 s"));
        assert!((f.last_frame_age_s.unwrap_or_default() - 3.2).abs() < 1e-9);
        // A newer sample than the status report counts.
        assert!(!freshness(Some(&io(now - 3_200 * MS)), Some(now - MS), now).is_stale());
    }

    #[test]
    fn no_frame_port_and_no_link_are_stale() {
        let now = 10_000 * MS;
        let f = freshness(Some(&io(0)), None, now);
        assert_eq!((f.stale.as_deref(), f.last_frame_age_s), (Some("no frame yet"), None));
        assert_eq!(freshness(None, None, now).stale.as_deref(), Some("no frame yet"));
        let mut lost = io(now - MS);
        lost.port_state = PortState::Lost.code();
        assert_eq!(freshness(Some(&lost), None, now).stale.as_deref(), Some("port lost"));
        let mut no_link = io(now - MS);
        no_link.safety = SafetyState::NoLink.code();
        assert_eq!(
            freshness(Some(&no_link), None, now).stale.as_deref(),
            Some("vsj-io reports no link")
        );
    }

    #[test]
    fn flags_by_name() {
        let bits = (StatusFlags::DISARMED | StatusFlags::WATCHDOG_TRIPPED).bits();
        assert_eq!(rig_flag_names(bits), "WATCHDOG_TRIPPED|DISARMED");
        assert_eq!(rig_flag_names(0), "none");
        assert_eq!(rig_flag_names(0x8000_0200), "ESTOP|0x80000000");
        assert_eq!(
            io_flag_names(SensorSample::MOTORS_ENABLED | SensorSample::STALE),
            "MOTORS_ENABLED|STALE"
        );
        assert_eq!(io_flag_names(1 << 20), "0x100000");
    }

    #[test]
    fn rate_off_beyond_two_percent() {
        assert_eq!(rate_off(1000.0, 1000.0), None);
        assert_eq!(rate_off(1019.0, 1000.0), None);
        assert!(rate_off(1021.0, 1000.0).is_some());
        assert!((rate_off(500.0, 1000.0).unwrap_or_default() - 0.5).abs() < 1e-12);
        assert_eq!(rate_off(0.0, 1000.0), None, "not measured yet");
        assert_eq!(rate_off(500.0, 0.0), None, "no expected rate");
    }

    #[test]
    fn every_state_but_normal_has_a_hint() {
        for &s in SafetyState::ALL {
            assert_eq!(safety_hint(s).is_none(), s == SafetyState::Normal, "{s}");
        }
        assert!(awaits_arm(SafetyState::Estop) && awaits_arm(SafetyState::WatchdogAwaitingArm));
        assert!(!awaits_arm(SafetyState::Disarmed));
    }
}
