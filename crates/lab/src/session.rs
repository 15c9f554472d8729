//! The bus session an experiment runs in: sensor samples in; setpoints, the simulator's
//! external torque and experiment references out; and leaving the rig safe.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use vsj_bus::client::SetpointClient;
use vsj_bus::{
    Bus, CycleWaiter, ExternalTorque, Instance, MotorReference, Publisher, SensorSample, SetpointReason,
    SetpointStatus, SimTruth, Subscriber, TorqueCommand, WaitMode, WaitOutcome, WaitPolicy, WaitSource, Waited, Waiter,
    monotonic_ns,
};
use vsj_control::{ExactInverter, MotorAngles};
use vsj_model::RigParams;

use crate::LabError;
use crate::progress::Progress;

/// The bus node name.
const NODE: &str = "vsj-identify";

/// What to restore when an experiment stops early.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Hold {
    /// Nothing commanded yet.
    Nothing,
    /// This setpoint.
    At { theta_j: f64, stiffness: f64 },
    /// The joint where it is, at this stiffness.
    Here { stiffness: f64 },
}

/// Motor references an experiment publishes at every step in the inverter's place,
/// from its own model (`vsj calibrate --verify`: the calibrated one), ramped in
/// linearly from where the references were.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ModelHold {
    from: MotorAngles,
    to: MotorAngles,
    start: Instant,
    ramp: Duration,
}

impl ModelHold {
    pub(crate) fn ramp(from: MotorAngles, to: MotorAngles, ramp: Duration) -> ModelHold {
        ModelHold {
            from,
            to,
            start: Instant::now(),
            ramp,
        }
    }

    /// Whether the ramp is over.
    pub(crate) fn arrived(&self) -> bool {
        self.start.elapsed() >= self.ramp
    }

    /// The reference now, rad, and its rate, rad/s.
    fn now(&self) -> (MotorAngles, (f64, f64)) {
        let ramp = self.ramp.as_secs_f64().max(1e-3);
        let u = (self.start.elapsed().as_secs_f64() / ramp).min(1.0);
        let (da, db) = (self.to.theta_a - self.from.theta_a, self.to.theta_b - self.from.theta_b);
        let angles = MotorAngles {
            theta_a: self.from.theta_a + u * da,
            theta_b: self.from.theta_b + u * db,
        };
        let omega = if u < 1.0 { (da / ramp, db / ramp) } else { (0.0, 0.0) };
        (angles, omega)
    }
}

/// New samples from one wake-up.
#[derive(Debug, Default)]
pub(crate) struct Batch {
    pub(crate) sensors: Vec<SensorSample>,
    pub(crate) truths: Vec<SimTruth>,
}

/// Everything recorded during an experiment.
#[derive(Debug, Default)]
pub(crate) struct Recording {
    pub(crate) sensors: Vec<SensorSample>,
    pub(crate) truths: Vec<SimTruth>,
    /// The external torque commanded when each sensor sample arrived, N m.
    pub(crate) tau_cmd: Vec<f64>,
}

impl Recording {
    pub(crate) fn push(&mut self, b: &Batch, tau: f64) {
        self.sensors.extend_from_slice(&b.sensors);
        self.tau_cmd.extend(std::iter::repeat_n(tau, b.sensors.len()));
        self.truths.extend_from_slice(&b.truths);
    }
}

/// The controller's command for one cycle (or a later one), as a [`WaitSource`]; every
/// command of that controller seen meanwhile goes into `log` as (seq, sent_ns).
struct Answer<'a> {
    commands: &'a Subscriber<TorqueCommand>,
    waiter: &'a mut Waiter,
    controller_id: u64,
    seq: u64,
    log: &'a mut Vec<(u64, u64)>,
}

impl WaitSource for Answer<'_> {
    type Item = ();
    type Error = LabError;

    fn take(&mut self) -> Result<Option<()>, LabError> {
        let mut seen = false;
        let (id, seq, log) = (self.controller_id, self.seq, &mut *self.log);
        self.commands.drain(|c| {
            if c.controller_id == id {
                log.push((c.seq, c.sent_ns));
                if c.seq >= seq {
                    seen = true;
                }
            }
        })?;
        Ok(seen.then_some(()))
    }

    fn fds(&mut self) -> &mut [libc::pollfd] {
        self.waiter.fds_mut()
    }

    fn clear(&mut self) -> Result<(), LabError> {
        Ok(self.waiter.clear()?)
    }
}

