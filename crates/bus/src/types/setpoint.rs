//! Joint setpoints and the inverter's answers to them.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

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

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<JointSetpoint>() == 40);
    assert!(size_of::<SetpointStatus>() == 56);
};
