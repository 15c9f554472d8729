//! The request-response by which the launcher has vsj-io activate a controller.

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Request from the launcher to vsj-io: make `controller_id` the active controller
/// from cycle `from_seq` on (make-before-break swap). Sent with
/// [`ActivateClient`](crate::ActivateClient).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::ActivateRequestV1")]
pub struct ActivateRequest {
    /// The controller to activate (non-zero).
    pub controller_id: u64,
    /// First [`SensorSample::seq`](crate::SensorSample::seq) whose command should come
    /// from the new controller; 0 means "the next cycle".
    pub from_seq: u64,
}

impl ActivateRequest {
    /// `controller_id` of the operator's arm (`vsj arm`): not a controller, but the
    /// deliberate action that releases vsj-io's latch after an E-stop (or a watchdog trip
    /// with `io.rearm_after_watchdog = "operator"`).
    pub const OPERATOR_ARM: u64 = u64::MAX;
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
    /// `reason`: an operator arm ([`ActivateRequest::OPERATOR_ARM`]) released vsj-io's
    /// latch: the motors may be re-enabled (gently, after the rig's re-arm handshake).
    pub const ARMED: u32 = 4;
    /// `reason`: an operator arm found nothing latched (no E-stop or watchdog trip
    /// waiting for the operator).
    pub const ARM_NOT_REQUIRED: u32 = 5;
    /// `reason`: an operator arm was refused: the rig still reports its E-stop active.
    pub const ESTOP_ACTIVE: u32 = 6;

    /// Whether the switch was accepted.
    #[must_use]
    pub fn is_accepted(&self) -> bool {
        self.accepted != 0
    }
}

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<ActivateRequest>() == 16);
    assert!(size_of::<ActivateResponse>() == 24);
};
