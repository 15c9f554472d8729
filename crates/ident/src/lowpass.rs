//! Second-order low-pass models `g w_n^2 / (s^2 + 2 delta w_n s + w_n^2) e^(-s tau)`:
//! evaluation, the -3 dB cut-off, eq. (18) for given `J`, `k`, `b`, and the fit to a
//! measured frequency response.
//!
//! The fit minimises, over the valid bands, the complex logarithm of the ratio of measured
//! to model response: `ln|H| - ln|H_model|` (nepers) and the unwrapped phase difference
//! (rad), with equal weight, by Levenberg-Marquardt on `(ln w_n, ln delta[, ln g][, tau])`
//! from the best point of a coarse grid. Log-spaced bands make every decade count the
//! same.

use std::f64::consts::TAU;

use nalgebra::{DMatrix, DVector};
use rustfft::num_complex::Complex64;
use serde::Serialize;

use crate::IdentError;
use crate::freq::FrequencyResponse;
use crate::release::JointParams;

/// `gain w_n^2 / (s^2 + 2 delta w_n s + w_n^2) e^(-s delay_s)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SecondOrder {
    /// Natural frequency `w_n`, rad/s.
    pub omega_n: f64,
    /// Damping ratio `delta`.
    pub delta: f64,
    /// Static gain `g`.
    pub gain: f64,
    /// Pure delay `tau`, s.
    pub delay_s: f64,
}

impl SecondOrder {
    /// Eq. (18) for the joint parameters `p`: `K w_n^2/(s^2 + 2 delta w_n s + w_n^2)` with
    /// `K = 1/k` (`theta_j / tau_e`, rad/(N m)).
    #[must_use]
    pub fn eq18(p: &JointParams) -> SecondOrder {
        SecondOrder {
            omega_n: p.omega_n,
            delta: p.delta,
            gain: p.gain,
            delay_s: 0.0,
        }
    }

    /// Eq. (18) normalised to unit static gain (`K k = 1`): the response of the joint angle
    /// to a moving equilibrium, `theta_j / theta_jd` when the motors realise the static
    /// inversion of `theta_jd` exactly.
    #[must_use]
    pub fn eq18_normalised(p: &JointParams) -> SecondOrder {
        SecondOrder {
            gain: 1.0,
            ..SecondOrder::eq18(p)
        }
    }

    /// The response at `f_hz`.
    #[must_use]
    pub fn response(&self, f_hz: f64) -> Complex64 {
        let s = Complex64::new(0.0, TAU * f_hz);
        let w2 = self.omega_n * self.omega_n;
        let den = s * s + s * (2.0 * self.delta * self.omega_n) + w2;
        Complex64::new(self.gain * w2, 0.0) / den * (-s * self.delay_s).exp()
    }

    /// `20 log10 |H(f)|`, dB.
    #[must_use]
    pub fn magnitude_db(&self, f_hz: f64) -> f64 {
        20.0 * self.response(f_hz).norm().log10()
    }

    /// The continuous phase at `f_hz`, degrees: `-atan2(2 delta x, 1 - x^2) - w tau` with
    /// `x = w / w_n` (0 at DC, -180 deg far above `w_n` before the delay; a negative gain
    /// adds -180 deg).
    #[must_use]
    pub fn phase_deg(&self, f_hz: f64) -> f64 {
        let w = TAU * f_hz;
        let x = w / self.omega_n;
        let lag = (2.0 * self.delta * x).atan2(1.0 - x * x);
        let sign = if self.gain < 0.0 { -std::f64::consts::PI } else { 0.0 };
        (sign - lag - w * self.delay_s).to_degrees()
    }

    /// Natural frequency in Hz.
    #[must_use]
    pub fn natural_hz(&self) -> f64 {
        self.omega_n / TAU
    }

    /// The -3 dB cut-off (half power relative to the static gain), Hz:
    /// `w_c = w_n sqrt(1 - 2 delta^2 + sqrt((1 - 2 delta^2)^2 + 1))`.
    #[must_use]
    pub fn cutoff_hz(&self) -> f64 {
        let a = 1.0 - 2.0 * self.delta * self.delta;
        self.omega_n * (a + (a * a + 1.0).sqrt()).sqrt() / TAU
    }
}

/// What [`fit_lowpass`] fits.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LowpassOptions {
    /// Fit the static gain (else it is 1).
    pub fit_gain: bool,
    /// Fit a pure delay (else there is none).
    pub fit_delay: bool,
}

