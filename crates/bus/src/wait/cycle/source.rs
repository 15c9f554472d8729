//! What a [`CycleWaiter`](crate::CycleWaiter) waits on, and what a wait ends with.

use crate::error::WaitError;

/// Something a [`CycleWaiter`](crate::CycleWaiter) waits on: a non-blocking check for the
/// next item, and the descriptors that become readable when one may be there.
pub trait WaitSource {
    /// What arrives.
    type Item;
    /// What can go wrong (a wait failure converts into it).
    type Error: From<WaitError>;

    /// The next item if one has arrived, without blocking.
    ///
    /// # Errors
    /// Whatever the source's read fails with.
    fn take(&mut self) -> Result<Option<Self::Item>, Self::Error>;

    /// The descriptors to sleep on: readable when an item may have arrived.
    fn fds(&mut self) -> &mut [libc::pollfd];

    /// Consumes pending readiness that is not data (notifications), before sleeping, so
    /// that an old notification does not end the sleep at once. Data that arrives after
    /// this call makes the descriptors readable again.
    ///
    /// # Errors
    /// Whatever reading the notifications fails with.
    fn clear(&mut self) -> Result<(), Self::Error>;
}

/// How an item was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Caught {
    /// By a poll after at least one empty one: its arrival time is known to within a
    /// poll. The wait cost no wake-up.
    Polling,
    /// On waking from a sleep, or at the first look: it arrived at or before that time.
    /// The wait (if it slept) cost a wake-up.
    OnWake,
}

/// When and how an item was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arrival {
    /// `monotonic_ns()` when it was found.
    pub at_ns: u64,
    /// How.
    pub caught: Caught,
}

/// What a wait ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waited<T> {
    /// An item, and when it was found.
    Item(T, Arrival),
    /// The timeout (or deadline) passed first.
    Timeout,
    /// SIGINT or SIGTERM arrived (or a shutdown was requested): end the loop.
    Interrupted,
}
