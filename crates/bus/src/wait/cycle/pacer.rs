//! [`Pacer`]: sleeping until a time by a [`WaitPolicy`].

use core::time::Duration;

use super::{
    INITIAL_LATENESS_NS, LEAD_GUARD_NS, LEAD_QUANTILE, SIGNAL_CHECK_EVERY, TRACKER_STEP_NS, WaitStats, bounds,
    duration_ns, period_ns,
};
use crate::error::WaitError;
use crate::time::monotonic_ns;
use crate::wait::cadence::QuantileTracker;
use crate::wait::policy::{WaitMode, WaitPolicy};
use crate::wait::sys::{self, Woke};

/// Sleeps until a time by a [`WaitPolicy`]: the pacing of a process that is its own
/// clock (the rig simulator). `hybrid` sleeps until shortly before the time (the 99th
/// percentile of its own lateness) and polls the clock for the rest; `spin` polls for
/// at most the spin limit; `event` only sleeps.
#[derive(Debug, Clone)]
pub struct Pacer {
    policy: WaitPolicy,
    lateness: QuantileTracker,
    stats: WaitStats,
}

impl Pacer {
    /// A pacer for a loop of period `period` (bounds the lead to 45 % of it). Sets the
    /// calling thread's timer slack to 1 ns, as
    /// [`CycleWaiter::new`](crate::CycleWaiter::new) does.
    #[must_use]
    pub fn new(policy: WaitPolicy, period: Duration) -> Pacer {
        let _ = vsj_rt::set_timer_slack_ns(1);
        let (lead_max, _) = bounds(period_ns(period), policy.spin_limit);
        Pacer {
            policy,
            lateness: QuantileTracker::new(LEAD_QUANTILE, INITIAL_LATENESS_NS, TRACKER_STEP_NS, 0, lead_max),
            stats: WaitStats::default(),
        }
    }

    /// The counters.
    #[must_use]
    pub fn stats(&self) -> WaitStats {
        self.stats
    }

    /// The lead `hybrid` now wakes with, ns.
    #[must_use]
    pub fn lead_ns(&self) -> u64 {
        self.lateness.value_ns() + LEAD_GUARD_NS
    }

    /// The counters with the mode and the current lead, for [`Health`](crate::Health).
    #[must_use]
    pub fn report(&self) -> crate::WaitReport {
        self.stats.report(self.policy.mode, self.lead_ns(), 0)
    }

    /// Returns at `at_ns` (`monotonic_ns()`; at once if past), or `false` as soon as a
    /// shutdown is requested.
    ///
    /// # Errors
    /// [`WaitError`] if the sleep fails.
    pub fn sleep_until(&mut self, at_ns: u64) -> Result<bool, WaitError> {
        let now = monotonic_ns();
        if sys::poll_signals() {
            return Ok(false);
        }
        if now >= at_ns {
            self.stats.items += 1;
            return Ok(true);
        }
        let wake = match self.policy.mode {
            WaitMode::Event => at_ns,
            WaitMode::Spin => at_ns.saturating_sub(duration_ns(self.policy.spin_limit)),
            WaitMode::Hybrid => at_ns.saturating_sub(self.lead_ns()),
        };
        let mut slept = false;
        while monotonic_ns() < wake {
            slept = true;
            if sys::block(&mut [], Some(wake))? == Woke::Signal && sys::poll_signals() {
                return Ok(false);
            }
        }
        let woke = monotonic_ns();
        if slept {
            let late = woke.saturating_sub(wake);
            self.lateness.observe(late);
            self.stats.timed_sleeps += 1;
            self.stats.lateness_ns += late;
        }
        if woke > at_ns {
            self.stats.late_wakes += 1;
            self.stats.found_on_wake += 1;
        } else if self.policy.mode != WaitMode::Event {
            if !spin_to(at_ns) {
                return Ok(false);
            }
            self.stats.caught_polling += 1;
            self.stats.spin_ns += monotonic_ns().saturating_sub(woke);
        }
        self.stats.items += 1;
        Ok(true)
    }
}

fn spin_to(at_ns: u64) -> bool {
    let mut turns: u32 = 0;
    loop {
        turns = turns.wrapping_add(1);
        if turns.is_multiple_of(SIGNAL_CHECK_EVERY) && sys::poll_signals() {
            return false;
        }
        if monotonic_ns() >= at_ns {
            return true;
        }
        std::thread::yield_now();
    }
}
