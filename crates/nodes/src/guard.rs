//! The deadline guard: vsj-io stays in charge of the rig even when a controller that
//! shares its core and its real-time priority does not give the core back.
//!
//! vsj-io and the controller hand each cycle to each other by yielding the core, which
//! only works between equal `SCHED_FIFO` priorities. A controller that computes for
//! longer than a cycle (or hangs) would then keep vsj-io from answering the rig at all,
//! and its hold law would never run. So vsj-io arms a deadline timer after every cycle,
//! for a little after the next one should be done; a guard thread one priority above
//! sleeps on it. If it fires, the cycle is overdue: the guard raises vsj-io above the
//! controller, vsj-io answers the rig with its hold law, and after that cycle it drops
//! back to its own priority. In normal operation the timer is pushed on every cycle and
//! never fires.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use vsj_rt::{DeadlineTimer, Policy};

/// How often the guard thread looks for a stop request while nothing happens.
const POLL: Duration = Duration::from_millis(100);

/// A running guard (see the [module docs](self)).
#[derive(Debug)]
pub struct DeadlineGuard {
    timer: Arc<DeadlineTimer>,
    stop: Arc<AtomicBool>,
    boosted: Arc<AtomicBool>,
    boosts: Arc<AtomicU64>,
    base_priority: u8,
    main_tid: u32,
    thread: Option<JoinHandle<()>>,
}

impl DeadlineGuard {
    /// Starts a guard for the calling thread if it runs under `SCHED_FIFO` (a
    /// time-shared vsj-io cannot be starved for long: the kernel shares the core) and
    /// the guard may run one priority above it; `None` otherwise (logged).
    #[must_use]
    pub fn start() -> Option<DeadlineGuard> {
        let base_priority = match vsj_rt::policy_of(0) {
            Ok(Policy::Fifo { priority }) if priority < 99 => priority,
            _ => return None,
        };
        let timer = match DeadlineTimer::new() {
            Ok(t) => Arc::new(t),
            Err(e) => {
                tracing::warn!("no deadline guard: cannot create its timer: {e}");
                return None;
            }
        };
        let main_tid = vsj_rt::current_tid();
        let stop = Arc::new(AtomicBool::new(false));
        let boosted = Arc::new(AtomicBool::new(false));
        let boosts = Arc::new(AtomicU64::new(0));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = {
            let (timer, stop, boosted, boosts) = (
                Arc::clone(&timer),
                Arc::clone(&stop),
                Arc::clone(&boosted),
                Arc::clone(&boosts),
            );
            std::thread::Builder::new()
                .name("io-deadline-guard".into())
                .spawn(move || {
                    if let Err(e) = vsj_rt::set_fifo(0, base_priority + 1) {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                    let _ = ready_tx.send(Ok(()));
                    guard_loop(&timer, &stop, &boosted, &boosts, main_tid, base_priority + 1);
                })
        };
        let thread = match thread {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!("no deadline guard: cannot start its thread: {e}");
                return None;
            }
        };
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                tracing::warn!(
                    "no deadline guard: it cannot run at SCHED_FIFO {} ({e}); a controller that keeps \
                     the core could keep vsj-io from holding the motors",
                    base_priority + 1
                );
                let _ = thread.join();
                return None;
            }
            Err(_) => return None,
        }
        tracing::info!(
            "deadline guard at SCHED_FIFO {} over vsj-io's {base_priority}",
            base_priority + 1
        );
        Some(DeadlineGuard {
            timer,
            stop,
            boosted,
            boosts,
            base_priority,
            main_tid,
            thread: Some(thread),
        })
    }

    /// The next cycle should be done by `at_ns` (`monotonic_ns()`): if it is not, the
    /// guard raises vsj-io then.
    pub fn expect_by(&self, at_ns: u64) {
        if let Err(e) = self.timer.arm_at(at_ns) {
            tracing::debug!("deadline guard: arming failed: {e}");
        }
    }

    /// Nothing to guard (no frames): disarms.
    pub fn idle(&self) {
        let _ = self.timer.disarm();
    }

    /// After a cycle: if the guard had raised vsj-io, drops it back to its priority and
    /// returns true.
    pub fn settle(&self) -> bool {
        if !self.boosted.swap(false, Ordering::AcqRel) {
            return false;
        }
        if let Err(e) = vsj_rt::set_fifo(self.main_tid, self.base_priority) {
            tracing::warn!("deadline guard: cannot return to priority {}: {e}", self.base_priority);
        }
        true
    }

    /// How often the guard had to raise vsj-io.
    #[must_use]
    pub fn boosts(&self) -> u64 {
        self.boosts.load(Ordering::Relaxed)
    }
}

impl Drop for DeadlineGuard {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.timer.arm_at(1);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn guard_loop(
    timer: &DeadlineTimer,
    stop: &AtomicBool,
    boosted: &AtomicBool,
    boosts: &AtomicU64,
    main_tid: u32,
    priority: u8,
) {
    while !stop.load(Ordering::Relaxed) {
        match vsj_bus::wait::wait_readable(timer.fd(), POLL) {
            Ok(true) if timer.take_expiry() && !stop.load(Ordering::Relaxed) => {
                if vsj_rt::set_fifo(main_tid, priority).is_ok() {
                    boosted.store(true, Ordering::Release);
                    boosts.fetch_add(1, Ordering::Relaxed);
                }
            }
            Ok(_) => {}
            Err(_) => std::thread::sleep(POLL),
        }
    }
}