impl Default for LowpassOptions {
    fn default() -> Self {
        LowpassOptions {
            fit_gain: true,
            fit_delay: true,
        }
    }
}

/// A fitted low-pass with its quality over the valid bands.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LowpassFit {
    /// The model.
    pub model: SecondOrder,
    /// Bands fitted.
    pub bands: usize,
    /// RMS magnitude misfit, dB.
    pub rms_db: f64,
    /// RMS phase misfit, degrees.
    pub rms_phase_deg: f64,
    /// Largest magnitude misfit, dB.
    pub max_db: f64,
}

fn model_of(x: &[f64], opts: &LowpassOptions) -> SecondOrder {
    let mut i = 2;
    let gain = if opts.fit_gain {
        i += 1;
        x[i - 1].exp()
    } else {
        1.0
    };
    let delay_s = if opts.fit_delay { x[i] } else { 0.0 };
    SecondOrder {
        omega_n: x[0].exp(),
        delta: x[1].exp(),
        gain,
        delay_s,
    }
}

/// Residuals `[ln|H|/|H_m| (Np), phase - phase_m (rad)]` for each band.
fn residuals(f: &[f64], ln_mag: &[f64], phase: &[f64], m: &SecondOrder) -> DVector<f64> {
    let mut r = DVector::zeros(2 * f.len());
    for (i, &fi) in f.iter().enumerate() {
        r[2 * i] = ln_mag[i] - m.response(fi).norm().ln();
        r[2 * i + 1] = phase[i] - m.phase_deg(fi).to_radians();
    }
    r
}

