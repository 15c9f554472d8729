//! The model-free online stiffness estimate: a least-squares fit over a sliding window,
//! valid only when the data determine it.
//!
//! The net string torque `tau = r_j (F_A - F_B)` is a static function of the joint and
//! motor angles whatever the link's dynamics, so over a short window it is fitted by the
//! local linear model
//!
//! ```text
//! tau = -k theta_j + a theta_A + b theta_B + c
//! ```
//!
//! and `k` is the joint stiffness at fixed motor angles. The fit says how well it knows
//! `k`: the standard error from the window's residuals, inflated for their correlation
//! from one sample to the next. The estimate is flagged valid only when
//! - the window is full;
//! - the motors moved little over it (a linear model of a TSA holds over a small motor
//!   motion only);
//! - the joint stayed within a small range (the slope over the range is then the
//!   stiffness at its middle);
//! - the joint moved on its own, independently of the motors (pushed, released,
//!   oscillating), enough that the standard error is below `max_rel_std` of `k`.
//!
//! A joint that only follows its motors, or is held still, gives no valid estimate:
//! [`OnlineState`] says which condition failed.

use std::collections::VecDeque;

use nalgebra::{SMatrix, SVector};
use serde::Serialize;

/// Why the online estimate is or is not valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnlineState {
    /// Not enough samples in the window yet.
    Filling,
    /// The data determine `k` within the bound.
    Valid,
    /// The motors moved too much over the window for the local model.
    MotorsMoving,
    /// The joint moved over too wide a range for one stiffness.
    RangeTooWide,
    /// The joint did not move independently of the motors enough (held, or following
    /// them): `k` is not determined within the bound.
    NotExcited,
}

impl OnlineState {
    /// Wire code (in [`vsj_bus::StiffnessEstimate`]'s `online_state`).
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            OnlineState::Filling => 0,
            OnlineState::Valid => 1,
            OnlineState::MotorsMoving => 2,
            OnlineState::RangeTooWide => 3,
            OnlineState::NotExcited => 4,
        }
    }
}

/// The online estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OnlineEstimate {
    /// Estimated stiffness `-d tau / d theta_j` at fixed motor angles, N m/rad (NaN
    /// before the first fit).
    pub stiffness: f64,
    /// Its standard error (1 sigma), N m/rad (infinite when not determined).
    pub std: f64,
    /// Whether it is determined: [`OnlineState::Valid`].
    pub valid: bool,
    /// Why it is valid or not.
    pub state: OnlineState,
}

/// The fit's bounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnlineConfig {
    /// Samples in the window.
    pub window: usize,
    /// Samples between two fits (the fit costs O(window)).
    pub fit_every: usize,
    /// Valid only below this relative standard error.
    pub max_rel_std: f64,
    /// Largest motion of either motor over the window, rad.
    pub max_motor_motion_rad: f64,
    /// Largest range of the joint angle over the window, rad.
    pub max_joint_range_rad: f64,
}

impl OnlineConfig {
    /// The defaults for samples `dt` seconds apart: a 0.4 s window fitted every 10 ms,
    /// valid below 1 % (1 sigma), motors within 0.5 rad and the joint within 4 deg.
    #[must_use]
    pub fn for_period(dt: f64) -> OnlineConfig {
        let per_s = if dt > 0.0 && dt.is_finite() { 1.0 / dt } else { 1000.0 };
        let samples = |s: f64| ((s * per_s).round() as usize).max(1);
        OnlineConfig {
            window: samples(0.4).max(16),
            fit_every: samples(0.01),
            max_rel_std: 0.01,
            max_motor_motion_rad: 0.5,
            max_joint_range_rad: 4f64.to_radians(),
        }
    }
}

/// Sliding-window least squares of the local linear model (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineStiffness {
    cfg: OnlineConfig,
    /// (theta_j, theta_A, theta_B, tau) per sample.
    window: VecDeque<[f64; 4]>,
    since_fit: usize,
    last: OnlineEstimate,
}

impl OnlineStiffness {
    /// An estimator with these bounds.
    #[must_use]
    pub fn new(cfg: OnlineConfig) -> OnlineStiffness {
        OnlineStiffness {
            window: VecDeque::with_capacity(cfg.window + 1),
            cfg,
            since_fit: 0,
            last: OnlineEstimate {
                stiffness: f64::NAN,
                std: f64::INFINITY,
                valid: false,
                state: OnlineState::Filling,
            },
        }
    }

