//! The sample types exchanged over the bus: plain `#[repr(C)]` data, fixed size.
//!
//! Layout rules:
//! - every type carries its layout version in its iceoryx2 type name
//!   (`vsj::SensorSampleV1`); iceoryx2 only compares type name, size and alignment, so
//!   **any** change to a field (order, meaning, unit) must bump the version;
//! - no implicit padding: spare bytes are explicit `reserved` fields, zero when sent;
//! - units are SI: angles rad, angular velocities rad/s, torques N m, forces N,
//!   stiffness N m/rad, damping N m s/rad; times are `u64` nanoseconds of
//!   `CLOCK_MONOTONIC` ([`crate::monotonic_ns`]) unless a field says otherwise;
//! - sizes are checked at compile time at the bottom of this file.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// One sensor frame of the rig, converted to SI units by vsj-io. Published once per
/// rig cycle on [`Topic::Sensors`](crate::Topic::Sensors); the active controller
/// answers it with a [`TorqueCommand`] carrying the same `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::SensorSampleV1")]
pub struct SensorSample {
    /// Frame sequence number assigned by the rig (increments by one per cycle; a gap
    /// means lost frames).
    pub seq: u64,
    /// Rig clock at sampling, in microseconds since rig power-up (the rig's clock,
    /// not CLOCK_MONOTONIC).
    pub rig_time_us: u64,
    /// Host `CLOCK_MONOTONIC` when vsj-io finished decoding the frame, ns.
    pub host_rx_ns: u64,
    /// Motor A angle, rad (string twist angle of actuator A).
    pub theta_a: f64,
    /// Motor B angle, rad.
    pub theta_b: f64,
    /// Motor A angular velocity, rad/s.
    pub omega_a: f64,
    /// Motor B angular velocity, rad/s.
    pub omega_b: f64,
    /// String force of actuator A, N (tension positive).
    pub force_a: f64,
    /// String force of actuator B, N (tension positive).
    pub force_b: f64,
    /// Joint angle, rad (0 = centred, positive towards actuator A).
    pub theta_j: f64,
    /// Joint angular velocity, rad/s.
    pub omega_j: f64,
    /// Torque vsj-io sent to motor A in the previous cycle (what the rig applies now), N m.
    pub torque_a: f64,
    /// Torque vsj-io sent to motor B in the previous cycle, N m.
    pub torque_b: f64,
    /// The controller vsj-io obeys in this cycle (0: none yet). A standby controller
    /// sees here when it has become active.
    pub controller_id: u64,
    /// Rig status bits exactly as the firmware sent them (defined by `vsj-wire`).
    pub rig_flags: u32,
    /// vsj-io state bits when the sample was published: [`SensorSample::HOLD_ACTIVE`],
    /// [`SensorSample::MOTORS_ENABLED`], [`SensorSample::CONTROLLER_LOST`],
    /// [`SensorSample::TORQUE_CLAMPED`].
    pub io_flags: u32,
}

impl SensorSample {
    /// `io_flags`: vsj-io applied its hold law in the previous cycle.
    pub const HOLD_ACTIVE: u32 = 1 << 0;
    /// `io_flags`: vsj-io has the motors enabled.
    pub const MOTORS_ENABLED: u32 = 1 << 1;
    /// `io_flags`: the active controller missed its deadline in the previous cycle.
    pub const CONTROLLER_LOST: u32 = 1 << 2;
    /// `io_flags`: the previous command was clamped to the torque limits.
    pub const TORQUE_CLAMPED: u32 = 1 << 3;

    /// Whether all bits of `flag` are set in `io_flags`.
    #[must_use]
    pub fn has_io_flag(&self, flag: u32) -> bool {
        self.io_flags & flag == flag
    }
}

/// Motor torques requested by a controller for one cycle, on
/// [`Topic::Torque`](crate::Topic::Torque). vsj-io only applies commands of the active
/// controller id whose `seq` matches the current cycle.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::TorqueCommandV1")]
pub struct TorqueCommand {
    /// The [`SensorSample::seq`] this command answers.
    pub seq: u64,
    /// Id of the controller instance that computed it (unique per started controller;
    /// 0 is never a valid controller id).
    pub controller_id: u64,
    /// Motor A torque, N m.
    pub torque_a: f64,
    /// Motor B torque, N m.
    pub torque_b: f64,
    /// `CLOCK_MONOTONIC` when the controller published the command, ns.
    pub sent_ns: u64,
}

