//! Exact inversion of the static model: `(theta_jd, S_jd, tau_e) -> (theta_A, theta_B)`.
//!
//! With the joint held at `theta_jd`, each actuator's transmission length `p_i` is fixed
//! (eqs. 9-10). Write `s_i = p_i / L0` and `phi_i = F_Li / (2K)`. Each side's stiffness then
//! depends on its own force only: `S_i L0 / (2K) = g_i(phi_i) = (phi_i + (s_i - phi_i)^3) / s_i`
//! (model notes, item 6). Static balance of eq. (13) fixes the force difference,
//! `phi_A = phi_B + delta` with `delta = -tau_e / (2 K r_j)`, so the stiffness request
//! `S_jd = r_j^2 (2K/L0)(g_A + g_B)` is one cubic in `phi = phi_B` for any `tau_e`. Its
//! smallest root inside the admissible interval is the low-strain, physical branch. The
//! motor angle follows from eq. (5): `L_i = L0 s_i / (s_i - phi_i)`,
//! `theta_i = sqrt(L_i^2 - p_i^2) / r`.

use serde::{Deserialize, Serialize};
use vsj_model::{JointModel, MotorParams, RigParams};

/// A joint setpoint for the inversion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointTarget {
    /// Desired joint angle `theta_jd`, rad.
    pub theta_j: f64,
    /// Desired joint stiffness `S_jd`, N m/rad.
    pub stiffness: f64,
    /// External torque the joint must hold, `tau_e`, N m (eq. 13 sign convention).
    pub tau_e: f64,
}

/// Motor reference angles, rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotorAngles {
    /// Motor A angle, rad.
    pub theta_a: f64,
    /// Motor B angle, rad.
    pub theta_b: f64,
}

/// The feasible joint stiffness range at one joint angle and external torque, N m/rad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StiffnessRange {
    /// Lowest reachable stiffness (the zero-tension floor is an infimum), N m/rad.
    pub min: f64,
    /// Highest reachable stiffness (motor torque or angle limit), N m/rad.
    pub max: f64,
}

impl StiffnessRange {
    /// Whether `s` (N m/rad) lies inside the range (open at the floor).
    pub fn contains(&self, s: f64) -> bool {
        s > self.min && s <= self.max
    }
}

/// Why a setpoint cannot be reached.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InversionError {
    /// A value is not a finite number.
    #[error("the setpoint has a non-finite value")]
    NotFinite,
    /// The joint angle is outside the joint range.
    #[error(
        "joint angle {:.2} deg is outside the joint range +-{:.1} deg",
        theta_j.to_degrees(),
        limit.to_degrees()
    )]
    OutOfRange {
        /// The requested angle, rad.
        theta_j: f64,
        /// The range limit, rad.
        limit: f64,
    },
    /// No taut configuration within the motor limits holds the external torque there.
    #[error(
        "no configuration within the motor limits holds {tau_e:.3} N m at {:.2} deg",
        theta_j.to_degrees()
    )]
    TorqueNotHoldable {
        /// The requested angle, rad.
        theta_j: f64,
        /// The requested external torque, N m.
        tau_e: f64,
    },
    /// The stiffness is outside the feasible range at that angle.
    #[error(
        "stiffness {stiffness:.3} N m/rad is {} at {:.2} deg: feasible range there is {:.3}..{:.3} N m/rad",
        if *stiffness <= range.min { "below the zero-tension floor" } else { "above the motor limit" },
        theta_j.to_degrees(),
        range.min,
        range.max
    )]
    Infeasible {
        /// The requested angle, rad.
        theta_j: f64,
        /// The requested stiffness, N m/rad.
        stiffness: f64,
        /// The feasible range there, N m/rad.
        range: StiffnessRange,
    },
    /// The polynomial method's answer is not admissible in the exact model (a string
    /// slack, or a motor angle outside its range): the fit is too coarse there.
    #[error(
        "the polynomial method's answer at {:.2} deg, {stiffness:.3} N m/rad is not admissible: {reason}",
        theta_j.to_degrees()
    )]
    PolyInadmissible {
        /// The requested angle, rad.
        theta_j: f64,
        /// The requested stiffness, N m/rad.
        stiffness: f64,
        /// Why.
        reason: &'static str,
    },
    /// An iterative solver did not converge (polynomial method only).
    #[error("the polynomial inversion did not converge at {:.2} deg, {stiffness:.3} N m/rad", theta_j.to_degrees())]
    NotConverged {
        /// The requested angle, rad.
        theta_j: f64,
        /// The requested stiffness, N m/rad.
        stiffness: f64,
    },
}

