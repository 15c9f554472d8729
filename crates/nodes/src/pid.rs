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
use vsj_bus::{
    ActivateRequest, Bus, Health, Instance, MotorReference, SensorSample, TorqueCommand, WaitOutcome, monotonic_ns,
};
use vsj_control::{Pid, PidGains};
use vsj_model::config::{Checker, ConfigError, load_toml};

use crate::health::HealthReporter;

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
}

/// How a controller process starts.
#[derive(Debug, Clone)]
pub struct ControllerOptions {
    /// Instance.
    pub instance: Instance,
    /// This controller's id (non-zero, unique per process start).
    pub id: u64,
    /// Ask vsj-io to make this controller active once it is ready (`false`: stay in
    /// standby until someone else, e.g. `vsj swap`, activates it).
    pub activate: bool,
    /// Process name for Health.
    pub name: String,
}

/// A default controller id: unique per process start (pid in the high bits, start time
/// in the low bits), never zero.
pub fn fresh_controller_id() -> u64 {
    let pid = u64::from(std::process::id());
    ((pid << 32) | (monotonic_ns() & 0xFFFF_FFFF)).max(1)
}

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
        if !active {
            self.a.initialize(ra, wa, fa, s.theta_a, s.omega_a, s.torque_a);
            self.b.initialize(rb, wb, fb, s.theta_b, s.omega_b, s.torque_b);
            return (s.torque_a, s.torque_b);
        }
        let dt = if dt > 0.0 && dt < 0.1 { dt } else { 1e-3 };
        let oa = self.a.update(ra, wa, fa, s.theta_a, dt);
        let ob = self.b.update(rb, wb, fb, s.theta_b, dt);
        (oa.torque, ob.torque)
    }
}

/// Run a PID controller until SIGINT/SIGTERM.
pub fn run(opts: ControllerOptions, gains: PidGains) -> Result<(), crate::NodeError> {
    let bus = Bus::open(&opts.instance, &opts.name)?;
    let sensors = bus.subscriber::<SensorSample>()?;
    let references = bus.subscriber::<MotorReference>()?;
    let torque = bus.publisher::<TorqueCommand>()?;
    let waiter = sensors.waiter()?;
    let client = bus.activate_client()?;
    let mut health = HealthReporter::new(&bus, &opts.name, Health::STANDBY)?;
    health.set_controller_id(opts.id);
    let mut loops = MotorLoops::new(gains);
    let mut reference: Option<MotorReference> = None;
    let mut answered = 0u64;
    let mut requested = !opts.activate;
    tracing::info!(
        "{}: controller id {} ({})",
        opts.name,
        opts.id,
        if opts.activate { "will activate" } else { "standby" }
    );
    // Samples queued before the first wait would not wake us: drain once.
    let _ = sensors.drain(|_| {});
    loop {
        match waiter.wait(Duration::from_millis(200))? {
            WaitOutcome::Interrupted => break,
            WaitOutcome::Timeout => {
                health.tick();
                continue;
            }
            WaitOutcome::Notified => {}
        }
        if let Ok(Some(r)) = references.latest() {
            reference = Some(r);
        }
        // Answer only the newest sample: an older one's deadline has passed.
        let Ok(Some(s)) = sensors.latest() else { continue };
        let active = s.controller_id == opts.id;
        let (ta, tb) = loops.step(&s, reference.as_ref(), active);
        let cmd = TorqueCommand {
            seq: s.seq,
            controller_id: opts.id,
            torque_a: ta,
            torque_b: tb,
            sent_ns: monotonic_ns(),
        };
        if let Err(e) = torque.publish_and_notify(cmd) {
            tracing::warn!("torque publish failed: {e}");
        }
        answered += 1;
        health.set_state(if active { Health::ACTIVE } else { Health::STANDBY });
        health.cycle();
        if !requested && answered >= 3 {
            requested = true;
            let req = ActivateRequest {
                controller_id: opts.id,
                from_seq: s.seq + 1,
            };
            match client.activate(req, Duration::from_millis(500)) {
                Ok(r) if r.is_accepted() => tracing::info!("{}: active from cycle {}", opts.name, r.switched_at_seq),
                Ok(r) => {
                    tracing::warn!("{}: activation refused (reason {}); retrying", opts.name, r.reason);
                    requested = false;
                    answered = 0;
                }
                Err(e) => {
                    tracing::warn!("{}: activation failed: {e}; retrying", opts.name);
                    requested = false;
                    answered = 0;
                }
            }
        }
    }
    health.set_state(Health::STOPPING);
    Ok(())
}
