//! Sleeping until a sample arrives: a [`WaitSet`] over the topics' event listeners.

use core::ops::ControlFlow;
use core::time::Duration;
use std::time::Instant;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::bus::{Subscriber, Svc, request_shutdown, shutdown_requested};
use crate::error::{WaitError, src};
use crate::topic::{Message, Topic};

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
    // Listeners before the wait set is irrelevant for drop (no guard outlives a
    // call), but keep the wait set last anyway.
    listeners: Vec<(Topic, Listener<Svc>)>,
    /// The listeners' descriptors, in `listeners` order (unused slots: -1, which `ppoll`
    /// skips), so that a wait neither allocates nor asks iceoryx2 for them.
    pollfds: [libc::pollfd; Waiter::MAX_TOPICS],
    waitset: WaitSet<Svc>,
}

impl Waiter {
    /// Most topics one waiter watches.
    pub const MAX_TOPICS: usize = 8;

    /// A waiter watching nothing yet; add topics with [`Waiter::watch`].
    ///
    /// # Errors
    /// [`WaitError::Create`] if the wait set (epoll) cannot be created.
    pub fn new() -> Result<Self, WaitError> {
        let waitset = WaitSetBuilder::new()
            .create::<Svc>()
            .map_err(|e| WaitError::Create { source: src(e) })?;
        let unused = libc::pollfd {
            fd: -1,
            events: libc::POLLIN,
            revents: 0,
        };
        Ok(Self {
            listeners: Vec::new(),
            pollfds: [unused; Waiter::MAX_TOPICS],
            waitset,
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

    /// Waits at most `timeout` (`Duration::MAX`: forever) for a notification.
    ///
    /// Attaches the listeners to the wait set for this one call (two `epoll_ctl` per
    /// listener, about a microsecond each); [`Waiter::run`] attaches once for a whole
    /// loop.
    ///
    /// # Errors
    /// [`WaitError::Empty`] if nothing is watched, [`WaitError`] if epoll or a
    /// listener fails.
    pub fn wait(&self, timeout: Duration) -> Result<WaitOutcome, WaitError> {
        if shutdown_requested() {
            return Ok(WaitOutcome::Interrupted);
        }
        let guards = self.attach()?;
        self.wait_attached(&guards, timeout)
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
        let guards = self.attach()?;
        loop {
            let outcome = if shutdown_requested() {
                WaitOutcome::Interrupted
            } else {
                self.wait_attached(&guards, timeout)?
            };
            if f(outcome).is_break() || outcome == WaitOutcome::Interrupted {
                return Ok(());
            }
        }
    }

    fn attach(&self) -> Result<Vec<WaitSetGuard<'_, '_, Svc>>, WaitError> {
        if self.listeners.is_empty() {
            return Err(WaitError::Empty);
        }
        self.listeners
            .iter()
            .map(|(topic, listener)| {
                self.waitset
                    .attach_notification(listener)
                    .map_err(|e| WaitError::Attach {
                        topic: *topic,
                        source: src(e),
                    })
            })
            .collect()
    }

    fn wait_attached(&self, guards: &[WaitSetGuard<'_, '_, Svc>], timeout: Duration) -> Result<WaitOutcome, WaitError> {
        let deadline = Instant::now().checked_add(timeout);
        loop {
            if shutdown_requested() {
                return Ok(WaitOutcome::Interrupted);
            }
            let remaining = match deadline {
                Some(d) => d.saturating_duration_since(Instant::now()),
                None => Duration::MAX,
            };
            // iceoryx2's wait set sleeps in epoll, whose timeout is whole milliseconds
            // (rounded up): a 250 us deadline would become 1 ms. So sleep here, to the
            // nanosecond, and let the wait set only collect what is already pending.
            let readable = self.poll_listeners(remaining)?;
            let mut notified = false;
            let mut listener_error = None;
            let result = self.waitset.wait_and_process_once_with_timeout(
                |id| {
                    for (guard, (topic, listener)) in guards.iter().zip(&self.listeners) {
                        if id.has_event_from(guard) {
                            notified = true;
                            // Consume the notifications now, before the caller drains
                            // the subscriber (see the type's doc).
                            if let Err(e) = listener.try_wait(|_| {}) {
                                listener_error = Some(WaitError::Listener {
                                    topic: *topic,
                                    source: src(e),
                                });
                            }
                        }
                    }
                    CallbackProgression::Continue
                },
                Duration::ZERO,
            );
            if let Some(e) = listener_error {
                return Err(e);
            }
            match result {
                Err(e) => return Err(WaitError::Wait { source: src(e) }),
                Ok(WaitSetRunResult::TerminationRequest) => {
                    request_shutdown();
                    return Ok(WaitOutcome::Interrupted);
                }
                // epoll was interrupted by some signal. If it was SIGINT/SIGTERM the
                // next call reports TerminationRequest at once (it checks first);
                // otherwise (SIGCONT, SIGUSR1, ...) it simply goes on waiting.
                Ok(WaitSetRunResult::Interrupt) => continue,
                Ok(WaitSetRunResult::StopRequest | WaitSetRunResult::AllEventsHandled) => {
                    if notified {
                        return Ok(WaitOutcome::Notified);
                    }
                }
            }
            // Timed out, or woken by a signal or a descriptor with nothing of ours.
            if readable == Poll::TimedOut || deadline.is_some_and(|d| Instant::now() >= d) {
                return Ok(WaitOutcome::Timeout);
            }
        }
    }

    /// Sleeps until a listener's descriptor is readable, `timeout` passes
    /// (`Duration::MAX`: never) or a signal arrives; `ppoll` takes the timeout in
    /// nanoseconds.
    #[allow(unsafe_code)]
    fn poll_listeners(&self, timeout: Duration) -> Result<Poll, WaitError> {
        // ppoll writes only `revents`, which nobody reads: poll a copy on the stack.
        let mut fds = self.pollfds;
        let ts = (timeout != Duration::MAX).then(|| libc::timespec {
            tv_sec: libc::time_t::try_from(timeout.as_secs()).unwrap_or(libc::time_t::MAX),
            tv_nsec: libc::c_long::from(timeout.subsec_nanos()),
        });
        let ts_ptr = ts.as_ref().map_or(core::ptr::null(), core::ptr::from_ref);
        let nfds = libc::nfds_t::try_from(self.listeners.len()).unwrap_or(0);
        // SAFETY: `fds` is a valid array of at least `nfds` pollfd, `ts_ptr` null or a
        // valid timespec, and a null signal mask keeps the thread's mask; all live across
        // the call.
        let rc = unsafe { libc::ppoll(fds.as_mut_ptr(), nfds, ts_ptr, core::ptr::null()) };
        match rc {
            0 => Ok(Poll::TimedOut),
            n if n > 0 => Ok(Poll::Readable),
            _ => {
                let err = std::io::Error::last_os_error();
                if err.kind() == std::io::ErrorKind::Interrupted {
                    Ok(Poll::Interrupted)
                } else {
                    Err(WaitError::Poll { source: err })
                }
            }
        }
    }
}

/// What [`Waiter::poll_listeners`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Poll {
    Readable,
    TimedOut,
    Interrupted,
}