/// Limits the inversion respects beyond the physics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct InversionLimits {
    /// Joint range `|theta_j| <= theta_j_max`, rad.
    pub theta_j_max: f64,
    /// Motor angle range, rad.
    pub theta_min: f64,
    /// Motor angle range, rad.
    pub theta_max: f64,
    /// Motor torque limit for holding the static load torque, N m.
    pub torque_max: f64,
    /// Minimum string force on each side, N (0: the zero-tension floor itself).
    pub min_tension_n: f64,
}

impl InversionLimits {
    /// The limits of a rig, with no tension margin.
    pub fn of(joint: &JointModel, motor: &MotorParams) -> InversionLimits {
        InversionLimits {
            theta_j_max: joint.link.theta_max(),
            theta_min: motor.theta_min_rad,
            theta_max: motor.theta_max_rad,
            torque_max: motor.torque_max_nm,
            min_tension_n: 0.0,
        }
    }
}

/// Which inversion computes the motor references: the exact one ([`ExactInverter`]) or
/// the paper's polynomial method ([`PolyInverter`](crate::PolyInverter)). Named
/// `exact` / `poly` in `config/inverter.toml` (`method`) and on the command line
/// (`vsj invert --method`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Exact: one cubic per request (model notes item 6).
    Exact,
    /// The paper's polynomial fit of 1/sqrt(p^2 + r^2 theta^2).
    Poly,
}

impl Method {
    /// The method's name, as configuration files and the command line spell it.
    pub fn name(self) -> &'static str {
        match self {
            Method::Exact => "exact",
            Method::Poly => "poly",
        }
    }
}

/// The exact inverter of one rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExactInverter {
    /// The joint model.
    pub joint: JointModel,
    /// The limits.
    pub limits: InversionLimits,
}

/// One side of the joint at a fixed transmission length, in the force coordinate `phi`.
#[derive(Debug, Clone, Copy)]
struct Side {
    /// `s = p / L0`.
    s: f64,
    /// Admissible open interval of `phi` for this side.
    lo: f64,
    hi: f64,
}

impl Side {
    /// `g(phi) = S L0 / (2K)`.
    #[inline]
    fn g(&self, phi: f64) -> f64 {
        let d = self.s - phi;
        (phi + d * d * d) / self.s
    }
    #[inline]
    fn dg(&self, phi: f64) -> f64 {
        let d = self.s - phi;
        (1.0 - 3.0 * d * d) / self.s
    }
}

/// The stiffness equation `h(phi) = g_A(phi + delta) + g_B(phi) - G` on its interval.
#[derive(Debug, Clone, Copy)]
struct Cubic {
    a: Side,
    b: Side,
    delta: f64,
    lo: f64,
    hi: f64,
}

impl Cubic {
    #[inline]
    fn h(&self, phi: f64) -> f64 {
        self.a.g(phi + self.delta) + self.b.g(phi)
    }
    #[inline]
    fn dh(&self, phi: f64) -> f64 {
        self.a.dg(phi + self.delta) + self.b.dg(phi)
    }

    /// Points splitting `[lo, hi]` into pieces where `h` is monotone (at most 4).
    fn breakpoints(&self) -> ([f64; 4], usize) {
        // h' is a quadratic: c2 phi^2 + c1 phi + c0 (from the two sides' terms).
        let (sa, sb, dl) = (self.a.s, self.b.s, self.delta);
        // dg_i = (1 - 3 (s_i - x_i)^2) / s_i with x_A = phi + delta, x_B = phi.
        let (ua, ub) = (sa - dl, sb); // (s_i - x_i) = u_i - phi
        let c2 = -3.0 / sa - 3.0 / sb;
        let c1 = 6.0 * ua / sa + 6.0 * ub / sb;
        let c0 = (1.0 - 3.0 * ua * ua) / sa + (1.0 - 3.0 * ub * ub) / sb;
        let mut pts = [self.lo, 0.0, 0.0, 0.0];
        let mut n = 1;
        let disc = c1 * c1 - 4.0 * c2 * c0;
        if disc > 0.0 {
            let q = -0.5 * (c1 + c1.signum() * disc.sqrt());
            let (mut r1, mut r2) = (q / c2, if q != 0.0 { c0 / q } else { f64::NAN });
            if r1 > r2 {
                std::mem::swap(&mut r1, &mut r2);
            }
            for r in [r1, r2] {
                if r.is_finite() && r > self.lo && r < self.hi {
                    pts[n] = r;
                    n += 1;
                }
            }
        }
        pts[n] = self.hi;
        (pts, n + 1)
    }

