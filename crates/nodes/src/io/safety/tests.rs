//! Every row of the safety policy's table, frame by frame on a simulated rig clock.

use super::*;

const PERIOD_US: u64 = 1000;
/// Host arrival minus rig time of a promptly read frame, ns.
const TRANSPORT_NS: u64 = 40_000;

fn cfg() -> SafetyConfig {
    SafetyConfig {
        frame_rate_hz: 1000.0,
        rearm_after_watchdog: RearmPolicy::Auto,
        hold_limit_nm: 0.8,
    }
}

/// A rig sending a frame every period, read promptly.
struct Rig {
    policy: SafetyPolicy,
    seq: u32,
    t_us: u64,
    period_us: u64,
    status: StatusFlags,
}

impl Rig {
    fn new(cfg: SafetyConfig) -> Rig {
        Rig {
            policy: SafetyPolicy::new(cfg),
            seq: 0,
            t_us: 1_000_000,
            period_us: PERIOD_US,
            status: StatusFlags::EMPTY,
        }
    }

    fn frame_at(&mut self, seq: u32, t_us: u64, rx_delay_ns: u64) -> FrameVerdict {
        self.seq = seq;
        self.t_us = t_us;
        let v = self.policy.on_frame(
            &Header::sensor(seq, t_us),
            self.status,
            t_us * 1000 + TRANSPORT_NS + rx_delay_ns,
        );
        if v.drive != Drive::Off {
            self.policy.note_applied(match v.drive {
                Drive::Freeze(a, b) => (a, b),
                _ => (0.3, -0.2),
            });
        } else {
            self.policy.note_applied((0.0, 0.0));
        }
        v
    }

    fn next(&mut self) -> FrameVerdict {
        let (seq, t) = (self.seq.wrapping_add(1), self.t_us + self.period_us);
        self.frame_at(seq, t, 0)
    }

    /// Frames until the controller drives; their count.
    fn until_driving(&mut self) -> usize {
        for n in 1..=1000 {
            if self.next().drive == Drive::Controller {
                return n;
            }
        }
        panic!("never drove: {:?}", self.policy.state());
    }

    fn run(&mut self, frames: usize) -> Vec<FrameVerdict> {
        (0..frames).map(|_| self.next()).collect()
    }

    fn events(&mut self) -> Vec<SafetyEvent> {
        self.policy.drain_events().collect()
    }
}

fn up() -> Rig {
    let mut r = Rig::new(cfg());
    r.until_driving();
    r.events();
    r
}

#[test]
fn a_new_link_is_checked_then_re_enabled_by_the_hold_law_before_the_controller_drives() {
    let mut r = Rig::new(cfg());
    let first = r.next();
    assert_eq!((first.drive, first.state), (Drive::Off, SafetyState::CheckingLink));
    assert!(first.io_flags & SensorSample::MOTORS_HELD_OFF != 0);
    let v = r.run(40);
    let off = v.iter().take_while(|v| v.drive == Drive::Off).count() + 1;
    // The link check needs 8 frames; the rate needs 16 periods (17 frames): 16 off.
    assert_eq!(off, 16);
    let hold = v.iter().filter(|v| v.drive == Drive::Hold).count();
    assert!(v.iter().any(|v| v.hold_restart));
    assert!(
        v.iter()
            .filter(|v| v.drive == Drive::Hold)
            .all(|v| v.io_flags & SensorSample::REENABLING != 0 && v.state == SafetyState::Reenabling)
    );
    assert!(hold > 0);
    let n = r.until_driving();
    assert_eq!(off + hold + n - 1, 16 + 50, "50 ms of hold law at 1 kHz");
    let ev = r.events();
    assert!(ev.contains(&SafetyEvent::LinkUp) && ev.contains(&SafetyEvent::Reenabling));
}

#[test]
fn frames_that_waited_at_connect_do_not_pass_the_link_check() {
    let mut r = Rig::new(cfg());
    // 200 old frames read in one go (the same host time): their offsets spread by 200 ms.
    let rx = 1_000_000 * 1000 + 200 * PERIOD_US * 1000;
    for i in 0..200u32 {
        let t = 1_000_000 + u64::from(i) * PERIOD_US;
        let v = r.policy.on_frame(&Header::sensor(i, t), StatusFlags::EMPTY, rx);
        assert_eq!(v.drive, Drive::Off, "frame {i} of a burst");
    }
    // Live frames then bring the link up.
    r.seq = 199;
    r.t_us = 1_000_000 + 199 * PERIOD_US;
    r.until_driving();
}

