//! Waiting for what arrives once per cycle, by a [`WaitPolicy`]: [`CycleWaiter`] for a
//! stream (frames, samples), [`CycleWaiter::wait_until`] for an answer with a deadline
//! (a command), and [`Pacer`] for a time (the simulator's next frame).
//!
//! - `source`: what a [`CycleWaiter`] waits on ([`WaitSource`]) and what a wait ends
//!   with ([`Waited`], [`Arrival`], [`Caught`]);
//! - this file: [`CycleWaiter`], its event, spin and hybrid waits;
//! - `stats`: the counters of both waiters ([`WaitStats`]) and their report;
//! - `pacer`: [`Pacer`].

mod pacer;
#[cfg(test)]
mod simulated;
mod source;
mod stats;
#[cfg(test)]
mod tests;

use core::time::Duration;

use super::cadence::{Cadence, QuantileTracker};
use super::policy::{WaitMode, WaitPolicy};
use super::sys::{SystemClock, WaitClock, Woke};

pub use pacer::Pacer;
pub use source::{Arrival, Caught, WaitSource, Waited};
pub use stats::WaitStats;

/// How far before the due time `hybrid` starts polling, beyond the tracked lateness.
const LEAD_GUARD_NS: u64 = 5_000;
/// Quantile of a wake-up's lateness that the lead covers.
const LEAD_QUANTILE: f64 = 0.99;
/// Quantile of an arrival's lateness (against the earliest arrivals) that the polling
/// covers after the due time.
const JITTER_QUANTILE: f64 = 0.99;
/// Step of both quantile trackers, ns.
const TRACKER_STEP_NS: u64 = 2_000;
/// Starting estimates, ns.
const INITIAL_LATENESS_NS: u64 = 50_000;
const INITIAL_JITTER_NS: u64 = 30_000;

/// Waits for the items of a periodic stream by a [`WaitPolicy`].
///
/// In `hybrid` it predicts the next arrival ([`Cadence`], from the arrivals reported
/// with [`CycleWaiter::arrived`]), sleeps until `lead` before it, polls until `jitter`
/// after it, and then sleeps until notified.
///
/// `lead` is the 99th percentile of the lead each wait *needed*: an item caught
/// `m` ns after polling began needed `lead - m`; one already there on waking needed
/// more than the lead had. So it covers whatever stood between the wake-up and the
/// item (this host's wake-up lateness, or a higher-priority process of the same loop
/// still running on the core), and shrinks when the process starts polling earlier than
/// it has to. `jitter` is the 99th percentile of the arrivals' lateness against the
/// earliest ones. Both are bounded by the period and by the policy's spin limit.
#[derive(Debug, Clone)]
pub struct CycleWaiter<C: WaitClock = SystemClock> {
    clock: C,
    policy: WaitPolicy,
    /// Whether a requested shutdown ends waits ([`Waited::Interrupted`]).
    stop_on_shutdown: bool,
    cadence: Cadence,
    /// The lead needed to be polling before an item arrives (its 99th percentile).
    lead: QuantileTracker,
    jitter: QuantileTracker,
    stats: WaitStats,
}

impl CycleWaiter {
    /// A waiter for a stream of nominal period `period` (corrected later with
    /// [`CycleWaiter::set_period`] from the source's own clock).
    #[must_use]
    ///
    /// Sets the calling thread's timer slack to 1 ns (from the kernel's 50 us), so that
    /// its sleeps end when asked and `hybrid` needs less lead.
    pub fn new(policy: WaitPolicy, period: Duration) -> CycleWaiter {
        let _ = vsj_rt::set_timer_slack_ns(1);
        CycleWaiter::with_clock(policy, period, SystemClock)
    }
}

impl<C: WaitClock> CycleWaiter<C> {
    /// [`CycleWaiter::new`] on another clock (a simulated one, in tests).
    #[must_use]
    pub fn with_clock(policy: WaitPolicy, period: Duration, clock: C) -> CycleWaiter<C> {
        let p = period_ns(period);
        let (lead_max, jitter_max) = bounds(p, policy.spin_limit);
        CycleWaiter {
            clock,
            policy,
            stop_on_shutdown: true,
            cadence: Cadence::new(p),
            lead: QuantileTracker::new(LEAD_QUANTILE, INITIAL_LATENESS_NS, TRACKER_STEP_NS, 0, lead_max),
            jitter: QuantileTracker::new(
                JITTER_QUANTILE,
                INITIAL_JITTER_NS,
                TRACKER_STEP_NS,
                MIN_JITTER_NS,
                jitter_max,
            ),
            stats: WaitStats::default(),
        }
    }

