//! How the processes are doing: every process's [`Health`] (with its [`WaitReport`]),
//! and vsj-io's [`IoStatus`].

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// vsj-io's counters and link state, published a few times per second on
/// [`Topic::IoStatus`](crate::Topic::IoStatus). Counters are totals since vsj-io started.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::IoStatusV2")]
pub struct IoStatus {
    /// `CLOCK_MONOTONIC` when the status was published, ns.
    pub stamp_ns: u64,
    /// Frames received and decoded correctly.
    pub frames_ok: u64,
    /// Frames dropped for a bad CRC.
    pub crc_errors: u64,
    /// Resynchronisations at a frame delimiter (garbage or truncation skipped).
    pub resyncs: u64,
    /// Frames dropped for other decode errors (unknown version, bad length, body).
    pub decode_errors: u64,
    /// Cycles in which the active controller's command came too late and the hold law
    /// was applied instead.
    pub deadline_misses: u64,
    /// Control cycles run.
    pub cycles: u64,
    /// Id of the controller whose commands are applied (0: none, hold law).
    pub active_controller_id: u64,
    /// Median time from a sensor frame read to its command frame written, ns, over the
    /// last 1-2 s (vsj-stats' histogram percentiles, as `vsj bench loop` reports them).
    pub latency_p50_ns: u64,
    /// 99th percentile of the same, ns.
    pub latency_p99_ns: u64,
    /// Measured sensor frame rate, Hz (recent window).
    pub rate_hz: f64,
    /// 1 while the hold law is applied, else 0.
    pub hold_active: u8,
    /// Serial link state: a [`PortState`](crate::PortState) code (see
    /// [`IoStatus::port_state()`]).
    pub port_state: u8,
    /// vsj-io's safety state: a [`SafetyState`](crate::SafetyState) code (see
    /// [`IoStatus::safety()`]).
    pub safety: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 5],
    /// Frames missing in the rig's sequence (seq jumped by more than one).
    pub seq_gaps: u64,
    /// Sensor frames with RX_ERROR set: the firmware's decoder rejected a command.
    pub rx_errors: u64,
    /// Sensor frames with COMMAND_REJECTED set.
    pub commands_rejected: u64,
    /// Frames not answered because a newer one had arrived in the same read, or because
    /// they waited in the port when it was opened.
    pub stale_frames: u64,
    /// Commands not sent because their frame had become older than one period.
    pub late_answers: u64,
    /// Times the rig restarted under vsj-io (its seq or clock went back).
    pub rig_restarts: u64,
    /// `CLOCK_MONOTONIC` when the last sensor frame was read, ns (0: none yet). Live
    /// values (rate, latencies, flags) are stale once this is old.
    pub last_frame_ns: u64,
    /// The rig's status bits of the last frame, as sent (`vsj_wire::StatusFlags`).
    pub rig_flags: u32,
    /// Zero.
    #[serde(skip)]
    pub reserved2: u32,
    /// The frame rate the rig file states and the gains were checked at, Hz
    /// (`io.frame_rate_hz`).
    pub expected_rate_hz: f64,
}

impl IoStatus {
    /// The port's state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `port_state` holds an unknown value.
    pub fn port_state(&self) -> Result<crate::PortState, crate::UnknownCode> {
        crate::PortState::try_from(self.port_state)
    }

    /// vsj-io's safety state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `safety` holds an unknown value.
    pub fn safety(&self) -> Result<crate::SafetyState, crate::UnknownCode> {
        crate::SafetyState::try_from(self.safety)
    }
}

/// Liveness and state of one process, published periodically by every process on
/// [`Topic::Health`](crate::Topic::Health).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
#[type_name("vsj::HealthV2")]
pub struct Health {
    /// Process name, UTF-8, NUL-padded; use [`Health::name_str`] / [`Health::set_name`].
    pub name: [u8; 32],
    /// Operating-system process id.
    pub pid: u32,
    /// A [`HealthState`](crate::HealthState) code (see [`Health::state()`]).
    pub state: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 3],
    /// Work cycles done since start (control cycles, frames, redraws).
    pub cycles: u64,
    /// `CLOCK_MONOTONIC` when published, ns.
    pub stamp_ns: u64,
    /// The controller id if this process is a controller, else 0.
    pub controller_id: u64,
    /// How the process waits for its cycle (its main wait), if it has one.
    pub wait: WaitReport,
}

