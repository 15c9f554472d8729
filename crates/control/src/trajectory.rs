//! Smooth, rate-limited motion between setpoints: large steps become quintic
//! (minimum-jerk shaped) transitions whose duration respects speed limits, so the motor
//! loops are never asked for a step they can only follow in saturation.

use serde::{Deserialize, Serialize};

use crate::inversion::{ExactInverter, JointTarget, MotorAngles};

/// Speed limits of setpoint transitions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryLimits {
    /// Peak joint speed, rad/s.
    pub joint_speed_rad_s: f64,
    /// Peak rate of change of the stiffness, N m/(rad s).
    pub stiffness_rate: f64,
    /// Peak motor speed, rad/s.
    pub motor_speed_rad_s: f64,
    /// Shortest transition, s.
    pub min_duration_s: f64,
}

/// Quintic blend `s(u) = 10u^3 - 15u^4 + 6u^5` and its derivative in `u`: zero velocity
/// and acceleration at both ends.
#[inline]
fn quintic(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let u2 = u * u;
    (u2 * u * (10.0 - 15.0 * u + 6.0 * u2), 30.0 * u2 * (1.0 - 2.0 * u + u2))
}

/// Peak of `ds/du` of the quintic blend.
const QUINTIC_PEAK: f64 = 1.875;

/// One reference point: motor angles (rad), their velocities (rad/s), and the setpoint
/// the motors correspond to.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReferencePoint {
    /// Motor angles, rad.
    pub angles: MotorAngles,
    /// Motor A velocity, rad/s.
    pub omega_a: f64,
    /// Motor B velocity, rad/s.
    pub omega_b: f64,
    /// The setpoint this point realises (interpolated), when it is one.
    pub target: Option<JointTarget>,
    /// Whether the transition is complete.
    pub settled: bool,
}

/// A transition from one reference to a target setpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    from_angles: MotorAngles,
    from_target: Option<JointTarget>,
    to_target: JointTarget,
    to_angles: MotorAngles,
    duration: f64,
}

impl Transition {
    /// Plan a move from the current reference (`from_angles`, and the setpoint it realises
    /// if any) to `to_target`, whose exact inversion is `to_angles`.
    pub fn plan(
        from_angles: MotorAngles,
        from_target: Option<JointTarget>,
        to_target: JointTarget,
        to_angles: MotorAngles,
        lim: &TrajectoryLimits,
    ) -> Transition {
        let motor = (to_angles.theta_a - from_angles.theta_a)
            .abs()
            .max((to_angles.theta_b - from_angles.theta_b).abs());
        let mut duration = QUINTIC_PEAK * motor / lim.motor_speed_rad_s.max(1e-9);
        if let Some(f) = from_target {
            duration = duration
                .max(QUINTIC_PEAK * (to_target.theta_j - f.theta_j).abs() / lim.joint_speed_rad_s.max(1e-9))
                .max(QUINTIC_PEAK * (to_target.stiffness - f.stiffness).abs() / lim.stiffness_rate.max(1e-9));
        }
        Transition {
            from_angles,
            from_target,
            to_target,
            to_angles,
            duration: duration.max(lim.min_duration_s),
        }
    }

    /// How long the transition takes, s.
    pub fn duration(&self) -> f64 {
        self.duration
    }

    /// The target setpoint.
    pub fn target(&self) -> JointTarget {
        self.to_target
    }

