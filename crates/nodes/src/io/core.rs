//! vsj-io's decisions, apart from the port and the bus: the sample a frame becomes, which
//! controller is obeyed and when a new one takes over, the hold law when no command came
//! in time, the torque limit, the disable that answers a disarmed frame (the re-arm
//! handshake, `docs/protocol.md` section 12), and the stop. [`IoCycle`] is pure: the
//! caller reads the port, publishes the sample, waits for the command and writes the
//! frame; the tests in `crates/nodes/tests/io_cycle.rs` drive it without processes.

use std::time::Duration;

use vsj_bus::{ActivateRequest, ActivateResponse, SafetyState, SensorSample, TorqueCommand};
use vsj_model::{Calibration, HoldLaw, JointModel, RigParams};
use vsj_wire::{CommandFrame, EnableFlags, Header, SensorFrame, StatusFlags};

use super::convert::SampleConverter;
use super::safety::{ArmOutcome, Drive, FrameVerdict, SafetyConfig, SafetyCounters, SafetyEvent, SafetyPolicy};

/// The hold law: each motor held at `target` (rad) by a torque-limited PD plus the load
/// torque the strings put on it (N m), computed from the measured force.
pub fn hold_torque(law: &HoldLaw, target: f64, theta: f64, omega: f64, load_torque: f64) -> f64 {
    let ff = if load_torque.is_finite() { load_torque } else { 0.0 };
    let t = ff + law.kp * (target - theta) - law.kd * omega;
    if t.is_finite() {
        t.clamp(-law.torque_limit_nm, law.torque_limit_nm)
    } else {
        0.0
    }
}

/// Static load torque of one motor from its measured string force: eqs. (6)/(7) give
/// `tau_L / F_L = theta r^2 / p`.
pub fn load_torque_from_force(joint: &JointModel, force: f64, theta: f64, p: f64) -> f64 {
    if force <= 0.0 || p <= 0.0 {
        return 0.0;
    }
    let r = joint.strings.radius_m;
    force * theta * r * r / p
}

/// Which controller vsj-io obeys, and which others are ready to take over.
#[derive(Debug, Clone, Default)]
pub(crate) struct Arbiter {
    active: u64,
    /// (controller id, seq of its latest command) of recent non-active controllers.
    standby: Vec<(u64, u64)>,
    consecutive_misses: u64,
    /// The first cycle of the active controller (0: none yet).
    active_since_seq: u64,
}

impl Arbiter {
    /// Misses in a row after which the active controller is reported lost.
    pub(crate) const LOST_AFTER: u64 = 20;
    /// A standby controller counts as ready if it answered one of the last few cycles.
    const READY_WITHIN: u64 = 5;
    /// Cycles after a hand-over during which vsj-io polls for the new controller's
    /// command up to the deadline.
    pub(crate) const HANDOVER_CYCLES: u64 = 3;

    pub(crate) fn note_standby(&mut self, id: u64, seq: u64) {
        match self.standby.iter_mut().find(|(i, _)| *i == id) {
            Some(e) => e.1 = e.1.max(seq),
            None => {
                if self.standby.len() >= 16 {
                    self.standby.remove(0);
                }
                self.standby.push((id, seq));
            }
        }
    }

    pub(crate) fn is_ready(&self, id: u64, current_seq: u64) -> bool {
        self.standby
            .iter()
            .any(|&(i, s)| i == id && current_seq.saturating_sub(s) <= Self::READY_WITHIN)
    }

    /// Whether `seq` is one of the first cycles of the active controller: it may still
    /// be waking by events beside the loop's core (a standby controller does), so its
    /// first answers come later than the usual ones.
    fn in_handover(&self, seq: u64) -> bool {
        self.active != 0 && seq >= self.active_since_seq && seq < self.active_since_seq + Self::HANDOVER_CYCLES
    }

    fn controller_lost(&self) -> bool {
        self.active != 0 && self.consecutive_misses >= Self::LOST_AFTER
    }
}

/// Per-motor hold state.
#[derive(Debug, Clone, Copy, Default)]
struct Hold {
    active: bool,
    target_a: f64,
    target_b: f64,
}

