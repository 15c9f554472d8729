//! A SIGTERM is never lost: the process-wide latch survives iceoryx2 clearing its own
//! signal slot (which it does around every shared-memory memset), and iceoryx2's
//! handler still sees the signal. Its own test binary: the latch cannot be reset.

use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};

#[test]
fn a_sigterm_survives_iceoryx2_clearing_its_signal_slot() {
    vsj_bus::install_shutdown_latch();
    assert!(!vsj_bus::shutdown_requested(), "no signal yet");
    #[allow(unsafe_code)]
    // SAFETY: raise(3) with a valid signal number; a handler is installed for it.
    let rc = unsafe { libc::raise(libc::SIGTERM) };
    assert_eq!(rc, 0);
    // Chained: iceoryx2's handler ran too. Reading its slot clears it, as iceoryx2 does
    // itself when it creates shared memory.
    assert_eq!(SignalHandler::last_signal(), Some(NonFatalFetchableSignal::Terminate));
    SignalHandler::call_and_fetch(|| {});
    assert_eq!(SignalHandler::last_signal(), None, "iceoryx2's slot is empty");
    assert!(vsj_bus::shutdown_requested(), "the latch kept the SIGTERM");
}
