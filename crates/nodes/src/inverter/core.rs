//! The inverter's decisions, without the bus: start-up resume, setpoint answers, far
//! re-planning, the experiment gate and the status re-offer.
//!
//! [`InverterCore::step`] takes what arrived since the last step and the host clock, and
//! returns what to publish and what to log. It does no I/O and reads no clock, so a test
//! drives it cycle by cycle (`crates/nodes/tests/inverter_core.rs`).

use std::fmt;

use vsj_bus::{JointSetpoint, MotorReference, SensorSample, SetpointStatus};
use vsj_control::{InversionError, JointTarget, MotorAngles};
use vsj_model::{JointModel, RigParams};

use super::gate::{Experiment, ExperimentGate};
use super::tracker::{InitialClamp, SetpointTracker, status_for, status_of_accepted};
use super::{InverterConfig, InverterError};

/// Consecutive far cycles (motors enabled, no hold) before the inverter re-plans.
pub const FAR_CYCLES: u32 = 20;

/// Period of the status re-offer for late subscribers, ns.
pub const REOFFER_PERIOD_NS: u64 = 200_000_000;

/// What arrived since the last step.
#[derive(Debug, Clone, Copy, Default)]
pub struct CycleInput<'a> {
    /// Setpoints received since the last step, oldest first (history replays included).
    pub setpoints: &'a [JointSetpoint],
    /// References read on the reference topic since the last step, from any publisher
    /// (the inverter's own included); only experiment ones
    /// ([`MotorReference::EXPERIMENT_SETPOINT_ID`]) count.
    pub references: &'a [MotorReference],
    /// The newest sensor sample, if one arrived since the last step.
    pub sample: Option<&'a SensorSample>,
    /// The host's `CLOCK_MONOTONIC` now, ns (times the status re-offer).
    pub now_ns: u64,
}

/// What to do for subscribers that connected late to the status topic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StatusReoffer {
    /// No setpoint answered yet: publish this status of the initial (or resumed)
    /// setpoint. `stamp_ns` is 0: stamp it when publishing.
    Publish(SetpointStatus),
    /// The last answer is in the publisher's history: let new subscribers connect.
    RefreshConnections,
}

/// What happened in a step, for the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InverterEvent {
    /// The configured initial stiffness is infeasible on this rig; a feasible one is held.
    InitialStiffnessClamped(InitialClamp),
    /// An experiment publishes the motor references: the inverter stands aside.
    StandingAside,
    /// The experiment stopped: the inverter continues from its last reference.
    ExperimentOver,
    /// A setpoint was accepted.
    Accepted(JointSetpoint),
    /// A setpoint was rejected; the previous one stays.
    Rejected {
        /// The [`JointSetpoint::id`].
        setpoint_id: u64,
        /// Why.
        error: InversionError,
    },
    /// The first sample found the joint held taut: its angle and stiffness are kept.
    ResumedHeldJoint {
        /// The setpoint taken over (joint angle rad, stiffness N m/rad).
        setpoint: JointTarget,
        /// Where the motors are, rad.
        motors: MotorAngles,
    },
    /// The first sample found the joint not held: move from the motors to the setpoint.
    StartingFromMeasured {
        /// Where the motors are, rad.
        motors: MotorAngles,
    },
    /// The motors stayed far from their reference: a smooth way back was planned.
    ReplannedFromFar {
        /// Where the motors are, rad.
        motors: MotorAngles,
    },
    /// vsj-io re-enabled the motors away from the reference: the way to the setpoint was
    /// planned again from where they are.
    ReplannedAtReenable {
        /// Where the motors are, rad.
        motors: MotorAngles,
    },
}

impl InverterEvent {
    /// Whether the event is logged as a warning (else as information).
    pub fn is_warning(&self) -> bool {
        matches!(
            self,
            InverterEvent::InitialStiffnessClamped(_)
                | InverterEvent::Rejected { .. }
                | InverterEvent::ReplannedFromFar { .. }
        )
    }
}

