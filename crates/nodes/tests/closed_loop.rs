//! The whole control loop stepped deterministically in one process: the simulated rig
//! (plant, sensors with noise, firmware), vsj-io's conversion, the inverter's setpoint
//! tracker, the PID loops and the estimators — no real time, no processes, same answer
//! every run.

use std::path::Path;

use vsj_bus::SensorSample;
use vsj_control::JointTarget;
use vsj_model::RigParams;
use vsj_nodes::estimator::Estimators;
use vsj_nodes::inverter::{InverterConfig, SetpointTracker};
use vsj_nodes::io::SampleConverter;
use vsj_nodes::pid::{MotorLoops, PidConfig};
use vsj_sim::{Rig, SimConfig};
use vsj_wire::{CommandFrame, EnableFlags, Header, StatusFlags};

fn cfg(file: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(file)
}

/// One closed loop at 1 kHz with the command applied `latency_us` after the frame.
struct Loop {
    rig: Rig,
    conv: SampleConverter,
    tracker: SetpointTracker,
    pid: MotorLoops,
    est: Estimators,
    params: RigParams,
    t_us: u64,
    latency_us: u64,
    applied: (f64, f64),
    cmd_seq: u32,
    last: SensorSample,
    max_torque_step: f64,
}

impl Loop {
    fn new(latency_us: u64) -> Loop {
        let params = RigParams::load(&cfg("rig.toml")).expect("rig");
        let sim = SimConfig::load(&cfg("sim.toml")).expect("sim");
        let inv = InverterConfig::load(&cfg("inverter.toml")).expect("inverter");
        let gains = PidConfig::load(&cfg("pid.toml")).expect("pid").gains;
        Loop {
            rig: Rig::new(&params, &sim),
            conv: SampleConverter::new(params.calibration),
            tracker: SetpointTracker::new(&params, &inv).expect("tracker"),
            pid: MotorLoops::new(gains),
            est: Estimators::new(&params, 1e-3),
            params,
            t_us: 0,
            latency_us,
            applied: (0.0, 0.0),
            cmd_seq: 0,
            last: SensorSample::default(),
            max_torque_step: 0.0,
        }
    }

    fn send(&mut self, frame: CommandFrame, at_us: u64) {
        self.rig.advance_to(at_us);
        self.cmd_seq += 1;
        self.rig.receive_command(&Header::command(self.cmd_seq, at_us), &frame);
    }

    /// One cycle; returns the sample of this cycle.
    fn cycle(&mut self) -> SensorSample {
        self.t_us += 1000;
        self.rig.advance_to(self.t_us);
        let (h, body) = self.rig.sample();
        let mut s = self.conv.convert(&h, &body, self.t_us * 1000);
        s.torque_a = self.applied.0;
        s.torque_b = self.applied.1;
        let at = self.t_us + self.latency_us;
        if body.status.contains(StatusFlags::DISARMED) {
            self.send(CommandFrame::disable(h.seq), at);
        } else {
            let m = vsj_control::MotorAngles {
                theta_a: s.theta_a,
                theta_b: s.theta_b,
            };
            let (angles, wa, wb) = self.tracker.reference(s.rig_time_us, m);
            let (pa, pb) = self.params.joint().lengths(s.theta_j);
            let st = &self.params.strings;
            let r = vsj_bus::MotorReference {
                seq: s.seq,
                theta_a_ref: angles.theta_a,
                theta_b_ref: angles.theta_b,
                omega_a_ref: wa,
                omega_b_ref: wb,
                tau_ff_a: st.torque(angles.theta_a, pa),
                tau_ff_b: st.torque(angles.theta_b, pb),
                ..Default::default()
            };
            let (ta, tb) = self.pid.step(&s, Some(&r), true);
            self.max_torque_step = self
                .max_torque_step
                .max((ta - self.applied.0).abs())
                .max((tb - self.applied.1).abs());
            self.applied = (ta, tb);
            let cal = &self.params.calibration;
            let frame = CommandFrame {
                answers_seq: h.seq,
                torque_a_raw: cal.torque_counts(ta),
                torque_b_raw: cal.torque_counts(tb),
                enable: EnableFlags::BOTH,
            };
            self.send(frame, at);
        }
        self.last = s;
        s
    }

