//! Control mode: the target the keys edit, the setpoints, swaps and operator arms they
//! ask the runner for ([`Command`]), the question an arm asks first ([`Prompt`]), and
//! the answers to them.

use std::fmt::Write as _;

use vsj_bus::{JointSetpoint, StiffnessEstimate};

use super::{App, RunState, Severity, short_id, tidy};
use crate::arm::ArmOutcome;

/// How long the inverter may take to answer a setpoint the dash sent.
pub const SETPOINT_ANSWER_NS: u64 = 2_000_000_000;
/// With auto-send on, a target is sent this long after the last key that changed it.
pub const AUTO_SEND_DELAY_NS: u64 = 300_000_000;
/// Joint angle step of the arrow keys, rad (5 degrees).
pub const ANGLE_STEP_RAD: f64 = 5.0 * core::f64::consts::PI / 180.0;
/// Stiffness step of the arrow keys, N m/rad.
pub const STIFFNESS_STEP: f64 = 0.5;

/// A user action, already decoded from a key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Leave.
    Quit,
    /// Freeze or unfreeze the charts.
    TogglePause,
    /// Joint angle target by this many steps of [`ANGLE_STEP_RAD`].
    Angle(i32),
    /// Stiffness target by this many steps of [`STIFFNESS_STEP`].
    Stiffness(i32),
    /// Send the target now.
    Send,
    /// Toggle sending each change automatically.
    ToggleAuto,
    /// Start a controller swap.
    Swap,
    /// Ask whether to arm the motors ([`Prompt::Arm`]); `y` then sends the operator arm.
    Arm,
    /// Yes to the question on the screen.
    Yes,
    /// No to the question on the screen.
    No,
}

/// A question on the screen, waiting for `y` or `n` (any other key is a no).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prompt {
    /// Arm the motors: `y` sends the operator arm to vsj-io ([`Command::Arm`]).
    Arm,
}

impl Prompt {
    /// The question.
    #[must_use]
    pub fn text(self) -> &'static str {
        match self {
            Prompt::Arm => "Arm the motors? y/n",
        }
    }
}

/// Something the runner must do for the app (the app itself touches nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Publish this setpoint, then report with [`App::setpoint_sent`].
    SendSetpoint(JointSetpoint),
    /// Swap the `pid` controller through the launcher, then report with
    /// [`App::swap_finished`].
    Swap,
    /// Send the operator arm to vsj-io ([`crate::arm::arm`]), then report with
    /// [`App::arm_finished`].
    Arm,
}

/// The last answer to a setpoint the dash sent.
#[derive(Debug, Clone, PartialEq)]
pub enum SendState {
    /// Nothing sent yet.
    Idle,
    /// Sent, waiting for the inverter.
    Waiting {
        /// The setpoint id.
        id: u64,
        /// When it was sent, ns.
        sent_ns: u64,
    },
    /// Accepted.
    Accepted {
        /// The setpoint id.
        id: u64,
    },
    /// Rejected.
    Rejected {
        /// The setpoint id.
        id: u64,
        /// [`vsj_bus::SetpointReason::name_of`].
        reason: &'static str,
        /// The feasible stiffness range there, N m/rad.
        feasible: (f64, f64),
    },
    /// Could not be sent, or no answer.
    Failed(String),
}

/// The target the keys edit (control mode only).
#[derive(Debug, Clone, PartialEq)]
pub struct Control {
    /// Joint angle target, rad.
    pub theta_j: f64,
    /// Stiffness target, N m/rad.
    pub stiffness: f64,
    /// External torque passed on unchanged (from the last setpoint seen), N m.
    pub tau_e: f64,
    /// The target was set from the stack (setpoint or measurement) or by a key.
    pub initialised: bool,
    /// A key changed the target since the last send.
    pub dirty: bool,
    /// Send each change automatically.
    pub auto: bool,
    /// When a key last changed the target, ns.
    pub edited_ns: u64,
    /// The last setpoint id sent (ids increase).
    pub last_id: u64,
    /// The answer to the last one sent.
    pub send: SendState,
    /// A swap started by the dash is running.
    pub swap_running: bool,
    /// An operator arm sent by the dash awaits vsj-io's answer.
    pub arm_running: bool,
}

impl Default for Control {
    fn default() -> Self {
        Self {
            theta_j: 0.0,
            stiffness: 1.0,
            tau_e: 0.0,
            initialised: false,
            dirty: false,
            auto: false,
            edited_ns: 0,
            last_id: 0,
            send: SendState::Idle,
            swap_running: false,
            arm_running: false,
        }
    }
}

