//! vsj-inverter: joint setpoints -> motor references.
//!
//! Each [`JointSetpoint`] is checked against the envelope and the joint range; a rejected
//! one is answered with a [`SetpointStatus`] carrying the reason and the feasible range,
//! and the last good reference stays. An accepted one starts a smooth, rate-limited
//! [`Transition`](vsj_control::Transition). Woken by each sensor sample, the inverter
//! publishes the reference of that cycle with its velocity and the static load torque as
//! feed-forward.
//!
//! The decisions (start-up resume, setpoint answers, far re-planning, the experiment gate)
//! live in [`InverterCore`], which is pure; [`run`] only moves samples between the bus and
//! the core, and turns the core's [`InverterEvent`]s into log lines.

mod core;
mod gate;
mod tracker;

use std::path::Path;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use vsj_bus::{
    Bus, HealthState, Instance, JointSetpoint, MotorReference, SensorSample, SetpointStatus, WaitOutcome, monotonic_ns,
};
use vsj_control::{InversionError, TrajectoryLimits};
use vsj_model::RigParams;
use vsj_model::config::{Checker, ConfigError, load_toml};

use crate::health::HealthReporter;

pub use self::core::{
    CycleInput, CycleOutput, FAR_CYCLES, InverterCore, InverterEvent, REOFFER_PERIOD_NS, StatusReoffer,
};
pub use self::gate::{Experiment, ExperimentGate};
pub use self::tracker::{FAR_RAD, InitialClamp, SetpointTracker, status_for, status_of_accepted};
pub use vsj_control::Method;

/// `config/inverter.toml`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InverterConfig {
    /// The inversion method.
    pub method: Method,
    /// Total order of the polynomial (method `poly`).
    pub poly_order: usize,
    /// Minimum string tension kept on each side, N (margin over the zero-tension floor).
    pub min_tension_n: f64,
    /// The setpoint held at start-up until one is received.
    pub initial: InitialSetpoint,
    /// Limits of setpoint transitions.
    pub trajectory: TrajectoryLimits,
}

/// The start-up setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialSetpoint {
    /// Joint angle, degrees.
    pub theta_j_deg: f64,
    /// Joint stiffness, N m/rad.
    pub stiffness: f64,
}

impl InverterConfig {
    /// Load and validate.
    pub fn load(file: &Path) -> Result<InverterConfig, ConfigError> {
        let c: InverterConfig = load_toml(file)?;
        let mut k = Checker::default();
        if !(1..=vsj_control::poly::MAX_ORDER).contains(&c.poly_order) {
            k.fail(
                "poly_order",
                format!("must be in 1..={} (got {})", vsj_control::poly::MAX_ORDER, c.poly_order),
            );
        }
        k.non_negative("min_tension_n", c.min_tension_n);
        k.positive("initial.stiffness", c.initial.stiffness);
        if !c.initial.theta_j_deg.is_finite() {
            k.fail("initial.theta_j_deg", "must be finite");
        }
        let t = &c.trajectory;
        k.positive("trajectory.joint_speed_rad_s", t.joint_speed_rad_s);
        k.positive("trajectory.stiffness_rate", t.stiffness_rate);
        k.positive("trajectory.motor_speed_rad_s", t.motor_speed_rad_s);
        k.non_negative("trajectory.min_duration_s", t.min_duration_s);
        k.finish(file)?;
        Ok(c)
    }
}

