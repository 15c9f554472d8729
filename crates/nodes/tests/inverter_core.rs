//! vsj-inverter's decisions stepped deterministically, with no bus and no processes:
//! start-up from slack strings, resume after a restart under a held joint, setpoint
//! answers and rejections, the far re-plan, an experiment standing in and handing back,
//! and the status re-offer for late subscribers.
//!
//! The plant is ideal (`inverter_bench`): the motors are where the previous reference put
//! them, and the joint is at the static equilibrium of those motor angles.

mod inverter_bench;

use inverter_bench::*;
use vsj_bus::{JointSetpoint, MotorReference, SensorSample, SetpointReason, SetpointStatus};
use vsj_control::{InversionError, JointTarget, MotorAngles};
use vsj_nodes::inverter::{CycleOutput, FAR_CYCLES, InverterEvent, REOFFER_PERIOD_NS, StatusReoffer};

const EXPERIMENT: u64 = MotorReference::EXPERIMENT_SETPOINT_ID;
const HANDBACK: u64 = MotorReference::EXPERIMENT_HANDBACK_CYCLES;

#[test]
fn a_cold_start_moves_smoothly_from_the_measured_motors_to_the_initial_setpoint() {
    let mut b = Bench::new();
    // Motors disabled, strings slack: nothing to resume.
    let s = b.sample(b.motors, 0);
    let out = b.step(Some(s), &[], &[]);
    assert_eq!(
        out.events,
        vec![InverterEvent::StartingFromMeasured { motors: b.motors }]
    );
    let r = out.reference.expect("reference");
    assert_eq!((r.seq, r.setpoint_id), (1, 0));
    assert_eq!(angles(&r), b.motors, "the first reference is where the motors are");
    assert!(out.statuses.is_empty() && out.reoffer.is_none());
    let refs = b.settle();
    let initial = b.motors_for(0.0, 7.0);
    assert!(
        distance(b.motors, initial) < 1e-9,
        "settled at {:?}, not {initial:?}",
        b.motors
    );
    assert!(refs.len() > 100, "a transition, not a step: {} cycles", refs.len());
    let acc = b.core.tracker().accepted();
    assert_eq!((acc.theta_j, acc.stiffness), (0.0, 7.0));
}

#[test]
fn a_restart_under_a_held_joint_keeps_it_where_it_is() {
    // Away from the initial setpoint (0 deg, 7 N m/rad): a restart must not pull it there.
    let mut b = Bench::new();
    b.motors = b.motors_for(-30.0, 9.0);
    let out = b.cycle(&[], &[]);
    let [InverterEvent::ResumedHeldJoint { setpoint, motors }] = out.events[..] else {
        panic!("{:?}", out.events);
    };
    assert_eq!(motors, b.motors);
    assert!((setpoint.theta_j.to_degrees() + 30.0).abs() < 0.01, "{setpoint:?}");
    assert!((setpoint.stiffness - 9.0).abs() < 0.01, "{setpoint:?}");
    let r = out.reference.expect("reference");
    assert_eq!(angles(&r), motors);
    assert_eq!((r.omega_a_ref, r.omega_b_ref), (0.0, 0.0));
    for _ in 0..300 {
        let r = b.cycle(&[], &[]).reference.expect("reference");
        assert_eq!(angles(&r), motors, "the held joint stays held");
    }
    // Late subscribers are told the resumed setpoint, not the configured one.
    let offered = (0..300)
        .find_map(|_| b.cycle(&[], &[]).reoffer)
        .expect("a re-offer within 300 ms");
    let StatusReoffer::Publish(st) = offered else {
        panic!("{offered:?}");
    };
    assert!(st.is_accepted() && st.setpoint_id == 0);
    assert!((st.active_theta_j - setpoint.theta_j).abs() < 1e-12 && (st.active_stiffness - 9.0).abs() < 0.01);
}

