//! What vsj-io waits on: the sensor frames on the port, and the active controller's
//! command on the bus.

use std::io::ErrorKind;

use serial2::SerialPort;
use vsj_bus::{Publisher, SensorSample, Subscriber, TorqueCommand, WaitSource, Waiter, monotonic_ns};
use vsj_wire::Frame;

use super::HOUSEKEEPING_ALLOWANCE_NS;
use super::core::IoCycle;

/// Why reading the port stopped.
#[derive(Debug, thiserror::Error)]
pub(super) enum PortReadError {
    /// The rig closed the line (read returned 0).
    #[error("closed by the rig")]
    Closed,
    /// The read failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// Sleeping on the port failed.
    #[error(transparent)]
    Wait(#[from] vsj_bus::WaitError),
}

/// The sensor frames on the serial port, as a [`WaitSource`]: `take` reads whatever the
/// port holds (never blocking) and yields once at least one whole frame is decoded.
pub(super) struct PortFrames<'a> {
    pub(super) port: &'a SerialPort,
    pub(super) decoder: &'a mut vsj_wire::Decoder,
    pub(super) frames: &'a mut Vec<Frame>,
    pub(super) fds: [libc::pollfd; 1],
    pub(super) buf: [u8; 512],
    /// The loop's ports, whose new connections (a controller started or gone) are made
    /// here, while the frame is not yet in, rather than inside the cycle.
    pub(super) sensors: &'a Publisher<SensorSample>,
    pub(super) torque: &'a Subscriber<TorqueCommand>,
}

impl WaitSource for PortFrames<'_> {
    type Item = ();
    type Error = PortReadError;

    fn take(&mut self) -> Result<Option<()>, PortReadError> {
        loop {
            match self.port.read(&mut self.buf) {
                Ok(0) => return Err(PortReadError::Closed),
                Ok(n) => {
                    let frames = &mut *self.frames;
                    self.decoder.push(self.buf.get(..n).unwrap_or(&[]), |f| frames.push(f));
                }
                Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => break,
                // A signal (SIGTERM: the caller disables the motors first).
                Err(e) if e.kind() == ErrorKind::Interrupted => break,
                Err(e) => return Err(PortReadError::Io(e)),
            }
        }
        let got = self.frames.iter().any(|f| matches!(f, Frame::Sensor { .. }));
        if !got {
            // Slack: the frame is not in yet. Cheap when nothing changed.
            if let Err(e) = self.sensors.update_connections() {
                tracing::debug!("sensor publisher connections: {e}");
            }
            if let Err(e) = self.torque.update_connections() {
                tracing::debug!("torque subscriber connections: {e}");
            }
        }
        Ok(got.then_some(()))
    }

    fn fds(&mut self) -> &mut [libc::pollfd] {
        &mut self.fds
    }

    fn clear(&mut self) -> Result<(), PortReadError> {
        Ok(())
    }
}

/// The active controller's command for one cycle, as a [`WaitSource`]; commands of other
/// controllers seen meanwhile are noted as standby.
pub(super) struct Commands<'a> {
    pub(super) torque: &'a Subscriber<TorqueCommand>,
    pub(super) waiter: &'a mut Waiter,
    pub(super) cycle: &'a mut IoCycle,
    /// vsj-io's own time in the drains beyond [`HOUSEKEEPING_ALLOWANCE`] (connecting a
    /// new controller's publisher), ns: it extends the deadline.
    pub(super) own_work_ns: u64,
}

impl WaitSource for Commands<'_> {
    type Item = TorqueCommand;
    type Error = vsj_bus::WaitError;

    fn take(&mut self) -> Result<Option<TorqueCommand>, vsj_bus::WaitError> {
        let t0 = monotonic_ns();
        let mut got = None;
        let cycle = &mut *self.cycle;
        let drained = self.torque.drain(|c| {
            if cycle.offer(&c) {
                got = Some(c);
            }
        });
        if let Err(e) = drained {
            tracing::warn!("torque receive failed: {e}");
        }
        let spent = monotonic_ns().saturating_sub(t0);
        self.own_work_ns += spent.saturating_sub(HOUSEKEEPING_ALLOWANCE_NS);
        Ok(got)
    }

    fn fds(&mut self) -> &mut [libc::pollfd] {
        self.waiter.fds_mut()
    }

    fn clear(&mut self) -> Result<(), vsj_bus::WaitError> {
        self.waiter.clear()
    }
}
