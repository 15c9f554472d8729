//! The rig simulator core: the plant of eqs. (11)-(13) integrated with RK4, the sensors
//! (quantisation, noise, offsets, saturation), and the firmware's state machine
//! (`docs/protocol.md` sections 11 and 12), and the faults a test can inject (a failed
//! sensor, the E-stop, a restart). It is steppable without real time: the
//! `vsj-rig-sim` binary paces it against the wall clock and speaks the serial protocol
//! on a pty; tests step it directly.
//!
//! ```
//! use std::path::Path;
//! use vsj_sim::{Rig, SimConfig};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let rig = vsj_model::RigParams::from_toml_str(include_str!("../../../config/rig.toml"), Path::new("rig.toml"))?;
//! let cfg = SimConfig::from_toml_str(include_str!("../../../config/sim.toml"), Path::new("sim.toml"))?;
//! let mut sim = Rig::new(&rig, &cfg);
//! sim.advance_to(1_000);
//! let (header, frame) = sim.sample();
//! assert_eq!(header.time_us, 1_000);
//! assert!(frame.status.contains(vsj_wire::StatusFlags::DISARMED));
//! # Ok(()) }
//! ```
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod config;
pub mod fault;
pub mod firmware;
pub mod rig;
pub mod sensors;

pub use config::SimConfig;
pub use fault::{Fault, FaultError, FaultWindow};
pub use firmware::{CommandOutcome, CommandReceipt, Firmware, FirmwareOptions};
pub use rig::{Rig, Truth};
pub use sensors::{RawReadings, Sensors};
