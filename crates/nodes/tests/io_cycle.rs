//! vsj-io's decisions driven frame by frame, without a port, a bus or a clock: the hold
//! law on a missed deadline, the re-arm handshake, controller activation at a cycle
//! boundary, stale and unusable commands, the torque limit, a lost controller and the
//! stop. Each test is what vsj-io does on the rig in that case.

use std::path::Path;
use std::time::Duration;

use vsj_bus::{ActivateResponse, SensorSample, TorqueCommand};
use vsj_model::RigParams;
use vsj_nodes::io::{CycleEnd, CycleStart, IoCycle};
use vsj_sim::{Rig, SimConfig};
use vsj_wire::{EnableFlags, Header, SensorFrame, StatusFlags};

fn cfg(file: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(file)
}

/// vsj-io's core on the stock rig, fed frames whose raw values come from the simulator.
struct Bench {
    core: IoCycle,
    params: RigParams,
    body: SensorFrame,
    seq: u32,
    t_us: u64,
}

const CONTROLLER: u64 = 7;
const OTHER: u64 = 9;

impl Bench {
    fn new() -> Bench {
        let params = RigParams::load(&cfg("rig.toml")).expect("rig");
        let sim = SimConfig::load(&cfg("sim.toml")).expect("sim");
        let mut rig = Rig::new(&params, &sim);
        rig.advance_to(1000);
        let (_, mut body) = rig.sample();
        body.status = StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED;
        let mut b = Bench {
            core: IoCycle::new(&params, Duration::from_micros(700)),
            params,
            body,
            seq: 0,
            t_us: 0,
        };
        b.warm_up();
        b
    }

    /// Frames until the safety policy lets a controller drive (link checked, rate
    /// known, re-enable hold done): what every new link goes through.
    fn warm_up(&mut self) {
        for _ in 0..200 {
            let start = self.begin();
            self.core.end(None).expect("an open cycle");
            if start.controller_drives {
                return;
            }
        }
        panic!(
            "the safety policy never let the controller drive: {:?}",
            self.core.safety_state()
        );
    }

    /// Starts the next cycle with the rig status `status`.
    fn begin_with(&mut self, status: StatusFlags) -> CycleStart {
        self.seq += 1;
        self.t_us += 1000;
        let body = SensorFrame { status, ..self.body };
        self.core
            .begin(&Header::sensor(self.seq, self.t_us), &body, self.t_us * 1000)
    }

    fn begin(&mut self) -> CycleStart {
        self.begin_with(self.body.status)
    }

    fn command(&self, controller_id: u64, seq: u64, torque: (f64, f64)) -> TorqueCommand {
        TorqueCommand {
            controller_id,
            seq,
            torque_a: torque.0,
            torque_b: torque.1,
            ..TorqueCommand::default()
        }
    }

    /// One whole cycle answered by `controller_id` with `torque` (offered like vsj-io
    /// reads it from the bus).
    fn cycle_answered(&mut self, controller_id: u64, torque: (f64, f64)) -> CycleEnd {
        let start = self.begin();
        let c = self.command(controller_id, start.sample.seq, torque);
        let answer = self.core.offer(&c).then_some(c);
        self.core.end(answer).expect("an open cycle")
    }

    /// One whole cycle with no answer in time.
    fn cycle_missed(&mut self) -> CycleEnd {
        self.begin();
        self.core.end(None).expect("an open cycle")
    }

    /// Makes `CONTROLLER` the active one (it answers a cycle in standby first).
    fn activate(&mut self) -> u64 {
        let start = self.begin();
        let c = self.command(CONTROLLER, start.sample.seq, (0.0, 0.0));
        assert!(!self.core.offer(&c), "no controller is active yet");
        self.core.end(None).expect("an open cycle");
        let a = self.core.activate(CONTROLLER, start.sample.seq);
        assert_eq!(a.response.accepted, 1);
        a.response.switched_at_seq
    }
}

