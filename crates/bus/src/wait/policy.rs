//! How a loop process waits: the three wait modes and their bounds.

use core::fmt;
use core::str::FromStr;
use core::time::Duration;

use serde::{Deserialize, Serialize};

/// Environment variable with a process's wait mode (`event`, `spin` or `hybrid`); set by
/// the launcher from the process's `wait` key in the launch file.
pub const WAIT_ENV: &str = "VSJ_WAIT";

/// Environment variable with the longest single spin, us; set by the launcher from
/// `spin_limit_us`.
pub const SPIN_LIMIT_ENV: &str = "VSJ_SPIN_LIMIT_US";

/// How a process waits for what it expects every cycle (a sensor frame, a sample, a
/// command, the next frame time).
///
/// | mode | waits by | wake-up cost on the loop's path | CPU |
/// |---|---|---|---|
/// | `event` | sleeping until notified (`ppoll`) | one per hop: the host's wake-up latency (9-150 us seen on 2-core VMs) | lowest |
/// | `spin` | polling, without sleeping, for up to the spin limit | none while data comes faster than the limit | a whole core per process |
/// | `hybrid` | sleeping until shortly before the next arrival is due, then polling | none when the prediction holds | the lead (a wake-up's lateness) plus the arrival's jitter, per cycle |
///
/// Every spin is bounded ([`WaitPolicy::spin_limit`]; `hybrid` also by the arrival's
/// own jitter), then the wait falls back to sleeping until notified: a stopped source
/// never keeps a core busy. A real-time (SCHED_FIFO) process that spins starves every
/// lower-priority task on its core while it spins, which is why `spin` is for machines
/// with a core to spare per spinning process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaitMode {
    /// Sleep until notified: no CPU while waiting, a wake-up's latency on every hop.
    Event,
    /// Poll without sleeping, up to the spin limit, then sleep until notified.
    Spin,
    /// Sleep until shortly before the next arrival is due, then poll.
    #[default]
    Hybrid,
}

impl WaitMode {
    /// Every mode, in the order benchmarks show them.
    pub const ALL: [WaitMode; 3] = [WaitMode::Event, WaitMode::Spin, WaitMode::Hybrid];

    /// The mode's code in [`WaitReport::mode`](crate::WaitReport::mode) (0 there: no
    /// cycle wait).
    #[must_use]
    pub const fn code(self) -> u8 {
        match self {
            WaitMode::Event => 1,
            WaitMode::Spin => 2,
            WaitMode::Hybrid => 3,
        }
    }

    /// The mode of a [`WaitReport::mode`](crate::WaitReport::mode) code; `None` for 0
    /// (no cycle wait) or a value this build does not know.
    #[must_use]
    pub fn from_code(code: u8) -> Option<WaitMode> {
        WaitMode::ALL.into_iter().find(|m| m.code() == code)
    }

    /// The mode's name in launch files and on the command line.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            WaitMode::Event => "event",
            WaitMode::Spin => "spin",
            WaitMode::Hybrid => "hybrid",
        }
    }
}

impl fmt::Display for WaitMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An unknown wait mode name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown wait mode {0:?} (expected event, spin or hybrid)")]
pub struct ParseWaitModeError(pub String);

impl FromStr for WaitMode {
    type Err = ParseWaitModeError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "event" => Ok(WaitMode::Event),
            "spin" => Ok(WaitMode::Spin),
            "hybrid" => Ok(WaitMode::Hybrid),
            other => Err(ParseWaitModeError(other.to_string())),
        }
    }
}

/// A bad wait setting in the environment.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{var}={value:?}: {why}")]
pub struct WaitConfigError {
    /// The variable.
    pub var: &'static str,
    /// Its value.
    pub value: String,
    /// What is wrong.
    pub why: String,
}

/// A process's wait mode and the bound on its spins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WaitPolicy {
    /// The mode.
    pub mode: WaitMode,
    /// The longest single spin, after which a wait sleeps until notified. In `hybrid`
    /// spins are usually much shorter (the lead plus the arrival's jitter).
    pub spin_limit: Duration,
}

impl WaitPolicy {
    /// Default [`WaitPolicy::spin_limit`]: two periods of the 1 kHz loop, so that `spin`
    /// spins through a whole cycle while frames flow and stops once they do not.
    pub const DEFAULT_SPIN_LIMIT: Duration = Duration::from_millis(2);
    /// Largest accepted spin limit.
    pub const MAX_SPIN_LIMIT: Duration = Duration::from_millis(100);

    /// `mode` with the default spin limit.
    #[must_use]
    pub fn new(mode: WaitMode) -> WaitPolicy {
        WaitPolicy {
            mode,
            spin_limit: Self::DEFAULT_SPIN_LIMIT,
        }
    }

    /// The policy in the environment ([`WAIT_ENV`], [`SPIN_LIMIT_ENV`]); `hybrid` and
    /// the default limit where unset.
    ///
    /// # Errors
    /// [`WaitConfigError`] for an unknown mode or a limit that is not a whole number of
    /// microseconds within 1..=100000.
    pub fn from_env() -> Result<WaitPolicy, WaitConfigError> {
        let mut policy = WaitPolicy::new(WaitMode::default());
        if let Ok(v) = std::env::var(WAIT_ENV) {
            policy.mode = v.parse().map_err(|e: ParseWaitModeError| WaitConfigError {
                var: WAIT_ENV,
                value: v.clone(),
                why: e.to_string(),
            })?;
        }
        if let Ok(v) = std::env::var(SPIN_LIMIT_ENV) {
            policy.spin_limit = parse_spin_limit(&v).map_err(|why| WaitConfigError {
                var: SPIN_LIMIT_ENV,
                value: v.clone(),
                why,
            })?;
        }
        Ok(policy)
    }
}

impl Default for WaitPolicy {
    fn default() -> Self {
        WaitPolicy::new(WaitMode::default())
    }
}

/// Parses a spin limit in us.
fn parse_spin_limit(v: &str) -> Result<Duration, String> {
    let us: u64 = v
        .trim()
        .parse()
        .map_err(|_| "not a whole number of microseconds".to_string())?;
    let d = Duration::from_micros(us);
    if us == 0 || d > WaitPolicy::MAX_SPIN_LIMIT {
        return Err(format!(
            "must be within 1..={} us",
            WaitPolicy::MAX_SPIN_LIMIT.as_micros()
        ));
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_parse_and_print() {
        for m in WaitMode::ALL {
            assert_eq!(m.name().parse::<WaitMode>(), Ok(m));
            assert_eq!(m.to_string(), m.name());
        }
        assert!("busy".parse::<WaitMode>().is_err());
        assert_eq!(WaitMode::default(), WaitMode::Hybrid);
        for m in WaitMode::ALL {
            assert_eq!(WaitMode::from_code(m.code()), Some(m));
        }
        // 0: no cycle wait; unknown codes are no mode either.
        assert_eq!(WaitMode::from_code(0), None);
        assert_eq!(WaitMode::from_code(9), None);
    }

    #[test]
    fn spin_limits_are_bounded() {
        assert_eq!(parse_spin_limit("500"), Ok(Duration::from_micros(500)));
        assert!(parse_spin_limit("0").is_err());
        assert!(parse_spin_limit("100001").is_err());
        assert!(parse_spin_limit("1ms").is_err());
    }
}
