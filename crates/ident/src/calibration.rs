//! The fit behind `vsj calibrate`: the rig model's parameters from release tests at
//! several stiffnesses, each parameter with a 95 % confidence interval, or reported as
//! not determined by the data.
//!
//! Model-free inputs only: what each release test identified (`k_j`, `b_j` with their
//! standard errors, paper eq. 19 and 21) and, for the same samples, what the rig file's
//! model predicts (stiffness and string forces at the measured motor and joint angles,
//! with the rig file's string stiffness `K`). The model's stiffness and forces are
//! proportional to `K` at given angles, so
//! - **`K`**: the scale `s = k_j / S_model` over the tests (weighted by their standard
//!   errors, the interval widened by the scatter when it exceeds them): `K' = s K`;
//! - **damping** `b_j = b0 + c (F_A + F_B)`: a weighted straight line through the tests'
//!   `b_j` against the tension the calibrated model gives (`s` times the model's);
//! - **force sensors**: per side, a straight line through the measured force against the
//!   calibrated model's force, sample by sample over all tests: `F_measured = g F + o`,
//!   gain `g` and offset `o` (N).
//!
//! A parameter whose interval is too wide to say anything (below the thresholds of
//! [`Thresholds`]), or whose tests do not span enough tension, is not determined: the
//! caller keeps its nominal value.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// One release test, as the calibration sees it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationTest {
    /// Commanded stiffness, N m/rad.
    pub commanded: f64,
    /// Identified stiffness, N m/rad.
    pub k_j: f64,
    /// Its standard error, N m/rad.
    pub k_j_std: f64,
    /// Identified damping, N m s/rad.
    pub b_j: f64,
    /// Its standard error, N m s/rad.
    pub b_j_std: f64,
    /// The rig file's model stiffness at the test's angles (mean over its samples),
    /// N m/rad.
    pub model_stiffness: f64,
    /// The rig file's model tension `F_A + F_B` at the test's angles (mean), N.
    pub model_tension: f64,
    /// Per sample: measured and model (rig file) force of string A, N.
    pub force_a: Vec<(f64, f64)>,
    /// The same for string B, N.
    pub force_b: Vec<(f64, f64)>,
}

/// A fitted parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fitted {
    /// The rig file's value.
    pub nominal: f64,
    /// The fitted value (the nominal one when not determined).
    pub value: f64,
    /// Half-width of the 95 % confidence interval (infinite when not determined).
    pub ci95: f64,
    /// Whether the data determine it.
    pub determined: bool,
}

impl Fitted {
    fn undetermined(nominal: f64) -> Fitted {
        Fitted {
            nominal,
            value: nominal,
            ci95: f64::INFINITY,
            determined: false,
        }
    }

    fn decide(nominal: f64, value: f64, ci95: f64, ok: bool) -> Fitted {
        if ok && value.is_finite() && ci95.is_finite() {
            Fitted {
                nominal,
                value,
                ci95,
                determined: true,
            }
        } else {
            Fitted {
                ci95: if ci95.is_finite() { ci95 } else { f64::INFINITY },
                ..Fitted::undetermined(nominal)
            }
        }
    }

    /// Whether the fitted value differs from the nominal one by more than its interval.
    #[must_use]
    pub fn differs(&self) -> bool {
        self.determined && (self.value - self.nominal).abs() > self.ci95
    }
}

/// When a parameter counts as determined.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// `K`: the interval within this fraction of the value.
    pub k_rel: f64,
    /// Damping: tensions spanning at least this fraction of their mean for `c`.
    pub tension_span_rel: f64,
    /// Force gain: interval within this (absolute, the gain is near 1).
    pub gain: f64,
    /// Force offset: interval within this, N.
    pub offset_n: f64,
}

impl Default for Thresholds {
    fn default() -> Thresholds {
        Thresholds {
            k_rel: 0.02,
            tension_span_rel: 0.2,
            gain: 0.05,
            offset_n: 0.5,
        }
    }
}

