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
//! - sizes are checked at compile time at the bottom of each file.
//!
//! One file per job:
//! - `cycle`: the samples of one control cycle ([`SensorSample`], [`TorqueCommand`],
//!   [`MotorReference`], [`CycleTiming`]);
//! - `setpoint`: [`JointSetpoint`] and the inverter's [`SetpointStatus`];
//! - `estimate`: [`StiffnessEstimate`], the simulator's [`SimTruth`] and the
//!   [`ExternalTorque`] it applies;
//! - `health`: [`Health`] (with its [`WaitReport`]) and vsj-io's [`IoStatus`];
//! - `process`: the launcher's [`ProcessTable`] of [`ProcessEntry`]s;
//! - `swap`: [`SwapRequest`] and [`SwapStatus`], the launcher's controller swap;
//! - `activate`: [`ActivateRequest`] and [`ActivateResponse`], the request-response
//!   by which vsj-io switches to a new controller.

mod activate;
mod cycle;
mod estimate;
mod health;
mod process;
mod setpoint;
mod swap;

pub use activate::{ActivateRequest, ActivateResponse};
pub use cycle::{CycleTiming, MotorReference, SensorSample, TorqueCommand};
pub use estimate::{ExternalTorque, SimFault, SimTruth, StiffnessEstimate};
pub use health::{Health, IoStatus, WaitReport};
pub use process::{MAX_PROCESSES, PROCESS_NAME_LEN, ProcessEntry, ProcessTable};
pub use setpoint::{JointSetpoint, SetpointStatus};
pub use swap::{SWAP_TEXT_LEN, SwapRequest, SwapStatus};
