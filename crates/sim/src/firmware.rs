//! The rig firmware's state machine, as `docs/protocol.md` section 12 specifies it:
//! disarmed at power-up, a 50 ms command watchdog, torque clamping, and the re-arm rule.

use vsj_wire::{CommandFrame, EnableFlags, StatusFlags};

/// The firmware of the simulated rig. Time is the rig clock in microseconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Firmware {
    /// Watchdog timeout, us.
    watchdog_us: u64,
    /// Torque limit, N m.
    torque_max: f64,
    armed: bool,
    /// Seq of the first sensor frame that reported DISARMED (re-arm needs an answer to it).
    disarm_seq: Option<u32>,
    watchdog_tripped: bool,
    enabled_a: bool,
    enabled_b: bool,
    /// Applied motor torques, N m.
    torque_a: f64,
    torque_b: f64,
    clamped_a: bool,
    clamped_b: bool,
    rejected: bool,
    rx_error: bool,
    last_command_seq: u32,
    last_valid_command_us: Option<u64>,
}

impl Firmware {
    /// A rig at power-up: disarmed, motors off.
    pub fn new(watchdog_us: u64, torque_max: f64) -> Firmware {
        Firmware {
            watchdog_us,
            torque_max,
            armed: false,
            disarm_seq: None,
            watchdog_tripped: false,
            enabled_a: false,
            enabled_b: false,
            torque_a: 0.0,
            torque_b: 0.0,
            clamped_a: false,
            clamped_b: false,
            rejected: false,
            rx_error: false,
            last_command_seq: 0,
            last_valid_command_us: None,
        }
    }

    /// The torques the motor drivers apply now, N m (zero for a disabled motor).
    pub fn applied_torques(&self) -> (f64, f64) {
        (
            if self.enabled_a { self.torque_a } else { 0.0 },
            if self.enabled_b { self.torque_b } else { 0.0 },
        )
    }

    /// Whether each motor is enabled.
    pub fn enabled(&self) -> (bool, bool) {
        (self.enabled_a, self.enabled_b)
    }

    /// Whether the rig is armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Whether the watchdog has tripped since the last re-arm.
    pub fn watchdog_tripped(&self) -> bool {
        self.watchdog_tripped
    }

    fn disarm(&mut self) {
        self.armed = false;
        self.disarm_seq = None;
        self.enabled_a = false;
        self.enabled_b = false;
        self.torque_a = 0.0;
        self.torque_b = 0.0;
    }

    /// Advance the watchdog to `now_us`.
    pub fn tick(&mut self, now_us: u64) {
        if !self.armed {
            return;
        }
        let last = self.last_valid_command_us.unwrap_or(0);
        if now_us.saturating_sub(last) > self.watchdog_us {
            self.watchdog_tripped = true;
            self.disarm();
        }
    }

    /// A frame failed the firmware's own decoder (reported once in the next sensor frame).
    pub fn note_rx_error(&mut self) {
        self.rx_error = true;
    }

    /// A valid command frame with header `seq` arrived at `now_us`. `torque_of` converts
    /// DAC counts to N m.
    pub fn on_command(&mut self, now_us: u64, seq: u32, cmd: &CommandFrame, torque_of: impl Fn(i32) -> f64) {
        self.last_valid_command_us = Some(now_us);
        if cmd.enable.is_disable() {
            self.enabled_a = false;
            self.enabled_b = false;
            self.torque_a = 0.0;
            self.torque_b = 0.0;
            self.last_command_seq = seq;
            // Re-arm only on an answer to a frame that showed DISARMED.
            if !self.armed
                && self
                    .disarm_seq
                    .is_some_and(|d| vsj_wire::seq_at_or_after(cmd.answers_seq, d))
            {
                self.armed = true;
                self.watchdog_tripped = false;
            }
            return;
        }
        if !self.armed {
            self.rejected = true;
            return;
        }
        let clamp = |t: f64, lim: f64| -> (f64, bool) {
            if !t.is_finite() {
                (0.0, true)
            } else if t.abs() > lim {
                (t.signum() * lim, true)
            } else {
                (t, false)
            }
        };
        let (ta, ca) = clamp(torque_of(cmd.torque_a_raw), self.torque_max);
        let (tb, cb) = clamp(torque_of(cmd.torque_b_raw), self.torque_max);
        self.enabled_a = cmd.enable.contains(EnableFlags::ENABLE_A);
        self.enabled_b = cmd.enable.contains(EnableFlags::ENABLE_B);
        self.torque_a = ta;
        self.torque_b = tb;
        self.clamped_a |= ca;
        self.clamped_b |= cb;
        self.last_command_seq = seq;
    }