#[test]
fn a_sensor_fault_freezes_the_recent_mean_torque_clipped_then_disables_after_one_second() {
    let mut r = up();
    r.run(200); // applied (0.3, -0.2) all along
    r.status = StatusFlags::SENSOR_FAULT;
    let v = r.next();
    let Drive::Freeze(a, b) = v.drive else {
        panic!("{v:?}");
    };
    assert!((a - 0.3).abs() < 1e-9 && (b + 0.2).abs() < 1e-9);
    assert_eq!(v.state, SafetyState::SensorFault);
    assert!(v.io_flags & SensorSample::SENSOR_INVALID != 0);
    assert!(matches!(r.events()[..], [SafetyEvent::SensorFault { frozen }] if frozen == (a, b)));
    let v = r.run(999);
    assert!(
        v.iter().all(|v| v.drive == Drive::Freeze(a, b)),
        "the freeze holds still"
    );
    let v = r.run(5);
    assert!(
        v.iter()
            .all(|v| v.drive == Drive::Off && v.state == SafetyState::SensorFaultOff)
    );
    assert!(v.iter().all(|v| v.io_flags & SensorSample::SENSOR_INVALID != 0));
    assert_eq!(r.events(), vec![SafetyEvent::SensorFaultTimeout], "logged once");
    r.status = StatusFlags::EMPTY;
    let v = r.next();
    assert_eq!(v.drive, Drive::Hold, "a gentle re-enable after the fault");
    assert!(v.hold_restart && v.io_flags & SensorSample::SENSOR_INVALID == 0);
    assert_eq!(r.until_driving(), 50);
}

#[test]
fn a_short_sensor_fault_also_re_enables_by_the_hold_law() {
    let mut r = up();
    r.status = StatusFlags::SENSOR_FAULT;
    r.run(20);
    r.status = StatusFlags::EMPTY;
    let v = r.next();
    assert!(v.drive == Drive::Hold && v.hold_restart);
}

#[test]
fn the_freeze_is_clipped_to_the_hold_limit() {
    let mut p = SafetyPolicy::new(cfg());
    for _ in 0..100 {
        p.note_applied((1.0, -f64::INFINITY));
    }
    assert_eq!(p.freeze_torques(), (0.8, 0.0));
}

#[test]
fn an_end_stop_holds_then_lets_the_controller_drive_off_it_with_limited_torque() {
    let mut r = up();
    r.status = StatusFlags::END_STOP;
    let v = r.run(200);
    assert!(
        v.iter()
            .all(|v| v.drive == Drive::Hold && v.state == SafetyState::EndStop)
    );
    assert!(v.iter().all(|v| v.io_flags & SensorSample::REENABLING != 0));
    // Still at the stop after 200 ms: the controller may drive it off, torque-limited.
    let v = r.run(10);
    assert!(
        v.iter()
            .all(|v| v.drive == Drive::Limited(0.8) && v.state == SafetyState::EndStop)
    );
    assert!(v.iter().all(|v| {
        SensorSample {
            io_flags: v.io_flags,
            ..SensorSample::default()
        }
        .controller_drives()
    }));
    assert_eq!(r.events(), vec![SafetyEvent::EndStop]);
    r.status = StatusFlags::EMPTY;
    assert_eq!(r.next().drive, Drive::Controller);
    assert_eq!(r.events(), vec![SafetyEvent::EndStopCleared]);
}

#[test]
fn rx_errors_and_rejected_commands_are_counted_and_logged_rate_limited() {
    let mut r = up();
    r.status = StatusFlags::RX_ERROR | StatusFlags::COMMAND_REJECTED;
    let v = r.run(100);
    assert!(v.iter().all(|v| v.drive == Drive::Controller), "no reaction");
    let c = r.policy.counters();
    assert_eq!((c.rx_errors, c.commands_rejected), (100, 100));
    let ev = r.events();
    assert_eq!(
        ev,
        vec![
            SafetyEvent::RxErrors { total: 1 },
            SafetyEvent::CommandsRejected { total: 1 }
        ]
    );
    r.run(10_000); // 10 s later: logged again, with the total
    let ev = r.events();
    assert!(ev.contains(&SafetyEvent::RxErrors { total: 10_001 }));
    assert_eq!(ev.len(), 2);
}

#[test]
fn disarmed_is_off_and_re_arming_re_enables_gently() {
    let mut r = up();
    r.status = StatusFlags::DISARMED;
    let v = r.next();
    assert_eq!((v.drive, v.state), (Drive::Off, SafetyState::Disarmed));
    r.status = StatusFlags::EMPTY;
    assert_eq!(r.next().drive, Drive::Hold);
    assert_eq!(
        r.events(),
        vec![SafetyEvent::Disarmed, SafetyEvent::Armed, SafetyEvent::Reenabling]
    );
}

