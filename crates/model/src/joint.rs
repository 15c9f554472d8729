//! The antagonistic joint: eqs. (9)-(17), with the `r_j^2` correction of eq. (16).

use serde::{Deserialize, Serialize};

use crate::tsa::{StringParams, TsaDerivatives, TsaState};

/// Geometry and inertia of the link and its pulley.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkParams {
    /// Pulley radius `r_j` of the link, m.
    pub pulley_radius_m: f64,
    /// Transmission length `p0` of both actuators at `theta_j = 0`, m.
    pub p0_m: f64,
    /// Link inertia `J_j`, kg m^2.
    pub inertia_kg_m2: f64,
    /// Joint range: `|theta_j| <= theta_max_deg`, degrees (the paper's +-60 deg).
    pub theta_max_deg: f64,
}

impl LinkParams {
    /// The joint range limit, rad.
    pub fn theta_max(&self) -> f64 {
        self.theta_max_deg.to_radians()
    }
}

/// The joint model: two identical actuators `A` and `B` on one link pulley.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointModel {
    /// The strings of each actuator.
    pub strings: StringParams,
    /// The link.
    pub link: LinkParams,
}

/// The static state of the joint at given motor and joint angles.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointState {
    /// Transmission length of actuator A, `p0 - r_j theta_j` (eq. 9), m.
    pub p_a: f64,
    /// Transmission length of actuator B, `p0 + r_j theta_j` (eq. 10), m.
    pub p_b: f64,
    /// Actuator A.
    pub a: TsaState,
    /// Actuator B.
    pub b: TsaState,
    /// Net torque of the strings on the link, `r_j (F_LA - F_LB)` (eq. 13), N m.
    pub tau_net: f64,
    /// Joint stiffness `S_j = r_j^2 (S_A + S_B)` (eq. 16, corrected), N m/rad.
    pub stiffness: f64,
}

impl JointModel {
    /// Transmission lengths `(p_A, p_B)` at joint angle `theta_j` (rad), m.
    #[inline]
    pub fn lengths(&self, theta_j: f64) -> (f64, f64) {
        let d = self.link.pulley_radius_m * theta_j;
        (self.link.p0_m - d, self.link.p0_m + d)
    }

    /// Net string torque on the link `r_j (F_LA - F_LB)`, N m, at motor angles
    /// `theta_a`, `theta_b` and joint angle `theta_j` (all rad).
    #[inline]
    pub fn tau_net(&self, theta_a: f64, theta_b: f64, theta_j: f64) -> f64 {
        let (pa, pb) = self.lengths(theta_j);
        self.link.pulley_radius_m * (self.strings.force(theta_a, pa) - self.strings.force(theta_b, pb))
    }

    /// Joint stiffness `S_j = r_j^2 (S_A + S_B)`, N m/rad (eq. 16 with the `r_j^2` factor).
    ///
    /// This is also the paper's position-based stiffness measurement: it needs only the
    /// motor and joint angles (rad).
    #[inline]
    pub fn stiffness(&self, theta_a: f64, theta_b: f64, theta_j: f64) -> f64 {
        let (pa, pb) = self.lengths(theta_j);
        let rj = self.link.pulley_radius_m;
        rj * rj * (self.strings.stiffness(theta_a, pa) + self.strings.stiffness(theta_b, pb))
    }

    /// Everything about the joint at motor angles `theta_a`, `theta_b` and joint angle
    /// `theta_j` (rad).
    pub fn state(&self, theta_a: f64, theta_b: f64, theta_j: f64) -> JointState {
        let (p_a, p_b) = self.lengths(theta_j);
        let a = self.strings.state(theta_a, p_a);
        let b = self.strings.state(theta_b, p_b);
        let rj = self.link.pulley_radius_m;
        JointState {
            p_a,
            p_b,
            a,
            b,
            tau_net: rj * (a.force - b.force),
            stiffness: rj * rj * (a.stiffness + b.stiffness),
        }
    }

    /// Derivatives of each actuator at the given angles (rad): `(A, B)`.
    pub fn derivatives(&self, theta_a: f64, theta_b: f64, theta_j: f64) -> (TsaDerivatives, TsaDerivatives) {
        let (pa, pb) = self.lengths(theta_j);
        (
            self.strings.derivatives(theta_a, pa),
            self.strings.derivatives(theta_b, pb),
        )
    }

    /// The zero-tension floor of the joint stiffness at `theta_j` (rad), N m/rad:
    /// `(2 K r_j^2 / L0)(s_A^2 + s_B^2)` with `s = p/L0` (model notes, item 5).
    ///
    /// For a rig in the pre-twisted regime (`p0/L0 < 1/sqrt(3)`), no taut configuration
    /// is softer than this.
    pub fn stiffness_floor(&self, theta_j: f64) -> f64 {
        let (pa, pb) = self.lengths(theta_j);
        let l0 = self.strings.unloaded_length_m;
        let (sa, sb) = (pa / l0, pb / l0);
        let rj = self.link.pulley_radius_m;
        2.0 * self.strings.stiffness_n * rj * rj / l0 * (sa * sa + sb * sb)
    }

    /// The joint angle (rad) where the net string torque balances `tau_e` (N m) with the
    /// motors held at `theta_a`, `theta_b` (rad), searched within `[-limit, limit]` (rad).
    ///
    /// `tau_net` falls with `theta_j` wherever a side is taut, so the root is unique when it
    /// exists. `None` when there is no equilibrium inside the range (both sides slack over
    /// the whole range, or the torque exceeds what the strings can hold there).
    pub fn equilibrium_angle(&self, theta_a: f64, theta_b: f64, tau_e: f64, limit: f64) -> Option<f64> {
        let g = |tj: f64| self.tau_net(theta_a, theta_b, tj) + tau_e;
        let (mut lo, mut hi) = (-limit, limit);
        let (glo, ghi) = (g(lo), g(hi));
        if !(glo >= 0.0 && ghi <= 0.0) || (glo == 0.0 && ghi == 0.0) {
            return None;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if g(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo < 1e-14 {
                break;
            }
        }
        Some(0.5 * (lo + hi))
    }
}
