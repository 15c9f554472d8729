//! The setpoint logic, without the bus: validation, transitions, references, and the
//! status answering a setpoint.

use vsj_bus::{JointSetpoint, SetpointReason, SetpointStatus};
use vsj_control::{
    ExactInverter, InversionError, JointTarget, MotorAngles, PolyInverter, StiffnessRange, TrajectoryLimits, Transition,
};
use vsj_model::RigParams;

use super::{InverterConfig, InverterError, Method};

/// Measured motor angles further than this from the reference (either motor) are "far", rad.
pub const FAR_RAD: f64 = 2.0;

/// How far from the reference the motors may be at a re-enable before the inverter
/// re-plans from them, rad.
pub const REENABLE_REPLAN_RAD: f64 = 0.01;

/// The configured initial stiffness is infeasible on this rig (another rig file than the
/// one the inverter file was written for): the tracker holds the nearest feasible one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitialClamp {
    /// The configured initial setpoint (joint angle rad, stiffness N m/rad).
    pub configured: JointTarget,
    /// The stiffness held instead, N m/rad (a little inside `range`).
    pub held_stiffness: f64,
    /// The feasible stiffness range at the configured angle, N m/rad.
    pub range: StiffnessRange,
}

/// The setpoint logic, without the bus: validation, transitions, references.
#[derive(Debug, Clone)]
pub struct SetpointTracker {
    exact: ExactInverter,
    poly: Option<PolyInverter>,
    limits: TrajectoryLimits,
    transition: Option<Transition>,
    /// Rig time the running transition started at, us.
    started_us: u64,
    /// The latest reference handed out.
    current: Option<(MotorAngles, Option<JointTarget>)>,
    /// The last accepted setpoint.
    accepted: JointTarget,
    /// Set when the configured initial stiffness had to be clamped to this rig.
    initial_clamp: Option<InitialClamp>,
}

impl SetpointTracker {
    /// A tracker for `rig` with `cfg`. An initial stiffness infeasible on this rig is
    /// replaced by the nearest feasible one (see [`SetpointTracker::initial_clamp`]).
    ///
    /// # Errors
    /// [`InverterError::Fit`] if the polynomial cannot be fitted, [`InverterError::Initial`]
    /// if the initial setpoint stays infeasible (e.g. its angle is out of range).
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
        let mut initial_clamp = None;
        if let Err(InversionError::Infeasible { range, .. }) = exact.invert(&initial) {
            // Another rig file than the one the inverter file was written for: hold the
            // nearest feasible stiffness (a little inside the range) rather than refuse.
            let margin = 0.02 * (range.max - range.min);
            let nearest = initial.stiffness.clamp(range.min + margin, range.max - margin);
            initial_clamp = Some(InitialClamp {
                configured: initial,
                held_stiffness: nearest,
                range,
            });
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
            initial_clamp,
        })
    }

    /// Whether the configured initial stiffness was clamped to this rig, and to what.
    pub fn initial_clamp(&self) -> Option<InitialClamp> {
        self.initial_clamp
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

    /// Check a setpoint; on success start moving to it at rig time `now_us` (us) and
    /// return its motor angles (rad). On failure nothing changes.
    ///
    /// # Errors
    /// The [`InversionError`] saying why the setpoint cannot be reached.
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
    /// stack): keep the motors where they are (`measured`, rad), and take the current
    /// joint angle (`theta_j`, rad) and stiffness as the accepted setpoint, instead of
    /// moving to the initial one.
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

    /// Whether measured motor angles are more than [`FAR_RAD`] from the current reference.
    pub fn is_far(&self, measured: MotorAngles) -> bool {
        self.current.is_some_and(|(r, _)| {
            (measured.theta_a - r.theta_a).abs() > FAR_RAD || (measured.theta_b - r.theta_b).abs() > FAR_RAD
        })
    }

    /// Re-plan from where the motors are when they are far from the reference while no
    /// transition runs (the rig's watchdog switched the motors off and the strings
    /// unwound, or a motor was moved by hand): a smooth way back instead of a saturated
    /// step. Returns whether it re-planned.
    pub fn replan_if_far(&mut self, now_us: u64, measured: MotorAngles) -> bool {
        if self.transition.is_some() || !self.is_far(measured) {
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

    /// Re-plan from where the motors are, whether or not a transition runs, when they
    /// are more than [`REENABLE_REPLAN_RAD`] from the reference: at a re-enable after an
    /// outage (the motors were off or held while the reference went on), so that the
    /// controller starts from the measured state, not from a step. Returns whether it
    /// re-planned.
    pub fn replan_from(&mut self, now_us: u64, measured: MotorAngles) -> bool {
        let off = self.current.is_some_and(|(r, _)| {
            (measured.theta_a - r.theta_a).abs() > REENABLE_REPLAN_RAD
                || (measured.theta_b - r.theta_b).abs() > REENABLE_REPLAN_RAD
        });
        if !off {
            return false;
        }
        let target = self.accepted;
        let Ok(angles) = self.angles_for(&target) else {
            return false;
        };
        self.transition = Some(Transition::plan(measured, None, target, angles, &self.limits));
        self.started_us = now_us;
        self.current = Some((measured, None));
        true
    }

    /// The reference at rig time `now_us` (us), starting (the first time) from the
    /// measured motor angles. Returns `(angles rad, omega_a rad/s, omega_b rad/s)`.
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

/// The status answering setpoint `sp` whose request gave `result`. `stamp_ns` is left 0:
/// the publisher stamps it when it publishes.
pub fn status_for(
    tracker: &SetpointTracker,
    sp: &JointSetpoint,
    result: &Result<MotorAngles, InversionError>,
) -> SetpointStatus {
    let acc = tracker.accepted();
    let mut st = SetpointStatus {
        setpoint_id: sp.id,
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

/// The status re-offered while no setpoint has been answered: the accepted (initial or
/// resumed) setpoint, accepted, with its feasible range. `stamp_ns` is left 0.
pub fn status_of_accepted(tracker: &SetpointTracker) -> SetpointStatus {
    let acc = tracker.accepted();
    let mut st = SetpointStatus {
        accepted: 1,
        active_theta_j: acc.theta_j,
        active_stiffness: acc.stiffness,
        ..SetpointStatus::default()
    };
    if let Ok(r) = tracker.exact().range(acc.theta_j, acc.tau_e) {
        st.feasible_min = r.min;
        st.feasible_max = r.max;
    }
    st
}
