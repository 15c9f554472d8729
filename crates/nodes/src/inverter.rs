//! vsj-inverter: joint setpoints -> motor references.
//!
//! Each [`JointSetpoint`] is checked against the envelope and the joint range; a rejected
//! one is answered with a [`SetpointStatus`] carrying the reason and the feasible range,
//! and the last good reference stays. An accepted one starts a smooth, rate-limited
//! [`Transition`]. Woken by each sensor sample, the inverter publishes the reference of
//! that cycle with its velocity and the static load torque as feed-forward.

use std::path::Path;
use std::time::Duration;
use vsj_bus::HealthState;

use serde::{Deserialize, Serialize};
use vsj_bus::{
    Bus, Instance, JointSetpoint, MotorReference, SensorSample, SetpointReason, SetpointStatus, WaitOutcome,
    monotonic_ns,
};
use vsj_control::{
    ExactInverter, InversionError, JointTarget, MotorAngles, PolyInverter, TrajectoryLimits, Transition,
};
use vsj_model::RigParams;
use vsj_model::config::{Checker, ConfigError, load_toml};

use crate::health::HealthReporter;

/// Which inversion computes the motor references.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Exact (one cubic per request).
    Exact,
    /// The paper's polynomial fit.
    Poly,
}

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

/// The setpoint logic, without the bus: validation, transitions, references.
#[derive(Debug, Clone)]
pub struct SetpointTracker {
    exact: ExactInverter,
    poly: Option<PolyInverter>,
    limits: TrajectoryLimits,
    transition: Option<Transition>,
    started_us: u64,
    /// The latest reference handed out.
    current: Option<(MotorAngles, Option<JointTarget>)>,
    /// The last accepted setpoint.
    accepted: JointTarget,
}

impl SetpointTracker {
    /// A tracker for `rig` with `cfg`.
    pub fn new(rig: &RigParams, cfg: &InverterConfig) -> Result<SetpointTracker, InverterError> {
        let mut exact = ExactInverter::new(rig);
        exact.limits.min_tension_n = cfg.min_tension_n;
        let poly = match cfg.method {
            Method::Exact => None,
            Method::Poly => Some(PolyInverter::new(exact, cfg.poly_order)?),
        };
        let mut initial = JointTarget {
            theta_j: cfg.initial.theta_j_deg.to_radians(),
            stiffness: cfg.initial.stiffness,
            tau_e: 0.0,
        };
        if let Err(InversionError::Infeasible { range, .. }) = exact.invert(&initial) {
            // Another rig file than the one the inverter file was written for: hold the
            // nearest feasible stiffness (a little inside the range) rather than refuse.
            let margin = 0.02 * (range.max - range.min);
            let nearest = initial.stiffness.clamp(range.min + margin, range.max - margin);
            tracing::warn!(
                "initial setpoint: {:.3} N m/rad is infeasible at {:.2} deg on this rig (feasible {:.3}..{:.3} N m/rad): \
                 holding {nearest:.3} N m/rad instead (set [initial] in the inverter file)",
                initial.stiffness,
                initial.theta_j.to_degrees(),
                range.min,
                range.max
            );
            initial.stiffness = nearest;
        }
        exact.invert(&initial).map_err(InverterError::Initial)?;
        Ok(SetpointTracker {
            exact,
            poly,
            limits: cfg.trajectory,
            transition: None,
            started_us: 0,
            current: None,
            accepted: initial,
        })
    }

    /// The exact inverter (model and limits).
    pub fn exact(&self) -> &ExactInverter {
        &self.exact
    }

    /// The last accepted setpoint.
    pub fn accepted(&self) -> JointTarget {
        self.accepted
    }

    fn angles_for(&self, t: &JointTarget) -> Result<MotorAngles, InversionError> {
        match &self.poly {
            Some(p) => p.invert(t),
            None => self.exact.invert(t),
        }
    }

    /// Check a setpoint; on success start moving to it at rig time `now_us` and return
    /// its motor angles. On failure nothing changes.
    pub fn request(&mut self, t: JointTarget, now_us: u64) -> Result<MotorAngles, InversionError> {
        let angles = self.angles_for(&t)?;
        self.accepted = t;
        if let Some((from, from_t)) = self.current {
            self.transition = Some(Transition::plan(from, from_t, t, angles, &self.limits));
            self.started_us = now_us;
        }
        Ok(angles)
    }

    /// Take over a joint that is already held taut (the inverter restarted under a running
    /// stack): keep the motors where they are, and take the current joint angle and
    /// stiffness as the accepted setpoint, instead of moving to the initial one.
    pub fn resume(&mut self, measured: MotorAngles, theta_j: f64) {
        let stiffness = self.exact.joint.stiffness(measured.theta_a, measured.theta_b, theta_j);
        self.accepted = JointTarget {
            theta_j,
            stiffness,
            tau_e: 0.0,
        };
        self.current = Some((measured, None));
        self.transition = None;
    }

