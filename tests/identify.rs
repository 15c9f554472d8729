//! End to end: `vsj identify release` on the simulator, with the whole process set under
//! `vsj up` in an isolated instance and the default sensor noise. The release test must
//! find the simulator's true small-signal stiffness within 2 % and its damping within
//! 10 %, write its report, figure and data, and on Ctrl-C remove the external torque,
//! hold the joint and exit non-zero.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use vsj_launch::{Signal, send_signal};

mod common;
use common::*;

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("no number `{key}` in {v}"))
}

/// The experiments measure the loop's dynamics: one stack at a time, so that two stacks
/// do not share the loop's core (the tests of a binary run in parallel).
static ONE_STACK: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn a_release_test_identifies_the_simulators_stiffness_and_damping() {
    let _one = ONE_STACK.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    // The default simulator config has force-sensor noise on (and a 14-bit joint sensor).
    let sim = std::fs::read_to_string(config("sim.toml")).expect("sim.toml");
    let noise: f64 = sim
        .lines()
        .find_map(|l| l.trim().strip_prefix("noise_std_n"))
        .and_then(|rest| rest.trim_start().strip_prefix('='))
        .and_then(|v| v.split('#').next())
        .and_then(|v| v.trim().parse().ok())
        .expect("noise_std_n in sim.toml");
    assert!(noise > 0.0, "the test is meant to run with sensor noise on");

    let t_start = Instant::now();
    let mut stack = Stack::start("ident", &lockstep_launch());
    let long = Duration::from_secs(60);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        long,
    );
    // Start-up: the strings are wound from slack to the initial 0 deg, 7 N m/rad.
    wait_for(long, "start-up at 7 N m/rad", || {
        let s = stack.status()?;
        let k = s["truth"]["stiffness"].as_f64()?;
        ((k - 7.0).abs() < 0.05 && s["truth"]["motor_a_enabled"] == true).then_some(())
    });

    let dir = stack.work.join("release-7");
    let out = vsj(
        &[
            "identify",
            "release",
            "--stiffness",
            "7",
            "--json",
            "--out",
            dir.to_str().expect("utf-8 path"),
            "--instance",
            stack.instance.as_str(),
        ],
        long,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "vsj identify release failed: {stderr}");
    let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
    assert_eq!(v["kind"], "release");
    assert_eq!(v["simulator"], true);
    assert_eq!(num(&v, "commanded_stiffness"), 7.0);
    let (k, b) = (num(&v, "k_j"), num(&v, "b_j"));
    let (k_true, b_true) = (num(&v, "true_stiffness"), num(&v, "true_damping"));
    eprintln!(
        "release at 7 N m/rad: k_j {k:.4} (truth {k_true:.4}, {:+.3} %), b_j {b:.5} (truth {b_true:.5}, {:+.2} %), R^2 {}",
        100.0 * (k - k_true) / k_true,
        100.0 * (b - b_true) / b_true,
        num(&v, "r_squared")
    );
    assert!((k - k_true).abs() / k_true < 0.02, "k_j {k} vs truth {k_true}");
    assert!((b - b_true).abs() / b_true < 0.10, "b_j {b} vs truth {b_true}");
    assert!((k_true - 7.0).abs() < 0.1, "the simulator held 7 N m/rad: {k_true}");
    // eq. (21) holds between the reported numbers.
    let (j, wn, delta) = (num(&v, "j_j"), num(&v, "omega_n"), num(&v, "delta"));
    assert!((k - j * wn * wn).abs() < 1e-9 * k);
    assert!((b - 2.0 * j * delta * wn).abs() < 1e-9 * b.max(1e-12));
    assert!((num(&v, "gain_k") - 1.0 / k).abs() < 1e-12);
    assert!(num(&v, "r_squared") > 0.999);
    assert!((num(&v, "deflection").to_degrees() - 10.0).abs() < 0.5);
    // The progress went to stderr as lines (not a terminal).
    assert!(stderr.contains("release 7 N m/rad:"), "{stderr}");

    // The output directory.
    assert_eq!(v["out_dir"].as_str(), dir.to_str());
    let report = std::fs::read_to_string(dir.join("report.md")).expect("report.md");
    assert!(report.contains("![release test](release.png)"), "{report}");
    assert!(report.contains("| k_j (N m/rad) |"), "{report}");
    let png = std::fs::read(dir.join("release.png")).expect("release.png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let csv = std::fs::read_to_string(dir.join("release.csv")).expect("release.csv");
    let header = csv.lines().next().expect("header");
    for col in [
        "t_since_release [s]",
        "theta_j [rad]",
        "tau_e_commanded [N m]",
        "truth_stiffness [N m/rad]",
    ] {
        assert!(header.contains(col), "{header}");
    }
    assert!(csv.lines().count() > 2000, "at least 2 s at 1 kHz");
    let saved: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).expect("result.json")).expect("json");
    assert_eq!(saved, v);
    eprintln!("release test done after {:.1} s", t_start.elapsed().as_secs_f64());

    // Ctrl-C while the link is deflected: the torque goes, the joint is held, exit non-zero.
    let child = Command::new(VSJ)
        .args([
            "identify",
            "release",
            "--stiffness",
            "7",
            "--out",
            stack.work.join("release-int").to_str().expect("utf-8 path"),
            "--instance",
            stack.instance.as_str(),
        ])
        .env("VSJ_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn vsj identify");
    let pid = child.id();
    wait_for(Duration::from_secs(20), "the external torque to be applied", || {
        let t = stack.status()?["truth"]["tau_e"].as_f64()?;
        (t > 0.3).then_some(())
    });
    send_signal(pid, Signal::Int).expect("SIGINT");
    let out = child.wait_with_output().expect("vsj identify output");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "an interrupted experiment exits non-zero");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(stderr.contains("external torque removed"), "{stderr}");
    assert!(stderr.contains("joint held at 0.00 deg"), "{stderr}");
    let s = stack.status().expect("status");
    assert_eq!(s["truth"]["tau_e"].as_f64(), Some(0.0), "{s}");
    wait_for(Duration::from_secs(10), "the joint back at rest", || {
        let s = stack.status()?;
        (s["truth"]["theta_j"].as_f64()?.abs() < 0.2f64.to_radians()).then_some(())
    });
    eprintln!("whole test {:.1} s", t_start.elapsed().as_secs_f64());
}

