//! The inversions against the reference values and the model.

use std::path::Path;

use proptest::prelude::*;
use serde_json::Value;
use vsj_control::{ExactInverter, InversionError, JointTarget, Method, PolyInverter};
use vsj_model::RigParams;

fn rig(file: &str) -> RigParams {
    RigParams::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(file)).expect("rig")
}

fn reference() -> Value {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/reference/tsa-vsj-reference.json");
    serde_json::from_str(&std::fs::read_to_string(path).expect("read")).expect("json")
}

fn num(v: &Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or_else(|| panic!("missing {k}"))
}

#[test]
fn exact_inversion_matches_reference_points() {
    let r = reference();
    let inv = ExactInverter::new(&rig("rig.toml"));
    for pt in r["inversion_points"].as_array().expect("array") {
        let t = JointTarget {
            theta_j: num(pt, "theta_jd"),
            stiffness: num(pt, "S_jd"),
            tau_e: num(pt, "tau_e"),
        };
        let m = inv.invert(&t).expect("feasible");
        for (got, want) in [(m.theta_a, num(pt, "theta_A")), (m.theta_b, num(pt, "theta_B"))] {
            assert!(((got - want) / want).abs() < 1e-9, "{pt}: got {got}, want {want}");
        }
        let s = inv.joint.state(m.theta_a, m.theta_b, t.theta_j);
        assert!(((s.a.force - num(pt, "F_LA")) / num(pt, "F_LA")).abs() < 1e-9);
        assert!(((s.b.force - num(pt, "F_LB")) / num(pt, "F_LB")).abs() < 1e-9);
    }
}

#[test]
fn infeasible_example_is_rejected_with_its_floor() {
    let r = reference();
    let ex = &r["inversion_infeasible_example"];
    let inv = ExactInverter::new(&rig("rig.toml"));
    let t = JointTarget {
        theta_j: num(ex, "theta_jd_deg").to_radians(),
        stiffness: num(ex, "S_jd"),
        tau_e: 0.0,
    };
    match inv.invert(&t) {
        Err(InversionError::Infeasible { range, .. }) => {
            let floor = num(ex, "S_j_min_zero_tension");
            assert!(
                ((range.min - floor) / floor).abs() < 1e-9,
                "floor {} vs {floor}",
                range.min
            );
            let msg = inv.invert(&t).expect_err("infeasible").to_string();
            assert!(
                msg.contains("below the zero-tension floor") && msg.contains("5.884"),
                "{msg}"
            );
        }
        other => panic!("expected Infeasible, got {other:?}"),
    }
}

#[test]
fn out_of_range_and_nonsense_are_rejected() {
    let inv = ExactInverter::new(&rig("rig.toml"));
    let t = |theta_j: f64, stiffness: f64| JointTarget {
        theta_j,
        stiffness,
        tau_e: 0.0,
    };
    assert!(matches!(
        inv.invert(&t(61f64.to_radians(), 7.0)),
        Err(InversionError::OutOfRange { .. })
    ));
    assert!(matches!(inv.invert(&t(f64::NAN, 7.0)), Err(InversionError::NotFinite)));
    assert!(matches!(
        inv.invert(&t(0.0, f64::INFINITY)),
        Err(InversionError::NotFinite)
    ));
    assert!(matches!(
        inv.invert(&t(0.0, -3.0)),
        Err(InversionError::Infeasible { .. })
    ));
    assert!(matches!(
        inv.invert(&t(0.0, 500.0)),
        Err(InversionError::Infeasible { .. })
    ));
    let huge = JointTarget {
        theta_j: 0.0,
        stiffness: 7.0,
        tau_e: 100.0,
    };
    assert!(matches!(
        inv.invert(&huge),
        Err(InversionError::TorqueNotHoldable { .. })
    ));
}

#[test]
fn envelope_matches_model_notes_table() {
    // Model notes: set M, S_j range at 0, 20, 40, 60 deg.
    let inv = ExactInverter::new(&rig("rig.toml"));
    for (deg, lo, hi) in [
        (0.0, 4.22, 18.86),
        (20.0, 4.40, 16.42),
        (40.0, 4.96, 15.31),
        (60.0, 5.88, 15.19),
    ] {
        for sign in [1.0, -1.0] {
            let r = inv.range(sign * f64::to_radians(deg), 0.0).expect("range");
            assert!(
                (r.min - lo).abs() < 0.006 && (r.max - hi).abs() < 0.006,
                "{deg} deg: {r:?}"
            );
        }
    }
}

