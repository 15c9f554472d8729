//! The transports: iceoryx2 through vsj-bus, and a Unix-domain stream socket.

use std::io::{self, Read as _, Write as _};
use std::marker::PhantomData;
use std::os::unix::net::UnixStream;
use std::time::Instant;

use vsj_bus::{Bus, Message, WaitOutcome, Waiter, monotonic_ns};

use super::frame::{Frame, MAX_FRAME};
use super::{IpcError, REPLY_TIMEOUT, SLICE, SPIN_CHECK_EVERY};
use crate::Interrupted;

/// One end of a ping-pong: sends `Out`, receives `In`.
pub(super) trait Link<Out, In> {
    fn send(&mut self, value: &Out) -> Result<(), IpcError>;

    /// The next `In` and the `monotonic_ns()` right after it was received; `None` if
    /// `deadline` passed first. While waiting, `check` is called about every
    /// [`SLICE`]; its error ends the wait. [`Interrupted`] if a bus wait says so.
    fn recv(&mut self, deadline: Instant, check: Check<'_>) -> Result<Option<(In, u64)>, IpcError>;
}

/// What a long wait checks now and then (Ctrl-C, the other process alive).
pub(super) type Check<'a> = &'a mut dyn FnMut() -> Result<(), IpcError>;

/// iceoryx2 through vsj-bus; with a [`Waiter`] (event-driven) or busy `receive`.
pub(super) struct Iox2Link<Out: Message, In: Message> {
    publisher: vsj_bus::Publisher<Out>,
    subscriber: vsj_bus::Subscriber<In>,
    waiter: Option<Waiter>,
}

impl<Out: Message, In: Message> Iox2Link<Out, In> {
    pub(super) fn open(bus: &Bus, poll: bool) -> Result<Self, IpcError> {
        let publisher = bus.publisher::<Out>().map_err(|source| IpcError::Port {
            what: "creating the publisher",
            source,
        })?;
        let subscriber = bus.subscriber::<In>().map_err(|source| IpcError::Port {
            what: "creating the subscriber",
            source,
        })?;
        let waiter = if poll {
            None
        } else {
            Some(subscriber.waiter().map_err(IpcError::Waiter)?)
        };
        Ok(Self {
            publisher,
            subscriber,
            waiter,
        })
    }
}

impl<Out: Message, In: Message> Link<Out, In> for Iox2Link<Out, In> {
    fn send(&mut self, value: &Out) -> Result<(), IpcError> {
        if self.waiter.is_some() {
            self.publisher.publish_and_notify(*value)?;
        } else {
            self.publisher.publish(*value)?;
        }
        Ok(())
    }

    fn recv(&mut self, deadline: Instant, check: Check<'_>) -> Result<Option<(In, u64)>, IpcError> {
        let mut spin = Spin::new(deadline);
        match &self.waiter {
            // As vsj's nodes do: wait, then take what arrived.
            Some(waiter) => loop {
                if let Some(value) = self.subscriber.receive()? {
                    return Ok(Some((value, monotonic_ns())));
                }
                let now = Instant::now();
                if now >= deadline {
                    return Ok(None);
                }
                spin.check_if_due(now, check)?;
                match waiter.wait((deadline - now).min(SLICE))? {
                    WaitOutcome::Interrupted => return Err(Interrupted.into()),
                    WaitOutcome::Notified | WaitOutcome::Timeout => {}
                }
            },
            None => loop {
                if let Some(value) = self.subscriber.receive()? {
                    return Ok(Some((value, monotonic_ns())));
                }
                if spin.expired(check)? {
                    return Ok(None);
                }
            },
        }
    }
}

/// The deadline and the [`Check`] of a wait, kept off most iterations of a busy loop.
struct Spin {
    deadline: Instant,
    next_check: Instant,
    count: u32,
}

impl Spin {
    fn new(deadline: Instant) -> Self {
        Self {
            deadline,
            next_check: Instant::now() + SLICE,
            count: 0,
        }
    }