/// Motor position/velocity references from the inverter, on
/// [`Topic::Reference`](crate::Topic::Reference).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::MotorReferenceV1")]
pub struct MotorReference {
    /// The [`SensorSample::seq`] the reference was computed at (0 if computed
    /// without a sensor sample, e.g. right after a new setpoint).
    pub seq: u64,
    /// `CLOCK_MONOTONIC` when the reference was published, ns.
    pub stamp_ns: u64,
    /// The [`JointSetpoint::id`] this reference realises.
    pub setpoint_id: u64,
    /// Motor A angle reference, rad.
    pub theta_a_ref: f64,
    /// Motor B angle reference, rad.
    pub theta_b_ref: f64,
    /// Motor A feed-forward velocity, rad/s.
    pub omega_a_ref: f64,
    /// Motor B feed-forward velocity, rad/s.
    pub omega_b_ref: f64,
    /// Feed-forward torque of motor A: the static load torque at the reference, N m.
    pub tau_ff_a: f64,
    /// Feed-forward torque of motor B: the static load torque at the reference, N m.
    pub tau_ff_b: f64,
}

impl MotorReference {
    /// `setpoint_id` of the references an identification experiment publishes itself
    /// (`vsj identify sweep`): while such references arrive, vsj-inverter publishes
    /// none, and takes over again a fixed number of cycles after the last one.
    pub const EXPERIMENT_SETPOINT_ID: u64 = u64::MAX;

    /// vsj-inverter takes over again this many sensor cycles after the last experiment
    /// reference (100 ms at 1 kHz: an experiment process that the host stalls for a few
    /// milliseconds does not lose the motors to the inverter).
    pub const EXPERIMENT_HANDBACK_CYCLES: u64 = 100;
}

/// A requested joint state, on [`Topic::Setpoint`](crate::Topic::Setpoint).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::JointSetpointV1")]
pub struct JointSetpoint {
    /// Setpoint id chosen by the sender (must change for every new setpoint; the
    /// inverter answers with a [`SetpointStatus`] carrying it).
    pub id: u64,
    /// Joint angle, rad.
    pub theta_j: f64,
    /// Joint stiffness, N m/rad.
    pub stiffness: f64,
    /// Expected external torque on the joint, N m (feed-forward for the inversion).
    pub tau_e: f64,
    /// `CLOCK_MONOTONIC` when the setpoint was sent, ns.
    pub stamp_ns: u64,
}

/// The inverter's verdict on a [`JointSetpoint`], on
/// [`Topic::SetpointStatus`](crate::Topic::SetpointStatus).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::SetpointStatusV1")]
pub struct SetpointStatus {
    /// The [`JointSetpoint::id`] this status answers.
    pub setpoint_id: u64,
    /// `CLOCK_MONOTONIC` when the status was published, ns.
    pub stamp_ns: u64,
    /// Smallest feasible stiffness at the requested angle (both strings taut), N m/rad.
    pub feasible_min: f64,
    /// Largest feasible stiffness at the requested angle (motor/torque limits), N m/rad.
    pub feasible_max: f64,
    /// Joint angle now being tracked (the previous one if rejected), rad.
    pub active_theta_j: f64,
    /// Stiffness now being tracked (the previous one if rejected), N m/rad.
    pub active_stiffness: f64,
    /// Why: a [`SetpointReason`](crate::SetpointReason) code (see
    /// [`SetpointStatus::reason()`]).
    pub reason: u32,
    /// 1 if the setpoint was accepted, 0 if rejected.
    pub accepted: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 3],
}

impl SetpointStatus {
    /// Whether the setpoint was accepted.
    #[must_use]
    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }

    /// Why, typed; [`UnknownCode`](crate::UnknownCode) for a value this build does not
    /// know.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `reason` holds an unknown value.
    pub fn reason(&self) -> Result<crate::SetpointReason, crate::UnknownCode> {
        crate::SetpointReason::try_from(self.reason)
    }

    /// Sets `reason`.
    pub fn set_reason(&mut self, reason: crate::SetpointReason) {
        self.reason = reason.code();
    }
}

/// Joint stiffness estimates from vsj-estimator, on
/// [`Topic::Stiffness`](crate::Topic::Stiffness).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::StiffnessEstimateV1")]
pub struct StiffnessEstimate {
    /// The [`SensorSample::seq`] of the newest sample used.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` when the estimate was published, ns.
    pub stamp_ns: u64,
    /// Joint angle the estimate refers to, rad.
    pub theta_j: f64,
    /// Stiffness from the measured string forces and the model, N m/rad.
    pub force_model: f64,
    /// Stiffness from the motor positions and the model alone, N m/rad.
    pub position_model: f64,
    /// Online (identification) estimate, N m/rad.
    pub online: f64,
    /// Which estimates are valid: [`StiffnessEstimate::FORCE_MODEL_VALID`],
    /// [`StiffnessEstimate::POSITION_MODEL_VALID`], [`StiffnessEstimate::ONLINE_VALID`].
    pub valid: u32,
    /// Zero.
    #[serde(skip)]
    pub reserved: u32,
}

