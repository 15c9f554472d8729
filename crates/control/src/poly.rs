//! The paper's inversion method: fit `1/sqrt(p^2 + r^2 theta^2)` by a 2-D polynomial
//! (least squares by SVD) over the admissible band, and invert the static equations built
//! on that fit.
//!
//! The fit is an approximation: its error against the exact model is measured by
//! [`PolyInverter::invert_checked`] and shown by `vsj invert --method poly`.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::inversion::{ExactInverter, InversionError, JointTarget, MotorAngles};

/// Most polynomial terms supported (total order 7).
pub const MAX_TERMS: usize = 36;
/// Highest supported total order.
pub const MAX_ORDER: usize = 7;

/// A fitted 2-D polynomial `u(p, theta) ~ 1/sqrt(p^2 + r^2 theta^2)` of total order `n`,
/// in variables normalised to `[-1, 1]` over the fitted band.
#[derive(Debug, Clone, PartialEq)]
pub struct InvSqrtPoly {
    /// Total order.
    pub order: usize,
    /// Coefficients of `x^i y^j` for `i + j <= order`, ordered by `i` then `j`.
    coeffs: [f64; MAX_TERMS],
    n_terms: usize,
    /// Band centre and half-width in `p`, m.
    p_mid: f64,
    p_half: f64,
    /// Band centre and half-width in `theta`, rad.
    theta_mid: f64,
    theta_half: f64,
    /// Largest relative fit error `|u_fit / u - 1|` over the fit samples.
    pub max_rel_fit_error: f64,
}

/// Why a polynomial could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// The order is outside `1..=MAX_ORDER`.
    #[error("polynomial order {0} is not supported (1..={MAX_ORDER})")]
    BadOrder(usize),
    /// The admissible band is empty.
    #[error("the admissible band is empty: no taut configuration within the motor limits")]
    EmptyBand,
    /// The least-squares solve failed.
    #[error("least-squares fit failed: {0}")]
    Solve(&'static str),
}

impl InvSqrtPoly {
    fn n_terms_of(order: usize) -> usize {
        (order + 1) * (order + 2) / 2
    }

    #[inline]
    fn normalise(&self, p: f64, theta: f64) -> (f64, f64) {
        (
            (p - self.p_mid) / self.p_half,
            (theta - self.theta_mid) / self.theta_half,
        )
    }

    /// Fill `out[k]` with the monomials `x^i y^j`, `i + j <= order`.
    #[inline]
    fn monomials(order: usize, x: f64, y: f64, out: &mut [f64; MAX_TERMS]) {
        let mut xp = [1.0; MAX_ORDER + 1];
        let mut yp = [1.0; MAX_ORDER + 1];
        for k in 1..=order {
            xp[k] = xp[k - 1] * x;
            yp[k] = yp[k - 1] * y;
        }
        let mut t = 0;
        for (i, xi) in xp.iter().enumerate().take(order + 1) {
            for yj in &yp[..=(order - i)] {
                out[t] = xi * yj;
                t += 1;
            }
        }
    }

