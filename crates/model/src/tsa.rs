//! One twisted-string actuator: eqs. (1)-(8) of the paper, tension-only.

use serde::{Deserialize, Serialize};

/// The strings of one twisted-string actuator (two strings twisted by one motor).
///
/// Both actuators of the joint use the same strings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StringParams {
    /// Radius `r` of the helix formed by the strings, m.
    pub radius_m: f64,
    /// Unloaded (untwisted, unstretched) string length `L0`, m.
    pub unloaded_length_m: f64,
    /// String stiffness `K` normalised per unit length (force per unit strain), N.
    pub stiffness_n: f64,
}

/// The state of one actuator at a motor angle and transmission length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TsaState {
    /// String length `L = sqrt(p^2 + r^2 theta^2)` (eq. 1), m.
    pub length: f64,
    /// Helix angle `alpha = atan2(r theta, p)` (eq. 2), rad.
    pub helix_angle: f64,
    /// String strain `L / L0 - 1` (negative when slack), dimensionless.
    pub strain: f64,
    /// Whether the strings carry tension (`L > L0`).
    pub taut: bool,
    /// Load force `F_L` along the transmission (eq. 7), N. Zero when slack.
    pub force: f64,
    /// Load torque `tau_L` on the motor (eq. 6), N m. Zero when slack.
    pub torque: f64,
    /// Transmission stiffness `S = dF_L/dp` (eq. 8), N/m. Zero when slack.
    pub stiffness: f64,
}

/// Partial derivatives of one actuator's force, torque and stiffness, for Newton solvers.
///
/// All are zero on a slack actuator. `dtorque_dp == dforce_dtheta` (both derive from
/// one elastic potential).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TsaDerivatives {
    /// `dF_L/dtheta`, N/rad.
    pub dforce_dtheta: f64,
    /// `dF_L/dp = S`, N/m.
    pub dforce_dp: f64,
    /// `dtau_L/dtheta`, N m/rad.
    pub dtorque_dtheta: f64,
    /// `dtau_L/dp`, N m/m.
    pub dtorque_dp: f64,
    /// `dS/dtheta`, N/(m rad).
    pub dstiffness_dtheta: f64,
    /// `dS/dp`, N/m^2.
    pub dstiffness_dp: f64,
}

impl StringParams {
    /// `2K/L0`, the scale of force per unit transmission length, N/m.
    fn two_k_over_l0(&self) -> f64 {
        2.0 * self.stiffness_n / self.unloaded_length_m
    }

    /// String length `L` at motor angle `theta` (rad) and transmission length `p` (m), eq. (1), m.
    #[inline]
    pub fn length(&self, theta: f64, p: f64) -> f64 {
        let rt = self.radius_m * theta;
        (p * p + rt * rt).sqrt()
    }

    /// Whether the strings are taut at (`theta` rad, `p` m): `L > L0`.
    #[inline]
    pub fn is_taut(&self, theta: f64, p: f64) -> bool {
        self.length(theta, p) > self.unloaded_length_m
    }

    /// Load force `F_L` (eq. 7), N; zero when slack.
    #[inline]
    pub fn force(&self, theta: f64, p: f64) -> f64 {
        let l = self.length(theta, p);
        if l <= self.unloaded_length_m {
            return 0.0;
        }
        self.two_k_over_l0() * p * (1.0 - self.unloaded_length_m / l)
    }

    /// Load torque `tau_L` on the motor (eq. 6), N m; zero when slack.
    #[inline]
    pub fn torque(&self, theta: f64, p: f64) -> f64 {
        let l = self.length(theta, p);
        if l <= self.unloaded_length_m {
            return 0.0;
        }
        let r = self.radius_m;
        self.two_k_over_l0() * theta * r * r * (1.0 - self.unloaded_length_m / l)
    }

    /// Transmission stiffness `S = dF_L/dp` (eq. 8), N/m; zero when slack.
    #[inline]
    pub fn stiffness(&self, theta: f64, p: f64) -> f64 {
        let l = self.length(theta, p);
        if l <= self.unloaded_length_m {
            return 0.0;
        }
        2.0 * self.stiffness_n * (1.0 / self.unloaded_length_m - 1.0 / l + p * p / (l * l * l))
    }

