//! A template for your own controller: copy this folder, change `control_law`, build,
//! and swap it into a running stack with `vsj swap pid -- path/to/my-controller`.
//!
//! It tracks the inverter's motor references with a PD law plus the reference's load
//! torque, and transfers bumplessly: in standby it outputs the torque already applied;
//! on the cycle it becomes active it takes the difference between that torque and its own
//! law as an offset, which fades out over `FADE_S`.

use std::time::Duration;

use vsj_bus::controller::{ControllerError, ControllerNode, Cycle};

/// Position gain, N m/rad; velocity gain, N m s/rad (the stock PID's kp, a little less
/// damping, and unlike it the reference velocity fed forward).
const KP: f64 = 1.6;
const KD: f64 = 0.004;
/// Torque limit, N m, and how long the take-over offset takes to fade, s.
const TORQUE_MAX: f64 = 1.0;
const FADE_S: f64 = 0.05;

/// Your control law: motor torques (N m) for one cycle.
fn control_law(c: &Cycle) -> (f64, f64) {
    let s = &c.sample;
    let Some(r) = c.reference else { return c.applied }; // no reference yet: hold
    let a = KP * (r.theta_a_ref - s.theta_a) + KD * (r.omega_a_ref - s.omega_a) + r.tau_ff_a;
    let b = KP * (r.theta_b_ref - s.theta_b) + KD * (r.omega_b_ref - s.omega_b) + r.tau_ff_b;
    (a, b)
}

fn main() -> Result<(), ControllerError> {
    tracing_subscriber::fmt().with_writer(std::io::stderr).init();
    // Instance, controller id and standby come from the environment `vsj swap` sets.
    let mut node = ControllerNode::from_env("my-controller")?;
    let mut offset = (0.0, 0.0);
    let mut was_active = false;
    while let Some(c) = node.next(Duration::from_millis(200))? {
        let (mut ta, mut tb) = control_law(&c);
        if c.active && !was_active {
            offset = (c.applied.0 - ta, c.applied.1 - tb); // bumpless take-over
        }
        was_active = c.active;
        if c.active {
            let fade = (1.0 - c.dt / FADE_S).max(0.0);
            offset = (offset.0 * fade, offset.1 * fade);
            ta += offset.0;
            tb += offset.1;
        } else {
            (ta, tb) = c.applied; // standby: vsj-io ignores us; match what is applied
        }
        node.send(&c, ta.clamp(-TORQUE_MAX, TORQUE_MAX), tb.clamp(-TORQUE_MAX, TORQUE_MAX))?;
    }
    Ok(())
}
