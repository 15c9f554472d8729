//! The counters of a [`CycleWaiter`](crate::CycleWaiter) or [`Pacer`](crate::Pacer), and
//! their report for [`Health`](crate::Health).

use crate::wait::WaitMode;

/// Counters of a [`CycleWaiter`](crate::CycleWaiter) or [`Pacer`](crate::Pacer), since it
/// was made.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WaitStats {
    /// Waits that returned an item (or, for a pacer, reached its time).
    pub items: u64,
    /// Items caught by polling: no wake-up on the path.
    pub caught_polling: u64,
    /// Items found on waking (woken by the event, or there at the first look).
    pub found_on_wake: u64,
    /// Waits that polled until their bound without an item, then slept.
    pub fallbacks: u64,
    /// Total time spent polling, ns.
    pub spin_ns: u64,
    /// Timed sleeps that ended after their time (hybrid: after the polling should have
    /// begun), and by how much in total, ns.
    pub late_wakes: u64,
    /// Sum of the lateness of every timed sleep, ns.
    pub lateness_ns: u64,
    /// Timed sleeps measured.
    pub timed_sleeps: u64,
}

impl WaitStats {
    /// These counters as a [`WaitReport`](crate::WaitReport) for [`Health`](crate::Health).
    #[must_use]
    pub fn report(&self, mode: WaitMode, lead_ns: u64, jitter_ns: u64) -> crate::WaitReport {
        crate::WaitReport {
            mode: mode.code(),
            reserved: [0; 7],
            items: self.items,
            caught_polling: self.caught_polling,
            fallbacks: self.fallbacks,
            spin_ns: self.spin_ns,
            timed_sleeps: self.timed_sleeps,
            lateness_ns: self.lateness_ns,
            lead_ns: u32::try_from(lead_ns).unwrap_or(u32::MAX),
            jitter_ns: u32::try_from(jitter_ns).unwrap_or(u32::MAX),
        }
    }
}

impl core::fmt::Display for WaitStats {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let per = |v: u64, n: u64| if n == 0 { 0.0 } else { v as f64 / n as f64 };
        write!(
            f,
            "{} items, {:.1} % caught polling, {} fallbacks, {:.1} us polled per item, \
             {} timed sleeps {:.1} us late on average ({} later than their lead)",
            self.items,
            100.0 * per(self.caught_polling, self.items),
            self.fallbacks,
            per(self.spin_ns, self.items) * 1e-3,
            self.timed_sleeps,
            per(self.lateness_ns, self.timed_sleeps) * 1e-3,
            self.late_wakes,
        )
    }
}
