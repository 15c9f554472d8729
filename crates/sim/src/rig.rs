//! The simulated rig: plant, sensors and firmware on one clock, steppable without real time.

use rand::SeedableRng;
use rand::rngs::SmallRng;
use vsj_model::{EndStops, Plant, PlantInput, PlantState, RigParams};
use vsj_wire::{CommandFrame, Header, SensorFrame};

use crate::config::SimConfig;
use crate::firmware::{CommandReceipt, Firmware, FirmwareOptions};
use crate::sensors::Sensors;

/// The simulator's ground truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Rig clock, us.
    pub time_us: u64,
    /// The plant state (angles rad, velocities rad/s).
    pub state: PlantState,
    /// True small-signal joint stiffness `r_j^2 (S_A + S_B)` at this state, N m/rad.
    pub stiffness: f64,
    /// True link damping `b_j` at this state, N m s/rad.
    pub damping: f64,
    /// True string forces, N.
    pub force_a: f64,
    /// True string forces, N.
    pub force_b: f64,
    /// Torques the motors apply, N m.
    pub torque_a: f64,
    /// Torques the motors apply, N m.
    pub torque_b: f64,
    /// External torque on the link, N m.
    pub tau_e: f64,
    /// Whether motor A is enabled.
    pub enabled_a: bool,
    /// Whether motor B is enabled.
    pub enabled_b: bool,
    /// Whether the firmware is armed.
    pub armed: bool,
    /// Whether the watchdog tripped (and the rig has not been re-armed since).
    pub watchdog_tripped: bool,
}

/// The simulated rig. Time advances only through [`Rig::advance_to`].
#[derive(Debug, Clone)]
pub struct Rig {
    plant: Plant,
    state: PlantState,
    firmware: Firmware,
    sensors: Sensors,
    rng: SmallRng,
    /// Integration step, us.
    dt_us: u64,
    /// Physics time, us.
    now_us: u64,
    tau_e: f64,
    torque_nm_per_count: f64,
    end_stop_angle: f64,
    frame_seq: u32,
}

impl Rig {
    /// A rig at power-up: motors disabled, at the configured initial state.
    pub fn new(rig: &RigParams, cfg: &SimConfig) -> Rig {
        let stops = EndStops {
            angle_rad: cfg.end_stops.angle_deg.to_radians(),
            stiffness_nm_per_rad: cfg.end_stops.stiffness_nm_per_rad,
            damping_nms: cfg.end_stops.damping_nms,
        };
        let (theta_a, theta_b) = cfg.initial.motor_angles(rig);
        Rig {
            plant: rig.plant_with_stops(stops),
            state: PlantState {
                theta_a,
                theta_b,
                theta_j: cfg.initial.theta_j_deg.to_radians(),
                ..PlantState::default()
            },
            firmware: Firmware::with_options(FirmwareOptions {
                watchdog_us: u64::from(cfg.firmware.watchdog_ms) * 1000,
                torque_max_nm: rig.motor.torque_max_nm,
                accept_out_of_order: cfg.firmware.accept_out_of_order,
            }),
            sensors: Sensors::new(cfg),
            rng: SmallRng::seed_from_u64(cfg.faults.seed),
            dt_us: (1_000_000 / u64::from(cfg.timing.physics_rate_hz)).max(1),
            now_us: 0,
            tau_e: 0.0,
            torque_nm_per_count: cfg.motor_driver.nm_per_count,
            end_stop_angle: stops.angle_rad,
            frame_seq: 0,
        }
    }

    /// The rig clock (physics time), us.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// The plant being simulated.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// Overwrite the plant state (for tests and experiments).
    pub fn set_state(&mut self, s: PlantState) {
        self.state = s;
    }

    /// Set the external torque on the link, N m (non-finite values are ignored).
    pub fn set_external_torque(&mut self, tau_e: f64) {
        if tau_e.is_finite() {
            self.tau_e = tau_e;
        }
    }

