//! The physics of a variable-stiffness joint driven by two antagonistic twisted-string
//! actuators (TSAs), after the paper in `shared/paper/tsa-vsj-paper.md` with the
//! corrections of its model notes.
//!
//! SI units throughout, angles in rad. Strings are tension-only: a slack actuator gives no
//! force, torque or stiffness. The joint stiffness is `S_j = r_j^2 (S_A + S_B)`: the
//! expanded form of the paper's eq. (16) drops the `r_j^2`.
//!
//! ```
//! use vsj_model::{RigParams, JointModel};
//! # fn main() -> Result<(), vsj_model::ConfigError> {
//! let text = include_str!("../../../config/rig.toml");
//! let rig = RigParams::from_toml_str(text, "config/rig.toml".as_ref())?;
//! let joint: JointModel = rig.joint();
//! let s = joint.state(500.0, 500.0, 0.0);
//! assert!((s.stiffness - 5.867417637825974).abs() < 1e-9);
//! assert!(s.a.taut && s.b.taut);
//! # Ok(()) }
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod config;
pub mod dynamics;
pub mod joint;
pub mod tsa;

pub use config::{Calibration, ConfigError, HoldLaw, IoSettings, Problem, RearmPolicy, RigParams, SerialSettings};
pub use dynamics::{EndStops, JointDamping, MotorParams, Plant, PlantInput, PlantState};
pub use joint::{JointModel, JointState, LinkParams};
pub use tsa::{StringParams, TsaDerivatives, TsaState};
