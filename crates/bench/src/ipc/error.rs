//! Why `vsj bench ipc`, the wake-up probe or the peer failed.

use std::io;
use std::path::PathBuf;
use std::process::ExitStatus;

use vsj_bus::{AdminError, Instance, InstanceError, OpenError, PortError, PublishError, ReceiveError, WaitError};

use super::Mode;
use crate::Interrupted;

/// An error of the IPC benchmark (parent or peer). Timeouts are in whole seconds
/// (`secs`) or milliseconds (`ms`), as their names say.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// `--round-trips` is 0.
    #[error("--round-trips must be at least 1")]
    NoRoundTrips,
    /// `--round-trips` + `--warmup` is above `max`.
    #[error("--round-trips + --warmup must be at most {max}")]
    TooManyRoundTrips {
        /// The largest sum allowed.
        max: usize,
    },
    /// `--instance` is not a valid instance name.
    #[error("--instance")]
    InstanceName(#[source] InstanceError),
    /// The nodes of the instance could not be listed.
    #[error("looking at instance {instance}")]
    ListNodes {
        /// The instance.
        instance: Instance,
        /// Why.
        #[source]
        source: AdminError,
    },
    /// The instance has live processes (a running stack's?).
    #[error(
        "instance {instance} has {alive} live process(es); the benchmark needs an instance of its own \
         (leave out --instance for a fresh one)"
    )]
    InstanceInUse {
        /// The instance.
        instance: Instance,
        /// Its live nodes.
        alive: usize,
    },
    /// The running executable's path is unknown, so the peer cannot be found.
    #[error("finding this program's path to start the peer")]
    CurrentExe(#[source] io::Error),
    /// The peer program is not next to the running executable.
    #[error(
        "{} not found next to {} (looked for {}); build it with `cargo build --release`",
        super::PEER_PROGRAM,
        .exe.display(),
        .path.display()
    )]
    PeerNotFound {
        /// The running executable.
        exe: PathBuf,
        /// Where the peer was looked for.
        path: PathBuf,
    },
    /// The socket directory could not be created.
    #[error("creating {}", .path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The socket directory could not be removed.
    #[error("removing {}", .path.display())]
    RemoveDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The instance's files could not be removed.
    #[error("removing the files of instance {instance}")]
    RemoveFiles {
        /// The instance.
        instance: Instance,
        /// Why.
        #[source]
        source: AdminError,
    },
    /// The bus could not be opened.
    #[error("{what}")]
    OpenBus {
        /// Whose bus.
        what: &'static str,
        /// Why.
        #[source]
        source: OpenError,
    },
    /// A publisher or subscriber could not be created.
    #[error("{what}")]
    Port {
        /// Which port.
        what: &'static str,
        /// Why.
        #[source]
        source: PortError,
    },
    /// The waiter could not be created.
    #[error("creating the waiter")]
    Waiter(#[source] WaitError),
    /// Publishing failed.
    #[error(transparent)]
    Publish(#[from] PublishError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// Waiting for a notification failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// A socket could not be set up (blocking mode, timeouts).
    #[error(transparent)]
    Socket(#[from] io::Error),
    /// The listening socket could not be bound.
    #[error("binding {}", .path.display())]
    Bind {
        /// The socket's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The peer's connection could not be accepted.
    #[error("accepting the peer's connection")]
    Accept(#[source] io::Error),
    /// The peer could not connect to the parent's socket.
    #[error("connecting to {}", .path.display())]
    Connect {
        /// The socket's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// Writing to the socket failed.
    #[error("writing to the socket")]
    Write(#[source] io::Error),
    /// Reading from the socket failed.
    #[error("reading from the socket")]
    Read(#[source] io::Error),
    /// A write returned 0 bytes.
    #[error("the connection was closed")]
    Closed,
    /// A read returned 0 bytes.
    #[error("the connection was closed by the other side")]
    ClosedByOtherSide,
    /// A non-blocking socket stayed full.
    #[error("the socket stayed full for {secs} s")]
    SocketFull {
        /// How long, s.
        secs: u64,
    },
    /// Ctrl-C (SIGINT or SIGTERM).
    #[error(transparent)]
    Interrupted(#[from] Interrupted),
    /// The peer could not be started.
    #[error("starting the peer {}", .program.display())]
    Spawn {
        /// The peer program.
        program: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The peer's state could not be read.
    #[error("checking on the peer")]
    TryWait(#[source] io::Error),
    /// The peer process ended before it was told to.
    #[error("the peer exited ({0})")]
    PeerExited(ExitStatus),
    /// The peer process ended, which explains the error `source`.
    #[error("the peer exited ({status})")]
    PeerExitedDuring {
        /// How it ended.
        status: ExitStatus,
        /// The error its end caused.
        #[source]
        source: Box<IpcError>,
    },
    /// The peer exited unsuccessfully after the stop message.
    #[error("the peer failed ({0})")]
    PeerFailed(ExitStatus),
    /// The peer did not exit after the stop message.
    #[error("the peer did not exit within {secs} s of the stop message")]
    PeerStayed {
        /// How long it was given, s.
        secs: u64,
    },
    /// The peer did not connect to the socket in time.
    #[error("the peer did not connect within {secs} s")]
    NoConnection {
        /// How long it was given, s.
        secs: u64,
    },
    /// The peer answered no hello in time.
    #[error("the peer did not answer within {secs} s of its start")]
    NoHello {
        /// How long it was given, s.
        secs: u64,
    },
    /// A ping went unanswered.
    #[error("no answer to ping {seq} within {secs} s")]
    NoAnswer {
        /// The ping's `seq`.
        seq: u64,
        /// How long it was given, s.
        secs: u64,
    },
    /// What went wrong while the parent was `what` (starting the peer, waiting for its
    /// connection).
    #[error("{what}")]
    While {
        /// What the parent was doing.
        what: &'static str,
        /// The error.
        #[source]
        source: Box<IpcError>,
    },
    /// One mode's measurement failed.
    #[error("mode {}", .mode.name())]
    Mode {
        /// The mode.
        mode: Mode,
        /// Why.
        #[source]
        source: Box<IpcError>,
    },
    /// The peer could not be pinned to its CPU.
    #[error("pinning the peer to CPU {cpu}")]
    Pin {
        /// The CPU.
        cpu: usize,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The peer's parent (the benchmark) has exited.
    #[error("the benchmark (pid {pid}) is gone")]
    ParentGone {
        /// The benchmark's pid.
        pid: u32,
    },
    /// The peer needs `--instance` for an iceoryx2 mode.
    #[error("--instance is required for mode {}", .0.name())]
    NeedInstance(Mode),
    /// The peer needs `--socket` for a socket mode.
    #[error("--socket is required for mode {}", .0.name())]
    NeedSocket(Mode),
    /// The peer got no ping for `ms` milliseconds.
    #[error("no ping for {ms} ms: is the parent gone?")]
    Idle {
        /// How long, ms.
        ms: u128,
    },
    /// The report could not be written as JSON.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

impl IpcError {
    /// Whether this is Ctrl-C or the peer's end, or caused by either: such an error
    /// explains itself.
    pub(super) fn is_interrupt_or_peer_exit(&self) -> bool {
        match self {
            IpcError::Interrupted(_) | IpcError::PeerExited(_) | IpcError::PeerExitedDuring { .. } => true,
            IpcError::While { source, .. } | IpcError::Mode { source, .. } => source.is_interrupt_or_peer_exit(),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Chain;

    #[test]
    fn wrapped_errors_read_as_one_chain_and_keep_their_cause() {
        let e = IpcError::Mode {
            mode: Mode::UdsPoll,
            source: Box::new(IpcError::While {
                what: "starting the peer",
                source: Box::new(Interrupted.into()),
            }),
        };
        assert_eq!(
            Chain(&e).to_string(),
            "mode uds-poll: starting the peer: interrupted (Ctrl-C)"
        );
        assert!(e.is_interrupt_or_peer_exit());
        assert!(!IpcError::Closed.is_interrupt_or_peer_exit());
    }
}