/// A bus session on a live instance: what every experiment runs in.
pub struct Lab {
    /// The node: kept alive for the ports.
    _bus: Bus,
    pub(crate) instance: Instance,
    sensors: Subscriber<SensorSample>,
    truth: Subscriber<SimTruth>,
    status: Subscriber<SetpointStatus>,
    refs: Subscriber<MotorReference>,
    commands: Subscriber<TorqueCommand>,
    /// Wakes on torque commands.
    cmd_waiter: Waiter,
    /// Polls for the controller's answer to a cycle.
    cmd_wait: CycleWaiter,
    setpoints: SetpointClient,
    torque_pub: Publisher<ExternalTorque>,
    reference_pub: Publisher<MotorReference>,
    waiter: Waiter,
    pub(crate) rig: RigParams,
    pub(crate) inv: ExactInverter,
    /// Whether a simulator publishes its truth (external torque available).
    pub(crate) sim: bool,
    pub(crate) last: SensorSample,
    last_rx: Instant,
    /// The newest reference someone else (the inverter) published, and the sensor seq
    /// when it arrived.
    pub(crate) inverter_ref: Option<(MotorReference, u64)>,
    /// Recent setpoint statuses.
    pub(crate) statuses: VecDeque<SetpointStatus>,
    // Safety state.
    pub(crate) tau_e: f64,
    pub(crate) driving: bool,
    pub(crate) hold: Hold,
    /// References published at every step from the lab's own model, if any.
    pub(crate) model_hold: Option<ModelHold>,
}

impl Lab {
    /// Opens a session on `instance`, whose rig is `rig`; fails if no sensor samples
    /// arrive within 3 s. A simulator shows itself by publishing its truth.
    ///
    /// # Errors
    /// The bus cannot be opened, or the stack is not up.
    pub fn open(instance: &Instance, rig: RigParams) -> Result<Lab, LabError> {
        let bus = Bus::open(instance, NODE)?;
        let sensors = bus.subscriber::<SensorSample>()?;
        let truth = bus.subscriber::<SimTruth>()?;
        let status = bus.subscriber::<SetpointStatus>()?;
        let refs = bus.subscriber::<MotorReference>()?;
        let commands = bus.subscriber::<TorqueCommand>()?;
        let cmd_waiter = commands.waiter()?;
        let setpoints = SetpointClient::new(&bus)?;
        let torque_pub = bus.publisher::<ExternalTorque>()?;
        let reference_pub = bus.publisher::<MotorReference>()?;
        let mut waiter = Waiter::new()?;
        waiter.watch(&sensors)?;
        let inv = ExactInverter::new(&rig);
        let mut lab = Lab {
            _bus: bus,
            instance: instance.clone(),
            sensors,
            truth,
            status,
            refs,
            commands,
            cmd_waiter,
            cmd_wait: CycleWaiter::new(WaitPolicy::new(WaitMode::Hybrid), Duration::from_millis(1)),
            setpoints,
            torque_pub,
            reference_pub,
            waiter,
            rig,
            inv,
            sim: false,
            last: SensorSample::default(),
            last_rx: Instant::now(),
            inverter_ref: None,
            statuses: VecDeque::new(),
            tau_e: 0.0,
            driving: false,
            hold: Hold::Nothing,
            model_hold: None,
        };
        // Sensor samples must flow; a simulator shows itself by its truth.
        let t0 = Instant::now();
        let mut truths = 0;
        while t0.elapsed() < Duration::from_secs(3) {
            match lab.step_once(Duration::from_millis(100)) {
                Ok(b) => truths += b.truths.len(),
                Err(LabError::Interrupted) => return Err(LabError::Interrupted),
                Err(_) => {}
            }
            if lab.last.seq != 0 && t0.elapsed() > Duration::from_millis(300) {
                break;
            }
        }
        if lab.last.seq == 0 {
            return Err(LabError::NoSamples(instance.to_string()));
        }
        lab.sim = truths > 0;
        if lab.sim {
            // Clear any external torque a previous run may have left.
            lab.set_torque(0.0)?;
        }
        Ok(lab)
    }

    /// Whether the instance runs on the simulator (it publishes its truth).
    pub fn is_simulator(&self) -> bool {
        self.sim
    }

    /// The instance.
    pub fn instance(&self) -> &Instance {
        &self.instance
    }

    /// The rig parameters the experiments use.
    pub fn rig(&self) -> &RigParams {
        &self.rig
    }

    /// Uses `rig` from now on for the experiments' own model (the references of a
    /// [`ModelHold`], the feed-forward torques, the analysis). The stack keeps its own.
    pub(crate) fn use_rig(&mut self, rig: RigParams) {
        self.inv = ExactInverter::new(&rig);
        self.rig = rig;
    }