/// The log line of each event.
impl fmt::Display for InverterEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InverterEvent::InitialStiffnessClamped(c) => write!(
                f,
                "initial setpoint: {:.3} N m/rad is infeasible at {:.2} deg on this rig (feasible {:.3}..{:.3} N m/rad): \
                 holding {:.3} N m/rad instead (set [initial] in the inverter file)",
                c.configured.stiffness,
                c.configured.theta_j.to_degrees(),
                c.range.min,
                c.range.max,
                c.held_stiffness
            ),
            InverterEvent::StandingAside => f.write_str("an experiment publishes the motor references: standing aside"),
            InverterEvent::ExperimentOver => f.write_str("experiment over: continuing from its last reference"),
            InverterEvent::Accepted(sp) => write!(
                f,
                "setpoint {}: {:.2} deg, {:.3} N m/rad, tau_e {:.3} N m: accepted",
                sp.id,
                sp.theta_j.to_degrees(),
                sp.stiffness,
                sp.tau_e
            ),
            InverterEvent::Rejected { setpoint_id, error } => write!(f, "setpoint {setpoint_id} rejected: {error}"),
            InverterEvent::ResumedHeldJoint { setpoint, motors } => write!(
                f,
                "resuming a held joint: {:.2} deg, {:.3} N m/rad, motors at ({:.2}, {:.2}) rad",
                setpoint.theta_j.to_degrees(),
                setpoint.stiffness,
                motors.theta_a,
                motors.theta_b
            ),
            InverterEvent::StartingFromMeasured { motors } => write!(
                f,
                "starting from the measured motor angles ({:.1}, {:.1}) rad",
                motors.theta_a, motors.theta_b
            ),
            InverterEvent::ReplannedFromFar { motors } => write!(
                f,
                "motors far from their reference ({:.1}, {:.1}) rad: moving back smoothly",
                motors.theta_a, motors.theta_b
            ),
            InverterEvent::ReplannedAtReenable { motors } => write!(
                f,
                "re-enabled with the motors at ({:.3}, {:.3}) rad: planning from there to the setpoint",
                motors.theta_a, motors.theta_b
            ),
        }
    }
}

/// What a step asks the plumbing to publish and log.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CycleOutput {
    /// The answers to this step's new setpoints, in order. `stamp_ns` is 0: stamp each
    /// when publishing.
    pub statuses: Vec<SetpointStatus>,
    /// The status re-offer due in this step, if any.
    pub reoffer: Option<StatusReoffer>,
    /// The motor reference of this sensor cycle: `None` without a new sample, or while
    /// an experiment publishes the references. `stamp_ns` is 0: stamp it when publishing.
    pub reference: Option<MotorReference>,
    /// What happened, in order, for the log.
    pub events: Vec<InverterEvent>,
}

/// The inverter's decision state, stepped once per wake-up. Pure: no bus, no clock.
#[derive(Debug, Clone)]
pub struct InverterCore {
    tracker: SetpointTracker,
    gate: ExperimentGate,
    joint: JointModel,
    /// Minimum string tension kept on each side, N (the held-joint test at start-up).
    min_tension_n: f64,
    /// Setpoints received while an experiment runs, answered when it ends.
    deferred: Vec<JointSetpoint>,
    standing_aside: bool,
    /// `seq` of the newest sensor sample.
    last_seq: u64,
    /// Measured joint angle of the newest sensor sample, rad.
    last_theta_j: f64,
    /// Rig time of the newest sensor sample, us.
    now_us: u64,
    /// Id of the last setpoint answered (a history replay of it is not answered again).
    last_setpoint_id: Option<u64>,
    /// Whether the start-up decision (resume a held joint or start from the motors) is made.
    startup_done: bool,
    /// Consecutive cycles with the motors far from the reference.
    far_cycles: u32,
    /// The last sample said vsj-io is re-enabling (hold law).
    reenabling: bool,
    /// The last status published (re-offered to late subscribers).
    last_status: SetpointStatus,
    /// Host clock at the last re-offer, ns.
    last_offer_ns: u64,
}

