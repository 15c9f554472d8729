//! When the next arrival of a periodic stream is due, and how early to be ready for it:
//! the pure part of the `hybrid` wait, on plain nanosecond timestamps.

/// A running estimate of a high quantile of a stream of values (ns), in constant time
/// and memory: it steps up by `step * q` on a value above the estimate and down by
/// `step * (1 - q)` on one at or below it, so it settles where a fraction `1 - q` of
/// the values lie above. It rises fast (a burst of late wake-ups raises it within tens
/// of samples) and falls slowly (`1 / (1 - q)` times slower). Over its first
/// [`QuantileTracker::WARM_UP`] values it is their maximum, so it starts near the
/// machine's real figure rather than at a guess.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuantileTracker {
    seen: u32,
    q: f64,
    step_ns: f64,
    value_ns: f64,
    min_ns: f64,
    max_ns: f64,
}

impl QuantileTracker {
    /// Values over which the estimate is their maximum.
    pub const WARM_UP: u32 = 32;

    /// Tracks quantile `q` (0..1), starting at `initial_ns`, moving by `step_ns`, kept
    /// within `min_ns..=max_ns`.
    #[must_use]
    pub fn new(q: f64, initial_ns: u64, step_ns: u64, min_ns: u64, max_ns: u64) -> QuantileTracker {
        let (min_ns, max_ns) = (min_ns as f64, (max_ns.max(min_ns)) as f64);
        QuantileTracker {
            seen: 0,
            q: q.clamp(0.0, 1.0),
            step_ns: step_ns as f64,
            value_ns: (initial_ns as f64).clamp(min_ns, max_ns),
            min_ns,
            max_ns,
        }
    }

    /// Takes one value into account.
    pub fn observe(&mut self, value_ns: u64) {
        let v = value_ns as f64;
        if self.seen < Self::WARM_UP {
            self.value_ns = if self.seen == 0 { v } else { self.value_ns.max(v) };
            self.seen += 1;
        } else if v > self.value_ns {
            self.value_ns += self.step_ns * self.q;
        } else {
            self.value_ns -= self.step_ns * (1.0 - self.q);
        }
        self.value_ns = self.value_ns.clamp(self.min_ns, self.max_ns);
    }

    /// The estimate, ns.
    #[must_use]
    pub fn value_ns(&self) -> u64 {
        self.value_ns as u64
    }

    /// Changes the bounds (the period changed), keeping the estimate within them.
    pub fn set_bounds(&mut self, min_ns: u64, max_ns: u64) {
        self.min_ns = min_ns as f64;
        self.max_ns = max_ns.max(min_ns) as f64;
        self.value_ns = self.value_ns.clamp(self.min_ns, self.max_ns);
    }
}

/// Predicts the arrival times of a periodic stream from the arrivals seen.
///
/// Arrivals are modelled as `grid + k * period + lateness`, lateness >= 0 (whatever
/// delays a frame or a sample only ever delays it), so the grid follows the *earliest*
/// arrivals: an arrival before the grid moves it there at once; a late one moves it
/// later by 1/16 of the lateness, which follows a slow drift of the source's clock
/// against this host's without chasing jitter. Only *exact* arrivals (caught while
/// polling, so their time is known to within a poll) move the grid later; an arrival
/// found after sleeping is only known to lie before the time it was found.
///
/// If the stream shifts later by more than the waiter spins past its due time, every
/// arrival is found after the fallback sleep; after [`Cadence::REANCHOR_AFTER`] such
/// arrivals in a row the grid is re-anchored on the latest.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cadence {
    period_ns: u64,
    /// The grid time of the latest arrival.
    last_slot_ns: Option<u64>,
    /// Inexact, late arrivals in a row.
    late_streak: u32,
}

impl Cadence {
    /// Late arrivals found only after sleeping, in a row, after which the grid is
    /// re-anchored.
    pub const REANCHOR_AFTER: u32 = 8;

    /// A cadence of `period_ns` (at least 1) with no arrival yet.
    #[must_use]
    pub fn new(period_ns: u64) -> Cadence {
        Cadence {
            period_ns: period_ns.max(1),
            last_slot_ns: None,
            late_streak: 0,
        }
    }