    /// One wait for sensor samples (at most `timeout`), then everything new.
    pub(crate) fn step_once(&mut self, timeout: Duration) -> Result<Batch, LabError> {
        if self.waiter.wait(timeout)? == WaitOutcome::Interrupted || vsj_bus::shutdown_requested() {
            return Err(LabError::Interrupted);
        }
        let mut b = Batch::default();
        self.sensors.drain(|s| b.sensors.push(s))?;
        self.truth.drain(|t| b.truths.push(t))?;
        let statuses = &mut self.statuses;
        self.status.drain(|s| {
            statuses.push_back(s);
            if statuses.len() > 64 {
                statuses.pop_front();
            }
        })?;
        let mut other = None;
        self.refs.drain(|r| {
            if r.setpoint_id != MotorReference::EXPERIMENT_SETPOINT_ID {
                other = Some(r);
            }
        })?;
        if let Some(s) = b.sensors.last() {
            self.last = *s;
            self.last_rx = Instant::now();
        }
        if let Some(r) = other {
            self.inverter_ref = Some((r, self.last.seq));
        }
        Ok(b)
    }

    /// Waits for the next sensor samples; fails if none come for 2 s. The truths of
    /// wake-ups without sensor samples are kept for the batch (the simulator publishes a
    /// frame's truth before vsj-io its sensor sample).
    pub(crate) fn step(&mut self) -> Result<Batch, LabError> {
        let mut truths = Vec::new();
        loop {
            let mut b = self.step_once(Duration::from_millis(100))?;
            truths.append(&mut b.truths);
            if !b.sensors.is_empty() {
                b.truths = truths;
                if let Some(h) = self.model_hold {
                    let (angles, omega) = h.now();
                    self.publish_reference(angles, omega)?;
                }
                return Ok(b);
            }
            if self.last_rx.elapsed() > Duration::from_secs(2) {
                return Err(LabError::SamplesStopped);
            }
        }
    }

    pub(crate) fn rig_time(&self) -> f64 {
        self.last.rig_time_us as f64 * 1e-6
    }

    pub(crate) fn set_torque(&mut self, tau_e: f64) -> Result<(), LabError> {
        self.torque_pub.publish(ExternalTorque {
            stamp_ns: monotonic_ns(),
            tau_e,
        })?;
        self.tau_e = tau_e;
        Ok(())
    }

    /// Sends a setpoint and waits for the inverter's verdict; fails if it is rejected.
    pub(crate) fn send_setpoint(&mut self, theta_j: f64, stiffness: f64) -> Result<SetpointStatus, LabError> {
        let s = self.setpoints.send(theta_j, stiffness, 0.0, Duration::from_secs(3))?;
        // The experiment's own view of the statuses (and the samples meanwhile).
        self.step()?;
        if !s.is_accepted() {
            return Err(LabError::Rejected {
                theta_j,
                stiffness,
                reason: SetpointReason::name_of(s.reason).to_string(),
                feasible_min: s.feasible_min,
                feasible_max: s.feasible_max,
            });
        }
        Ok(s)
    }

