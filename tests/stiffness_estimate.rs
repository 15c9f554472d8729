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

/// The scripted session on `stack`: every estimate and truth of it, and where each of
/// its 8 steps starts in the estimates.
fn run_session(stack: &Stack) -> (Session, Vec<usize>) {
    let bus = Bus::open(&stack.instance, "test-stiffness-estimate").expect("bus");
    let mut s = Session {
        truth: bus.subscriber::<SimTruth>().expect("truth"),
        estimate: bus.subscriber::<StiffnessEstimate>().expect("estimates"),
        push: bus.publisher::<ExternalTorque>().expect("external torque"),
        bus,
        truths: HashMap::new(),
        estimates: Vec::new(),
    };
    let mut steps = Vec::new();
    let mut rng = Lcg(14);
    for step in 0..8 {
        steps.push(s.estimates.len());
        let (deg, k) = (rng.in_range(-30.0, 30.0), rng.in_range(6.0, 12.0));
        setpoint(stack, deg, k);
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
    (s, steps)
}

/// A session's valid online estimates per step: their mean relative error against the
/// truth, and the median of their own standard error relative to the truth (`None`:
/// fewer than 20 valid in that step).
type PerStep = Vec<Option<(f64, f64)>>;

/// Judges a session (`rate`: its label): the claims of the issue, asserted; returns the
/// per-step view for comparing rates.
fn judge(rate: &str, s: &Session, steps: &[usize]) -> PerStep {
    let mut errors = Vec::new();
    let mut z = Vec::new();
    let mut paired = 0usize;
    let mut force_errors = Vec::new();
    let mut per_step: Vec<Vec<(f64, f64)>> = vec![Vec::new(); steps.len()];
    for (i, e) in s.estimates.iter().enumerate() {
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
            let step = steps.iter().rposition(|&from| from <= i).unwrap_or(0);
            per_step[step].push(((e.online - t.stiffness) / t.stiffness, e.online_std / t.stiffness));
        }
    }
    assert!(
        paired * 10 >= s.estimates.len() * 9,
        "{rate}: only {paired} of {} estimates paired with a truth sample",
        s.estimates.len()
    );
    let valid = errors.len();
    errors.sort_by(f64::total_cmp);
    z.sort_by(f64::total_cmp);
    force_errors.sort_by(f64::total_cmp);
    let within = errors.iter().filter(|&&x| x <= 0.05).count();
    eprintln!(
        "{rate}: {paired} estimates paired with the truth; online valid in {valid} ({:.1} %): error median {:.2} %, p99 {:.2} %, max {:.2} %; \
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
        "{rate}: the online estimate was valid in only {valid} of {paired} readings: the releases should determine it"
    );
    assert!(
        within * 100 >= valid * 99,
        "{rate}: valid online estimates within 5 % of the truth: {within} of {valid}"
    );
    assert!(
        percentile(&z, 0.5) < 5.0,
        "{rate}: the online estimate's standard error understates its error: median |error|/std {:.2}",
        percentile(&z, 0.5)
    );
    per_step
        .into_iter()
        .map(|v| {
            (v.len() >= 20).then(|| {
                let mean = v.iter().map(|&(e, _)| e).sum::<f64>() / v.len() as f64;
                let mut sd: Vec<f64> = v.iter().map(|&(_, s)| s).collect();
                sd.sort_by(f64::total_cmp);
                (mean, percentile(&sd, 0.5))
            })
        })
        .collect()
}

#[test]
fn a_valid_online_estimate_is_within_5_percent_of_the_truth() {
    let mut stack = Stack::start("kest", &lockstep_launch());
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let (s, steps) = run_session(&stack);
    drop(stack);
    let at_1khz = judge("1 kHz", &s, &steps);

    // The same session on a rig at 4 kHz: the estimator sizes its window and its filters
    // from the rig file's frame rate, so it gives the same estimates, within their noise.
    let dir = std::env::temp_dir().join(format!("vsj-test-kest4k-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("test dir");
    let rig = std::fs::read_to_string(config("rig.toml")).expect("rig.toml");
    let rig = set_toml_key(&rig, "io", "frame_rate_hz", "4000");
    // 60 % of the period, as `vsj bench loop --rate 4000` does.
    let rig = set_toml_key(&rig, "io", "command_deadline_us", "150");
    let rig = set_toml_key(
        &rig,
        "control",
        "pid_gains",
        &format!("\"{}\"", config("pid.toml").display()),
    );
    let rig_path = dir.join("rig-4khz.toml");
    std::fs::write(&rig_path, rig).expect("rig file");
    let launch = launch_with_sim_args(&dir, &["--lockstep", "--frame-rate", "4000"]);
    let mut stack = Stack::start_on_rig(vsj_bus::Instance::unique("kest4k"), &launch, &rig_path);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        Duration::from_secs(60),
    );
    let (s4, steps4) = run_session(&stack);
    drop(stack);
    let at_4khz = judge("4 kHz", &s4, &steps4);
    let _ = std::fs::remove_dir_all(&dir);
    let mut compared = 0;
    for (i, (a, b)) in at_1khz.iter().zip(&at_4khz).enumerate() {
        let (Some((e1, n1)), Some((e4, n4))) = (a, b) else {
            continue;
        };
        compared += 1;
        let bound = 3.0 * n1.hypot(*n4);
        eprintln!(
            "step {i}: mean error of the valid online estimates {:+.3} % at 1 kHz, {:+.3} % at 4 kHz (their noise {:.3} %, {:.3} %)",
            100.0 * e1,
            100.0 * e4,
            100.0 * n1,
            100.0 * n4
        );
        assert!(
            (e4 - e1).abs() <= bound,
            "step {i}: the 4 kHz estimate is off by {:+.3} %, the 1 kHz one by {:+.3} %: more apart than 3 x their noise ({:.3} %)",
            100.0 * e4,
            100.0 * e1,
            100.0 * bound
        );
    }
    assert!(compared >= 4, "only {compared} steps had valid estimates at both rates");
}