    /// Forget the window (after a gap in the samples, or readings flagged invalid).
    pub fn reset(&mut self) {
        self.window.clear();
        self.since_fit = 0;
        self.last = OnlineEstimate {
            state: OnlineState::Filling,
            valid: false,
            ..self.last
        };
    }

    /// Feed one measurement: joint and motor angles (rad) and the net string torque
    /// `r_j (F_A - F_B)` (N m). Non-finite ones are skipped.
    pub fn update(&mut self, theta_j: f64, theta_a: f64, theta_b: f64, tau_net: f64) -> OnlineEstimate {
        if !(theta_j.is_finite() && theta_a.is_finite() && theta_b.is_finite() && tau_net.is_finite()) {
            return self.last;
        }
        self.window.push_back([theta_j, theta_a, theta_b, tau_net]);
        if self.window.len() > self.cfg.window {
            self.window.pop_front();
        }
        self.since_fit += 1;
        if self.window.len() < self.cfg.window {
            self.last.state = OnlineState::Filling;
            self.last.valid = false;
        } else if self.since_fit >= self.cfg.fit_every {
            self.since_fit = 0;
            self.last = self.fit();
        }
        self.last
    }

    /// The latest estimate.
    #[must_use]
    pub fn estimate(&self) -> OnlineEstimate {
        self.last
    }