/// The cycle between [`IoCycle::begin`] and [`IoCycle::end`].
#[derive(Debug, Clone, Copy)]
struct OpenCycle {
    header: Header,
    sample: SensorSample,
    disarmed: bool,
    verdict: FrameVerdict,
}

/// What a sensor frame starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleStart {
    /// The sample to publish.
    pub sample: SensorSample,
    /// Whether to read the controllers' commands for this cycle (not for a disarmed
    /// frame or while stopping). With no active controller yet the commands are only
    /// read, not waited for: they show which controllers stand by.
    pub await_command: bool,
    /// Whether the active controller's command drives the motors in this cycle (the
    /// safety policy lets it): only then is it waited for; otherwise commands are only
    /// read (they show which controllers stand by).
    pub controller_drives: bool,
    /// Wait for it until then: the frame's arrival plus the command deadline,
    /// `CLOCK_MONOTONIC` ns.
    pub deadline_ns: u64,
    /// Whether this is one of the first cycles of a newly active controller (its first
    /// answers may come late: poll for them up to the deadline).
    pub in_handover: bool,
}

/// What a cycle ends with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleEnd {
    /// The frame's header (its own seq; the rig time of the frame it answers).
    pub header: Header,
    /// The command to send.
    pub frame: CommandFrame,
    /// The torques sent, N m (zero for a disable).
    pub torques: (f64, f64),
    /// The hold law set the torques (no usable command came).
    pub hold: bool,
    /// The active controller missed this cycle's deadline.
    pub missed: bool,
    /// The hold engaged in this cycle (it was not active before).
    pub hold_engaged: bool,
    /// Whether to send the frame. An enable answering a frame older than one period on
    /// the rig's clock is not sent (the rig keeps its last command; a newer frame is due).
    pub send: bool,
}

/// An activation request's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Activation {
    /// The answer to send.
    pub response: ActivateResponse,
    /// `(previous controller, 0 for none)` when the active controller changed; the new
    /// one is obeyed from `response.switched_at_seq`.
    pub switched_from: Option<u64>,
}

/// vsj-io's state between frames: see the module docs.
#[derive(Debug, Clone)]
pub struct IoCycle {
    joint: JointModel,
    cal: Calibration,
    hold_law: HoldLaw,
    torque_max: f64,
    deadline_ns: u64,
    converter: SampleConverter,
    hold: Hold,
    arbiter: Arbiter,
    applied: (f64, f64),
    cmd_seq: u32,
    /// Disable frames left to send before vsj-io exits (`None`: not stopping).
    stopping: Option<u32>,
    open: Option<OpenCycle>,
    frames: u64,
    deadline_misses: u64,
    safety: SafetyPolicy,
}

impl IoCycle {
    /// vsj-io for `rig`, waiting `deadline` after a frame's arrival for the command.
    pub fn new(rig: &RigParams, deadline: Duration) -> IoCycle {
        IoCycle {
            joint: rig.joint(),
            cal: rig.calibration,
            hold_law: rig.io.hold,
            torque_max: rig.motor.torque_max_nm,
            deadline_ns: u64::try_from(deadline.as_nanos()).unwrap_or(u64::MAX),
            converter: SampleConverter::new(rig.calibration),
            hold: Hold::default(),
            arbiter: Arbiter::default(),
            applied: (0.0, 0.0),
            cmd_seq: 0,
            stopping: None,
            open: None,
            frames: 0,
            deadline_misses: 0,
            safety: SafetyPolicy::new(SafetyConfig::from_rig(rig)),
        }
    }