impl StiffnessEstimate {
    /// `valid`: `force_model` holds a value.
    pub const FORCE_MODEL_VALID: u32 = 1 << 0;
    /// `valid`: `position_model` holds a value.
    pub const POSITION_MODEL_VALID: u32 = 1 << 1;
    /// `valid`: `online` holds a value (enough excitation so far).
    pub const ONLINE_VALID: u32 = 1 << 2;
}

/// vsj-io's counters and link state, published a few times per second on
/// [`Topic::IoStatus`](crate::Topic::IoStatus). Counters are totals since vsj-io started.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::IoStatusV1")]
pub struct IoStatus {
    /// `CLOCK_MONOTONIC` when the status was published, ns.
    pub stamp_ns: u64,
    /// Frames received and decoded correctly.
    pub frames_ok: u64,
    /// Frames dropped for a bad CRC.
    pub crc_errors: u64,
    /// Resynchronisations at a frame delimiter (garbage or truncation skipped).
    pub resyncs: u64,
    /// Frames dropped for other decode errors (unknown version, bad length, body).
    pub decode_errors: u64,
    /// Cycles in which the active controller's command came too late and the hold law
    /// was applied instead.
    pub deadline_misses: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Id of the controller whose commands are applied (0: none, hold law).
    pub active_controller_id: u64,
    /// Median time from a sensor frame read to its command frame written, ns, over the
    /// last 1-2 s (vsj-stats' histogram percentiles, as `vsj bench loop` reports them).
    pub latency_p50_ns: u64,
    /// 99th percentile of the same, ns.
    pub latency_p99_ns: u64,
    /// Measured sensor frame rate, Hz (recent window).
    pub rate_hz: f64,
    /// 1 while the hold law is applied, else 0.
    pub hold_active: u8,
    /// Serial link state: a [`PortState`](crate::PortState) code (see
    /// [`IoStatus::port_state()`]).
    pub port_state: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 6],
}

impl IoStatus {
    /// The port's state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `port_state` holds an unknown value.
    pub fn port_state(&self) -> Result<crate::PortState, crate::UnknownCode> {
        crate::PortState::try_from(self.port_state)
    }
}

/// The simulator's ground truth, for tests and the dashboard, on
/// [`Topic::SimTruth`](crate::Topic::SimTruth). Never used for control.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::SimTruthV2")]
pub struct SimTruth {
    /// Frame sequence number of the sensor frame sent for this state.
    pub seq: u64,
    /// Simulated rig clock, µs.
    pub rig_time_us: u64,
    /// `CLOCK_MONOTONIC` when the frame had been written to the pty, ns (0: not sent,
    /// no host). With vsj-io's [`CycleTiming::rx_ns`] of the same seq it gives the
    /// line's delivery time.
    pub sent_ns: u64,
    /// True joint angle, rad.
    pub theta_j: f64,
    /// True joint angular velocity, rad/s.
    pub omega_j: f64,
    /// True small-signal joint stiffness S_j, N m/rad.
    pub stiffness: f64,
    /// True joint damping b_j, N m s/rad.
    pub damping: f64,
    /// True motor A angle, rad.
    pub theta_a: f64,
    /// True motor B angle, rad.
    pub theta_b: f64,
    /// True motor A angular velocity, rad/s.
    pub omega_a: f64,
    /// True motor B angular velocity, rad/s.
    pub omega_b: f64,
    /// Torque applied to motor A (after firmware limits), N m.
    pub torque_a: f64,
    /// Torque applied to motor B, N m.
    pub torque_b: f64,
    /// External torque acting on the joint, N m.
    pub tau_e: f64,
    /// [`SimTruth::MOTOR_A_ENABLED`] | [`SimTruth::MOTOR_B_ENABLED`].
    pub motors_enabled: u8,
    /// 1 if the firmware watchdog has tripped (motors off until re-enabled), else 0.
    pub watchdog_tripped: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 6],
}

impl SimTruth {
    /// `motors_enabled`: motor A is powered.
    pub const MOTOR_A_ENABLED: u8 = 1 << 0;
    /// `motors_enabled`: motor B is powered.
    pub const MOTOR_B_ENABLED: u8 = 1 << 1;
}