    /// Everything about the actuator at (`theta` rad, `p` m) in one evaluation.
    pub fn state(&self, theta: f64, p: f64) -> TsaState {
        let l = self.length(theta, p);
        let taut = l > self.unloaded_length_m;
        TsaState {
            length: l,
            helix_angle: (self.radius_m * theta).atan2(p),
            strain: l / self.unloaded_length_m - 1.0,
            taut,
            force: if taut { self.force(theta, p) } else { 0.0 },
            torque: if taut { self.torque(theta, p) } else { 0.0 },
            stiffness: if taut { self.stiffness(theta, p) } else { 0.0 },
        }
    }

    /// Partial derivatives of force, torque and stiffness at (`theta` rad, `p` m).
    pub fn derivatives(&self, theta: f64, p: f64) -> TsaDerivatives {
        let l = self.length(theta, p);
        if l <= self.unloaded_length_m {
            return TsaDerivatives::default();
        }
        let k = self.stiffness_n;
        let l0 = self.unloaded_length_m;
        let r2 = self.radius_m * self.radius_m;
        let l3 = l * l * l;
        let l5 = l3 * l * l;
        let cross = 2.0 * k * r2 * theta * p / l3;
        TsaDerivatives {
            dforce_dtheta: cross,
            dforce_dp: self.stiffness(theta, p),
            dtorque_dtheta: 2.0 * k * r2 / l0 * (1.0 - l0 / l) + 2.0 * k * r2 * r2 * theta * theta / l3,
            dtorque_dp: cross,
            dstiffness_dtheta: 2.0 * k * r2 * theta * (l * l - 3.0 * p * p) / l5,
            dstiffness_dp: 6.0 * k * p * r2 * theta * theta / l5,
        }
    }

    /// Motor angle at which the strings just become taut at transmission length `p` (m), rad.
    ///
    /// Zero when `p >= L0` (taut, or stretched, without any twist).
    pub fn taut_onset_angle(&self, p: f64) -> f64 {
        let l0 = self.unloaded_length_m;
        if p >= l0 {
            0.0
        } else {
            (l0 * l0 - p * p).sqrt() / self.radius_m
        }
    }

    /// Motor angle (rad, `>= 0`) at which the actuator carries `force` (N) at length `p` (m).
    ///
    /// Exact inverse of eq. (7) in `theta` via eq. (5): `L = L0 p / (p - F L0/(2K))`.
    /// `None` when no twist gives that force (force `<= 0`, or `p` too short for it, or the
    /// string is already stretched beyond that force untwisted).
    pub fn angle_for_force(&self, force: f64, p: f64) -> Option<f64> {
        if force.is_nan() || force <= 0.0 || p.is_nan() || p <= 0.0 {
            return None;
        }
        let phi = force / self.two_k_over_l0();
        if phi >= p {
            return None;
        }
        let l = self.unloaded_length_m * p / (p - phi);
        let d = l * l - p * p;
        if d < 0.0 {
            return None;
        }
        Some(d.sqrt() / self.radius_m)
    }

    /// Transmission length `p` (m) at which the actuator carries `force` (N) at motor
    /// angle `theta` (rad): the inverse of eq. (7) in `p`, by safeguarded Newton.
    ///
    /// `F_L` rises strictly with `p` on the taut side (`S > 0`), so the answer is unique.
    /// `None` for a non-positive or non-finite force.
    pub fn length_for_force(&self, force: f64, theta: f64) -> Option<f64> {
        if !force.is_finite() || force <= 0.0 || !theta.is_finite() {
            return None;
        }
        let l0 = self.unloaded_length_m;
        // Bracket: at the taut onset the force is 0; F grows without bound in p.
        let mut lo = {
            let rt = self.radius_m * theta;
            if rt >= l0 { 0.0 } else { (l0 * l0 - rt * rt).sqrt() }
        };
        let mut hi = lo.max(l0) + l0;
        let mut guard = 0;
        while self.force(theta, hi) < force {
            lo = hi;
            hi *= 2.0;
            guard += 1;
            if guard > 200 {
                return None;
            }
        }
        let mut p = 0.5 * (lo + hi);
        for _ in 0..100 {
            let f = self.force(theta, p) - force;
            if f.abs() <= 1e-13 * force {
                break;
            }
            if f > 0.0 {
                hi = p;
            } else {
                lo = p;
            }
            let s = self.stiffness(theta, p);
            let newton = p - f / s;
            p = if s > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if (hi - lo) < 1e-15 * hi.max(1e-12) {
                break;
            }
        }
        Some(p)
    }
}