/// Why the inverter stopped.
#[derive(Debug, thiserror::Error)]
pub enum InverterError {
    /// The bus failed.
    #[error(transparent)]
    Node(#[from] crate::NodeError),
    /// The polynomial could not be fitted.
    #[error("polynomial fit: {0}")]
    Fit(#[from] vsj_control::FitError),
    /// The configured initial setpoint is infeasible.
    #[error("initial setpoint: {0}")]
    Initial(InversionError),
}

impl From<vsj_bus::OpenError> for InverterError {
    fn from(e: vsj_bus::OpenError) -> Self {
        InverterError::Node(e.into())
    }
}
impl From<vsj_bus::PortError> for InverterError {
    fn from(e: vsj_bus::PortError) -> Self {
        InverterError::Node(e.into())
    }
}
impl From<vsj_bus::WaitError> for InverterError {
    fn from(e: vsj_bus::WaitError) -> Self {
        InverterError::Node(e.into())
    }
}

/// Run the inverter until SIGINT/SIGTERM.
///
/// # Errors
/// [`InverterError`] if the tracker cannot be built or the bus fails.
pub fn run(instance: &Instance, rig: &RigParams, cfg: &InverterConfig) -> Result<(), InverterError> {
    let mut core = InverterCore::new(rig, cfg, monotonic_ns())?;
    if let Some(e) = core.startup_event() {
        log(&e);
    }
    let bus = Bus::open(instance, "vsj-inverter")?;
    let sensors = bus.subscriber::<SensorSample>()?;
    let setpoints = bus.subscriber::<JointSetpoint>()?;
    let status = bus.publisher::<SetpointStatus>()?;
    let references = bus.publisher::<MotorReference>()?;
    // Experiment references on the same topic (see `ExperimentGate`).
    let experiment_refs = bus.subscriber::<MotorReference>()?;
    let mut waiter = vsj_bus::Waiter::new()?;
    waiter.watch(&sensors)?;
    waiter.watch(&setpoints)?;
    let mut health = HealthReporter::new(&bus, "vsj-inverter", HealthState::Running)?;
    let (mut new_setpoints, mut seen_refs) = (Vec::new(), Vec::new());
    let _ = sensors.drain(|_| {});
    loop {
        match waiter.wait(Duration::from_millis(200))? {
            WaitOutcome::Interrupted => break,
            WaitOutcome::Timeout => {
                health.tick();
            }
            WaitOutcome::Notified => {}
        }
        new_setpoints.clear();
        seen_refs.clear();
        if let Err(e) = setpoints.drain(|sp| new_setpoints.push(sp)) {
            tracing::warn!("setpoint receive failed: {e}");
        }
        let _ = experiment_refs.drain(|r| seen_refs.push(r));
        // A reading the rig flagged faulty is no measurement: the inverter plans from
        // valid ones only (the last reference stands meanwhile).
        let sample = sensors
            .latest()
            .ok()
            .flatten()
            .filter(|s| s.readings_valid() && !s.has_io_flag(SensorSample::STALE));
        let out = core.step(CycleInput {
            setpoints: &new_setpoints,
            references: &seen_refs,
            sample: sample.as_ref(),
            now_ns: monotonic_ns(),
        });
        for e in &out.events {
            log(e);
        }
        for st in out.statuses {
            if let Err(e) = status.publish(SetpointStatus {
                stamp_ns: monotonic_ns(),
                ..st
            }) {
                tracing::warn!("setpoint status publish failed: {e}");
            }
        }
        match out.reoffer {
            Some(StatusReoffer::Publish(st)) => {
                let _ = status.publish(SetpointStatus {
                    stamp_ns: monotonic_ns(),
                    ..st
                });
            }
            Some(StatusReoffer::RefreshConnections) => {
                if let Err(e) = status.update_connections() {
                    tracing::debug!("setpoint status connections: {e}");
                }
            }
            None => {}
        }
        if let Some(r) = out.reference {
            let r = MotorReference {
                stamp_ns: monotonic_ns(),
                ..r
            };
            if let Err(e) = references.publish_and_notify(r) {
                tracing::warn!("reference publish failed: {e}");
            }
        }
        if sample.is_some() {
            health.cycle();
        }
    }
    health.set_state(HealthState::Stopping);
    Ok(())
}

/// One log line per core event.
fn log(e: &InverterEvent) {
    if e.is_warning() {
        tracing::warn!("{e}");
    } else {
        tracing::info!("{e}");
    }
}
