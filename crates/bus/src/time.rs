//! The one clock every vsj process stamps samples with.

/// Nanoseconds of `CLOCK_MONOTONIC`.
///
/// The clock is system-wide, so stamps taken in different processes on the same
/// machine can be subtracted from each other (latency = `monotonic_ns() - sample.sent_ns`).
/// It does not jump with wall-clock changes and does not count time suspended.
/// `std::time::Instant` reads the same clock but does not expose its raw value,
/// which is why this goes to libc.
#[must_use]
#[allow(unsafe_code)]
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, exclusively borrowed `timespec` for the duration of
    // the call, and CLOCK_MONOTONIC is supported on every Linux kernel vsj targets;
    // `clock_gettime` only writes into `ts`.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    if rc != 0 {
        // Cannot happen for CLOCK_MONOTONIC with a valid pointer (EINVAL/EFAULT only).
        return 0;
    }
    // tv_sec and tv_nsec are non-negative for CLOCK_MONOTONIC.
    (ts.tv_sec as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(ts.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_ns_is_nonzero_and_non_decreasing() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0);
        assert!(b >= a);
    }
}
