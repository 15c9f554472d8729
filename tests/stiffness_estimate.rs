//! Issue 14: the online stiffness estimate is right when it says so. A scripted session
//! on the default stack (the simulator in lockstep, sensor noise on): random setpoints
//! (-30..30 deg, 6..12 N m/rad), holds, and pushes with an external torque from the
//! simulator, released at once or slowly. Every estimate of the session is paired with
//! the simulator's truth of the same cycle:
//! - when the online estimate is flagged valid, it is within 5 % of the truth in at
//!   least 99 % of the readings;
//! - it is valid in the windows where the data determine it (after a push is released,
//!   the joint swings against held motors), so the first claim is not met by never
//!   claiming anything;
//! - its standard error is honest: the errors of the valid readings, in units of their
//!   own standard error, have a spread of a few, not hundreds.

mod common;

use std::collections::HashMap;
use std::time::Duration;

use common::*;
use vsj_bus::{Bus, ExternalTorque, SimTruth, StiffnessEstimate};

/// A small deterministic generator (the session is the same every run).
struct Lcg(u64);

impl Lcg {
    fn next_f64(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn in_range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next_f64()
    }
}

struct Session {
    bus: Bus,
    truth: vsj_bus::Subscriber<SimTruth>,
    estimate: vsj_bus::Subscriber<StiffnessEstimate>,
    push: vsj_bus::Publisher<ExternalTorque>,
    truths: HashMap<u64, SimTruth>,
    estimates: Vec<StiffnessEstimate>,
}

impl Session {
    fn collect_for(&mut self, d: Duration) {
        let t0 = std::time::Instant::now();
        loop {
            let truths = &mut self.truths;
            self.truth
                .drain(|t| {
                    truths.insert(t.seq, t);
                })
                .expect("drain truth");
            let estimates = &mut self.estimates;
            self.estimate.drain(|e| estimates.push(e)).expect("drain estimates");
            if t0.elapsed() >= d {
                return;
            }
            let _ = self.bus.sleep(Duration::from_millis(10));
        }
    }

    fn torque(&mut self, tau_e: f64) {
        self.push
            .publish(ExternalTorque {
                stamp_ns: vsj_bus::monotonic_ns(),
                tau_e,
            })
            .expect("publish the external torque");
    }
}

fn setpoint(stack: &Stack, deg: f64, k: f64) {
    let out = vsj(
        &[
            "setpoint",
            "--theta-j",
            &format!("{deg:.2}deg"),
            "--stiffness",
            &format!("{k:.3}"),
            "--instance",
            stack.instance.as_str(),
        ],
        Duration::from_secs(20),
    );
    assert!(
        out.status.success(),
        "setpoint {deg:.2} deg {k:.3}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[test]
fn a_valid_online_estimate_is_within_5_percent_of_the_truth() {
    let mut stack = Stack::start("kest", &lockstep_launch());
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let bus = Bus::open(&stack.instance, "test-stiffness-estimate").expect("bus");
    let mut s = Session {
        truth: bus.subscriber::<SimTruth>().expect("truth"),
        estimate: bus.subscriber::<StiffnessEstimate>().expect("estimates"),
        push: bus.publisher::<ExternalTorque>().expect("external torque"),
        bus,
        truths: HashMap::new(),
        estimates: Vec::new(),
    };
    let mut rng = Lcg(14);
    for step in 0..8 {
        let (deg, k) = (rng.in_range(-30.0, 30.0), rng.in_range(6.0, 12.0));
        setpoint(&stack, deg, k);
        // Moving to it and holding.
        s.collect_for(Duration::from_millis(2500));
        // A push of a few degrees, held, then let go at once (the joint swings) or
        // slowly (it follows the torque back).
        let push = rng.in_range(0.15, 0.35) * if step % 2 == 0 { 1.0 } else { -1.0 } * (k / 8.0);
        s.torque(push);
        s.collect_for(Duration::from_millis(800));
        if step % 3 == 2 {
            for i in (0..10).rev() {
                s.torque(push * f64::from(i) / 10.0);
                s.collect_for(Duration::from_millis(50));
            }
        } else {
            s.torque(0.0);
        }
        s.collect_for(Duration::from_millis(1200));
    }
    s.torque(0.0);
    s.collect_for(Duration::from_millis(100));
    drop(stack);

    let mut errors = Vec::new();
    let mut z = Vec::new();
    let mut paired = 0usize;
    let mut force_errors = Vec::new();
    for e in &s.estimates {
        let Some(t) = s.truths.get(&e.seq) else {
            continue;
        };
        paired += 1;
        if e.valid & StiffnessEstimate::FORCE_MODEL_VALID != 0 {
            force_errors.push(((e.force_model - t.stiffness) / t.stiffness).abs());
        }
        if e.valid & StiffnessEstimate::ONLINE_VALID != 0 {
            assert!(e.online_std > 0.0 && e.online_std.is_finite(), "{e:?}");
            errors.push(((e.online - t.stiffness) / t.stiffness).abs());
            z.push((e.online - t.stiffness).abs() / e.online_std);
        }
    }
    assert!(
        paired * 10 >= s.estimates.len() * 9,
        "only {paired} of {} estimates paired with a truth sample",
        s.estimates.len()
    );
    let valid = errors.len();
    errors.sort_by(f64::total_cmp);
    z.sort_by(f64::total_cmp);
    force_errors.sort_by(f64::total_cmp);
    let within = errors.iter().filter(|&&x| x <= 0.05).count();
    eprintln!(
        "{paired} estimates paired with the truth; online valid in {valid} ({:.1} %): error median {:.2} %, p99 {:.2} %, max {:.2} %; \
         {within} within 5 % ({:.2} %); |error|/std median {:.2}, p99 {:.2}; force model (valid {}): median {:.2} %, p99 {:.2} %",
        100.0 * valid as f64 / paired.max(1) as f64,
        100.0 * percentile(&errors, 0.5),
        100.0 * percentile(&errors, 0.99),
        100.0 * errors.last().copied().unwrap_or(f64::NAN),
        100.0 * within as f64 / valid.max(1) as f64,
        percentile(&z, 0.5),
        percentile(&z, 0.99),
        force_errors.len(),
        100.0 * percentile(&force_errors, 0.5),
        100.0 * percentile(&force_errors, 0.99),
    );
    // Eight pushes released: each gives at least a few hundred ms of swinging.
    assert!(
        valid >= 1000,
        "the online estimate was valid in only {valid} of {paired} readings: the releases should determine it"
    );
    assert!(
        within * 100 >= valid * 99,
        "valid online estimates within 5 % of the truth: {within} of {valid}"
    );
    assert!(
        percentile(&z, 0.5) < 5.0,
        "the online estimate's standard error understates its error: median |error|/std {:.2}",
        percentile(&z, 0.5)
    );
}
