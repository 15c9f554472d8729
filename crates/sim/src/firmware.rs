//! The rig firmware's state machine, as `docs/protocol.md` sections 11 and 12 specify it:
//! disarmed at power-up, a 50 ms command watchdog, torque clamping, the out-of-order
//! rule and the re-arm rule.
//!
//! Sequence numbers wrap (`u32`), so every comparison here is a wrapping difference:
//! "`x` lies in `[lo, hi]`" is `x - lo <= hi - lo` ([`seq_in_window`]). A reference seq
//! that falls 2^31 frames behind the newest frame would flip such tests, so the firmware
//! moves it forward to 2^30 frames behind the newest (a frame that old is stale anyway,
//! about 12 days at 1 kHz): the tests then hold however long the rig runs.
//!
//! **Emergency stop.** Pressing it disarms the rig (motors off) and sets ESTOP in every
//! frame while it stays pressed; re-arming is refused meanwhile. Releasing it clears
//! ESTOP and leaves the rig DISARMED: it re-arms by the normal section-12 handshake, with
//! a disable answering a frame sent after the release (the firmware itself allows it;
//! a host must wait for its operator).
//!
//! Two options make a deliberately **non-conforming** firmware, for conformance-check
//! tests (`vsj rig-check` must see them fail): a watchdog of 0 that never trips, and
//! [`FirmwareOptions::accept_out_of_order`].

use vsj_wire::{CommandFrame, EnableFlags, StatusFlags, seq_at_or_after};

/// Half the seq range, 2^31: a wrapping difference this large is ambiguous.
pub const SEQ_HALF_RANGE: u32 = 1 << 31;

/// Where a reference seq is moved when it falls [`SEQ_HALF_RANGE`] frames behind the
/// newest frame: this many frames behind it (2^30).
pub const SEQ_KEEP_BEHIND: u32 = 1 << 30;

/// Whether `seq` lies in the wrapping window `[lo, hi]`: `seq - lo <= hi - lo` in `u32`
/// wrapping arithmetic.
#[must_use]
pub const fn seq_in_window(seq: u32, lo: u32, hi: u32) -> bool {
    seq.wrapping_sub(lo) <= hi.wrapping_sub(lo)
}

/// How the firmware behaves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FirmwareOptions {
    /// Watchdog timeout, us. 0: the watchdog never trips (non-conforming).
    pub watchdog_us: u64,
    /// Torque limit of each motor, N m.
    pub torque_max_nm: f64,
    /// Apply commands that arrive out of order (non-conforming: `docs/protocol.md`
    /// section 11 says to ignore them).
    pub accept_out_of_order: bool,
}

/// What the firmware did with one valid command frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandOutcome {
    /// Applied: a disable, or an enable while armed (`last_command_seq` = its seq).
    Applied,
    /// A disable that was applied and re-armed the rig.
    Rearmed,
    /// An enable refused while disarmed (COMMAND_REJECTED; restarts the watchdog).
    Refused,
    /// Ignored: it answers a frame older than the last applied command's, or one this
    /// firmware has not sent (COMMAND_REJECTED; does not restart the watchdog).
    OutOfOrder,
}

/// The firmware's account of one valid command frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CommandReceipt {
    /// What it did with it.
    pub outcome: CommandOutcome,
    /// Whether any enable bit was set.
    pub enable: bool,
    /// How many frames the answered frame is behind the newest frame sent when the
    /// command arrived (0: it answers the newest); `None` if it answers a frame not sent.
    pub frames_behind: Option<u32>,
}

impl CommandReceipt {
    /// A *stale enable*: an enable answering a frame 2 or more frames behind the newest
    /// frame sent when it arrived (a host that answered old input; `docs/protocol.md`
    /// sections 6 and 12). Counted whatever the firmware did with it.
    #[must_use]
    pub fn is_stale_enable(&self) -> bool {
        self.enable && self.frames_behind.is_some_and(|d| d >= 2)
    }
}

