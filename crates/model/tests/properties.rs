//! Properties of the model checked by finite differences over the taut region.

use std::path::Path;

use proptest::prelude::*;
use vsj_model::{JointModel, RigParams};

fn rig(file: &str) -> RigParams {
    RigParams::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(file)).expect("rig")
}

fn set_m() -> JointModel {
    rig("rig.toml").joint()
}

/// Central difference of `g` at `x` with step `h`.
fn diff(g: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
    (g(x + h) - g(x - h)) / (2.0 * h)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Eq. (8): S is the derivative of F_L in p, and the analytic derivatives are right.
    #[test]
    fn stiffness_is_dforce_dp(theta in 480.0f64..690.0, p in 0.03f64..0.095) {
        let s = set_m().strings;
        prop_assume!(s.length(theta, p) > s.unloaded_length_m * 1.002);
        let d = s.derivatives(theta, p);
        let h = 1e-7;
        prop_assert!(rel(diff(|x| s.force(theta, x), p, h), s.stiffness(theta, p)) < 1e-6);
        prop_assert!(rel(diff(|x| s.force(x, p), theta, 1e-4), d.dforce_dtheta) < 1e-6);
        prop_assert!(rel(diff(|x| s.torque(x, p), theta, 1e-4), d.dtorque_dtheta) < 1e-6);
        prop_assert!(rel(diff(|x| s.torque(theta, x), p, h), d.dtorque_dp) < 1e-6);
        prop_assert!(rel(diff(|x| s.stiffness(x, p), theta, 1e-4), d.dstiffness_dtheta) < 1e-5);
        prop_assert!(rel(diff(|x| s.stiffness(theta, x), p, h), d.dstiffness_dp) < 1e-5);
    }

    /// Eq. (16) corrected: S_j = -d tau_net / d theta_j.
    #[test]
    fn joint_stiffness_is_minus_dtau_dthetaj(ta in 470.0f64..690.0, tb in 470.0f64..690.0, tj in -1.0f64..1.0) {
        let j = set_m();
        let st = j.state(ta, tb, tj);
        // Stay away from the slack/taut kink where the derivative jumps.
        let h = 1e-6;
        prop_assume!(st.a.taut == j.state(ta, tb, tj + 2.0 * h).a.taut && st.a.taut == j.state(ta, tb, tj - 2.0 * h).a.taut);
        prop_assume!(st.b.taut == j.state(ta, tb, tj + 2.0 * h).b.taut && st.b.taut == j.state(ta, tb, tj - 2.0 * h).b.taut);
        prop_assume!(st.a.taut || st.b.taut);
        let fd = -diff(|x| j.tau_net(ta, tb, x), tj, h);
        prop_assert!(rel(fd, st.stiffness) < 1e-6, "fd {} vs S_j {}", fd, st.stiffness);
    }

    /// Tension-only strings: a slack side contributes no force, torque or stiffness.
    #[test]
    fn slack_side_contributes_nothing(ta in 0.0f64..700.0, tb in 0.0f64..700.0, tj in -1.0f64..1.0) {
        let j = set_m();
        let st = j.state(ta, tb, tj);
        for side in [st.a, st.b] {
            if !side.taut {
                prop_assert_eq!(side.force, 0.0);
                prop_assert_eq!(side.torque, 0.0);
                prop_assert_eq!(side.stiffness, 0.0);
                prop_assert!(side.strain <= 0.0);
            } else {
                prop_assert!(side.force > 0.0 && side.stiffness > 0.0);
            }
        }
        let rj = j.link.pulley_radius_m;
        prop_assert!((st.tau_net - rj * (st.a.force - st.b.force)).abs() < 1e-12);
        prop_assert!((st.stiffness - rj * rj * (st.a.stiffness + st.b.stiffness)).abs() < 1e-9);
    }

    /// Eq. (5) and eq. (7) invert each other, in theta and in p.
    #[test]
    fn force_inverses_round_trip(theta in 485.0f64..690.0, p in 0.03f64..0.095) {
        let s = set_m().strings;
        let f = s.force(theta, p);
        prop_assume!(f > 1e-3);
        let th = s.angle_for_force(f, p).expect("angle");
        prop_assert!((th - theta).abs() < 1e-8 * theta);
        let pp = s.length_for_force(f, theta).expect("length");
        prop_assert!((pp - p).abs() < 1e-11, "p {} vs {}", pp, p);
    }

    /// The dimensionless form of model notes item 3.
    #[test]
    fn dimensionless_stiffness(theta in 485.0f64..690.0, p in 0.03f64..0.095) {
        let s = set_m().strings;
        prop_assume!(s.is_taut(theta, p));
        let l0 = s.unloaded_length_m;
        let (sd, eps) = (p / l0, s.length(theta, p) / l0 - 1.0);
        let want = eps / (1.0 + eps) + sd * sd / (1.0 + eps).powi(3);
        prop_assert!(rel(s.stiffness(theta, p) * l0 / (2.0 * s.stiffness_n), want) < 1e-12);
    }
}

#[test]
fn paper_eq16_without_rj2_would_be_wrong_by_rj2() {
    // Model notes item 1: the expanded second line of eq. (16) gives 4172 "N/m" at (500, 500, 0).
    let j = set_m();
    let st = j.state(500.0, 500.0, 0.0);
    let rj = j.link.pulley_radius_m;
    assert!(
        (st.stiffness / (rj * rj) - 4172.385).abs() < 0.01,
        "{}",
        st.stiffness / (rj * rj)
    );
}

#[test]
fn equilibrium_angle_balances_torque() {
    let j = set_m();
    let tj = j.equilibrium_angle(560.0, 500.0, 0.0, 1.2).expect("equilibrium");
    assert!(j.tau_net(560.0, 500.0, tj).abs() < 1e-9);
    assert!(tj > 0.0, "more twist on A pulls the joint positive");
    let te = j.equilibrium_angle(520.0, 520.0, 0.5, 1.2).expect("loaded equilibrium");
    assert!((j.tau_net(520.0, 520.0, te) + 0.5).abs() < 1e-9);
    assert!(
        j.equilibrium_angle(100.0, 100.0, 0.0, 1.0).is_none(),
        "both slack: no equilibrium"
    );
}
