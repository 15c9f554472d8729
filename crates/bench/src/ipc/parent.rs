//! The parent's side of a mode: starts the peer, says hello, measures the round trips,
//! stops the peer.

use std::io;
use std::os::unix::net::{UnixListener, UnixStream};
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use vsj_bus::{Bus, SensorSample, TorqueCommand, monotonic_ns};
use vsj_stats::Histogram;

use super::link::{Iox2Link, Link, UdsLink};
use super::report::{ModeResult, percentiles_of};
use super::{
    HELLO_SEQ, INTERRUPT_CHECK_EVERY, IpcError, Mode, PEER_CONTROLLER_ID, PEER_PROGRAM, REPLY_TIMEOUT, STOP_SEQ,
    Scratch,
};
use crate::Interrupted;

/// The peer program of this build: [`PEER_PROGRAM`] in the running executable's
/// directory.
pub(super) fn peer_program() -> Result<PathBuf, IpcError> {
    let exe = std::env::current_exe().map_err(IpcError::CurrentExe)?;
    let path = exe
        .parent()
        .map_or_else(|| PathBuf::from(PEER_PROGRAM), |dir| dir.join(PEER_PROGRAM));
    if path.is_file() {
        Ok(path)
    } else {
        Err(IpcError::PeerNotFound { exe, path })
    }
}

/// Everything the parent's modes share.
pub(super) struct Parent<'a> {
    pub bus: &'a Bus,
    pub scratch: &'a Scratch,
    /// The peer program.
    pub program: &'a Path,
    pub warmup: usize,
    pub round_trips: usize,
}