    /// The policy.
    #[must_use]
    pub fn policy(&self) -> WaitPolicy {
        self.policy
    }

    /// Waits by `mode` from now on (the cadence seen so far is kept): a controller in
    /// standby beside the loop's core waits by events, and polls once it is active.
    pub fn set_mode(&mut self, mode: WaitMode) {
        self.policy.mode = mode;
    }

    /// The counters.
    #[must_use]
    pub fn stats(&self) -> WaitStats {
        self.stats
    }

    /// The counters with the mode and the current windows, for [`Health`](crate::Health).
    #[must_use]
    pub fn report(&self) -> crate::WaitReport {
        self.stats.report(self.policy.mode, self.lead_ns(), self.jitter_ns())
    }

    /// Whether a requested shutdown (SIGINT/SIGTERM) ends waits with
    /// [`Waited::Interrupted`] (the default). A process that must go on for a few cycles
    /// while it shuts down (vsj-io answering frames with disables) turns this off: a
    /// signal then only shortens a sleep.
    pub fn set_stop_on_shutdown(&mut self, stop: bool) {
        self.stop_on_shutdown = stop;
    }

    fn shutdown(&self) -> bool {
        self.stop_on_shutdown && self.clock.shutdown_requested()
    }

    /// How far before the due time `hybrid` now starts polling, ns.
    #[must_use]
    pub fn lead_ns(&self) -> u64 {
        self.lead.value_ns() + LEAD_GUARD_NS
    }

    /// How long after the due time `hybrid` now polls before sleeping, ns.
    #[must_use]
    pub fn jitter_ns(&self) -> u64 {
        self.jitter.value_ns()
    }

    /// The stream's period, ns.
    #[must_use]
    pub fn period_ns(&self) -> u64 {
        self.cadence.period_ns()
    }

    /// Sets the stream's period, measured on its own clock (rig time over seq).
    pub fn set_period(&mut self, period: Duration) {
        let p = period_ns(period);
        if p == self.cadence.period_ns() {
            return;
        }
        self.cadence.set_period(p);
        let (lead_max, jitter_max) = bounds(p, self.policy.spin_limit);
        self.lead.set_bounds(0, lead_max);
        self.jitter.set_bounds(MIN_JITTER_NS, jitter_max);
    }

    /// Forgets the stream's timing (the source restarted).
    pub fn reset(&mut self) {
        self.cadence.reset();
    }

    /// Reports the item the last wait returned: `slots` periods after the previous one
    /// (from the source's sequence numbers; 1 normally). Without these reports `hybrid`
    /// has no prediction and waits as `event` does.
    pub fn arrived(&mut self, arrival: Arrival, slots: u64) {
        let exact = arrival.caught == Caught::Polling;
        let late = self.cadence.observe_slot(arrival.at_ns, exact, slots);
        if slots > 0 && (exact || late > self.jitter.value_ns()) {
            // Found after the polling window: it came later than the window covers (by
            // how much is not known, but the tracker only needs to know it was above).
            self.jitter.observe(late);
        }
    }

    /// Waits at most `timeout` for the next item of `source`.
    ///
    /// # Errors
    /// What `source` fails with, or [`WaitError`](crate::WaitError) (converted) if the sleep fails.
    pub fn wait<S: WaitSource>(&mut self, source: &mut S, timeout: Duration) -> Result<Waited<S::Item>, S::Error> {
        let start = self.clock.now_ns();
        let limit = start.saturating_add(duration_ns(timeout));
        if self.shutdown() {
            return Ok(Waited::Interrupted);
        }
        // Stamped when `take` returned, not when it was called: a read can block inside
        // the kernel until the item is readable (a tty read waits for the kernel's
        // flush of the driver's buffer, 200-300 us when the worker that does it waits
        // for a CPU), and that time is not the item's.
        if let Some(item) = source.take()? {
            return Ok(self.found(item, self.clock.now_ns(), Caught::OnWake));
        }
        match self.policy.mode {
            WaitMode::Event => {}
            WaitMode::Spin => {
                let until = start.saturating_add(duration_ns(self.policy.spin_limit)).min(limit);
                match self.spin(source, until)? {
                    Spun::Item(item, at) => return Ok(self.found(item, at, Caught::Polling)),
                    Spun::Interrupted => return Ok(Waited::Interrupted),
                    Spun::Bound => self.stats.fallbacks += 1,
                }
            }
            WaitMode::Hybrid => {
                if let Some(w) = self.hybrid(source, start, limit)? {
                    return Ok(w);
                }
            }
        }
        self.sleep_for_item(source, limit)
    }

