//! The socket's byte layout: the structs' fields in order, little-endian.

use vsj_bus::{SensorSample, TorqueCommand};

/// The largest frame, bytes.
pub(super) const MAX_FRAME: usize = 128;

/// A message with a fixed byte encoding for the socket.
pub(super) trait Frame: Copy {
    /// Bytes on the wire: the struct's size.
    const LEN: usize;
    /// Writes the fields into `out` (exactly `LEN` bytes).
    fn encode(&self, out: &mut [u8]);
    /// Reads the fields from `bytes` (exactly `LEN` bytes).
    fn decode(bytes: &[u8]) -> Self;
}

// The wire frames are exactly the shared-memory payloads.
const _: () = assert!(size_of::<SensorSample>() == SensorSample::LEN);
const _: () = assert!(size_of::<TorqueCommand>() == TorqueCommand::LEN);
const _: () = assert!(SensorSample::LEN <= MAX_FRAME && TorqueCommand::LEN <= MAX_FRAME);

struct Writer<'a> {
    out: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn put(&mut self, bytes: &[u8]) -> &mut Self {
        self.out[self.at..self.at + bytes.len()].copy_from_slice(bytes);
        self.at += bytes.len();
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.put(&v.to_le_bytes())
    }
    fn f64(&mut self, v: f64) -> &mut Self {
        self.put(&v.to_le_bytes())
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.put(&v.to_le_bytes())
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut a = [0; N];
        a.copy_from_slice(&self.bytes[self.at..self.at + N]);
        self.at += N;
        a
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
}

impl Frame for SensorSample {
    const LEN: usize = 120;

    fn encode(&self, out: &mut [u8]) {
        let mut w = Writer { out, at: 0 };
        w.u64(self.seq).u64(self.rig_time_us).u64(self.host_rx_ns);
        w.f64(self.theta_a)
            .f64(self.theta_b)
            .f64(self.omega_a)
            .f64(self.omega_b);
        w.f64(self.force_a)
            .f64(self.force_b)
            .f64(self.theta_j)
            .f64(self.omega_j);
        w.f64(self.torque_a).f64(self.torque_b);
        w.u64(self.controller_id).u32(self.rig_flags).u32(self.io_flags);
        debug_assert_eq!(w.at, Self::LEN);
    }

    fn decode(bytes: &[u8]) -> Self {
        let mut r = Reader { bytes, at: 0 };
        Self {
            seq: r.u64(),
            rig_time_us: r.u64(),
            host_rx_ns: r.u64(),
            theta_a: r.f64(),
            theta_b: r.f64(),
            omega_a: r.f64(),
            omega_b: r.f64(),
            force_a: r.f64(),
            force_b: r.f64(),
            theta_j: r.f64(),
            omega_j: r.f64(),
            torque_a: r.f64(),
            torque_b: r.f64(),
            controller_id: r.u64(),
            rig_flags: r.u32(),
            io_flags: r.u32(),
        }
    }
}

impl Frame for TorqueCommand {
    const LEN: usize = 40;

    fn encode(&self, out: &mut [u8]) {
        let mut w = Writer { out, at: 0 };
        w.u64(self.seq).u64(self.controller_id);
        w.f64(self.torque_a).f64(self.torque_b).u64(self.sent_ns);
        debug_assert_eq!(w.at, Self::LEN);
    }

    fn decode(bytes: &[u8]) -> Self {
        let mut r = Reader { bytes, at: 0 };
        Self {
            seq: r.u64(),
            controller_id: r.u64(),
            torque_a: r.f64(),
            torque_b: r.f64(),
            sent_ns: r.u64(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ipc::parent::ping;

    #[test]
    fn frames_round_trip_every_field() {
        let mut s = ping(7, 123_456_789);
        s.rig_flags = 0xdead_beef;
        s.omega_j = -3.25;
        let mut buf = [0; MAX_FRAME];
        s.encode(&mut buf[..SensorSample::LEN]);
        assert_eq!(SensorSample::decode(&buf[..SensorSample::LEN]), s);
        assert_eq!(buf[..8], 7u64.to_le_bytes());

        let t = TorqueCommand {
            seq: 9,
            controller_id: 3,
            torque_a: 0.25,
            torque_b: -1.5,
            sent_ns: 42,
        };
        t.encode(&mut buf[..TorqueCommand::LEN]);
        assert_eq!(TorqueCommand::decode(&buf[..TorqueCommand::LEN]), t);
        assert_eq!(buf[32..40], 42u64.to_le_bytes());
    }
}
