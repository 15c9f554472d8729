//! Bad rig files are rejected with the file, the key and the reason.

use std::path::Path;

use vsj_model::{ConfigError, RigParams};

const GOOD: &str = include_str!("../../../config/rig.toml");

fn load_modified(from: &str, to: &str) -> Result<RigParams, ConfigError> {
    assert!(GOOD.contains(from), "test edit `{from}` must apply");
    RigParams::from_toml_str(&GOOD.replacen(from, to, 1), Path::new("bad/rig.toml"))
}

fn message(r: Result<RigParams, ConfigError>) -> String {
    match r {
        Ok(_) => panic!("a bad rig file was accepted"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn good_file_loads() {
    RigParams::from_toml_str(GOOD, Path::new("config/rig.toml")).expect("valid");
}

#[test]
fn missing_key_is_named() {
    let m = message(load_modified("p0_m = 0.0625", ""));
    assert!(m.starts_with("bad/rig.toml: "), "{m}");
    assert!(m.contains("p0_m") && m.contains("missing"), "{m}");
}

#[test]
fn unknown_key_is_named() {
    let m = message(load_modified("p0_m = 0.0625", "p0_m = 0.0625\np0_mm = 62.5"));
    assert!(
        m.contains("bad/rig.toml") && m.contains("p0_mm") && m.contains("unknown"),
        "{m}"
    );
}

#[test]
fn wrong_type_is_named() {
    let m = message(load_modified("stiffness_n = 3000.0", "stiffness_n = \"stiff\""));
    assert!(m.contains("bad/rig.toml") && m.contains("line"), "{m}");
}

#[test]
fn zero_or_negative_lengths_are_rejected() {
    for (from, to, key) in [
        ("radius_m = 0.0005", "radius_m = 0.0", "strings.radius_m"),
        (
            "unloaded_length_m = 0.25",
            "unloaded_length_m = -0.25",
            "strings.unloaded_length_m",
        ),
        (
            "pulley_radius_m = 0.0375",
            "pulley_radius_m = -1.0",
            "link.pulley_radius_m",
        ),
        ("p0_m = 0.0625", "p0_m = 0.0", "link.p0_m"),
        ("torque_max_nm = 1.0", "torque_max_nm = nan", "motor.torque_max_nm"),
    ] {
        let m = message(load_modified(from, to));
        assert!(
            m.contains("bad/rig.toml") && m.contains(key) && m.contains("> 0"),
            "{key}: {m}"
        );
    }
}

#[test]
fn untwisted_p0_at_or_beyond_l0_is_rejected() {
    let m = message(load_modified("p0_m = 0.0625", "p0_m = 0.25"));
    assert!(
        m.contains("link.p0_m") && m.contains("shorter than the unloaded string length"),
        "{m}"
    );
}

#[test]
fn joint_range_that_empties_a_transmission_is_rejected() {
    let m = message(load_modified("pulley_radius_m = 0.0375", "pulley_radius_m = 0.08"));
    assert!(m.contains("link.pulley_radius_m") && m.contains("zero"), "{m}");
}

#[test]
fn motor_range_too_short_to_tension_is_rejected() {
    let m = message(load_modified("theta_max_rad = 700.0", "theta_max_rad = 400.0"));
    assert!(m.contains("motor.theta_max_rad") && m.contains("taut"), "{m}");
}

#[test]
fn all_problems_are_reported_at_once() {
    let text = GOOD.replacen("radius_m = 0.0005", "radius_m = -1.0", 1).replacen(
        "inertia_kg_m2 = 1.0e-5",
        "inertia_kg_m2 = 0.0",
        1,
    );
    let m = message(RigParams::from_toml_str(&text, Path::new("x.toml")));
    assert!(
        m.contains("strings.radius_m") && m.contains("motor.inertia_kg_m2"),
        "{m}"
    );
}

#[test]
fn unreadable_file_names_the_path() {
    let m = message(RigParams::load(Path::new("/nonexistent/rig.toml")));
    assert!(m.contains("/nonexistent/rig.toml") && m.contains("cannot read"), "{m}");
}

#[test]
fn unknown_damping_model_is_rejected() {
    let m = message(load_modified("model = \"tension\"", "model = \"magic\""));
    assert!(m.contains("magic"), "{m}");
}

#[test]
#[ignore = "prints the messages for a person to read"]
fn show_messages() {
    for (a, b) in [
        ("p0_m = 0.0625", ""),
        ("p0_m = 0.0625", "p0_m = 0.0625\np0_mm = 1"),
        ("p0_m = 0.0625", "p0_m = 0.3"),
    ] {
        println!("{}", message(load_modified(a, b)));
    }
}
