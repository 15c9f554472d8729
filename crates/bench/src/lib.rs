//! The vsj measurement tools behind the `vsj` command line:
//!
//! - [`ipc`]: `vsj bench ipc`, one control cycle's message pair ping-ponged between two
//!   processes over iceoryx2 and over a Unix-domain socket (its peer process is the
//!   `vsj-ipc-peer` binary, which runs [`ipc::peer`]);
//! - [`loop_bench`]: `vsj bench loop`, the real process set on the simulator, timed per
//!   cycle;
//! - [`check`]: `vsj check`, what a host offers a real-time loop, and the wait mode it
//!   wants.
//!
//! Each tool has its clap arguments (`*Args`), a `run` function that measures and
//! prints its report (text, or one JSON object), and a typed error. Latencies are
//! reported in microseconds (`_us`), durations in seconds unless a name says otherwise.

#![warn(missing_docs)]

use std::error::Error;
use std::fmt;

pub mod check;
pub mod ipc;
pub mod loop_bench;

/// Interrupted by SIGINT/SIGTERM (Ctrl-C).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("interrupted (Ctrl-C)")]
pub struct Interrupted;

/// An error and its sources on one line, `outer: inner: innermost` (as `anyhow`'s `{:#}`
/// prints a chain), for log lines.
pub(crate) struct Chain<'a>(pub &'a dyn Error);

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(e) = source {
            write!(f, ": {e}")?;
            source = e.source();
        }
        Ok(())
    }
}
