//! Joint stiffness estimators, from the sensors the rig has.
//!
//! 1. [`force_model_stiffness`]: for each side, solve eq. (7) for `p` from the measured
//!    string force and motor angle, evaluate eq. (8) there, and sum:
//!    `S_j = r_j^2 (S_A + S_B)`. Needs the force sensors and the encoders, not the joint
//!    sensor.
//! 2. [`position_model_stiffness`]: eq. (16) (with `r_j^2`) from the motor and joint angles.
//! 3. [`OnlineStiffness`]: model-free, a recursive least-squares fit with forgetting of the
//!    measured net torque `r_j (F_A - F_B)` against the joint angle while the joint moves.
//!
//! [`LowPass`] filters each against sensor noise.

use serde::Serialize;
use vsj_model::JointModel;

/// Below this string force (N) a side is treated as slack by the force-model estimate.
pub const MIN_TAUT_FORCE_N: f64 = 0.5;

/// Stiffness from measured forces `force_a`, `force_b` (N) and motor angles `theta_a`,
/// `theta_b` (rad), N m/rad; `None` when a side carries no measurable tension.
pub fn force_model_stiffness(
    joint: &JointModel,
    theta_a: f64,
    theta_b: f64,
    force_a: f64,
    force_b: f64,
) -> Option<f64> {
    if force_a < MIN_TAUT_FORCE_N || force_b < MIN_TAUT_FORCE_N {
        return None;
    }
    let s = &joint.strings;
    let pa = s.length_for_force(force_a, theta_a)?;
    let pb = s.length_for_force(force_b, theta_b)?;
    let rj = joint.link.pulley_radius_m;
    let v = rj * rj * (s.stiffness(theta_a, pa) + s.stiffness(theta_b, pb));
    v.is_finite().then_some(v)
}

/// Stiffness from motor angles and the joint angle (eq. 16 with `r_j^2`), N m/rad;
/// `None` when a side is slack there.
pub fn position_model_stiffness(joint: &JointModel, theta_a: f64, theta_b: f64, theta_j: f64) -> Option<f64> {
    let st = joint.state(theta_a, theta_b, theta_j);
    (st.a.taut && st.b.taut && st.stiffness.is_finite()).then_some(st.stiffness)
}

/// A first-order low-pass filter with cut-off `fc` Hz, sampled at intervals `dt` s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    alpha: f64,
    value: Option<f64>,
}

impl LowPass {
    /// A filter with cut-off `cutoff_hz` for samples `dt` seconds apart.
    pub fn new(cutoff_hz: f64, dt: f64) -> LowPass {
        let alpha = if cutoff_hz > 0.0 && dt > 0.0 {
            1.0 - (-std::f64::consts::TAU * cutoff_hz * dt).exp()
        } else {
            1.0
        };
        LowPass { alpha, value: None }
    }

    /// Feed one sample; returns the filtered value. Non-finite samples are skipped.
    pub fn update(&mut self, x: f64) -> Option<f64> {
        if x.is_finite() {
            self.value = Some(match self.value {
                None => x,
                Some(v) => v + self.alpha * (x - v),
            });
        }
        self.value
    }

    /// The current value.
    pub fn value(&self) -> Option<f64> {
        self.value
    }

    /// Forget the state.
    pub fn reset(&mut self) {
        self.value = None;
    }
}

/// The online estimate's state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OnlineEstimate {
    /// Estimated stiffness `-d tau_net / d theta_j`, N m/rad.
    pub stiffness: f64,
    /// Estimated equilibrium angle (where the net torque is zero), rad.
    pub equilibrium: f64,
    /// Whether the joint has moved enough, recently, for the estimate to mean something.
    pub valid: bool,
}

/// Recursive least squares with exponential forgetting of `tau_net = -k theta_j + c`.
///
/// Only informative while the joint moves against its strings with the motors still
/// (for example when pushed by an external torque, or in a release test); validity
/// requires the recent joint-angle spread to exceed `min_spread` rad.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineStiffness {
    lambda: f64,
    theta: [f64; 2],
    p: [[f64; 2]; 2],
    mean: f64,
    var: f64,
    min_spread: f64,
    samples: u64,
}

impl OnlineStiffness {
    /// An estimator with forgetting factor `lambda` (0 < lambda <= 1; memory about
    /// `1/(1 - lambda)` samples) that needs a joint-angle spread of `min_spread` rad.
    pub fn new(lambda: f64, min_spread: f64) -> OnlineStiffness {
        let lambda = if lambda > 0.0 && lambda <= 1.0 { lambda } else { 0.999 };
        OnlineStiffness {
            lambda,
            theta: [0.0, 0.0],
            p: [[1e6, 0.0], [0.0, 1e6]],
            mean: 0.0,
            var: 0.0,
            min_spread,
            samples: 0,
        }
    }