    fn run_for(&mut self, seconds: f64) -> Vec<(SensorSample, vsj_bus::StiffnessEstimate, vsj_sim::Truth)> {
        let n = (seconds * 1000.0) as usize;
        (0..n)
            .map(|_| {
                let s = self.cycle();
                let e = self.est.step(&s);
                (s, e, self.rig.truth())
            })
            .collect()
    }
}

fn target(deg: f64, stiffness: f64) -> JointTarget {
    JointTarget {
        theta_j: deg.to_radians(),
        stiffness,
        tau_e: 0.0,
    }
}

#[test]
fn setpoints_are_reached_with_the_requested_stiffness() {
    let mut l = Loop::new(300);
    // Start-up: arm, wind the strings from slack to the initial setpoint (0 deg, 7 N m/rad).
    let log = l.run_for(3.0);
    let (s, _, truth) = log.last().copied().expect("log");
    assert!(truth.armed && truth.enabled_a && truth.enabled_b, "{truth:?}");
    assert!(
        s.theta_j.abs() < 0.5f64.to_radians(),
        "start-up settles at 0 deg: {}",
        s.theta_j.to_degrees()
    );
    assert!(
        (truth.stiffness - 7.0).abs() / 7.0 < 0.03,
        "start-up stiffness {}",
        truth.stiffness
    );

    for (deg, k) in [(20.0, 7.0), (-40.0, 12.0)] {
        l.tracker.request(target(deg, k), l.t_us).expect("feasible");
        let log = l.run_for(3.0);
        let (s, e, truth) = log.last().copied().expect("log");
        let err_deg = (s.theta_j.to_degrees() - deg).abs();
        assert!(err_deg < 0.5, "{deg} deg: joint at {:.3} deg", s.theta_j.to_degrees());
        assert!((truth.state.theta_j.to_degrees() - deg).abs() < 0.5, "true joint angle");
        assert!(
            (truth.stiffness - k).abs() / k < 0.03,
            "{deg} deg: true stiffness {} vs {k}",
            truth.stiffness
        );
        assert!(e.valid & vsj_bus::StiffnessEstimate::FORCE_MODEL_VALID != 0);
        assert!(
            (e.force_model - truth.stiffness).abs() / truth.stiffness < 0.03,
            "force estimate {} vs truth {}",
            e.force_model,
            truth.stiffness
        );
        assert!(
            (e.force_model - k).abs() / k < 0.03,
            "force estimate {} vs {k}",
            e.force_model
        );
        assert!((e.position_model - truth.stiffness).abs() / truth.stiffness < 0.03);
        // No torque saturation on the way.
        assert!(
            log.iter()
                .all(|(_, _, t)| t.torque_a.abs() < 0.99 && t.torque_b.abs() < 0.99)
        );
    }
}

