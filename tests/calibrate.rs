//! Issue 14, end to end: `vsj calibrate` on the simulator with a plant that differs from
//! the rig file (string stiffness K +10 %, damping b0 +33 %, force sensor A reading
//! 0.3 N high), sensor noise on, the simulator in lockstep.
//! - Before: Table I is off by the mismatch (identified about 10 % above commanded).
//! - The fit finds K within 1 % and sensor A's offset within 0.1 N, and writes a
//!   calibrated rig file that loads, with a header saying what was fitted.
//! - `--verify`, in the same command: commanded equals identified within 1 %.
//! - After, on a stack restarted with the calibrated file: commanded equals identified
//!   within 1 % at 5, 7, 10 and 13 N m/rad (and within 0.5 % of what `--verify`
//!   measured), the damping within 10 % of the plant's, and the force-model estimate
//!   within 1 % of the truth while holding.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::*;
use serde_json::Value;

const STIFFNESSES: [f64; 4] = [5.0, 7.0, 10.0, 13.0];

/// The plant's rig file and simulator file, and a launch file that runs the simulator
/// in lockstep on them.
fn mismatched_plant(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).expect("test dir");
    let rig = std::fs::read_to_string(config("rig.toml")).expect("rig.toml");
    let rig = set_toml_key(&rig, "strings", "stiffness_n", "3300.0");
    let rig = set_toml_key(&rig, "damping", "b0_nms", "0.012");
    let plant = dir.join("plant.toml");
    std::fs::write(&plant, rig).expect("plant file");
    let sim = std::fs::read_to_string(config("sim.toml")).expect("sim.toml");
    let sim = set_toml_key(&sim, "force_sensor", "bias_a_n", "0.3");
    let sim_path = dir.join("sim.toml");
    std::fs::write(&sim_path, sim).expect("sim file");
    let launch = std::fs::read_to_string(config("launch.toml")).expect("launch.toml");
    let marker = "args = [\"--rig\", \"{rig}\", \"--sim\", \"{launch_dir}/sim.toml\"]";
    assert!(launch.contains(marker), "launch.toml layout changed");
    let launch = launch
        .replace(
            marker,
            &format!(
                "args = [\"--rig\", \"{{rig}}\", \"--sim\", \"{}\", \"--plant\", \"{}\", \"--lockstep\"]",
                sim_path.display(),
                plant.display()
            ),
        )
        .replace("{launch_dir}", &config("").display().to_string());
    let path = dir.join("launch.toml");
    std::fs::write(&path, launch).expect("launch file");
    path
}

fn up_and_settled(instance: vsj_bus::Instance, launch: &Path, rig: &Path) -> Stack {
    let mut stack = Stack::start_on_rig(instance, launch, rig);
    let long = Duration::from_secs(60);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        long,
    );
    wait_for(long, "the joint held at start-up", || {
        let s = stack.status()?;
        (s["truth"]["motor_a_enabled"] == true && s["truth"]["theta_j"].as_f64()?.abs() < 0.01).then_some(())
    });
    stack
}

fn json(out: &std::process::Output, what: &str) -> Value {
    assert!(
        out.status.success(),
        "{what} failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{what}: not JSON ({e})"))
}

/// `vsj calibrate --json` (and `--verify` if asked) on `stack` (stopped afterwards):
/// its result.
fn calibrate(stack: Stack, stiffness: &str, rig_out: &Path, report: &Path, verify: bool) -> Value {
    let (rig_out, report) = (rig_out.display().to_string(), report.display().to_string());
    let mut args = vec![
        "calibrate",
        "--json",
        "--stiffness",
        stiffness,
        "--rig-out",
        &rig_out,
        "--out",
        &report,
        "--instance",
        stack.instance.as_str(),
    ];
    if verify {
        args.push("--verify");
    }
    let out = vsj(&args, Duration::from_secs(600));
    drop(stack);
    json(&out, "vsj calibrate")
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("no number at {path:?} in {v}"))
}