    /// Feed one measurement: joint angle (rad) and net string torque `r_j (F_A - F_B)` (N m).
    pub fn update(&mut self, theta_j: f64, tau_net: f64) -> OnlineEstimate {
        if theta_j.is_finite() && tau_net.is_finite() {
            let phi = [theta_j, 1.0];
            let pphi = [
                self.p[0][0] * phi[0] + self.p[0][1] * phi[1],
                self.p[1][0] * phi[0] + self.p[1][1] * phi[1],
            ];
            let denom = self.lambda + phi[0] * pphi[0] + phi[1] * pphi[1];
            let gain = [pphi[0] / denom, pphi[1] / denom];
            let err = tau_net - (self.theta[0] * phi[0] + self.theta[1] * phi[1]);
            self.theta[0] += gain[0] * err;
            self.theta[1] += gain[1] * err;
            for (row, g) in self.p.iter_mut().zip(gain) {
                for (cell, pc) in row.iter_mut().zip(pphi) {
                    *cell = (*cell - g * pc) / self.lambda;
                }
            }
            // Keep P symmetric and bounded (covariance wind-up while the joint is still).
            let off = 0.5 * (self.p[0][1] + self.p[1][0]);
            self.p[0][1] = off;
            self.p[1][0] = off;
            for d in 0..2 {
                self.p[d][d] = self.p[d][d].min(1e8);
            }
            // Exponentially weighted spread of the joint angle.
            let a = 1.0 - self.lambda;
            let delta = theta_j - self.mean;
            self.mean += a * delta;
            self.var = (1.0 - a) * (self.var + a * delta * delta);
            self.samples += 1;
        }
        self.estimate()
    }

    /// The current estimate.
    pub fn estimate(&self) -> OnlineEstimate {
        let k = -self.theta[0];
        OnlineEstimate {
            stiffness: k,
            equilibrium: if k != 0.0 { self.theta[1] / k } else { 0.0 },
            valid: self.samples > 50 && self.var.sqrt() >= self.min_spread && k > 0.0 && k.is_finite(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint() -> JointModel {
        let rig =
            vsj_model::RigParams::from_toml_str(include_str!("../../../config/rig.toml"), "rig.toml".as_ref()).unwrap();
        rig.joint()
    }

    #[test]
    fn force_model_recovers_the_true_stiffness_from_true_forces() {
        let j = joint();
        for (ta, tb, tj) in [(530.0, 520.0, 0.1), (560.0, 500.0, 0.4), (600.0, 650.0, -0.3)] {
            let st = j.state(ta, tb, tj);
            let est = force_model_stiffness(&j, ta, tb, st.a.force, st.b.force).unwrap();
            assert!(
                ((est - st.stiffness) / st.stiffness).abs() < 1e-9,
                "{est} vs {}",
                st.stiffness
            );
            let pos = position_model_stiffness(&j, ta, tb, tj).unwrap();
            assert!((pos - st.stiffness).abs() < 1e-12);
        }
        assert_eq!(force_model_stiffness(&j, 500.0, 500.0, 0.0, 10.0), None);
    }

    #[test]
    fn online_fit_finds_the_slope_of_a_moving_joint() {
        let mut est = OnlineStiffness::new(0.995, 0.005);
        let mut last = est.estimate();
        for k in 0..3000 {
            let th = 0.1 * (k as f64 * 0.05).sin();
            last = est.update(th, -7.0 * (th - 0.02) + 1e-3 * ((k * 7919) % 13) as f64 / 13.0);
        }
        assert!(last.valid && (last.stiffness - 7.0).abs() < 0.05, "{last:?}");
        assert!((last.equilibrium - 0.02).abs() < 1e-3);
    }

    #[test]
    fn online_fit_is_invalid_while_the_joint_is_still() {
        let mut est = OnlineStiffness::new(0.995, 0.005);
        let mut last = est.estimate();
        for _ in 0..3000 {
            last = est.update(0.1, 0.0);
        }
        assert!(!last.valid);
    }

    #[test]
    fn low_pass_converges_and_skips_nan() {
        let mut f = LowPass::new(10.0, 1e-3);
        for _ in 0..2000 {
            f.update(3.0);
        }
        f.update(f64::NAN);
        assert!((f.value().unwrap() - 3.0).abs() < 1e-9);
    }
}
