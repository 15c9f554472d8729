//! Waiting for what arrives once per cycle, by a [`WaitPolicy`]: [`CycleWaiter`] for a
//! stream (frames, samples), [`CycleWaiter::wait_until`] for an answer with a deadline
//! (a command), and [`Pacer`] for a time (the simulator's next frame).

use core::time::Duration;

use super::cadence::{Cadence, QuantileTracker};
use super::policy::{WaitMode, WaitPolicy};
use super::sys::{self, SystemClock, WaitClock, Woke};
use crate::error::WaitError;
use crate::time::monotonic_ns;

/// Something a [`CycleWaiter`] waits on: a non-blocking check for the next item, and the
/// descriptors that become readable when one may be there.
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

/// Counters of a [`CycleWaiter`] or [`Pacer`], since it was made.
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
    /// What `source` fails with, or [`WaitError`] (converted) if the sleep fails.
    pub fn wait<S: WaitSource>(&mut self, source: &mut S, timeout: Duration) -> Result<Waited<S::Item>, S::Error> {
        let start = self.clock.now_ns();
        let limit = start.saturating_add(duration_ns(timeout));
        if self.shutdown() {
            return Ok(Waited::Interrupted);
        }
        if let Some(item) = source.take()? {
            return Ok(self.found(item, start, Caught::OnWake));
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
                return Ok(Some(self.found(item, now, Caught::OnWake)));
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
    /// What `source` fails with, or [`WaitError`] (converted) if the sleep fails.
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
            return Ok(self.found(item, start, Caught::OnWake));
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
    /// calling thread's timer slack to 1 ns, as [`CycleWaiter::new`] does.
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

#[cfg(test)]
mod tests {
    use super::*;

    use std::os::fd::AsRawFd;
    use std::os::unix::net::UnixDatagram;

    /// Items sent by another thread at given times over a datagram socket, as another
    /// process would publish them.
    struct Sent {
        rx: UnixDatagram,
        fds: [libc::pollfd; 1],
    }

    impl Sent {
        fn start(times: Vec<u64>) -> (Sent, std::thread::JoinHandle<()>) {
            let (tx, rx) = UnixDatagram::pair().expect("socket pair");
            rx.set_nonblocking(true).expect("non-blocking");
            let fd = rx.as_raw_fd();
            let sender = std::thread::spawn(move || {
                // Punctual, as a rig's frames are: paced by a hybrid pacer.
                let mut pacer = Pacer::new(WaitPolicy::new(WaitMode::Hybrid), Duration::from_millis(2));
                for (k, t) in times.into_iter().enumerate() {
                    if !pacer.sleep_until(t).unwrap_or(false) {
                        return;
                    }
                    let _ = tx.send(&(k as u64).to_le_bytes());
                }
            });
            (
                Sent {
                    rx,
                    fds: [sys::pollfd(fd)],
                },
                sender,
            )
        }
    }

    impl WaitSource for Sent {
        type Item = u64;
        type Error = WaitError;
        fn take(&mut self) -> Result<Option<u64>, WaitError> {
            let mut b = [0u8; 8];
            match self.rx.recv(&mut b) {
                Ok(8) => Ok(Some(u64::from_le_bytes(b))),
                _ => Ok(None),
            }
        }
        fn fds(&mut self) -> &mut [libc::pollfd] {
            &mut self.fds
        }
        fn clear(&mut self) -> Result<(), WaitError> {
            Ok(())
        }
    }

    /// Never yields anything.
    struct Silent {
        fds: [libc::pollfd; 0],
    }

    impl WaitSource for Silent {
        type Item = ();
        type Error = WaitError;
        fn take(&mut self) -> Result<Option<()>, WaitError> {
            Ok(None)
        }
        fn fds(&mut self) -> &mut [libc::pollfd] {
            &mut self.fds
        }
        fn clear(&mut self) -> Result<(), WaitError> {
            Ok(())
        }
    }

    #[test]
    fn every_mode_delivers_a_periodic_stream_from_another_thread_in_order() {
        let period = 2_000_000; // 2 ms
        for mode in WaitMode::ALL {
            let t0 = monotonic_ns() + 2_000_000;
            let n = 200u64;
            let (mut src, sender) = Sent::start((0..n).map(|k| t0 + k * period).collect());
            let mut w = CycleWaiter::new(WaitPolicy::new(mode), Duration::from_nanos(period));
            for k in 0..n {
                match w.wait(&mut src, Duration::from_millis(500)).expect("waits") {
                    Waited::Item(i, arrival) => {
                        assert_eq!(i, k, "{mode}");
                        w.arrived(arrival, 1);
                    }
                    other => panic!("{mode}, item {k}: {other:?}"),
                }
            }
            sender.join().expect("sender");
            let s = w.stats();
            assert_eq!(s.items, n);
            // How many are caught by polling depends on this machine's scheduler (the
            // simulated-clock tests below judge that); event mode never polls.
            if mode == WaitMode::Event {
                assert_eq!((s.caught_polling, s.spin_ns), (0, 0), "{s:?}");
            }
        }
    }

    #[test]
    fn event_mode_never_polls_and_a_deadline_wait_times_out() {
        let mut src = Silent { fds: [] };
        for mode in WaitMode::ALL {
            let mut w = CycleWaiter::new(WaitPolicy::new(mode), Duration::from_millis(1));
            let deadline = monotonic_ns() + 300_000;
            assert_eq!(w.wait_until(&mut src, deadline).expect("waits"), Waited::Timeout);
            assert!(monotonic_ns() >= deadline);
            if mode == WaitMode::Event {
                assert_eq!(w.stats().spin_ns, 0);
            } else {
                assert!(w.stats().spin_ns > 0);
            }
        }
    }

    #[test]
    fn the_pacer_reaches_its_times_without_returning_early() {
        for mode in WaitMode::ALL {
            let mut p = Pacer::new(WaitPolicy::new(mode), Duration::from_millis(1));
            let t0 = monotonic_ns();
            for k in 1..=20u64 {
                let at = t0 + k * 1_000_000;
                assert!(p.sleep_until(at).expect("sleeps"));
                assert!(monotonic_ns() >= at, "{mode}: returned before its time");
            }
            assert_eq!(p.stats().items, 20);
        }
    }

    #[test]
    fn bounds_leave_room_in_the_period() {
        let (lead, jitter) = bounds(1_000_000, Duration::from_millis(2));
        assert_eq!((lead, jitter), (450_000, 250_000));
        let (lead, jitter) = bounds(100_000, Duration::from_millis(2));
        assert_eq!((lead, jitter), (45_000, 25_000));
        let (lead, _) = bounds(1_000_000, Duration::from_micros(100));
        assert_eq!(lead, 100_000);
    }
}

/// The waiting algorithm on a simulated clock: a source with scheduled arrivals, and
/// wake-ups that come late by a drawn amount, as on a slow host.
#[cfg(test)]
mod simulated {
    use std::cell::RefCell;
    use std::rc::Rc;

    use super::*;

    const US: u64 = 1_000;
    const MS: u64 = 1_000_000;

    struct World {
        now: u64,
        arrivals: Vec<u64>,
        next: usize,
        rng: u64,
        /// Every wake-up is late by `min + U(0, spread)`, ns; one in `outlier_every` by 1 ms.
        late_min: u64,
        late_spread: u64,
        outlier_every: u64,
        wakes: u64,
    }

    impl World {
        fn lateness(&mut self) -> u64 {
            self.rng = self
                .rng
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            self.wakes += 1;
            if self.outlier_every > 0 && self.wakes.is_multiple_of(self.outlier_every) {
                return MS;
            }
            self.late_min + (self.rng >> 33) % self.late_spread.max(1)
        }
    }

    #[derive(Clone)]
    struct SimClock(Rc<RefCell<World>>);

    impl WaitClock for SimClock {
        fn now_ns(&self) -> u64 {
            self.0.borrow().now
        }
        fn block(&mut self, fds: &mut [libc::pollfd], deadline_ns: Option<u64>) -> Result<Woke, WaitError> {
            let mut w = self.0.borrow_mut();
            let arrival = (!fds.is_empty()).then(|| w.arrivals.get(w.next).copied()).flatten();
            let late = w.lateness();
            let (at, woke) = match (arrival, deadline_ns) {
                (Some(a), Some(d)) if a < d => (a.max(w.now), Woke::Readable),
                (Some(a), None) => (a.max(w.now), Woke::Readable),
                (_, Some(d)) => (d.max(w.now), Woke::TimedOut),
                (None, None) => return Err(WaitError::Empty),
            };
            w.now = at + late;
            Ok(woke)
        }
        fn shutdown_requested(&self) -> bool {
            false
        }
    }

    struct SimSource {
        world: Rc<RefCell<World>>,
        fds: [libc::pollfd; 1],
    }

    impl WaitSource for SimSource {
        type Item = usize;
        type Error = WaitError;
        fn take(&mut self) -> Result<Option<usize>, WaitError> {
            let mut w = self.world.borrow_mut();
            w.now += 200; // a poll costs 0.2 us
            match w.arrivals.get(w.next) {
                Some(&a) if a <= w.now => {
                    w.next += 1;
                    Ok(Some(w.next - 1))
                }
                _ => Ok(None),
            }
        }
        fn fds(&mut self) -> &mut [libc::pollfd] {
            &mut self.fds
        }
        fn clear(&mut self) -> Result<(), WaitError> {
            Ok(())
        }
    }

    /// A world with arrivals at `times`, wake-ups late by 20..150 us.
    fn world(times: Vec<u64>, outlier_every: u64) -> (Rc<RefCell<World>>, SimSource, SimClock) {
        let w = Rc::new(RefCell::new(World {
            now: 0,
            arrivals: times,
            next: 0,
            rng: 7,
            late_min: 20 * US,
            late_spread: 130 * US,
            outlier_every,
            wakes: 0,
        }));
        let src = SimSource {
            world: Rc::clone(&w),
            fds: [sys::pollfd(0)],
        };
        (Rc::clone(&w), src, SimClock(w))
    }

    /// Runs `n` waits; returns (items caught polling after the first `warm` waits,
    /// mean poll time per wait, ns).
    fn run(mode: WaitMode, times: Vec<u64>, n: usize, warm: usize, outlier_every: u64) -> (usize, u64, WaitStats) {
        let (world, mut src, clock) = world(times, outlier_every);
        let mut w = CycleWaiter::with_clock(WaitPolicy::new(mode), Duration::from_millis(1), clock);
        let mut polled = 0;
        let mut spin_at_warm = 0;
        for k in 0..n {
            if k == warm {
                spin_at_warm = w.stats().spin_ns;
            }
            match w.wait(&mut src, Duration::from_millis(100)).expect("waits") {
                Waited::Item(i, a) => {
                    assert_eq!(i, k);
                    if k >= warm && a.caught == Caught::Polling {
                        polled += 1;
                    }
                    w.arrived(a, 1);
                }
                other => panic!("wait {k}: {other:?} at {}", world.borrow().now),
            }
        }
        let s = w.stats();
        let measured = u64::try_from(n - warm).unwrap_or(1).max(1);
        (polled, (s.spin_ns - spin_at_warm) / measured, s)
    }

    fn punctual(n: u64) -> Vec<u64> {
        (1..=n).map(|k| k * MS).collect()
    }

    #[test]
    fn hybrid_polls_for_nearly_every_item_of_a_punctual_stream_on_a_slow_host() {
        let (polled, mean_spin, s) = run(WaitMode::Hybrid, punctual(3000), 3000, 200, 0);
        assert!(polled >= 2800 * 99 / 100, "caught {polled} of 2800 polling: {s:?}");
        // It polls for about its wake-up lateness (<= 150 us here) plus the jitter
        // window, not the whole period.
        assert!(mean_spin < 250 * US, "mean spin {mean_spin} ns");
    }

    #[test]
    fn rare_very_late_wake_ups_cost_only_their_own_cycles() {
        let (polled, _, s) = run(WaitMode::Hybrid, punctual(3000), 3000, 200, 100);
        // One wake-up in 100 is 1 ms late; the others are caught.
        assert!(polled >= 2800 * 97 / 100, "caught {polled} of 2800 polling: {s:?}");
    }

    #[test]
    fn event_mode_never_polls_and_spin_mode_polls_for_everything() {
        let (polled, mean_spin, _) = run(WaitMode::Event, punctual(500), 500, 10, 0);
        assert_eq!((polled, mean_spin), (0, 0));
        let (polled, mean_spin, _) = run(WaitMode::Spin, punctual(500), 500, 10, 0);
        assert_eq!(polled, 490);
        assert!(
            mean_spin > 900 * US,
            "spin mode spins through the period ({mean_spin} ns)"
        );
    }

    #[test]
    fn a_stream_that_jumps_later_is_caught_again() {
        // 1000 punctual items, then the same stream 400 us later (the rig restarted).
        let mut t = punctual(1000);
        t.extend((1001..=3000u64).map(|k| k * MS + 400 * US));
        let (polled, _, s) = run(WaitMode::Hybrid, t, 3000, 1100, 0);
        assert!(
            polled >= 1900 * 99 / 100,
            "caught {polled} of 1900 polling after the jump: {s:?}"
        );
    }

    #[test]
    fn a_silent_source_is_not_polled_for_longer_than_the_bounds() {
        let (world, mut src, clock) = world(punctual(200), 0);
        let mut w = CycleWaiter::with_clock(WaitPolicy::new(WaitMode::Hybrid), Duration::from_millis(1), clock);
        for _ in 0..200 {
            if let Waited::Item(_, a) = w.wait(&mut src, Duration::from_millis(100)).expect("waits") {
                w.arrived(a, 1);
            }
        }
        // The source stops: each wait polls at most lead + jitter, then sleeps until
        // its timeout.
        let before = w.stats();
        for _ in 0..10 {
            assert_eq!(
                w.wait(&mut src, Duration::from_millis(20)).expect("waits"),
                Waited::Timeout
            );
        }
        let after = w.stats();
        let per_wait = (after.spin_ns - before.spin_ns) / 10;
        assert!(per_wait <= 900 * US, "polled {per_wait} ns per silent wait");
        assert!(world.borrow().now > 200 * MS + 10 * 20 * MS - MS);
    }
}
