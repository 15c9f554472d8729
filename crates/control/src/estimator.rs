//! Joint stiffness estimators, from the sensors the rig has.
//!
//! 1. [`force_model_stiffness`]: for each side, solve eq. (7) for `p` from the measured
//!    string force and motor angle, evaluate eq. (8) there, and sum:
//!    `S_j = r_j^2 (S_A + S_B)`. Needs the force sensors and the encoders, not the joint
//!    sensor.
//! 2. [`position_model_stiffness`]: eq. (16) (with `r_j^2`) from the motor and joint angles.
//! 3. [`OnlineStiffness`](crate::OnlineStiffness): model-free, a least-squares fit of the
//!    measured net torque `r_j (F_A - F_B)` against the joint angle over a sliding window,
//!    valid only when the data determine it (`crate::online`).
//!
//! [`LowPass`] filters the model-based ones against sensor noise and tracks the noise
//! left in its output.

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

/// A first-order low-pass filter with cut-off `fc` Hz, sampled at intervals `dt` s, that
/// also tracks the standard deviation its output keeps from white noise on its input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LowPass {
    alpha: f64,
    value: Option<f64>,
    /// Exponentially weighted mean of `(x - previous output)^2`.
    spread2: f64,
}

impl LowPass {
    /// A filter with cut-off `cutoff_hz` for samples `dt` seconds apart.
    pub fn new(cutoff_hz: f64, dt: f64) -> LowPass {
        let alpha = if cutoff_hz > 0.0 && dt > 0.0 {
            1.0 - (-std::f64::consts::TAU * cutoff_hz * dt).exp()
        } else {
            1.0
        };
        LowPass {
            alpha,
            value: None,
            spread2: 0.0,
        }
    }

    /// Feed one sample; returns the filtered value. Non-finite samples are skipped.
    pub fn update(&mut self, x: f64) -> Option<f64> {
        if x.is_finite() {
            self.value = Some(match self.value {
                None => x,
                Some(v) => {
                    let d = x - v;
                    // Slower than the filter, so the spread is averaged over its memory.
                    let a = self.alpha * 0.25;
                    self.spread2 += a * (d * d - self.spread2);
                    v + self.alpha * d
                }
            });
        }
        self.value
    }

    /// The standard deviation of the output from the noise on the input, in the input's
    /// units: for white noise, `E[(x - y)^2] = 2 sigma_x^2 / (2 - alpha)` and the output's
    /// variance is `sigma_x^2 alpha / (2 - alpha)`, so `sigma_y = sqrt(spread2 alpha / 2)`.
    /// A moving input adds its lag, so this errs high during transients. Model error (a
    /// rig file that differs from the rig) is not in it.
    pub fn output_std(&self) -> f64 {
        (self.spread2 * self.alpha * 0.5).max(0.0).sqrt()
    }

    /// The current value.
    pub fn value(&self) -> Option<f64> {
        self.value
    }

    /// Forget the state.
    pub fn reset(&mut self) {
        self.value = None;
        self.spread2 = 0.0;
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
    fn low_pass_converges_and_skips_nan() {
        let mut f = LowPass::new(10.0, 1e-3);
        for _ in 0..2000 {
            f.update(3.0);
        }
        f.update(f64::NAN);
        assert!((f.value().unwrap() - 3.0).abs() < 1e-9);
        assert!(f.output_std() < 1e-9, "no noise, no spread");
    }

    #[test]
    fn low_pass_output_std_matches_the_noise_it_keeps() {
        // Uniform noise of half-width 1 (sigma 1/sqrt(3)) through a 5 Hz filter at 1 kHz.
        let mut f = LowPass::new(5.0, 1e-3);
        let mut x: u64 = 12345;
        let mut out = Vec::new();
        for k in 0..200_000 {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let u = (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0;
            let y = f.update(10.0 + u).unwrap();
            if k > 10_000 {
                out.push(y);
            }
        }
        let mean = out.iter().sum::<f64>() / out.len() as f64;
        let sd = (out.iter().map(|y| (y - mean).powi(2)).sum::<f64>() / out.len() as f64).sqrt();
        let est = f.output_std();
        assert!((est / sd - 1.0).abs() < 0.15, "tracked {est}, measured {sd}");
    }
}