/// Fit a second-order low-pass to the valid bands of `fr`.
pub fn fit_lowpass(fr: &FrequencyResponse, opts: &LowpassOptions) -> Result<LowpassFit, IdentError> {
    let unwrapped = fr.phase_deg_unwrapped();
    let mut f = Vec::new();
    let mut ln_mag = Vec::new();
    let mut phase = Vec::new();
    for (p, ph) in fr.points.iter().zip(&unwrapped) {
        if p.valid {
            f.push(p.freq_hz);
            ln_mag.push(p.h().norm().ln());
            phase.push(ph.to_radians());
        }
    }
    let nparams = 2 + usize::from(opts.fit_gain) + usize::from(opts.fit_delay);
    if f.len() < nparams + 2 {
        return Err(IdentError::TooFewSamples {
            got: f.len(),
            need: nparams + 2,
        });
    }
    // The first valid band's phase is taken in (-180, 180]: a measured unwrapped phase that
    // starts a turn away would mislead the fit.
    let turn = (phase[0] / TAU).round() * TAU;
    for p in &mut phase {
        *p -= turn;
    }
    let (f_lo, f_hi) = (f[0], f[f.len() - 1]);
    let g0 = if opts.fit_gain { ln_mag[0] } else { 0.0 };
    // Coarse grid over w_n and delta (gain from the lowest band, no delay).
    let mut best = (f64::INFINITY, vec![0.0; nparams]);
    for i in 0..60 {
        let fn_hz = 0.3 * f_lo * (10.0 * f_hi / (0.3 * f_lo)).powf(f64::from(i) / 59.0);
        for j in 0..15 {
            let delta = 0.03 * (3.0f64 / 0.03).powf(f64::from(j) / 14.0);
            let mut x = vec![(TAU * fn_hz).ln(), delta.ln()];
            if opts.fit_gain {
                x.push(g0);
            }
            if opts.fit_delay {
                x.push(0.0);
            }
            let ssr = residuals(&f, &ln_mag, &phase, &model_of(&x, opts)).norm_squared();
            if ssr < best.0 {
                best = (ssr, x);
            }
        }
    }
    let mut x = DVector::from_vec(best.1);
    let mut r = residuals(&f, &ln_mag, &phase, &model_of(x.as_slice(), opts));
    let mut ssr = r.norm_squared();
    let mut lambda = 1e-3;
    for _ in 0..200 {
        // Jacobian of the residuals by central differences.
        let mut jac = DMatrix::zeros(r.len(), nparams);
        for k in 0..nparams {
            let h = if opts.fit_delay && k == nparams - 1 { 1e-7 } else { 1e-6 };
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += h;
            xm[k] -= h;
            let rp = residuals(&f, &ln_mag, &phase, &model_of(xp.as_slice(), opts));
            let rm = residuals(&f, &ln_mag, &phase, &model_of(xm.as_slice(), opts));
            jac.set_column(k, &((rp - rm) / (2.0 * h)));
        }
        let jtj = jac.transpose() * &jac;
        // d(residual)/dx = -d(model)/dx, so the Gauss-Newton step is -(J^T J)^-1 J^T r.
        let jtr = jac.transpose() * &r;
        let mut improved = false;
        for _ in 0..30 {
            let mut a = jtj.clone();
            for k in 0..nparams {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-12);
            }
            let Some(step) = a.lu().solve(&(-&jtr)) else {
                lambda *= 10.0;
                continue;
            };
            let cand = &x + &step;
            let rc = residuals(&f, &ln_mag, &phase, &model_of(cand.as_slice(), opts));
            let sc = rc.norm_squared();
            if sc.is_finite() && sc < ssr {
                let done = ssr - sc <= 1e-12 * ssr.max(1e-300) || step.norm() < 1e-12;
                x = cand;
                r = rc;
                ssr = sc;
                lambda = (lambda / 3.0).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let model = model_of(x.as_slice(), opts);
    if !(model.omega_n.is_finite() && model.delta.is_finite() && model.gain.is_finite()) {
        return Err(IdentError::NoConvergence(
            "the low-pass parameters are not finite".into(),
        ));
    }
    let nb = f.len();
    let db: Vec<f64> = (0..nb).map(|i| r[2 * i] * 20.0 / std::f64::consts::LN_10).collect();
    let deg: Vec<f64> = (0..nb).map(|i| r[2 * i + 1].to_degrees()).collect();
    Ok(LowpassFit {
        model,
        bands: nb,
        rms_db: (db.iter().map(|v| v * v).sum::<f64>() / nb as f64).sqrt(),
        rms_phase_deg: (deg.iter().map(|v| v * v).sum::<f64>() / nb as f64).sqrt(),
        max_db: db.iter().fold(0.0f64, |a, v| a.max(v.abs())),
    })
}

/// The first frequency where the measured magnitude falls 3 dB below `reference_db`,
/// interpolated (log frequency) between the valid bands around it; `None` if it stays
/// above within the valid bands.
#[must_use]
pub fn measured_cutoff_hz(fr: &FrequencyResponse, reference_db: f64) -> Option<f64> {
    let pts: Vec<(f64, f64)> = fr
        .valid()
        .map(|p| (p.freq_hz, p.magnitude_db() - reference_db))
        .collect();
    for w in pts.windows(2) {
        let ((f0, m0), (f1, m1)) = (w[0], w[1]);
        if m0 >= -3.0 && m1 < -3.0 {
            let u = (m0 + 3.0) / (m0 - m1);
            return Some((f0.ln() + u * (f1.ln() - f0.ln())).exp());
        }
    }
    match pts.first() {
        Some(&(f0, m0)) if m0 < -3.0 => Some(f0),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::freq::FrPoint;
    use crate::testutil::Noise;

    /// A synthetic response of `sys` on log-spaced bands, with relative noise.
    fn synthetic(sys: &SecondOrder, lo: f64, hi: f64, noise: f64) -> FrequencyResponse {
        let mut rng = Noise::new(17);
        let n = 80;
        let points = (0..n)
            .map(|i| {
                let f = lo * (hi / lo).powf(f64::from(i) / f64::from(n - 1));
                let e = Complex64::new(1.0 + rng.gauss(noise), rng.gauss(noise));
                let h = sys.response(f) * e;
                FrPoint {
                    freq_hz: f,
                    re: h.re,
                    im: h.im,
                    coherence: 1.0,
                    relative_error: 0.0,
                    input_amplitude: 1.0,
                    output_amplitude: h.norm(),
                    bins: 1,
                    valid: true,
                }
            })
            .collect();
        FrequencyResponse {
            points,
            record_s: 20.0,
            resolution_hz: 0.05,
        }
    }

    #[test]
    fn cutoff_of_a_butterworth_is_its_natural_frequency() {
        let s = SecondOrder {
            omega_n: TAU * 90.0,
            delta: std::f64::consts::FRAC_1_SQRT_2,
            gain: 1.0,
            delay_s: 0.0,
        };
        assert!((s.cutoff_hz() - 90.0).abs() < 1e-9);
        assert!((s.magnitude_db(90.0) + 10.0 * 2f64.log10()).abs() < 1e-9);
        // And for any damping: |H(f_c)| is -3.01 dB.
        for delta in [0.1, 0.3, 0.6, 1.0, 2.0] {
            let s = SecondOrder { delta, ..s };
            assert!((s.magnitude_db(s.cutoff_hz()) + 3.0103).abs() < 1e-3, "delta {delta}");
        }
    }

    #[test]
    fn phase_is_continuous_and_includes_the_delay() {
        let s = SecondOrder {
            omega_n: TAU * 10.0,
            delta: 0.2,
            gain: 1.0,
            delay_s: 1e-3,
        };
        assert!((s.phase_deg(10.0) - (-90.0 - 3.6)).abs() < 1e-9);
        for f in [1.0, 10.0, 30.0, 100.0] {
            let a = s.response(f).arg().to_degrees();
            let d = s.phase_deg(f) - a;
            assert!((d / 360.0 - (d / 360.0).round()).abs() < 1e-9, "{f} Hz");
        }
    }

    #[test]
    fn eq18_is_the_joint_model() {
        let p = JointParams::from_physical(2.44e-3, 12.57, 0.15);
        let h = SecondOrder::eq18(&p);
        // 1 / (J s^2 + b s + k) at 5 Hz.
        let s = Complex64::new(0.0, TAU * 5.0);
        let want = Complex64::new(1.0, 0.0) / (s * s * 2.44e-3 + s * 0.15 + 12.57);
        assert!((h.response(5.0) - want).norm() < 1e-12);
        assert!((h.response(0.0).re - 1.0 / 12.57).abs() < 1e-12);
        assert!((SecondOrder::eq18_normalised(&p).response(0.0).re - 1.0).abs() < 1e-12);
        assert!((h.natural_hz() - 11.42).abs() < 0.01);
    }

    #[test]
    fn fit_recovers_a_motor_loop_with_delay() {
        let truth = SecondOrder {
            omega_n: TAU * 95.0,
            delta: 0.45,
            gain: 1.02,
            delay_s: 0.8e-3,
        };
        let fr = synthetic(&truth, 0.2, 200.0, 0.01);
        let fit = fit_lowpass(&fr, &LowpassOptions::default()).expect("fit");
        let m = fit.model;
        assert!((m.omega_n / truth.omega_n - 1.0).abs() < 5e-3, "{}", m.natural_hz());
        assert!((m.delta - 0.45).abs() < 5e-3, "{}", m.delta);
        assert!((m.gain - 1.02).abs() < 2e-3);
        assert!((m.delay_s - 0.8e-3).abs() < 2e-5, "{}", m.delay_s);
        assert!((m.cutoff_hz() - truth.cutoff_hz()).abs() / truth.cutoff_hz() < 5e-3);
        assert!(fit.rms_db < 0.15 && fit.rms_phase_deg < 1.0, "{fit:?}");
    }

    #[test]
    fn fit_without_gain_and_delay() {
        let truth = SecondOrder {
            omega_n: TAU * 11.0,
            delta: 0.13,
            gain: 1.0,
            delay_s: 0.0,
        };
        let fr = synthetic(&truth, 0.1, 30.0, 0.0);
        let opts = LowpassOptions {
            fit_gain: false,
            fit_delay: false,
        };
        let fit = fit_lowpass(&fr, &opts).expect("fit");
        assert!((fit.model.omega_n - truth.omega_n).abs() < 1e-6);
        assert!((fit.model.delta - 0.13).abs() < 1e-8);
        assert!(fit.max_db < 1e-6);
    }

    #[test]
    fn measured_cutoff_interpolates_the_crossing() {
        let truth = SecondOrder {
            omega_n: TAU * 50.0,
            delta: std::f64::consts::FRAC_1_SQRT_2,
            gain: 1.0,
            delay_s: 0.0,
        };
        let fr = synthetic(&truth, 1.0, 200.0, 0.0);
        let fc = measured_cutoff_hz(&fr, 0.0).expect("crossing");
        assert!((fc - 50.0).abs() < 0.5, "{fc}");
        let short = synthetic(&truth, 1.0, 30.0, 0.0);
        assert_eq!(measured_cutoff_hz(&short, 0.0), None);
    }
}
