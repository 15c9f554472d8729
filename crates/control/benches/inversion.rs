//! Speed of the static model and the inversions (issue targets: exact inversion <= 2 us,
//! polynomial evaluation <= 100 ns, release build).
//!
//! `cargo bench -p vsj-control --bench inversion`

use std::hint::black_box;
use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use vsj_control::{ExactInverter, JointTarget, PolyInverter};
use vsj_model::RigParams;

fn rig() -> RigParams {
    RigParams::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/rig.toml")).expect("rig")
}

fn benches(c: &mut Criterion) {
    let rig = rig();
    let exact = ExactInverter::new(&rig);
    let poly = PolyInverter::new(exact, 3).expect("fit");
    let joint = rig.joint();
    // A spread of feasible targets, cycled so no single branch is favoured.
    let targets: Vec<JointTarget> = [
        (-50.0, 9.0, 0.0),
        (-20.0, 6.0, 0.1),
        (0.0, 7.0, 0.0),
        (20.0, 5.0, 0.0),
        (45.0, 12.0, -0.2),
    ]
    .iter()
    .map(|&(d, s, t)| JointTarget {
        theta_j: f64::to_radians(d),
        stiffness: s,
        tau_e: t,
    })
    .collect();
    for t in &targets {
        exact.invert(t).expect("feasible bench target");
    }
    let mut k = 0usize;
    c.bench_function("model/joint_state", |b| {
        b.iter(|| joint.state(black_box(540.0), black_box(520.0), black_box(0.2)))
    });
    c.bench_function("model/tau_net_and_stiffness", |b| {
        b.iter(|| {
            let (ta, tb, tj) = (black_box(540.0), black_box(520.0), black_box(0.2));
            (joint.tau_net(ta, tb, tj), joint.stiffness(ta, tb, tj))
        })
    });
    c.bench_function("inversion/exact", |b| {
        b.iter(|| {
            k = (k + 1) % targets.len();
            exact.invert(black_box(&targets[k]))
        })
    });
    c.bench_function("inversion/exact_range", |b| {
        b.iter(|| exact.range(black_box(0.3), black_box(0.0)))
    });
    c.bench_function("poly/eval_order3", |b| {
        b.iter(|| poly.poly.eval(black_box(0.07), black_box(560.0)))
    });
    c.bench_function("inversion/poly_order3", |b| {
        b.iter(|| {
            k = (k + 1) % targets.len();
            poly.invert(black_box(&targets[k]))
        })
    });
}

criterion_group!(inversion, benches);
criterion_main!(inversion);