    /// The range of `h` over the interval.
    fn range(&self) -> (f64, f64) {
        let (pts, n) = self.breakpoints();
        pts[..n]
            .iter()
            .map(|&x| self.h(x))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
    }

    /// The smallest `phi` in `(lo, hi]` with `h(phi) = target`.
    fn smallest_root(&self, target: f64) -> Option<f64> {
        let (pts, n) = self.breakpoints();
        for w in pts[..n].windows(2) {
            let (x0, x1) = (w[0], w[1]);
            let (f0, f1) = (self.h(x0) - target, self.h(x1) - target);
            if f0 == 0.0 && x0 > self.lo {
                return Some(x0);
            }
            if f0.signum() != f1.signum() || f1 == 0.0 {
                return Some(self.solve_monotone(x0, x1, f0, target));
            }
        }
        None
    }

    /// Safeguarded Newton on a monotone bracket `[x0, x1]` with `h(x0) - target = f0`.
    fn solve_monotone(&self, mut x0: f64, mut x1: f64, f0: f64, target: f64) -> f64 {
        let rising = f0 < 0.0;
        let mut x = 0.5 * (x0 + x1);
        for _ in 0..200 {
            let f = self.h(x) - target;
            if f == 0.0 {
                return x;
            }
            if (f < 0.0) == rising {
                x0 = x;
            } else {
                x1 = x;
            }
            let d = self.dh(x);
            let nx = x - f / d;
            let next = if d != 0.0 && nx > x0 && nx < x1 {
                nx
            } else {
                0.5 * (x0 + x1)
            };
            if (next - x).abs() <= 1e-17 || x1 - x0 <= 4.0 * f64::EPSILON * x1.abs() {
                return next;
            }
            x = next;
        }
        x
    }
}

impl ExactInverter {
    /// The inverter of a rig, with no tension margin.
    pub fn new(rig: &RigParams) -> ExactInverter {
        let joint = rig.joint();
        ExactInverter {
            joint,
            limits: InversionLimits::of(&joint, &rig.motor),
        }
    }

    /// `2 K r_j^2 / L0`: converts `g_A + g_B` to joint stiffness, N m/rad.
    fn scale(&self) -> f64 {
        let s = &self.joint.strings;
        let rj = self.joint.link.pulley_radius_m;
        2.0 * s.stiffness_n * rj * rj / s.unloaded_length_m
    }

    /// The admissible `phi` interval of one side at length `p`, from tautness, the minimum
    /// tension, and the motor angle and torque limits.
    fn side(&self, p: f64) -> Side {
        let st = &self.joint.strings;
        let (l0, k2) = (st.unloaded_length_m, 2.0 * st.stiffness_n);
        let s = p / l0;
        let lim = &self.limits;
        // phi at a motor angle theta: lambda = sqrt(s^2 + (r theta / L0)^2), phi = s (1 - 1/lambda).
        let phi_at = |theta: f64| {
            let lam = (s * s + (st.radius_m * theta / l0).powi(2)).sqrt();
            s * (1.0 - 1.0 / lam)
        };
        let mut lo = (lim.min_tension_n / k2).max(s - 1.0).max(0.0);
        if lim.theta_min > 0.0 {
            lo = lo.max(phi_at(lim.theta_min));
        }
        let mut hi = s.min(phi_at(lim.theta_max));
        // The static load torque rises with phi; cap it at the motor limit.
        if self.torque_of(s, hi).0 > lim.torque_max {
            hi = self.phi_at_torque(s, lo, hi, lim.torque_max);
        }
        Side { s, lo, hi }
    }

    /// Static load torque `tau_L` (N m) at `s = p/L0` and force coordinate `phi`, and its
    /// derivative in `phi`: `tau_L = (2K/L0) r^2 theta phi / s` with `theta(phi)` of eq. (5).
    #[inline]
    fn torque_of(&self, s: f64, phi: f64) -> (f64, f64) {
        let st = &self.joint.strings;
        let (l0, r) = (st.unloaded_length_m, st.radius_m);
        let c = 2.0 * st.stiffness_n / l0 * r * r / s;
        let lam = s / (s - phi);
        let root = ((lam - s) * (lam + s)).max(0.0).sqrt();
        let theta = l0 * root / r;
        // dtheta/dphi = (L0/r) lambda lambda' / root, lambda' = s / (s - phi)^2.
        let dlam = s / ((s - phi) * (s - phi));
        let dtheta = if root > 0.0 {
            l0 / r * lam * dlam / root
        } else {
            f64::INFINITY
        };
        (c * theta * phi, c * (dtheta * phi + theta))
    }

