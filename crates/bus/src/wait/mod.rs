//! Waiting on the bus.
//!
//! - [`Waiter`]: sleep until a publisher on a watched topic notifies (`event`).
//! - [`CycleWaiter`]: wait for what arrives once per cycle by a [`WaitPolicy`]
//!   (`event`, `spin` or `hybrid`); [`Pacer`]: sleep until a time by one.
//! - [`slow_wake`](mod@slow_wake): fault injection that makes every blocking wait
//!   return late, as on a host that is slow to wake a process.
//!
//! Every blocking wait goes through one `ppoll` ([`sys`]), so the knob applies to all.

use core::ops::ControlFlow;
use core::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;

use crate::bus::{Subscriber, Svc, shutdown_requested};
use crate::error::{WaitError, src};
use crate::time::monotonic_ns;
use crate::topic::{Message, Topic};

pub mod cadence;
mod cycle;
mod policy;
pub mod slow_wake;
pub(crate) mod sys;

pub use cycle::{Arrival, Caught, CycleWaiter, Pacer, WaitSource, WaitStats, Waited};
pub use policy::{ParseWaitModeError, SPIN_LIMIT_ENV, WAIT_ENV, WaitConfigError, WaitMode, WaitPolicy};
pub use sys::{SystemClock, WaitClock, Woke, pollfd};

/// Why a wait returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitOutcome {
    /// A publisher on a watched topic notified: drain the subscriber(s). (It may be a
    /// sample already drained, so finding nothing is possible and harmless.)
    Notified,
    /// The timeout passed without a notification.
    Timeout,
    /// SIGINT or SIGTERM arrived (or [`request_shutdown`](crate::request_shutdown) was
    /// called): end the loop and shut down. Every later wait returns this at once.
    Interrupted,
}

/// Puts the process to sleep until a publisher on one of the watched topics calls
/// [`Publisher::publish_and_notify`](crate::Publisher::publish_and_notify), a timeout
/// passes, or a shutdown is requested.
///
/// Use: wait, and on [`WaitOutcome::Notified`] drain the subscriber
/// ([`Subscriber::latest`] or [`Subscriber::drain`]). Pending notifications are
/// consumed inside `wait` *before* it returns, so a sample that arrives while the
/// caller drains leaves a fresh notification behind: no wake-up is lost.
///
/// Samples that were queued before the waiter existed (including history handed to a
/// late subscriber) did not notify it: drain the subscriber once before the first
/// wait.
///
/// In a multi-threaded process a signal may be delivered to another thread; the
/// waiter then notices it at its next wake-up or timeout. Use a finite timeout
/// (100 ms to 1 s) so shutdown stays prompt.
///
/// Each watched topic gets its own listener, which takes one of the topic's
/// [`Qos::max_listeners`](crate::Qos::max_listeners) slots; a waiter watches at most
/// [`Waiter::MAX_TOPICS`] topics.
#[derive(Debug)]
pub struct Waiter {
    listeners: Vec<(Topic, Listener<Svc>)>,
    /// The listeners' descriptors, in `listeners` order, so that a wait neither
    /// allocates nor asks iceoryx2 for them.
    pollfds: [libc::pollfd; Waiter::MAX_TOPICS],
}

impl Waiter {
    /// Most topics one waiter watches.
    pub const MAX_TOPICS: usize = 8;

    /// A waiter watching nothing yet; add topics with [`Waiter::watch`].
    ///
    /// # Errors
    /// None today; the `Result` is kept for waiters that need system resources.
    pub fn new() -> Result<Self, WaitError> {
        Ok(Self {
            listeners: Vec::new(),
            pollfds: [sys::pollfd(-1); Waiter::MAX_TOPICS],
        })
    }

    /// Also wake when `subscriber`'s topic is notified.
    ///
    /// # Errors
    /// [`WaitError::Port`] if the topic has no free listener slot,
    /// [`WaitError::TooManyTopics`] if this waiter already watches [`Waiter::MAX_TOPICS`].
    #[allow(unsafe_code)]
    pub fn watch<T: Message>(&mut self, subscriber: &Subscriber<T>) -> Result<(), WaitError> {
        let Some(slot) = self.pollfds.get_mut(self.listeners.len()) else {
            return Err(WaitError::TooManyTopics {
                max: Waiter::MAX_TOPICS,
            });
        };
        let listener = subscriber.listener()?;
        // SAFETY: the descriptor is only polled, never closed or read through this copy;
        // the listener owns it and lives as long as the waiter.
        slot.fd = unsafe { listener.file_descriptor().native_handle() };
        self.listeners.push((T::TOPIC, listener));
        Ok(())
    }

