//! The operator's arm: the deliberate action that lets vsj-io enable the motors again
//! after an E-stop (or a watchdog trip the rig file leaves to the operator). `vsj arm`
//! and the dashboard's confirmed `a` key both call [`arm`]: one activation request with
//! [`ActivateRequest::OPERATOR_ARM`] to the instance's vsj-io, answered with
//! [`ArmOutcome`].
//!
//! ```no_run
//! use std::time::Duration;
//! use vsj_bus::Instance;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let instance = Instance::from_env_or(None)?;
//! let outcome = vsj_dash::arm::arm(&instance, Duration::from_secs(2))?;
//! println!("{outcome}"); // "armed: re-enabling"
//! # Ok(()) }
//! ```

use std::time::Duration;

use serde::Serialize;
use vsj_bus::{ActivateRequest, ActivateResponse, Bus, Instance, NodeLiveness, OpenError, RpcError};

/// How long [`arm`] waits for vsj-io by default. vsj-io answers at its next cycle
/// boundary, so this is many periods.
pub const ARM_TIMEOUT: Duration = Duration::from_secs(2);

/// Node name of the arm request's bus connection.
pub const NODE_NAME: &str = "vsj-arm";

/// vsj-io's node name: [`arm`] asks only an instance where it runs.
const IO_NODE: &str = "vsj-io";

/// What vsj-io did with an operator arm (in JSON: `armed`, `not-required`,
/// `e-stop-active`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ArmOutcome {
    /// The latch is released: vsj-io re-enables the motors gently (the rig's re-arm
    /// handshake, then the hold law, then the controller).
    Armed,
    /// Nothing was latched: the motors were not held off for the operator.
    NotRequired,
    /// Refused: the rig still reports its E-stop pressed.
    #[serde(rename = "e-stop-active")]
    EstopActive,
}

impl ArmOutcome {
    /// The outcome of vsj-io's answer.
    ///
    /// # Errors
    /// [`ArmError::UnexpectedAnswer`] for a reason that is not an arm answer (a vsj-io
    /// that does not know the operator arm takes it for a controller id).
    pub fn from_response(r: &ActivateResponse) -> Result<Self, ArmError> {
        match r.reason {
            ActivateResponse::ARMED => Ok(ArmOutcome::Armed),
            ActivateResponse::ARM_NOT_REQUIRED => Ok(ArmOutcome::NotRequired),
            ActivateResponse::ESTOP_ACTIVE => Ok(ArmOutcome::EstopActive),
            reason => Err(ArmError::UnexpectedAnswer { reason }),
        }
    }

    /// Whether vsj-io accepted the arm (armed, or nothing to arm).
    #[must_use]
    pub fn accepted(self) -> bool {
        !matches!(self, ArmOutcome::EstopActive)
    }

    /// The outcome for a person (`armed: re-enabling`).
    #[must_use]
    pub fn message(self) -> &'static str {
        match self {
            ArmOutcome::Armed => "armed: re-enabling",
            ArmOutcome::NotRequired => "nothing to arm: the motors are not latched off",
            ArmOutcome::EstopActive => "refused: the E-stop is still pressed",
        }
    }
}

impl std::fmt::Display for ArmOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.message())
    }
}

/// Why no arm answer was had.
#[derive(Debug, thiserror::Error)]
pub enum ArmError {
    /// No vsj-io runs in the instance.
    #[error(
        "no vsj-io is running in instance {instance} (start the stack with `vsj up`, or pick the instance \
         with --instance)"
    )]
    NoIo {
        /// The instance looked at.
        instance: Instance,
    },
    /// vsj-io did not answer in time. It answers at a cycle boundary, so a vsj-io with
    /// no frames from the rig does not answer.
    #[error(
        "vsj-io did not answer within {:.1} s (it answers between cycles: does it get frames from the rig? \
         see `vsj status`)",
        timeout.as_secs_f64()
    )]
    Timeout {
        /// How long was waited.
        timeout: Duration,
    },
    /// vsj-io answered, but not with an arm answer.
    #[error("vsj-io answered reason {reason}, not an arm answer (is it older than `vsj arm`?)")]
    UnexpectedAnswer {
        /// The `ActivateResponse::reason` received.
        reason: u32,
    },
    /// The bus of the instance could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The request could not be sent or its answer received.
    #[error(transparent)]
    Rpc(RpcError),
}

/// Sends the operator arm to the vsj-io of `instance` and waits up to `timeout` for its
/// answer.
///
/// # Errors
/// [`ArmError::NoIo`] when no vsj-io runs there, [`ArmError::Timeout`] when it does not
/// answer in time, [`ArmError::UnexpectedAnswer`], [`ArmError::Open`] or
/// [`ArmError::Rpc`] otherwise.
pub fn arm(instance: &Instance, timeout: Duration) -> Result<ArmOutcome, ArmError> {
    // Look before opening the activation service: asking an instance where nothing
    // runs would only create it there.
    let io_runs = vsj_bus::list_nodes(instance)
        .inspect_err(|e| tracing::debug!("cannot list the nodes of {instance}: {e}"))
        .unwrap_or_default()
        .iter()
        .any(|n| n.state == NodeLiveness::Alive && n.name == IO_NODE);
    if !io_runs {
        return Err(ArmError::NoIo {
            instance: instance.clone(),
        });
    }
    let bus = Bus::open(instance, NODE_NAME)?;
    let client = bus.activate_client().map_err(ArmError::Rpc)?;
    let request = ActivateRequest {
        controller_id: ActivateRequest::OPERATOR_ARM,
        from_seq: 0,
    };
    let response = match client.activate(request, timeout) {
        Ok(r) => r,
        Err(RpcError::NoServer { .. }) => {
            return Err(ArmError::NoIo {
                instance: instance.clone(),
            });
        }
        Err(RpcError::Timeout { timeout, .. }) => return Err(ArmError::Timeout { timeout }),
        Err(e) => return Err(ArmError::Rpc(e)),
    };
    tracing::debug!(?response, "vsj-io answered the operator arm");
    ArmOutcome::from_response(&response)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(accepted: u8, reason: u32) -> ActivateResponse {
        ActivateResponse {
            accepted,
            reason,
            ..ActivateResponse::default()
        }
    }

    #[test]
    fn answers_map_to_outcomes_and_messages() {
        let o = |r| ArmOutcome::from_response(&r).ok();
        assert_eq!(o(answer(1, ActivateResponse::ARMED)), Some(ArmOutcome::Armed));
        assert_eq!(
            o(answer(1, ActivateResponse::ARM_NOT_REQUIRED)),
            Some(ArmOutcome::NotRequired)
        );
        assert_eq!(
            o(answer(0, ActivateResponse::ESTOP_ACTIVE)),
            Some(ArmOutcome::EstopActive)
        );
        assert!(matches!(
            ArmOutcome::from_response(&answer(0, ActivateResponse::NOT_READY)),
            Err(ArmError::UnexpectedAnswer { reason: 1 })
        ));
        assert_eq!(ArmOutcome::Armed.to_string(), "armed: re-enabling");
        assert_eq!(
            ArmOutcome::NotRequired.to_string(),
            "nothing to arm: the motors are not latched off"
        );
        assert_eq!(
            ArmOutcome::EstopActive.to_string(),
            "refused: the E-stop is still pressed"
        );
        assert!(ArmOutcome::NotRequired.accepted() && !ArmOutcome::EstopActive.accepted());
    }
}
