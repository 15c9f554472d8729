//! The static-model commands of `vsj`, run as a user runs them.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn vsj(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vsj"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run vsj")
}

fn json(args: &[&str]) -> Value {
    let out = vsj(args);
    assert!(
        out.status.success(),
        "vsj {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "vsj {args:?}: not one JSON object ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    })
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("no number `{k}` in {v}"))
}

#[test]
fn model_tsa_matches_the_reference_point() {
    let v = json(&["model", "tsa", "--theta", "578", "--p", "0.0625", "--json"]);
    assert!((num(&v, "force") - 231.74127500247928).abs() < 1e-9);
    assert!((num(&v, "torque") - 0.5357858278057321).abs() < 1e-12);
    assert!((num(&v, "stiffness") - 4614.513306454373).abs() < 1e-8);
    assert_eq!(v["taut"], Value::Bool(true));
    let slack = json(&["model", "tsa", "--theta", "400", "--p", "0.0625", "--json"]);
    assert_eq!(num(&slack, "force"), 0.0);
    assert_eq!(slack["taut"], Value::Bool(false));
}

#[test]
fn model_joint_accepts_degrees_and_matches_reference() {
    // theta_j = 0.5 rad given in degrees.
    let deg = format!("{}deg", 0.5f64.to_degrees());
    let v = json(&[
        "model",
        "joint",
        "--theta-a",
        "560",
        "--theta-b",
        "480",
        "--theta-j",
        &deg,
        "--json",
    ]);
    assert!((num(&v, "tau_net") - 3.6646625831524697).abs() < 1e-9, "{v}");
    assert!((num(&v, "stiffness") - 8.561180080729056).abs() < 1e-9);
    assert!((num(&v, "force_a") - 123.7387183583424).abs() < 1e-9);
    assert_eq!(v["taut_a"], Value::Bool(true));
    let slack = json(&[
        "model",
        "joint",
        "--theta-a",
        "480",
        "--theta-b",
        "480",
        "--theta-j",
        "0.3",
        "--json",
    ]);
    assert_eq!(slack["taut_a"], Value::Bool(false));
    assert_eq!(num(&slack, "force_a"), 0.0);
}

#[test]
fn invert_exact_and_poly() {
    let v = json(&["invert", "--theta-j", "20deg", "--stiffness", "5", "--json"]);
    assert!((num(&v, "theta_a") - 496.8467657144751).abs() < 1e-7, "{v}");
    assert!((num(&v, "theta_b") - 481.08601463236533).abs() < 1e-7);
    let p = json(&[
        "invert",
        "--theta-j",
        "40deg",
        "--stiffness",
        "7",
        "--method",
        "poly",
        "--order",
        "3",
        "--json",
    ]);
    let err = num(&p, "angle_error").abs();
    assert!(err > 0.0 && err < 0.01, "order-3 angle error {err} rad");
    assert!(p["stiffness_error"].is_number() && p["torque_error"].is_number());
    let p5 = json(&[
        "invert",
        "--theta-j",
        "40deg",
        "--stiffness",
        "7",
        "--method",
        "poly",
        "--order",
        "5",
        "--json",
    ]);
    assert!(num(&p5, "angle_error").abs() < err / 10.0);
}

#[test]
fn infeasible_setpoint_fails_with_one_line_and_the_range() {
    let out = vsj(&["invert", "--theta-j", "60deg", "--stiffness", "5"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{err}");
    assert!(
        lines[0].contains("below the zero-tension floor") && lines[0].contains("5.884"),
        "{err}"
    );
    let out = vsj(&["invert", "--theta-j", "70deg", "--stiffness", "7"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("outside the joint range"));
}

#[test]
fn bad_rig_file_names_file_key_and_reason() {
    let dir = std::env::temp_dir().join(format!("vsj-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("tmp");
    let bad = dir.join("bad-rig.toml");
    let good = std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/rig.toml")).expect("rig");
    std::fs::write(&bad, good.replace("p0_m = 0.0625", "p0_m = -0.0625")).expect("write");
    let out = vsj(&["--rig", bad.to_str().expect("utf8"), "envelope"]);
    let _ = std::fs::remove_dir_all(&dir);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad-rig.toml") && err.contains("link.p0_m") && err.contains("> 0"),
        "{err}"
    );
}

#[test]
fn envelope_lists_the_feasible_range() {
    let v = json(&["envelope", "--points", "7", "--json"]);
    let pts = v["points"].as_array().expect("points");
    assert_eq!(pts.len(), 7);
    let mid = &pts[3];
    assert!(num(mid, "theta_j").abs() < 1e-12);
    assert!(
        (num(mid, "min") - 4.21875).abs() < 1e-9 && (num(mid, "max") - 18.86).abs() < 0.01,
        "{mid}"
    );
    let edge = &pts[6];
    assert!((num(edge, "min") - 5.884245742683829).abs() < 1e-9);
}

#[test]
fn plot_figures_writes_readable_pngs() {
    let dir = std::env::temp_dir().join(format!("vsj-figs-{}", std::process::id()));
    let v = json(&[
        "plot",
        "figures",
        "--out",
        dir.to_str().expect("utf8"),
        "--grid",
        "40",
        "--json",
    ]);
    let files = v["files"].as_array().expect("files");
    let names: Vec<String> = files
        .iter()
        .filter_map(|f| f.as_str())
        .map(|f| f.rsplit('/').next().unwrap_or(f).to_string())
        .collect();
    for want in [
        "fig2_stiffness.png",
        "fig3_external_torque.png",
        "fig4a_motor_a.png",
        "fig4b_motor_b.png",
        "poly_error.png",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing from {names:?}");
        let bytes = std::fs::read(dir.join(want)).expect("png");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 20_000, "{want} looks empty");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn vsj_pid_refuses_gains_that_are_unstable_on_the_rig() {
    // Set M's gains on set P's ten times lighter motor: refused before it touches the bus,
    // naming the file, the keys and why. Its own gains (the rig file's) are accepted.
    let out = Command::new(env!("CARGO_BIN_EXE_vsj-pid"))
        .args(["--rig", "config/rig-dyneema.toml", "--gains", "config/pid.toml"])
        .args(["--instance", &format!("t{}-pidcheck", std::process::id())])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run vsj-pid");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for part in [
        "config/pid.toml",
        "gains.kp",
        "unstable on this rig",
        "gains.torque_limit",
    ] {
        assert!(err.contains(part), "{part} missing in: {err}");
    }
    let rig = vsj_model::RigParams::load(&PathBuf::from("config/rig-dyneema.toml")).expect("rig");
    let own = rig
        .control
        .pid_gains_path(std::path::Path::new("config/rig-dyneema.toml"));
    vsj_nodes::pid::PidConfig::load_for(&own, &rig).expect("set P's own gains pass");
}