/// Liveness and state of one process, published periodically by every process on
/// [`Topic::Health`](crate::Topic::Health).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::HealthV2")]
pub struct Health {
    /// Process name, UTF-8, NUL-padded; use [`Health::name_str`] / [`Health::set_name`].
    pub name: [u8; 32],
    /// Operating-system process id.
    pub pid: u32,
    /// A [`HealthState`](crate::HealthState) code (see [`Health::state()`]).
    pub state: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 3],
    /// Work cycles done since start (control cycles, frames, redraws).
    pub cycles: u64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_ns: u64,
    /// The controller id if this process is a controller, else 0.
    pub controller_id: u64,
    /// How the process waits for its cycle (its main wait), if it has one.
    pub wait: WaitReport,
}

/// A process's main wait as [`Health`] reports it: its mode, and counters since start
/// (a [`WaitStats`](crate::WaitStats) with the current lead and jitter window).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct WaitReport {
    /// [`WaitReport::NONE`] (no cycle wait), or a [`WaitMode`](crate::WaitMode) code
    /// (see [`WaitReport::mode()`]).
    pub mode: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 7],
    /// Items waited for (frames, samples, frame times).
    pub items: u64,
    /// Of those, caught by polling: no wake-up on the loop's path.
    pub caught_polling: u64,
    /// Waits that polled to their bound without an item, then slept.
    pub fallbacks: u64,
    /// Time spent polling, ns.
    pub spin_ns: u64,
    /// Timed sleeps, and the sum of their lateness, ns.
    pub timed_sleeps: u64,
    /// Sum of the timed sleeps' lateness, ns.
    pub lateness_ns: u64,
    /// How far before an arrival `hybrid` starts polling now, ns.
    pub lead_ns: u32,
    /// How long after the due time `hybrid` polls now, ns.
    pub jitter_ns: u32,
}

impl WaitReport {
    /// `mode`: the process has no cycle wait.
    pub const NONE: u8 = 0;

    /// The mode, if the process has a cycle wait (and the code is known).
    #[must_use]
    pub fn mode(&self) -> Option<crate::WaitMode> {
        crate::WaitMode::from_code(self.mode)
    }
}

impl Health {
    /// A health sample for `name` (truncated to 32 bytes at a character boundary)
    /// with the calling process's pid and the current time.
    #[must_use]
    pub fn new(name: &str, state: crate::HealthState) -> Self {
        let mut health = Self {
            pid: std::process::id(),
            state: state.code(),
            stamp_ns: crate::monotonic_ns(),
            ..Self::default()
        };
        health.set_name(name);
        health
    }

    /// Stores `name`, truncated to at most 32 bytes at a character boundary.
    pub fn set_name(&mut self, name: &str) {
        let mut end = name.len().min(self.name.len());
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        self.name = [0; 32];
        self.name[..end].copy_from_slice(&name.as_bytes()[..end]);
    }

    /// The name up to the first NUL; if the bytes are not valid UTF-8 (a foreign
    /// writer), the valid prefix.
    #[must_use]
    pub fn name_str(&self) -> &str {
        let len = self.name.iter().position(|&b| b == 0).unwrap_or(self.name.len());
        let bytes = &self.name[..len];
        match std::str::from_utf8(bytes) {
            Ok(s) => s,
            Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
        }
    }

    /// The state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `state` holds an unknown value.
    pub fn state(&self) -> Result<crate::HealthState, crate::UnknownCode> {
        crate::HealthState::try_from(self.state)
    }
}

/// Request from the launcher to vsj-io: make `controller_id` the active controller
/// from cycle `from_seq` on (make-before-break swap). Sent with
/// [`ActivateClient`](crate::ActivateClient).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ActivateRequestV1")]
pub struct ActivateRequest {
    /// The controller to activate (non-zero).
    pub controller_id: u64,
    /// First [`SensorSample::seq`] whose command should come from the new controller;
    /// 0 means "the next cycle".
    pub from_seq: u64,
}

/// vsj-io's answer to an [`ActivateRequest`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ActivateResponseV1")]
pub struct ActivateResponse {
    /// The controller active after handling the request (the old one if rejected).
    pub active_controller_id: u64,
    /// The first cycle whose command came (or will come) from `active_controller_id`.
    pub switched_at_seq: u64,
    /// [`ActivateResponse::OK`], [`ActivateResponse::NOT_READY`],
    /// [`ActivateResponse::INVALID_ID`] or [`ActivateResponse::BUSY`].
    pub reason: u32,
    /// 1 if the switch was accepted, 0 if rejected.
    pub accepted: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 3],
}

impl ActivateResponse {
    /// `reason`: switched (or scheduled to switch at `switched_at_seq`).
    pub const OK: u32 = 0;
    /// `reason`: no recent command from that controller id seen yet; it is not
    /// computing, so switching to it would miss cycles.
    pub const NOT_READY: u32 = 1;
    /// `reason`: id 0 or otherwise unusable.
    pub const INVALID_ID: u32 = 2;
    /// `reason`: another switch is pending.
    pub const BUSY: u32 = 3;

