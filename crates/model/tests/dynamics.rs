//! The dynamics (eqs. 11-13) and the fixed-step integrator.

use std::path::Path;

use vsj_model::{EndStops, JointDamping, Plant, PlantInput, PlantState, RigParams};

fn plant(damped: bool) -> Plant {
    let rig = RigParams::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/rig.toml")).expect("rig");
    let mut p = rig.plant();
    if !damped {
        p.damping = JointDamping::None;
        p.motor.viscous_friction_nms = 0.0;
    }
    p
}

/// Kinetic energy plus the strings' elastic energy `(K/L0)(L - L0)^2` per taut actuator, J.
fn energy(p: &Plant, x: &PlantState) -> f64 {
    let s = &p.joint.strings;
    let (pa, pb) = p.joint.lengths(x.theta_j);
    let v = |th: f64, pp: f64| {
        let d = (s.length(th, pp) - s.unloaded_length_m).max(0.0);
        s.stiffness_n / s.unloaded_length_m * d * d
    };
    let jm = p.motor.inertia_kg_m2;
    0.5 * jm * (x.omega_a * x.omega_a + x.omega_b * x.omega_b)
        + 0.5 * p.joint.link.inertia_kg_m2 * x.omega_j * x.omega_j
        + v(x.theta_a, pa)
        + v(x.theta_b, pb)
}

fn start() -> PlantState {
    PlantState {
        theta_a: 530.0,
        omega_a: 3.0,
        theta_b: 510.0,
        omega_b: -2.0,
        theta_j: 0.2,
        omega_j: 0.5,
    }
}

fn run(p: &Plant, x0: PlantState, u: PlantInput, dt: f64, t: f64) -> PlantState {
    let n = (t / dt).round() as usize;
    (0..n).fold(x0, |x, _| p.step_rk4(&x, &u, dt))
}

#[test]
fn the_string_forces_derive_from_the_elastic_energy() {
    // Undamped, unforced: energy is conserved to integration accuracy at 10 kHz over 1 s.
    let p = plant(false);
    let x0 = start();
    let e0 = energy(&p, &x0);
    let x1 = run(&p, x0, PlantInput::default(), 1e-4, 1.0);
    let drift = ((energy(&p, &x1) - e0) / e0).abs();
    assert!(drift < 1e-6, "relative energy drift {drift:e}");
}

#[test]
fn damping_dissipates_energy() {
    let p = plant(true);
    let x0 = start();
    let x1 = run(&p, x0, PlantInput::default(), 1e-4, 0.5);
    assert!(energy(&p, &x1) < energy(&p, &x0) * 0.9);
}

#[test]
fn rk4_is_fourth_order() {
    let p = plant(true);
    let u = PlantInput {
        tau_a: 0.2,
        tau_b: 0.1,
        tau_e: 0.05,
    };
    let reference = run(&p, start(), u, 1e-5, 0.05);
    let err = |dt: f64| (run(&p, start(), u, dt, 0.05).theta_j - reference.theta_j).abs();
    let (e1, e2) = (err(4e-4), err(2e-4));
    let order = (e1 / e2).log2();
    assert!(order > 3.5 && order < 4.5, "observed order {order} ({e1:e} -> {e2:e})");
}

#[test]
fn a_static_equilibrium_stays_put() {
    // Motors holding their load torque, link at its equilibrium: nothing moves.
    let p = plant(true);
    let (ta, tb) = (540.0, 520.0);
    let tj = p.joint.equilibrium_angle(ta, tb, 0.0, 1.0).expect("equilibrium");
    let st = p.joint.state(ta, tb, tj);
    let x0 = PlantState {
        theta_a: ta,
        theta_b: tb,
        theta_j: tj,
        ..Default::default()
    };
    let u = PlantInput {
        tau_a: st.a.torque,
        tau_b: st.b.torque,
        tau_e: 0.0,
    };
    let x1 = run(&p, x0, u, 1e-4, 0.2);
    assert!(
        (x1.theta_j - tj).abs() < 1e-9 && (x1.theta_a - ta).abs() < 1e-9,
        "{x1:?}"
    );
}

#[test]
fn small_oscillation_frequency_is_sqrt_sj_over_jj() {
    // Motors locked (huge inertia): the link oscillates at sqrt(S_j / J_j).
    let mut p = plant(false);
    p.motor.inertia_kg_m2 = 1e9;
    let (ta, tb) = (511.33745553473085, 511.33745553473085); // 7 N m/rad at theta_j = 0
    let x0 = PlantState {
        theta_a: ta,
        theta_b: tb,
        theta_j: 1e-4,
        ..Default::default()
    };
    let dt = 1e-5;
    let (mut x, mut t, mut crossings) = (x0, 0.0, Vec::new());
    while crossings.len() < 5 {
        let nx = p.step_rk4(&x, &PlantInput::default(), dt);
        if x.theta_j > 0.0 && nx.theta_j <= 0.0 {
            crossings.push(t + dt * x.theta_j / (x.theta_j - nx.theta_j));
        }
        x = nx;
        t += dt;
    }
    let period = (crossings[4] - crossings[0]) / 4.0;
    let omega = 2.0 * std::f64::consts::PI / period;
    let want = (7.0f64 / p.joint.link.inertia_kg_m2).sqrt();
    assert!((omega - want).abs() / want < 1e-4, "omega {omega} vs {want}");
}

#[test]
fn tension_damping_grows_with_tension_and_end_stops_push_back() {
    let p = plant(true);
    let soft = PlantState {
        theta_a: 495.0,
        theta_b: 495.0,
        ..Default::default()
    };
    let stiff = PlantState {
        theta_a: 560.0,
        theta_b: 560.0,
        ..Default::default()
    };
    assert!(p.damping_at(&stiff) > p.damping_at(&soft));
    let stops = EndStops {
        angle_rad: 1.06,
        stiffness_nm_per_rad: 200.0,
        damping_nms: 1.0,
    };
    assert_eq!(stops.torque(1.0, 3.0), 0.0);
    assert!(stops.torque(1.1, 0.0) < 0.0 && stops.torque(-1.1, 0.0) > 0.0);
}
