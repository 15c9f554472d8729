//! The model against the independent 30-digit reference values.

use std::path::Path;

use serde_json::Value;
use vsj_model::{JointModel, LinkParams, StringParams};

fn reference() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/reference/tsa-vsj-reference.json");
    let text = std::fs::read_to_string(&path).expect("reference file");
    serde_json::from_str(&text).expect("reference json")
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("missing number {k}"))
}

fn set(refv: &Value, name: &str) -> JointModel {
    let p = &refv["param_sets"][name];
    JointModel {
        strings: StringParams {
            radius_m: f(p, "r"),
            unloaded_length_m: f(p, "L0"),
            stiffness_n: f(p, "K"),
        },
        link: LinkParams {
            pulley_radius_m: f(p, "r_j"),
            p0_m: f(p, "p0"),
            inertia_kg_m2: f(p, "J_j"),
            theta_max_deg: f(p, "theta_j_max_deg"),
        },
    }
}

/// Relative error, with an absolute floor for values that are exactly zero.
fn close(got: f64, want: f64, what: &str) {
    let err = if want == 0.0 {
        got.abs()
    } else {
        ((got - want) / want).abs()
    };
    assert!(err < 1e-9, "{what}: got {got:e}, want {want:e}, rel err {err:e}");
}

#[test]
fn actuator_points_match_reference() {
    let r = reference();
    let pts = r["actuator_points"].as_array().expect("array");
    assert!(pts.len() >= 5);
    for pt in pts {
        let m = set(&r, pt["set"].as_str().expect("set"));
        let (theta, p) = (f(pt, "theta"), f(pt, "p"));
        let st = m.strings.state(theta, p);
        let d = m.strings.derivatives(theta, p);
        let tag = format!("set {} theta {theta} p {p}", pt["set"]);
        assert_eq!(st.taut, pt["taut"].as_bool().expect("taut"), "{tag}: taut");
        close(st.length, f(pt, "L"), &format!("{tag}: L"));
        close(st.strain, f(pt, "strain"), &format!("{tag}: strain"));
        close(st.force, f(pt, "F_L"), &format!("{tag}: F_L"));
        close(st.torque, f(pt, "tau_L"), &format!("{tag}: tau_L"));
        close(st.stiffness, f(pt, "S"), &format!("{tag}: S"));
        close(d.dforce_dtheta, f(pt, "dF_dtheta"), &format!("{tag}: dF/dtheta"));
        close(d.dtorque_dtheta, f(pt, "dtau_dtheta"), &format!("{tag}: dtau/dtheta"));
    }
}

#[test]
fn joint_points_match_reference() {
    let r = reference();
    for pt in r["joint_points"].as_array().expect("array") {
        let m = set(&r, pt["set"].as_str().expect("set"));
        let s = m.state(f(pt, "theta_A"), f(pt, "theta_B"), f(pt, "theta_j"));
        let tag = format!("joint point {pt}");
        close(s.p_a, f(pt, "p_A"), &tag);
        close(s.p_b, f(pt, "p_B"), &tag);
        close(s.a.force, f(pt, "F_LA"), &tag);
        close(s.b.force, f(pt, "F_LB"), &tag);
        close(s.a.torque, f(pt, "tau_LA"), &tag);
        close(s.b.torque, f(pt, "tau_LB"), &tag);
        close(s.a.stiffness, f(pt, "S_A"), &tag);
        close(s.b.stiffness, f(pt, "S_B"), &tag);
        close(s.tau_net, f(pt, "tau_net"), &tag);
        close(s.stiffness, f(pt, "S_j"), &tag);
        assert_eq!(s.a.taut, pt["taut_A"].as_bool().expect("bool"), "{tag}");
        assert_eq!(s.b.taut, pt["taut_B"].as_bool().expect("bool"), "{tag}");
    }
}

#[test]
fn param_set_derived_constants_match_reference() {
    let r = reference();
    for name in ["M", "P"] {
        let m = set(&r, name);
        let p = &r["param_sets"][name];
        close(
            m.strings.taut_onset_angle(m.link.p0_m),
            f(p, "theta_onset_at_thj0"),
            name,
        );
        close(m.stiffness_floor(0.0), f(p, "S_j_at_thj0_zero_tension_limit"), name);
    }
}

#[test]
fn infeasible_example_floor_matches_reference() {
    let r = reference();
    let ex = &r["inversion_infeasible_example"];
    let m = set(&r, "M");
    let floor = m.stiffness_floor(f(ex, "theta_jd_deg").to_radians());
    close(floor, f(ex, "S_j_min_zero_tension"), "floor at 60 deg");
    assert!(f(ex, "S_jd") < floor);
}

#[test]
fn shipped_rig_files_are_the_reference_sets() {
    let r = reference();
    for (file, name) in [("rig.toml", "M"), ("rig-dyneema.toml", "P")] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(file);
        let rig = vsj_model::RigParams::load(&path).expect("shipped rig file is valid");
        let want = &r["param_sets"][name];
        assert_eq!(rig.name, name);
        assert_eq!(rig.joint(), set(&r, name), "{file}");
        assert_eq!(rig.motor.inertia_kg_m2, f(want, "J_m"));
        assert_eq!(rig.motor.viscous_friction_nms, f(want, "B_m"));
        assert_eq!(rig.motor.torque_max_nm, f(want, "tau_max"));
        assert_eq!(rig.motor.theta_min_rad, f(want, "theta_min"));
        assert_eq!(rig.motor.theta_max_rad, f(want, "theta_max"));
    }
}