    /// Whether the switch was accepted.
    #[must_use]
    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }
}

/// An external torque on the simulated link, for experiments (release tests, pushes).
/// Only the rig simulator listens; a real rig has no such input.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ExternalTorqueV1")]
pub struct ExternalTorque {
    /// When it was sent, ns.
    pub stamp_ns: u64,
    /// Torque on the link, N m (eq. 13 sign convention).
    pub tau_e: f64,
}

/// Longest process name in a [`ProcessEntry`], bytes.
pub const PROCESS_NAME_LEN: usize = 32;

/// One supervised process in the launcher's [`ProcessTable`].
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ProcessEntryV1")]
pub struct ProcessEntry {
    /// The process's name in the launch file, UTF-8, NUL-padded; use
    /// [`ProcessEntry::name_str`] / [`ProcessEntry::set_name`]. Serialized as a string.
    #[serde(with = "name_bytes")]
    pub name: [u8; PROCESS_NAME_LEN],
    /// Operating-system process id of the running child; 0 while none runs.
    pub pid: u32,
    /// Restarts since the launcher started (not counting the first start).
    pub restarts: u32,
    /// How the last run ended: the exit code if [`ProcessEntry::last_exit_kind`] is
    /// [`ExitKind::Code`](crate::ExitKind::Code), the signal number if it is
    /// [`ExitKind::Signal`](crate::ExitKind::Signal), else 0.
    pub last_exit: i32,
    /// A [`ProcessState`](crate::ProcessState) code (see [`ProcessEntry::state()`]).
    pub state: u8,
    /// What the process is for: a [`ProcessRole`](crate::ProcessRole) code (see
    /// [`ProcessEntry::role()`]).
    pub role: u8,
    /// An [`ExitKind`](crate::ExitKind) code.
    pub last_exit_kind: u8,
    /// The [`Health::state`] last reported by the running child (matched by pid), or
    /// [`ProcessEntry::NO_HEALTH`] if it has reported none.
    pub health: u8,
    /// `CLOCK_MONOTONIC` when the running child was started, ns (0 while none runs).
    pub started_ns: u64,
}

impl ProcessEntry {
    /// `health`: no health sample seen from the running child.
    pub const NO_HEALTH: u8 = 0xff;

    /// How the last run ended, for people: `exit status 1`, `killed by SIGKILL`; `None`
    /// if it has not exited (or `last_exit_kind` is a code this build does not know).
    #[must_use]
    pub fn last_exit_description(&self) -> Option<String> {
        match crate::ExitKind::try_from(self.last_exit_kind) {
            Ok(crate::ExitKind::Code) => Some(format!("exit status {}", self.last_exit)),
            Ok(crate::ExitKind::Signal) => Some(format!("killed by {}", vsj_rt::signal_name(self.last_exit))),
            _ => None,
        }
    }

    /// Stores `name`, truncated to at most 32 bytes at a character boundary.
    pub fn set_name(&mut self, name: &str) {
        self.name = name_to_bytes(name);
    }

    /// The name up to the first NUL (the valid UTF-8 prefix of a foreign writer's bytes).
    #[must_use]
    pub fn name_str(&self) -> &str {
        name_from_bytes(&self.name)
    }

    /// The state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `state` holds an unknown value.
    pub fn state(&self) -> Result<crate::ProcessState, crate::UnknownCode> {
        crate::ProcessState::try_from(self.state)
    }

    /// The role, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `role` holds an unknown value.
    pub fn role(&self) -> Result<crate::ProcessRole, crate::UnknownCode> {
        crate::ProcessRole::try_from(self.role)
    }
}

/// Most processes a [`ProcessTable`] holds.
pub const MAX_PROCESSES: usize = 16;

/// The launcher's view of the processes it supervises, on
/// [`Topic::Processes`](crate::Topic::Processes): published twice a second and on every
/// change, for `vsj status` and the dashboard.
///
/// Serialized (JSON, `vsj echo processes`) as
/// `{stamp_ns, launcher_pid, processes: [ProcessEntry; count]}`: only the used entries.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ProcessTableV1")]
#[serde(into = "ProcessTableSerde", try_from = "ProcessTableSerde")]
pub struct ProcessTable {
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_ns: u64,
    /// Operating-system process id of the launcher (`vsj up`).
    pub launcher_pid: u32,
    /// Entries in use, at the front of `entries` (at most [`MAX_PROCESSES`]).
    pub count: u32,
    /// The processes, in start order; entries from `count` on are zero.
    pub entries: [ProcessEntry; MAX_PROCESSES],
}