impl App {
    /// Takes the commands the runner must carry out.
    pub fn take_commands(&mut self) -> Vec<Command> {
        std::mem::take(&mut self.commands)
    }

    pub(super) fn tick_control(&mut self) {
        // The target follows the setpoint in effect until a key changes it (and not
        // while an answer is awaited); before any setpoint is known, it starts where
        // the joint is.
        let now = self.now_ns;
        let from_active = self.active.map(|a| (a.theta_j, a.stiffness));
        let from_measure = self.sensor.map(|s| {
            let k = self
                .stiffness
                .filter(|k| k.valid & StiffnessEstimate::POSITION_MODEL_VALID != 0)
                .map_or(1.0, |k| (k.position_model * 2.0).round() / 2.0);
            (s.theta_j.to_degrees().round().to_radians(), k)
        });
        if let Some(c) = &mut self.control
            && !c.dirty
            && !matches!(c.send, SendState::Waiting { .. })
        {
            let target = from_active.or(if c.initialised { None } else { from_measure });
            if let Some((th, k)) = target
                && (!c.initialised || c.theta_j != th || c.stiffness != k)
            {
                c.theta_j = th;
                c.stiffness = k;
                c.initialised = true;
                self.dirty = true;
            }
        }
        let mut timed_out = None;
        let mut send = false;
        if let Some(c) = &mut self.control {
            if let SendState::Waiting { id, sent_ns } = c.send
                && now.saturating_sub(sent_ns) > SETPOINT_ANSWER_NS
            {
                c.send = SendState::Failed("no answer from vsj-inverter".to_owned());
                timed_out = Some(id);
            }
            send = c.auto && c.dirty && now.saturating_sub(c.edited_ns) >= AUTO_SEND_DELAY_NS;
        }
        if let Some(id) = timed_out {
            self.log(
                Severity::Warn,
                format!(
                    "setpoint #{} got no answer in 2 s (is vsj-inverter running?)",
                    short_id(id)
                ),
            );
        }
        if send {
            self.send_target();
        }
    }

    /// Applies a user action. While a question is on the screen, `y` answers it and
    /// any other action first takes it back.
    pub fn apply(&mut self, action: Action) {
        self.dirty = true;
        if let Some(prompt) = self.prompt.take() {
            match action {
                Action::Yes => return self.confirmed(prompt),
                Action::No => return self.log(Severity::Info, "arm: not confirmed".to_owned()),
                _ => self.log(Severity::Info, "arm: not confirmed".to_owned()),
            }
        }
        match action {
            Action::Quit => self.state = RunState::Quit,
            Action::TogglePause => {
                self.frozen = match self.frozen.take() {
                    Some(_) => None,
                    None => Some(self.charts.clone()),
                };
            }
            Action::Yes | Action::No => {} // nothing was asked
            Action::Arm if self.control.is_none() => {
                self.log(
                    Severity::Info,
                    "read-only: arming needs vsj-dash --control (or run `vsj arm`)".to_owned(),
                );
            }
            Action::Arm => {
                if self.control.as_ref().is_some_and(|c| c.arm_running) {
                    self.log(Severity::Info, "arm: one is already waiting for vsj-io".to_owned());
                } else {
                    self.prompt = Some(Prompt::Arm);
                }
            }
            Action::Angle(_) | Action::Stiffness(_) | Action::Send | Action::ToggleAuto | Action::Swap
                if self.control.is_none() =>
            {
                self.log(
                    Severity::Info,
                    "read-only: start vsj-dash with --control to change the setpoint or swap".to_owned(),
                );
            }
            Action::Angle(n) => self.edit(|c| c.theta_j += f64::from(n) * ANGLE_STEP_RAD),
            Action::Stiffness(n) => {
                self.edit(|c| c.stiffness = (c.stiffness + f64::from(n) * STIFFNESS_STEP).max(0.0));
            }
            Action::Send => self.send_target(),
            Action::ToggleAuto => {
                let auto = self.control.as_mut().map(|c| {
                    c.auto = !c.auto;
                    c.auto
                });
                let text = if auto == Some(true) {
                    "auto-send on"
                } else {
                    "auto-send off"
                };
                self.log(Severity::Info, text.to_owned());
            }
            Action::Swap => {
                let running = self.control.as_ref().is_some_and(|c| c.swap_running);
                if running {
                    self.log(Severity::Info, "swap: one is already running".to_owned());
                } else {
                    if let Some(c) = &mut self.control {
                        c.swap_running = true;
                    }
                    self.log(Severity::Info, "swap: starting (pid, through the launcher)".to_owned());
                    self.commands.push(Command::Swap);
                }
            }
        }
    }