#[test]
fn a_watchdog_trip_re_arms_by_itself_when_the_rig_file_says_auto() {
    let mut r = up();
    r.status = StatusFlags::DISARMED | StatusFlags::WATCHDOG_TRIPPED;
    r.run(3);
    r.status = StatusFlags::EMPTY;
    assert_eq!(r.next().drive, Drive::Hold);
    assert!(
        r.events()
            .contains(&SafetyEvent::WatchdogTripped { needs_operator: false })
    );
    assert_eq!(r.policy.operator_arm(), ArmOutcome::NotRequired);
}

#[test]
fn a_watchdog_trip_waits_for_the_operator_when_the_rig_file_says_operator() {
    let mut r = Rig::new(SafetyConfig {
        rearm_after_watchdog: RearmPolicy::Operator,
        ..cfg()
    });
    r.until_driving();
    r.status = StatusFlags::DISARMED | StatusFlags::WATCHDOG_TRIPPED;
    r.run(3);
    r.status = StatusFlags::EMPTY; // the rig re-armed (vsj-io's disables did it)
    let v = r.run(500);
    assert!(
        v.iter()
            .all(|v| v.drive == Drive::Off && v.state == SafetyState::WatchdogAwaitingArm)
    );
    assert_eq!(r.policy.operator_arm(), ArmOutcome::Armed);
    assert_eq!(r.next().drive, Drive::Hold, "then the gentle re-enable");
    assert_eq!(r.until_driving(), 50);
}

#[test]
fn an_e_stop_keeps_the_motors_off_after_release_until_the_operator_arms() {
    let mut r = up();
    r.status = StatusFlags::ESTOP | StatusFlags::DISARMED;
    let v = r.run(100);
    assert!(v.iter().all(|v| v.drive == Drive::Off && v.state == SafetyState::Estop));
    assert_eq!(r.policy.operator_arm(), ArmOutcome::EstopActive, "not while pressed");
    r.status = StatusFlags::DISARMED; // released
    r.run(5);
    r.status = StatusFlags::EMPTY; // and re-armed by the handshake
    let v = r.run(2000);
    assert!(v.iter().all(|v| v.drive == Drive::Off && v.state == SafetyState::Estop));
    let ev = r.events();
    assert!(ev.contains(&SafetyEvent::EstopPressed) && ev.contains(&SafetyEvent::EstopReleased));
    assert_eq!(r.policy.operator_arm(), ArmOutcome::Armed);
    assert_eq!(r.next().drive, Drive::Hold);
    assert_eq!(r.until_driving(), 50);
    assert_eq!(r.policy.operator_arm(), ArmOutcome::NotRequired);
}

#[test]
fn a_rig_restart_is_a_new_link_and_counted() {
    let mut r = up();
    r.run(100);
    let v = r.frame_at(0, 5_000, 0); // seq and time back to (almost) 0
    assert!(v.rig_restarted);
    assert_eq!(v.drive, Drive::Off);
    assert_eq!(r.policy.counters().rig_restarts, 1);
    assert!(matches!(r.events()[0], SafetyEvent::RigRestarted { to_seq: 0, .. }));
    // Live frames: two to set the new time base (the rate is the rig's, kept), then the
    // gentle re-enable.
    assert_eq!(r.until_driving(), 1 + 50);
}

#[test]
fn a_restart_is_seen_by_time_even_when_seq_goes_on() {
    let mut r = up();
    let (seq, t) = (r.seq + 1, r.t_us - 10 * PERIOD_US);
    assert!(r.frame_at(seq, t, 0).rig_restarted);
}

#[test]
fn seq_gaps_are_counted_and_a_long_one_is_an_outage() {
    let mut r = up();
    let (seq, t) = (r.seq + 4, r.t_us + 4 * PERIOD_US);
    assert_eq!(r.frame_at(seq, t, 0).drive, Drive::Controller, "3 frames lost: go on");
    assert_eq!(r.policy.counters().seq_gaps, 3);
    let (seq, t) = (r.seq + 101, r.t_us + 101 * PERIOD_US);
    let v = r.frame_at(seq, t, 0);
    assert_eq!(v.drive, Drive::Hold, "100 ms lost: re-enable gently");
    assert_eq!(r.policy.counters().seq_gaps, 103);
    assert_eq!(
        r.events(),
        vec![
            SafetyEvent::SeqGap {
                missing: 3,
                span_us: 4 * PERIOD_US
            },
            SafetyEvent::SeqGap {
                missing: 100,
                span_us: 101 * PERIOD_US
            },
            SafetyEvent::Reenabling
        ]
    );
}

