//! End to end, issue 4: the whole process set on the simulator under `vsj up`, real
//! processes, real iceoryx2, a real pty. A setpoint goes in with `vsj setpoint`; the test
//! watches the simulator's ground truth and the estimator on the bus and checks the
//! joint's state 3 s (rig time) after the setpoint was accepted.

use std::time::{Duration, Instant};

use vsj_bus::{Bus, CycleTiming, SimTruth, StiffnessEstimate};

mod common;
use common::*;

/// Everything observed on the bus for a while.
struct Observer {
    bus: Bus,
    truth: vsj_bus::Subscriber<SimTruth>,
    estimate: vsj_bus::Subscriber<StiffnessEstimate>,
    timing: vsj_bus::Subscriber<CycleTiming>,
    truths: Vec<SimTruth>,
    estimates: Vec<StiffnessEstimate>,
    /// Cycles vsj-io held (the hold law's torques, not the controller's).
    held: Vec<u64>,
}

impl Observer {
    fn new(instance: &vsj_bus::Instance) -> Observer {
        let bus = Bus::open(instance, "test-observer").expect("bus");
        let truth = bus.subscriber::<SimTruth>().expect("truth");
        let estimate = bus.subscriber::<StiffnessEstimate>().expect("estimate");
        let timing = bus.subscriber::<CycleTiming>().expect("cycle timing");
        Observer {
            bus,
            truth,
            estimate,
            timing,
            truths: Vec::new(),
            estimates: Vec::new(),
            held: Vec::new(),
        }
    }

    fn collect_for(&mut self, d: Duration) {
        let t0 = Instant::now();
        while t0.elapsed() < d {
            self.truth.drain(|t| self.truths.push(t)).expect("drain truth");
            self.estimate.drain(|e| self.estimates.push(e)).expect("drain estimate");
            let held = &mut self.held;
            self.timing
                .drain(|c| {
                    if c.hold != 0 {
                        held.push(c.seq);
                    }
                })
                .expect("drain timing");
            let _ = self.bus.sleep(Duration::from_millis(10));
        }
    }

    fn now_us(&mut self) -> u64 {
        self.collect_for(Duration::from_millis(50));
        self.truths.last().map(|t| t.rig_time_us).expect("truth flowing")
    }

    /// The last truth sample at or before rig time `t_us`, and the estimate of the same cycle.
    fn at(&self, t_us: u64) -> (SimTruth, StiffnessEstimate) {
        let t = *self
            .truths
            .iter()
            .rev()
            .find(|t| t.rig_time_us <= t_us)
            .expect("truth at that time");
        let e = *self
            .estimates
            .iter()
            .rev()
            .find(|e| e.seq <= t.seq)
            .expect("estimate at that time");
        (t, e)
    }
}

fn setpoint(stack: &Stack, deg: f64, k: f64) -> std::process::Output {
    vsj(
        &[
            "setpoint",
            "--theta-j",
            &format!("{deg}deg"),
            "--stiffness",
            &k.to_string(),
            "--instance",
            stack.instance.as_str(),
        ],
        Duration::from_secs(20),
    )
}

#[test]
fn setpoints_reach_the_angle_and_the_stiffness_and_infeasible_ones_are_rejected() {
    let mut stack = Stack::start("loop", &lockstep_launch());
    let long = Duration::from_secs(60);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        long,
    );
    let mut obs = Observer::new(&stack.instance);
    // Start-up: the strings are wound from slack to the initial 0 deg, 7 N m/rad.
    wait_for(long, "start-up at 7 N m/rad", || {
        obs.collect_for(Duration::from_millis(200));
        obs.truths
            .last()
            .filter(|t| (t.stiffness - 7.0).abs() < 0.2 && t.motors_enabled == 3)
            .map(|_| ())
    });

    for (deg, k) in [(20.0, 7.0), (-40.0, 12.0)] {
        let t0 = obs.now_us();
        let out = setpoint(&stack, deg, k);
        assert!(
            out.status.success(),
            "setpoint {deg} deg {k}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stdout).contains("accepted"));
        obs.collect_for(Duration::from_millis(200));
        wait_for(long, "3 s of rig time", || {
            obs.collect_for(Duration::from_millis(100));
            (obs.truths.last()?.rig_time_us > t0 + 3_100_000).then_some(())
        });
        let (t, e) = obs.at(t0 + 3_000_000);
        let angle_err = (t.theta_j.to_degrees() - deg).abs();
        assert!(
            angle_err < 0.5,
            "{deg} deg: joint at {:.3} deg 3 s after the setpoint",
            t.theta_j.to_degrees()
        );
        assert!(
            e.valid & StiffnessEstimate::FORCE_MODEL_VALID != 0,
            "force-model estimate valid"
        );
        let vs_truth = (e.force_model - t.stiffness).abs() / t.stiffness;
        let vs_target = (e.force_model - k).abs() / k;
        assert!(
            vs_truth < 0.03,
            "force estimate {:.3} vs truth {:.3}",
            e.force_model,
            t.stiffness
        );
        assert!(vs_target < 0.03, "force estimate {:.3} vs requested {k}", e.force_model);
        eprintln!(
            "{deg} deg, {k} N m/rad: after 3 s joint {:.3} deg, truth {:.3}, force estimate {:.3}, position estimate {:.3} N m/rad",
            t.theta_j.to_degrees(),
            t.stiffness,
            e.force_model,
            e.position_model
        );
    }

    // Infeasible: below the floor at 60 deg. Rejected with the reason; the joint stays.
    let before = obs.now_us();
    let (held, _) = obs.at(before);
    let out = setpoint(&stack, 60.0, 5.0);
    assert!(!out.status.success(), "an infeasible setpoint must fail");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("rejected") && err.contains("below") && err.contains("feasible range"),
        "{err}"
    );
    obs.collect_for(Duration::from_millis(1500));
    let after: Vec<&SimTruth> = obs.truths.iter().filter(|t| t.rig_time_us > before).collect();
    assert!(after.len() > 500, "truth kept flowing");
    // The joint stays where it was held: on average within 0.2 deg, and never more than
    // 2 deg away (a host stall that holds a few cycles jitters it by tenths of a degree,
    // as CI saw: -39.80 for -40; an accepted 60 deg setpoint would move it by 100).
    let mean = after.iter().map(|t| t.theta_j).sum::<f64>() / after.len() as f64;
    assert!(
        (mean - held.theta_j).abs() < 0.2f64.to_radians(),
        "joint moved to {:.3} deg on average (held at {:.3})",
        mean.to_degrees(),
        held.theta_j.to_degrees()
    );
    for t in after {
        assert!(
            (t.theta_j - held.theta_j).abs() < 2f64.to_radians(),
            "joint moved to {:.3} deg",
            t.theta_j.to_degrees()
        );
    }
    let status = stack.status().expect("status");
    assert!((status["setpoint"]["theta_j"].as_f64().expect("setpoint") - (-40f64).to_radians()).abs() < 1e-9);
    assert_eq!(status["setpoint"]["last_accepted"], false);
    assert!(status["loop"]["rate_hz"].as_f64().expect("rate") > 900.0);
}