impl InverterCore {
    /// A core for `rig` with `cfg`, created at host time `now_ns` (`CLOCK_MONOTONIC`, ns;
    /// the first status re-offer is due [`REOFFER_PERIOD_NS`] later).
    ///
    /// # Errors
    /// As [`SetpointTracker::new`].
    pub fn new(rig: &RigParams, cfg: &InverterConfig, now_ns: u64) -> Result<InverterCore, InverterError> {
        Ok(InverterCore {
            tracker: SetpointTracker::new(rig, cfg)?,
            gate: ExperimentGate::default(),
            joint: rig.joint(),
            min_tension_n: cfg.min_tension_n,
            deferred: Vec::new(),
            standing_aside: false,
            last_seq: 0,
            last_theta_j: 0.0,
            now_us: 0,
            last_setpoint_id: None,
            startup_done: false,
            far_cycles: 0,
            reenabling: false,
            last_status: SetpointStatus::default(),
            last_offer_ns: now_ns,
        })
    }

    /// What construction has to report before the first step: the initial stiffness
    /// clamped to this rig, if it was.
    pub fn startup_event(&self) -> Option<InverterEvent> {
        self.tracker.initial_clamp().map(InverterEvent::InitialStiffnessClamped)
    }

    /// The setpoint tracker (the accepted setpoint, the inversion model and limits).
    pub fn tracker(&self) -> &SetpointTracker {
        &self.tracker
    }

    /// Whether an experiment publishes the motor references and the inverter stands aside.
    pub fn standing_aside(&self) -> bool {
        self.standing_aside
    }

    /// One step: note experiment references, answer new setpoints (or defer them while an
    /// experiment runs), re-offer the status when due, and compute the reference of the
    /// new sensor sample.
    pub fn step(&mut self, input: CycleInput<'_>) -> CycleOutput {
        let mut out = CycleOutput::default();
        for r in input.references {
            self.gate.observe(r);
        }
        // The gate at the newest sensor cycle: the cycle an experiment hands back in is the
        // one the inverter resumes from the experiment's last reference and publishes again.
        let (seq, theta_j) = input
            .sample
            .map_or((self.last_seq, self.last_theta_j), |s| (s.seq, s.theta_j));
        let experiment = self.gate.poll(seq);
        let mut pending = input.setpoints.to_vec();
        match experiment {
            Experiment::Idle => {}
            // Setpoints wait until the experiment ends.
            Experiment::Running => {
                if !self.standing_aside {
                    self.standing_aside = true;
                    out.events.push(InverterEvent::StandingAside);
                }
                self.deferred.append(&mut pending);
            }
            Experiment::Ended(angles) => {
                self.standing_aside = false;
                self.tracker.resume(angles, theta_j);
                out.events.push(InverterEvent::ExperimentOver);
                pending.splice(0..0, self.deferred.drain(..));
            }
        }
        for sp in pending {
            self.answer(sp, &mut out);
        }
        out.reoffer = self.reoffer(input.now_ns);
        if let Some(s) = input.sample {
            let aside = experiment == Experiment::Running;
            out.reference = self.cycle(s, aside, &mut out.events);
        }
        out
    }

    /// Answer one setpoint, unless it is a replay of the last one answered.
    fn answer(&mut self, sp: JointSetpoint, out: &mut CycleOutput) {
        if self.last_setpoint_id == Some(sp.id) {
            return; // history replay of one we already answered
        }
        self.last_setpoint_id = Some(sp.id);
        let target = JointTarget {
            theta_j: sp.theta_j,
            stiffness: sp.stiffness,
            tau_e: sp.tau_e,
        };
        let result = self.tracker.request(target, self.now_us);
        out.events.push(match result {
            Ok(_) => InverterEvent::Accepted(sp),
            Err(error) => InverterEvent::Rejected {
                setpoint_id: sp.id,
                error,
            },
        });
        self.last_status = status_for(&self.tracker, &sp, &result);
        out.statuses.push(self.last_status);
    }

    /// A late subscriber (`vsj status`, the dashboard) gets the current setpoint: re-offer
    /// the last status a few times a second (iceoryx2 delivers history on connection
    /// updates only).
    fn reoffer(&mut self, now_ns: u64) -> Option<StatusReoffer> {
        if now_ns.saturating_sub(self.last_offer_ns) < REOFFER_PERIOD_NS {
            return None;
        }
        self.last_offer_ns = now_ns;
        if self.last_status.setpoint_id == 0 {
            self.last_status = status_of_accepted(&self.tracker);
            Some(StatusReoffer::Publish(self.last_status))
        } else {
            Some(StatusReoffer::RefreshConnections)
        }
    }