#[test]
fn a_restart_without_both_strings_held_is_a_cold_start() {
    /// What keeps the first sample from counting as a held joint.
    type Change = fn(&mut SensorSample);
    let cases: [(&str, Change); 2] = [
        ("motors disabled", |s| s.io_flags = 0),
        ("string B below the tension margin", |s| s.force_b = 1.5),
    ];
    for (why, change) in cases {
        let mut b = Bench::new();
        b.motors = b.motors_for(-30.0, 9.0);
        let mut s = b.sample(b.motors, ENABLED);
        change(&mut s);
        let out = b.step(Some(s), &[], &[]);
        assert_eq!(
            out.events,
            vec![InverterEvent::StartingFromMeasured { motors: b.motors }],
            "{why}"
        );
        b.settle();
        assert!(
            distance(b.motors, b.motors_for(0.0, 7.0)) < 1e-9,
            "{why}: moved to the initial setpoint"
        );
    }
}

#[test]
fn an_accepted_setpoint_moves_the_reference_smoothly_to_it() {
    let mut b = Bench::holding(0.0, 7.0);
    let held = b.motors;
    let sp = setpoint(5, 20.0, 7.0);
    let out = b.cycle(&[sp], &[]);
    assert_eq!(out.events, vec![InverterEvent::Accepted(sp)]);
    let [st] = out.statuses[..] else {
        panic!("{:?}", out.statuses);
    };
    assert_eq!(
        (st.setpoint_id, st.is_accepted(), st.reason()),
        (5, true, Ok(SetpointReason::Ok))
    );
    assert_eq!((st.active_theta_j, st.active_stiffness), (sp.theta_j, 7.0));
    assert!(st.feasible_min < 7.0 && 7.0 <= st.feasible_max, "{st:?}");
    let r = out.reference.expect("reference");
    assert_eq!(r.setpoint_id, 5);
    assert!(distance(angles(&r), held) <= b.max_step_rad, "no jump: {r:?}");
    let refs = b.settle();
    assert!(refs.iter().all(|r| r.setpoint_id == 5));
    assert!(
        refs.iter().any(|r| r.omega_a_ref != 0.0),
        "velocity feed-forward on the way"
    );
    assert!(distance(b.motors, b.motors_for(20.0, 7.0)) < 1e-9);
}

#[test]
fn a_replayed_setpoint_is_answered_once() {
    let mut b = Bench::holding(0.0, 7.0);
    let sp = setpoint(5, 20.0, 7.0);
    assert_eq!(b.cycle(&[sp], &[]).statuses.len(), 1);
    // iceoryx2 history: the same setpoint again, alone or after itself.
    let out = b.cycle(&[sp, sp], &[]);
    assert!(out.statuses.is_empty() && out.events.is_empty(), "{out:?}");
    let out = b.step(None, &[sp], &[]);
    assert!(out.statuses.is_empty() && out.reference.is_none());
    // A new id with the same values is a new setpoint.
    assert_eq!(b.cycle(&[JointSetpoint { id: 6, ..sp }], &[]).statuses.len(), 1);
}

/// Sends `sp` to a joint held at 0 deg, 7 N m/rad; returns the status, the error logged,
/// and checks that the previous target stays (status and reference).
fn rejected(sp: JointSetpoint) -> (SetpointStatus, InversionError) {
    let mut b = Bench::holding(0.0, 7.0);
    let held = b.motors;
    let before = b.core.tracker().accepted();
    let out = b.cycle(&[sp], &[]);
    let ([st], [InverterEvent::Rejected { setpoint_id, error }]) = (&out.statuses[..], &out.events[..]) else {
        panic!("{out:?}");
    };
    assert_eq!((*setpoint_id, st.setpoint_id, st.is_accepted()), (sp.id, sp.id, false));
    assert_eq!(
        (st.active_theta_j, st.active_stiffness),
        (before.theta_j, before.stiffness)
    );
    assert_eq!(b.core.tracker().accepted(), before);
    for _ in 0..200 {
        let r = b.cycle(&[], &[]).reference.expect("reference");
        assert_eq!(angles(&r), held, "the previous target stays");
    }
    (*st, *error)
}