impl ProcessTable {
    /// The used entries.
    #[must_use]
    pub fn processes(&self) -> &[ProcessEntry] {
        let n = usize::try_from(self.count).unwrap_or(MAX_PROCESSES).min(MAX_PROCESSES);
        &self.entries[..n]
    }

    /// Appends `entry`; returns false (and changes nothing) if the table is full.
    pub fn push(&mut self, entry: ProcessEntry) -> bool {
        let n = self.processes().len();
        if n >= MAX_PROCESSES {
            return false;
        }
        self.entries[n] = entry;
        self.count = u32::try_from(n + 1).unwrap_or(u32::MAX);
        true
    }

    /// The entry called `name`, if any.
    #[must_use]
    pub fn find(&self, name: &str) -> Option<&ProcessEntry> {
        self.processes().iter().find(|e| e.name_str() == name)
    }
}

/// The serialized shape of a [`ProcessTable`]: only the used entries.
#[derive(Serialize, Deserialize)]
struct ProcessTableSerde {
    stamp_ns: u64,
    launcher_pid: u32,
    processes: Vec<ProcessEntry>,
}

impl From<ProcessTable> for ProcessTableSerde {
    fn from(t: ProcessTable) -> Self {
        Self {
            stamp_ns: t.stamp_ns,
            launcher_pid: t.launcher_pid,
            processes: t.processes().to_vec(),
        }
    }
}

impl TryFrom<ProcessTableSerde> for ProcessTable {
    type Error = String;

    fn try_from(s: ProcessTableSerde) -> Result<Self, Self::Error> {
        if s.processes.len() > MAX_PROCESSES {
            return Err(format!(
                "{} processes, a process table holds at most {MAX_PROCESSES}",
                s.processes.len()
            ));
        }
        let mut table = ProcessTable {
            stamp_ns: s.stamp_ns,
            launcher_pid: s.launcher_pid,
            ..ProcessTable::default()
        };
        for e in s.processes {
            table.push(e);
        }
        Ok(table)
    }
}

/// `name` as NUL-padded bytes, truncated to 32 bytes at a character boundary.
fn name_to_bytes(name: &str) -> [u8; PROCESS_NAME_LEN] {
    let mut end = name.len().min(PROCESS_NAME_LEN);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    let mut bytes = [0; PROCESS_NAME_LEN];
    bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
    bytes
}

/// The name in NUL-padded `bytes`: up to the first NUL, valid UTF-8 prefix only.
fn name_from_bytes(bytes: &[u8]) -> &str {
    let len = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    let bytes = &bytes[..len];
    match std::str::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
    }
}

/// Serde for a NUL-padded name field: a string.
mod name_bytes {
    use serde::{Deserialize, Deserializer, Serializer};

    use super::{PROCESS_NAME_LEN, name_from_bytes, name_to_bytes};

    pub(super) fn serialize<S: Serializer>(bytes: &[u8; PROCESS_NAME_LEN], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(name_from_bytes(bytes))
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<[u8; PROCESS_NAME_LEN], D::Error> {
        let name = String::deserialize(d)?;
        if name.len() > PROCESS_NAME_LEN {
            return Err(serde::de::Error::custom(format!(
                "name {name:?} is longer than {PROCESS_NAME_LEN} bytes"
            )));
        }
        Ok(name_to_bytes(&name))
    }
}

/// vsj-io's timing of one control cycle: when the sensor frame arrived and when the
/// command frame left. For `vsj bench loop` and the dashboard.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::CycleTimingV2")]
pub struct CycleTiming {
    /// The cycle (the SensorSample seq).
    pub seq: u64,
    /// When vsj-io had read the sensor frame, ns.
    pub rx_ns: u64,
    /// When vsj-io had published the sample, ns.
    pub published_ns: u64,
    /// When vsj-io had the controller's command, ns (0: none in time, held).
    pub command_ns: u64,
    /// When the command frame was encoded, just before it was written, ns.
    pub encoded_ns: u64,
    /// When vsj-io had written the command frame, ns.
    pub tx_ns: u64,
    /// 1 if the active controller's command for this cycle missed the deadline.
    pub missed: u8,
    /// 1 if the hold law produced this cycle's torques.
    pub hold: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 6],
}

/// Longest text carried by a [`SwapRequest`] (a gains path, or a NUL-separated argv).
pub const SWAP_TEXT_LEN: usize = 512;