    /// Waits until the inverter's reference for setpoint `id` has stopped moving for
    /// 0.2 s and the joint angle has stayed within 0.05 deg for 0.3 s.
    pub(crate) fn wait_settled(
        &mut self,
        id: Option<u64>,
        timeout: Duration,
        progress: &mut Progress,
    ) -> Result<(), LabError> {
        let t0 = Instant::now();
        let mut window: VecDeque<(u64, f64)> = VecDeque::new();
        let mut still_since: Option<u64> = None;
        loop {
            let b = self.step()?;
            for s in &b.sensors {
                window.push_back((s.rig_time_us, s.theta_j));
            }
            let now = self.last.rig_time_us;
            while window.front().is_some_and(|&(t, _)| now - t > 300_000) {
                window.pop_front();
            }
            let ref_ok = match self.inverter_ref {
                Some((r, _)) => {
                    let ours = id.is_none_or(|id| r.setpoint_id == id);
                    let still = r.omega_a_ref == 0.0 && r.omega_b_ref == 0.0;
                    if ours && still {
                        let since = *still_since.get_or_insert(now);
                        now - since >= 200_000
                    } else {
                        still_since = None;
                        false
                    }
                }
                None => true,
            };
            let full = window.front().is_some_and(|&(t, _)| now - t >= 290_000);
            let (lo, hi) = window
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &(_, v)| {
                    (a.min(v), b.max(v))
                });
            if ref_ok && full && (hi - lo) < 0.05f64.to_radians() {
                return Ok(());
            }
            progress.tick(&format!("settling ({:.2} deg)", self.last.theta_j.to_degrees()));
            if t0.elapsed() > timeout {
                return Err(LabError::NotSettled {
                    timeout_s: timeout.as_secs_f64(),
                    moving_deg: (hi - lo).to_degrees(),
                });
            }
        }
    }

    /// The latest stiffness the inverter holds, from its status (re-offered a few times a
    /// second), else the model's at the measured angles.
    pub(crate) fn held_stiffness(&self) -> f64 {
        match self.statuses.back() {
            Some(s) if s.active_stiffness > 0.0 => s.active_stiffness,
            _ => self
                .inv
                .joint
                .stiffness(self.last.theta_a, self.last.theta_b, self.last.theta_j),
        }
    }

    /// Waits (at most `timeout`) until the active controller `controller_id` has answered
    /// sensor cycle `seq`: from then on it has read its reference for that cycle, and a
    /// reference published now is the one it uses in the next cycle. Returns whether the
    /// answer was seen.
    /// The active controller's commands seen are appended to `log` as `(seq, sent_ns)`.
    pub(crate) fn wait_command(
        &mut self,
        seq: u64,
        controller_id: u64,
        timeout: Duration,
        log: &mut Vec<(u64, u64)>,
    ) -> Result<bool, LabError> {
        // Polled: the controller answers within microseconds of the sample, and a
        // wake-up per cycle would cost more than that on a slow host.
        let deadline = monotonic_ns().saturating_add(u64::try_from(timeout.as_nanos()).unwrap_or(u64::MAX));
        let mut source = Answer {
            commands: &self.commands,
            waiter: &mut self.cmd_waiter,
            controller_id,
            seq,
            log,
        };
        match self.cmd_wait.wait_until(&mut source, deadline)? {
            Waited::Item((), _) => Ok(true),
            Waited::Timeout => Ok(false),
            Waited::Interrupted => Err(LabError::Interrupted),
        }
    }

    /// Publishes an experiment reference for the motors.
    pub(crate) fn publish_reference(&mut self, angles: MotorAngles, omega: (f64, f64)) -> Result<(), LabError> {
        let (pa, pb) = self.inv.joint.lengths(self.last.theta_j);
        let strings = &self.inv.joint.strings;
        let r = MotorReference {
            seq: self.last.seq,
            stamp_ns: monotonic_ns(),
            setpoint_id: MotorReference::EXPERIMENT_SETPOINT_ID,
            theta_a_ref: angles.theta_a,
            theta_b_ref: angles.theta_b,
            omega_a_ref: omega.0,
            omega_b_ref: omega.1,
            tau_ff_a: strings.torque(angles.theta_a, pa),
            tau_ff_b: strings.torque(angles.theta_b, pb),
        };
        self.reference_pub.publish_and_notify(r)?;
        self.driving = true;
        Ok(())
    }

    /// Leaves the rig safe after an interruption or an error: no external torque, motor
    /// references handed back to the inverter, and a setpoint that holds the joint.
    /// Returns what it did. Uses no bus waits (they end at once after Ctrl-C).
    pub fn make_safe(&mut self) -> String {
        let mut done = Vec::new();
        self.model_hold = None;
        if self.sim || self.tau_e != 0.0 {
            match self.set_torque(0.0) {
                Ok(()) => done.push("external torque removed".to_string()),
                Err(e) => done.push(format!("removing the external torque failed: {e}")),
            }
        }
        if self.driving {
            // Hold the motors where they are, then let the inverter take over.
            let here = MotorAngles {
                theta_a: self.last.theta_a,
                theta_b: self.last.theta_b,
            };
            for _ in 0..5 {
                let _ = self.publish_reference(here, (0.0, 0.0));
                std::thread::sleep(Duration::from_millis(1));
            }
            self.driving = false;
            std::thread::sleep(Duration::from_millis(
                MotorReference::EXPERIMENT_HANDBACK_CYCLES * 3 / 2,
            ));
            done.push("motor references handed back to the inverter".into());
        }
        let _ = self.sensors.drain(|s| self.last = s);
        let limit = self.inv.limits.theta_j_max;
        let target = match self.hold {
            Hold::Nothing => None,
            Hold::At { theta_j, stiffness } => Some((theta_j, stiffness)),
            Hold::Here { stiffness } => Some((self.last.theta_j.clamp(-limit, limit), stiffness)),
        };
        if let Some((theta_j, stiffness)) = target {
            // Also after Ctrl-C: this is how the joint is left safe.
            self.setpoints.set_stop_on_shutdown(false);
            let answer = self
                .setpoints
                .send(theta_j, stiffness, 0.0, Duration::from_secs(1))
                .ok();
            done.push(match answer {
                Some(s) if s.is_accepted() => {
                    format!("joint held at {:.2} deg, {stiffness} N m/rad", theta_j.to_degrees())
                }
                Some(s) => format!("the hold setpoint was rejected ({})", SetpointReason::name_of(s.reason)),
                None => "the inverter did not answer the hold setpoint".into(),
            });
        }
        if done.is_empty() {
            "nothing was commanded".into()
        } else {
            done.join(", ")
        }
    }
}