    fn confirmed(&mut self, prompt: Prompt) {
        match prompt {
            Prompt::Arm => {
                if let Some(c) = &mut self.control {
                    c.arm_running = true;
                }
                self.log(Severity::Info, "arm: asking vsj-io".to_owned());
                self.commands.push(Command::Arm);
            }
        }
    }

    /// Reports how an operator arm ended: vsj-io's outcome, or why there was none.
    pub fn arm_finished(&mut self, result: Result<ArmOutcome, String>) {
        self.dirty = true;
        if let Some(c) = &mut self.control {
            c.arm_running = false;
        }
        match result {
            Ok(o @ (ArmOutcome::Armed | ArmOutcome::NotRequired)) => self.log(Severity::Info, o.to_string()),
            Ok(o @ ArmOutcome::EstopActive) => self.log(Severity::Error, format!("arm {o}")),
            Err(e) => self.log(Severity::Error, format!("arm failed: {e}")),
        }
    }

    fn edit(&mut self, f: impl FnOnce(&mut Control)) {
        let now = self.now_ns;
        if let Some(c) = &mut self.control {
            f(c);
            c.initialised = true;
            c.dirty = true;
            c.edited_ns = now;
        }
    }

    fn send_target(&mut self) {
        let now = self.now_ns;
        let Some(c) = &mut self.control else { return };
        let id = now.max(c.last_id + 1);
        c.last_id = id;
        c.dirty = false;
        c.send = SendState::Waiting { id, sent_ns: now };
        let sp = JointSetpoint {
            id,
            theta_j: c.theta_j,
            stiffness: c.stiffness,
            tau_e: c.tau_e,
            stamp_ns: now,
        };
        self.commands.push(Command::SendSetpoint(sp));
    }

    /// Reports how publishing a setpoint went.
    pub fn setpoint_sent(&mut self, sp: &JointSetpoint, result: Result<(), String>) {
        self.dirty = true;
        match result {
            Ok(()) => self.log(
                Severity::Info,
                format!(
                    "sent setpoint #{}: {:+.1} deg, {:.2} N m/rad",
                    short_id(sp.id),
                    tidy(sp.theta_j.to_degrees(), 1),
                    sp.stiffness
                ),
            ),
            Err(e) => {
                if let Some(c) = &mut self.control {
                    c.send = SendState::Failed(e.clone());
                }
                self.log(Severity::Error, format!("setpoint not sent: {e}"));
            }
        }
    }

    /// Reports how a swap ended: `Ok(output)` on success, `Err(message)` otherwise.
    pub fn swap_finished(&mut self, result: Result<String, String>) {
        self.dirty = true;
        if let Some(c) = &mut self.control {
            c.swap_running = false;
        }
        match result {
            Ok(out) if out.is_empty() => self.log(Severity::Info, "swap: done".to_owned()),
            Ok(out) => self.log(Severity::Info, format!("swap: {out}")),
            Err(e) => self.log(Severity::Error, format!("swap failed: {e}")),
        }
    }