    /// Decides frame (`header`, `body`) by the safety policy and converts it.
    fn judge_and_convert(
        &mut self,
        header: &Header,
        body: &SensorFrame,
        host_rx_ns: u64,
    ) -> (SensorSample, FrameVerdict) {
        let verdict = self.safety.on_frame(header, body.status, host_rx_ns);
        if verdict.rig_restarted {
            self.converter.new_rig_epoch();
            self.hold.active = false;
        }
        if verdict.hold_restart {
            // The hold law re-enables from the measured state.
            self.hold.active = false;
        }
        let mut sample = self.converter.convert(header, body, host_rx_ns);
        if body.status.contains(StatusFlags::SENSOR_FAULT) {
            // Bogus readings must not reach the velocities of the next valid frames.
            self.converter.reset();
        }
        sample.io_flags |= verdict.io_flags;
        if self.hold.active {
            sample.io_flags |= SensorSample::HOLD_ACTIVE;
        }
        if self.arbiter.controller_lost() {
            sample.io_flags |= SensorSample::CONTROLLER_LOST;
        }
        sample.torque_a = self.applied.0;
        sample.torque_b = self.applied.1;
        sample.controller_id = self.arbiter.active;
        self.frames += 1;
        (sample, verdict)
    }

    /// A frame that is published but not answered: an older frame of those read together
    /// (only the newest is answered). Its sample is flagged [`SensorSample::STALE`].
    pub fn skip(&mut self, header: &Header, body: &SensorFrame, host_rx_ns: u64) -> SensorSample {
        let (mut sample, _) = self.judge_and_convert(header, body, host_rx_ns);
        sample.io_flags |= SensorSample::STALE;
        self.safety.note_stale();
        sample
    }

    /// Starts the cycle of sensor frame (`header`, `body`) that arrived at `host_rx_ns`.
    pub fn begin(&mut self, header: &Header, body: &SensorFrame, host_rx_ns: u64) -> CycleStart {
        let (sample, verdict) = self.judge_and_convert(header, body, host_rx_ns);
        let disarmed = body.status.contains(StatusFlags::DISARMED);
        self.open = Some(OpenCycle {
            header: *header,
            sample,
            disarmed,
            verdict,
        });
        CycleStart {
            sample,
            await_command: !disarmed && self.stopping.is_none(),
            controller_drives: matches!(verdict.drive, Drive::Controller | Drive::Limited(_))
                && !disarmed
                && self.stopping.is_none(),
            deadline_ns: host_rx_ns.saturating_add(self.deadline_ns),
            in_handover: self.arbiter.in_handover(sample.seq),
        }
    }

    /// Offers a command read from the bus during the open cycle: `true` if it is the
    /// active controller's answer to this cycle. A command of another controller marks
    /// that one as standby (ready to take over); any other is ignored.
    pub fn offer(&mut self, c: &TorqueCommand) -> bool {
        let seq = self.open.map_or(0, |o| o.sample.seq);
        if c.controller_id == self.arbiter.active && self.arbiter.active != 0 {
            c.seq == seq && seq != 0
        } else {
            self.arbiter.note_standby(c.controller_id, c.seq);
            false
        }
    }

    /// Ends the open cycle with the active controller's `command`, if one came in time
    /// (`None`: the deadline passed). A command with a torque that is not finite counts
    /// as none. Returns `None` when no cycle is open.
    pub fn end(&mut self, command: Option<TorqueCommand>) -> Option<CycleEnd> {
        self.end_with(command, false)
    }

