//! Real-time scheduling facilities for the vsj processes, over Linux system calls: CPU
//! sets ([`CpuSet`], [`allowed_cpus`]), scheduling policies ([`Policy`]), timer slack,
//! and a deadline timer ([`DeadlineTimer`], a `timerfd`). Everything that needs `unsafe`
//! for these calls is here, in small documented functions; nothing here allocates in a
//! forked child.

#![warn(missing_docs)]

use std::io;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

/// Largest CPU number a [`CpuSet`] holds (the kernel's `CPU_SETSIZE`).
pub const MAX_CPUS: usize = 1024;

/// A set of CPUs for `sched_setaffinity`, `Copy` so that a forked child can apply it
/// without allocating.
#[derive(Clone, Copy)]
pub struct CpuSet(libc::cpu_set_t);

impl std::fmt::Debug for CpuSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CpuSet{:?}", self.cpus())
    }
}

impl PartialEq for CpuSet {
    fn eq(&self, other: &Self) -> bool {
        self.cpus() == other.cpus()
    }
}

impl CpuSet {
    /// The set of `cpus` (numbers of [`MAX_CPUS`] and above are left out).
    #[must_use]
    #[allow(unsafe_code)]
    pub fn from_cpus(cpus: &[usize]) -> CpuSet {
        // SAFETY: cpu_set_t is a plain bit array; all zeros is the empty set.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        for &c in cpus.iter().filter(|&&c| c < MAX_CPUS) {
            // SAFETY: `c` is below CPU_SETSIZE, so CPU_SET stays inside the array.
            unsafe { libc::CPU_SET(c, &mut set) };
        }
        CpuSet(set)
    }

    /// The CPUs in the set, ascending.
    #[must_use]
    #[allow(unsafe_code)]
    pub fn cpus(&self) -> Vec<usize> {
        // SAFETY: every index is below CPU_SETSIZE.
        (0..MAX_CPUS)
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &self.0) })
            .collect()
    }

    /// Applies the set to the calling thread; returns 0 or -1 (errno set). Only a
    /// system call: safe to use in a forked child before exec.
    #[must_use]
    #[allow(unsafe_code)]
    pub fn apply_to_current_thread(&self) -> libc::c_int {
        // SAFETY: `self.0` is a valid cpu_set_t of the size passed.
        unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &self.0) }
    }
}

/// The CPUs process `pid` may run on (0: the calling thread).
///
/// # Errors
/// The OS error (`ESRCH`: no such process).
#[allow(unsafe_code)]
pub fn affinity_of(pid: u32) -> io::Result<Vec<usize>> {
    let pid = libc::pid_t::try_from(pid).map_err(|_| io::Error::from_raw_os_error(libc::ESRCH))?;
    // SAFETY: an all-zero cpu_set_t is valid; sched_getaffinity writes at most its size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    // SAFETY: `set` is a valid, exclusively borrowed cpu_set_t of the size passed.
    let rc = unsafe { libc::sched_getaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) };
    if rc != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(CpuSet(set).cpus())
}

