//! The vsj process supervisor behind `vsj up`.
//!
//! A [`LaunchConfig`] (`config/launch.toml`) lists the processes of a stack. A
//! [`Launcher`]:
//! - refuses to start if another launcher runs the instance, and cleans up the
//!   iceoryx2 resources a killed stack left behind;
//! - starts the processes one after the other in dependency order (`after`), each
//!   with `VSJ_INSTANCE` set and its output appended to
//!   `<runtime dir>/logs/<name>.log`, and waits until each is ready (a
//!   [`Health`](vsj_bus::Health) report from its pid, or just started), at its
//!   niceness and, for the loop's processes, a `SCHED_FIFO` real-time priority;
//! - polls them, restarts exited ones per policy with exponential back-off, and gives
//!   up on a process that exhausts its restart budget (the stack runs on without it);
//! - publishes the [`ProcessTable`](vsj_bus::ProcessTable) on
//!   [`Topic::Processes`](vsj_bus::Topic::Processes) twice a second and on every change;
//! - on SIGINT/SIGTERM stops them in reverse start order: SIGTERM, then SIGKILL after
//!   the process's stop timeout. With controllers started after vsj-io, this is the
//!   design's order: controllers stop, then vsj-io holds, disables the motors and exits.
//!
//! Every child runs in its own process group, so a Ctrl-C in the terminal reaches only
//! the launcher, which then stops the stack in order; and every child gets SIGTERM
//! from the kernel if the launcher dies (`PR_SET_PDEATHSIG`), so a killed launcher
//! does not leave a stack running unsupervised. Signals go to pids, never to names or
//! groups.
//!
//! # Example
//!
//! ```no_run
//! use std::ops::ControlFlow;
//! use std::path::Path;
//! use vsj_bus::Instance;
//! use vsj_launch::{LaunchConfig, LaunchOptions, Launcher};
//!
//! fn main() -> Result<(), Box<dyn std::error::Error>> {
//!     let config = LaunchConfig::load(Path::new("config/launch.toml"))?;
//!     let instance = Instance::from_env_or(None)?;
//!     let options = LaunchOptions::new("target/release", "config/rig.toml", "config");
//!     let mut launcher = Launcher::new(&config, &instance, options)?;
//!     launcher.run(|l| {
//!         // Called about every 25 ms; `Break` stops the stack.
//!         let _table = l.table();
//!         ControlFlow::Continue(())
//!     })?;
//!     Ok(())
//! }
//! ```
#![warn(missing_docs)]

pub mod config;
pub mod policy;
pub mod signal;
pub mod supervisor;

pub use config::{CpuGroup, Cpus, LaunchConfig, ProcessSpec, Ready, RestartPolicy, Role};
pub use policy::{Backoff, RestartBudget, RestartDecision};
pub use signal::{Signal, is_alive, realtime_priority_of, send_signal};
pub use supervisor::{LAUNCHER_NODE, LaunchError, LaunchOptions, Launcher, Phase, describe_exit, log_file, log_tail};
