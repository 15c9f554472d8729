//! Raw sensor frames to samples in SI units.

use vsj_bus::SensorSample;
use vsj_model::Calibration;
use vsj_wire::{Header, SensorFrame, StatusFlags};

/// Velocity from successive positions on the rig clock, low-pass filtered.
#[derive(Debug, Clone, Copy, Default)]
struct Differentiator {
    last: Option<(f64, u64)>,
    value: f64,
}

impl Differentiator {
    /// Cut-off of the velocity filter, Hz.
    const CUTOFF_HZ: f64 = 200.0;
    fn update(&mut self, x: f64, t_us: u64) -> f64 {
        if let Some((x0, t0)) = self.last {
            let dt = t_us.saturating_sub(t0) as f64 * 1e-6;
            if dt > 0.0 && dt < 0.1 {
                let a = 1.0 - (-std::f64::consts::TAU * Self::CUTOFF_HZ * dt).exp();
                self.value += a * ((x - x0) / dt - self.value);
            } else {
                self.value = 0.0;
            }
        }
        self.last = Some((x, t_us));
        self.value
    }
    fn reset(&mut self) {
        *self = Differentiator::default();
    }
}

/// Raw sensor frames to [`SensorSample`]s in SI units: calibration, velocities by
/// filtered differentiation on the rig clock, and the 32-bit frame seq extended to 64 bits.
#[derive(Debug, Clone)]
pub struct SampleConverter {
    cal: Calibration,
    vel: [Differentiator; 3],
    /// The last frame's rig seq and the seq published for it.
    last: Option<(u32, u64)>,
    /// The next frame starts a new rig epoch (a restart).
    new_epoch: bool,
}

impl SampleConverter {
    /// A converter with the rig's calibration.
    pub fn new(cal: Calibration) -> SampleConverter {
        SampleConverter {
            cal,
            vel: [Differentiator::default(); 3],
            last: None,
            new_epoch: false,
        }
    }

    /// Forget velocity history (after a reconnect).
    pub fn reset(&mut self) {
        for v in &mut self.vel {
            v.reset();
        }
    }

    fn seq64(&mut self, seq: u32) -> u64 {
        let s64 = match self.last {
            None => u64::from(seq),
            // A restarted rig counts from 0 again: the bus seq goes on from where it was.
            Some((last, last64)) if self.new_epoch || !vsj_wire::seq_at_or_after(seq, last.wrapping_add(1)) => {
                last64 + 1
            }
            Some((last, last64)) => last64 + u64::from(seq.wrapping_sub(last)),
        };
        self.new_epoch = false;
        self.last = Some((seq, s64));
        s64
    }

    /// The rig restarted: its `seq` starts again, the published seq goes on (+1), and the
    /// velocity history is forgotten.
    pub fn new_rig_epoch(&mut self) {
        self.reset();
        self.new_epoch = self.last.is_some();
    }

    /// Convert one frame received at `host_rx_ns`. The applied torques, controller id and
    /// vsj-io's own flags are left for the caller (zero here, but MOTORS_ENABLED and
    /// TORQUE_CLAMPED, which come from the rig's status).
    pub fn convert(&mut self, header: &Header, body: &SensorFrame, host_rx_ns: u64) -> SensorSample {
        let seq = self.seq64(header.seq);
        let cal = &self.cal;
        let t = header.time_us;
        let theta_a = cal.motor_angle(body.encoder_a, false);
        let theta_b = cal.motor_angle(body.encoder_b, true);
        let theta_j = cal.joint_angle(body.joint_raw);
        let mut io_flags = 0;
        if body.status.contains(StatusFlags::MOTOR_A_ENABLED) && body.status.contains(StatusFlags::MOTOR_B_ENABLED) {
            io_flags |= SensorSample::MOTORS_ENABLED;
        }
        if body
            .status
            .intersects(StatusFlags::TORQUE_CLAMPED_A | StatusFlags::TORQUE_CLAMPED_B)
        {
            io_flags |= SensorSample::TORQUE_CLAMPED;
        }
        SensorSample {
            seq,
            rig_time_us: t,
            host_rx_ns,
            theta_a,
            theta_b,
            omega_a: self.vel[0].update(theta_a, t),
            omega_b: self.vel[1].update(theta_b, t),
            force_a: cal.force(body.force_a_raw, false),
            force_b: cal.force(body.force_b_raw, true),
            theta_j,
            omega_j: self.vel[2].update(theta_j, t),
            rig_flags: body.status.bits(),
            io_flags,
            ..SensorSample::default()
        }
    }
}