    /// The `phi` in `[lo, hi]` where the load torque reaches `tau_max` (safeguarded Newton;
    /// the torque rises strictly with `phi`). Assumes `torque(hi) > tau_max`.
    fn phi_at_torque(&self, s: f64, mut lo: f64, mut hi: f64, tau_max: f64) -> f64 {
        if self.torque_of(s, lo).0 >= tau_max {
            return lo;
        }
        let mut x = 0.5 * (lo + hi);
        for _ in 0..100 {
            let (t, dt) = self.torque_of(s, x);
            let f = t - tau_max;
            if f > 0.0 {
                hi = x;
            } else {
                lo = x;
            }
            let nx = x - f / dt;
            let next = if dt.is_finite() && dt > 0.0 && nx > lo && nx < hi {
                nx
            } else {
                0.5 * (lo + hi)
            };
            if (next - x).abs() <= 1e-16 * x.abs().max(1e-300) || f.abs() <= 1e-14 * tau_max {
                return x; // within 1e-14 relative of the limit
            }
            x = next;
        }
        lo
    }

    /// Motor angle (rad) giving force coordinate `phi` at `s = p/L0`.
    #[inline]
    fn theta_of(&self, s: f64, phi: f64) -> f64 {
        let st = &self.joint.strings;
        let l0 = st.unloaded_length_m;
        let lam = s / (s - phi);
        let p = s * l0;
        let l = lam * l0;
        ((l - p) * (l + p)).max(0.0).sqrt() / st.radius_m
    }

    fn cubic(&self, theta_j: f64, tau_e: f64) -> Option<Cubic> {
        let (pa, pb) = self.joint.lengths(theta_j);
        let (a, b) = (self.side(pa), self.side(pb));
        let st = &self.joint.strings;
        let delta = -tau_e / (2.0 * st.stiffness_n * self.joint.link.pulley_radius_m);
        let lo = b.lo.max(a.lo - delta);
        let hi = b.hi.min(a.hi - delta);
        (lo < hi).then_some(Cubic { a, b, delta, lo, hi })
    }

    fn check_angle(&self, theta_j: f64) -> Result<(), InversionError> {
        let limit = self.limits.theta_j_max;
        if theta_j.abs() > limit * (1.0 + 1e-12) {
            return Err(InversionError::OutOfRange { theta_j, limit });
        }
        Ok(())
    }

    /// The feasible stiffness range (N m/rad) at joint angle `theta_j` (rad) holding
    /// `tau_e` (N m).
    pub fn range(&self, theta_j: f64, tau_e: f64) -> Result<StiffnessRange, InversionError> {
        if !theta_j.is_finite() || !tau_e.is_finite() {
            return Err(InversionError::NotFinite);
        }
        self.check_angle(theta_j)?;
        let c = self
            .cubic(theta_j, tau_e)
            .ok_or(InversionError::TorqueNotHoldable { theta_j, tau_e })?;
        let (lo, hi) = c.range();
        Ok(StiffnessRange {
            min: lo * self.scale(),
            max: hi * self.scale(),
        })
    }

    /// Motor angles (rad) that put the joint at `target` in static equilibrium, on the
    /// low-strain branch; an infeasible target is an error carrying the feasible range.
    pub fn invert(&self, target: &JointTarget) -> Result<MotorAngles, InversionError> {
        let JointTarget {
            theta_j,
            stiffness,
            tau_e,
        } = *target;
        if !theta_j.is_finite() || !stiffness.is_finite() || !tau_e.is_finite() {
            return Err(InversionError::NotFinite);
        }
        self.check_angle(theta_j)?;
        let c = self
            .cubic(theta_j, tau_e)
            .ok_or(InversionError::TorqueNotHoldable { theta_j, tau_e })?;
        let want = stiffness / self.scale();
        let infeasible = || {
            let (lo, hi) = c.range();
            InversionError::Infeasible {
                theta_j,
                stiffness,
                range: StiffnessRange {
                    min: lo * self.scale(),
                    max: hi * self.scale(),
                },
            }
        };
        let phi_b = c.smallest_root(want).ok_or_else(infeasible)?;
        if phi_b <= c.lo {
            return Err(infeasible()); // only the zero-tension limit itself: not taut
        }
        Ok(MotorAngles {
            theta_a: self.theta_of(c.a.s, phi_b + c.delta),
            theta_b: self.theta_of(c.b.s, phi_b),
        })
    }
}