    /// The status word for the sensor frame with header `seq`; clears the one-shot flags.
    pub fn status_for_frame(&mut self, seq: u32) -> StatusFlags {
        let mut s = StatusFlags::EMPTY;
        s.set(StatusFlags::MOTOR_A_ENABLED, self.enabled_a);
        s.set(StatusFlags::MOTOR_B_ENABLED, self.enabled_b);
        s.set(StatusFlags::WATCHDOG_TRIPPED, self.watchdog_tripped);
        s.set(StatusFlags::TORQUE_CLAMPED_A, self.clamped_a);
        s.set(StatusFlags::TORQUE_CLAMPED_B, self.clamped_b);
        s.set(StatusFlags::COMMAND_REJECTED, self.rejected);
        s.set(StatusFlags::RX_ERROR, self.rx_error);
        if !self.armed {
            s.insert(StatusFlags::DISARMED);
            if self.disarm_seq.is_none() {
                self.disarm_seq = Some(seq);
            }
        }
        self.clamped_a = false;
        self.clamped_b = false;
        self.rejected = false;
        self.rx_error = false;
        s
    }

    /// Header seq of the last command applied.
    pub fn last_command_seq(&self) -> u32 {
        self.last_command_seq
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enable(answers: u32, raw: i32) -> CommandFrame {
        CommandFrame {
            answers_seq: answers,
            torque_a_raw: raw,
            torque_b_raw: -raw,
            enable: EnableFlags::BOTH,
        }
    }
    const TORQUE: fn(i32) -> f64 = |c| f64::from(c) * 1e-4;

    #[test]
    fn starts_disarmed_and_refuses_enable_until_rearmed() {
        let mut fw = Firmware::new(50_000, 1.0);
        let s = fw.status_for_frame(7);
        assert!(s.contains(StatusFlags::DISARMED));
        fw.on_command(1_000, 1, &enable(7, 1000), TORQUE);
        assert_eq!(fw.applied_torques(), (0.0, 0.0));
        assert!(fw.status_for_frame(8).contains(StatusFlags::COMMAND_REJECTED));
        // A disable that answers a frame before the first DISARMED frame does not re-arm.
        fw.on_command(2_000, 2, &CommandFrame::disable(6), TORQUE);
        assert!(!fw.armed());
        fw.on_command(3_000, 3, &CommandFrame::disable(8), TORQUE);
        assert!(fw.armed());
        fw.on_command(4_000, 4, &enable(9, 1000), TORQUE);
        assert_eq!(fw.applied_torques(), (0.1, -0.1));
        assert_eq!(fw.last_command_seq(), 4);
    }

    #[test]
    fn watchdog_disarms_after_50_ms_without_commands_and_stays_off() {
        let mut fw = Firmware::new(50_000, 1.0);
        fw.status_for_frame(0);
        fw.on_command(0, 1, &CommandFrame::disable(0), TORQUE);
        fw.on_command(1_000, 2, &enable(1, 500), TORQUE);
        fw.tick(50_999);
        assert!(fw.armed(), "49.999 ms after the last command: still armed");
        fw.tick(51_001);
        assert!(!fw.armed() && fw.watchdog_tripped());
        assert_eq!(fw.applied_torques(), (0.0, 0.0));
        let s = fw.status_for_frame(60);
        assert!(s.contains(StatusFlags::WATCHDOG_TRIPPED) && s.contains(StatusFlags::DISARMED));
        // A host that keeps streaming enables cannot switch the motors back on.
        fw.on_command(52_000, 3, &enable(60, 500), TORQUE);
        assert_eq!(fw.applied_torques(), (0.0, 0.0));
        fw.on_command(53_000, 4, &CommandFrame::disable(60), TORQUE);
        fw.on_command(54_000, 5, &enable(61, 500), TORQUE);
        assert_eq!(fw.applied_torques(), (0.05, -0.05));
        assert!(!fw.watchdog_tripped());
    }

    #[test]
    fn torques_over_the_limit_are_clamped_and_flagged_once() {
        let mut fw = Firmware::new(50_000, 1.0);
        fw.status_for_frame(0);
        fw.on_command(0, 1, &CommandFrame::disable(0), TORQUE);
        fw.on_command(100, 2, &enable(1, 30_000), TORQUE);
        assert_eq!(fw.applied_torques(), (1.0, -1.0));
        let s = fw.status_for_frame(2);
        assert!(s.contains(StatusFlags::TORQUE_CLAMPED_A) && s.contains(StatusFlags::TORQUE_CLAMPED_B));
        assert!(!fw.status_for_frame(3).contains(StatusFlags::TORQUE_CLAMPED_A));
    }
}