    /// [`IoCycle::end`], told whether a newer frame is already waiting in the port. Then
    /// no enable is sent for this one (it is at least one period old on a rig that keeps
    /// its clock; the newer frame is answered next): the rig keeps its last command.
    pub fn end_with(&mut self, command: Option<TorqueCommand>, newer_frame_waiting: bool) -> Option<CycleEnd> {
        let OpenCycle {
            header,
            sample,
            disarmed,
            verdict,
        } = self.open.take()?;
        let stopping = self.stopping.is_some();
        let drive = if disarmed || stopping {
            Drive::Off
        } else {
            verdict.drive
        };
        let mut end = CycleEnd {
            header: Header::command(self.cmd_seq.wrapping_add(1), header.time_us),
            frame: CommandFrame::disable(header.seq),
            torques: (0.0, 0.0),
            hold: false,
            missed: false,
            hold_engaged: false,
            send: true,
        };
        let usable = command.filter(|c| c.torque_a.is_finite() && c.torque_b.is_finite() && c.seq == sample.seq);
        let limit = match drive {
            Drive::Limited(l) => l.min(self.torque_max),
            _ => self.torque_max,
        };
        let (ta, tb) = match (drive, usable) {
            (Drive::Freeze(a, b), _) => {
                self.hold.active = false;
                (a, b)
            }
            (Drive::Off, _) => (0.0, 0.0),
            (Drive::Hold, _) => self.hold_cycle(&sample, &mut end),
            (Drive::Controller | Drive::Limited(_), Some(c)) => {
                self.hold.active = false;
                self.arbiter.consecutive_misses = 0;
                (c.torque_a, c.torque_b)
            }
            (Drive::Controller | Drive::Limited(_), None) => {
                if self.arbiter.active != 0 {
                    end.missed = true;
                    self.deadline_misses += 1;
                    self.arbiter.consecutive_misses += 1;
                }
                self.hold_cycle(&sample, &mut end)
            }
        };
        let (ta, tb) = (ta.clamp(-limit, limit), tb.clamp(-limit, limit));
        if drive == Drive::Off {
            // Answer a DISARMED frame with a disable: that re-arms the rig (protocol 12).
            // A disable is always sent, however old its frame: it is always safe.
            self.hold.active = true;
            self.applied = (0.0, 0.0);
        } else if newer_frame_waiting {
            // A newer frame is in: this one is stale, no enable answers it. The rig keeps
            // applying the last command; the newer frame is answered next.
            end.send = false;
            end.hold = false;
            end.missed = false;
            self.safety.note_late_answer();
            if let Some(left) = self.stopping.as_mut() {
                *left = left.saturating_sub(1);
            }
            return Some(end);
        } else {
            self.applied = (ta, tb);
            end.torques = (ta, tb);
            end.frame = CommandFrame {
                answers_seq: header.seq,
                torque_a_raw: self.cal.torque_counts(ta),
                torque_b_raw: self.cal.torque_counts(tb),
                enable: EnableFlags::BOTH,
            };
        }
        self.safety.note_applied(self.applied);
        self.cmd_seq = self.cmd_seq.wrapping_add(1);
        if let Some(left) = self.stopping.as_mut() {
            *left = left.saturating_sub(1);
        }
        Some(end)
    }

    /// A cycle of the hold law: engages it at the measured angles if it is not on yet,
    /// and returns its torques (N m).
    fn hold_cycle(&mut self, sample: &SensorSample, end: &mut CycleEnd) -> (f64, f64) {
        end.hold = true;
        if !self.hold.active {
            self.hold = Hold {
                active: true,
                target_a: sample.theta_a,
                target_b: sample.theta_b,
            };
            end.hold_engaged = true;
        }
        self.hold_torques(sample)
    }

    /// The hold law's torques for `s`, each motor held at its hold target.
    fn hold_torques(&self, s: &SensorSample) -> (f64, f64) {
        let (pa, pb) = self.joint.lengths(s.theta_j);
        let ffa = load_torque_from_force(&self.joint, s.force_a, s.theta_a, pa);
        let ffb = load_torque_from_force(&self.joint, s.force_b, s.theta_b, pb);
        (
            hold_torque(&self.hold_law, self.hold.target_a, s.theta_a, s.omega_a, ffa),
            hold_torque(&self.hold_law, self.hold.target_b, s.theta_b, s.omega_b, ffb),
        )
    }

