//! Signals to processes, always by pid (never by name, never to a group), and the
//! parent-death signal of the children.

use std::io;
use std::os::unix::process::CommandExt as _;
use std::process::Command;

/// A signal the launcher sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// SIGINT (Ctrl-C).
    Int,
    /// SIGTERM: please stop (a vsj process shuts down in order).
    Term,
    /// SIGKILL: stop now.
    Kill,
    /// SIGSTOP: freeze (tests use it to stand in for a stalled host).
    Stop,
    /// SIGCONT: resume a frozen process.
    Cont,
}

impl Signal {
    fn number(self) -> libc::c_int {
        match self {
            Signal::Int => libc::SIGINT,
            Signal::Term => libc::SIGTERM,
            Signal::Kill => libc::SIGKILL,
            Signal::Stop => libc::SIGSTOP,
            Signal::Cont => libc::SIGCONT,
        }
    }
}

pub use vsj_rt::signal_name;

/// Sends `signal` to the one process `pid`.
///
/// # Errors
/// `InvalidInput` for pid 0 or a pid above `i32::MAX` (these would address process
/// groups); otherwise the OS error (`ESRCH`: no such process).
pub fn send_signal(pid: u32, signal: Signal) -> io::Result<()> {
    kill(pid, signal.number())
}

/// The real-time (`SCHED_FIFO` or `SCHED_RR`) priority process `pid` runs at; `None`
/// when it runs under a normal policy or cannot be read.
#[must_use]
#[allow(unsafe_code)]
pub fn realtime_priority_of(pid: u32) -> Option<u8> {
    let pid = libc::pid_t::try_from(pid).ok()?;
    let mut param = libc::sched_param { sched_priority: 0 };
    // SAFETY: plain system calls on a pid; `param` is a valid, exclusively borrowed
    // sched_param that sched_getparam only writes into.
    let (policy, rc) = unsafe { (libc::sched_getscheduler(pid), libc::sched_getparam(pid, &raw mut param)) };
    if rc != 0 || (policy != libc::SCHED_FIFO && policy != libc::SCHED_RR) {
        return None;
    }
    u8::try_from(param.sched_priority).ok()
}

/// Whether process `pid` exists (it may be a zombie not reaped yet).
#[must_use]
pub fn is_alive(pid: u32) -> bool {
    match kill(pid, 0) {
        Ok(()) => true,
        // It exists but belongs to someone else.
        Err(e) => e.raw_os_error() == Some(libc::EPERM),
    }
}

/// `kill(2)` for exactly one process. pid 0 and negative pids (process groups, or
/// every process for -1) are refused before the call.
#[allow(unsafe_code)]
fn kill(pid: u32, signal: libc::c_int) -> io::Result<()> {
    let pid = match libc::pid_t::try_from(pid) {
        Ok(p) if p > 0 => p,
        _ => {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("refusing to signal pid {pid}: not a single process"),
            ));
        }
    };
    // SAFETY: kill(2) has no memory-safety preconditions; pid is > 0, so exactly one
    // process is addressed.
    if unsafe { libc::kill(pid, signal) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Prepares the child `command` will start, in the forked child before exec:
/// - it gets SIGTERM when the launcher dies (Linux `PR_SET_PDEATHSIG`), so a launcher
///   killed with SIGKILL does not leave its stack running unsupervised: each process
///   shuts down as on a normal stop. If the launcher is already gone when the child
///   starts, the spawn fails instead. (The signal fires when the *thread* that spawned
///   the child ends; the launcher spawns from its main thread.)
/// - every inherited file descriptor above stderr is marked close-on-exec. iceoryx2
///   0.10 opens its files without `O_CLOEXEC`; a child that inherited the launcher's
///   node lock would keep the launcher's node "alive" after the launcher died, and
///   hold its services open.
/// - it runs at `nice`, under `SCHED_FIFO` at `realtime_priority` (if > 0) and on
///   `cpus` (if given), as far as it is allowed (the launcher reads them back and warns).
#[allow(unsafe_code)]
pub fn prepare_child(command: &mut Command, nice: i32, realtime_priority: u8, cpus: Option<vsj_rt::CpuSet>) {
    let parent = libc::pid_t::try_from(std::process::id()).unwrap_or(0);
    // SAFETY: the closure runs in the forked child before exec, makes only
    // async-signal-safe system calls (prctl, getppid, setpriority, sched_setscheduler,
    // sched_setaffinity, close_range, fcntl) and never allocates: its errors are plain
    // OS error numbers, which std reports through its pipe.
    unsafe {
        command.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(io::Error::last_os_error());
            }
            // The launcher died between fork and prctl: do not start an orphan (ESRCH:
            // "no such process", the parent).
            if libc::getppid() != parent {
                return Err(io::Error::from_raw_os_error(libc::ESRCH));
            }
            if let Some(set) = &cpus {
                // Best effort; the launcher reads the affinity back and warns.
                let _ = set.apply_to_current_thread();
            }
            if nice != 0 {
                // Best effort: without privileges a negative niceness is refused.
                let _ = libc::setpriority(libc::PRIO_PROCESS, 0, nice);
            }
            if realtime_priority > 0 {
                // Best effort too; the launcher reads the policy back and warns.
                let param = libc::sched_param {
                    sched_priority: libc::c_int::from(realtime_priority),
                };
                let _ = libc::sched_setscheduler(0, libc::SCHED_FIFO, &raw const param);
            }
            let first: libc::c_uint = 3;
            let all = libc::syscall(
                libc::SYS_close_range,
                first,
                libc::c_uint::MAX,
                libc::CLOSE_RANGE_CLOEXEC,
            );
            if all != 0 {
                // Kernels before 5.11: one descriptor at a time (EBADF for unused ones).
                for fd in 3..4096 {
                    let flags = libc::fcntl(fd, libc::F_GETFD);
                    if flags >= 0 {
                        libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
                    }
                }
            }
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn group_pids_are_refused() {
        assert_eq!(
            send_signal(0, Signal::Term).unwrap_err().kind(),
            io::ErrorKind::InvalidInput
        );
        assert_eq!(
            send_signal(u32::MAX, Signal::Kill).unwrap_err().kind(),
            io::ErrorKind::InvalidInput
        );
        assert!(!is_alive(0));
    }

    #[test]
    fn own_process_is_alive_and_signals_reach_a_child() {
        assert!(is_alive(std::process::id()));
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        assert!(is_alive(child.id()));
        send_signal(child.id(), Signal::Term).unwrap();
        let status = child.wait().unwrap();
        assert_eq!(
            std::os::unix::process::ExitStatusExt::signal(&status),
            Some(libc::SIGTERM)
        );
        assert!(!is_alive(child.id()));
    }

    #[test]
    #[allow(unsafe_code)]
    fn children_do_not_inherit_descriptors() {
        // SAFETY: dup(2) of stderr; the new descriptor is closed below.
        let fd = unsafe { libc::dup(2) };
        assert!(fd > 2);
        let probe = |prepared: bool| {
            let mut command = Command::new("sh");
            command.args(["-c", &format!("[ -e /proc/self/fd/{fd} ] && echo open || echo closed")]);
            if prepared {
                prepare_child(&mut command, 0, 0, None);
            }
            let out = command.output().unwrap();
            String::from_utf8_lossy(&out.stdout).trim().to_owned()
        };
        // Without preparation a descriptor without O_CLOEXEC leaks into the child.
        assert_eq!(probe(false), "open");
        assert_eq!(probe(true), "closed");
        // SAFETY: closing the descriptor dup'ed above, used by nothing else.
        unsafe { libc::close(fd) };
    }
}