/// A request to the launcher (`vsj up`) to swap a controller process make-before-break:
/// start the new one in standby, have vsj-io activate it at a cycle boundary, then stop
/// the old one. Sent by `vsj swap` and the dashboard.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vsj::SwapRequestV1")]
pub struct SwapRequest {
    /// Unique per request; the [`SwapStatus`] answers carry it.
    pub id: u64,
    /// When it was sent, ns.
    pub stamp_ns: u64,
    /// The launch file's name of the process to replace (e.g. `pid`), NUL-padded.
    pub process: [u8; 32],
    /// [`SwapRequest::SAME_PROGRAM`]: the same program, with `--gains <text>` if `text`
    /// is not empty; [`SwapRequest::COMMAND`]: `text` is the new program and its
    /// arguments, NUL-separated.
    pub mode: u32,
    /// Bytes of `text` used.
    pub text_len: u32,
    /// See `mode`.
    pub text: [u8; SWAP_TEXT_LEN],
}

impl Default for SwapRequest {
    fn default() -> Self {
        SwapRequest {
            id: 0,
            stamp_ns: 0,
            process: [0; 32],
            mode: 0,
            text_len: 0,
            text: [0; SWAP_TEXT_LEN],
        }
    }
}

impl SwapRequest {
    /// `mode`: restart the same program (optionally with new gains).
    pub const SAME_PROGRAM: u32 = 0;
    /// `mode`: a different program (a user's controller).
    pub const COMMAND: u32 = 1;

    /// A request to swap `process` for the same program with `gains` (`None`: as is).
    /// `None` if a text does not fit.
    #[must_use]
    pub fn same_program(id: u64, process: &str, gains: Option<&str>) -> Option<SwapRequest> {
        let mut r = SwapRequest {
            id,
            stamp_ns: crate::monotonic_ns(),
            mode: Self::SAME_PROGRAM,
            ..SwapRequest::default()
        };
        r.set_process(process)?;
        r.set_text(gains.unwrap_or("").as_bytes())?;
        Some(r)
    }

    /// A request to swap `process` for the program `argv[0]` with arguments `argv[1..]`.
    /// `None` if empty, if an argument contains NUL, or if it does not fit.
    #[must_use]
    pub fn command(id: u64, process: &str, argv: &[String]) -> Option<SwapRequest> {
        if argv.is_empty() || argv.iter().any(|a| a.contains('\0') || a.is_empty()) {
            return None;
        }
        let mut r = SwapRequest {
            id,
            stamp_ns: crate::monotonic_ns(),
            mode: Self::COMMAND,
            ..SwapRequest::default()
        };
        r.set_process(process)?;
        r.set_text(argv.join("\0").as_bytes())?;
        Some(r)
    }

    fn set_process(&mut self, name: &str) -> Option<()> {
        let b = name.as_bytes();
        (b.len() < self.process.len() && !b.is_empty()).then(|| self.process[..b.len()].copy_from_slice(b))
    }

    fn set_text(&mut self, b: &[u8]) -> Option<()> {
        if b.len() > SWAP_TEXT_LEN {
            return None;
        }
        self.text[..b.len()].copy_from_slice(b);
        self.text_len = u32::try_from(b.len()).ok()?;
        Some(())
    }

    /// The process name.
    #[must_use]
    pub fn process_str(&self) -> &str {
        let len = self.process.iter().position(|&b| b == 0).unwrap_or(self.process.len());
        std::str::from_utf8(&self.process[..len]).unwrap_or("")
    }

    /// The text (`None` if it is not UTF-8 or its length is out of range).
    #[must_use]
    pub fn text_str(&self) -> Option<&str> {
        let n = usize::try_from(self.text_len).ok()?;
        std::str::from_utf8(self.text.get(..n)?).ok()
    }
}

/// The launcher's progress on a [`SwapRequest`] (the last one is kept: history 1).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("vsj::SwapStatusV1")]
pub struct SwapStatus {
    /// The request answered.
    pub request_id: u64,
    /// When, ns.
    pub stamp_ns: u64,
    /// The new controller's id.
    pub new_controller_id: u64,
    /// The cycle from which vsj-io obeys the new controller.
    pub switched_at_seq: u64,
    /// The new process's pid.
    pub new_pid: u32,
    /// The old process's pid.
    pub old_pid: u32,
    /// A [`SwapStage`](crate::SwapStage) code (see [`SwapStatus::stage()`]).
    pub stage: u32,
    /// Bytes of `message` used.
    pub message_len: u32,
    /// A human-readable account (the reason, on failure).
    pub message: [u8; 192],
}

impl Default for SwapStatus {
    fn default() -> Self {
        SwapStatus {
            request_id: 0,
            stamp_ns: 0,
            new_controller_id: 0,
            switched_at_seq: 0,
            new_pid: 0,
            old_pid: 0,
            stage: 0,
            message_len: 0,
            message: [0; 192],
        }
    }
}

impl SwapStatus {
    /// The stage, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `stage` holds an unknown value.
    pub fn stage(&self) -> Result<crate::SwapStage, crate::UnknownCode> {
        crate::SwapStage::try_from(self.stage)
    }