    /// Least-squares fit (SVD) of `1/sqrt(p^2 + r^2 theta^2)` over `samples` of `(p, theta)`.
    pub fn fit(order: usize, r: f64, samples: &[(f64, f64)]) -> Result<InvSqrtPoly, FitError> {
        if order == 0 || order > MAX_ORDER {
            return Err(FitError::BadOrder(order));
        }
        if samples.len() < Self::n_terms_of(order) {
            return Err(FitError::EmptyBand);
        }
        let (mut pmin, mut pmax, mut tmin, mut tmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(p, t) in samples {
            pmin = pmin.min(p);
            pmax = pmax.max(p);
            tmin = tmin.min(t);
            tmax = tmax.max(t);
        }
        let mut poly = InvSqrtPoly {
            order,
            coeffs: [0.0; MAX_TERMS],
            n_terms: Self::n_terms_of(order),
            p_mid: 0.5 * (pmin + pmax),
            p_half: (0.5 * (pmax - pmin)).max(1e-12),
            theta_mid: 0.5 * (tmin + tmax),
            theta_half: (0.5 * (tmax - tmin)).max(1e-12),
            max_rel_fit_error: 0.0,
        };
        let nt = poly.n_terms;
        let mut a = DMatrix::<f64>::zeros(samples.len(), nt);
        let mut b = DVector::<f64>::zeros(samples.len());
        let mut row = [0.0; MAX_TERMS];
        for (k, &(p, t)) in samples.iter().enumerate() {
            let (x, y) = poly.normalise(p, t);
            Self::monomials(order, x, y, &mut row);
            for c in 0..nt {
                a[(k, c)] = row[c];
            }
            b[k] = 1.0 / (p * p + r * r * t * t).sqrt();
        }
        let svd = a.svd(true, true);
        let sol = svd.solve(&b, 1e-14).map_err(FitError::Solve)?;
        poly.coeffs[..nt].copy_from_slice(sol.as_slice());
        poly.max_rel_fit_error = samples
            .iter()
            .map(|&(p, t)| (poly.eval(p, t) * (p * p + r * r * t * t).sqrt() - 1.0).abs())
            .fold(0.0, f64::max);
        Ok(poly)
    }

    /// `u(p, theta)` (1/m) at transmission length `p` (m) and motor angle `theta` (rad).
    #[inline]
    pub fn eval(&self, p: f64, theta: f64) -> f64 {
        let (x, y) = self.normalise(p, theta);
        let mut m = [0.0; MAX_TERMS];
        Self::monomials(self.order, x, y, &mut m);
        m[..self.n_terms]
            .iter()
            .zip(&self.coeffs[..self.n_terms])
            .map(|(a, b)| a * b)
            .sum()
    }

    /// `(u, du/dtheta)` at (`p` m, `theta` rad): value 1/m and derivative 1/(m rad).
    #[inline]
    pub fn eval_dtheta(&self, p: f64, theta: f64) -> (f64, f64) {
        let (x, y) = self.normalise(p, theta);
        let order = self.order;
        let mut xp = [1.0; MAX_ORDER + 1];
        let mut yp = [1.0; MAX_ORDER + 1];
        for k in 1..=order {
            xp[k] = xp[k - 1] * x;
            yp[k] = yp[k - 1] * y;
        }
        let (mut u, mut du) = (0.0, 0.0);
        let mut t = 0;
        for (i, xi) in xp.iter().enumerate().take(order + 1) {
            for j in 0..=(order - i) {
                let c = self.coeffs[t];
                u += c * xi * yp[j];
                if j > 0 {
                    du += c * xi * (j as f64) * yp[j - 1];
                }
                t += 1;
            }
        }
        (u, du / self.theta_half)
    }
}

/// The admissible band of `(p, theta)`: every transmission length in the joint range and,
/// at each, the motor angles from the taut onset to the motor angle or torque limit.
/// Returns an `n x n` grid of samples.
pub fn admissible_band(inv: &ExactInverter, n: usize) -> Vec<(f64, f64)> {
    let j = &inv.joint;
    let st = &j.strings;
    let lim = &inv.limits;
    let travel = j.link.pulley_radius_m * lim.theta_j_max;
    let mut out = Vec::with_capacity(n * n);
    for a in 0..n {
        let p = j.link.p0_m - travel + 2.0 * travel * (a as f64) / ((n - 1) as f64);
        let lo = st.taut_onset_angle(p).max(lim.theta_min);
        // Upper: the motor angle limit, or where holding the load torque needs tau_max.
        let mut hi = lim.theta_max;
        if st.torque(hi, p) > lim.torque_max {
            let (mut x0, mut x1) = (lo, hi);
            for _ in 0..80 {
                let m = 0.5 * (x0 + x1);
                if st.torque(m, p) > lim.torque_max {
                    x1 = m;
                } else {
                    x0 = m;
                }
            }
            hi = x0;
        }
        if hi <= lo {
            continue;
        }
        for b in 0..n {
            out.push((p, lo + (hi - lo) * (b as f64) / ((n - 1) as f64)));
        }
    }
    out
}

/// What the polynomial inversion chose, and how wrong the exact model says it is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PolyInversion {
    /// The motor angles chosen, rad.
    pub angles: MotorAngles,
    /// Exact `tau_net + tau_e` at the chosen angles and `theta_jd`: the residual torque
    /// that will move the joint off `theta_jd`, N m.
    pub torque_error: f64,
    /// Exact `S_j - S_jd` at the chosen angles and `theta_jd`, N m/rad.
    pub stiffness_error: f64,
    /// `torque_error / S_j`: the static joint angle error it causes, rad.
    pub angle_error: f64,
}

/// The paper's inverter: static equations built on the fitted polynomial, solved by Newton.
#[derive(Debug, Clone, PartialEq)]
pub struct PolyInverter {
    /// The exact inverter whose model and limits this approximates (used for range checks
    /// and the error report, never for the solution itself).
    pub exact: ExactInverter,
    /// The fitted polynomial.
    pub poly: InvSqrtPoly,
}

impl PolyInverter {
    /// Fit a polynomial of total `order` (the paper uses 3) over the admissible band.
    pub fn new(exact: ExactInverter, order: usize) -> Result<PolyInverter, FitError> {
        let samples = admissible_band(&exact, 41);
        if samples.is_empty() {
            return Err(FitError::EmptyBand);
        }
        let poly = InvSqrtPoly::fit(order, exact.joint.strings.radius_m, &samples)?;
        Ok(PolyInverter { exact, poly })
    }

