//! The clocks of a recording: MCAP times are nanoseconds since the Unix epoch; vsj
//! stamps samples with `CLOCK_MONOTONIC`. A recording maps one to the other with the
//! offset measured once at its start, so its times never jump with the wall clock.

use vsj_bus::AnySample;

/// The offset between `CLOCK_REALTIME` and `CLOCK_MONOTONIC`, measured once.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Clocks {
    offset_ns: i128,
}

impl Clocks {
    /// Measures the offset now.
    #[must_use]
    pub fn now() -> Clocks {
        let mono = i128::from(vsj_bus::monotonic_ns());
        let real = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i128);
        Clocks { offset_ns: real - mono }
    }

    /// A clock pair with a given offset (`realtime - monotonic`, ns).
    #[must_use]
    pub fn with_offset(offset_ns: i128) -> Clocks {
        Clocks { offset_ns }
    }

    /// `realtime - monotonic`, ns.
    #[must_use]
    pub fn offset_ns(&self) -> i128 {
        self.offset_ns
    }

    /// The epoch time, ns, of a `CLOCK_MONOTONIC` stamp (0 if before the epoch).
    #[must_use]
    pub fn realtime_of(&self, monotonic_ns: u64) -> u64 {
        u64::try_from(i128::from(monotonic_ns) + self.offset_ns).unwrap_or(0)
    }

    /// The `CLOCK_MONOTONIC` stamp, ns, of an epoch time (0 if before boot).
    #[must_use]
    pub fn monotonic_of(&self, realtime_ns: u64) -> u64 {
        u64::try_from(i128::from(realtime_ns) - self.offset_ns).unwrap_or(0)
    }
}

/// How far, ns, a sample's own stamp may be from when it was received and still be
/// taken as its time: any publisher can send anything, and a stamp of 0 or from another
/// boot says nothing.
pub const PLAUSIBLE_STAMP_NS: u64 = 60_000_000_000;

/// The sample's own `CLOCK_MONOTONIC` stamp, if it has one that is within
/// [`PLAUSIBLE_STAMP_NS`] of `received_ns`.
#[must_use]
pub fn sample_stamp_ns(sample: &AnySample, received_ns: u64) -> Option<u64> {
    let stamp = match sample {
        AnySample::Sensors(s) => s.host_rx_ns,
        AnySample::Torque(s) => s.sent_ns,
        AnySample::Reference(s) => s.stamp_ns,
        AnySample::Setpoint(s) => s.stamp_ns,
        AnySample::SetpointStatus(s) => s.stamp_ns,
        AnySample::Stiffness(s) => s.stamp_ns,
        AnySample::IoStatus(s) => s.stamp_ns,
        AnySample::SimTruth(s) => s.sent_ns,
        AnySample::Health(s) => s.stamp_ns,
        AnySample::ExternalTorque(s) => s.stamp_ns,
        AnySample::Processes(s) => s.stamp_ns,
        AnySample::CycleTiming(s) => s.rx_ns,
        AnySample::SwapRequest(s) => s.stamp_ns,
        AnySample::SwapStatus(s) => s.stamp_ns,
        AnySample::SimFault(_) => 0,
    };
    (stamp != 0 && stamp.abs_diff(received_ns) <= PLAUSIBLE_STAMP_NS).then_some(stamp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn realtime_and_monotonic_map_both_ways() {
        let c = Clocks::with_offset(1_700_000_000_000_000_000);
        assert_eq!(c.monotonic_of(c.realtime_of(123_456)), 123_456);
        assert_eq!(Clocks::with_offset(-10).realtime_of(5), 0);
    }

    #[test]
    fn implausible_stamps_are_not_taken() {
        let mut s = vsj_bus::SensorSample::default();
        let now = 100_000_000_000;
        assert_eq!(sample_stamp_ns(&AnySample::Sensors(s), now), None);
        s.host_rx_ns = now - 1_000;
        assert_eq!(sample_stamp_ns(&AnySample::Sensors(s), now), Some(now - 1_000));
        s.host_rx_ns = u64::MAX;
        assert_eq!(sample_stamp_ns(&AnySample::Sensors(s), now), None);
    }
}
