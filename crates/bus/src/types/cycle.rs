//! The samples of one control cycle: the rig's [`SensorSample`], the controller's
//! [`TorqueCommand`], the inverter's [`MotorReference`], and vsj-io's [`CycleTiming`].

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// One sensor frame of the rig, converted to SI units by vsj-io. Published once per
/// rig cycle on [`Topic::Sensors`](crate::Topic::Sensors); the active controller
/// answers it with a [`TorqueCommand`] carrying the same `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::SensorSampleV2")]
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
    /// [`SensorSample::TORQUE_CLAMPED`], and the safety bits
    /// [`SensorSample::SENSOR_INVALID`], [`SensorSample::REENABLING`],
    /// [`SensorSample::MOTORS_HELD_OFF`], [`SensorSample::STALE`]: see
    /// [`SensorSample::readings_valid`] and [`SensorSample::controller_drives`].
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
    /// `io_flags`: the rig flagged this frame's readings as faulty (SENSOR_FAULT): the
    /// angles, velocities and forces of this sample must not be used. They are published
    /// as the rig sent them, for the record.
    pub const SENSOR_INVALID: u32 = 1 << 4;
    /// `io_flags`: the motors are being re-enabled after an outage (rig restart,
    /// reconnect, re-arm, a cleared fault): vsj-io applies its hold law and ignores the
    /// controllers' commands, which re-initialise from the measured state (integrators
    /// reset, references re-planned from the measured angles) so that they take over
    /// bumplessly when the flag clears.
    pub const REENABLING: u32 = 1 << 5;
    /// `io_flags`: vsj-io does not apply controller commands in this cycle for a safety
    /// reason (rig disarmed, E-stop latched, sensor fault, end stop, rate mismatch, link
    /// check, stopping): the motors are off, held or frozen. `IoStatus::safety` says why.
    pub const MOTORS_HELD_OFF: u32 = 1 << 6;
    /// `io_flags`: an older frame of a read that held several; published for the record
    /// but not answered (only the newest frame of a read is). Controllers skip it.
    pub const STALE: u32 = 1 << 7;

    /// Whether all bits of `flag` are set in `io_flags`.
    #[must_use]
    pub fn has_io_flag(&self, flag: u32) -> bool {
        self.io_flags & flag == flag
    }

    /// Whether the readings (angles, velocities, forces) may be used: the rig did not
    /// flag them faulty.
    #[must_use]
    pub fn readings_valid(&self) -> bool {
        self.io_flags & Self::SENSOR_INVALID == 0
    }

    /// Whether vsj-io applies the active controller's answer to this sample: readings
    /// valid, the frame is answered (not STALE), and no safety reaction or re-enable is
    /// under way. While this is false a controller keeps itself ready to take over
    /// bumplessly (integrators reset, state from the measurement).
    #[must_use]
    pub fn controller_drives(&self) -> bool {
        self.io_flags & (Self::SENSOR_INVALID | Self::REENABLING | Self::MOTORS_HELD_OFF | Self::STALE) == 0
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
    /// The [`JointSetpoint::id`](crate::JointSetpoint::id) this reference realises.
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

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<SensorSample>() == 120);
    assert!(size_of::<TorqueCommand>() == 40);
    assert!(size_of::<MotorReference>() == 72);
    assert!(size_of::<CycleTiming>() == 56);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_carry_a_layout_version() {
        #[allow(unsafe_code)]
        // SAFETY: `type_name` is an unsafe fn of the ZeroCopySend trait only because
        // implementing it wrongly is unsafe; calling it just returns a &'static str.
        let name = unsafe { <SensorSample as ZeroCopySend>::type_name() };
        assert_eq!(name, "vsj::SensorSampleV2");
    }
}