    /// The period, ns.
    #[must_use]
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Sets the period (taken from the source's own clock: rig time over seq).
    pub fn set_period(&mut self, period_ns: u64) {
        self.period_ns = period_ns.max(1);
    }

    /// Forgets the arrivals (the source restarted): the next one anchors the grid.
    pub fn reset(&mut self) {
        self.last_slot_ns = None;
        self.late_streak = 0;
    }

    /// The first grid time after the latest arrival that is not before `not_before_ns`;
    /// `None` before the first arrival.
    #[must_use]
    pub fn next_due(&self, not_before_ns: u64) -> Option<u64> {
        let last = self.last_slot_ns?;
        let first = last.saturating_add(self.period_ns);
        if first >= not_before_ns {
            return Some(first);
        }
        let behind = not_before_ns - first;
        Some(first.saturating_add(behind.div_ceil(self.period_ns).saturating_mul(self.period_ns)))
    }

    /// An arrival at `at_ns`; `exact` if it was caught while polling. The slot is the
    /// grid time nearest to it, which is ambiguous for an arrival more than half a
    /// period late: prefer [`Cadence::observe_slot`] when the source numbers its items.
    /// Returns the lateness against the grid, ns (0 if it was early and moved the grid).
    pub fn observe(&mut self, at_ns: u64, exact: bool) -> u64 {
        let Some(last) = self.last_slot_ns else {
            self.last_slot_ns = Some(at_ns);
            return 0;
        };
        let p = self.period_ns;
        let k = at_ns.saturating_sub(last).saturating_add(p / 2) / p;
        self.observe_slot(at_ns, exact, k)
    }

    /// An arrival at `at_ns` that is `slots` periods after the latest one (from the
    /// source's sequence numbers: 1 for the next item, 0 for a repeat); `exact` if it was
    /// caught while polling. Returns its lateness against the grid, ns (0 if it was early
    /// and moved the grid).
    pub fn observe_slot(&mut self, at_ns: u64, exact: bool, slots: u64) -> u64 {
        let Some(last) = self.last_slot_ns else {
            self.last_slot_ns = Some(at_ns);
            return 0;
        };
        if slots == 0 {
            // The same slot again (a repeat, or the second of a burst): nothing new about
            // the grid, unless it shows the grid is late.
            if at_ns < last {
                self.last_slot_ns = Some(at_ns);
            }
            return 0;
        }
        let slot = last.saturating_add(slots.saturating_mul(self.period_ns));
        if at_ns <= slot {
            self.last_slot_ns = Some(at_ns);
            self.late_streak = 0;
            return 0;
        }
        let late = at_ns - slot;
        if exact {
            self.last_slot_ns = Some(slot + late / 16);
            self.late_streak = 0;
        } else {
            self.last_slot_ns = Some(slot);
            self.late_streak += 1;
            if self.late_streak >= Self::REANCHOR_AFTER {
                self.last_slot_ns = Some(at_ns);
                self.late_streak = 0;
            }
        }
        late
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const US: u64 = 1_000;

    #[test]
    fn the_grid_follows_the_earliest_arrivals() {
        let mut c = Cadence::new(MS);
        assert_eq!(c.next_due(0), None);
        c.observe(10 * MS + 50 * US, true);
        // Jittery arrivals, never earlier than 10 ms + k ms + 20 us.
        let jitter = [30, 20, 80, 20, 45, 20, 150, 20, 25, 20];
        for (k, j) in jitter.iter().cycle().take(200).enumerate() {
            let t = 11 * MS + k as u64 * MS + j * US;
            c.observe(t, true);
        }
        let due = c.next_due(0).expect("anchored");
        let last_k = 199;
        let grid = 11 * MS + (last_k + 1) * MS + 20 * US;
        assert!(due >= grid && due < grid + 15 * US, "due {due} vs grid {grid}");
    }

    #[test]
    fn an_early_arrival_moves_the_grid_at_once_and_a_late_one_only_a_little() {
        let mut c = Cadence::new(MS);
        c.observe(MS, true);
        c.observe(2 * MS - 30 * US, true);
        assert_eq!(c.next_due(0), Some(3 * MS - 30 * US));
        let late = c.observe(3 * MS + 130 * US, true);
        assert_eq!(late, 160 * US);
        assert_eq!(c.next_due(0), Some(4 * MS - 30 * US + 10 * US));
        // Not exact: no information about lateness, the grid stays.
        c.observe(4 * MS + 400 * US, false);
        assert_eq!(c.next_due(0), Some(5 * MS - 20 * US));
    }

    #[test]
    fn missed_slots_and_bursts() {
        let mut c = Cadence::new(MS);
        c.observe(MS, true);
        // Three frames lost: the next arrival is on the grid four periods later.
        assert_eq!(c.observe(5 * MS, true), 0);
        assert_eq!(c.next_due(0), Some(6 * MS));
        // A burst: the second frame of a back-to-back pair is the same slot.
        assert_eq!(c.observe(5 * MS + 3 * US, true), 0);
        assert_eq!(c.next_due(0), Some(6 * MS));
        // Numbered items: an arrival 700 us after its slot is late, not early for the next.
        assert_eq!(c.observe_slot(6 * MS + 700 * US, false, 1), 700 * US);
        assert_eq!(c.next_due(0), Some(7 * MS));
        // Asked after a long silence, the next due time is on the grid, not in the past.
        assert_eq!(c.next_due(9 * MS + 1), Some(10 * MS));
        assert_eq!(c.next_due(10 * MS), Some(10 * MS));
    }

    #[test]
    fn a_stream_that_shifted_later_is_re_anchored() {
        let mut c = Cadence::new(MS);
        c.observe(MS, true);
        for k in 2..(2 + u64::from(Cadence::REANCHOR_AFTER)) {
            c.observe(k * MS + 400 * US, false);
        }
        let k = 2 + u64::from(Cadence::REANCHOR_AFTER);
        assert_eq!(c.next_due(0), Some(k * MS + 400 * US));
    }

    #[test]
    fn a_slow_source_clock_is_followed() {
        // The source's period is 1 ms + 50 ppm on this host's clock.
        let p = MS + 50;
        let mut c = Cadence::new(MS);
        let mut worst = 0;
        for k in 0..20_000u64 {
            let late = c.observe(MS + k * p, true);
            if k > 1000 {
                worst = worst.max(late);
            }
        }
        assert!(worst < 2 * US, "tracking error {worst} ns");
    }

    #[test]
    fn the_quantile_tracker_settles_near_its_quantile() {
        let mut q = QuantileTracker::new(0.99, 50 * US, US, US, 400 * US);
        // Values 0..=99 us, uniformly: the 99th percentile is about 99 us.
        for round in 0..2000u64 {
            for v in 0..100u64 {
                q.observe(((v * 37 + round) % 100) * US);
            }
        }
        let v = q.value_ns();
        assert!((95 * US..=101 * US).contains(&v), "p99 estimate {v}");
        // Bounded.
        for _ in 0..10_000 {
            q.observe(10 * MS);
        }
        assert_eq!(q.value_ns(), 400 * US);
        q.set_bounds(US, 40 * US);
        assert_eq!(q.value_ns(), 40 * US);
    }
}
