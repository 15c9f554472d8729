//! The simulated rig: plant, sensors and firmware on one clock, steppable without real time.
//!
//! Two clocks: the *simulated time* ([`Rig::now_us`]) runs on from the start whatever
//! happens, and is what [`Rig::advance_to`] takes; the *rig clock*
//! ([`Rig::rig_time_us`], the `time_us` of the frames) restarts at 0 when the rig
//! restarts ([`Fault::Restart`]). They are equal until the first restart.

use rand::SeedableRng;
use rand::rngs::SmallRng;
use vsj_model::{EndStops, Plant, PlantInput, PlantState, RigParams};
use vsj_wire::{CommandFrame, Header, SensorFrame};

use crate::config::SimConfig;
use crate::fault::Fault;
use crate::firmware::{CommandReceipt, Firmware, FirmwareOptions};
use crate::sensors::Sensors;

/// The simulator's ground truth at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Truth {
    /// Rig clock (since the rig last powered up), us.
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
    /// Whether the emergency stop is pressed.
    pub estop: bool,
    /// Whether an injected sensor fault is active.
    pub sensor_fault: bool,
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
    /// Simulated time, us (continuous across restarts).
    now_us: u64,
    /// Simulated time of the last power-up, us: the rig clock is `now_us - boot_us`.
    boot_us: u64,
    /// An injected sensor fault lasts until this simulated time, us.
    sensor_fault_until_us: Option<u64>,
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
            boot_us: 0,
            sensor_fault_until_us: None,
            tau_e: 0.0,
            torque_nm_per_count: cfg.motor_driver.nm_per_count,
            end_stop_angle: stops.angle_rad,
            frame_seq: 0,
        }
    }

    /// Simulated time since the simulator started, us: continuous across rig restarts
    /// (the rig clock, [`Rig::rig_time_us`], restarts at 0).
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// The rig clock: time since the rig last powered up, us (the frames' `time_us`).
    pub fn rig_time_us(&self) -> u64 {
        self.now_us - self.boot_us
    }

    /// The firmware.
    pub fn firmware(&self) -> &Firmware {
        &self.firmware
    }

    /// Injects `fault` now (see [`Fault`]).
    pub fn inject(&mut self, fault: Fault) {
        match fault {
            Fault::Sensor { duration_us } => {
                self.sensor_fault_until_us = Some(self.now_us.saturating_add(duration_us));
            }
            Fault::EstopPress => self.firmware.press_estop(),
            Fault::EstopRelease => self.firmware.release_estop(),
            Fault::Restart => self.restart(),
        }
    }

    /// The rig powers up again now: the next frame has seq 0 and rig time 0, the
    /// firmware starts disarmed with the motors off, an injected sensor fault is over.
    /// The plant keeps its state (the joint physically stays where it was), and so does
    /// the E-stop button (a pressed one is still pressed at power-up).
    pub fn restart(&mut self) {
        let estop = self.firmware.estop();
        self.firmware = Firmware::with_options(self.firmware.options());
        if estop {
            self.firmware.press_estop();
        }
        self.frame_seq = 0;
        self.boot_us = self.now_us;
        self.sensor_fault_until_us = None;
    }

    /// Whether an injected sensor fault is active now.
    pub fn sensor_fault(&self) -> bool {
        self.sensor_fault_until_us.is_some_and(|until| self.now_us < until)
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
        let mut raw = self
            .sensors
            .read(&mut self.rng, x.theta_a, x.theta_b, fa, fb, x.theta_j);
        let mut status = self.firmware.status_for_frame(seq);
        status.set(vsj_wire::StatusFlags::END_STOP, x.theta_j.abs() >= self.end_stop_angle);
        if self.sensor_fault() {
            // A failed encoder reads 0: a bogus value, flagged.
            status.insert(vsj_wire::StatusFlags::SENSOR_FAULT);
            raw.encoder_a = 0;
        }
        let body = SensorFrame {
            encoder_a: raw.encoder_a,
            encoder_b: raw.encoder_b,
            force_a_raw: raw.force_a,
            force_b_raw: raw.force_b,
            joint_raw: raw.joint,
            status,
            last_command_seq: self.firmware.last_command_seq(),
        };
        (Header::sensor(seq, self.rig_time_us()), body)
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
            time_us: self.rig_time_us(),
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
            estop: self.firmware.estop(),
            sensor_fault: self.sensor_fault(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::firmware::CommandOutcome;
    use std::path::Path;
    use vsj_wire::{EnableFlags, StatusFlags};

    fn rig() -> Rig {
        let params = RigParams::from_toml_str(include_str!("../../../config/rig.toml"), Path::new("rig.toml"))
            .expect("rig.toml");
        let cfg = SimConfig::from_toml_str(include_str!("../../../config/sim.toml"), Path::new("sim.toml"))
            .expect("sim.toml");
        Rig::new(&params, &cfg)
    }

    /// One 1 kHz frame: advance 1 ms, sample.
    fn frame(rig: &mut Rig) -> (Header, SensorFrame) {
        rig.advance_to(rig.now_us() + 1_000);
        rig.sample()
    }

    /// A command with header seq `seq` answering `to`.
    fn send(rig: &mut Rig, seq: u32, to: &Header, enable: EnableFlags, raw: i32) -> CommandReceipt {
        let cmd = CommandFrame {
            answers_seq: to.seq,
            torque_a_raw: raw,
            torque_b_raw: raw,
            enable,
        };
        rig.receive_command(&Header::command(seq, to.time_us), &cmd)
    }

    /// Armed by the handshake, both motors enabled with a small unwinding torque.
    fn armed_and_driving(rig: &mut Rig) -> (Header, SensorFrame) {
        let (h, f) = frame(rig);
        assert!(f.status.contains(StatusFlags::DISARMED));
        assert_eq!(send(rig, 1, &h, EnableFlags::EMPTY, 0).outcome, CommandOutcome::Rearmed);
        let (h, _) = frame(rig);
        send(rig, 2, &h, EnableFlags::BOTH, -100);
        let last = frame(rig);
        assert!(
            last.1
                .status
                .contains(StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED)
        );
        last
    }

    #[test]
    fn a_sensor_fault_flags_the_frames_and_reads_encoder_a_as_zero_while_it_lasts() {
        let mut rig = rig();
        let (_, before) = frame(&mut rig);
        assert!(before.encoder_a > 100_000, "{}", before.encoder_a);
        rig.inject(Fault::sensor(5_500).expect("duration"));
        let frames: Vec<SensorFrame> = (0..8).map(|_| frame(&mut rig).1).collect();
        for f in &frames[..5] {
            assert!(f.status.contains(StatusFlags::SENSOR_FAULT), "{:?}", f.status);
            assert_eq!(f.encoder_a, 0);
            assert_eq!(f.encoder_b, before.encoder_b, "only encoder A fails");
        }
        for f in &frames[6..] {
            assert!(!f.status.contains(StatusFlags::SENSOR_FAULT), "{:?}", f.status);
            assert_eq!(f.encoder_a, before.encoder_a);
        }
        assert!(!rig.truth().sensor_fault);
    }

    #[test]
    fn a_restart_starts_seq_and_clock_at_zero_disarmed_and_keeps_the_joint() {
        let mut rig = rig();
        let (h, _) = armed_and_driving(&mut rig);
        for _ in 0..20 {
            frame(&mut rig);
        }
        rig.inject(Fault::sensor(1_000_000).expect("duration"));
        let before = rig.truth();
        assert!(before.enabled_a && before.armed);
        let t_before = rig.now_us();
        rig.inject(Fault::Restart);
        let after = rig.truth();
        assert_eq!(after.state, before.state, "the plant is where it was");
        assert_eq!(
            (after.time_us, after.enabled_a, after.enabled_b, after.armed),
            (0, false, false, false)
        );
        assert_eq!((after.torque_a, after.torque_b), (0.0, 0.0));
        assert!(!after.sensor_fault, "the injected sensor fault ended with the power");
        assert_eq!(rig.now_us(), t_before, "the simulated time runs on");
        let (h0, f0) = rig.sample();
        assert_eq!((h0.seq, h0.time_us, f0.last_command_seq), (0, 0, 0));
        assert!(f0.status.contains(StatusFlags::DISARMED));
        assert!(
            !f0.status
                .intersects(StatusFlags::MOTOR_A_ENABLED | StatusFlags::WATCHDOG_TRIPPED)
        );
        let (h1, _) = frame(&mut rig);
        assert_eq!((h1.seq, h1.time_us), (1, 1_000));
        // Commands of the host that still answers the old frames: ignored.
        assert_eq!(
            send(&mut rig, 3, &h, EnableFlags::BOTH, -100).outcome,
            CommandOutcome::OutOfOrder
        );
        assert_eq!(
            send(&mut rig, 4, &h, EnableFlags::EMPTY, 0).outcome,
            CommandOutcome::OutOfOrder
        );
        assert!(!rig.firmware().armed());
        // The handshake on the new frames re-arms.
        assert_eq!(
            send(&mut rig, 5, &h1, EnableFlags::EMPTY, 0).outcome,
            CommandOutcome::Rearmed
        );
    }

    #[test]
    fn the_estop_shows_in_the_frames_and_survives_a_restart() {
        let mut rig = rig();
        armed_and_driving(&mut rig);
        rig.inject(Fault::EstopPress);
        let (_, f) = frame(&mut rig);
        assert!(
            f.status.contains(StatusFlags::ESTOP | StatusFlags::DISARMED),
            "{:?}",
            f.status
        );
        assert!(
            !f.status
                .intersects(StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED)
        );
        assert!(rig.truth().estop);
        rig.inject(Fault::Restart);
        let (_, f) = rig.sample();
        assert!(
            f.status.contains(StatusFlags::ESTOP | StatusFlags::DISARMED),
            "still pressed at power-up"
        );
        rig.inject(Fault::EstopRelease);
        let (h, f) = frame(&mut rig);
        assert!(f.status.contains(StatusFlags::DISARMED) && !f.status.contains(StatusFlags::ESTOP));
        assert_eq!(
            send(&mut rig, 9, &h, EnableFlags::EMPTY, 0).outcome,
            CommandOutcome::Rearmed
        );
    }
}