    /// Approximate `(F_L, S, dF/dtheta, dS/dtheta)` of one side from the polynomial.
    #[inline]
    fn side(&self, theta: f64, p: f64) -> (f64, f64, f64, f64) {
        let st = &self.exact.joint.strings;
        let (k, l0) = (st.stiffness_n, st.unloaded_length_m);
        let (u, du) = self.poly.eval_dtheta(p, theta);
        let f = 2.0 * k * p / l0 * (1.0 - l0 * u);
        let s = 2.0 * k * (1.0 / l0 - u + p * p * u * u * u);
        (f, s, -2.0 * k * p * du, 2.0 * k * (-1.0 + 3.0 * p * p * u * u) * du)
    }

    /// Motor angles (rad) for `target` from the polynomial model. Feasibility is checked
    /// against the exact envelope first, so the errors are the same as the exact method's.
    pub fn invert(&self, target: &JointTarget) -> Result<MotorAngles, InversionError> {
        let ex = &self.exact;
        let range = ex.range(target.theta_j, target.tau_e)?;
        if !range.contains(target.stiffness) {
            return Err(InversionError::Infeasible {
                theta_j: target.theta_j,
                stiffness: target.stiffness,
                range,
            });
        }
        let j = &ex.joint;
        let rj = j.link.pulley_radius_m;
        let (pa, pb) = j.lengths(target.theta_j);
        let st = &j.strings;
        // Start a little above the taut onset on both sides, where the band begins.
        let start = |p: f64| st.taut_onset_angle(p).max(ex.limits.theta_min) * 1.02 + 1.0;
        let (mut ta, mut tb) = (start(pa), start(pb));
        let resid = |ta: f64, tb: f64| {
            let (fa, sa, _, _) = self.side(ta, pa);
            let (fb, sb, _, _) = self.side(tb, pb);
            (rj * (fa - fb) + target.tau_e, rj * rj * (sa + sb) - target.stiffness)
        };
        for _ in 0..100 {
            let (fa, sa, dfa, dsa) = self.side(ta, pa);
            let (fb, sb, dfb, dsb) = self.side(tb, pb);
            let e1 = rj * (fa - fb) + target.tau_e;
            let e2 = rj * rj * (sa + sb) - target.stiffness;
            if e1.abs() < 1e-12 && e2.abs() < 1e-12 * target.stiffness {
                return self.admissible(
                    target,
                    MotorAngles {
                        theta_a: ta,
                        theta_b: tb,
                    },
                );
            }
            // Jacobian of (e1, e2) in (theta_a, theta_b).
            let (j11, j12, j21, j22) = (rj * dfa, -rj * dfb, rj * rj * dsa, rj * rj * dsb);
            let det = j11 * j22 - j12 * j21;
            if det == 0.0 || !det.is_finite() {
                break;
            }
            let da = (j22 * e1 - j12 * e2) / det;
            let db = (j11 * e2 - j21 * e1) / det;
            // Backtrack until the residual norm falls.
            let norm0 = e1.hypot(e2 / rj);
            let mut step = 1.0;
            loop {
                let (na, nb) = (ta - step * da, tb - step * db);
                let (r1, r2) = resid(na, nb);
                if r1.hypot(r2 / rj) < norm0 || step < 1e-6 {
                    ta = na;
                    tb = nb;
                    break;
                }
                step *= 0.5;
            }
        }
        Err(InversionError::NotConverged {
            theta_j: target.theta_j,
            stiffness: target.stiffness,
        })
    }

    /// Reject an answer that the exact model says leaves a string slack or that lies
    /// outside the motor range.
    fn admissible(&self, target: &JointTarget, m: MotorAngles) -> Result<MotorAngles, InversionError> {
        let lim = &self.exact.limits;
        let reject = |reason| InversionError::PolyInadmissible {
            theta_j: target.theta_j,
            stiffness: target.stiffness,
            reason,
        };
        for th in [m.theta_a, m.theta_b] {
            if !(th >= lim.theta_min && th <= lim.theta_max) {
                return Err(reject("a motor angle is outside the motor range"));
            }
        }
        let s = self.exact.joint.state(m.theta_a, m.theta_b, target.theta_j);
        if !(s.a.taut && s.b.taut) {
            return Err(reject("a string is slack in the exact model"));
        }
        Ok(m)
    }

    /// [`PolyInverter::invert`], with the exact model's verdict on the angles it chose.
    pub fn invert_checked(&self, target: &JointTarget) -> Result<PolyInversion, InversionError> {
        let angles = self.invert(target)?;
        let s = self.exact.joint.state(angles.theta_a, angles.theta_b, target.theta_j);
        let torque_error = s.tau_net + target.tau_e;
        Ok(PolyInversion {
            angles,
            torque_error,
            stiffness_error: s.stiffness - target.stiffness,
            angle_error: torque_error / s.stiffness,
        })
    }
}
