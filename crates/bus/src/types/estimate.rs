//! What the joint is doing: vsj-estimator's [`StiffnessEstimate`], the simulator's
//! [`SimTruth`], and the [`ExternalTorque`] the simulator applies.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Joint stiffness estimates from vsj-estimator, on
/// [`Topic::Stiffness`](crate::Topic::Stiffness). Each comes with its standard
/// deviation (1 sigma) from the sensors' noise; a rig file that differs from the rig
/// (model error) is not in the model-based ones' (calibration is its remedy).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::StiffnessEstimateV2")]
pub struct StiffnessEstimate {
    /// The [`SensorSample::seq`](crate::SensorSample::seq) of the newest sample used.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` when the estimate was published, ns.
    pub stamp_ns: u64,
    /// Joint angle the estimate refers to, rad.
    pub theta_j: f64,
    /// Stiffness from the measured string forces and the model, N m/rad.
    pub force_model: f64,
    /// Stiffness from the motor positions and the model alone, N m/rad.
    pub position_model: f64,
    /// Online (model-free, fitted while the joint moves on its own), N m/rad; the last
    /// fit, or 0 before the first.
    pub online: f64,
    /// Standard deviation of `force_model` from the force sensors' noise, N m/rad.
    pub force_model_std: f64,
    /// Standard deviation of `position_model` from the encoders' noise, N m/rad.
    pub position_model_std: f64,
    /// Standard error of `online` from the fit, N m/rad; 0 when there is no fit to
    /// speak of (`online_state` says why). Every field is finite.
    pub online_std: f64,
    /// Which estimates are valid: [`StiffnessEstimate::FORCE_MODEL_VALID`],
    /// [`StiffnessEstimate::POSITION_MODEL_VALID`], [`StiffnessEstimate::ONLINE_VALID`].
    pub valid: u32,
    /// Why the online estimate is valid or not: [`StiffnessEstimate::ONLINE_FILLING`]
    /// and the other `ONLINE_*` codes.
    pub online_state: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 3],
}

impl StiffnessEstimate {
    /// `valid`: `force_model` holds a value.
    pub const FORCE_MODEL_VALID: u32 = 1 << 0;
    /// `valid`: `position_model` holds a value.
    pub const POSITION_MODEL_VALID: u32 = 1 << 1;
    /// `valid`: `online` is determined by the data within 1 % (1 sigma).
    pub const ONLINE_VALID: u32 = 1 << 2;
    /// `online_state`: the window is not full yet.
    pub const ONLINE_FILLING: u8 = 0;
    /// `online_state`: valid.
    pub const ONLINE_OK: u8 = 1;
    /// `online_state`: the motors moved too much over the window.
    pub const ONLINE_MOTORS_MOVING: u8 = 2;
    /// `online_state`: the joint moved over too wide a range for one stiffness.
    pub const ONLINE_RANGE_TOO_WIDE: u8 = 3;
    /// `online_state`: the joint did not move on its own enough (held, or following
    /// the motors).
    pub const ONLINE_NOT_EXCITED: u8 = 4;

    /// The name of `online_state` (`"unknown"` for a code this build does not know).
    #[must_use]
    pub fn online_state_name(&self) -> &'static str {
        match self.online_state {
            Self::ONLINE_FILLING => "filling",
            Self::ONLINE_OK => "valid",
            Self::ONLINE_MOTORS_MOVING => "motors-moving",
            Self::ONLINE_RANGE_TOO_WIDE => "range-too-wide",
            Self::ONLINE_NOT_EXCITED => "not-excited",
            _ => "unknown",
        }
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
    /// no host). With vsj-io's [`CycleTiming::rx_ns`](crate::CycleTiming::rx_ns) of the
    /// same seq it gives the line's delivery time.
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

/// A fault the rig simulator injects (fault injection for tests and rehearsals, `vsj
/// fault`), on [`Topic::SimFault`](crate::Topic::SimFault). Only the rig simulator
/// listens; a real rig has no such input. The simulator validates every field and acts
/// once per `id`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::SimFaultV1")]
pub struct SimFault {
    /// Request id, non-zero and new for each request (a repeated id is ignored).
    pub id: u64,
    /// [`SimFault::SENSOR`], [`SimFault::ESTOP_PRESS`], [`SimFault::ESTOP_RELEASE`] or
    /// [`SimFault::RESTART`].
    pub kind: u32,
    /// Zero.
    #[serde(skip)]
    pub reserved: u32,
    /// For [`SimFault::SENSOR`]: how long the fault lasts on the rig clock, us (1 us to
    /// 60 s). Unused otherwise.
    pub duration_us: u64,
}

impl SimFault {
    /// `kind`: the rig flags SENSOR_FAULT and sends a bogus `encoder_a` of 0 counts for
    /// `duration_us`.
    pub const SENSOR: u32 = 1;
    /// `kind`: the E-stop button is pressed (the rig disarms and reports ESTOP).
    pub const ESTOP_PRESS: u32 = 2;
    /// `kind`: the E-stop button is released (the rig stays disarmed until re-armed).
    pub const ESTOP_RELEASE: u32 = 3;
    /// `kind`: the rig power-cycles (seq and clock restart at 0, firmware at power-up).
    pub const RESTART: u32 = 4;
}

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<StiffnessEstimate>() == 80);
    assert!(size_of::<SimTruth>() == 120);
    assert!(size_of::<ExternalTorque>() == 16);
    assert!(size_of::<SimFault>() == 24);
};
