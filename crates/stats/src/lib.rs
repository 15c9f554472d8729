//! Latency histograms, and the one definition of a percentile that every vsj tool
//! reports (`vsj bench loop`, `vsj bench ipc`, `vsj check`, vsj-io's status shown by
//! `vsj status` and the dashboard).
//!
//! A [`Histogram`] records durations in nanoseconds into an HdrHistogram with three
//! significant digits (a value is reported within 0.1 %), from 1 ns to one minute, in
//! fixed memory allocated once: recording never allocates and costs the same however
//! long the run, so it can sit on a real-time path.
//!
//! **The percentile** `p` of a set of samples is the smallest recorded value such that
//! at least a fraction `p` of the samples are at or below it (the nearest-rank
//! definition), as HdrHistogram's `value_at_quantile` gives it: to the histogram's
//! precision, rounded up (the top of the value's bucket, never above the largest
//! sample), so it is a bound, never flattering. `max` is the largest sample, exactly.
//!
//! ```
//! use vsj_stats::Histogram;
//!
//! let mut h = Histogram::new();
//! for us in 1..=1000u64 {
//!     h.record_ns(us * 1_000);
//! }
//! let p = h.percentiles().expect("samples");
//! assert_eq!(p.count, 1000);
//! assert!((p.p99_us - 990.0).abs() < 1.0); // within 0.1 %
//! assert_eq!(p.max_us, 1000.0);
//! ```

#![warn(missing_docs)]

use hdrhistogram::Histogram as Hdr;
use serde::{Deserialize, Serialize};

/// The largest value recorded as itself, ns (one minute); larger ones count as this.
pub const MAX_NS: u64 = 60_000_000_000;

/// Significant decimal digits kept.
const SIGNIFICANT_DIGITS: u8 = 3;

/// A histogram of durations, ns.
#[derive(Debug, Clone)]
pub struct Histogram {
    hdr: Hdr<u64>,
    max_ns: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram::new()
    }
}

impl Histogram {
    /// An empty histogram covering 1 ns to [`MAX_NS`].
    #[must_use]
    pub fn new() -> Histogram {
        // Bounds and precision are constants within hdrhistogram's limits, so this
        // cannot fail; fall back to an auto-resizing one rather than panic.
        let hdr = Hdr::new_with_bounds(1, MAX_NS, SIGNIFICANT_DIGITS)
            .or_else(|_| Hdr::new(SIGNIFICANT_DIGITS))
            .unwrap_or_else(|_| unreachable_hdr());
        Histogram { hdr, max_ns: 0 }
    }

    /// Records one duration, ns (0 counts as 1 ns, beyond [`MAX_NS`] as `MAX_NS`).
    pub fn record_ns(&mut self, ns: u64) {
        let v = ns.clamp(1, MAX_NS);
        self.hdr.saturating_record(v);
        self.max_ns = self.max_ns.max(ns);
    }

    /// Adds every sample of `other`.
    pub fn add(&mut self, other: &Histogram) {
        // Same bounds on both sides: cannot fail.
        let _ = self.hdr.add(&other.hdr);
        self.max_ns = self.max_ns.max(other.max_ns);
    }

    /// Forgets every sample (keeps the memory).
    pub fn clear(&mut self) {
        self.hdr.reset();
        self.max_ns = 0;
    }

    /// Samples recorded.
    #[must_use]
    pub fn len(&self) -> u64 {
        self.hdr.len()
    }

    /// Whether nothing was recorded.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.hdr.is_empty()
    }

    /// Percentile `q` (0..=1) in ns, by the [crate's definition](crate); 0 if empty.
    #[must_use]
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.hdr.is_empty() {
            return 0;
        }
        if q >= 1.0 {
            return self.max_ns;
        }
        // The histogram's bucket value, not above the true maximum.
        self.hdr.value_at_quantile(q.max(0.0)).min(self.max_ns)
    }

    /// The usual percentiles, or `None` if empty.
    #[must_use]
    pub fn percentiles(&self) -> Option<Percentiles> {
        if self.hdr.is_empty() {
            return None;
        }
        let us = |ns: u64| ns as f64 * 1e-3;
        Some(Percentiles {
            count: self.hdr.len(),
            p50_us: us(self.quantile_ns(0.5)),
            p90_us: us(self.quantile_ns(0.9)),
            p99_us: us(self.quantile_ns(0.99)),
            p99_9_us: us(self.quantile_ns(0.999)),
            max_us: us(self.max_ns),
        })
    }
}

