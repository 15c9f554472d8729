//! `vsj rig-check`: checks a rig's firmware against `docs/protocol.md`, over its serial
//! port, with the stack down.
//!
//! It listens, then drives the rig through the arm handshake, a stream of zero-torque
//! enables, two out-of-order commands and a watchdog trip, and judges one rule per
//! behaviour ([`Rule`]), each with its section of the protocol and what was measured.
//! It never commands a torque other than 0: motors are enabled at 0 N m only, to see
//! the watchdog switch them off.
//!
//! The parts:
//! - [`script`]: what to send, frame by frame. Pure: steppable in a test.
//! - [`record`]: what a session saw and sent.
//! - [`rules`]: the verdicts, pure functions of a [`Recording`].
//! - [`report`]: rules, verdicts, and the report printed (one line per rule) or as JSON.
//! - [`port`]: the serial port loop, which only moves bytes.
//!
//! ```
//! use vsj_rig_check::{CheckConfig, Rule, Script, rules};
//!
//! let cfg = CheckConfig::default(); // 1 kHz expected
//! let mut script = Script::new(cfg);
//! // Hand it each sensor frame as it arrives, and write back what it returns.
//! let (header, body) = vsj_wire::examples::example_sensor();
//! assert!(script.on_sensor(header, body, 0).is_empty(), "it listens first");
//! let report = rules::report(&script.into_recording(1_000_000), &cfg, "/dev/ttyUSB0");
//! assert_eq!(report.rules.len(), Rule::ALL.len());
//! assert!(!report.passed, "one frame is not enough");
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod port;
pub mod record;
pub mod report;
pub mod rules;
pub mod script;

#[cfg(test)]
mod fake;

pub use port::{CheckError, Checked, run};
pub use record::{FrameRec, Purpose, Recording, Sent, Silence};
pub use report::{Report, Rule, RuleResult, Verdict};
pub use script::{CheckConfig, ConfigError, Script};
