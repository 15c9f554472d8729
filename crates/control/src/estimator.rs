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

use nalgebra::{SMatrix, SVector};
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
    /// Estimated stiffness `-d tau_net / d theta_j` at fixed motor angles, N m/rad.
    pub stiffness: f64,
    /// Its standard deviation from the fit, N m/rad.
    pub std: f64,
    /// Whether the data determine it: the joint moved independently of the motors
    /// recently, and the fit's uncertainty is small.
    pub valid: bool,
}

/// Parameters of the local linear model.
const N: usize = 4;

/// Model-free online stiffness: recursive least squares with exponential forgetting of
/// the local linear model `tau_net = -k theta_j + a theta_A + b theta_B + c`.
///
/// The net string torque is a static function of the three angles, whatever the link
/// dynamics, so the fit holds during any motion; `k` is only determined when the joint
/// moves independently of the motors (pushed, released, oscillating), which the fit's
/// own covariance tells: [`OnlineEstimate::valid`] needs the relative standard deviation
/// of `k` below `max_rel_std`.
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineStiffness {
    lambda: f64,
    theta: SVector<f64, N>,
    p: SMatrix<f64, N, N>,
    origin: Option<[f64; 3]>,
    noise_var: f64,
    max_rel_std: f64,
    samples: u64,
}

impl OnlineStiffness {
    /// An estimator with forgetting factor `lambda` (0 < lambda <= 1; memory about
    /// `1/(1 - lambda)` samples) that reports valid below `max_rel_std` relative error.
    pub fn new(lambda: f64, max_rel_std: f64) -> OnlineStiffness {
        let lambda = if lambda > 0.0 && lambda <= 1.0 { lambda } else { 0.999 };
        OnlineStiffness {
            lambda,
            theta: SVector::zeros(),
            p: SMatrix::identity() * 1e4,
            origin: None,
            noise_var: 0.0,
            max_rel_std,
            samples: 0,
        }
    }

    /// Feed one measurement: joint and motor angles (rad) and the net string torque
    /// `r_j (F_A - F_B)` (N m).
    pub fn update(&mut self, theta_j: f64, theta_a: f64, theta_b: f64, tau_net: f64) -> OnlineEstimate {
        if !(theta_j.is_finite() && theta_a.is_finite() && theta_b.is_finite() && tau_net.is_finite()) {
            return self.estimate();
        }
        // Angles relative to the first sample keep the regression well conditioned.
        let o = *self.origin.get_or_insert([theta_j, theta_a, theta_b]);
        let phi = SVector::<f64, N>::new(theta_j - o[0], theta_a - o[1], theta_b - o[2], 1.0);
        let pphi = self.p * phi;
        let denom = self.lambda + phi.dot(&pphi);
        let err = tau_net - self.theta.dot(&phi);
        self.theta += pphi * (err / denom);
        // Without excitation P grows as 1/lambda^n: stop forgetting past a bound.
        let forget = if self.p.trace() < 1e8 { self.lambda } else { 1.0 };
        self.p = (self.p - pphi * pphi.transpose() / denom) / forget;
        // Exponentially weighted residual variance (a priori error, scaled).
        let a = 1.0 - self.lambda;
        let e2 = err * err * self.lambda / denom;
        self.noise_var = if self.samples == 0 {
            e2
        } else {
            (1.0 - a) * self.noise_var + a * e2
        };
        self.samples += 1;
        self.estimate()
    }

    /// The current estimate.
    pub fn estimate(&self) -> OnlineEstimate {
        let k = -self.theta[0];
        // Var(k) ~ sigma^2 * P00 * (1 - lambda) for an exponentially weighted fit.
        let std = (self.noise_var * self.p[(0, 0)] * (1.0 - self.lambda).max(1e-6))
            .max(0.0)
            .sqrt();
        OnlineEstimate {
            stiffness: k,
            std,
            valid: self.samples > 200 && k > 0.0 && k.is_finite() && std < self.max_rel_std * k,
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

    /// A deterministic noise sequence in [-1, 1].
    fn noise(k: usize) -> f64 {
        ((k * 7919 + 13) % 1000) as f64 / 500.0 - 1.0
    }

    #[test]
    fn online_fit_finds_the_stiffness_of_a_joint_swinging_against_held_motors() {
        let j = joint();
        let (ta, tb) = (520.0, 520.0);
        let k_true = j.stiffness(ta, tb, 0.0);
        let mut est = OnlineStiffness::new(0.998, 0.03);
        let mut last = est.estimate();
        for k in 0..3000 {
            let th = 0.1 * (-(k as f64) * 1e-3).exp() * (k as f64 * 0.05).cos();
            let tau = j.tau_net(ta, tb, th) + 2e-3 * noise(k);
            last = est.update(th, ta, tb, tau);
        }
        assert!(last.valid, "{last:?}");
        assert!(
            (last.stiffness - k_true).abs() / k_true < 0.03,
            "{} vs {k_true}",
            last.stiffness
        );
    }

    #[test]
    fn online_fit_is_invalid_when_the_joint_only_follows_the_motors() {
        // Quasi-static moves: the joint angle is a function of the motor angles, so the
        // slope in theta_j alone is not determined.
        let j = joint();
        let mut est = OnlineStiffness::new(0.998, 0.03);
        let mut last = est.estimate();
        for k in 0..3000 {
            let d = 5.0 * (k as f64 * 0.003).sin();
            let (ta, tb) = (520.0 + d, 520.0 - d);
            let th = j.equilibrium_angle(ta, tb, 0.0, 1.1).unwrap();
            last = est.update(th, ta, tb, j.tau_net(ta, tb, th) + 2e-3 * noise(k));
        }
        assert!(!last.valid, "{last:?}");
        // And a joint held still says nothing either.
        let mut still = OnlineStiffness::new(0.998, 0.03);
        for k in 0..3000 {
            last = still.update(0.1, 520.0, 520.0, 1e-3 * noise(k));
        }
        assert!(!last.valid, "{last:?}");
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
