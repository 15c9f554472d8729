//! Fault injection: make this machine look slow to wake.
//!
//! On some hosts (virtual machines whose idle vCPUs halt, single-board computers,
//! laptops in power-saving states) a process that sleeps pays tens of microseconds
//! before it runs again, at every wake-up. To judge a change on a fast machine as a
//! slow one would, set `VSJ_SLOW_WAKE_US=D`: every blocking wait in vsj-bus (every
//! return from `ppoll`, every sleep, in every wait mode) then waits `D` us more before
//! it returns (yielding its core meanwhile), as if the host had woken the process `D` us
//! late. Polling is not delayed: it does not sleep.
//!
//! Off (0) by default. It is read once per process, when the first [`Bus`](crate::Bus)
//! is opened (or by [`slow_wake_from_env`]); processes started by `vsj up` inherit it.
//! The rig simulator turns it off for itself: it stands for the rig's hardware, which a
//! slow host does not slow, and slowed it would change the simulated plant.

use core::time::Duration;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// The environment variable of the knob: microseconds added after every blocking wait.
pub const SLOW_WAKE_ENV: &str = "VSJ_SLOW_WAKE_US";

/// The largest accepted delay (a slower "host" is not a machine a loop can run on).
pub const MAX_SLOW_WAKE: Duration = Duration::from_millis(10);

/// The delay in ns; `u64::MAX` until the environment has been read.
static DELAY_NS: AtomicU64 = AtomicU64::new(u64::MAX);

/// A bad `VSJ_SLOW_WAKE_US`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{SLOW_WAKE_ENV}={value:?}: {why}")]
pub struct SlowWakeError {
    /// The value found.
    pub value: String,
    /// What is wrong with it.
    pub why: &'static str,
}

/// Parses a knob value, in us (`""` is 0).
///
/// # Errors
/// [`SlowWakeError`] if it is not a whole number of microseconds up to
/// [`MAX_SLOW_WAKE`].
pub fn parse_slow_wake(value: &str) -> Result<Duration, SlowWakeError> {
    let v = value.trim();
    if v.is_empty() {
        return Ok(Duration::ZERO);
    }
    let us: u64 = v.parse().map_err(|_| SlowWakeError {
        value: value.to_string(),
        why: "not a whole number of microseconds",
    })?;
    let d = Duration::from_micros(us);
    if d > MAX_SLOW_WAKE {
        return Err(SlowWakeError {
            value: value.to_string(),
            why: "more than 10000 us",
        });
    }
    Ok(d)
}

/// Reads `VSJ_SLOW_WAKE_US` and makes it this process's delay; returns it.
///
/// # Errors
/// [`SlowWakeError`] for a bad value (the delay is then 0).
pub fn slow_wake_from_env() -> Result<Duration, SlowWakeError> {
    let parsed = match std::env::var(SLOW_WAKE_ENV) {
        Ok(v) => parse_slow_wake(&v),
        Err(_) => Ok(Duration::ZERO),
    };
    let d = parsed.as_ref().copied().unwrap_or(Duration::ZERO);
    set_slow_wake(d);
    if !d.is_zero() {
        tracing::warn!(
            "fault injection: {SLOW_WAKE_ENV}={}: every blocking wait returns {} us late",
            d.as_micros(),
            d.as_micros()
        );
    }
    parsed
}

/// Sets this process's delay (for tests and benchmarks in one process).
pub fn set_slow_wake(delay: Duration) {
    let ns = u64::try_from(delay.min(MAX_SLOW_WAKE).as_nanos()).unwrap_or(0);
    DELAY_NS.store(ns, Ordering::Relaxed);
}

/// Reads the environment unless that has been done (or the delay set) already; returns
/// the delay. [`Bus::open`](crate::Bus::open) calls this, so a bad value stops a
/// process at start-up.
///
/// # Errors
/// [`SlowWakeError`] for a bad value.
pub fn init_slow_wake() -> Result<Duration, SlowWakeError> {
    match DELAY_NS.load(Ordering::Relaxed) {
        u64::MAX => slow_wake_from_env(),
        ns => Ok(Duration::from_nanos(ns)),
    }
}

/// This process's delay (reads the environment the first time; a bad value counts as 0).
#[must_use]
pub fn slow_wake() -> Duration {
    match DELAY_NS.load(Ordering::Relaxed) {
        u64::MAX => slow_wake_from_env().unwrap_or(Duration::ZERO),
        ns => Duration::from_nanos(ns),
    }
}

/// Called after every blocking wait: waits out the delay, if any, yielding the core all
/// along. A process that a slow host wakes late does not hold its core meanwhile, so
/// the others of its priority on that core (vsj-io and its controller) run on; a sleep
/// would model it too, but adds this host's own lateness to the delay.
pub(crate) fn delay_after_wake() {
    let d = slow_wake();
    if d.is_zero() {
        return;
    }
    let until = Instant::now() + d;
    while Instant::now() < until {
        std::thread::yield_now();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_whole_microseconds_up_to_ten_ms() {
        assert_eq!(parse_slow_wake(""), Ok(Duration::ZERO));
        assert_eq!(parse_slow_wake(" 40 "), Ok(Duration::from_micros(40)));
        assert_eq!(parse_slow_wake("10000"), Ok(MAX_SLOW_WAKE));
        assert!(parse_slow_wake("10001").is_err());
        assert!(parse_slow_wake("-1").is_err());
        assert!(parse_slow_wake("4.5").is_err());
        assert!(parse_slow_wake("forty").is_err());
    }
}