#[test]
fn an_infeasible_setpoint_is_rejected_with_its_reason_and_the_feasible_range() {
    let (st, e) = rejected(setpoint(6, 60.0, 5.0));
    assert_eq!(st.reason(), Ok(SetpointReason::BelowFloor));
    assert!(matches!(e, InversionError::Infeasible { .. }), "{e:?}");
    assert!(5.0 < st.feasible_min && st.feasible_min < st.feasible_max, "{st:?}");

    let (st, _) = rejected(setpoint(7, 0.0, 1000.0));
    assert_eq!(st.reason(), Ok(SetpointReason::AboveCeiling));
    assert!(7.0 < st.feasible_max && st.feasible_max < 1000.0, "{st:?}");

    let (st, e) = rejected(setpoint(8, 200.0, 7.0));
    assert_eq!(st.reason(), Ok(SetpointReason::OutOfRange));
    assert!(matches!(e, InversionError::OutOfRange { .. }), "{e:?}");
    // The range offered is the one at the nearest angle in range.
    assert!(st.feasible_min < st.feasible_max, "{st:?}");
}

#[test]
fn a_non_finite_or_unholdable_setpoint_is_rejected_as_invalid() {
    let sp = setpoint(9, 10.0, 7.0);
    let not_finite = [
        JointSetpoint {
            theta_j: f64::NAN,
            ..sp
        },
        JointSetpoint {
            stiffness: f64::INFINITY,
            ..sp
        },
        JointSetpoint {
            tau_e: f64::NEG_INFINITY,
            ..sp
        },
    ];
    for bad in not_finite {
        let (st, e) = rejected(bad);
        assert_eq!(st.reason(), Ok(SetpointReason::Invalid), "{bad:?}");
        assert_eq!(e, InversionError::NotFinite, "{bad:?}");
    }
    // An external torque no taut configuration within the motor limits can hold.
    let (st, e) = rejected(JointSetpoint { tau_e: 1e3, ..sp });
    assert_eq!(st.reason(), Ok(SetpointReason::Invalid));
    assert!(matches!(e, InversionError::TorqueNotHoldable { .. }), "{e:?}");
}

#[test]
fn motors_far_from_the_reference_for_20_cycles_are_brought_back_smoothly() {
    let mut b = Bench::holding(0.0, 7.0);
    let held = b.motors;
    // The rig's watchdog switched the motors off and the strings unwound by 3 rad.
    b.motors = offset(held, -3.0);
    let far = b.motors;
    let far_cycle = |b: &mut Bench, flags: u32| {
        let s = b.sample(far, flags);
        b.step(Some(s), &[], &[])
    };
    for _ in 0..FAR_CYCLES - 1 {
        let out = far_cycle(&mut b, ENABLED);
        assert!(out.events.is_empty());
        assert_eq!(angles(&out.reference.expect("reference")), held, "no re-plan yet");
    }
    // Cycles with the motors off or vsj-io holding neither count nor reset.
    for flags in [0, ENABLED | SensorSample::HOLD_ACTIVE] {
        for _ in 0..50 {
            assert!(far_cycle(&mut b, flags).events.is_empty());
        }
    }
    let out = far_cycle(&mut b, ENABLED);
    assert_eq!(out.events, vec![InverterEvent::ReplannedFromFar { motors: far }]);
    assert_eq!(
        angles(&out.reference.expect("reference")),
        far,
        "back from where the motors are"
    );
    let refs = b.settle();
    assert!(refs.len() > 30, "smoothly, not in a step");
    assert!(distance(b.motors, held) < 1e-9, "back at the accepted setpoint");

    // One cycle near the reference resets the count.
    for _ in 0..FAR_CYCLES - 1 {
        assert!(far_cycle(&mut b, ENABLED).events.is_empty());
    }
    b.cycle(&[], &[]);
    for _ in 0..FAR_CYCLES - 1 {
        assert!(far_cycle(&mut b, ENABLED).events.is_empty());
    }
}