    /// Set the message (cut at a character boundary to fit).
    pub fn set_message(&mut self, text: &str) {
        let mut end = text.len().min(self.message.len());
        while !text.is_char_boundary(end) {
            end -= 1;
        }
        self.message = [0; 192];
        self.message[..end].copy_from_slice(&text.as_bytes()[..end]);
        self.message_len = u32::try_from(end).unwrap_or(0);
    }

    /// The message.
    #[must_use]
    pub fn message_str(&self) -> &str {
        let n = usize::try_from(self.message_len).unwrap_or(0).min(self.message.len());
        std::str::from_utf8(&self.message[..n]).unwrap_or("")
    }
}

impl Serialize for SwapRequest {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("SwapRequest", 4)?;
        st.serialize_field("id", &self.id)?;
        st.serialize_field("process", self.process_str())?;
        st.serialize_field("mode", &self.mode)?;
        st.serialize_field("text", &self.text_str().unwrap_or("").replace('\0', " "))?;
        st.end()
    }
}

impl Serialize for SwapStatus {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut st = s.serialize_struct("SwapStatus", 7)?;
        st.serialize_field("request_id", &self.request_id)?;
        st.serialize_field("stage", crate::SwapStage::name_of(self.stage))?;
        st.serialize_field("new_controller_id", &self.new_controller_id)?;
        st.serialize_field("switched_at_seq", &self.switched_at_seq)?;
        st.serialize_field("new_pid", &self.new_pid)?;
        st.serialize_field("old_pid", &self.old_pid)?;
        st.serialize_field("message", self.message_str())?;
        st.end()
    }
}

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<SensorSample>() == 120);
    assert!(size_of::<TorqueCommand>() == 40);
    assert!(size_of::<MotorReference>() == 72);
    assert!(size_of::<ExternalTorque>() == 16);
    assert!(size_of::<CycleTiming>() == 56);
    assert!(size_of::<SwapRequest>() == 568);
    assert!(size_of::<SwapStatus>() == 240);
    assert!(size_of::<JointSetpoint>() == 40);
    assert!(size_of::<SetpointStatus>() == 56);
    assert!(size_of::<StiffnessEstimate>() == 56);
    assert!(size_of::<IoStatus>() == 96);
    assert!(size_of::<SimTruth>() == 120);
    assert!(size_of::<Health>() == 128);
    assert!(size_of::<WaitReport>() == 64);
    assert!(size_of::<ActivateRequest>() == 16);
    assert!(size_of::<ActivateResponse>() == 24);
    assert!(size_of::<ProcessEntry>() == 56);
    assert!(size_of::<ProcessTable>() == 912);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_name_round_trips_and_truncates_at_char_boundary() {
        let h = Health::new("vsj-pid", crate::HealthState::Standby);
        assert_eq!(h.name_str(), "vsj-pid");
        assert_eq!(h.pid, std::process::id());

        let mut h = Health::default();
        // 31 ASCII bytes then a 2-byte character: must not be split.
        let long = format!("{}é", "a".repeat(31));
        h.set_name(&long);
        assert_eq!(h.name_str(), "a".repeat(31));

        h.set_name(&"b".repeat(40));
        assert_eq!(h.name_str().len(), 32);
    }

    #[test]
    fn health_name_with_invalid_utf8_gives_valid_prefix() {
        let mut h = Health::default();
        h.name[..4].copy_from_slice(&[b'o', b'k', 0xff, b'x']);
        assert_eq!(h.name_str(), "ok");
    }

    #[test]
    fn type_names_carry_a_layout_version() {
        #[allow(unsafe_code)]
        // SAFETY: `type_name` is an unsafe fn of the ZeroCopySend trait only because
        // implementing it wrongly is unsafe; calling it just returns a &'static str.
        let name = unsafe { <SensorSample as ZeroCopySend>::type_name() };
        assert_eq!(name, "vsj::SensorSampleV1");
    }
    #[test]
    fn process_table_push_and_find() {
        let mut table = ProcessTable {
            launcher_pid: 7,
            ..ProcessTable::default()
        };
        let mut e = ProcessEntry {
            pid: 42,
            state: crate::ProcessState::Running.code(),
            health: ProcessEntry::NO_HEALTH,
            ..ProcessEntry::default()
        };
        e.set_name("rig-sim");
        assert!(table.push(e));
        assert_eq!(table.find("rig-sim").map(|e| e.pid), Some(42));
        assert!(table.find("io").is_none());

        for _ in 1..MAX_PROCESSES {
            assert!(table.push(e));
        }
        assert!(!table.push(e), "a full table refuses more entries");
        assert_eq!(table.processes().len(), MAX_PROCESSES);
    }
}