    /// The `hybrid` part of a wait: sleep until the lead, poll until the jitter bound.
    /// `None`: no prediction, or the bound passed; sleep until notified.
    fn hybrid<S: WaitSource>(
        &mut self,
        source: &mut S,
        start: u64,
        limit: u64,
    ) -> Result<Option<Waited<S::Item>>, S::Error> {
        let jitter = self.jitter_ns();
        let Some(due) = self.cadence.next_due(start.saturating_sub(jitter)) else {
            return Ok(None);
        };
        let spin_from = due.saturating_sub(self.lead_ns());
        let spin_to = due
            .saturating_add(jitter)
            .min(spin_from.max(start).saturating_add(duration_ns(self.policy.spin_limit)))
            .min(limit);
        let lead = self.lead_ns();
        // Sleep until the lead. A notification that wakes us early without an item (a
        // late one for an item already taken) sends us back to sleep.
        while self.clock.now_ns() < spin_from {
            source.clear()?;
            if let Some(item) = source.take()? {
                return Ok(Some(self.found(item, self.clock.now_ns(), Caught::OnWake)));
            }
            let woke = self.clock.block(source.fds(), Some(spin_from.min(limit)))?;
            let now = self.clock.now_ns();
            if woke == Woke::Signal && self.shutdown() {
                return Ok(Some(Waited::Interrupted));
            }
            if now >= spin_from {
                self.note_lateness(now - spin_from);
            }
            if let Some(item) = source.take()? {
                // It was there when we woke: the lead was too short by at least this
                // much (or the prediction too late).
                self.lead.observe(
                    lead.saturating_add(now.saturating_sub(spin_from))
                        .max(due.saturating_sub(now))
                        + 1,
                );
                return Ok(Some(self.found(item, self.clock.now_ns(), Caught::OnWake)));
            }
            if now >= limit {
                return Ok(Some(Waited::Timeout));
            }
        }
        let poll_start = self.clock.now_ns();
        match self.spin(source, spin_to)? {
            Spun::Item(item, at) => {
                // Caught with `at - poll_start` to spare: that much less lead would have
                // done (not less than zero).
                self.lead.observe(lead.saturating_sub(at.saturating_sub(poll_start)));
                Ok(Some(self.found(item, at, Caught::Polling)))
            }
            Spun::Interrupted => Ok(Some(Waited::Interrupted)),
            Spun::Bound => {
                self.stats.fallbacks += 1;
                Ok(None)
            }
        }
    }

    /// Waits for an item until `deadline_ns` (`monotonic_ns()`), for an answer that
    /// follows something this process just sent: `event` sleeps until notified; `spin`
    /// and `hybrid` poll until the deadline (at most the spin limit), then sleep.
    ///
    /// # Errors
    /// What `source` fails with, or [`WaitError`](crate::WaitError) (converted) if the sleep fails.
    pub fn wait_until<S: WaitSource>(&mut self, source: &mut S, deadline_ns: u64) -> Result<Waited<S::Item>, S::Error> {
        self.wait_until_polling(source, self.policy.spin_limit, deadline_ns)
    }

