//! The reader thread: bytes from the host, decoded into commands for the loop.

#[allow(clippy::wildcard_imports)]
use super::*;

/// What the reader thread found on the line.
#[derive(Debug, Clone, Copy)]
pub(super) enum RxEvent {
    /// A valid command frame, to apply at rig time `due_us`.
    Command {
        due_us: u64,
        header: Header,
        body: CommandFrame,
    },
    /// A sensor frame (echo): ignored.
    Echo,
    /// A rejected run.
    Rejected(DecodeError),
}

/// The reader thread: blocks on the master, stamps and decodes what arrives.
pub(super) struct ReaderCtx {
    pub(super) port: SerialPort,
    pub(super) clock: RigClock,
    pub(super) events: SyncSender<RxEvent>,
    pub(super) host: Arc<AtomicBool>,
    pub(super) stop: Arc<AtomicBool>,
    pub(super) command_tx_us: u64,
}

impl ReaderCtx {
    pub(super) fn run(self) {
        let mut decoder = Decoder::new();
        let mut buf = [0u8; 512];
        let mut last_error: Option<ErrorKind> = None;
        let fd = self.port.as_raw_fd();
        while !self.stop.load(Ordering::Relaxed) {
            match vsj_bus::wait::wait_readable(fd, READ_TIMEOUT) {
                // A host holds the slave open, it is just quiet (with none, the master
                // is readable and the read fails with EIO).
                Ok(false) => {
                    self.host.store(true, Ordering::Relaxed);
                    continue;
                }
                Ok(true) => {}
                Err(e) => {
                    warn!("waiting on the pty: {e}");
                    std::thread::sleep(NO_HOST_RETRY);
                    continue;
                }
            }
            match self.port.read(&mut buf) {
                Ok(0) => self.no_host(&mut decoder),
                Ok(n) => {
                    self.host.store(true, Ordering::Relaxed);
                    let arrival = self.clock.now_us();
                    for &byte in buf.get(..n).unwrap_or_default() {
                        let event = match decoder.feed(byte) {
                            None => continue,
                            Some(Ok(Frame::Command { header, body })) => RxEvent::Command {
                                due_us: arrival + self.command_tx_us,
                                header,
                                body,
                            },
                            Some(Ok(Frame::Sensor { .. })) => RxEvent::Echo,
                            Some(Err(e)) => RxEvent::Rejected(e),
                        };
                        if self.events.send(event).is_err() {
                            return; // the main loop has ended
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::TimedOut => {
                    // A host holds the slave open, it is just quiet.
                    self.host.store(true, Ordering::Relaxed);
                }
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.raw_os_error() == Some(libc::EIO) => self.no_host(&mut decoder),
                Err(e) => {
                    if last_error != Some(e.kind()) {
                        warn!("reading the pty: {e}");
                        last_error = Some(e.kind());
                    }
                    std::thread::sleep(NO_HOST_RETRY);
                }
            }
        }
    }

    /// Every slave fd is closed: no host. Forget any partial frame and poll again soon.
    pub(super) fn no_host(&self, decoder: &mut Decoder) {
        self.host.store(false, Ordering::Relaxed);
        decoder.reset();
        std::thread::sleep(NO_HOST_RETRY);
    }
}