#[test]
fn seq_wraps_without_a_restart() {
    let mut r = Rig::new(cfg());
    r.seq = u32::MAX - 100;
    r.until_driving();
    let v = r.run(100);
    assert!(v.iter().all(|v| !v.rig_restarted && v.drive == Drive::Controller));
    assert!(r.seq < 100, "wrapped");
    assert_eq!(r.policy.counters().rig_restarts, 0);
}

#[test]
fn a_rig_at_500_hz_is_never_enabled_when_the_file_says_1000() {
    let mut r = Rig::new(cfg());
    r.period_us = 2000;
    let v = r.run(2000);
    assert!(v.iter().all(|v| v.drive == Drive::Off));
    assert!(v[100..].iter().all(|v| v.state == SafetyState::RateMismatch));
    let ev = r.events();
    assert!(
        ev.iter()
            .any(|e| matches!(e, SafetyEvent::RateMismatch { measured_hz, .. } if (measured_hz - 500.0).abs() < 1e-9))
    );
    assert_eq!(r.policy.measured_rate_hz(), Some(500.0));
}

#[test]
fn a_rate_within_two_percent_is_accepted() {
    let mut r = Rig::new(cfg());
    r.period_us = 1015; // 985 Hz
    r.until_driving();
    r.period_us = 1030; // 971 Hz
    let v = r.run(20);
    assert_eq!(v.last().map(|v| v.state), Some(SafetyState::RateMismatch));
}

#[test]
fn a_rig_at_500_hz_is_fine_when_the_file_says_500() {
    let mut r = Rig::new(SafetyConfig {
        frame_rate_hz: 500.0,
        ..cfg()
    });
    r.period_us = 2000;
    assert_eq!(
        r.until_driving(),
        17 + 25,
        "the re-enable is 50 ms of rig time: 25 frames"
    );
}

#[test]
fn stopping_is_off_whatever_else() {
    let mut r = up();
    r.policy.stop();
    let v = r.run(3);
    assert!(
        v.iter()
            .all(|v| v.drive == Drive::Off && v.state == SafetyState::Stopping)
    );
}

#[test]
fn a_reconnect_is_checked_again_and_keeps_the_e_stop_latch() {
    let mut r = up();
    r.status = StatusFlags::ESTOP;
    r.next();
    r.status = StatusFlags::EMPTY;
    r.policy.new_link();
    let v = r.run(300);
    assert!(v.iter().all(|v| v.drive == Drive::Off));
    assert_eq!(v.last().map(|v| v.state), Some(SafetyState::Estop));
}

#[test]
fn stale_frames_and_late_answers_are_counted() {
    let mut p = SafetyPolicy::new(cfg());
    p.note_stale();
    p.note_late_answer();
    p.note_late_answer();
    let c = p.counters();
    assert_eq!((c.stale_frames, c.late_answers), (1, 2));
}

#[test]
fn every_event_reads_as_a_sentence() {
    let all = [
        SafetyEvent::LinkUp,
        SafetyEvent::RigRestarted { from_seq: 5, to_seq: 0 },
        SafetyEvent::SeqGap {
            missing: 3,
            span_us: 4000,
        },
        SafetyEvent::Disarmed,
        SafetyEvent::WatchdogTripped { needs_operator: true },
        SafetyEvent::Armed,
        SafetyEvent::EstopPressed,
        SafetyEvent::EstopReleased,
        SafetyEvent::OperatorArmed,
        SafetyEvent::SensorFault { frozen: (0.1, 0.2) },
        SafetyEvent::SensorFaultTimeout,
        SafetyEvent::SensorFaultCleared,
        SafetyEvent::EndStop,
        SafetyEvent::EndStopCleared,
        SafetyEvent::RateMismatch {
            measured_hz: 500.0,
            expected_hz: 1000.0,
        },
        SafetyEvent::RateOk { measured_hz: 1000.0 },
        SafetyEvent::RxErrors { total: 4 },
        SafetyEvent::CommandsRejected { total: 4 },
        SafetyEvent::Reenabling,
    ];
    for e in all {
        assert!(e.to_string().len() > 5, "{e:?}");
    }
    assert!(SafetyEvent::EstopPressed.is_warning() && !SafetyEvent::LinkUp.is_warning());
}