#[test]
fn the_far_re_plan_waits_for_a_running_transition() {
    let mut b = Bench::holding(0.0, 7.0);
    b.cycle(&[setpoint(5, 40.0, 7.0)], &[]);
    // A motor left 3 rad behind while the transition runs: the transition goes on.
    for _ in 0..3 * FAR_CYCLES {
        let s = b.sample(offset(b.motors, -3.0), ENABLED);
        let out = b.step(Some(s), &[], &[]);
        assert!(out.events.is_empty(), "{out:?}");
        b.motors = angles(&out.reference.expect("reference"));
    }
}

/// An experiment's references, one per cycle, ramping the motors by 0.5 rad from `from`.
fn experiment_ref(seq: u64, from: MotorAngles, k: u64) -> MotorReference {
    let m = offset(from, 0.5 * k as f64 / 50.0);
    MotorReference {
        seq,
        setpoint_id: EXPERIMENT,
        theta_a_ref: m.theta_a,
        theta_b_ref: m.theta_b,
        ..MotorReference::default()
    }
}

/// Runs a 50-cycle experiment on `b` (the motors follow its references), with `during`
/// sent in its middle; returns the experiment's last reference and the events seen.
fn run_experiment(b: &mut Bench, during: &[JointSetpoint]) -> (MotorAngles, Vec<InverterEvent>) {
    let from = b.motors;
    let mut events = Vec::new();
    let mut last = from;
    for k in 1..=50 {
        let r = experiment_ref(b.seq + 1, from, k);
        let setpoints = if k == 25 { during } else { &[] };
        let out = b.cycle(setpoints, &[r]);
        assert_eq!(out.reference, None, "the inverter stands aside");
        assert!(out.statuses.is_empty(), "setpoints wait for the experiment's end");
        events.extend(out.events);
        last = angles(&r);
        b.motors = last;
    }
    assert!(b.core.standing_aside());
    (last, events)
}

/// Cycles after the experiment's last reference until the inverter publishes again;
/// returns that step's output and the cycles it took.
fn until_handed_back(b: &mut Bench) -> (CycleOutput, u64) {
    for n in 1..=2 * HANDBACK {
        let out = b.cycle(&[], &[]);
        if out.reference.is_some() {
            return (out, n);
        }
        assert!(out.events.is_empty(), "{out:?}");
    }
    panic!("no hand-back");
}

#[test]
fn an_experiment_takes_the_references_and_hands_them_back_where_it_left_them() {
    let mut b = Bench::holding(0.0, 7.0);
    let (last, events) = run_experiment(&mut b, &[]);
    assert_eq!(events, vec![InverterEvent::StandingAside], "said once");
    let (out, waited) = until_handed_back(&mut b);
    assert_eq!(waited, HANDBACK + 1, "takes over the cycle after the hand-back margin");
    assert_eq!(out.events, vec![InverterEvent::ExperimentOver], "said once");
    let r = out.reference.expect("reference");
    assert_eq!(
        angles(&r),
        last,
        "continues from the experiment's last reference, no jump"
    );
    assert!(!b.core.standing_aside());
    // And holds there: the accepted setpoint is the joint where the experiment left it.
    for _ in 0..300 {
        let out = b.cycle(&[], &[]);
        assert!(out.events.is_empty());
        assert_eq!(angles(&out.reference.expect("reference")), last);
    }
    let acc = b.core.tracker().accepted();
    let theta_j = b.sample(last, ENABLED).theta_j;
    assert!((acc.theta_j - theta_j).abs() < 1e-12, "{acc:?}");
}