#[test]
fn the_dyneema_rig_is_a_rig_file_change_with_its_own_gains() {
    // Set P: a ten times lighter motor with a tenth of the torque. The rig file names its
    // gains (config/pid-dyneema.toml); the default inverter file's 7 N m/rad is below this
    // rig's floor, so the inverter starts at the nearest feasible stiffness instead.
    let instance = vsj_bus::Instance::unique("dyneema");
    let rig = config("rig-dyneema.toml");
    let mut stack = Stack::start_on_rig(instance, &lockstep_launch(), &rig);
    let long = Duration::from_secs(60);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        long,
    );
    let mut obs = Observer::new(&stack.instance);
    // Start-up at 0 deg: 7 N m/rad is below this rig's floor (11.85), so 11.87.
    wait_for(long, "start-up at the nearest feasible stiffness", || {
        obs.collect_for(Duration::from_millis(200));
        obs.truths
            .last()
            .filter(|t| (t.stiffness - 11.87).abs() < 0.05 && t.motors_enabled == 3)
            .map(|_| ())
    });
    let (deg, k) = (20.0, 12.6);
    let t0 = obs.now_us();
    let out = setpoint(&stack, deg, k);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    wait_for(long, "3 s of rig time", || {
        obs.collect_for(Duration::from_millis(100));
        (obs.truths.last()?.rig_time_us > t0 + 3_100_000).then_some(())
    });
    let (t, e) = obs.at(t0 + 3_000_000);
    assert!(
        (t.theta_j.to_degrees() - deg).abs() < 0.5,
        "joint at {:.3} deg",
        t.theta_j.to_degrees()
    );
    assert!((t.stiffness - k).abs() / k < 0.02, "true stiffness {:.3}", t.stiffness);
    assert!((e.force_model - t.stiffness).abs() / t.stiffness < 0.03);
    // Holding still: no oscillation in the controller's motor torques over the last
    // second (a cycle vsj-io held applied the hold law's torque instead: the misses are
    // judged below).
    let near_hold = |seq: u64| obs.held.iter().any(|&h| seq + 2 >= h && seq <= h + 2);
    let last: Vec<f64> = obs
        .truths
        .iter()
        .filter(|s| s.rig_time_us > t0 + 2_000_000 && s.rig_time_us <= t0 + 3_000_000 && !near_hold(s.seq))
        .map(|s| s.torque_a)
        .collect();
    // Enough controlled cycles to judge the spread by: on a loaded host, the cycles
    // around held ones (judged below) can take a tenth of the second (CI: 894 left).
    assert!(last.len() > 500, "{} controlled cycles in the last second", last.len());
    let mean = last.iter().sum::<f64>() / last.len() as f64;
    let spread = last.iter().map(|x| (x - mean).abs()).fold(0.0, f64::max);
    assert!(spread < 0.005, "motor A torque varies by {spread} N m while holding");
    // The loop keeps up with set P's gains: a controller that could not (refused gains,
    // an unstable loop) would miss nearly every cycle. Not a timing bound: any host that
    // runs the loop at all meets it.
    let status = stack.status().expect("status");
    let misses = status["loop"]["deadline_misses"].as_u64().expect("misses");
    let cycles = status["loop"]["cycles"].as_u64().expect("cycles");
    assert!(
        misses * 20 < cycles,
        "{misses} of {cycles} cycles missed their deadline"
    );
}