    /// The watched topics.
    #[must_use]
    pub fn topics(&self) -> Vec<Topic> {
        self.listeners.iter().map(|(t, _)| *t).collect()
    }

    /// The watched listeners' descriptors, for a [`WaitSource`] built on this waiter.
    pub fn fds_mut(&mut self) -> &mut [libc::pollfd] {
        let n = self.listeners.len();
        self.pollfds.get_mut(..n).unwrap_or_default()
    }

    /// Consumes every pending notification without blocking; call before sleeping on
    /// [`Waiter::fds_mut`], then look for data once more.
    ///
    /// # Errors
    /// [`WaitError::Listener`] if a listener cannot be read.
    pub fn clear(&self) -> Result<(), WaitError> {
        for (topic, listener) in &self.listeners {
            listener.try_wait(|_| {}).map_err(|e| WaitError::Listener {
                topic: *topic,
                source: src(e),
            })?;
        }
        Ok(())
    }

    /// Waits at most `timeout` (`Duration::MAX`: forever) for a notification.
    ///
    /// # Errors
    /// [`WaitError::Empty`] if nothing is watched, [`WaitError`] if polling or a
    /// listener fails.
    pub fn wait(&self, timeout: Duration) -> Result<WaitOutcome, WaitError> {
        if self.listeners.is_empty() {
            return Err(WaitError::Empty);
        }
        let deadline = (timeout != Duration::MAX)
            .then(|| monotonic_ns().saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX)));
        loop {
            if sys::poll_signals() {
                return Ok(WaitOutcome::Interrupted);
            }
            // ppoll writes `revents`: poll a copy on the stack.
            let mut fds = self.pollfds;
            let n = self.listeners.len();
            let woke = sys::block(fds.get_mut(..n).unwrap_or_default(), deadline)?;
            let mut notified = false;
            for ((topic, listener), fd) in self.listeners.iter().zip(&fds) {
                if sys::readable(fd) {
                    notified = true;
                    // Consume the notifications now, before the caller drains the
                    // subscriber (see the type's doc).
                    listener.try_wait(|_| {}).map_err(|e| WaitError::Listener {
                        topic: *topic,
                        source: src(e),
                    })?;
                }
            }
            if notified {
                return Ok(WaitOutcome::Notified);
            }
            if sys::poll_signals() {
                return Ok(WaitOutcome::Interrupted);
            }
            // Timed out, or woken by a signal that was not SIGINT/SIGTERM.
            if woke == sys::Woke::TimedOut || deadline.is_some_and(|d| monotonic_ns() >= d) {
                return Ok(WaitOutcome::Timeout);
            }
        }
    }

    /// Runs an event loop: waits (at most `timeout` each time) and calls `f` with each
    /// outcome until `f` returns [`ControlFlow::Break`]. After `f` has been called with
    /// [`WaitOutcome::Interrupted`] the loop ends whatever `f` returns.
    ///
    /// ```no_run
    /// # use core::ops::ControlFlow;
    /// # use core::time::Duration;
    /// # use vsj_bus::*;
    /// # fn main() -> Result<(), Box<dyn std::error::Error>> {
    /// # let bus = Bus::open(&Instance::new("doc")?, "doc")?;
    /// let sensors = bus.subscriber::<SensorSample>()?;
    /// let waiter = sensors.waiter()?;
    /// waiter.run(Duration::from_millis(100), |outcome| {
    ///     if outcome == WaitOutcome::Notified {
    ///         if let Ok(Some(sample)) = sensors.latest() {
    ///             println!("{}", sample.seq);
    ///         }
    ///     }
    ///     ControlFlow::Continue(())
    /// })?;
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// As [`Waiter::wait`].
    pub fn run<F>(&self, timeout: Duration, mut f: F) -> Result<(), WaitError>
    where
        F: FnMut(WaitOutcome) -> ControlFlow<()>,
    {
        loop {
            let outcome = if shutdown_requested() {
                WaitOutcome::Interrupted
            } else {
                self.wait(timeout)?
            };
            if f(outcome).is_break() || outcome == WaitOutcome::Interrupted {
                return Ok(());
            }
        }
    }
}

/// Sleeps until `fd` is readable or `timeout` passes (or a signal arrives); returns
/// whether it is readable. For a thread that reads a device on its own; like every
/// blocking wait of vsj-bus it is delayed by the slow-wake knob.
///
/// # Errors
/// [`WaitError::Poll`] if `ppoll` fails.
pub fn wait_readable(fd: std::os::fd::RawFd, timeout: Duration) -> Result<bool, WaitError> {
    let mut fds = [sys::pollfd(fd)];
    let deadline = monotonic_ns().saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
    Ok(sys::block(&mut fds, Some(deadline))? == sys::Woke::Readable)
}