    /// Calls `check` if a [`SLICE`] has passed since the last call.
    fn check_if_due(&mut self, now: Instant, check: Check<'_>) -> Result<(), IpcError> {
        if now >= self.next_check {
            check()?;
            self.next_check = now + SLICE;
        }
        Ok(())
    }

    /// Call after each failed attempt of a busy loop: whether the deadline has passed.
    fn expired(&mut self, check: Check<'_>) -> Result<bool, IpcError> {
        std::hint::spin_loop();
        self.count = self.count.wrapping_add(1);
        if !self.count.is_multiple_of(SPIN_CHECK_EVERY) {
            return Ok(false);
        }
        let now = Instant::now();
        self.check_if_due(now, check)?;
        Ok(now >= self.deadline)
    }
}

/// A Unix-domain stream socket carrying fixed-size frames: blocking (reads time out
/// every [`SLICE`] to look at the deadline) or non-blocking with busy reads.
pub(super) struct UdsLink<Out: Frame, In: Frame> {
    stream: UnixStream,
    poll: bool,
    rx: [u8; MAX_FRAME],
    filled: usize,
    _types: PhantomData<(Out, In)>,
}

impl<Out: Frame, In: Frame> UdsLink<Out, In> {
    pub(super) fn new(stream: UnixStream, poll: bool) -> Result<Self, IpcError> {
        if poll {
            stream.set_nonblocking(true)?;
        } else {
            stream.set_nonblocking(false)?;
            stream.set_read_timeout(Some(SLICE))?;
            stream.set_write_timeout(Some(REPLY_TIMEOUT))?;
        }
        Ok(Self {
            stream,
            poll,
            rx: [0; MAX_FRAME],
            filled: 0,
            _types: PhantomData,
        })
    }
}

fn would_block(e: &io::Error) -> bool {
    matches!(e.kind(), io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut)
}

impl<Out: Frame, In: Frame> Link<Out, In> for UdsLink<Out, In> {
    fn send(&mut self, value: &Out) -> Result<(), IpcError> {
        let mut frame = [0; MAX_FRAME];
        value.encode(&mut frame[..Out::LEN]);
        let mut sent = 0;
        let mut spin = Spin::new(Instant::now() + REPLY_TIMEOUT);
        while sent < Out::LEN {
            match self.stream.write(&frame[sent..Out::LEN]) {
                Ok(0) => return Err(IpcError::Closed),
                Ok(n) => sent += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                // Only in non-blocking mode: the socket buffer is full.
                Err(e) if would_block(&e) && self.poll => {
                    if spin.expired(&mut || Ok(()))? {
                        return Err(IpcError::SocketFull {
                            secs: REPLY_TIMEOUT.as_secs(),
                        });
                    }
                }
                Err(e) => return Err(IpcError::Write(e)),
            }
        }
        Ok(())
    }

    fn recv(&mut self, deadline: Instant, check: Check<'_>) -> Result<Option<(In, u64)>, IpcError> {
        let mut spin = Spin::new(deadline);
        loop {
            match self.stream.read(&mut self.rx[self.filled..In::LEN]) {
                Ok(0) => return Err(IpcError::ClosedByOtherSide),
                Ok(n) => {
                    self.filled += n;
                    if self.filled == In::LEN {
                        let received_ns = monotonic_ns();
                        self.filled = 0;
                        return Ok(Some((In::decode(&self.rx[..In::LEN]), received_ns)));
                    }
                }
                Err(e) if would_block(&e) && self.poll => {
                    if spin.expired(check)? {
                        return Ok(None);
                    }
                }
                Err(e) if would_block(&e) || e.kind() == io::ErrorKind::Interrupted => {
                    // A blocking read's time slice ended, or a signal cut it short.
                    check()?;
                    if Instant::now() >= deadline {
                        return Ok(None);
                    }
                }
                Err(e) => return Err(IpcError::Read(e)),
            }
        }
    }
}