#[test]
fn dyneema_set_picks_the_low_strain_root() {
    // Model notes item 6: on set P at 12.5 N m/rad two positive-twist roots exist
    // (2.1 % and 646 % strain); only the low-strain one is physical.
    let mut rp = rig("rig-dyneema.toml");
    rp.motor.theta_max_rad = 1e5; // let the unphysical root inside the limits
    rp.motor.torque_max_nm = 1e3;
    let inv = ExactInverter::new(&rp);
    let m = inv
        .invert(&JointTarget {
            theta_j: 0.0,
            stiffness: 12.5,
            tau_e: 0.0,
        })
        .expect("feasible");
    let s = inv.joint.state(m.theta_a, m.theta_b, 0.0);
    assert!((s.a.strain - 0.021).abs() < 0.002, "strain {}", s.a.strain);
    assert!((s.stiffness - 12.5).abs() < 1e-9);
}

/// Invert, then find the joint's static equilibrium with the motors there: it must be the
/// requested angle and stiffness.
fn round_trip(inv: &ExactInverter, t: JointTarget) -> Result<(), TestCaseError> {
    let m = inv.invert(&t).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let j = &inv.joint;
    let lim = inv.limits.theta_j_max;
    let tj = j
        .equilibrium_angle(m.theta_a, m.theta_b, t.tau_e, lim + 0.1)
        .expect("equilibrium");
    prop_assert!((tj - t.theta_j).abs() < 1e-9, "angle {} vs {}", tj, t.theta_j);
    let s = j.state(m.theta_a, m.theta_b, tj);
    prop_assert!(s.a.taut && s.b.taut);
    prop_assert!(
        ((s.stiffness - t.stiffness) / t.stiffness).abs() < 1e-9,
        "S {} vs {}",
        s.stiffness,
        t.stiffness
    );
    prop_assert!(
        s.a.torque <= inv.limits.torque_max * (1.0 + 1e-9) && s.b.torque <= inv.limits.torque_max * (1.0 + 1e-9)
    );
    prop_assert!(m.theta_a <= inv.limits.theta_max && m.theta_b <= inv.limits.theta_max);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]

    #[test]
    fn exact_round_trips_across_the_envelope(tj_deg in -60.0f64..60.0, frac in 0.001f64..1.0, tau_frac in -1.0f64..1.0) {
        let inv = ExactInverter::new(&rig("rig.toml"));
        let tj = tj_deg.to_radians();
        // External torque: a fraction of what the joint can hold at mid stiffness.
        let tau_e = 0.3 * tau_frac;
        let Ok(r) = inv.range(tj, tau_e) else { return Ok(()); };
        let s = r.min + frac * (r.max - r.min);
        round_trip(&inv, JointTarget { theta_j: tj, stiffness: s, tau_e })?;
    }

    #[test]
    fn exact_round_trips_on_the_dyneema_rig(tj_deg in -60.0f64..60.0, frac in 0.001f64..1.0) {
        let inv = ExactInverter::new(&rig("rig-dyneema.toml"));
        let tj = tj_deg.to_radians();
        let Ok(r) = inv.range(tj, 0.0) else { return Ok(()); };
        let s = r.min + frac * (r.max - r.min);
        round_trip(&inv, JointTarget { theta_j: tj, stiffness: s, tau_e: 0.0 })?;
    }

    #[test]
    fn outside_the_range_is_rejected(tj_deg in -60.0f64..60.0, below in 0.0f64..3.0) {
        let inv = ExactInverter::new(&rig("rig.toml"));
        let tj = tj_deg.to_radians();
        let r = inv.range(tj, 0.0).expect("range");
        let lowreq = JointTarget { theta_j: tj, stiffness: r.min - below, tau_e: 0.0 };
        let is_infeasible = matches!(inv.invert(&lowreq), Err(InversionError::Infeasible { .. }));
        prop_assert!(is_infeasible);
        let highreq = JointTarget { theta_j: tj, stiffness: r.max + 1e-6 + below, tau_e: 0.0 };
        let is_infeasible = matches!(inv.invert(&highreq), Err(InversionError::Infeasible { .. }));
        prop_assert!(is_infeasible);
    }
}