/// The sweeps publish the motor references themselves; the inverter stands aside while
/// they do (`vsj_nodes::inverter::ExperimentGate`).
#[test]
fn sweeps_find_the_motor_loop_cutoff_and_the_joint_matches_eq18() {
    let _one = ONE_STACK.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let mut stack = Stack::start("identsw", &lockstep_launch());
    let long = Duration::from_secs(90);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        long,
    );
    wait_for(long, "start-up at 7 N m/rad", || {
        let s = stack.status()?;
        let k = s["truth"]["stiffness"].as_f64()?;
        ((k - 7.0).abs() < 0.05 && s["truth"]["motor_a_enabled"] == true).then_some(())
    });
    let run = |args: &[&str], dir: &str| -> Value {
        let dir = stack.work.join(dir);
        let mut all = vec!["identify", "sweep"];
        all.extend_from_slice(args);
        all.extend_from_slice(&[
            "--json",
            "--out",
            dir.to_str().expect("utf-8 path"),
            "--instance",
            stack.instance.as_str(),
        ]);
        let out = vsj(&all, Duration::from_secs(120));
        assert!(
            out.status.success(),
            "vsj identify sweep {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        for f in [
            "report.md",
            "sweep_time.png",
            "sweep_spectra.png",
            "sweep_bode.png",
            "sweep.csv",
        ] {
            assert!(dir.join(f).exists(), "{f} missing");
        }
        serde_json::from_slice(&out.stdout).expect("one JSON object")
    };
    // The joint at 13 N m/rad (a release test first, for eq. 18): within 1 dB up to 2 f_n.
    let j = run(&["joint", "--from", "0.5", "--seconds", "12"], "sweep-joint");
    let e = &j["eq18"];
    eprintln!(
        "joint: fit f_n {:.2} Hz, delta {:.3}; eq. (18) f_n {:.2} Hz; max deviation {:.2} dB up to {:.1} Hz",
        num(&j, "fit_natural_hz"),
        num(&j, "fit_delta"),
        num(e, "natural_hz"),
        num(e, "max_deviation_db"),
        num(e, "compared_up_to_hz")
    );
    assert_eq!(e["within_1_db"], true, "{j}");
    assert!(num(e, "bands_compared") > 20.0);
    // The motor loop: a cut-off of 90 Hz or more.
    let m = run(&["motor", "--from", "1", "--seconds", "12"], "sweep-motor");
    eprintln!(
        "motor: fit f_n {:.1} Hz, delta {:.3}, cut-off {:.1} Hz; measured -3 dB {:?} Hz; {:?} dB at 90 Hz; {} held cycles, {} disturbed, sweep {} of at most 3",
        num(&m, "fit_natural_hz"),
        num(&m, "fit_delta"),
        num(&m, "fit_cutoff_hz"),
        m["measured_cutoff_hz"].as_f64(),
        m["gain_db_at_90_hz"].as_f64(),
        m["hold_cycles"],
        m["disturbed_cycles"],
        m["attempts"]
    );
    // A host that disturbs the loop (held, torque-limited or unanswered cycles: a slow
    // or loaded one, or the slow-wake knob) spoils the record; the tool measures again,
    // and when every attempt stays disturbed it must say so: then its numbers are not the
    // loop's and are not judged (the same run's disturbance is the yardstick).
    let per_1000 = num(&m, "disturbed_cycles") * 1000.0 / num(&m, "record_cycles");
    if m["disturbed"] == true {
        assert!(num(&m, "attempts") >= 3.0 && per_1000 > 0.0, "{m}");
        let report = std::fs::read_to_string(stack.work.join("sweep-motor/report.md")).expect("report.md");
        assert!(
            report.contains("**Warning:"),
            "a disturbed record without a warning: {report}"
        );
        eprintln!("motor: every sweep disturbed ({per_1000:.1} per 1000 cycles): not judged, and the report says so");
    } else {
        motor_loop_reaches_90_hz(&m);
    }
    // Both handed the joint back: the inverter's references and the setpoint hold it.
    let s = stack.status().expect("status");
    assert!(
        s["truth"]["theta_j"].as_f64().expect("truth").abs() < 1f64.to_radians(),
        "{s}"
    );
}

/// The paper's motor loop on an undisturbed record: a cut-off of 90 Hz or more, by the
/// fit and measured at 90 Hz itself.
fn motor_loop_reaches_90_hz(m: &Value) {
    assert!(num(m, "fit_cutoff_hz") >= 90.0, "{m}");
    let g = m["gain_db_at_90_hz"]
        .as_f64()
        .unwrap_or_else(|| panic!("an undisturbed record without valid bands at 90 Hz: {m}"));
    assert!(g > -3.0, "{m}");
}