/// Pins the calling thread to `cpus`.
///
/// # Errors
/// `EINVAL` if none of them is usable, or another OS error.
pub fn pin_current_thread(cpus: &[usize]) -> io::Result<()> {
    if CpuSet::from_cpus(cpus).apply_to_current_thread() != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The CPUs this process may run on.
///
/// # Errors
/// As [`affinity_of`].
pub fn allowed_cpus() -> io::Result<Vec<usize>> {
    affinity_of(0)
}

/// A scheduling policy as the kernel reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(tag = "policy", rename_all = "snake_case")]
pub enum Policy {
    /// `SCHED_FIFO` at this priority (1..=99).
    Fifo {
        /// The priority.
        priority: u8,
    },
    /// `SCHED_RR` at this priority.
    RoundRobin {
        /// The priority.
        priority: u8,
    },
    /// A time-sharing policy (`SCHED_OTHER`, `SCHED_BATCH`, `SCHED_IDLE`).
    TimeSharing,
}

/// The policy of process or thread `tid` (0: the calling thread).
///
/// # Errors
/// The OS error.
#[allow(unsafe_code)]
pub fn policy_of(tid: u32) -> io::Result<Policy> {
    let tid = libc::pid_t::try_from(tid).map_err(|_| io::Error::from_raw_os_error(libc::ESRCH))?;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system calls on a tid; `param` is a valid sched_param they write.
    let policy = unsafe { libc::sched_getscheduler(tid) };
    if policy < 0 {
        return Err(io::Error::last_os_error());
    }
    // SAFETY: as above.
    if unsafe { libc::sched_getparam(tid, &raw mut param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    let priority = u8::try_from(param.sched_priority).unwrap_or(0);
    Ok(match policy {
        libc::SCHED_FIFO => Policy::Fifo { priority },
        libc::SCHED_RR => Policy::RoundRobin { priority },
        _ => Policy::TimeSharing,
    })
}

/// Puts thread `tid` (0: the calling thread) under `SCHED_FIFO` at `priority`.
///
/// # Errors
/// `EPERM` without root, `CAP_SYS_NICE` or a sufficient `rtprio` limit; `EINVAL` for a
/// priority outside 1..=99.
#[allow(unsafe_code)]
pub fn set_fifo(tid: u32, priority: u8) -> io::Result<()> {
    let tid = libc::pid_t::try_from(tid).map_err(|_| io::Error::from_raw_os_error(libc::ESRCH))?;
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(priority),
    };
    // SAFETY: `param` is a valid sched_param read by the call.
    if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &raw const param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// Puts thread `tid` (0: the calling thread) under the time-sharing scheduler
/// (`SCHED_OTHER`), keeping its niceness.
///
/// # Errors
/// The OS error.
#[allow(unsafe_code)]
pub fn set_time_sharing(tid: u32) -> io::Result<()> {
    let tid = libc::pid_t::try_from(tid).map_err(|_| io::Error::from_raw_os_error(libc::ESRCH))?;
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is a valid sched_param read by the call.
    if unsafe { libc::sched_setscheduler(tid, libc::SCHED_OTHER, &raw const param) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The calling thread's id (`gettid`).
#[must_use]
#[allow(unsafe_code)]
pub fn current_tid() -> u32 {
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::gettid() };
    u32::try_from(tid).unwrap_or(0)
}

/// The calling thread's timer slack, ns (how late the kernel may end its sleeps to
/// batch wake-ups; 50 us by default).
#[must_use]
#[allow(unsafe_code)]
pub fn timer_slack_ns() -> u64 {
    // SAFETY: PR_GET_TIMERSLACK takes no pointer and returns the value.
    let v = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    u64::try_from(v).unwrap_or(0)
}

/// Sets the calling thread's timer slack (and that of threads it starts later), ns.
///
/// # Errors
/// The OS error.
#[allow(unsafe_code)]
pub fn set_timer_slack_ns(ns: u64) -> io::Result<()> {
    let v = libc::c_ulong::try_from(ns.max(1)).unwrap_or(libc::c_ulong::MAX);
    // SAFETY: PR_SET_TIMERSLACK takes one integer by value and touches no memory.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, v, 0, 0, 0) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

/// The `rtprio` resource limit: the highest `SCHED_FIFO` priority an unprivileged
/// process may take (0: none).
#[must_use]
#[allow(unsafe_code)]
pub fn rtprio_limit() -> u64 {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: `lim` is a valid rlimit written by the call.
    if unsafe { libc::getrlimit(libc::RLIMIT_RTPRIO, &mut lim) } != 0 {
        return 0;
    }
    lim.rlim_cur
}

/// A one-shot timer on `CLOCK_MONOTONIC` whose descriptor becomes readable when it
/// expires (a `timerfd`): arm it for a deadline, re-arm it before the deadline to push
/// it on, and let another thread sleep on [`DeadlineTimer::fd`].
#[derive(Debug)]
pub struct DeadlineTimer {
    fd: OwnedFd,
}

impl DeadlineTimer {
    /// A disarmed timer (non-blocking, close-on-exec).
    ///
    /// # Errors
    /// The OS error of `timerfd_create`.
    #[allow(unsafe_code)]
    pub fn new() -> io::Result<DeadlineTimer> {
        // SAFETY: plain system call; the returned descriptor is owned below.
        let fd = unsafe { libc::timerfd_create(libc::CLOCK_MONOTONIC, libc::TFD_NONBLOCK | libc::TFD_CLOEXEC) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` is a new descriptor that nothing else owns.
        Ok(DeadlineTimer {
            fd: unsafe { OwnedFd::from_raw_fd(fd) },
        })
    }

    /// Arms the timer to expire at `at_ns` (`CLOCK_MONOTONIC`, ns), replacing any
    /// earlier arming. A time in the past expires at once.
    ///
    /// # Errors
    /// The OS error of `timerfd_settime`.
    pub fn arm_at(&self, at_ns: u64) -> io::Result<()> {
        self.set(at_ns.max(1))
    }

    /// Disarms the timer.
    ///
    /// # Errors
    /// The OS error of `timerfd_settime`.
    pub fn disarm(&self) -> io::Result<()> {
        self.set(0)
    }

    #[allow(unsafe_code)]
    fn set(&self, at_ns: u64) -> io::Result<()> {
        let spec = libc::itimerspec {
            it_interval: libc::timespec { tv_sec: 0, tv_nsec: 0 },
            it_value: libc::timespec {
                tv_sec: libc::time_t::try_from(at_ns / 1_000_000_000).unwrap_or(libc::time_t::MAX),
                tv_nsec: libc::c_long::try_from(at_ns % 1_000_000_000).unwrap_or(0),
            },
        };
        // SAFETY: `spec` is a valid itimerspec; a null old value is allowed.
        let rc = unsafe {
            libc::timerfd_settime(
                self.fd.as_raw_fd(),
                libc::TFD_TIMER_ABSTIME,
                &raw const spec,
                std::ptr::null_mut(),
            )
        };
        if rc != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(())
    }

    /// Whether the timer has expired since the last call (consumes the expiry).
    #[must_use]
    #[allow(unsafe_code)]
    pub fn take_expiry(&self) -> bool {
        let mut n: u64 = 0;
        // SAFETY: reads 8 bytes into `n` from a non-blocking timerfd.
        let rc = unsafe { libc::read(self.fd.as_raw_fd(), (&raw mut n).cast(), 8) };
        rc == 8 && n > 0
    }

    /// The descriptor, readable once the timer has expired.
    #[must_use]
    pub fn fd(&self) -> RawFd {
        self.fd.as_raw_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn now_ns() -> u64 {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        #[allow(unsafe_code)]
        // SAFETY: valid timespec.
        unsafe {
            libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts);
        }
        u64::try_from(ts.tv_sec).unwrap_or(0) * 1_000_000_000 + u64::try_from(ts.tv_nsec).unwrap_or(0)
    }

    #[test]
    fn cpu_sets_round_trip_and_this_process_has_cpus() {
        let s = CpuSet::from_cpus(&[0, 3, 5000]);
        assert_eq!(s.cpus(), vec![0, 3]);
        let allowed = allowed_cpus().expect("affinity");
        assert!(!allowed.is_empty());
        assert_eq!(affinity_of(std::process::id()).expect("affinity"), allowed);
    }

    #[test]
    fn a_deadline_timer_expires_only_when_due_and_can_be_pushed_on() {
        let t = DeadlineTimer::new().expect("timerfd");
        assert!(!t.take_expiry());
        t.arm_at(now_ns() + 50_000_000).expect("arm");
        t.arm_at(now_ns() + 60_000_000).expect("re-arm");
        std::thread::sleep(std::time::Duration::from_millis(10));
        assert!(!t.take_expiry(), "expired before its time");
        t.arm_at(now_ns()).expect("arm now");
        std::thread::sleep(std::time::Duration::from_millis(5));
        assert!(t.take_expiry());
        t.disarm().expect("disarm");
        assert!(!t.take_expiry());
    }

    #[test]
    fn the_policy_of_this_thread_is_readable() {
        assert!(policy_of(0).is_ok());
        assert!(current_tid() > 0);
        assert!(timer_slack_ns() > 0);
    }
}

pub mod backoff;
pub mod clock;
pub mod probe;

/// The conventional name of signal number `signal` (`"SIGKILL"`), or `"signal N"`.
#[must_use]
pub fn signal_name(signal: i32) -> String {
    let name = match signal {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGTRAP => "SIGTRAP",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGUSR1 => "SIGUSR1",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGUSR2 => "SIGUSR2",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGALRM => "SIGALRM",
        libc::SIGTERM => "SIGTERM",
        _ => return format!("signal {signal}"),
    };
    name.to_owned()
}

#[cfg(test)]
mod signal_name_tests {
    use super::signal_name;

    #[test]
    fn signal_names() {
        assert_eq!(signal_name(libc::SIGKILL), "SIGKILL");
        assert_eq!(signal_name(64), "signal 64");
    }
}