    /// The reference `t` seconds into the transition. Between two setpoints the path is
    /// interpolated in setpoint space and inverted exactly at each point (every point a
    /// static equilibrium); from a state that is no setpoint (start-up), or where an
    /// intermediate point is infeasible, the motor angles are interpolated directly.
    pub fn at(&self, inv: &ExactInverter, t: f64) -> ReferencePoint {
        let u = if self.duration > 0.0 { t / self.duration } else { 1.0 };
        let (s, ds_du) = quintic(u);
        let ds_dt = if self.duration > 0.0 && (0.0..1.0).contains(&u) {
            ds_du / self.duration
        } else {
            0.0
        };
        let settled = u >= 1.0;
        let lerp = |a: f64, b: f64| a + s * (b - a);
        let direct = |from: &MotorAngles| ReferencePoint {
            angles: MotorAngles {
                theta_a: lerp(from.theta_a, self.to_angles.theta_a),
                theta_b: lerp(from.theta_b, self.to_angles.theta_b),
            },
            omega_a: ds_dt * (self.to_angles.theta_a - from.theta_a),
            omega_b: ds_dt * (self.to_angles.theta_b - from.theta_b),
            target: settled.then_some(self.to_target),
            settled,
        };
        if settled {
            return ReferencePoint {
                angles: self.to_angles,
                omega_a: 0.0,
                omega_b: 0.0,
                target: Some(self.to_target),
                settled,
            };
        }
        let Some(f) = self.from_target else {
            return direct(&self.from_angles);
        };
        let target_at = |s: f64| JointTarget {
            theta_j: f.theta_j + s * (self.to_target.theta_j - f.theta_j),
            stiffness: f.stiffness + s * (self.to_target.stiffness - f.stiffness),
            tau_e: f.tau_e + s * (self.to_target.tau_e - f.tau_e),
        };
        let here = target_at(s);
        match inv.invert(&here) {
            Ok(angles) => {
                // Velocity: the path's derivative by a small central difference in s.
                let h = 1e-4;
                let (s0, s1) = ((s - h).max(0.0), (s + h).min(1.0));
                let (Ok(a0), Ok(a1)) = (inv.invert(&target_at(s0)), inv.invert(&target_at(s1))) else {
                    return direct(&self.from_angles);
                };
                let k = if s1 > s0 { ds_dt / (s1 - s0) } else { 0.0 };
                ReferencePoint {
                    angles,
                    omega_a: k * (a1.theta_a - a0.theta_a),
                    omega_b: k * (a1.theta_b - a0.theta_b),
                    target: Some(here),
                    settled,
                }
            }
            Err(_) => direct(&self.from_angles),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inv() -> ExactInverter {
        let rig =
            vsj_model::RigParams::from_toml_str(include_str!("../../../config/rig.toml"), "rig.toml".as_ref()).unwrap();
        ExactInverter::new(&rig)
    }

    const LIM: TrajectoryLimits = TrajectoryLimits {
        joint_speed_rad_s: 1.0,
        stiffness_rate: 20.0,
        motor_speed_rad_s: 100.0,
        min_duration_s: 0.05,
    };

    #[test]
    fn a_step_becomes_a_smooth_bounded_transition() {
        let inv = inv();
        let a = JointTarget {
            theta_j: 0.0,
            stiffness: 7.0,
            tau_e: 0.0,
        };
        let b = JointTarget {
            theta_j: 20f64.to_radians(),
            stiffness: 7.0,
            tau_e: 0.0,
        };
        let (ma, mb) = (inv.invert(&a).unwrap(), inv.invert(&b).unwrap());
        let tr = Transition::plan(ma, Some(a), b, mb, &LIM);
        let dt = 1e-3;
        let mut prev = tr.at(&inv, 0.0);
        assert_eq!(prev.angles, ma);
        let mut peak = 0.0f64;
        let mut t = dt;
        while t < tr.duration() + 0.01 {
            let p = tr.at(&inv, t);
            let speed = ((p.angles.theta_a - prev.angles.theta_a) / dt).abs();
            peak = peak.max(speed);
            // The feed-forward velocity matches the path.
            assert!((p.omega_a - (p.angles.theta_a - prev.angles.theta_a) / dt).abs() < 2.0 + 0.05 * speed);
            // Every point on the way is a static equilibrium at the interpolated setpoint.
            if let Some(tg) = p.target {
                let st = inv.joint.state(p.angles.theta_a, p.angles.theta_b, tg.theta_j);
                assert!((st.stiffness - tg.stiffness).abs() < 1e-6 && st.tau_net.abs() < 1e-6);
            }
            prev = p;
            t += dt;
        }
        assert!(prev.settled && prev.angles == mb);
        assert!(peak <= LIM.motor_speed_rad_s * 1.05, "peak motor speed {peak}");
        assert!(tr.duration() >= QUINTIC_PEAK * b.theta_j / LIM.joint_speed_rad_s);
    }

    #[test]
    fn start_up_from_slack_strings_interpolates_the_motors() {
        let inv = inv();
        let b = JointTarget {
            theta_j: 0.0,
            stiffness: 7.0,
            tau_e: 0.0,
        };
        let mb = inv.invert(&b).unwrap();
        let from = MotorAngles {
            theta_a: 480.0,
            theta_b: 480.0,
        };
        let tr = Transition::plan(from, None, b, mb, &LIM);
        assert!((tr.duration() - QUINTIC_PEAK * (mb.theta_a - 480.0) / 100.0).abs() < 1e-9);
        let mid = tr.at(&inv, 0.5 * tr.duration());
        assert!((mid.angles.theta_a - 0.5 * (480.0 + mb.theta_a)).abs() < 1e-9);
        assert!(tr.at(&inv, 2.0 * tr.duration()).settled);
    }
}