/// The rig file's values the fit starts from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nominal {
    /// String stiffness `K`, N.
    pub string_stiffness_n: f64,
    /// Damping `b0`, N m s/rad.
    pub b0_nms: f64,
    /// Damping per newton of tension, N m s/(rad N).
    pub per_newton_nms: f64,
}

/// What the fit found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrationFit {
    /// String stiffness `K`, N.
    pub string_stiffness_n: Fitted,
    /// Damping `b0`, N m s/rad.
    pub b0_nms: Fitted,
    /// Damping per newton of tension, N m s/(rad N).
    pub per_newton_nms: Fitted,
    /// Force sensor A's gain: it reads `g F + o`.
    pub force_a_gain: Fitted,
    /// Force sensor A's offset `o`, N.
    pub force_a_offset_n: Fitted,
    /// Force sensor B's gain.
    pub force_b_gain: Fitted,
    /// Force sensor B's offset, N.
    pub force_b_offset_n: Fitted,
    /// Reduced chi-square of the stiffness scale over the tests (1: scatter as their
    /// standard errors say).
    pub k_chi2_reduced: f64,
}

/// Student's t quantile for a two-sided 95 % interval with `dof` degrees of freedom.
#[must_use]
pub fn t95(dof: usize) -> f64 {
    const T: [f64; 10] = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228];
    match dof {
        0 => f64::INFINITY,
        d if d <= T.len() => T[d - 1],
        d if d <= 30 => 2.042 + (2.228 - 2.042) * (30 - d) as f64 / 20.0,
        _ => 1.96,
    }
}

/// Weighted least squares `y = X beta` with per-row standard deviations `sd` (or equal
/// weights when `None`); returns `beta`, its covariance scaled by the reduced chi-square
/// when that exceeds 1 (or by the residual variance without weights), and that
/// chi-square. `None` when the design is singular.
fn wls(x: &DMatrix<f64>, y: &DVector<f64>, sd: Option<&[f64]>) -> Option<(DVector<f64>, DMatrix<f64>, f64)> {
    let (n, p) = x.shape();
    if n <= p {
        return None;
    }
    let w: Vec<f64> = match sd {
        Some(sd) => sd
            .iter()
            .map(|s| if *s > 0.0 && s.is_finite() { 1.0 / s } else { 0.0 })
            .collect(),
        None => vec![1.0; n],
    };
    let xw = DMatrix::from_fn(n, p, |i, j| x[(i, j)] * w[i]);
    let yw = DVector::from_fn(n, |i, _| y[i] * w[i]);
    let xtx = xw.transpose() * &xw;
    let inv = xtx.try_inverse()?;
    let beta = &inv * (xw.transpose() * &yw);
    let r = &yw - &xw * &beta;
    let chi2 = r.dot(&r) / (n - p) as f64;
    let scale = match sd {
        Some(_) => chi2.max(1.0),
        None => chi2,
    };
    Some((beta, inv * scale, chi2))
}

