//! Measurements of the host for `vsj check`, as cyclictest and rt-tests make them: how
//! late a sleep ends, how often the CPU is taken away from a running thread, and what
//! the kernel is configured to do.

use std::time::Duration;

/// Nanoseconds of `CLOCK_MONOTONIC`.
#[must_use]
#[allow(unsafe_code)]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid timespec written by the call.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    u64::try_from(ts.tv_sec).unwrap_or(0) * 1_000_000_000 + u64::try_from(ts.tv_nsec).unwrap_or(0)
}

/// Sleeps until `at_ns` on `CLOCK_MONOTONIC` (absolute, like a loop's timer).
#[allow(unsafe_code)]
fn sleep_until(at_ns: u64) {
    let ts = libc::timespec {
        tv_sec: libc::time_t::try_from(at_ns / 1_000_000_000).unwrap_or(libc::time_t::MAX),
        tv_nsec: libc::c_long::try_from(at_ns % 1_000_000_000).unwrap_or(0),
    };
    // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
    unsafe {
        libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut());
    }
}

/// How late each of `count` periodic sleeps (one per `period`) ended, ns: what
/// cyclictest measures. Run it in a thread with the scheduling the loop would have.
#[must_use]
pub fn sleep_lateness(period: Duration, count: usize) -> Vec<u64> {
    let p = u64::try_from(period.as_nanos()).unwrap_or(1_000_000).max(1);
    let mut next = now_ns() + p;
    let mut late = Vec::with_capacity(count);
    for _ in 0..count {
        sleep_until(next);
        late.push(now_ns().saturating_sub(next));
        next += p;
    }
    late
}

/// What a thread that never sleeps saw over `duration`: the gaps longer than
/// `threshold` between two readings of the clock, ns (the CPU was taken away: by an
/// interrupt, a higher-priority task, or the host of a virtual machine).
#[must_use]
pub fn stalls(duration: Duration, threshold: Duration) -> Vec<u64> {
    let end = now_ns() + u64::try_from(duration.as_nanos()).unwrap_or(0);
    let threshold = u64::try_from(threshold.as_nanos()).unwrap_or(u64::MAX);
    let mut gaps = Vec::new();
    let mut last = now_ns();
    loop {
        let t = now_ns();
        if t >= end {
            return gaps;
        }
        let gap = t - last;
        if gap > threshold {
            gaps.push(gap);
        }
        last = t;
    }
}

/// Reads a small text file of the kernel's, trimmed; `None` if absent or unreadable.
#[must_use]
pub fn read_setting(path: &str) -> Option<String> {
    std::fs::read_to_string(path).ok().map(|s| s.trim().to_string())
}

/// Steal time of every CPU so far (`/proc/stat`), clock ticks, in CPU order.
#[must_use]
pub fn steal_ticks() -> Vec<u64> {
    read_setting("/proc/stat")
        .map(|stat| {
            stat.lines()
                .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
                .filter_map(|l| l.split_whitespace().nth(8)?.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// Whether the calling process could run a thread under `SCHED_FIFO` (tried on a
/// short-lived thread, so this process's own scheduling is untouched), and the error
/// if not.
///
/// # Errors
/// The reason it is refused.
pub fn fifo_allowed(priority: u8) -> Result<(), String> {
    std::thread::spawn(move || crate::set_fifo(0, priority).map_err(|e| e.to_string()))
        .join()
        .unwrap_or_else(|_| Err("the probe thread panicked".into()))
}

/// Whether the calling process could lower a thread's niceness to `nice` (< 0), tried
/// on a short-lived thread.
///
/// # Errors
/// The reason it is refused.
#[allow(unsafe_code)]
pub fn negative_nice_allowed(nice: i32) -> Result<(), String> {
    std::thread::spawn(move || {
        let tid = libc::id_t::try_from(crate::current_tid()).unwrap_or(0);
        // SAFETY: setpriority on this thread's own id; no memory involved.
        if unsafe { libc::setpriority(libc::PRIO_PROCESS, tid, nice) } == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error().to_string())
        }
    })
    .join()
    .unwrap_or_else(|_| Err("the probe thread panicked".into()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sleeps_never_end_early_and_stalls_are_over_their_threshold() {
        let late = sleep_lateness(Duration::from_millis(1), 20);
        assert_eq!(late.len(), 20);
        let gaps = stalls(Duration::from_millis(50), Duration::from_micros(20));
        assert!(gaps.iter().all(|&g| g > 20_000));
        assert!(!steal_ticks().is_empty());
        // Whatever the privileges, the probes answer without changing this thread.
        let before = crate::policy_of(0).expect("policy");
        let _ = fifo_allowed(1);
        let _ = negative_nice_allowed(-1);
        assert_eq!(crate::policy_of(0).expect("policy"), before);
    }
}
