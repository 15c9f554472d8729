//! vsj-pid: the paper's two motor position PID loops as a process.
//!
//! Woken by each [`SensorSample`], it tracks the latest [`MotorReference`] and publishes
//! a [`TorqueCommand`] with the same `seq`. While it is not the controller vsj-io obeys
//! (standby), it tracks the applied torque each cycle (bumpless: its integrators are set
//! so that its output equals what the rig applies), so the moment vsj-io makes it active
//! its first command continues the last one.

use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use vsj_bus::controller::ControllerNode;
use vsj_bus::{Instance, MotorReference, SensorSample};
use vsj_control::{Pid, PidGains};
use vsj_model::RigParams;
use vsj_model::config::{Checker, ConfigError, load_toml};

/// `config/pid.toml`: the gains of both motor loops.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Gains used for both motors.
    pub gains: PidGains,
}

impl PidConfig {
    /// Load and validate a gains file.
    pub fn load(file: &Path) -> Result<PidConfig, ConfigError> {
        let c: PidConfig = load_toml(file)?;
        let mut chk = Checker::default();
        for (k, why) in c.gains.problems() {
            chk.fail(&format!("gains.{k}"), why);
        }
        chk.finish(file)?;
        Ok(c)
    }

    /// Load a gains file and check it against the rig it is to run: the torque limit
    /// within the motor's, and the sampled loop stable on this motor inertia at the rig's
    /// frame rate (`io.frame_rate_hz`) with commands as late as vsj-io's deadline lets
    /// them be (at most 0.9 of a period).
    pub fn load_for(file: &Path, rig: &RigParams) -> Result<PidConfig, ConfigError> {
        let c = PidConfig::load(file)?;
        let mut chk = Checker::default();
        let period = rig.io.frame_period_s();
        let latency = (f64::from(rig.io.command_deadline_us) * 1e-6).min(0.9 * period);
        let (j, tmax) = (rig.motor.inertia_kg_m2, rig.motor.torque_max_nm);
        for (k, why) in c.gains.problems_on(j, tmax, period, latency) {
            chk.fail(&format!("gains.{k}"), why);
        }
        chk.finish(file)?;
        Ok(c)
    }
}

/// How a controller process starts.
#[derive(Debug, Clone)]
pub struct ControllerOptions {
    /// Instance.
    pub instance: Instance,
    /// This controller's id (non-zero, unique per process start).
    pub id: u64,
    /// Stay in standby until vsj-io is asked (by `vsj swap`) to make this controller
    /// active; otherwise ask to be made active once ready.
    pub standby: bool,
    /// Process name for Health.
    pub name: String,
}

pub use vsj_bus::controller::fresh_controller_id;

/// The two loops and their bookkeeping, stepped once per sensor sample. Pure: no bus.
#[derive(Debug, Clone)]
pub struct MotorLoops {
    a: Pid,
    b: Pid,
    last_rig_us: Option<u64>,
}

impl MotorLoops {
    /// Both loops with the same gains.
    pub fn new(gains: PidGains) -> MotorLoops {
        MotorLoops {
            a: Pid::new(gains),
            b: Pid::new(gains),
            last_rig_us: None,
        }
    }

    /// One cycle. `active`: whether vsj-io obeys this controller now; when not, the loops
    /// track the applied torque (bumpless). Without a reference, hold where the motors are.
    pub fn step(&mut self, s: &SensorSample, r: Option<&MotorReference>, active: bool) -> (f64, f64) {
        let dt = self
            .last_rig_us
            .map_or(1e-3, |t| s.rig_time_us.saturating_sub(t) as f64 * 1e-6);
        self.last_rig_us = Some(s.rig_time_us);
        let (ra, rb, wa, wb, fa, fb) = match r {
            Some(r) => (
                r.theta_a_ref,
                r.theta_b_ref,
                r.omega_a_ref,
                r.omega_b_ref,
                r.tau_ff_a,
                r.tau_ff_b,
            ),
            None => (s.theta_a, s.theta_b, 0.0, 0.0, s.torque_a, s.torque_b),
        };
        let dt = if dt > 0.0 && dt < 0.1 { dt } else { 1e-3 };
        if !active {
            self.a.track(ra, wa, fa, s.theta_a, dt, s.torque_a);
            self.b.track(rb, wb, fb, s.theta_b, dt, s.torque_b);
            return (s.torque_a, s.torque_b);
        }
        let oa = self.a.update(ra, wa, fa, s.theta_a, dt);
        let ob = self.b.update(rb, wb, fb, s.theta_b, dt);
        (oa.torque, ob.torque)
    }
}

/// Run a PID controller until SIGINT/SIGTERM.
pub fn run(opts: ControllerOptions, gains: PidGains) -> Result<(), vsj_bus::controller::ControllerError> {
    let mut node = ControllerNode::open(&opts.instance, &opts.name, opts.id, opts.standby)?;
    let mut loops = MotorLoops::new(gains);
    while let Some(c) = node.next(Duration::from_millis(200))? {
        let (ta, tb) = loops.step(&c.sample, c.reference.as_ref(), c.active);
        node.send(&c, ta, tb)?;
    }
    Ok(())
}