#[test]
fn activation_needs_a_ready_controller_and_takes_effect_from_the_next_cycle() {
    let mut b = Bench::new();
    let start = b.begin();
    b.core.end(None);
    // Nobody answered yet: not ready; id 0 is never valid.
    let r = b.core.activate(OTHER, start.sample.seq);
    assert_eq!(
        (r.response.accepted, r.response.reason),
        (0, ActivateResponse::NOT_READY)
    );
    let r = b.core.activate(0, start.sample.seq);
    assert_eq!(
        (r.response.accepted, r.response.reason),
        (0, ActivateResponse::INVALID_ID)
    );
    assert_eq!(b.core.active_controller(), 0);
    // Before any controller is active, vsj-io reads the commands (to see who stands by)
    // but holds: no miss is counted.
    let end = b.cycle_answered(CONTROLLER, (0.1, 0.1));
    assert!(end.hold && !end.missed);
    let r = b.core.activate(CONTROLLER, u64::from(b.seq));
    assert_eq!(r.response.accepted, 1);
    assert_eq!(r.response.switched_at_seq, u64::from(b.seq) + 1);
    assert_eq!(r.switched_from, Some(0));
    // From the next cycle on, its commands drive the motors; the first cycles are a
    // hand-over (vsj-io polls up to the deadline for them).
    let start = b.begin();
    assert_eq!(start.sample.seq, r.response.switched_at_seq);
    assert!(start.in_handover && start.await_command);
    assert_eq!(start.sample.controller_id, CONTROLLER);
    let c = b.command(CONTROLLER, start.sample.seq, (0.2, -0.1));
    assert!(b.core.offer(&c));
    let end = b.core.end(Some(c)).expect("open");
    assert!(!end.hold && !end.missed);
    assert_eq!(end.torques, (0.2, -0.1));
    assert_eq!(end.frame.enable, EnableFlags::BOTH);
    for _ in 0..2 {
        assert!(b.begin().in_handover);
        b.core.end(None);
    }
    assert!(!b.begin().in_handover, "a hand-over lasts three cycles");
    // Asking again for the active one is accepted and changes nothing.
    let r = b.core.activate(CONTROLLER, u64::from(b.seq));
    assert_eq!((r.response.accepted, r.switched_from), (1, None));
}

#[test]
fn a_missed_deadline_holds_each_motor_where_it_was_and_counts_a_miss() {
    let mut b = Bench::new();
    b.activate();
    let before = b.begin();
    b.core.end(None);
    let end = b.cycle_missed();
    assert!(end.hold && end.missed);
    assert!(!end.hold_engaged, "the hold engaged at the first missed cycle");
    assert_eq!(b.core.deadline_misses(), 2);
    // The hold law: torque-limited, and it carries the strings' load (not zero).
    let limit = b.params.io.hold.torque_limit_nm;
    assert!(end.torques.0.abs() <= limit && end.torques.1.abs() <= limit);
    assert!(end.torques.0 != 0.0 && end.torques.1 != 0.0, "{:?}", end.torques);
    assert_eq!(end.frame.enable, EnableFlags::BOTH);
    // The next sample says so, with the torques applied.
    let s = b.begin().sample;
    assert!(s.io_flags & SensorSample::HOLD_ACTIVE != 0);
    assert_eq!((s.torque_a, s.torque_b), end.torques);
    assert_eq!(before.sample.theta_a, s.theta_a);
    // An answer in time releases the hold.
    let c = b.command(CONTROLLER, s.seq, (0.05, 0.05));
    assert!(b.core.offer(&c));
    let end = b.core.end(Some(c)).expect("open");
    assert!(!end.hold && !b.core.hold_active());
    assert_eq!(end.torques, (0.05, 0.05));
}

#[test]
fn the_hold_engages_at_the_first_miss() {
    let mut b = Bench::new();
    b.activate();
    b.cycle_answered(CONTROLLER, (0.0, 0.0));
    let end = b.cycle_missed();
    assert!(end.hold && end.missed && end.hold_engaged);
}

#[test]
fn a_stale_or_foreign_command_is_not_an_answer() {
    let mut b = Bench::new();
    b.activate();
    let start = b.begin();
    // The active controller's answer to the previous cycle, and another controller's
    // answer to this one: neither drives the motors.
    assert!(!b.core.offer(&b.command(CONTROLLER, start.sample.seq - 1, (0.3, 0.3))));
    assert!(!b.core.offer(&b.command(OTHER, start.sample.seq, (0.3, 0.3))));
    let end = b.core.end(None).expect("open");
    assert!(end.hold && end.missed);
    // Even if a caller passes a command for another cycle, it is not used.
    let start = b.begin();
    let stale = b.command(CONTROLLER, start.sample.seq - 1, (0.3, 0.3));
    let end = b.core.end(Some(stale)).expect("open");
    assert!(end.hold && end.missed);
    // The other controller is now ready to take over.
    assert_eq!(b.core.activate(OTHER, start.sample.seq).response.accepted, 1);
}

