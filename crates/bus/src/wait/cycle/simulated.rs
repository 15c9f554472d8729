//! The waiting algorithm on a simulated clock: a source with scheduled arrivals, and
//! wake-ups that come late by a drawn amount, as on a slow host.

use std::cell::RefCell;
use std::rc::Rc;

use super::*;
use crate::error::WaitError;
use crate::wait::sys;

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

/// A source whose read blocks while the item is in flight: `take` called less than
/// `FLUSH_NS` before an arrival returns it at the arrival (a tty read waits for the
/// kernel to flush the driver's buffer), earlier calls find nothing.
struct BlockingRead(SimSource);

const FLUSH_NS: u64 = 300 * US;

impl WaitSource for BlockingRead {
    type Item = usize;
    type Error = WaitError;
    fn take(&mut self) -> Result<Option<usize>, WaitError> {
        let mut w = self.0.world.borrow_mut();
        w.now += 200;
        match w.arrivals.get(w.next) {
            Some(&a) if a <= w.now.saturating_add(FLUSH_NS) => {
                w.now = w.now.max(a);
                w.next += 1;
                Ok(Some(w.next - 1))
            }
            _ => Ok(None),
        }
    }
    fn fds(&mut self) -> &mut [libc::pollfd] {
        self.0.fds_mut()
    }
    fn clear(&mut self) -> Result<(), WaitError> {
        Ok(())
    }
}

impl SimSource {
    fn fds_mut(&mut self) -> &mut [libc::pollfd] {
        &mut self.fds
    }
}

#[test]
fn an_item_is_never_stamped_before_the_read_that_returned_it() {
    for mode in [WaitMode::Event, WaitMode::Spin, WaitMode::Hybrid] {
        let times = punctual(300);
        let (world, src, clock) = world(times.clone(), 0);
        let mut src = BlockingRead(src);
        let mut w = CycleWaiter::with_clock(WaitPolicy::new(mode), Duration::from_millis(1), clock);
        for (k, &t) in times.iter().enumerate() {
            match w.wait(&mut src, Duration::from_millis(100)).expect("waits") {
                Waited::Item(i, a) => {
                    assert_eq!(i, k, "{mode}");
                    assert!(a.at_ns >= t, "{mode}: item {k} readable at {t}, stamped {}", a.at_ns);
                    w.arrived(a, 1);
                }
                other => panic!("{mode}: wait {k}: {other:?} at {}", world.borrow().now),
            }
        }
    }
}
