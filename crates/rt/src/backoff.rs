//! Exponential back-off for retries (a restart, a reconnect).

use std::time::Duration;

/// Exponential back-off: `initial`, `2 initial`, `4 initial`, ... capped at `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    /// Delay before the first restart.
    pub initial: Duration,
    /// Longest delay.
    pub max: Duration,
}

impl Backoff {
    /// From a launch file's `backoff_ms = [initial, max]`.
    #[must_use]
    pub fn from_ms([initial, max]: [u64; 2]) -> Self {
        Self {
            initial: Duration::from_millis(initial),
            max: Duration::from_millis(max.max(initial)),
        }
    }

    /// The delay before restart number `attempt` (0 for the first restart of a
    /// window).
    #[must_use]
    pub fn delay(&self, attempt: u32) -> Duration {
        let factor = 1u32.checked_shl(attempt.min(31)).unwrap_or(u32::MAX);
        self.initial.saturating_mul(factor).min(self.max)
    }
}

/// A running [`Backoff`]: each [`BackoffSchedule::next_delay`] is the next delay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BackoffSchedule {
    backoff: Backoff,
    attempt: u32,
}

impl Backoff {
    /// The delays from the first on.
    #[must_use]
    pub fn schedule(self) -> BackoffSchedule {
        BackoffSchedule {
            backoff: self,
            attempt: 0,
        }
    }
}

impl BackoffSchedule {
    /// The next delay: `initial`, then doubling up to `max`.
    pub fn next_delay(&mut self) -> Duration {
        let d = self.backoff.delay(self.attempt);
        self.attempt = self.attempt.saturating_add(1);
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delays_double_to_a_cap() {
        let mut b = Backoff::from_ms([50, 1000]).schedule();
        let steps: Vec<u128> = (0..8).map(|_| b.next_delay().as_millis()).collect();
        assert_eq!(steps, vec![50, 100, 200, 400, 800, 1000, 1000, 1000]);
        assert_eq!(Backoff::from_ms([50, 10]).delay(3), Duration::from_millis(50));
    }
}
