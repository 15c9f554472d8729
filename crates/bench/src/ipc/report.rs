//! The results of `vsj bench ipc`: per mode, and iceoryx2 over the socket.

use serde::Serialize;
use vsj_stats::{Histogram, Percentiles};

use super::Mode;

/// One mode's measured round trips.
#[derive(Debug, Clone, Serialize)]
pub struct ModeResult {
    /// Measured round trips.
    pub count: usize,
    /// Round trip: ping sent -> pong received by the parent, us.
    pub rtt_us: Percentiles,
    /// One way: ping sent -> ping received by the peer, us.
    pub one_way_us: Percentiles,
}

/// Percentiles of a histogram that has samples (an empty one gives zeros).
pub(super) fn percentiles_of(h: &Histogram) -> Percentiles {
    h.percentiles().unwrap_or(Percentiles {
        count: 0,
        p50_us: 0.0,
        p90_us: 0.0,
        p99_us: 0.0,
        p99_9_us: 0.0,
        max_us: 0.0,
    })
}

/// The results of every mode.
#[derive(Debug, Clone, Serialize)]
pub struct Modes {
    /// iceoryx2, event-driven.
    pub iox2_event: ModeResult,
    /// iceoryx2, polling.
    pub iox2_poll: ModeResult,
    /// Unix-domain socket, blocking reads.
    pub uds_blocking: ModeResult,
    /// Unix-domain socket, busy non-blocking reads.
    pub uds_poll: ModeResult,
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// iox2's percentile over UDS's.
#[derive(Debug, Clone, Serialize)]
pub struct Ratio {
    /// Round trip p50, iox2 / UDS (rounded to 3 decimals).
    pub rtt_p50: f64,
    /// Round trip p99, iox2 / UDS (rounded to 3 decimals).
    pub rtt_p99: f64,
}

/// iceoryx2 over the socket, event-driven and polling.
#[derive(Debug, Clone, Serialize)]
pub struct Ratios {
    /// iox2-event / uds-blocking.
    pub event: Ratio,
    /// iox2-poll / uds-poll.
    pub poll: Ratio,
}

/// What `vsj bench ipc` reports (its `--json` object).
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Measured round trips per mode.
    pub round_trips: usize,
    /// Round trips per mode before the measured ones.
    pub warmup: usize,
    /// Bytes of a ping (a `SensorSample`).
    pub ping_bytes: usize,
    /// Bytes of a pong (a `TorqueCommand`).
    pub pong_bytes: usize,
    /// Each mode's results.
    pub modes: Modes,
    /// iceoryx2 over the socket.
    pub iox2_over_uds: Ratios,
}

impl Report {
    /// The report from each mode's results; the ratios are computed here.
    #[must_use]
    pub fn new(round_trips: usize, warmup: usize, ping_bytes: usize, pong_bytes: usize, modes: Modes) -> Report {
        let ratio = |iox2: &ModeResult, uds: &ModeResult| Ratio {
            rtt_p50: round3(iox2.rtt_us.p50_us / uds.rtt_us.p50_us),
            rtt_p99: round3(iox2.rtt_us.p99_us / uds.rtt_us.p99_us),
        };
        Report {
            round_trips,
            warmup,
            ping_bytes,
            pong_bytes,
            iox2_over_uds: Ratios {
                event: ratio(&modes.iox2_event, &modes.uds_blocking),
                poll: ratio(&modes.iox2_poll, &modes.uds_poll),
            },
            modes,
        }
    }

    /// The report as the table `vsj bench ipc` prints.
    #[must_use]
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "IPC ping-pong between two processes: SensorSample ({} B) out, TorqueCommand ({} B) back",
            self.ping_bytes, self.pong_bytes
        );
        let _ = writeln!(
            s,
            "{} round trips per mode after {} warm-up\n",
            self.round_trips, self.warmup
        );
        let _ = writeln!(s, "{:22}{:-^45}  {:-^19}", "", " round trip (µs) ", " one-way (µs) ");
        let _ = writeln!(
            s,
            "{:<12} {:>7}  {:>8} {:>8} {:>8} {:>8} {:>9}  {:>9} {:>9}",
            "mode", "count", "p50", "p90", "p99", "p99.9", "max", "p50", "p99"
        );
        let m = &self.modes;
        for (mode, r) in [
            (Mode::Iox2Event, &m.iox2_event),
            (Mode::Iox2Poll, &m.iox2_poll),
            (Mode::UdsBlocking, &m.uds_blocking),
            (Mode::UdsPoll, &m.uds_poll),
        ] {
            let _ = writeln!(
                s,
                "{:<12} {:>7}  {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2}  {:>9.2} {:>9.2}",
                mode.name(),
                r.count,
                r.rtt_us.p50_us,
                r.rtt_us.p90_us,
                r.rtt_us.p99_us,
                r.rtt_us.p99_9_us,
                r.rtt_us.max_us,
                r.one_way_us.p50_us,
                r.one_way_us.p99_us
            );
        }
        let ratios = &self.iox2_over_uds;
        let _ = writeln!(
            s,
            "\niox2/UDS round trip: event-driven p50 {:.2}x p99 {:.2}x; polling p50 {:.2}x p99 {:.2}x",
            ratios.event.rtt_p50, ratios.event.rtt_p99, ratios.poll.rtt_p50, ratios.poll.rtt_p99
        );
        let _ = writeln!(
            s,
            "note: event-driven = the receiver sleeps and is woken each hop (on an idle VM mostly the cost of \
             waking a vCPU); polling = it spins on a core, so a hop costs only the transport, but each waiting \
             process burns a core."
        );
        s
    }
}
