//! The peer process of `vsj bench ipc` (the `vsj-ipc-peer` program): answers every
//! ping of one mode until told to stop.

use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use vsj_bus::{Bus, Instance, SensorSample, TorqueCommand};

use super::link::{Check, Iox2Link, Link, UdsLink};
use super::{IpcError, Mode, PEER_CONTROLLER_ID, STOP_SEQ};
use crate::Interrupted;

/// The name of the peer's program, looked for in the directory of the running
/// executable.
pub const PEER_PROGRAM: &str = "vsj-ipc-peer";

/// The arguments of the peer program: answers every ping of one mode until told to
/// stop. Started by [`run`](super::run); not for people.
#[derive(Debug, Clone, clap::Args)]
pub struct PeerArgs {
    /// Transport and waiting strategy.
    #[arg(long, value_enum)]
    pub mode: Mode,
    /// The benchmark's instance (iceoryx2 modes).
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
    /// The parent's listening socket (UDS modes).
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,
    /// Exit with an error after this long without a ping (the parent is gone).
    #[arg(long, default_value_t = 10_000, value_name = "MS")]
    pub idle_timeout_ms: u64,
    /// Run on this CPU.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
}

/// Runs the peer: answers every ping of `args.mode` with a [`TorqueCommand`] carrying
/// the ping's `seq` and, in `sent_ns`, the moment (ns, `CLOCK_MONOTONIC`) the ping was
/// received, until the stop ping.
///
/// # Errors
/// Missing `--instance`/`--socket` for the mode, a bus or socket error, the parent
/// closing the connection or exiting, or no ping for `--idle-timeout-ms`.
pub fn peer(args: &PeerArgs) -> Result<(), IpcError> {
    let idle = Duration::from_millis(args.idle_timeout_ms);
    if let Some(cpu) = args.cpu {
        vsj_rt::pin_current_thread(&[cpu]).map_err(|source| IpcError::Pin { cpu, source })?;
    }
    // The parent's death re-parents this process: then there is no one to answer.
    let parent = std::os::unix::process::parent_id();
    let parent_alive = move || -> Result<(), IpcError> {
        if std::os::unix::process::parent_id() != parent {
            return Err(IpcError::ParentGone { pid: parent });
        }
        Ok(())
    };
    match args.mode {
        Mode::Iox2Event | Mode::Iox2Poll => {
            let Some(name) = &args.instance else {
                return Err(IpcError::NeedInstance(args.mode));
            };
            let instance = Instance::new(name).map_err(IpcError::InstanceName)?;
            let bus = Bus::open(&instance, "bench-ipc-peer").map_err(|source| IpcError::OpenBus {
                what: "opening the bus",
                source,
            })?;
            let mut link = Iox2Link::<TorqueCommand, SensorSample>::open(&bus, args.mode.is_poll())?;
            serve(&mut link, idle, &mut || {
                if bus.shutdown_requested() {
                    return Err(Interrupted.into());
                }
                parent_alive()
            })
        }
        Mode::UdsBlocking | Mode::UdsPoll => {
            let Some(path) = &args.socket else {
                return Err(IpcError::NeedSocket(args.mode));
            };
            let stream = UnixStream::connect(path).map_err(|source| IpcError::Connect {
                path: path.clone(),
                source,
            })?;
            let mut link = UdsLink::<TorqueCommand, SensorSample>::new(stream, args.mode.is_poll())?;
            // No bus here: SIGINT/SIGTERM keep their default action and end the peer.
            serve(&mut link, idle, &mut || parent_alive())
        }
    }
}

fn serve<L: Link<TorqueCommand, SensorSample>>(link: &mut L, idle: Duration, check: Check<'_>) -> Result<(), IpcError> {
    loop {
        let deadline = Instant::now() + idle;
        let Some((ping, received_ns)) = link.recv(deadline, check)? else {
            return Err(IpcError::Idle { ms: idle.as_millis() });
        };
        if ping.seq == STOP_SEQ {
            return Ok(());
        }
        // What a controller would answer (the work is negligible next to the hop).
        link.send(&TorqueCommand {
            seq: ping.seq,
            controller_id: PEER_CONTROLLER_ID,
            torque_a: 0.5 * (12.0 - ping.theta_a),
            torque_b: 0.5 * (12.0 - ping.theta_b),
            sent_ns: received_ns,
        })?;
    }
}