#[test]
fn torques_are_clamped_to_the_motor_limit_and_non_finite_ones_hold() {
    let mut b = Bench::new();
    b.activate();
    let tmax = b.params.motor.torque_max_nm;
    let end = b.cycle_answered(CONTROLLER, (50.0, -50.0));
    assert_eq!(end.torques, (tmax, -tmax));
    assert_eq!(end.frame.torque_a_raw, b.params.calibration.torque_counts(tmax));
    let end = b.cycle_answered(CONTROLLER, (f64::NAN, 0.1));
    assert!(end.hold && end.missed, "a NaN torque is no command");
    let end = b.cycle_answered(CONTROLLER, (0.1, f64::INFINITY));
    assert!(end.hold && end.missed);
    assert!(end.torques.0.is_finite() && end.torques.1.is_finite());
}

#[test]
fn a_disarmed_frame_is_answered_with_a_disable_then_the_rig_is_driven_again() {
    let mut b = Bench::new();
    b.activate();
    b.cycle_answered(CONTROLLER, (0.1, 0.1));
    // The rig disarmed (its watchdog, an E-stop released): vsj-io answers with a
    // disable, which re-arms it (protocol section 12), and waits for no command.
    let start = b.begin_with(StatusFlags::DISARMED);
    assert!(!start.await_command);
    let c = b.command(CONTROLLER, start.sample.seq, (0.4, 0.4));
    let end = b.core.end(Some(c)).expect("open");
    assert_eq!(end.frame.enable, EnableFlags::from_bits(0));
    assert_eq!(end.torques, (0.0, 0.0));
    assert!(!end.missed, "a disarmed cycle is no miss of the controller");
    // Armed again: first the hold law from the measured state, for 50 ms of rig time
    // (the controllers re-initialise meanwhile), whatever the controller asks.
    let armed = StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED;
    let start = b.begin_with(armed);
    let s = start.sample;
    assert_eq!((s.torque_a, s.torque_b), (0.0, 0.0), "the disable is what was applied");
    assert!(!start.controller_drives && s.has_io_flag(SensorSample::REENABLING));
    let c = b.command(CONTROLLER, s.seq, (0.7, 0.7));
    let end = b.core.end(Some(c)).expect("open");
    assert!(end.hold && end.frame.enable == EnableFlags::BOTH && end.torques != (0.7, 0.7));
    let mut hold_cycles = 1;
    loop {
        let start = b.begin_with(armed);
        if start.controller_drives {
            let c = b.command(CONTROLLER, start.sample.seq, (0.1, 0.2));
            assert!(b.core.offer(&c));
            let end = b.core.end(Some(c)).expect("open");
            assert_eq!((end.frame.enable, end.torques), (EnableFlags::BOTH, (0.1, 0.2)));
            break;
        }
        let end = b.core.end(None).expect("open");
        assert!(end.hold && !end.missed, "the re-enable hold is no miss");
        hold_cycles += 1;
        assert!(hold_cycles <= 60, "the re-enable lasts 50 ms");
    }
    assert_eq!(hold_cycles, 50, "50 ms at 1 kHz");
}

#[test]
fn twenty_misses_in_a_row_mark_the_controller_lost_and_one_answer_clears_it() {
    let mut b = Bench::new();
    b.activate();
    for _ in 0..20 {
        b.cycle_missed();
    }
    let s = b.begin().sample;
    assert!(s.io_flags & SensorSample::CONTROLLER_LOST != 0);
    let c = b.command(CONTROLLER, s.seq, (0.0, 0.0));
    assert!(b.core.offer(&c));
    b.core.end(Some(c));
    assert!(b.begin().sample.io_flags & SensorSample::CONTROLLER_LOST == 0);
}

#[test]
fn stopping_answers_frames_with_disables_then_is_done() {
    let mut b = Bench::new();
    b.activate();
    b.core.stop(3);
    for i in 0..3 {
        assert!(!b.core.stop_done(), "after {i} disables");
        let start = b.begin();
        assert!(!start.await_command);
        let end = b.core.end(None).expect("open");
        assert_eq!(end.frame.enable, EnableFlags::from_bits(0));
        assert!(!end.missed);
    }
    assert!(b.core.stop_done());
}