/// The firmware of the simulated rig. Time is the rig clock in microseconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Firmware {
    options: FirmwareOptions,
    armed: bool,
    /// Seq of the first sensor frame that reported DISARMED (re-arm needs an answer to it
    /// or a later frame).
    disarm_seq: Option<u32>,
    watchdog_tripped: bool,
    /// The emergency stop is pressed.
    estop: bool,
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
    /// Seq of the newest sensor frame sent.
    newest_seq: Option<u32>,
    /// `answers_seq` of the last applied command.
    last_applied_answer: Option<u32>,
}

impl Firmware {
    /// A rig at power-up: disarmed, motors off, a watchdog of `watchdog_us` us (0: none)
    /// and a torque limit of `torque_max` N m.
    pub fn new(watchdog_us: u64, torque_max: f64) -> Firmware {
        Firmware::with_options(FirmwareOptions {
            watchdog_us,
            torque_max_nm: torque_max,
            accept_out_of_order: false,
        })
    }

    /// A rig at power-up with `options`.
    pub fn with_options(options: FirmwareOptions) -> Firmware {
        Firmware {
            options,
            armed: false,
            disarm_seq: None,
            watchdog_tripped: false,
            estop: false,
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
            newest_seq: None,
            last_applied_answer: None,
        }
    }