    /// [`CycleWaiter::wait_until`], polling for at most `poll_for` (and the spin limit)
    /// before sleeping: for an answer that may need this process's core to be produced.
    ///
    /// # Errors
    /// As [`CycleWaiter::wait_until`].
    pub fn wait_until_polling<S: WaitSource>(
        &mut self,
        source: &mut S,
        poll_for: Duration,
        deadline_ns: u64,
    ) -> Result<Waited<S::Item>, S::Error> {
        let start = self.clock.now_ns();
        if self.shutdown() {
            return Ok(Waited::Interrupted);
        }
        if let Some(item) = source.take()? {
            return Ok(self.found(item, self.clock.now_ns(), Caught::OnWake));
        }
        if self.policy.mode != WaitMode::Event {
            let until = start
                .saturating_add(duration_ns(self.policy.spin_limit.min(poll_for)))
                .min(deadline_ns);
            match self.spin(source, until)? {
                Spun::Item(item, at) => return Ok(self.found(item, at, Caught::Polling)),
                Spun::Interrupted => return Ok(Waited::Interrupted),
                Spun::Bound if until < deadline_ns => self.stats.fallbacks += 1,
                Spun::Bound => return Ok(Waited::Timeout),
            }
        }
        self.sleep_for_item(source, deadline_ns)
    }

    /// Sleeps until an item arrives or `limit` passes.
    fn sleep_for_item<S: WaitSource>(&mut self, source: &mut S, limit: u64) -> Result<Waited<S::Item>, S::Error> {
        loop {
            source.clear()?;
            if let Some(item) = source.take()? {
                return Ok(self.found(item, self.clock.now_ns(), Caught::OnWake));
            }
            let now = self.clock.now_ns();
            if now >= limit {
                return Ok(Waited::Timeout);
            }
            let woke = self.clock.block(source.fds(), Some(limit))?;
            if woke == Woke::Signal && self.shutdown() {
                return Ok(Waited::Interrupted);
            }
            if let Some(item) = source.take()? {
                return Ok(self.found(item, self.clock.now_ns(), Caught::OnWake));
            }
        }
    }

    /// Polls `source` until an item, `until`, or a shutdown.
    fn spin<S: WaitSource>(&mut self, source: &mut S, until: u64) -> Result<Spun<S::Item>, S::Error> {
        let start = self.clock.now_ns();
        let mut turns: u32 = 0;
        let result = loop {
            if let Some(item) = source.take()? {
                break Spun::Item(item, self.clock.now_ns());
            }
            turns = turns.wrapping_add(1);
            if turns.is_multiple_of(SIGNAL_CHECK_EVERY) && self.shutdown() {
                break Spun::Interrupted;
            }
            if self.clock.now_ns() >= until {
                break Spun::Bound;
            }
            // Give the core to a process of the same priority that is ready (vsj-io and
            // the controller share one): a poll costs a system call, a hand-over no
            // wake-up.
            std::thread::yield_now();
        };
        self.stats.spin_ns += self.clock.now_ns().saturating_sub(start);
        Ok(result)
    }

    fn found<T>(&mut self, item: T, at_ns: u64, caught: Caught) -> Waited<T> {
        self.stats.items += 1;
        match caught {
            Caught::Polling => self.stats.caught_polling += 1,
            Caught::OnWake => self.stats.found_on_wake += 1,
        }
        Waited::Item(item, Arrival { at_ns, caught })
    }

    fn note_lateness(&mut self, late_ns: u64) {
        self.stats.timed_sleeps += 1;
        self.stats.lateness_ns += late_ns;
        if late_ns > self.lead_ns() {
            self.stats.late_wakes += 1;
        }
    }
}

/// What a spin ended with.
enum Spun<T> {
    Item(T, u64),
    Interrupted,
    Bound,
}

/// A spin looks for SIGINT/SIGTERM every this many polls: iceoryx2's signal latch sits
/// behind a process-wide mutex, which two spinning threads would fight over.
const SIGNAL_CHECK_EVERY: u32 = 256;

/// Smallest polling window after the due time, ns.
const MIN_JITTER_NS: u64 = 10_000;

/// (largest lead, largest jitter window) for a period: the lead at most 45 % of the
/// period, the window at most 25 %, neither beyond the spin limit. A wait thus leaves its
/// core free for at least 30 % of every period, whatever this host does: the kernel's
/// workers (which move serial bytes) and lower-priority processes get to run.
fn bounds(period_ns: u64, spin_limit: Duration) -> (u64, u64) {
    let limit = duration_ns(spin_limit);
    let lead_max = (period_ns * 45 / 100).min(limit);
    let jitter_max = (period_ns / 4).min(limit).max(MIN_JITTER_NS);
    (lead_max, jitter_max)
}

fn period_ns(period: Duration) -> u64 {
    duration_ns(period).max(1)
}

fn duration_ns(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}
