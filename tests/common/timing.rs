//! Judging the loop's held cycles against the same run's background: held cycles
//! grouped into events, and how many events the machine's own noise explains.

use vsj_bus::CycleTiming;

/// Cycles vsj-io held (a missed deadline, or its hold law).
pub fn held_cycles(timings: &[CycleTiming]) -> Vec<u64> {
    timings
        .iter()
        .filter(|c| c.missed != 0 || c.hold != 0)
        .map(|c| c.seq)
        .collect()
}

/// Held cycles grouped into events: cycles at most [`EVENT_GAP`] apart are one event. A
/// host that takes the CPUs away for 9 ms (this kind of VM does, a few times a minute:
/// `vsj check` measures it) holds 9 cycles in a row; that is one thing that happened to
/// the loop, and the swaps are judged by how many such things happen, not by how long
/// the host kept the CPU.
pub fn hold_events(held: &[u64]) -> Vec<Vec<u64>> {
    let mut events: Vec<Vec<u64>> = Vec::new();
    for &h in held {
        match events.last_mut() {
            Some(e) if e.last().is_some_and(|&l| h <= l + EVENT_GAP) => e.push(h),
            _ => events.push(vec![h]),
        }
    }
    events
}

/// Held cycles this close (in cycles) belong to one event.
pub const EVENT_GAP: u64 = 3;

/// How many hold events the machine's own noise explains in `cycles` cycles, from a
/// swap-free run of `background_cycles` with `background` events: the count that a
/// Poisson process at the background's 95 % upper rate (`n + 3 + 2 sqrt(n)` events,
/// slightly above the exact bound) exceeds with a probability below 0.5 %. A shared
/// machine misses a deadline now and then (here: none in 60 000 cycles when quiet, a few
/// per 10^4 when loaded) whatever the stack does; the swaps must not add to that. What a
/// swap itself could cause, a gap at the hand-over, is checked cycle by cycle
/// ([`events_at_switches`]).
pub fn allowed_events(background: usize, background_cycles: usize, cycles: usize) -> usize {
    let n = background as f64;
    let rate = (n + 3.0 + 2.0 * n.sqrt()) / background_cycles.max(1) as f64;
    poisson_quantile_995(rate * cycles as f64)
}

/// The smallest `k` with P(X > k) < 0.5 % for X ~ Poisson(`lambda`).
pub fn poisson_quantile_995(lambda: f64) -> usize {
    let (mut k, mut term, mut cdf) = (0usize, (-lambda).exp(), (-lambda).exp());
    while 1.0 - cdf >= 0.005 && k < 100_000 {
        k += 1;
        term *= lambda / k as f64;
        cdf += term;
    }
    k
}
