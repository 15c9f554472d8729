//! The run loops of the vsj processes. Each `bins/vsj-*/main.rs` parses its arguments and
//! config and calls one `run` here; the algorithms they use live in the pure crates
//! (`vsj-model`, `vsj-control`, `vsj-wire`, `vsj-sim`), the transport in `vsj-bus`.
#![warn(missing_docs)]

pub mod estimator;
pub mod guard;
pub mod health;
pub mod inverter;
pub mod io;
pub mod pid;
pub mod rig_sim;

use std::path::PathBuf;

use vsj_bus::Instance;

/// Where the rig simulator of `instance` links its pty (`<runtime dir>/rig.pty`), and
/// where vsj-io looks for it when the rig file says `serial.port = "sim"`.
pub fn sim_pty_link(instance: &Instance) -> PathBuf {
    instance.runtime_dir().join("rig.pty")
}

/// The serial port setting that means "the simulator's pty".
pub const SIM_PORT: &str = "sim";

/// Why a node stopped: the bus could not be set up or used.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// The bus could not be opened.
    #[error("cannot open the bus: {0}")]
    Open(#[from] vsj_bus::OpenError),
    /// A port could not be created.
    #[error("cannot create a bus port: {0}")]
    Port(#[from] vsj_bus::PortError),
    /// The event waiter failed.
    #[error("event wait failed: {0}")]
    Wait(#[from] vsj_bus::WaitError),
    /// Receiving failed.
    #[error("receive failed: {0}")]
    Receive(#[from] vsj_bus::ReceiveError),
    /// The activation service failed.
    #[error("controller activation service: {0}")]
    Rpc(#[from] vsj_bus::RpcError),
    /// The node's own configuration cannot be used.
    #[error("{0}")]
    Setup(String),
}
