//! End to end: a live `vsj identify release` on the simulator while `vsj record` records
//! the stack, then `vsj identify release --from` on the recording: the same result
//! (every number of result.json to 1e-6 relative), with the rig parameters of the
//! recording's attached rig file, or of `--rig` when it is given.

use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use vsj_launch::{Signal, send_signal};

mod common;
use common::*;

/// A `vsj record` in its own process group, killed by pid on drop.
struct Recorder {
    child: Option<Child>,
}

impl Recorder {
    fn start(instance: &str, file: &Path) -> Recorder {
        let child = Command::new(VSJ)
            .args(["record", file.to_str().expect("utf-8 path"), "--instance", instance])
            .arg("--rig")
            .arg(config("rig.toml"))
            .env("VSJ_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn()
            .expect("spawn vsj record");
        Recorder { child: Some(child) }
    }

    /// SIGINT, then its exit and output.
    fn stop(mut self) -> std::process::Output {
        let mut child = self.child.take().expect("running");
        send_signal(child.id(), Signal::Int).expect("SIGINT to vsj record");
        let done = wait_for(Duration::from_secs(20), "vsj record to exit after SIGINT", || {
            child.try_wait().ok().map(|s| s.is_some()).filter(|&d| d)
        });
        assert!(done);
        child.wait_with_output().expect("vsj record output")
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if let Some(child) = &mut self.child {
            if child.try_wait().ok().flatten().is_none() {
                let _ = send_signal(child.id(), Signal::Kill);
            }
            let _ = child.wait();
        }
    }
}

fn num(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("no number `{key}` in {v}"))
}

/// Every field of two results agrees: numbers to 1e-6 relative, the rest equal (but
/// the output directory).
fn assert_same_result(live: &Value, offline: &Value) {
    let (Some(l), Some(o)) = (live.as_object(), offline.as_object()) else {
        panic!("objects expected: {live} / {offline}");
    };
    assert_eq!(
        l.keys().collect::<Vec<_>>(),
        o.keys().collect::<Vec<_>>(),
        "the same fields"
    );
    for (key, lv) in l {
        if key == "out_dir" {
            continue;
        }
        let ov = &o[key];
        match (lv.as_f64(), ov.as_f64()) {
            (Some(a), Some(b)) => {
                let rel = (a - b).abs() / a.abs().max(1e-300);
                assert!(
                    rel <= 1e-6 || a == b,
                    "{key}: live {a}, from the recording {b} ({rel:e} relative)"
                );
            }
            _ => assert_eq!(lv, ov, "{key}"),
        }
    }
}

#[test]
fn a_recorded_release_test_reanalysed_gives_the_live_result() {
    let mut stack = Stack::start("identfrom", &lockstep_launch());
    let long = Duration::from_secs(60);
    stack.wait_running(
        &[("rig-sim", 0), ("io", 0), ("estimator", 0), ("inverter", 0), ("pid", 0)],
        long,
    );
    wait_for(long, "start-up at 7 N m/rad", || {
        let s = stack.status()?;
        let k = s["truth"]["stiffness"].as_f64()?;
        ((k - 7.0).abs() < 0.05 && s["truth"]["motor_a_enabled"] == true).then_some(())
    });
    let instance = stack.instance.as_str().to_owned();
    let file = stack.work.join("release.mcap");
    let recorder = Recorder::start(&instance, &file);
    // The recorder has subscribed to every topic once its file exists.
    wait_for(Duration::from_secs(20), "the recording to start", || {
        file.exists().then_some(())
    });

    let live_dir = stack.work.join("live");
    let out = vsj(
        &[
            "identify",
            "release",
            "--stiffness",
            "7",
            "--json",
            "--out",
            live_dir.to_str().expect("utf-8 path"),
            "--instance",
            &instance,
        ],
        long,
    );
    assert!(
        out.status.success(),
        "vsj identify release failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let live: Value = serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
    // The claim is agreement; a loaded host can spoil the live release itself (the loop
    // missing deadlines), which then shows here and in the live test, tests/identify.rs.
    if num(&live, "r_squared") < 0.999 {
        eprintln!(
            "note: the live release itself is poor (R^2 {}): {live}",
            num(&live, "r_squared")
        );
    }
    let rec_out = recorder.stop();
    assert!(
        rec_out.status.success(),
        "vsj record: {}",
        String::from_utf8_lossy(&rec_out.stderr)
    );
    eprintln!(
        "recorded {} bytes; live: k_j {}, b_j {}",
        std::fs::metadata(&file).map(|m| m.len()).unwrap_or(0),
        num(&live, "k_j"),
        num(&live, "b_j")
    );

    // The same analysis from the recording, with its attached rig file.
    let from_dir = stack.work.join("from");
    let out = vsj(
        &[
            "identify",
            "release",
            "--from",
            file.to_str().expect("utf-8 path"),
            "--json",
            "--out",
            from_dir.to_str().expect("utf-8 path"),
        ],
        long,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "vsj identify release --from failed: {stderr}");
    let offline: Value = serde_json::from_slice(&out.stdout).expect("one JSON object on stdout");
    eprintln!(
        "from the recording: k_j {} ({:e} relative), b_j {} ({:e} relative)",
        num(&offline, "k_j"),
        (num(&offline, "k_j") - num(&live, "k_j")).abs() / num(&live, "k_j"),
        num(&offline, "b_j"),
        (num(&offline, "b_j") - num(&live, "b_j")).abs() / num(&live, "b_j"),
    );
    assert_same_result(&live, &offline);
    assert_eq!(offline["out_dir"].as_str(), from_dir.to_str());
    let saved: Value =
        serde_json::from_str(&std::fs::read_to_string(from_dir.join("result.json")).expect("result.json"))
            .expect("json");
    assert_eq!(saved, offline);
    for f in ["report.md", "release.png", "release.csv"] {
        assert!(from_dir.join(f).exists(), "{f} missing");
    }
    let report = std::fs::read_to_string(from_dir.join("report.md")).expect("report.md");
    assert!(report.contains("Re-analysed from the recording"), "{report}");

    // --rig given: its parameters, not the attached ones (J_j doubled: k_j, b_j double).
    let rig = std::fs::read_to_string(config("rig.toml")).expect("rig.toml");
    let heavy = rig.replacen("inertia_kg_m2 = 2.44e-3", "inertia_kg_m2 = 4.88e-3", 1);
    assert_ne!(heavy, rig, "the link inertia line of config/rig.toml");
    let heavy_rig = stack.work.join("heavy-rig.toml");
    std::fs::write(&heavy_rig, heavy).expect("write rig");
    let out = vsj(
        &[
            "identify",
            "release",
            "--from",
            file.to_str().expect("utf-8 path"),
            "--rig",
            heavy_rig.to_str().expect("utf-8 path"),
            "--json",
            "--out",
            stack.work.join("heavy").to_str().expect("utf-8 path"),
        ],
        long,
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let heavy: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    assert_eq!(num(&heavy, "j_j"), 4.88e-3);
    let rel = (num(&heavy, "k_j") - 2.0 * num(&live, "k_j")).abs() / num(&live, "k_j");
    assert!(rel < 1e-6, "k_j with J_j doubled: {heavy}");

    // A stiffness that was not tested there: a clear error that lists what was.
    let out = vsj(
        &[
            "identify",
            "release",
            "--from",
            file.to_str().expect("utf-8 path"),
            "--stiffness",
            "11",
            "--out",
            stack.work.join("none").to_str().expect("utf-8 path"),
        ],
        long,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("no release test at 11 N m/rad; it has: 7 N m/rad"),
        "{stderr}"
    );
}