    /// Integrate the plant up to exactly `t_us` (no-op if `t_us` is not ahead): fixed
    /// steps, and a shorter last one to land on `t_us`, running the firmware watchdog
    /// every step. The rig clock is then `t_us`, whatever the step.
    pub fn advance_to(&mut self, t_us: u64) {
        while self.now_us < t_us {
            let step_us = self.dt_us.min(t_us - self.now_us);
            self.firmware.tick(self.now_us);
            let (ta, tb) = self.firmware.applied_torques();
            let u = PlantInput {
                tau_a: ta,
                tau_b: tb,
                tau_e: self.tau_e,
            };
            self.state = self.plant.step_rk4(&self.state, &u, step_us as f64 * 1e-6);
            self.now_us += step_us;
        }
        self.firmware.tick(self.now_us);
    }

    /// Skips `n` frame numbers: the frames of slots the simulator could not sample (it
    /// stalled), so the next frame's seq still counts slots.
    pub fn skip_frames(&mut self, n: u64) {
        self.frame_seq = self.frame_seq.wrapping_add(u32::try_from(n % (1 << 32)).unwrap_or(0));
    }

    /// A command frame arrived now (its bytes fully received); what the firmware did
    /// with it.
    pub fn receive_command(&mut self, header: &Header, cmd: &CommandFrame) -> CommandReceipt {
        let k = self.torque_nm_per_count;
        self.firmware
            .on_command(self.now_us, header.seq, cmd, |c| f64::from(c) * k)
    }

    /// The firmware's decoder rejected a frame.
    pub fn note_rx_error(&mut self) {
        self.firmware.note_rx_error();
    }

    /// Sample every sensor now: the next sensor frame with its header.
    pub fn sample(&mut self) -> (Header, SensorFrame) {
        let seq = self.frame_seq;
        self.frame_seq = self.frame_seq.wrapping_add(1);
        let x = self.state;
        let (pa, pb) = self.plant.joint.lengths(x.theta_j);
        let s = &self.plant.joint.strings;
        let (fa, fb) = (s.force(x.theta_a, pa), s.force(x.theta_b, pb));
        let raw = self
            .sensors
            .read(&mut self.rng, x.theta_a, x.theta_b, fa, fb, x.theta_j);
        let mut status = self.firmware.status_for_frame(seq);
        status.set(vsj_wire::StatusFlags::END_STOP, x.theta_j.abs() >= self.end_stop_angle);
        let body = SensorFrame {
            encoder_a: raw.encoder_a,
            encoder_b: raw.encoder_b,
            force_a_raw: raw.force_a,
            force_b_raw: raw.force_b,
            joint_raw: raw.joint,
            status,
            last_command_seq: self.firmware.last_command_seq(),
        };
        (Header::sensor(seq, self.now_us), body)
    }

    /// Whether the frame about to be sent should be corrupted (fault injection).
    pub fn corrupt_next(&mut self) -> bool {
        self.sensors.corrupt_next(&mut self.rng)
    }

    /// A random byte index below `len` (for fault injection).
    pub fn random_index(&mut self, len: usize) -> usize {
        use rand::RngExt;
        if len == 0 { 0 } else { self.rng.random_range(0..len) }
    }

    /// The ground truth now.
    pub fn truth(&self) -> Truth {
        let x = self.state;
        let j = &self.plant.joint;
        let st = j.state(x.theta_a, x.theta_b, x.theta_j);
        let (ta, tb) = self.firmware.applied_torques();
        let (ea, eb) = self.firmware.enabled();
        Truth {
            time_us: self.now_us,
            state: x,
            stiffness: st.stiffness,
            damping: self.plant.damping_at(&x),
            force_a: st.a.force,
            force_b: st.b.force,
            torque_a: ta,
            torque_b: tb,
            tau_e: self.tau_e,
            enabled_a: ea,
            enabled_b: eb,
            armed: self.firmware.armed(),
            watchdog_tripped: self.firmware.watchdog_tripped(),
        }
    }
}