    /// Whether a reference has been handed out yet.
    pub fn started(&self) -> bool {
        self.current.is_some()
    }

    /// Whether measured motor angles are more than 2 rad from the current reference.
    pub fn is_far(&self, measured: MotorAngles) -> bool {
        self.current.is_some_and(|(r, _)| {
            (measured.theta_a - r.theta_a).abs() > 2.0 || (measured.theta_b - r.theta_b).abs() > 2.0
        })
    }

    /// Re-plan from where the motors are when they are far from the reference while no
    /// transition runs (the rig's watchdog switched the motors off and the strings
    /// unwound, or a motor was moved by hand): a smooth way back instead of a saturated
    /// step. Returns whether it re-planned.
    pub fn replan_if_far(&mut self, now_us: u64, measured: MotorAngles) -> bool {
        const FAR_RAD: f64 = 2.0;
        let Some((reference, _)) = self.current else {
            return false;
        };
        if self.transition.is_some() {
            return false;
        }
        let far = (measured.theta_a - reference.theta_a).abs() > FAR_RAD
            || (measured.theta_b - reference.theta_b).abs() > FAR_RAD;
        if !far {
            return false;
        }
        let target = self.accepted;
        if let Ok(angles) = self.angles_for(&target) {
            self.transition = Some(Transition::plan(measured, None, target, angles, &self.limits));
            self.started_us = now_us;
            self.current = Some((measured, None));
            return true;
        }
        false
    }

    /// The reference at rig time `now_us`, starting (the first time) from the measured
    /// motor angles. Returns `(angles, omega_a, omega_b)`.
    pub fn reference(&mut self, now_us: u64, measured: MotorAngles) -> (MotorAngles, f64, f64) {
        if self.current.is_none() {
            // Start-up: move from where the motors are to the accepted setpoint.
            let target = self.accepted;
            if let Ok(angles) = self.angles_for(&target) {
                self.transition = Some(Transition::plan(measured, None, target, angles, &self.limits));
                self.started_us = now_us;
            }
            self.current = Some((measured, None));
        }
        let Some(tr) = self.transition else {
            let (a, t) = self.current.unwrap_or((measured, None));
            self.current = Some((a, t));
            return (a, 0.0, 0.0);
        };
        let p = tr.at(&self.exact, now_us.saturating_sub(self.started_us) as f64 * 1e-6);
        self.current = Some((p.angles, p.target));
        if p.settled {
            self.transition = None;
        }
        (p.angles, p.omega_a, p.omega_b)
    }
}

/// The status answering a setpoint.
pub fn status_for(
    tracker: &SetpointTracker,
    sp: &JointSetpoint,
    result: &Result<MotorAngles, InversionError>,
) -> SetpointStatus {
    let acc = tracker.accepted();
    let mut st = SetpointStatus {
        setpoint_id: sp.id,
        stamp_ns: monotonic_ns(),
        active_theta_j: acc.theta_j,
        active_stiffness: acc.stiffness,
        ..SetpointStatus::default()
    };
    if let Ok(r) = tracker.exact().range(
        sp.theta_j
            .clamp(-tracker.exact().limits.theta_j_max, tracker.exact().limits.theta_j_max),
        sp.tau_e,
    ) {
        st.feasible_min = r.min;
        st.feasible_max = r.max;
    }
    match result {
        Ok(_) => {
            st.accepted = 1;
            st.set_reason(SetpointReason::Ok);
        }
        Err(InversionError::OutOfRange { .. }) => st.set_reason(SetpointReason::OutOfRange),
        Err(InversionError::Infeasible { stiffness, range, .. }) => {
            st.set_reason(if *stiffness <= range.min {
                SetpointReason::BelowFloor
            } else {
                SetpointReason::AboveCeiling
            });
            st.feasible_min = range.min;
            st.feasible_max = range.max;
        }
        Err(_) => st.set_reason(SetpointReason::Invalid),
    }
    st
}

/// What the experiment references seen on the bus mean at a sensor cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Experiment {
    /// No experiment: the inverter publishes the references.
    Idle,
    /// An experiment publishes the references: the inverter stands aside.
    Running,
    /// The experiment just stopped; continue from its last reference.
    Ended(MotorAngles),
}

/// Tracks experiment references ([`MotorReference::EXPERIMENT_SETPOINT_ID`]) on the reference topic.
#[derive(Debug, Clone, Copy, Default)]
pub struct ExperimentGate {
    last: Option<MotorReference>,
}