#[test]
fn a_setpoint_sent_during_an_experiment_is_answered_at_the_hand_back() {
    let mut b = Bench::holding(0.0, 7.0);
    let sp = setpoint(11, 10.0, 7.0);
    let (last, _) = run_experiment(&mut b, &[sp]);
    let (out, _) = until_handed_back(&mut b);
    assert_eq!(
        out.events,
        vec![InverterEvent::ExperimentOver, InverterEvent::Accepted(sp)]
    );
    assert_eq!(out.statuses.len(), 1);
    assert!(out.statuses[0].is_accepted() && out.statuses[0].setpoint_id == 11);
    let r = out.reference.expect("reference");
    assert!(
        distance(angles(&r), last) <= b.max_step_rad,
        "the way to the setpoint starts at the experiment's last reference: {r:?} vs {last:?}"
    );
    b.motors = angles(&r);
    b.settle();
    assert!(distance(b.motors, b.motors_for(10.0, 7.0)) < 1e-9);
}

#[test]
fn an_inverter_started_during_an_experiment_takes_over_at_its_end() {
    let mut b = Bench::new();
    b.motors = b.motors_for(15.0, 8.0);
    let (last, events) = run_experiment(&mut b, &[]);
    assert_eq!(
        events,
        vec![InverterEvent::StandingAside],
        "no start-up move under an experiment"
    );
    let (out, _) = until_handed_back(&mut b);
    assert_eq!(out.events, vec![InverterEvent::ExperimentOver]);
    assert_eq!(angles(&out.reference.expect("reference")), last);
    for _ in 0..100 {
        let out = b.cycle(&[], &[]);
        assert!(out.events.is_empty(), "no start-up later either: {out:?}");
        assert_eq!(angles(&out.reference.expect("reference")), last);
    }
}

#[test]
fn the_inverters_own_references_do_not_count_as_an_experiment() {
    let mut b = Bench::holding(0.0, 7.0);
    for _ in 0..10 {
        let own = b.cycle(&[], &[]).reference.expect("reference");
        let out = b.cycle(&[], &[own]);
        assert!(out.reference.is_some() && out.events.is_empty());
    }
}

#[test]
fn setpoints_before_the_first_sample_are_the_start_up_target() {
    let mut b = Bench::new();
    let sp = setpoint(3, 20.0, 7.0);
    let out = b.step(None, &[sp], &[]);
    assert_eq!(out.statuses.len(), 1);
    assert!(out.statuses[0].is_accepted() && out.reference.is_none());
    let s = b.sample(b.motors, 0);
    let out = b.step(Some(s), &[], &[]);
    assert_eq!(out.reference.expect("reference").setpoint_id, 3);
    b.settle();
    assert!(distance(b.motors, b.motors_for(20.0, 7.0)) < 1e-9);
}

#[test]
fn the_status_is_re_offered_to_late_subscribers_five_times_a_second() {
    let mut b = Bench::holding(0.0, 7.0);
    let mut offers = Vec::new();
    for _ in 0..1000 {
        if let Some(o) = b.cycle(&[], &[]).reoffer {
            offers.push((b.now_ns, o));
        }
    }
    assert_eq!(offers.len(), 5, "every {REOFFER_PERIOD_NS} ns over 1 s");
    assert!(offers.windows(2).all(|w| w[1].0 - w[0].0 == REOFFER_PERIOD_NS));
    let (_, StatusReoffer::Publish(st)) = offers[0] else {
        panic!("{offers:?}");
    };
    let acc = b.core.tracker().accepted();
    assert_eq!(
        (st.setpoint_id, st.is_accepted(), st.reason()),
        (0, true, Ok(SetpointReason::Ok))
    );
    assert_eq!((st.active_theta_j, st.active_stiffness), (acc.theta_j, acc.stiffness));
    assert!(st.feasible_min < acc.stiffness && acc.stiffness <= st.feasible_max);
    // Once a setpoint is answered, its status is in the publisher's history.
    b.cycle(&[setpoint(4, 5.0, 7.0)], &[]);
    let next = (0..300).find_map(|_| b.cycle(&[], &[]).reoffer);
    assert_eq!(next, Some(StatusReoffer::RefreshConnections));
}