/// Only reached if hdrhistogram rejects both constant configurations.
fn unreachable_hdr() -> Hdr<u64> {
    // `new_with_max` with a small range is always accepted.
    match Hdr::new_with_max(1 << 20, 2) {
        Ok(h) => h,
        Err(_) => std::process::abort(),
    }
}

/// Percentiles of a set of durations, us, by the [crate's definition](crate).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Samples.
    pub count: u64,
    /// Median, us.
    pub p50_us: f64,
    /// 90th percentile, us.
    pub p90_us: f64,
    /// 99th percentile, us.
    pub p99_us: f64,
    /// 99.9th percentile, us.
    pub p99_9_us: f64,
    /// Largest, us.
    pub max_us: f64,
}

impl std::fmt::Display for Percentiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:.1} us   p90 {:.1} us   p99 {:.1} us   p99.9 {:.1} us   max {:.1} us",
            self.p50_us, self.p90_us, self.p99_us, self.p99_9_us, self.max_us
        )
    }
}

/// A histogram over a sliding window: samples go into the current half, and
/// [`Windowed::rotate`] (called every half-window) drops the older half, so the
/// percentiles cover between one and two half-windows of recent samples. Fixed memory,
/// allocated at creation: no operation allocates.
#[derive(Debug, Clone, Default)]
pub struct Windowed {
    current: Histogram,
    previous: Histogram,
    /// Both halves merged, for percentiles.
    merged: Histogram,
}

impl Windowed {
    /// Records one duration, ns.
    pub fn record_ns(&mut self, ns: u64) {
        self.current.record_ns(ns);
    }

    /// Starts a new half-window: the oldest half is dropped.
    pub fn rotate(&mut self) {
        std::mem::swap(&mut self.current, &mut self.previous);
        self.current.clear();
    }

    /// The recent samples (both halves), merged into memory kept for it.
    pub fn recent(&mut self) -> &Histogram {
        self.merged.clear();
        self.merged.add(&self.previous);
        self.merged.add(&self.current);
        &self.merged
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles_to_three_digits() {
        let mut h = Histogram::new();
        assert!(h.percentiles().is_none());
        assert_eq!(h.quantile_ns(0.5), 0);
        for v in 1..=100u64 {
            h.record_ns(v * 1_000);
        }
        // Rounded up to the bucket's top, within 0.1 %.
        let within = |v: u64, exact: u64| v >= exact && v - exact <= exact / 1000;
        assert!(within(h.quantile_ns(0.5), 50_000), "{}", h.quantile_ns(0.5));
        assert!(within(h.quantile_ns(0.99), 99_000), "{}", h.quantile_ns(0.99));
        assert_eq!(h.quantile_ns(1.0), 100_000);
        let p = h.percentiles().expect("samples");
        assert_eq!(p.count, 100);
        assert_eq!(p.max_us, 100.0);
        // Small values are exact.
        let mut h = Histogram::new();
        for v in 1..=100u64 {
            h.record_ns(v);
        }
        assert_eq!(
            (h.quantile_ns(0.5), h.quantile_ns(0.9), h.quantile_ns(0.99)),
            (50, 90, 99)
        );
        // Precision: a value is reported within 0.1 %.
        let mut h = Histogram::new();
        h.record_ns(123_456_789);
        let v = h.quantile_ns(0.5);
        assert!(v.abs_diff(123_456_789) <= 123_457, "{v}");
        assert!(v <= 123_456_789, "never above the largest sample");
        assert_eq!(h.quantile_ns(1.0), 123_456_789);
    }

    #[test]
    fn out_of_range_values_are_clamped_not_lost() {
        let mut h = Histogram::new();
        h.record_ns(0);
        h.record_ns(u64::MAX);
        assert_eq!(h.len(), 2);
        assert_eq!(h.quantile_ns(1.0), u64::MAX);
    }

    #[test]
    fn the_window_forgets_the_older_half() {
        let mut w = Windowed::default();
        for _ in 0..100 {
            w.record_ns(1_000_000);
        }
        w.rotate();
        for _ in 0..100 {
            w.record_ns(1_000);
        }
        assert_eq!(w.recent().quantile_ns(0.99), 1_000_000);
        w.rotate();
        let r = w.recent();
        assert_eq!((r.quantile_ns(0.5), r.quantile_ns(0.99)), (1_000, 1_000)); // exact below 2048 ns
        w.rotate();
        assert!(w.recent().is_empty());
    }
}