    /// The options it runs with.
    pub fn options(&self) -> FirmwareOptions {
        self.options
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

    /// Whether the emergency stop is pressed.
    pub fn estop(&self) -> bool {
        self.estop
    }

    /// The emergency stop is pressed: the rig disarms (motors off) and reports ESTOP and
    /// DISARMED until it is released and re-armed. Pressing it again changes nothing.
    pub fn press_estop(&mut self) {
        if !self.estop {
            self.estop = true;
            self.disarm();
        }
    }

    /// The emergency stop is released: ESTOP clears, the rig stays disarmed. A re-arm
    /// must answer a frame sent after the release (one that showed DISARMED without
    /// ESTOP). Releasing a button not pressed changes nothing.
    pub fn release_estop(&mut self) {
        if self.estop {
            self.estop = false;
            self.disarm();
        }
    }

    /// Seq of the first frame that reported DISARMED, while disarmed (`None` while armed,
    /// or before that frame is sent).
    pub fn disarm_seq(&self) -> Option<u32> {
        self.disarm_seq
    }

    /// Seq of the newest sensor frame sent (`None` before the first).
    pub fn newest_seq(&self) -> Option<u32> {
        self.newest_seq
    }

    fn motors_off(&mut self) {
        self.enabled_a = false;
        self.enabled_b = false;
        self.torque_a = 0.0;
        self.torque_b = 0.0;
    }

    fn disarm(&mut self) {
        self.armed = false;
        self.disarm_seq = None;
        self.motors_off();
    }

    /// Advance the watchdog to `now_us`.
    pub fn tick(&mut self, now_us: u64) {
        if !self.armed || self.options.watchdog_us == 0 {
            return;
        }
        let last = self.last_valid_command_us.unwrap_or(0);
        if now_us.saturating_sub(last) > self.options.watchdog_us {
            self.watchdog_tripped = true;
            self.disarm();
        }
    }

    /// A frame failed the firmware's own decoder (reported once in the next sensor frame).
    pub fn note_rx_error(&mut self) {
        self.rx_error = true;
    }

    /// Frames between the newest frame sent and `answers_seq` (`None`: not sent yet).
    fn frames_behind(&self, answers_seq: u32) -> Option<u32> {
        let newest = self.newest_seq?;
        seq_at_or_after(newest, answers_seq).then(|| newest.wrapping_sub(answers_seq))
    }

    /// Whether a command answering `answers_seq` is in order: it answers a frame this
    /// firmware sent, at or after the one the last applied command answered (section 11).
    fn in_order(&self, answers_seq: u32) -> bool {
        self.frames_behind(answers_seq).is_some()
            && self
                .last_applied_answer
                .is_none_or(|last| seq_at_or_after(answers_seq, last))
    }

    /// A valid command frame with header `seq` arrived at `now_us`. `torque_of` converts
    /// DAC counts to N m.
    pub fn on_command(
        &mut self,
        now_us: u64,
        seq: u32,
        cmd: &CommandFrame,
        torque_of: impl Fn(i32) -> f64,
    ) -> CommandReceipt {
        let mut receipt = CommandReceipt {
            outcome: CommandOutcome::Applied,
            enable: !cmd.enable.is_disable(),
            frames_behind: self.frames_behind(cmd.answers_seq),
        };
        if !self.options.accept_out_of_order && !self.in_order(cmd.answers_seq) {
            // Ignored entirely: not applied, and it does not restart the watchdog (a late
            // duplicate must not keep a rig alive whose host has gone).
            self.rejected = true;
            receipt.outcome = CommandOutcome::OutOfOrder;
            return receipt;
        }
        self.last_valid_command_us = Some(now_us);
        if cmd.enable.is_disable() {
            self.motors_off();
            self.last_command_seq = seq;
            self.last_applied_answer = Some(cmd.answers_seq);
            if !self.armed && self.rearm_allowed(cmd.answers_seq) {
                self.armed = true;
                self.disarm_seq = None;
                self.watchdog_tripped = false;
                receipt.outcome = CommandOutcome::Rearmed;
            }
            return receipt;
        }
        if !self.armed {
            self.rejected = true;
            receipt.outcome = CommandOutcome::Refused;
            return receipt;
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
        let lim = self.options.torque_max_nm;
        let (ta, ca) = clamp(torque_of(cmd.torque_a_raw), lim);
        let (tb, cb) = clamp(torque_of(cmd.torque_b_raw), lim);
        self.enabled_a = cmd.enable.contains(EnableFlags::ENABLE_A);
        self.enabled_b = cmd.enable.contains(EnableFlags::ENABLE_B);
        self.torque_a = ta;
        self.torque_b = tb;
        self.clamped_a |= ca;
        self.clamped_b |= cb;
        self.last_command_seq = seq;
        self.last_applied_answer = Some(cmd.answers_seq);
        receipt
    }

    /// Whether a disable answering `answers_seq` may re-arm the rig: it answers a frame
    /// that showed DISARMED (section 12), i.e. `answers_seq` lies in `[disarm_seq, newest
    /// seq sent]`: `answers_seq - disarm_seq <= newest - disarm_seq`, wrapping. While
    /// disarmed, `status_for_frame` keeps `newest - disarm_seq` below 2^31.
    fn rearm_allowed(&self, answers_seq: u32) -> bool {
        match (self.disarm_seq, self.newest_seq) {
            (Some(d), Some(newest)) => !self.estop && seq_in_window(answers_seq, d, newest),
            _ => false,
        }
    }

    /// The status word for the sensor frame with header `seq`, the newest frame from now
    /// on; clears the one-shot flags.
    pub fn status_for_frame(&mut self, seq: u32) -> StatusFlags {
        self.newest_seq = Some(seq);
        // Keep the reference seqs within 2^31 of the newest frame, so the wrapping
        // tests against them never flip (module docs).
        let keep = |r: &mut Option<u32>| {
            if let Some(v) = r
                && seq.wrapping_sub(*v) >= SEQ_HALF_RANGE
            {
                *v = seq.wrapping_sub(SEQ_KEEP_BEHIND);
            }
        };
        keep(&mut self.last_applied_answer);
        keep(&mut self.disarm_seq);
        let mut s = StatusFlags::EMPTY;
        s.set(StatusFlags::MOTOR_A_ENABLED, self.enabled_a);
        s.set(StatusFlags::MOTOR_B_ENABLED, self.enabled_b);
        s.set(StatusFlags::WATCHDOG_TRIPPED, self.watchdog_tripped);
        s.set(StatusFlags::TORQUE_CLAMPED_A, self.clamped_a);
        s.set(StatusFlags::TORQUE_CLAMPED_B, self.clamped_b);
        s.set(StatusFlags::COMMAND_REJECTED, self.rejected);
        s.set(StatusFlags::RX_ERROR, self.rx_error);
        s.set(StatusFlags::ESTOP, self.estop);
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

    /// A firmware armed by the section-12 handshake on frames 0 and 1 (last command at
    /// 1 ms).
    fn armed(options: FirmwareOptions) -> Firmware {
        let mut fw = Firmware::with_options(options);
        fw.status_for_frame(0);
        assert_eq!(
            fw.on_command(0, 1, &CommandFrame::disable(0), TORQUE).outcome,
            CommandOutcome::Rearmed
        );
        fw.status_for_frame(1);
        fw
    }

    const CONFORMING: FirmwareOptions = FirmwareOptions {
        watchdog_us: 50_000,
        torque_max_nm: 1.0,
        accept_out_of_order: false,
    };

    #[test]
    fn starts_disarmed_and_refuses_enable_until_rearmed() {
        let mut fw = Firmware::new(50_000, 1.0);
        let s = fw.status_for_frame(7);
        assert!(s.contains(StatusFlags::DISARMED));
        let r = fw.on_command(1_000, 1, &enable(7, 1000), TORQUE);
        assert_eq!(r.outcome, CommandOutcome::Refused);
        assert_eq!(fw.applied_torques(), (0.0, 0.0));
        assert!(fw.status_for_frame(8).contains(StatusFlags::COMMAND_REJECTED));
        // A disable that answers a frame before the first DISARMED frame does not re-arm.
        assert_eq!(
            fw.on_command(2_000, 2, &CommandFrame::disable(6), TORQUE).outcome,
            CommandOutcome::Applied
        );
        assert!(!fw.armed());
        fw.on_command(3_000, 3, &CommandFrame::disable(8), TORQUE);
        assert!(fw.armed());
        fw.status_for_frame(9);
        fw.on_command(4_000, 4, &enable(9, 1000), TORQUE);
        assert_eq!(fw.applied_torques(), (0.1, -0.1));
        assert_eq!(fw.last_command_seq(), 4);
    }

    #[test]
    fn watchdog_disarms_after_50_ms_without_commands_and_stays_off() {
        let mut fw = Firmware::new(50_000, 1.0);
        fw.status_for_frame(0);
        fw.on_command(0, 1, &CommandFrame::disable(0), TORQUE);
        fw.status_for_frame(1);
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
        fw.status_for_frame(61);
        fw.on_command(54_000, 5, &enable(61, 500), TORQUE);
        assert_eq!(fw.applied_torques(), (0.05, -0.05));
        assert!(!fw.watchdog_tripped());
    }

    #[test]
    fn torques_over_the_limit_are_clamped_and_flagged_once() {
        let mut fw = armed(CONFORMING);
        fw.on_command(100, 2, &enable(1, 30_000), TORQUE);
        assert_eq!(fw.applied_torques(), (1.0, -1.0));
        let s = fw.status_for_frame(2);
        assert!(s.contains(StatusFlags::TORQUE_CLAMPED_A) && s.contains(StatusFlags::TORQUE_CLAMPED_B));
        assert!(!fw.status_for_frame(3).contains(StatusFlags::TORQUE_CLAMPED_A));
    }

    #[test]
    fn an_out_of_order_command_is_ignored_flagged_and_does_not_feed_the_watchdog() {
        let mut fw = armed(CONFORMING);
        for k in 2..=10 {
            fw.status_for_frame(k);
        }
        assert_eq!(
            fw.on_command(10_000, 2, &enable(9, 1000), TORQUE).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(fw.applied_torques(), (0.1, -0.1));
        // Answers frame 8, older than frame 9 of the last applied command: ignored.
        let r = fw.on_command(30_000, 3, &enable(8, 3000), TORQUE);
        assert_eq!(r.outcome, CommandOutcome::OutOfOrder);
        assert_eq!(fw.applied_torques(), (0.1, -0.1), "not applied");
        assert_eq!(fw.last_command_seq(), 2);
        let s = fw.status_for_frame(11);
        assert!(s.contains(StatusFlags::COMMAND_REJECTED), "{s:?}");
        assert!(
            !fw.status_for_frame(12).contains(StatusFlags::COMMAND_REJECTED),
            "reported once"
        );
        // A late disable is ignored too (the motors stay on) ...
        assert_eq!(
            fw.on_command(31_000, 4, &CommandFrame::disable(7), TORQUE).outcome,
            CommandOutcome::OutOfOrder
        );
        assert_eq!(fw.enabled(), (true, true));
        // ... and neither restarted the watchdog: 50 ms after the command at 10 ms it trips.
        fw.tick(60_001);
        assert!(fw.watchdog_tripped() && !fw.armed());
        // The same frame answered twice is in order (not older).
        let mut fw = armed(CONFORMING);
        fw.on_command(1_000, 2, &enable(1, 100), TORQUE);
        assert_eq!(
            fw.on_command(1_100, 3, &enable(1, 200), TORQUE).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(fw.last_command_seq(), 3);
    }

    #[test]
    fn a_command_answering_a_frame_not_sent_is_ignored() {
        let mut fw = Firmware::with_options(CONFORMING);
        // Nothing sent yet (a command from before a restart).
        let r = fw.on_command(0, 9, &CommandFrame::disable(5_000), TORQUE);
        assert_eq!((r.outcome, r.frames_behind), (CommandOutcome::OutOfOrder, None));
        assert!(fw.status_for_frame(0).contains(StatusFlags::COMMAND_REJECTED));
        fw.status_for_frame(1);
        // Answers frame 5000 of the previous power cycle: it would block every answer to
        // the new frames 0..5000 if it counted as the last applied one.
        assert_eq!(
            fw.on_command(100, 10, &CommandFrame::disable(5_000), TORQUE).outcome,
            CommandOutcome::OutOfOrder
        );
        assert_eq!(
            fw.on_command(200, 11, &CommandFrame::disable(1), TORQUE).outcome,
            CommandOutcome::Rearmed
        );
    }

    #[test]
    fn out_of_order_compares_across_the_seq_wrap() {
        let mut fw = Firmware::with_options(CONFORMING);
        let start = u32::MAX - 2;
        fw.status_for_frame(start);
        fw.on_command(0, 1, &CommandFrame::disable(start), TORQUE);
        for k in 0..6u32 {
            fw.status_for_frame(start.wrapping_add(k));
        }
        // Newest is 2 (wrapped); the last applied answered MAX - 2.
        assert_eq!(
            fw.on_command(1_000, 2, &enable(1, 100), TORQUE).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(
            fw.on_command(1_100, 3, &enable(u32::MAX, 100), TORQUE).outcome,
            CommandOutcome::OutOfOrder
        );
        assert_eq!(
            fw.on_command(1_200, 4, &enable(2, 100), TORQUE).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(
            fw.on_command(1_300, 5, &enable(3, 100), TORQUE).outcome,
            CommandOutcome::OutOfOrder,
            "not sent yet"
        );
    }

    #[test]
    fn accept_out_of_order_applies_them_anyway() {
        let mut fw = armed(FirmwareOptions {
            accept_out_of_order: true,
            ..CONFORMING
        });
        fw.status_for_frame(2);
        fw.on_command(2_000, 2, &enable(2, 1000), TORQUE);
        let r = fw.on_command(3_000, 3, &enable(0, 2000), TORQUE);
        assert_eq!(r.outcome, CommandOutcome::Applied);
        assert_eq!(fw.applied_torques(), (0.2, -0.2));
        assert!(!fw.status_for_frame(3).contains(StatusFlags::COMMAND_REJECTED));
    }

    #[test]
    fn a_watchdog_of_zero_never_trips() {
        let mut fw = armed(FirmwareOptions {
            watchdog_us: 0,
            ..CONFORMING
        });
        fw.on_command(1_000, 2, &enable(1, 1000), TORQUE);
        fw.tick(3_600_000_000);
        assert!(fw.armed() && !fw.watchdog_tripped());
        assert_eq!(fw.applied_torques(), (0.1, -0.1));
    }

    #[test]
    fn stale_enables_are_those_answering_two_or_more_frames_back() {
        let mut fw = armed(CONFORMING);
        for k in 2..=5 {
            fw.status_for_frame(k);
        }
        let r = fw.on_command(0, 2, &enable(5, 0), TORQUE);
        assert_eq!((r.frames_behind, r.is_stale_enable()), (Some(0), false));
        let mut fw2 = fw.clone();
        let r = fw2.on_command(0, 3, &enable(4, 0), TORQUE);
        assert_eq!((r.frames_behind, r.is_stale_enable()), (Some(1), false));
        // Counted even when the firmware ignores it.
        let r = fw.on_command(0, 3, &enable(3, 0), TORQUE);
        assert_eq!((r.frames_behind, r.is_stale_enable()), (Some(2), true));
        assert_eq!(r.outcome, CommandOutcome::OutOfOrder);
        // A stale disable is not a stale enable.
        assert!(!fw.on_command(0, 4, &CommandFrame::disable(1), TORQUE).is_stale_enable());
    }

    #[test]
    fn the_estop_disarms_refuses_rearm_while_pressed_and_leaves_the_rig_disarmed() {
        let mut fw = armed(CONFORMING);
        fw.on_command(1_000, 2, &enable(1, 1000), TORQUE);
        assert_eq!(fw.enabled(), (true, true));
        fw.press_estop();
        assert!(fw.estop() && !fw.armed());
        assert_eq!(fw.applied_torques(), (0.0, 0.0));
        assert_eq!(fw.enabled(), (false, false));
        for k in 2..=5 {
            let s = fw.status_for_frame(k);
            assert!(s.contains(StatusFlags::ESTOP | StatusFlags::DISARMED), "{s:?}");
            assert!(!s.contains(StatusFlags::WATCHDOG_TRIPPED), "{s:?}");
            // The handshake is refused while it is pressed ...
            assert_eq!(
                fw.on_command(2_000, 10 + k, &CommandFrame::disable(k), TORQUE).outcome,
                CommandOutcome::Applied
            );
            assert!(!fw.armed());
            // ... and so is every enable.
            assert_eq!(
                fw.on_command(2_100, 20 + k, &enable(k, 1000), TORQUE).outcome,
                CommandOutcome::Refused
            );
        }
        fw.press_estop();
        fw.release_estop();
        assert!(!fw.estop() && !fw.armed(), "released: still disarmed");
        let s = fw.status_for_frame(6);
        assert!(
            s.contains(StatusFlags::DISARMED) && !s.contains(StatusFlags::ESTOP),
            "{s:?}"
        );
        assert_eq!(fw.applied_torques(), (0.0, 0.0));
        // Enables alone do not switch the motors on; a disable answering a frame sent
        // while it was pressed does not re-arm; one answering a frame after does.
        assert_eq!(
            fw.on_command(3_000, 30, &enable(6, 1000), TORQUE).outcome,
            CommandOutcome::Refused
        );
        assert!(!rearms(&fw, 5));
        assert_eq!(
            fw.on_command(3_100, 31, &CommandFrame::disable(6), TORQUE).outcome,
            CommandOutcome::Rearmed
        );
        fw.status_for_frame(7);
        fw.on_command(3_200, 32, &enable(7, 1000), TORQUE);
        assert_eq!(fw.applied_torques(), (0.1, -0.1));
        assert!(!fw.status_for_frame(8).contains(StatusFlags::ESTOP));
    }

    /// Whether a disable answering `answers` (sent on a clone) re-arms `fw`.
    fn rearms(fw: &Firmware, answers: u32) -> bool {
        let mut f = fw.clone();
        f.on_command(0, 1, &CommandFrame::disable(answers), TORQUE);
        f.armed()
    }

    #[test]
    fn the_rearm_window_holds_across_the_seq_wrap() {
        let mut fw = Firmware::with_options(CONFORMING);
        let d = u32::MAX - 1;
        fw.status_for_frame(d.wrapping_sub(1));
        fw.status_for_frame(d);
        assert_eq!(fw.disarm_seq(), Some(d.wrapping_sub(1)));
        // Disarmed at MAX - 2; frames up to 2 (wrapped) sent.
        for k in 1..=4u32 {
            fw.status_for_frame(d.wrapping_add(k));
        }
        assert_eq!(fw.newest_seq(), Some(2));
        let disarm = d.wrapping_sub(1);
        assert!(!rearms(&fw, disarm.wrapping_sub(1)), "before the first DISARMED frame");
        for ans in [disarm, u32::MAX, 0, 1, 2] {
            assert!(rearms(&fw, ans), "answers {ans}, inside [{disarm}, 2]");
        }
        assert!(!rearms(&fw, 3), "a frame not sent yet");
        assert!(!rearms(&fw, 1 << 31), "half the range away");
    }

    #[test]
    fn the_rearm_test_never_flips_however_long_the_rig_stays_disarmed() {
        // Exactly at 2^31 frames: disarm_seq moves to 2^30 frames behind the newest.
        let mut fw = Firmware::with_options(CONFORMING);
        let d = 1_000u32;
        fw.status_for_frame(d);
        fw.status_for_frame(d.wrapping_add(SEQ_HALF_RANGE - 1));
        assert_eq!(fw.disarm_seq(), Some(d), "2^31 - 1 frames disarmed: unchanged");
        assert!(rearms(&fw, d) && rearms(&fw, d.wrapping_add(SEQ_HALF_RANGE - 1)));
        let now = d.wrapping_add(SEQ_HALF_RANGE);
        fw.status_for_frame(now);
        assert_eq!(fw.disarm_seq(), Some(now.wrapping_sub(SEQ_KEEP_BEHIND)));
        // A plain `seq_at_or_after(answers, disarm_seq)` would refuse the fresh answer
        // now; the window accepts it and still refuses one from before the disarm.
        assert!(!seq_at_or_after(now, d));
        assert!(rearms(&fw, now));
        assert!(!rearms(&fw, d.wrapping_sub(1)));

        // Three times round the seq range, disarmed all along, in strides of frames the
        // firmware skipped (as after stalls): after every frame a fresh answer re-arms and
        // an answer from before the disarm does not.
        let mut fw = Firmware::with_options(CONFORMING);
        let start = 17u32;
        fw.status_for_frame(start);
        let stride: u32 = 65_537;
        let mut seq = start;
        let mut walked: u64 = 0;
        let mut steps = 0u32;
        while walked < 3 << 32 {
            seq = seq.wrapping_add(stride);
            walked += u64::from(stride);
            assert!(fw.status_for_frame(seq).contains(StatusFlags::DISARMED));
            let disarm = fw.disarm_seq().expect("disarmed");
            assert!(seq.wrapping_sub(disarm) < SEQ_HALF_RANGE, "after {walked} frames");
            if steps.is_multiple_of(97) {
                assert!(rearms(&fw, seq), "after {walked} frames");
                assert!(rearms(&fw, seq.wrapping_sub(stride)), "after {walked} frames");
                assert!(!rearms(&fw, disarm.wrapping_sub(1)), "after {walked} frames");
                // The frame before the disarm, while its number has not come round again.
                if (1 << 31..1 << 32).contains(&walked) {
                    assert!(!rearms(&fw, start.wrapping_sub(1)), "after {walked} frames");
                }
            }
            steps += 1;
        }
        assert!(rearms(&fw, seq));
    }

    #[test]
    fn seq_windows_wrap() {
        assert!(seq_in_window(5, 5, 5));
        assert!(seq_in_window(u32::MAX, u32::MAX - 1, 3));
        assert!(seq_in_window(1, u32::MAX - 1, 3));
        assert!(!seq_in_window(4, u32::MAX - 1, 3));
        assert!(!seq_in_window(u32::MAX - 2, u32::MAX - 1, 3));
    }
}