impl Parent<'_> {
    fn interrupted(&self) -> bool {
        self.bus.shutdown_requested()
    }

    /// What a long wait checks about every [`SLICE`](super::SLICE): Ctrl-C, and the peer
    /// alive.
    fn check(&self, peer: &mut Peer) -> Result<(), IpcError> {
        if self.interrupted() {
            return Err(Interrupted.into());
        }
        if let Some(status) = peer.try_wait()? {
            return Err(IpcError::PeerExited(status));
        }
        Ok(())
    }

    /// One mode against a freshly started peer.
    pub fn measure(&self, mode: Mode) -> Result<ModeResult, IpcError> {
        self.measure_inner(mode).map_err(|e| IpcError::Mode {
            mode,
            source: Box::new(e),
        })
    }

    fn measure_inner(&self, mode: Mode) -> Result<ModeResult, IpcError> {
        match mode {
            Mode::Iox2Event | Mode::Iox2Poll => {
                // Ports before the peer, so its first answers find a subscriber.
                let mut link = Iox2Link::<SensorSample, TorqueCommand>::open(self.bus, mode.is_poll())?;
                let mut peer = Peer::spawn(self.program, mode, self.scratch, None)?;
                self.exchange(&mut link, &mut peer)
            }
            Mode::UdsBlocking | Mode::UdsPoll => {
                let path = self.scratch.socket(mode);
                let listener = UnixListener::bind(&path).map_err(|source| IpcError::Bind {
                    path: path.clone(),
                    source,
                })?;
                let mut peer = Peer::spawn(self.program, mode, self.scratch, Some(&path))?;
                let stream = self.accept(&listener, &mut peer)?;
                drop(listener);
                let _ = std::fs::remove_file(&path);
                let mut link = UdsLink::<SensorSample, TorqueCommand>::new(stream, mode.is_poll())?;
                self.exchange(&mut link, &mut peer)
            }
        }
    }

    /// The peer's connection, within [`REPLY_TIMEOUT`].
    fn accept(&self, listener: &UnixListener, peer: &mut Peer) -> Result<UnixStream, IpcError> {
        listener.set_nonblocking(true)?;
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            match listener.accept() {
                Ok((stream, _)) => return Ok(stream),
                Err(e) if matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted) => {}
                Err(e) => return Err(IpcError::Accept(e)),
            }
            self.check(peer).map_err(|e| IpcError::While {
                what: "waiting for the peer to connect",
                source: Box::new(e),
            })?;
            if Instant::now() >= deadline {
                return Err(IpcError::NoConnection {
                    secs: REPLY_TIMEOUT.as_secs(),
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Hello, warm-up, measured round trips, stop; then the peer must exit cleanly.
    fn exchange<L: Link<SensorSample, TorqueCommand>>(
        &self,
        link: &mut L,
        peer: &mut Peer,
    ) -> Result<ModeResult, IpcError> {
        let result = self.exchange_inner(link, peer);
        match result {
            // A broken pipe or a bus error is explained by the peer's end, if it has
            // ended (give it a moment to become reapable).
            Err(e) if !peer.finished && !e.is_interrupt_or_peer_exit() => {
                let until = Instant::now() + Duration::from_millis(200);
                while Instant::now() < until {
                    if let Ok(Some(status)) = peer.try_wait() {
                        return Err(IpcError::PeerExitedDuring {
                            status,
                            source: Box::new(e),
                        });
                    }
                    std::thread::sleep(Duration::from_millis(5));
                }
                Err(e)
            }
            result => result,
        }
    }

    fn exchange_inner<L: Link<SensorSample, TorqueCommand>>(
        &self,
        link: &mut L,
        peer: &mut Peer,
    ) -> Result<ModeResult, IpcError> {
        self.hello(link, peer)?;

        let total = self.warmup + self.round_trips;
        let mut rtt = Histogram::new();
        let mut one_way = Histogram::new();
        for seq in 1..=total as u64 {
            if seq.is_multiple_of(INTERRUPT_CHECK_EVERY) && self.interrupted() {
                return Err(Interrupted.into());
            }
            let t0 = monotonic_ns();
            link.send(&ping(seq, t0))?;
            let deadline = Instant::now() + REPLY_TIMEOUT;
            let (pong, t1) = loop {
                match link.recv(deadline, &mut || self.check(peer))? {
                    Some((pong, t1)) if pong.seq == seq => break (pong, t1),
                    Some(_) => {} // a late answer to a hello
                    None => {
                        return Err(IpcError::NoAnswer {
                            seq,
                            secs: REPLY_TIMEOUT.as_secs(),
                        });
                    }
                }
            };
            if seq > self.warmup as u64 {
                rtt.record_ns(t1.saturating_sub(t0));
                one_way.record_ns(pong.sent_ns.saturating_sub(t0));
            }
        }

        link.send(&ping(STOP_SEQ, monotonic_ns()))?;
        peer.finish(REPLY_TIMEOUT)?;
        Ok(ModeResult {
            count: usize::try_from(rtt.len()).unwrap_or(usize::MAX),
            rtt_us: percentiles_of(&rtt),
            one_way_us: percentiles_of(&one_way),
        })
    }

    /// Sends hellos until one is answered: then the peer is up and both directions
    /// are connected.
    fn hello<L: Link<SensorSample, TorqueCommand>>(&self, link: &mut L, peer: &mut Peer) -> Result<(), IpcError> {
        let starting = |e| IpcError::While {
            what: "starting the peer",
            source: Box::new(e),
        };
        let deadline = Instant::now() + REPLY_TIMEOUT;
        loop {
            self.check(peer).map_err(starting)?;
            let now = Instant::now();
            if now >= deadline {
                return Err(IpcError::NoHello {
                    secs: REPLY_TIMEOUT.as_secs(),
                });
            }
            link.send(&ping(HELLO_SEQ, monotonic_ns()))?;
            let retry = (now + Duration::from_millis(10)).min(deadline);
            while let Some((pong, _)) = link.recv(retry, &mut || self.check(peer))? {
                if pong.seq == HELLO_SEQ {
                    return Ok(());
                }
            }
        }
    }
}

/// A ping as vsj-io would publish it: plausible values, the send stamp in `host_rx_ns`.
pub(super) fn ping(seq: u64, sent_ns: u64) -> SensorSample {
    SensorSample {
        seq,
        rig_time_us: seq.wrapping_mul(1000),
        host_rx_ns: sent_ns,
        theta_a: 12.5,
        theta_b: 11.25,
        omega_a: 0.5,
        omega_b: -0.5,
        force_a: 40.0,
        force_b: 38.0,
        theta_j: 0.1,
        omega_j: 0.01,
        torque_a: 0.02,
        torque_b: -0.02,
        controller_id: PEER_CONTROLLER_ID,
        rig_flags: 0,
        io_flags: SensorSample::MOTORS_ENABLED,
    }
}

/// The peer process, killed (by pid) and reaped when dropped unless it has exited.
struct Peer {
    child: Option<Child>,
    /// Exited successfully after the stop message.
    finished: bool,
}

impl Peer {
    fn spawn(program: &Path, mode: Mode, scratch: &Scratch, socket: Option<&Path>) -> Result<Self, IpcError> {
        let mut command = Command::new(program);
        command.args(["--mode", mode.name(), "--instance", scratch.instance.as_str()]);
        if let Some((_, peer_cpu)) = scratch.cpus {
            command.arg("--cpu").arg(peer_cpu.to_string());
        }
        if let Some(socket) = socket {
            command.arg("--socket").arg(socket);
        }
        command
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            // Its own process group: Ctrl-C in the terminal reaches only the parent,
            // which then stops the peer itself.
            .process_group(0);
        let child = command.spawn().map_err(|source| IpcError::Spawn {
            program: program.to_path_buf(),
            source,
        })?;
        Ok(Self {
            child: Some(child),
            finished: false,
        })
    }

    /// The peer's exit status once it has exited.
    fn try_wait(&mut self) -> Result<Option<ExitStatus>, IpcError> {
        match &mut self.child {
            Some(child) => child.try_wait().map_err(IpcError::TryWait),
            None => Ok(None),
        }
    }

    /// Waits up to `timeout` for the peer to exit; it must exit successfully.
    fn finish(&mut self, timeout: Duration) -> Result<(), IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.try_wait()? {
                if status.success() {
                    self.finished = true;
                    return Ok(());
                }
                return Err(IpcError::PeerFailed(status));
            }
            if Instant::now() >= deadline {
                return Err(IpcError::PeerStayed {
                    secs: timeout.as_secs(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            // Harmless if it has exited: std does not signal a reaped child.
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