#[test]
fn the_feed_forward_is_the_static_load_torque_at_the_reference() {
    let mut b = Bench::holding(20.0, 9.0);
    let s = b.sample(b.motors, ENABLED);
    let r = b.step(Some(s), &[], &[]).reference.expect("reference");
    let (pa, pb) = b.joint.lengths(s.theta_j);
    assert_eq!(r.tau_ff_a, b.joint.strings.torque(r.theta_a_ref, pa));
    assert_eq!(r.tau_ff_b, b.joint.strings.torque(r.theta_b_ref, pb));
    assert!(r.tau_ff_a > 0.0 && r.tau_ff_b > 0.0);
    // A joint sensor reading that is not a number: the accepted joint angle stands in.
    let s = SensorSample {
        theta_j: f64::NAN,
        ..b.sample(b.motors, ENABLED)
    };
    let r = b.step(Some(s), &[], &[]).reference.expect("reference");
    let (pa, _) = b.joint.lengths(b.core.tracker().accepted().theta_j);
    assert_eq!(r.tau_ff_a, b.joint.strings.torque(r.theta_a_ref, pa));
}

#[test]
fn an_initial_stiffness_infeasible_on_this_rig_is_clamped_and_said() {
    assert_eq!(Bench::new().core.startup_event(), None);
    let mut cfg = inverter_cfg();
    cfg.initial.stiffness = 0.5;
    let b = Bench::with(cfg);
    let Some(InverterEvent::InitialStiffnessClamped(c)) = b.core.startup_event() else {
        panic!("{:?}", b.core.startup_event());
    };
    assert_eq!(c.configured.stiffness, 0.5);
    assert!(
        c.range.min < c.held_stiffness && c.held_stiffness < c.range.max,
        "{c:?}"
    );
    assert_eq!(b.core.tracker().accepted().stiffness, c.held_stiffness);
    assert!(InverterEvent::InitialStiffnessClamped(c).is_warning());
}

#[test]
fn the_log_lines_read_as_before() {
    let m = MotorAngles {
        theta_a: 250.0,
        theta_b: 251.5,
    };
    let lines = [
        (
            InverterEvent::Accepted(setpoint(5, 20.0, 7.0)),
            "setpoint 5: 20.00 deg, 7.000 N m/rad, tau_e 0.000 N m: accepted",
        ),
        (
            InverterEvent::Rejected {
                setpoint_id: 6,
                error: InversionError::NotFinite,
            },
            "setpoint 6 rejected: the setpoint has a non-finite value",
        ),
        (
            InverterEvent::ResumedHeldJoint {
                setpoint: JointTarget {
                    theta_j: -30f64.to_radians(),
                    stiffness: 9.0,
                    tau_e: 0.0,
                },
                motors: m,
            },
            "resuming a held joint: -30.00 deg, 9.000 N m/rad, motors at (250.00, 251.50) rad",
        ),
        (
            InverterEvent::StartingFromMeasured { motors: m },
            "starting from the measured motor angles (250.0, 251.5) rad",
        ),
        (
            InverterEvent::ReplannedFromFar { motors: m },
            "motors far from their reference (250.0, 251.5) rad: moving back smoothly",
        ),
        (
            InverterEvent::StandingAside,
            "an experiment publishes the motor references: standing aside",
        ),
        (
            InverterEvent::ExperimentOver,
            "experiment over: continuing from its last reference",
        ),
    ];
    for (event, line) in lines {
        assert_eq!(event.to_string(), line);
    }
}

#[test]
fn the_core_is_deterministic() {
    let script = || {
        let mut b = Bench::new();
        let mut outs = Vec::new();
        for k in 0..1500u64 {
            let setpoints = match k {
                300 => vec![setpoint(1, 20.0, 9.0)],
                400 => vec![setpoint(2, 60.0, 5.0)],
                _ => vec![],
            };
            outs.push(b.cycle(&setpoints, &[]));
        }
        outs
    };
    assert_eq!(script(), script());
}