#[test]
fn polynomial_method_errors_are_as_the_model_notes_say() {
    // Model notes item 7: order 3 leaves ~0.1 deg at +-60 deg and ~0.1 % in stiffness;
    // orders 4 and 5 are roughly 10x and 100x better; zero at theta_jd = 0 by symmetry.
    let exact = ExactInverter::new(&rig("rig.toml"));
    let worst = |order: usize| {
        let p = PolyInverter::new(exact, order).expect("fit");
        let (mut angle, mut stiff) = (0.0f64, 0.0f64);
        for deg in [-60.0, -40.0, -20.0, 20.0, 40.0, 60.0] {
            for s in [7.0, 10.0, 13.0] {
                let t = JointTarget {
                    theta_j: f64::to_radians(deg),
                    stiffness: s,
                    tau_e: 0.0,
                };
                let r = p.invert_checked(&t).expect("poly inversion");
                angle = angle.max(r.angle_error.abs());
                stiff = stiff.max((r.stiffness_error / s).abs());
            }
        }
        (angle.to_degrees(), stiff)
    };
    let (a3, s3) = worst(3);
    let (a4, _) = worst(4);
    let (a5, _) = worst(5);
    assert!(a3 > 0.02 && a3 < 0.5, "order 3 angle error {a3} deg");
    assert!(s3 < 0.01, "order 3 stiffness error {s3}");
    assert!(a4 < a3 / 3.0 && a5 < a4 / 3.0, "orders 3/4/5: {a3} {a4} {a5} deg");
    let p3 = PolyInverter::new(exact, 3).expect("fit");
    let z = p3
        .invert_checked(&JointTarget {
            theta_j: 0.0,
            stiffness: 7.0,
            tau_e: 0.0,
        })
        .expect("ok");
    assert!(z.torque_error.abs() < 1e-9, "symmetric at 0: {}", z.torque_error);
}

#[test]
fn polynomial_method_rejects_what_the_exact_one_rejects() {
    let exact = ExactInverter::new(&rig("rig.toml"));
    let p = PolyInverter::new(exact, 3).expect("fit");
    let t = JointTarget {
        theta_j: 60f64.to_radians(),
        stiffness: 5.0,
        tau_e: 0.0,
    };
    assert!(matches!(p.invert(&t), Err(InversionError::Infeasible { .. })));
}

#[test]
fn polynomial_answers_are_admissible_or_rejected() {
    // Near the zero-tension floor the order-3 fit can put a string past slack; such an
    // answer must be an error, never returned as motor references.
    let exact = ExactInverter::new(&rig("rig.toml"));
    let p = PolyInverter::new(exact, 3).expect("fit");
    let (mut ok, mut rejected) = (0, 0);
    for k in 0..=120 {
        let tj = f64::to_radians(-60.0 + k as f64);
        let r = exact.range(tj, 0.0).expect("range");
        for f in [1e-4, 3e-3, 0.02, 0.5, 0.99] {
            let t = JointTarget {
                theta_j: tj,
                stiffness: r.min + f * (r.max - r.min),
                tau_e: 0.0,
            };
            match p.invert(&t) {
                Ok(m) => {
                    let s = exact.joint.state(m.theta_a, m.theta_b, tj);
                    assert!(s.a.taut && s.b.taut, "{t:?}");
                    assert!(m.theta_a <= exact.limits.theta_max && m.theta_b <= exact.limits.theta_max);
                    ok += 1;
                }
                Err(InversionError::PolyInadmissible { .. } | InversionError::NotConverged { .. }) => rejected += 1,
                Err(e) => panic!("{t:?}: {e}"),
            }
        }
    }
    assert!(ok > 500, "most requests are served: {ok} ok, {rejected} rejected");
}

#[test]
fn method_names_are_their_serialized_names() {
    for m in [Method::Exact, Method::Poly] {
        let json = serde_json::to_string(&m).expect("serializes");
        assert_eq!(json, format!("\"{}\"", m.name()));
        assert_eq!(serde_json::from_str::<Method>(&json).expect("parses"), m);
    }
}
