//! Restart decisions: exponential back-off and the restart budget per time window.
//! Pure: time comes in as arguments.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

pub use vsj_rt::backoff::Backoff;

/// What to do after a process exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartDecision {
    /// Start it again after `delay`; this is restart number `attempt` (1-based) of the
    /// current window.
    Restart {
        /// 1 for the first restart within the window.
        attempt: u32,
        /// Back-off before the restart.
        delay: Duration,
    },
    /// It exhausted `max_restarts` within the window: give up on it.
    GiveUp {
        /// Restarts already made within the window.
        restarts_in_window: u32,
    },
}

/// Counts restarts within a sliding window: at most `max_restarts` within `window`;
/// the back-off grows with the number of restarts in the window, so a process that ran
/// quietly for a whole window starts again from the initial delay.
#[derive(Debug, Clone)]
pub struct RestartBudget {
    window: Duration,
    max_restarts: u32,
    backoff: Backoff,
    recent: VecDeque<Instant>,
}

impl RestartBudget {
    /// A budget of `max_restarts` restarts per `window`, with `backoff` between them.
    #[must_use]
    pub fn new(max_restarts: u32, window: Duration, backoff: Backoff) -> Self {
        Self {
            window,
            max_restarts,
            backoff,
            recent: VecDeque::new(),
        }
    }

    /// Restarts within the window ending at `now`.
    #[must_use]
    pub fn in_window(&mut self, now: Instant) -> u32 {
        self.forget_before(now);
        u32::try_from(self.recent.len()).unwrap_or(u32::MAX)
    }

    /// Decides about an exit at `now` of a process whose policy restarts it, and
    /// records the restart if it is one.
    pub fn on_exit(&mut self, now: Instant) -> RestartDecision {
        let made = self.in_window(now);
        if made >= self.max_restarts {
            return RestartDecision::GiveUp {
                restarts_in_window: made,
            };
        }
        self.recent.push_back(now);
        RestartDecision::Restart {
            attempt: made + 1,
            delay: self.backoff.delay(made),
        }
    }

    fn forget_before(&mut self, now: Instant) {
        while let Some(&t) = self.recent.front() {
            if now.saturating_duration_since(t) >= self.window {
                self.recent.pop_front();
            } else {
                break;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn backoff_doubles_and_caps() {
        let b = Backoff::from_ms([100, 1000]);
        let delays: Vec<u128> = (0..6).map(|n| b.delay(n).as_millis()).collect();
        assert_eq!(delays, [100, 200, 400, 800, 1000, 1000]);
        // No overflow for absurd attempt counts.
        assert_eq!(b.delay(u32::MAX), Duration::from_millis(1000));
        assert!(Backoff::from_ms([u64::MAX / 2, u64::MAX]).delay(40) >= Duration::from_millis(u64::MAX / 2));
    }

    #[test]
    fn backoff_with_equal_initial_and_max_is_constant() {
        let b = Backoff::from_ms([250, 250]);
        assert!((0..10).all(|n| b.delay(n) == 250 * MS));
    }

    #[test]
    fn budget_gives_up_after_max_restarts_within_window() {
        let t0 = Instant::now();
        let mut budget = RestartBudget::new(3, Duration::from_secs(10), Backoff::from_ms([100, 1000]));
        let decisions: Vec<RestartDecision> = (0..4).map(|i| budget.on_exit(t0 + i * 1000 * MS)).collect();
        assert_eq!(
            decisions,
            [
                RestartDecision::Restart {
                    attempt: 1,
                    delay: 100 * MS
                },
                RestartDecision::Restart {
                    attempt: 2,
                    delay: 200 * MS
                },
                RestartDecision::Restart {
                    attempt: 3,
                    delay: 400 * MS
                },
                RestartDecision::GiveUp { restarts_in_window: 3 },
            ]
        );
    }

    #[test]
    fn restarts_older_than_the_window_are_forgotten_and_backoff_resets() {
        let t0 = Instant::now();
        let window = Duration::from_secs(10);
        let mut budget = RestartBudget::new(2, window, Backoff::from_ms([100, 1000]));
        assert!(matches!(
            budget.on_exit(t0),
            RestartDecision::Restart { attempt: 1, .. }
        ));
        assert!(matches!(
            budget.on_exit(t0 + 5000 * MS),
            RestartDecision::Restart { attempt: 2, .. }
        ));
        // Third exit inside the window: budget spent.
        assert!(matches!(budget.on_exit(t0 + 9000 * MS), RestartDecision::GiveUp { .. }));
        // At t0 + 10 s the first restart leaves the window: one slot free again.
        assert_eq!(budget.in_window(t0 + window), 1);
        assert_eq!(
            budget.on_exit(t0 + window),
            RestartDecision::Restart {
                attempt: 2,
                delay: 200 * MS
            }
        );
        // After a quiet window everything is forgotten: initial delay again.
        let later = t0 + 3 * window;
        assert_eq!(budget.in_window(later), 0);
        assert_eq!(
            budget.on_exit(later),
            RestartDecision::Restart {
                attempt: 1,
                delay: 100 * MS
            }
        );
    }

    #[test]
    fn zero_max_restarts_never_restarts() {
        let mut budget = RestartBudget::new(0, Duration::from_secs(1), Backoff::from_ms([1, 1]));
        assert_eq!(
            budget.on_exit(Instant::now()),
            RestartDecision::GiveUp { restarts_in_window: 0 }
        );
    }
}