    /// A one-line description of the control target and its last answer.
    #[must_use]
    pub fn control_line(&self) -> Option<String> {
        let c = self.control.as_ref()?;
        let mut s = String::new();
        if c.initialised {
            let _ = write!(
                s,
                "target {:+.1} deg {:.2} N m/rad",
                tidy(c.theta_j.to_degrees(), 1),
                c.stiffness
            );
        } else {
            s.push_str("target - (no setpoint or sample yet)");
        }
        if c.dirty {
            s.push_str(if c.auto { " (sending...)" } else { " (Enter sends)" });
        }
        match &c.send {
            SendState::Idle => {}
            SendState::Waiting { id, .. } => {
                let _ = write!(s, " | #{} sent, waiting", short_id(*id));
            }
            SendState::Accepted { id } => {
                let _ = write!(s, " | #{} accepted", short_id(*id));
            }
            SendState::Rejected { id, reason, feasible } => {
                let _ = write!(
                    s,
                    " | #{} REJECTED {reason}, feasible {:.2}..{:.2}",
                    short_id(*id),
                    feasible.0,
                    feasible.1
                );
            }
            SendState::Failed(e) => {
                let _ = write!(s, " | {e}");
            }
        }
        if c.auto {
            s.push_str(" | auto");
        }
        if c.swap_running {
            s.push_str(" | swapping");
        }
        if c.arm_running {
            s.push_str(" | arming");
        }
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::AppConfig;
    use crate::app::fixtures::{MS, snap};
    use vsj_bus::{SetpointReason, SetpointStatus};

    #[test]
    fn control_keys_send_fresh_ids_and_track_the_answer() {
        let mut app = App::new(AppConfig {
            control: true,
            ..AppConfig::default()
        });
        let mut s = snap(100 * MS);
        s.setpoint_status.push(SetpointStatus {
            setpoint_id: 1,
            active_theta_j: 0.0,
            active_stiffness: 2.0,
            accepted: 1,
            feasible_min: 0.5,
            feasible_max: 5.0,
            ..SetpointStatus::default()
        });
        app.update(s);
        app.apply(Action::Angle(1));
        app.apply(Action::Stiffness(-1));
        app.apply(Action::Send);
        let cmds = app.take_commands();
        let [Command::SendSetpoint(sp)] = cmds[..] else {
            panic!("{cmds:?}")
        };
        assert!((sp.theta_j.to_degrees() - 5.0).abs() < 1e-9);
        assert!((sp.stiffness - 1.5).abs() < 1e-12);
        app.apply(Action::Send);
        let cmds = app.take_commands();
        let [Command::SendSetpoint(sp2)] = cmds[..] else {
            panic!("{cmds:?}")
        };
        assert!(sp2.id > sp.id);
        let mut s = snap(200 * MS);
        s.setpoint_status.push(SetpointStatus {
            setpoint_id: sp2.id,
            reason: SetpointReason::AboveCeiling.code(),
            feasible_min: 0.5,
            feasible_max: 1.0,
            ..SetpointStatus::default()
        });
        app.update(s);
        let line = app.control_line().unwrap_or_default();
        assert!(line.contains("REJECTED above-ceiling"), "{line}");
    }

    #[test]
    fn arm_asks_first_and_y_sends_it() {
        let mut app = App::new(AppConfig {
            control: true,
            ..AppConfig::default()
        });
        app.apply(Action::Arm);
        assert_eq!(app.prompt, Some(Prompt::Arm));
        assert!(app.take_commands().is_empty(), "nothing sent before y");
        app.apply(Action::Yes);
        assert_eq!(app.prompt, None);
        assert_eq!(app.take_commands(), vec![Command::Arm]);
        assert!(app.control_line().unwrap_or_default().contains("arming"));
        app.apply(Action::Arm);
        assert_eq!(app.prompt, None, "one at a time");
        app.arm_finished(Ok(ArmOutcome::EstopActive));
        assert_eq!(app.events[0].text, "arm refused: the E-stop is still pressed");
        assert_eq!(app.events[0].severity, Severity::Error);
        app.arm_finished(Ok(ArmOutcome::Armed));
        assert_eq!(app.events[0].text, "armed: re-enabling");
    }

    #[test]
    fn n_or_any_other_key_takes_the_question_back() {
        let mut app = App::new(AppConfig {
            control: true,
            ..AppConfig::default()
        });
        app.apply(Action::Arm);
        app.apply(Action::No);
        assert_eq!(app.prompt, None);
        app.apply(Action::Arm);
        app.apply(Action::TogglePause);
        assert_eq!(app.prompt, None);
        assert!(app.paused(), "the other key still does its job");
        app.apply(Action::Yes);
        assert!(app.take_commands().is_empty(), "a y with nothing asked sends nothing");
        assert_eq!(app.events[0].text, "arm: not confirmed");
    }

    #[test]
    fn read_only_refuses_to_arm() {
        let mut app = App::new(AppConfig::default());
        app.apply(Action::Arm);
        app.apply(Action::Yes);
        assert_eq!(app.prompt, None);
        assert!(app.take_commands().is_empty());
        assert!(
            app.events[0].text.starts_with("read-only: arming needs"),
            "{:?}",
            app.events
        );
    }

    #[test]
    fn read_only_refuses_control_keys() {
        let mut app = App::new(AppConfig::default());
        app.apply(Action::Angle(1));
        app.apply(Action::Swap);
        assert!(app.take_commands().is_empty());
        assert!(app.events[0].text.starts_with("read-only"));
        assert_eq!(app.events[0].count, 2, "identical events merge");
    }
}