    /// Serves an activation request for `controller_id` at the boundary after cycle
    /// `current_seq`: a standby controller that answered one of the last few cycles
    /// becomes active from the next cycle; an unknown or silent one is refused.
    pub fn activate(&mut self, controller_id: u64, current_seq: u64) -> Activation {
        let mut response = ActivateResponse {
            active_controller_id: self.arbiter.active,
            switched_at_seq: current_seq + 1,
            ..ActivateResponse::default()
        };
        let mut switched_from = None;
        if controller_id == ActivateRequest::OPERATOR_ARM {
            let (accepted, reason) = match self.safety.operator_arm() {
                ArmOutcome::Armed => (1, ActivateResponse::ARMED),
                ArmOutcome::NotRequired => (1, ActivateResponse::ARM_NOT_REQUIRED),
                ArmOutcome::EstopActive => (0, ActivateResponse::ESTOP_ACTIVE),
            };
            response.accepted = accepted;
            response.reason = reason;
        } else if controller_id == 0 {
            response.reason = ActivateResponse::INVALID_ID;
        } else if controller_id == self.arbiter.active {
            response.accepted = 1;
        } else if !self.arbiter.is_ready(controller_id, current_seq) {
            response.reason = ActivateResponse::NOT_READY;
        } else {
            switched_from = Some(self.arbiter.active);
            self.arbiter.active = controller_id;
            self.arbiter.active_since_seq = current_seq + 1;
            self.arbiter.consecutive_misses = 0;
            response.accepted = 1;
            response.active_controller_id = controller_id;
        }
        Activation {
            response,
            switched_from,
        }
    }

    /// Starts the stop: the next `frames` frames are answered with disables.
    pub fn stop(&mut self, frames: u32) {
        if self.stopping.is_none() {
            self.stopping = Some(frames);
        }
        self.safety.stop();
    }

    /// Whether the stop is under way.
    pub fn is_stopping(&self) -> bool {
        self.stopping.is_some()
    }

    /// Whether every disable of the stop has been sent.
    pub fn stop_done(&self) -> bool {
        self.stopping == Some(0)
    }

    /// A new connection to the rig (or the old one lost): velocity history and the hold
    /// target are forgotten; positions are read anew.
    pub fn reset_link(&mut self) {
        self.converter.reset();
        self.hold.active = false;
        self.open = None;
        self.safety.new_link();
    }

    /// The safety policy's state at the last frame.
    pub fn safety_state(&self) -> SafetyState {
        self.safety.state()
    }

    /// The safety policy's link counters.
    pub fn safety_counters(&self) -> SafetyCounters {
        self.safety.counters()
    }

    /// The rig's frame rate measured on its own clock, Hz.
    pub fn measured_rate_hz(&self) -> Option<f64> {
        self.safety.measured_rate_hz()
    }

    /// The safety events since the last call (each to be logged once).
    pub fn drain_safety_events(&mut self) -> impl Iterator<Item = SafetyEvent> + '_ {
        self.safety.drain_events()
    }

    /// The controller obeyed (0: none yet).
    pub fn active_controller(&self) -> u64 {
        self.arbiter.active
    }

    /// Whether the hold law is applied.
    pub fn hold_active(&self) -> bool {
        self.hold.active
    }

    /// Sensor frames handled.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Cycles whose active controller missed the deadline.
    pub fn deadline_misses(&self) -> u64 {
        self.deadline_misses
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hold_law_is_limited_and_never_zero_under_load() {
        let law = HoldLaw {
            kp: 1.0,
            kd: 0.004,
            torque_limit_nm: 0.8,
        };
        assert!((hold_torque(&law, 500.0, 500.0, 0.0, 0.3) - 0.3).abs() < 1e-12);
        assert_eq!(hold_torque(&law, 600.0, 500.0, 0.0, 0.3), 0.8);
        assert_eq!(hold_torque(&law, 0.0, 500.0, 0.0, 0.3), -0.8);
        assert_eq!(hold_torque(&law, 500.0, f64::NAN, 0.0, 0.3), 0.0);
    }

    #[test]
    fn load_torque_from_force_matches_the_model() {
        let rig = RigParams::from_toml_str(include_str!("../../../../config/rig.toml"), "rig.toml".as_ref()).unwrap();
        let j = rig.joint();
        let s = j.strings.state(560.0, 0.05);
        let t = load_torque_from_force(&j, s.force, 560.0, 0.05);
        assert!((t - s.torque).abs() < 1e-12);
    }

    #[test]
    fn arbiter_readiness_needs_a_recent_command() {
        let mut a = Arbiter::default();
        a.note_standby(7, 100);
        assert!(a.is_ready(7, 103));
        assert!(!a.is_ready(7, 110));
        assert!(!a.is_ready(8, 100));
    }
}