#[test]
fn the_loop_is_deterministic() {
    let run = || {
        let mut l = Loop::new(250);
        l.run_for(1.0);
        l.tracker.request(target(10.0, 9.0), l.t_us).expect("feasible");
        l.run_for(0.5)
            .into_iter()
            .map(|(s, _, _)| (s.theta_j, s.force_a))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

#[test]
fn an_infeasible_setpoint_leaves_the_joint_where_it_was() {
    let mut l = Loop::new(300);
    l.run_for(2.0);
    l.tracker.request(target(20.0, 7.0), l.t_us).expect("feasible");
    l.run_for(2.0);
    let before = l.last.theta_j;
    let err = l
        .tracker
        .request(target(60.0, 5.0), l.t_us)
        .expect_err("below the floor at 60 deg");
    assert!(err.to_string().contains("below the zero-tension floor"), "{err}");
    let log = l.run_for(1.0);
    for (s, _, _) in &log {
        assert!((s.theta_j - before).abs() < 0.2f64.to_radians());
    }
}

#[test]
fn motor_loop_bandwidth_reaches_the_papers_90_hz() {
    // Sinusoidal motor reference at a few frequencies around the paper's cut-off: with
    // the default gains (1 kHz loop, the worst command latency) the loop is the paper's
    // low-pass (Fig. 7c): above -3 dB up to 90 Hz, and no resonance above it.
    // The worst case the stack allows: frame on the line (38 us at 12 Mbaud) + the
    // command deadline (250 us) + the command on the line (28 us).
    let latency = 38 + 250 + 28;
    let mut l = Loop::new(latency);
    l.run_for(2.0);
    let gains = PidConfig::load(&cfg("pid.toml")).expect("pid").gains;
    for f in [10.0, 40.0, 90.0, 120.0, 150.0] {
        let mut pid = MotorLoops::new(gains);
        let (base_a, base_b) = (l.last.theta_a, l.last.theta_b);
        // Small enough to stay linear: 0.5 rad at 90 Hz would need J_m A w^2 = 1.6 N m,
        // beyond the 1 N m limit, and saturation would decide the answer.
        let amp = 0.005;
        let (mut num_re, mut num_im, mut den_re, mut den_im) = (0.0, 0.0, 0.0, 0.0);
        let n = 2000;
        for k in 0..n {
            l.t_us += 1000;
            l.rig.advance_to(l.t_us);
            let (h, body) = l.rig.sample();
            let s = l.conv.convert(&h, &body, 0);
            let t = l.t_us as f64 * 1e-6;
            let w = std::f64::consts::TAU * f;
            let refa = base_a + amp * (w * t).sin();
            let r = vsj_bus::MotorReference {
                theta_a_ref: refa,
                theta_b_ref: base_b,
                omega_a_ref: amp * w * (w * t).cos(),
                ..Default::default()
            };
            let (ta, tb) = pid.step(&s, Some(&r), k > 0);
            let cal = &l.params.calibration;
            let frame = CommandFrame {
                answers_seq: h.seq,
                torque_a_raw: cal.torque_counts(ta),
                torque_b_raw: cal.torque_counts(tb),
                enable: EnableFlags::BOTH,
            };
            l.send(frame, l.t_us + latency);
            if k >= 500 {
                let y = s.theta_a - base_a;
                let u = refa - base_a;
                num_re += y * (w * t).cos();
                num_im += y * (w * t).sin();
                den_re += u * (w * t).cos();
                den_im += u * (w * t).sin();
            }
        }
        let gain = (num_re.hypot(num_im)) / (den_re.hypot(den_im));
        let db = 20.0 * gain.log10();
        println!("motor loop at {f} Hz: {db:.2} dB");
        if f <= 90.0 {
            assert!(db > -3.0, "motor loop at {f} Hz: {db:.2} dB");
        }
        assert!(db < 3.0, "motor loop at {f} Hz: {db:.2} dB, a resonance");
    }
}

#[test]
fn the_loop_is_stable_at_the_worst_latency_the_deadline_allows() {
    // Frame on the line + command deadline + command on the line (config/rig.toml):
    // the default gains hold still up to about 0.7 ms and ring from about 0.8 ms (0.9 ms:
    // they oscillate); vsj-io's deadline keeps later commands out (it holds instead).
    let rig = RigParams::load(&cfg("rig.toml")).expect("rig");
    let tx = |bytes: u64| bytes * 10 * 1_000_000 / u64::from(rig.serial.baud);
    let worst = tx(46) + u64::from(rig.io.command_deadline_us) + tx(34);
    assert!(worst < 700, "the configured deadline allows {worst} us");
    let mut l = Loop::new(worst);
    l.run_for(2.0);
    l.tracker.request(target(30.0, 10.0), l.t_us).expect("feasible");
    l.run_for(2.0);
    let log = l.run_for(3.0);
    let torques: Vec<f64> = log.iter().map(|(_, _, t)| t.torque_a).collect();
    let mean = torques.iter().sum::<f64>() / torques.len() as f64;
    let spread = torques.iter().map(|t| (t - mean).abs()).fold(0.0, f64::max);
    assert!(
        spread < 0.05,
        "torque varies by {spread} N m while holding: the loop oscillates"
    );
    for (s, _, _) in &log {
        assert!((s.theta_j.to_degrees() - 30.0).abs() < 0.1);
    }
}