impl ExperimentGate {
    /// Note a reference read from the bus (any publisher, the inverter's own included).
    pub fn observe(&mut self, r: &MotorReference) {
        if r.setpoint_id == MotorReference::EXPERIMENT_SETPOINT_ID {
            self.last = Some(*r);
        }
    }

    /// Whether an experiment still drives the references at sensor cycle `seq`.
    pub fn running(&self, seq: u64) -> bool {
        self.last
            .is_some_and(|r| seq <= r.seq.saturating_add(MotorReference::EXPERIMENT_HANDBACK_CYCLES))
    }

    /// The state at sensor cycle `seq`; [`Experiment::Ended`] is reported once.
    pub fn poll(&mut self, seq: u64) -> Experiment {
        match self.last {
            None => Experiment::Idle,
            Some(_) if self.running(seq) => Experiment::Running,
            Some(r) => {
                self.last = None;
                Experiment::Ended(MotorAngles {
                    theta_a: r.theta_a_ref,
                    theta_b: r.theta_b_ref,
                })
            }
        }
    }
}

/// Run the inverter until SIGINT/SIGTERM.
pub fn run(instance: &Instance, rig: &RigParams, cfg: &InverterConfig) -> Result<(), InverterError> {
    let mut tracker = SetpointTracker::new(rig, cfg)?;
    let bus = Bus::open(instance, "vsj-inverter")?;
    let sensors = bus.subscriber::<SensorSample>()?;
    let setpoints = bus.subscriber::<JointSetpoint>()?;
    let status = bus.publisher::<SetpointStatus>()?;
    let references = bus.publisher::<MotorReference>()?;
    // Experiment references on the same topic (see `ExperimentGate`).
    let experiment_refs = bus.subscriber::<MotorReference>()?;
    let mut gate = ExperimentGate::default();
    let mut deferred: Vec<JointSetpoint> = Vec::new();
    let mut standing_aside = false;
    let (mut last_seq, mut last_theta_j) = (0u64, 0.0f64);
    let mut waiter = vsj_bus::Waiter::new()?;
    waiter.watch(&sensors)?;
    waiter.watch(&setpoints)?;
    let mut health = HealthReporter::new(&bus, "vsj-inverter", HealthState::Running)?;
    let joint = rig.joint();
    let mut now_us = 0u64;
    let mut last_setpoint_id = None;
    let mut started = false;
    let mut far_cycles = 0u32;
    let mut last_status = SetpointStatus::default();
    let mut last_offer = std::time::Instant::now();
    let _ = sensors.drain(|_| {});
    loop {
        match waiter.wait(Duration::from_millis(200))? {
            WaitOutcome::Interrupted => break,
            WaitOutcome::Timeout => {
                health.tick();
            }
            WaitOutcome::Notified => {}
        }
        let mut pending = Vec::new();
        if let Err(e) = setpoints.drain(|sp| pending.push(sp)) {
            tracing::warn!("setpoint receive failed: {e}");
        }
        let _ = experiment_refs.drain(|r| gate.observe(&r));
        match gate.poll(last_seq) {
            Experiment::Idle => {}
            // Setpoints wait until the experiment ends.
            Experiment::Running => {
                if !standing_aside {
                    standing_aside = true;
                    tracing::info!("an experiment publishes the motor references: standing aside");
                }
                deferred.append(&mut pending);
            }
            Experiment::Ended(angles) => {
                standing_aside = false;
                tracker.resume(angles, last_theta_j);
                tracing::info!("experiment over: continuing from its last reference");
                pending.splice(0..0, deferred.drain(..));
            }
        }
        for sp in pending {
            if last_setpoint_id == Some(sp.id) {
                continue; // history replay of one we already answered
            }
            last_setpoint_id = Some(sp.id);
            let t = JointTarget {
                theta_j: sp.theta_j,
                stiffness: sp.stiffness,
                tau_e: sp.tau_e,
            };
            let result = tracker.request(t, now_us);
            match &result {
                Ok(_) => tracing::info!(
                    "setpoint {}: {:.2} deg, {:.3} N m/rad, tau_e {:.3} N m: accepted",
                    sp.id,
                    sp.theta_j.to_degrees(),
                    sp.stiffness,
                    sp.tau_e
                ),
                Err(e) => tracing::warn!("setpoint {} rejected: {e}", sp.id),
            }
            last_status = status_for(&tracker, &sp, &result);
            if let Err(e) = status.publish(last_status) {
                tracing::warn!("setpoint status publish failed: {e}");
            }
        }
        // A late subscriber (`vsj status`, the dashboard) gets the current setpoint: re-offer
        // the last status a few times a second (iceoryx2 delivers history on connection
        // updates only).
        if last_offer.elapsed() >= Duration::from_millis(200) {
            last_offer = std::time::Instant::now();
            if last_status.setpoint_id == 0 {
                let acc = tracker.accepted();
                last_status = SetpointStatus {
                    accepted: 1,
                    active_theta_j: acc.theta_j,
                    active_stiffness: acc.stiffness,
                    stamp_ns: monotonic_ns(),
                    ..SetpointStatus::default()
                };
                if let Ok(r) = tracker.exact().range(acc.theta_j, acc.tau_e) {
                    last_status.feasible_min = r.min;
                    last_status.feasible_max = r.max;
                }
                let _ = status.publish(last_status);
            } else if let Err(e) = status.update_connections() {
                tracing::debug!("setpoint status connections: {e}");
            }
        }
        let Ok(Some(s)) = sensors.latest() else { continue };
        now_us = s.rig_time_us;
        (last_seq, last_theta_j) = (s.seq, s.theta_j);
        if gate.running(s.seq) {
            started = true;
            health.cycle();
            continue; // the experiment publishes the references
        }
        let measured = MotorAngles {
            theta_a: s.theta_a,
            theta_b: s.theta_b,
        };
        if !started {
            started = true;
            let held = s.has_io_flag(SensorSample::MOTORS_ENABLED)
                && s.force_a > cfg.min_tension_n.max(1.0)
                && s.force_b > cfg.min_tension_n.max(1.0);
            if held {
                tracker.resume(measured, s.theta_j);
                let acc = tracker.accepted();
                tracing::info!(
                    "resuming a held joint: {:.2} deg, {:.3} N m/rad, motors at ({:.2}, {:.2}) rad",
                    acc.theta_j.to_degrees(),
                    acc.stiffness,
                    s.theta_a,
                    s.theta_b
                );
            } else {
                tracing::info!(
                    "starting from the measured motor angles ({:.1}, {:.1}) rad",
                    s.theta_a,
                    s.theta_b
                );
            }
        }
        // Far from the reference for 20 cycles in a row (and the motors enabled): re-plan.
        if tracker.started() && s.has_io_flag(SensorSample::MOTORS_ENABLED) && !s.has_io_flag(SensorSample::HOLD_ACTIVE)
        {
            far_cycles = if tracker.is_far(measured) { far_cycles + 1 } else { 0 };
            if far_cycles >= 20 && tracker.replan_if_far(now_us, measured) {
                far_cycles = 0;
                tracing::warn!(
                    "motors far from their reference ({:.1}, {:.1}) rad: moving back smoothly",
                    s.theta_a,
                    s.theta_b
                );
            }
        }
        let (angles, wa, wb) = tracker.reference(now_us, measured);
        // Feed-forward: the static load torque at the reference (eq. 6 at p of theta_j ref,
        // or of the measured joint angle when the reference is no setpoint).
        let tj = tracker.accepted().theta_j;
        let (pa, pb) = joint.lengths(if s.theta_j.is_finite() { s.theta_j } else { tj });
        let r = MotorReference {
            seq: s.seq,
            stamp_ns: monotonic_ns(),
            setpoint_id: last_setpoint_id.unwrap_or(0),
            theta_a_ref: angles.theta_a,
            theta_b_ref: angles.theta_b,
            omega_a_ref: wa,
            omega_b_ref: wb,
            tau_ff_a: joint.strings.torque(angles.theta_a, pa),
            tau_ff_b: joint.strings.torque(angles.theta_b, pb),
        };
        if let Err(e) = references.publish_and_notify(r) {
            tracing::warn!("reference publish failed: {e}");
        }
        health.cycle();
    }
    health.set_state(HealthState::Stopping);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn experiment_references_pause_the_inverter_and_hand_back_once() {
        let mut gate = ExperimentGate::default();
        assert_eq!(gate.poll(10), Experiment::Idle);
        gate.observe(&MotorReference {
            seq: 10,
            setpoint_id: 7,
            ..MotorReference::default()
        });
        assert_eq!(gate.poll(11), Experiment::Idle);
        gate.observe(&MotorReference {
            seq: 12,
            setpoint_id: MotorReference::EXPERIMENT_SETPOINT_ID,
            theta_a_ref: 500.0,
            theta_b_ref: 501.0,
            ..MotorReference::default()
        });
        assert!(gate.running(12 + MotorReference::EXPERIMENT_HANDBACK_CYCLES));
        assert_eq!(
            gate.poll(12 + MotorReference::EXPERIMENT_HANDBACK_CYCLES),
            Experiment::Running
        );
        let last = MotorAngles {
            theta_a: 500.0,
            theta_b: 501.0,
        };
        assert_eq!(
            gate.poll(13 + MotorReference::EXPERIMENT_HANDBACK_CYCLES),
            Experiment::Ended(last)
        );
        assert_eq!(
            gate.poll(14 + MotorReference::EXPERIMENT_HANDBACK_CYCLES),
            Experiment::Idle
        );
    }
}