#[test]
fn calibration_closes_the_gap_between_commanded_and_identified_stiffness() {
    let work = std::env::temp_dir().join(format!("vsj-test-calibrate-{}", std::process::id()));
    let launch = mismatched_plant(&work);
    let stiffness = STIFFNESSES.map(|k| k.to_string()).join(",");
    let calibrated = work.join("rig-calibrated.toml");

    // Before, and the fit.
    let stack = up_and_settled(vsj_bus::Instance::unique("calib"), &launch, &config("rig.toml"));
    let r = calibrate(stack, &stiffness, &calibrated, &work.join("report"), true);
    let tests = r["tests"].as_array().expect("tests");
    assert_eq!(tests.len(), STIFFNESSES.len());
    for t in tests {
        let (c, k) = (num(t, &["commanded_stiffness"]), num(t, &["k_j"]));
        eprintln!(
            "before: commanded {c} identified {k:.4} ({:+.2} %)",
            100.0 * (k - c) / c
        );
        assert!(
            k > 1.05 * c,
            "before calibration the plant's stiffer strings show: {k} for {c}"
        );
    }
    let fit = &r["fit"];
    eprintln!("fit: {}", serde_json::to_string_pretty(fit).unwrap_or_default());
    let k = num(fit, &["string_stiffness_n", "value"]);
    assert!(fit["string_stiffness_n"]["determined"] == true, "{fit}");
    assert!((k / 3300.0 - 1.0).abs() < 0.01, "K fitted {k} N, plant 3300 N");
    let b0 = num(fit, &["b0_nms", "value"]);
    assert!((b0 / 0.012 - 1.0).abs() < 0.1, "damping b0 fitted {b0}, plant 0.012");
    let offset = num(fit, &["force_a_offset_n", "value"]);
    assert!(fit["force_a_offset_n"]["determined"] == true, "{fit}");
    assert!(
        (offset - 0.3).abs() < 0.1,
        "force sensor A offset {offset} N, plant 0.3 N"
    );
    // `--verify`, in the same command: Table I with the motors where the calibrated file
    // puts them, the stack still on the rig file.
    let verified = r["verified"].as_array().expect("verified");
    assert_eq!(verified.len(), STIFFNESSES.len());
    let mut verified_k = Vec::new();
    for t in verified {
        let (c, k) = (num(t, &["commanded_stiffness"]), num(t, &["k_j"]));
        eprintln!(
            "verified: commanded {c} identified {k:.4} ({:+.2} %)",
            100.0 * (k - c) / c
        );
        assert!((k / c - 1.0).abs() < 0.01, "--verify: identified {k} for {c}");
        verified_k.push(k);
    }
    let report_md = std::fs::read_to_string(work.join("report").join("report.md")).expect("report.md");
    assert!(report_md.contains("Table I after calibration, measured"), "{report_md}");
    let figure = std::fs::metadata(work.join("report").join("calibration.png")).expect("calibration.png");
    assert!(figure.len() > 10_000, "calibration.png is {} bytes", figure.len());
    let text = std::fs::read_to_string(&calibrated).expect("the calibrated rig file");
    assert!(text.starts_with("# Calibrated by `vsj calibrate`"), "{text}");
    assert!(work.join("report").join("report.md").is_file());

    // After: the stack on the calibrated file, Table I again.
    let mut stack = up_and_settled(vsj_bus::Instance::unique("calib2"), &launch, &calibrated);
    let out = vsj(
        &[
            "--rig",
            &calibrated.display().to_string(),
            "identify",
            "table",
            "--json",
            "--stiffness",
            &stiffness,
            "--out",
            &work.join("after").display().to_string(),
            "--instance",
            stack.instance.as_str(),
        ],
        Duration::from_secs(400),
    );
    let after = json(&out, "vsj identify table");
    let mut after_k: Vec<f64> = Vec::new();
    for t in after["experiments"].as_array().expect("experiments") {
        let (c, k) = (num(t, &["commanded_stiffness"]), num(t, &["k_j"]));
        let (b, b_true) = (num(t, &["b_j"]), num(t, &["true_damping"]));
        eprintln!(
            "after: commanded {c} identified {k:.4} ({:+.2} %), damping {b:.4} against the plant's {b_true:.4}",
            100.0 * (k - c) / c
        );
        assert!((k / c - 1.0).abs() < 0.01, "after calibration: identified {k} for {c}");
        // What `--verify` measured is what the restarted stack gives.
        let v = verified_k[after_k.len()];
        assert!(
            (v / k - 1.0).abs() < 0.005,
            "--verify gave {v}, the stack on the file {k}"
        );
        after_k.push(k);
        assert!(
            (b / b_true - 1.0).abs() < 0.1,
            "damping {b} against the plant's {b_true}"
        );
    }
    // Holding at the last setpoint: the force model against the truth.
    let s = wait_for(Duration::from_secs(30), "a held joint", || {
        let s = stack.status()?;
        let f = s["stiffness"]["force_model"].as_f64()?;
        let t = s["truth"]["stiffness"].as_f64()?;
        (s["truth"]["omega_j"].as_f64()?.abs() < 1e-3).then_some((f, t))
    });
    eprintln!("holding: force model {:.4}, truth {:.4}", s.0, s.1);
    assert!(
        (s.0 / s.1 - 1.0).abs() < 0.01,
        "force model {} against the truth {}",
        s.0,
        s.1
    );
    drop(stack);
    let _ = std::fs::remove_dir_all(&work);
}

/// The same calibration on a plant equal to the rig file: no parameter moves by more than
/// its own 95 % interval, give or take chance: one in twenty would by chance alone, and
/// there are seven, so the bound is two intervals for K and three for the others (each
/// printed beside its interval).
#[test]
fn a_plant_equal_to_the_rig_file_is_left_as_it_is() {
    let work = std::env::temp_dir().join(format!("vsj-test-calibrate-same-{}", std::process::id()));
    std::fs::create_dir_all(&work).expect("test dir");
    let calibrated = work.join("rig-calibrated.toml");
    let stack = up_and_settled(
        vsj_bus::Instance::unique("calibsame"),
        &lockstep_launch(),
        &config("rig.toml"),
    );
    let r = calibrate(stack, "5,9,13", &calibrated, &work.join("report"), false);
    let fit = &r["fit"];
    for (name, widths) in [
        ("string_stiffness_n", 2.0),
        ("b0_nms", 3.0),
        ("per_newton_nms", 3.0),
        ("force_a_gain", 3.0),
        ("force_a_offset_n", 3.0),
        ("force_b_gain", 3.0),
        ("force_b_offset_n", 3.0),
    ] {
        let p = &fit[name];
        let (nominal, value) = (num(p, &["nominal"]), num(p, &["value"]));
        eprintln!(
            "{name}: {nominal} -> {value} ± {} (determined {})",
            p["ci95"], p["determined"]
        );
        if p["determined"] == true {
            let ci = num(p, &["ci95"]);
            assert!(
                (value - nominal).abs() <= widths * ci,
                "{name} moved from {nominal} to {value}, more than {widths} x its interval {ci}"
            );
        } else {
            assert_eq!(
                value, nominal,
                "{name} is not determined: it keeps the rig file's value"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&work);
}
