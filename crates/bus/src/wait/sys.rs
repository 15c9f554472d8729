//! The one place where a vsj process blocks: `ppoll` on descriptors with a nanosecond
//! timeout, followed by the slow-wake fault injection ([`super::slow_wake`]). Every
//! wait of every mode goes through [`block`]; everything else only polls.

use iceoryx2_bb_posix::signal::SignalHandler;

use crate::bus::{request_shutdown, shutdown_requested};
use crate::error::WaitError;
use crate::time::monotonic_ns;

/// Why [`block`] (or a [`WaitClock`]'s sleep) returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woke {
    /// A descriptor is readable.
    Readable,
    /// The deadline passed.
    TimedOut,
    /// A signal arrived (it may have been SIGINT/SIGTERM: see [`poll_signals`]).
    Signal,
}

/// Installs this process's SIGINT/SIGTERM latch (once; later calls do nothing): a
/// handler that sets the shutdown latch itself, chained before iceoryx2's.
///
/// iceoryx2 keeps only the *last* signal, in one slot that it also clears while it
/// creates shared memory (`SignalHandler::call_and_fetch` around a memset) and when
/// it is read. A SIGTERM that arrived while a process was still opening its ports was
/// lost that way (measured: `vsj record` given SIGINT 2 s after its start on a loaded
/// host recorded on for 9 minutes). [`Bus::open`](crate::Bus::open) calls this; so
/// does every poll for a signal.
pub fn install_shutdown_latch() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // iceoryx2's handler first (it installs itself on first use), so that ours
        // chains to it rather than being replaced by it; a signal already in its slot
        // is latched.
        if SignalHandler::termination_requested() {
            request_shutdown();
        }
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            #[allow(unsafe_code)]
            // SAFETY: the action only stores to an atomic, which is async-signal-safe;
            // it allocates nothing and takes no lock.
            let registered = unsafe { signal_hook::low_level::register(signal, request_shutdown) };
            if let Err(e) = registered {
                tracing::warn!("cannot install the handler for signal {signal}: {e}; iceoryx2's alone will see it");
            }
        }
    });
}

/// Whether SIGINT or SIGTERM has arrived, without a system call: reads the latch
/// (and what iceoryx2's signal handler recorded). Cheap enough for every turn of a spin.
pub(crate) fn poll_signals() -> bool {
    if shutdown_requested() {
        return true;
    }
    install_shutdown_latch();
    if SignalHandler::termination_requested() {
        request_shutdown();
    }
    shutdown_requested()
}

/// Sleeps until one of `fds` is readable, `deadline_ns` (`monotonic_ns()`) passes
/// (`None`: never) or a signal arrives; then applies the slow-wake delay. `fds` may be
/// empty (a plain sleep).
///
/// `ppoll` writes only `revents`, which callers read through [`readable`].
#[allow(unsafe_code)]
pub(crate) fn block(fds: &mut [libc::pollfd], deadline_ns: Option<u64>) -> Result<Woke, WaitError> {
    let timeout_ns = deadline_ns.map(|d| d.saturating_sub(monotonic_ns()));
    let ts = timeout_ns.map(|t| libc::timespec {
        tv_sec: libc::time_t::try_from(t / 1_000_000_000).unwrap_or(libc::time_t::MAX),
        tv_nsec: libc::c_long::try_from(t % 1_000_000_000).unwrap_or(0),
    });
    let ts_ptr = ts.as_ref().map_or(core::ptr::null(), core::ptr::from_ref);
    let nfds = libc::nfds_t::try_from(fds.len()).unwrap_or(0);
    for fd in fds.iter_mut() {
        fd.revents = 0;
    }
    // SAFETY: `fds` is a valid, exclusively borrowed array of `nfds` pollfd (a null
    // pointer with nfds 0 is allowed), `ts_ptr` null or a valid timespec, and a null
    // signal mask keeps the thread's mask; all live across the call.
    let rc = unsafe { libc::ppoll(fds.as_mut_ptr(), nfds, ts_ptr, core::ptr::null()) };
    let result = match rc {
        0 => Ok(Woke::TimedOut),
        n if n > 0 => Ok(Woke::Readable),
        _ => {
            let err = std::io::Error::last_os_error();
            if err.kind() == std::io::ErrorKind::Interrupted {
                Ok(Woke::Signal)
            } else {
                Err(WaitError::Poll { source: err })
            }
        }
    };
    if timeout_ns != Some(0) {
        super::slow_wake::delay_after_wake();
    }
    result
}

/// Whether `fd` reported readable (or hung up, or an error: a read will tell) in the
/// last [`block`].
pub(crate) fn readable(fd: &libc::pollfd) -> bool {
    fd.revents & (libc::POLLIN | libc::POLLHUP | libc::POLLERR) != 0
}

/// A pollfd for `fd`, waiting for input.
#[must_use]
pub fn pollfd(fd: std::os::fd::RawFd) -> libc::pollfd {
    libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    }
}

/// The clock and the sleep of a [`CycleWaiter`](super::CycleWaiter): the system's
/// ([`SystemClock`]), or a simulated one, so that the waiting algorithm can be tested
/// step by step without real time.
pub trait WaitClock {
    /// Now, ns (`CLOCK_MONOTONIC` for the system clock).
    fn now_ns(&self) -> u64;
    /// Sleeps until one of `fds` is readable or `deadline_ns` passes (`None`: never);
    /// sets `revents`.
    ///
    /// # Errors
    /// [`WaitError::Poll`] if the sleep fails.
    fn block(&mut self, fds: &mut [libc::pollfd], deadline_ns: Option<u64>) -> Result<Woke, WaitError>;
    /// Whether a shutdown has been requested.
    fn shutdown_requested(&self) -> bool;
}

/// The system's clock: `CLOCK_MONOTONIC`, `ppoll` and the slow-wake knob.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SystemClock;

impl WaitClock for SystemClock {
    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }
    fn block(&mut self, fds: &mut [libc::pollfd], deadline_ns: Option<u64>) -> Result<Woke, WaitError> {
        block(fds, deadline_ns)
    }
    fn shutdown_requested(&self) -> bool {
        poll_signals()
    }
}