#[test]
fn commands_answer_their_frame_and_count_their_own_seq() {
    let mut b = Bench::new();
    b.activate();
    let start = b.begin();
    let c = b.command(CONTROLLER, start.sample.seq, (0.0, 0.0));
    b.core.offer(&c);
    let e1 = b.core.end(Some(c)).expect("open");
    let e2 = b.cycle_answered(CONTROLLER, (0.0, 0.0));
    assert_eq!(e1.frame.answers_seq, b.seq - 1);
    assert_eq!(e2.frame.answers_seq, b.seq);
    assert_eq!(e2.header.seq, e1.header.seq.wrapping_add(1));
    assert_eq!(e2.header.time_us, b.t_us, "a command echoes its frame's rig time");
    // No open cycle: nothing to end.
    assert!(b.core.end(None).is_none());
}

#[test]
fn a_new_link_forgets_the_hold() {
    let mut b = Bench::new();
    b.activate();
    b.cycle_missed();
    assert!(b.core.hold_active());
    b.core.reset_link();
    assert!(!b.core.hold_active());
    assert!(b.begin().sample.io_flags & SensorSample::HOLD_ACTIVE == 0);
}

#[test]
fn an_older_frame_of_a_read_is_published_stale_and_not_answered() {
    let mut b = Bench::new();
    b.activate();
    b.seq += 1;
    b.t_us += 1000;
    let s = b
        .core
        .skip(&Header::sensor(b.seq, b.t_us), &b.body, (b.t_us + 1000) * 1000);
    assert!(s.has_io_flag(SensorSample::STALE) && !s.controller_drives());
    assert_eq!(b.core.safety_counters().stale_frames, 1);
    // The newest frame of the read is the one answered.
    let end = b.cycle_answered(CONTROLLER, (0.1, 0.1));
    assert_eq!(end.torques, (0.1, 0.1));
}

#[test]
fn no_enable_is_sent_for_a_frame_when_a_newer_one_is_waiting() {
    let mut b = Bench::new();
    b.activate();
    let start = b.begin();
    let c = b.command(CONTROLLER, start.sample.seq, (0.1, 0.1));
    assert!(b.core.offer(&c));
    let end = b.core.end_with(Some(c), true).expect("open");
    assert!(!end.send, "a newer frame is in: this one is stale");
    assert_eq!(b.core.safety_counters().late_answers, 1);
    let end = b.cycle_answered(CONTROLLER, (0.1, 0.1));
    assert!(end.send);
    // A disable is always sent, stale or not.
    let start = b.begin_with(StatusFlags::DISARMED);
    let _ = start;
    let end = b.core.end_with(None, true).expect("open");
    assert!(end.send && end.frame.enable == EnableFlags::from_bits(0));
}

#[test]
fn the_operator_arm_request_answers_whether_anything_was_latched() {
    let mut b = Bench::new();
    let arm = vsj_bus::ActivateRequest::OPERATOR_ARM;
    let a = b.core.activate(arm, 1);
    assert_eq!(
        (a.response.accepted, a.response.reason),
        (1, ActivateResponse::ARM_NOT_REQUIRED)
    );
    b.begin_with(StatusFlags::ESTOP | StatusFlags::DISARMED);
    b.core.end(None);
    let a = b.core.activate(arm, 1);
    assert_eq!(
        (a.response.accepted, a.response.reason),
        (0, ActivateResponse::ESTOP_ACTIVE)
    );
    for _ in 0..100 {
        let start = b.begin_with(StatusFlags::MOTOR_A_ENABLED);
        assert!(!start.controller_drives, "released, but latched");
        let end = b.core.end(None).expect("open");
        assert_eq!(end.frame.enable, EnableFlags::from_bits(0));
    }
    assert_eq!(b.core.safety_state(), vsj_bus::SafetyState::Estop);
    let a = b.core.activate(arm, 1);
    assert_eq!((a.response.accepted, a.response.reason), (1, ActivateResponse::ARMED));
    assert!(a.switched_from.is_none(), "an arm is no controller switch");
    let end = b.cycle_missed();
    assert_eq!(end.frame.enable, EnableFlags::BOTH, "the hold law re-enables");
}
