//! Control algorithms of the variable-stiffness joint: the static inversion (exact, and
//! the paper's polynomial method), the feasible stiffness envelope, and the motor PID.
//!
//! Pure code: no I/O, no processes, no middleware.
//!
//! ```
//! use vsj_control::{ExactInverter, JointTarget};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let rig = vsj_model::RigParams::from_toml_str(include_str!("../../../config/rig.toml"), "rig.toml".as_ref())?;
//! let inv = ExactInverter::new(&rig);
//! let m = inv.invert(&JointTarget { theta_j: 0.0, stiffness: 7.0, tau_e: 0.0 })?;
//! assert!((m.theta_a - 511.33745553473085).abs() < 1e-9);
//! // Below the zero-tension floor at 60 deg: rejected with the feasible range.
//! let err = inv.invert(&JointTarget { theta_j: 60f64.to_radians(), stiffness: 5.0, tau_e: 0.0 });
//! assert!(err.is_err());
//! # Ok(()) }
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod envelope;
pub mod estimator;
pub mod inversion;
pub mod online;
pub mod pid;
pub mod poly;
pub mod trajectory;

pub use envelope::{EnvelopePoint, envelope};
pub use estimator::{LowPass, force_model_stiffness, position_model_stiffness};
pub use inversion::{ExactInverter, InversionError, InversionLimits, JointTarget, Method, MotorAngles, StiffnessRange};
pub use online::{OnlineConfig, OnlineEstimate, OnlineState, OnlineStiffness};
pub use pid::{Pid, PidGains, PidOutput};
pub use poly::{FitError, InvSqrtPoly, PolyInversion, PolyInverter};
pub use trajectory::{ReferencePoint, TrajectoryLimits, Transition};