    /// The sensor-cycle part: start-up, far re-plan, and the reference of sample `s`, or
    /// none while an experiment publishes the references (`aside`).
    fn cycle(&mut self, s: &SensorSample, aside: bool, events: &mut Vec<InverterEvent>) -> Option<MotorReference> {
        self.now_us = s.rig_time_us;
        (self.last_seq, self.last_theta_j) = (s.seq, s.theta_j);
        if aside {
            self.startup_done = true;
            return None; // the experiment publishes the references
        }
        let measured = MotorAngles {
            theta_a: s.theta_a,
            theta_b: s.theta_b,
        };
        if !self.startup_done {
            self.startup_done = true;
            events.push(self.start_up(s, measured));
        }
        // While vsj-io holds the motors itself (re-enabling after an outage, an E-stop, a
        // sensor fault; an end stop) or keeps them off, the reference stays where the
        // motors are: the controller takes over from there (bumpless), and the way to the
        // setpoint is planned again from the measured angles once it drives.
        let held = s.has_io_flag(SensorSample::REENABLING) || s.has_io_flag(SensorSample::MOTORS_HELD_OFF);
        if held && self.tracker.started() {
            self.reenabling = true;
            self.far_cycles = 0;
            return Some(self.reference_message(s, measured, (0.0, 0.0)));
        }
        if std::mem::take(&mut self.reenabling) && self.tracker.replan_from(self.now_us, measured) {
            events.push(InverterEvent::ReplannedAtReenable { motors: measured });
        }
        // Far from the reference for FAR_CYCLES cycles in a row (and the motors enabled):
        // re-plan.
        if self.tracker.started()
            && s.has_io_flag(SensorSample::MOTORS_ENABLED)
            && !s.has_io_flag(SensorSample::HOLD_ACTIVE)
        {
            self.far_cycles = if self.tracker.is_far(measured) {
                self.far_cycles + 1
            } else {
                0
            };
            if self.far_cycles >= FAR_CYCLES && self.tracker.replan_if_far(self.now_us, measured) {
                self.far_cycles = 0;
                events.push(InverterEvent::ReplannedFromFar { motors: measured });
            }
        }
        let (angles, omega_a, omega_b) = self.tracker.reference(self.now_us, measured);
        Some(self.reference_message(s, angles, (omega_a, omega_b)))
    }

    /// The motor reference of sample `s`: `angles` (rad) moving at `omega` (rad/s), with
    /// the feed-forward of the static load torque at them (eq. 6 at p of the measured
    /// joint angle, or of the accepted one when the measurement is not finite).
    fn reference_message(&self, s: &SensorSample, angles: MotorAngles, omega: (f64, f64)) -> MotorReference {
        let theta_j = if s.theta_j.is_finite() {
            s.theta_j
        } else {
            self.tracker.accepted().theta_j
        };
        let (pa, pb) = self.joint.lengths(theta_j);
        MotorReference {
            seq: s.seq,
            stamp_ns: 0,
            setpoint_id: self.last_setpoint_id.unwrap_or(0),
            theta_a_ref: angles.theta_a,
            theta_b_ref: angles.theta_b,
            omega_a_ref: omega.0,
            omega_b_ref: omega.1,
            tau_ff_a: self.joint.strings.torque(angles.theta_a, pa),
            tau_ff_b: self.joint.strings.torque(angles.theta_b, pb),
        }
    }

    /// The first sample outside an experiment: a joint held taut (motors enabled, both
    /// strings above the tension margin) is taken over where it is; otherwise the
    /// tracker moves from the measured motor angles to the accepted setpoint.
    fn start_up(&mut self, s: &SensorSample, measured: MotorAngles) -> InverterEvent {
        let taut = self.min_tension_n.max(1.0);
        let held = s.has_io_flag(SensorSample::MOTORS_ENABLED) && s.force_a > taut && s.force_b > taut;
        if held {
            self.tracker.resume(measured, s.theta_j);
            InverterEvent::ResumedHeldJoint {
                setpoint: self.tracker.accepted(),
                motors: measured,
            }
        } else {
            InverterEvent::StartingFromMeasured { motors: measured }
        }
    }
}