/// Fits the parameters (module docs) from `tests`.
#[must_use]
pub fn fit(tests: &[CalibrationTest], nominal: &Nominal, th: &Thresholds) -> CalibrationFit {
    let good: Vec<&CalibrationTest> = tests
        .iter()
        .filter(|t| t.k_j.is_finite() && t.k_j_std > 0.0 && t.model_stiffness > 0.0 && t.model_stiffness.is_finite())
        .collect();

    // K: the weighted mean of k_j / S_model.
    let ratio: Vec<f64> = good.iter().map(|t| t.k_j / t.model_stiffness).collect();
    let ratio_sd: Vec<f64> = good.iter().map(|t| t.k_j_std / t.model_stiffness).collect();
    let ones = DMatrix::from_element(ratio.len(), 1, 1.0);
    let (scale, k, k_chi2) = match wls(&ones, &DVector::from_vec(ratio.clone()), Some(&ratio_sd)) {
        Some((beta, cov, chi2)) if ratio.len() >= 2 => {
            let s = beta[0];
            let ci = t95(ratio.len() - 1) * cov[(0, 0)].sqrt();
            let kf = Fitted::decide(
                nominal.string_stiffness_n,
                s * nominal.string_stiffness_n,
                ci * nominal.string_stiffness_n,
                ci < th.k_rel * s,
            );
            (if kf.determined { s } else { 1.0 }, kf, chi2)
        }
        _ => (1.0, Fitted::undetermined(nominal.string_stiffness_n), f64::NAN),
    };
    // The force fit divides by the calibrated model: K's interval is part of the gain's.
    let scale_rel_ci = if k.determined { k.ci95 / k.value } else { 0.0 };

    // Damping against the calibrated tension.
    let damp: Vec<&&CalibrationTest> = good.iter().filter(|t| t.b_j.is_finite() && t.b_j_std > 0.0).collect();
    let tension: Vec<f64> = damp.iter().map(|t| scale * t.model_tension).collect();
    let (b0, c) = {
        let mean_t = tension.iter().sum::<f64>() / tension.len().max(1) as f64;
        let span = tension.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - tension.iter().copied().fold(f64::INFINITY, f64::min);
        let x = DMatrix::from_fn(damp.len(), 2, |i, j| if j == 0 { 1.0 } else { tension[i] });
        let y = DVector::from_fn(damp.len(), |i, _| damp[i].b_j);
        let sd: Vec<f64> = damp.iter().map(|t| t.b_j_std).collect();
        match wls(&x, &y, Some(&sd)) {
            Some((beta, cov, _)) if damp.len() >= 3 && span >= th.tension_span_rel * mean_t => {
                let t = t95(damp.len() - 2);
                let (ci0, ci1) = (t * cov[(0, 0)].sqrt(), t * cov[(1, 1)].sqrt());
                // Determined when the interval is smaller than the value itself.
                (
                    Fitted::decide(nominal.b0_nms, beta[0], ci0, ci0 < beta[0].abs()),
                    Fitted::decide(nominal.per_newton_nms, beta[1], ci1, ci1 < beta[1].abs()),
                )
            }
            _ => (
                Fitted::undetermined(nominal.b0_nms),
                Fitted::undetermined(nominal.per_newton_nms),
            ),
        }
    };

    // Force sensors: measured = g * (scale * model) + o, over every sample.
    let side = |pick: fn(&CalibrationTest) -> &[(f64, f64)]| -> (Fitted, Fitted) {
        let pts: Vec<(f64, f64)> = good
            .iter()
            .flat_map(|t| pick(t).iter().copied())
            .filter(|(m, f)| m.is_finite() && f.is_finite())
            .map(|(m, f)| (m, scale * f))
            .collect();
        let x = DMatrix::from_fn(pts.len(), 2, |i, j| if j == 0 { 1.0 } else { pts[i].1 });
        let y = DVector::from_fn(pts.len(), |i, _| pts[i].0);
        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
        let mean = pts.iter().map(|p| p.1).sum::<f64>() / pts.len().max(1) as f64;
        match wls(&x, &y, None) {
            Some((beta, cov, _)) if good.len() >= 3 && hi - lo >= th.tension_span_rel * mean => {
                // Samples of one test are not independent (a slow oscillation): count
                // the tests, not the samples, for the interval.
                let eff = (pts.len() as f64 / good.len() as f64).max(1.0);
                let t = t95(good.len() - 2);
                let (ci0, ci1) = (t * (cov[(0, 0)] * eff).sqrt(), t * (cov[(1, 1)] * eff).sqrt());
                let ci1 = ci1.hypot(beta[1] * scale_rel_ci);
                (
                    Fitted::decide(1.0, beta[1], ci1, ci1 < th.gain),
                    Fitted::decide(0.0, beta[0], ci0, ci0 < th.offset_n),
                )
            }
            _ => (Fitted::undetermined(1.0), Fitted::undetermined(0.0)),
        }
    };
    let (force_a_gain, force_a_offset_n) = side(|t| &t.force_a);
    let (force_b_gain, force_b_offset_n) = side(|t| &t.force_b);
    CalibrationFit {
        string_stiffness_n: k,
        b0_nms: b0,
        per_newton_nms: c,
        force_a_gain,
        force_a_offset_n,
        force_b_gain,
        force_b_offset_n,
        k_chi2_reduced: k_chi2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tests of a plant with `K` times `ks`, damping `b0 + c T` and sensor A reading
    /// `ga F + oa`, against a rig file with `K`, `b0n`, `cn`.
    fn tests(ks: f64, b0: f64, c: f64, ga: f64, oa: f64) -> Vec<CalibrationTest> {
        [(5.0, 60.0), (7.0, 90.0), (10.0, 130.0), (13.0, 170.0)]
            .iter()
            .enumerate()
            .map(|(i, &(k_model, t_model))| {
                let wobble = [1.0005, 0.9996, 1.0003, 0.9998][i];
                let forces = |g: f64, o: f64| -> Vec<(f64, f64)> {
                    (0..50)
                        .map(|j| {
                            let f = t_model / 2.0 + (j as f64 - 25.0) * 0.1;
                            (g * ks * f + o, f)
                        })
                        .collect()
                };
                CalibrationTest {
                    commanded: k_model,
                    k_j: ks * k_model * wobble,
                    k_j_std: 0.002 * k_model,
                    b_j: (b0 + c * ks * t_model) * [1.01, 0.99, 1.0, 1.005][i],
                    b_j_std: 0.01 * (b0 + c * ks * t_model),
                    model_stiffness: k_model,
                    model_tension: t_model,
                    force_a: forces(ga, oa),
                    force_b: forces(1.0, 0.0),
                }
            })
            .collect()
    }

    const NOMINAL: Nominal = Nominal {
        string_stiffness_n: 3000.0,
        b0_nms: 0.009,
        per_newton_nms: 3e-4,
    };

    #[test]
    fn recovers_a_plant_that_differs_from_the_rig_file() {
        let f = fit(&tests(1.1, 0.012, 3e-4, 1.0, 0.3), &NOMINAL, &Thresholds::default());
        let k = f.string_stiffness_n;
        assert!(k.determined && (k.value / 3300.0 - 1.0).abs() < 0.002, "{k:?}");
        assert!(k.differs());
        assert!(
            f.b0_nms.determined && (f.b0_nms.value / 0.012 - 1.0).abs() < 0.25,
            "{:?}",
            f.b0_nms
        );
        assert!(f.per_newton_nms.determined, "{:?}", f.per_newton_nms);
        let (g, o) = (f.force_a_gain, f.force_a_offset_n);
        // The gain carries K's scatter over the tests (0.05 % here).
        assert!(g.determined && (g.value - 1.0).abs() < g.ci95, "{g:?}");
        assert!(o.determined && (o.value - 0.3).abs() < 1e-3, "{o:?}");
        assert!(f.force_b_offset_n.determined && f.force_b_offset_n.value.abs() < 1e-3);
    }

    #[test]
    fn a_plant_equal_to_the_rig_file_changes_nothing_beyond_its_interval() {
        let f = fit(&tests(1.0, 0.009, 3e-4, 1.0, 0.0), &NOMINAL, &Thresholds::default());
        for p in [
            f.string_stiffness_n,
            f.b0_nms,
            f.per_newton_nms,
            f.force_a_gain,
            f.force_a_offset_n,
        ] {
            assert!(!p.differs(), "{p:?}");
        }
    }

    #[test]
    fn one_test_determines_nothing() {
        let f = fit(
            &tests(1.1, 0.012, 3e-4, 1.0, 0.3)[..1],
            &NOMINAL,
            &Thresholds::default(),
        );
        assert!(!f.string_stiffness_n.determined);
        assert_eq!(f.string_stiffness_n.value, 3000.0);
        assert!(!f.b0_nms.determined && !f.force_a_gain.determined);
    }

    #[test]
    fn t_quantiles() {
        assert!((t95(3) - 3.182).abs() < 1e-9);
        assert_eq!(t95(1000), 1.96);
        assert!(t95(0).is_infinite());
    }
}