    fn fit(&self) -> OnlineEstimate {
        let w = &self.window;
        let Some(first) = w.front() else {
            return self.last;
        };
        let mut lo = *first;
        let mut hi = *first;
        for s in w {
            for i in 0..3 {
                lo[i] = lo[i].min(s[i]);
                hi[i] = hi[i].max(s[i]);
            }
        }
        let motor_motion = (hi[1] - lo[1]).max(hi[2] - lo[2]);
        let joint_range = hi[0] - lo[0];
        // Centred on the window's middle of range: a well-conditioned regression.
        let mid = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])];
        let row = |s: &[f64; 4]| SVector::<f64, 4>::new(s[0] - mid[0], s[1] - mid[1], s[2] - mid[2], 1.0);
        let mut xtx = SMatrix::<f64, 4, 4>::zeros();
        let mut xty = SVector::<f64, 4>::zeros();
        for s in w {
            let x = row(s);
            xtx += x * x.transpose();
            xty += x * s[3];
        }
        let not_determined = OnlineEstimate {
            stiffness: self.last.stiffness,
            std: f64::INFINITY,
            valid: false,
            state: OnlineState::NotExcited,
        };
        // The motor columns are often constant (held motors): a pseudo-inverse keeps the
        // fit defined and leaves their coefficients at zero.
        let svd = xtx.svd(true, true);
        let Ok(inv) = svd.pseudo_inverse(1e-12 * svd.singular_values.max()) else {
            return not_determined;
        };
        let beta = inv * xty;
        let n = w.len();
        let mut ss = 0.0;
        let mut lag = 0.0;
        let mut prev: Option<f64> = None;
        for s in w {
            let r = s[3] - beta.dot(&row(s));
            ss += r * r;
            if let Some(p) = prev {
                lag += r * p;
            }
            prev = Some(r);
        }
        let dof = n.saturating_sub(4).max(1) as f64;
        let sigma2 = ss / dof;
        // Correlated residuals carry less information than as many independent ones.
        let rho = if ss > 0.0 { (lag / ss).clamp(0.0, 0.99) } else { 0.0 };
        let inflation = ((1.0 + rho) / (1.0 - rho)).sqrt();
        let var_k = sigma2 * inv[(0, 0)];
        let k = -beta[0];
        let std = if var_k.is_finite() && var_k >= 0.0 && inv[(0, 0)] > 0.0 {
            var_k.sqrt() * inflation
        } else {
            f64::INFINITY
        };
        if !k.is_finite() {
            return not_determined;
        }
        let state = if motor_motion > self.cfg.max_motor_motion_rad {
            OnlineState::MotorsMoving
        } else if joint_range > self.cfg.max_joint_range_rad {
            OnlineState::RangeTooWide
        } else if k > 0.0 && std < self.cfg.max_rel_std * k {
            OnlineState::Valid
        } else {
            OnlineState::NotExcited
        };
        OnlineEstimate {
            stiffness: k,
            std,
            valid: state == OnlineState::Valid,
            state,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vsj_model::JointModel;

    fn joint() -> JointModel {
        let rig = vsj_model::RigParams::from_toml_str(include_str!("../../../config/rig.toml"), "rig.toml".as_ref())
            .expect("the shipped rig file");
        rig.joint()
    }

    /// A deterministic noise sequence in [-1, 1].
    fn noise(k: usize) -> f64 {
        ((k * 7919 + 13) % 1000) as f64 / 500.0 - 1.0
    }

    fn estimator() -> OnlineStiffness {
        OnlineStiffness::new(OnlineConfig::for_period(1e-3))
    }

    #[test]
    fn finds_the_stiffness_of_a_joint_swinging_against_held_motors() {
        let j = joint();
        let (ta, tb) = (520.0, 520.0);
        let k_true = j.stiffness(ta, tb, 0.0);
        let mut est = estimator();
        let mut last = est.estimate();
        // A swing decaying over a second, sampled 0.6 s after it began.
        for k in 0..600 {
            let th = 0.03 * (-(k as f64) * 1e-3).exp() * (k as f64 * 0.05).cos();
            let tau = j.tau_net(ta, tb, th) + 2e-3 * noise(k);
            last = est.update(th, ta, tb, tau);
        }
        assert!(last.valid, "{last:?}");
        assert!(
            (last.stiffness - k_true).abs() / k_true < 0.02,
            "{} vs {k_true}",
            last.stiffness
        );
        assert!(last.std > 0.0 && last.std < 0.01 * k_true, "{last:?}");
    }

    #[test]
    fn is_not_valid_when_the_joint_only_follows_the_motors() {
        let j = joint();
        let mut est = estimator();
        let mut last = est.estimate();
        for k in 0..3000 {
            let d = 0.2 * (k as f64 * 0.003).sin();
            let (ta, tb) = (520.0 + d, 520.0 - d);
            let th = j.equilibrium_angle(ta, tb, 0.0, 1.1).expect("equilibrium");
            last = est.update(th, ta, tb, j.tau_net(ta, tb, th) + 2e-3 * noise(k));
            assert!(!last.valid, "sample {k}: {last:?}");
        }
        assert_eq!(last.state, OnlineState::NotExcited, "{last:?}");
    }

    #[test]
    fn is_not_valid_for_a_joint_held_still_or_motors_on_the_move() {
        let mut still = estimator();
        let mut last = still.estimate();
        for k in 0..3000 {
            last = still.update(0.1, 520.0, 520.0, 1e-3 * noise(k));
        }
        assert!(!last.valid, "{last:?}");
        let j = joint();
        let mut moving = estimator();
        for k in 0..3000 {
            let ta = 500.0 + k as f64 * 0.01;
            let th = 0.03 * (k as f64 * 0.05).cos();
            last = moving.update(th, ta, 520.0, j.tau_net(ta, 520.0, th));
        }
        assert_eq!(last.state, OnlineState::MotorsMoving, "{last:?}");
    }

    #[test]
    fn at_4_khz_it_gives_what_it_gives_at_1_khz() {
        // The same swing, sampled at 1 and 4 kHz, with the same noise per sample: the
        // window and the refit interval are in seconds, so the estimates agree within
        // their standard errors, and the faster one's is about half (four times the
        // samples).
        let j = joint();
        let (ta, tb) = (520.0, 520.0);
        let run = |dt: f64| {
            let mut est = OnlineStiffness::new(OnlineConfig::for_period(dt));
            let mut last = est.estimate();
            let n = (0.6 / dt).round() as usize;
            for k in 0..n {
                let t = k as f64 * dt;
                let th = 0.03 * (-t).exp() * (50.0 * t).cos();
                last = est.update(th, ta, tb, j.tau_net(ta, tb, th) + 2e-3 * noise(k));
            }
            last
        };
        let (slow, fast) = (run(1e-3), run(2.5e-4));
        assert!(slow.valid && fast.valid, "{slow:?} {fast:?}");
        let diff = (slow.stiffness - fast.stiffness).abs();
        assert!(diff < 3.0 * slow.std.hypot(fast.std), "{slow:?} {fast:?}");
        assert!(fast.std < 0.75 * slow.std, "{slow:?} {fast:?}");
    }

    #[test]
    fn a_reset_empties_the_window() {
        let mut est = estimator();
        for k in 0..1000 {
            est.update(0.01 * (k as f64 * 0.05).cos(), 520.0, 520.0, 0.1);
        }
        est.reset();
        assert_eq!(est.estimate().state, OnlineState::Filling);
        assert!(!est.estimate().valid);
    }
}