/// A process's main wait as [`Health`] reports it: its mode, and counters since start
/// (a [`WaitStats`](crate::WaitStats) with the current lead and jitter window).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend, Serialize, Deserialize)]
#[repr(C)]
pub struct WaitReport {
    /// [`WaitReport::NONE`] (no cycle wait), or a [`WaitMode`](crate::WaitMode) code
    /// (see [`WaitReport::mode()`]).
    pub mode: u8,
    /// Zero.
    #[serde(skip)]
    pub reserved: [u8; 7],
    /// Items waited for (frames, samples, frame times).
    pub items: u64,
    /// Of those, caught by polling: no wake-up on the loop's path.
    pub caught_polling: u64,
    /// Waits that polled to their bound without an item, then slept.
    pub fallbacks: u64,
    /// Time spent polling, ns.
    pub spin_ns: u64,
    /// Timed sleeps, and the sum of their lateness, ns.
    pub timed_sleeps: u64,
    /// Sum of the timed sleeps' lateness, ns.
    pub lateness_ns: u64,
    /// How far before an arrival `hybrid` starts polling now, ns.
    pub lead_ns: u32,
    /// How long after the due time `hybrid` polls now, ns.
    pub jitter_ns: u32,
}

impl WaitReport {
    /// `mode`: the process has no cycle wait.
    pub const NONE: u8 = 0;

    /// The mode, if the process has a cycle wait (and the code is known).
    #[must_use]
    pub fn mode(&self) -> Option<crate::WaitMode> {
        crate::WaitMode::from_code(self.mode)
    }
}

impl Health {
    /// A health sample for `name` (truncated to 32 bytes at a character boundary)
    /// with the calling process's pid and the current time.
    #[must_use]
    pub fn new(name: &str, state: crate::HealthState) -> Self {
        let mut health = Self {
            pid: std::process::id(),
            state: state.code(),
            stamp_ns: crate::monotonic_ns(),
            ..Self::default()
        };
        health.set_name(name);
        health
    }

    /// Stores `name`, truncated to at most 32 bytes at a character boundary.
    pub fn set_name(&mut self, name: &str) {
        let mut end = name.len().min(self.name.len());
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        self.name = [0; 32];
        self.name[..end].copy_from_slice(&name.as_bytes()[..end]);
    }

    /// The name up to the first NUL; if the bytes are not valid UTF-8 (a foreign
    /// writer), the valid prefix.
    #[must_use]
    pub fn name_str(&self) -> &str {
        let len = self.name.iter().position(|&b| b == 0).unwrap_or(self.name.len());
        let bytes = &self.name[..len];
        match std::str::from_utf8(bytes) {
            Ok(s) => s,
            Err(e) => std::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
        }
    }

    /// The state, typed.
    ///
    /// # Errors
    /// [`UnknownCode`](crate::UnknownCode) if `state` holds an unknown value.
    pub fn state(&self) -> Result<crate::HealthState, crate::UnknownCode> {
        crate::HealthState::try_from(self.state)
    }
}

// Layout guards: if one of these fails, a field was added, removed or resized.
// Bump the version in that type's `type_name` and update the size here.
const _: () = {
    use core::mem::size_of;
    assert!(size_of::<IoStatus>() == 168);
    assert!(size_of::<Health>() == 128);
    assert!(size_of::<WaitReport>() == 64);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_name_round_trips_and_truncates_at_char_boundary() {
        let h = Health::new("vsj-pid", crate::HealthState::Standby);
        assert_eq!(h.name_str(), "vsj-pid");
        assert_eq!(h.pid, std::process::id());

        let mut h = Health::default();
        // 31 ASCII bytes then a 2-byte character: must not be split.
        let long = format!("{}é", "a".repeat(31));
        h.set_name(&long);
        assert_eq!(h.name_str(), "a".repeat(31));

        h.set_name(&"b".repeat(40));
        assert_eq!(h.name_str().len(), 32);
    }

    #[test]
    fn health_name_with_invalid_utf8_gives_valid_prefix() {
        let mut h = Health::default();
        h.name[..4].copy_from_slice(&[b'o', b'k', 0xff, b'x']);
        assert_eq!(h.name_str(), "ok");
    }
}
