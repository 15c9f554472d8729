//! The release test (paper sec. V, eqs. 18-21): the link is deflected, released, and its
//! free response is fitted with the second-order model of eq. (19),
//! `J theta'' + b theta' + k theta = 0` about an equilibrium offset.
//!
//! The free response of that model is the damped sinusoid
//! `theta(t) = e^(-sigma tau) (a cos(w_d tau) + b sin(w_d tau)) + c`, `tau = t - t0`, with
//! `sigma = delta w_n` and `w_d = w_n sqrt(1 - delta^2)`. [`fit_free_response`] fits its five
//! parameters by Levenberg-Marquardt, started from the zero crossings (period) and the
//! peaks (logarithmic decrement) of the data, with a coarse variable-projection grid search
//! as a fallback start. [`FreeResponseFit::joint`] turns the fit into eq. (21):
//! `k_j = J w_n^2`, `b_j = 2 J delta w_n`, `K = 1/k_j`.

use nalgebra::{Matrix5, Vector5};
use serde::Serialize;

use crate::IdentError;

/// The fitted damped sinusoid `e^(-sigma (t - t0)) (a cos(w_d (t - t0)) + b sin(w_d (t - t0))) + offset`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DampedSine {
    /// Time origin of the model, s (the first sample's time).
    pub t0: f64,
    /// Cosine coefficient at `t0`, rad.
    pub a: f64,
    /// Sine coefficient at `t0`, rad.
    pub b: f64,
    /// Equilibrium offset, rad.
    pub offset: f64,
    /// Decay rate `sigma = delta w_n`, 1/s.
    pub sigma: f64,
    /// Damped angular frequency `w_d`, rad/s.
    pub omega_d: f64,
}

impl DampedSine {
    /// The model at time `t`, rad.
    #[must_use]
    pub fn eval(&self, t: f64) -> f64 {
        let tau = t - self.t0;
        let (s, c) = (self.omega_d * tau).sin_cos();
        (-self.sigma * tau).exp() * (self.a * c + self.b * s) + self.offset
    }

    /// Natural frequency `w_n = sqrt(w_d^2 + sigma^2)`, rad/s.
    #[must_use]
    pub fn omega_n(&self) -> f64 {
        self.omega_d.hypot(self.sigma)
    }

    /// Damping ratio `delta = sigma / w_n`.
    #[must_use]
    pub fn delta(&self) -> f64 {
        let wn = self.omega_n();
        if wn > 0.0 { self.sigma / wn } else { f64::NAN }
    }

    /// Amplitude `A` of `A e^(-sigma tau) cos(w_d tau + phi)`, rad.
    #[must_use]
    pub fn amplitude(&self) -> f64 {
        self.a.hypot(self.b)
    }

    /// Phase `phi` of `A e^(-sigma tau) cos(w_d tau + phi)`, rad.
    #[must_use]
    pub fn phase(&self) -> f64 {
        (-self.b).atan2(self.a)
    }

    fn params(&self) -> Vector5<f64> {
        Vector5::new(self.a, self.b, self.offset, self.sigma, self.omega_d)
    }

    fn with_params(&self, p: &Vector5<f64>) -> DampedSine {
        DampedSine {
            t0: self.t0,
            a: p[0],
            b: p[1],
            offset: p[2],
            sigma: p[3],
            omega_d: p[4],
        }
    }
}

/// A fitted free response with its quality.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FreeResponseFit {
    /// The fitted model.
    pub model: DampedSine,
    /// Samples fitted.
    pub samples: usize,
    /// Root-mean-square residual, rad.
    pub rms_residual: f64,
    /// Coefficient of determination `1 - SS_res / SS_tot`.
    pub r_squared: f64,
    /// Levenberg-Marquardt iterations used.
    pub iterations: usize,
    /// Formal standard error of `w_n` (white, independent residuals assumed), rad/s.
    pub std_omega_n: f64,
    /// Formal standard error of `delta`.
    pub std_delta: f64,
    /// Formal standard error of `sigma`, 1/s.
    pub std_sigma: f64,
}

/// The joint parameters of eqs. (18)-(21) for a link inertia `J`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointParams {
    /// Link inertia `J_j`, kg m^2 (given, not identified).
    pub inertia: f64,
    /// Stiffness `k_j = J w_n^2`, N m/rad.
    pub stiffness: f64,
    /// Damping `b_j = 2 J delta w_n`, N m s/rad.
    pub damping: f64,
    /// Natural frequency `w_n`, rad/s.
    pub omega_n: f64,
    /// Damping ratio `delta`.
    pub delta: f64,
    /// Gain factor of eq. (18), `K = 1/k_j`, rad/(N m).
    pub gain: f64,
    /// Formal standard error of `k_j`, N m/rad (NaN when unknown).
    pub std_stiffness: f64,
    /// Formal standard error of `b_j`, N m s/rad (NaN when unknown).
    pub std_damping: f64,
}

impl JointParams {
    /// The parameters of a joint with inertia `j`, stiffness `k` and damping `b`.
    #[must_use]
    pub fn from_physical(j: f64, k: f64, b: f64) -> JointParams {
        let omega_n = (k / j).sqrt();
        JointParams {
            inertia: j,
            stiffness: k,
            damping: b,
            omega_n,
            delta: b / (2.0 * j * omega_n),
            gain: 1.0 / k,
            std_stiffness: f64::NAN,
            std_damping: f64::NAN,
        }
    }

    /// Natural frequency in Hz.
    #[must_use]
    pub fn natural_hz(&self) -> f64 {
        self.omega_n / std::f64::consts::TAU
    }
}

impl FreeResponseFit {
    /// Eq. (21) with link inertia `j` (kg m^2): `k_j = J w_n^2`, `b_j = 2 J delta w_n`.
    #[must_use]
    pub fn joint(&self, j: f64) -> JointParams {
        let m = &self.model;
        let wn = m.omega_n();
        JointParams {
            inertia: j,
            stiffness: j * wn * wn,
            damping: 2.0 * j * m.sigma,
            omega_n: wn,
            delta: m.delta(),
            gain: 1.0 / (j * wn * wn),
            std_stiffness: 2.0 * j * wn * self.std_omega_n,
            std_damping: 2.0 * j * self.std_sigma,
        }
    }
}

/// The free response of eq. (19), `J theta'' + b theta' + k theta = 0`, from
/// `theta(0) = theta0` (rad), `theta'(0) = omega0` (rad/s), at time `t` (s) — the released
/// joint of eq. (18) with the input torque gone to zero at `t = 0`. Under-, critically and
/// over-damped cases are all handled.
#[must_use]
pub fn free_response(p: &JointParams, theta0: f64, omega0: f64, t: f64) -> f64 {
    let sigma = p.damping / (2.0 * p.inertia);
    let wn2 = p.stiffness / p.inertia;
    let disc = wn2 - sigma * sigma;
    let scale = wn2.abs().max(sigma * sigma).max(f64::MIN_POSITIVE);
    if disc > 1e-12 * scale {
        let wd = disc.sqrt();
        let (s, c) = (wd * t).sin_cos();
        (-sigma * t).exp() * (theta0 * c + (omega0 + sigma * theta0) / wd * s)
    } else if disc < -1e-12 * scale {
        let r = (-disc).sqrt();
        let (l1, l2) = (-sigma + r, -sigma - r);
        let c1 = (omega0 - l2 * theta0) / (l1 - l2);
        let c2 = theta0 - c1;
        c1 * (l1 * t).exp() + c2 * (l2 * t).exp()
    } else {
        (theta0 + (omega0 + sigma * theta0) * t) * (-sigma * t).exp()
    }
}

fn check_series(t: &[f64], y: &[f64], need: usize) -> Result<(), IdentError> {
    if t.len() != y.len() {
        return Err(IdentError::Invalid(format!("{} times but {} values", t.len(), y.len())));
    }
    if t.len() < need {
        return Err(IdentError::TooFewSamples { got: t.len(), need });
    }
    if t.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(IdentError::Invalid("a sample is not finite".into()));
    }
    if t.windows(2).any(|w| w[1] <= w[0]) {
        return Err(IdentError::Invalid("times must increase strictly".into()));
    }
    Ok(())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// One half-wave of the signal about its offset: sign, peak value and time.
#[derive(Debug, Clone, Copy)]
struct Lobe {
    positive: bool,
    peak: f64,
    peak_t: f64,
    /// Interpolated zero crossings that start and end the lobe.
    start_t: f64,
    end_t: f64,
}

/// The half-waves of `d` (signal minus offset) whose peak exceeds `h`; adjacent
/// same-sign lobes separated only by noise are merged.
fn lobes(t: &[f64], d: &[f64], h: f64) -> Vec<Lobe> {
    let mut raw: Vec<Lobe> = Vec::new();
    let mut cur = Lobe {
        positive: d[0] >= 0.0,
        peak: d[0].abs(),
        peak_t: t[0],
        start_t: t[0],
        end_t: t[0],
    };
    for i in 1..d.len() {
        let pos = d[i] >= 0.0;
        if pos != cur.positive {
            // Linear interpolation of the zero crossing between samples i-1 and i.
            let (d0, d1) = (d[i - 1], d[i]);
            let frac = if d1 != d0 { d0 / (d0 - d1) } else { 0.5 };
            let tz = t[i - 1] + frac.clamp(0.0, 1.0) * (t[i] - t[i - 1]);
            cur.end_t = tz;
            raw.push(cur);
            cur = Lobe {
                positive: pos,
                peak: d[i].abs(),
                peak_t: t[i],
                start_t: tz,
                end_t: tz,
            };
        } else if d[i].abs() > cur.peak {
            cur.peak = d[i].abs();
            cur.peak_t = t[i];
        }
    }
    cur.end_t = t[t.len() - 1];
    raw.push(cur);
    let mut out: Vec<Lobe> = Vec::new();
    for l in raw.into_iter().filter(|l| l.peak > h) {
        match out.last_mut() {
            Some(last) if last.positive == l.positive => {
                if l.peak > last.peak {
                    last.peak = l.peak;
                    last.peak_t = l.peak_t;
                }
                last.end_t = l.end_t;
            }
            _ => out.push(l),
        }
    }
    out
}

/// Best linear coefficients `(a, b, c)` and the residual sum of squares for fixed
/// `sigma`, `omega` (variable projection).
fn linear_part(t: &[f64], y: &[f64], t0: f64, sigma: f64, omega: f64) -> Option<(Vector5<f64>, f64)> {
    let mut ata = nalgebra::Matrix3::<f64>::zeros();
    let mut aty = nalgebra::Vector3::<f64>::zeros();
    for (&ti, &yi) in t.iter().zip(y) {
        let tau = ti - t0;
        let e = (-sigma * tau).exp();
        let (s, c) = (omega * tau).sin_cos();
        let row = nalgebra::Vector3::new(e * c, e * s, 1.0);
        ata += row * row.transpose();
        aty += row * yi;
    }
    let sol = ata.lu().solve(&aty)?;
    let p = Vector5::new(sol[0], sol[1], sol[2], sigma, omega);
    let m = DampedSine {
        t0,
        a: p[0],
        b: p[1],
        offset: p[2],
        sigma,
        omega_d: omega,
    };
    let ssr = t.iter().zip(y).map(|(&ti, &yi)| (yi - m.eval(ti)).powi(2)).sum();
    Some((p, ssr))
}

/// Start values from zero crossings and peaks: `(sigma, omega_d)`.
fn crossing_guess(t: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let n = y.len();
    let tail: Vec<f64> = y[n - n / 4..].to_vec();
    let c0 = median(tail.clone());
    let noise = (tail.iter().map(|v| (v - c0).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
    let d: Vec<f64> = y.iter().map(|v| v - c0).collect();
    let m = d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    if m <= 0.0 {
        return None;
    }
    let h = (0.02 * m).max(4.0 * noise);
    let ls = lobes(t, &d, h);
    if ls.len() < 2 {
        return None;
    }
    // Half period: between the crossings that separate significant lobes, else between peaks.
    let crossings: Vec<f64> = ls.windows(2).map(|w| 0.5 * (w[0].end_t + w[1].start_t)).collect();
    let half = if crossings.len() >= 2 {
        (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64
    } else {
        ls[1].peak_t - ls[0].peak_t
    };
    if half <= 0.0 {
        return None;
    }
    let omega = std::f64::consts::PI / half;
    // Logarithmic decrement: ln(peak) against peak time, least squares.
    let pts: Vec<(f64, f64)> = ls.iter().map(|l| (l.peak_t, l.peak.ln())).collect();
    let np = pts.len() as f64;
    let (mt, ml) = (
        pts.iter().map(|p| p.0).sum::<f64>() / np,
        pts.iter().map(|p| p.1).sum::<f64>() / np,
    );
    let sxx: f64 = pts.iter().map(|p| (p.0 - mt).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mt) * (p.1 - ml)).sum();
    let sigma = if sxx > 0.0 { (-sxy / sxx).max(0.0) } else { 0.1 * omega };
    Some((sigma, omega))
}

/// Start values from a coarse grid over `(delta, w_d)`, linear parameters projected out
/// (on at most 500 of the samples: a start needs no more).
fn grid_guess(t: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let step = t.len().div_ceil(500);
    let t: Vec<f64> = t.iter().step_by(step).copied().collect();
    let y: Vec<f64> = y.iter().step_by(step).copied().collect();
    let (t, y) = (&t[..], &y[..]);
    if t.len() < 10 {
        return None;
    }
    let span = t[t.len() - 1] - t[0];
    let dt = span / (t.len() - 1) as f64;
    let (w_lo, w_hi) = (std::f64::consts::TAU / span, std::f64::consts::PI / dt * 0.8);
    let (nw, nd) = (120, 16);
    let mut best: Option<(f64, f64, f64)> = None;
    for i in 0..nw {
        let w = w_lo * (w_hi / w_lo).powf(i as f64 / (nw - 1) as f64);
        for j in 0..nd {
            let delta = 0.005 * (0.9f64 / 0.005).powf(j as f64 / (nd - 1) as f64);
            let sigma = delta * w / (1.0 - delta * delta).sqrt();
            if let Some((_, ssr)) = linear_part(t, y, t[0], sigma, w)
                && best.is_none_or(|b| ssr < b.2)
            {
                best = Some((sigma, w, ssr));
            }
        }
    }
    best.map(|b| (b.0, b.1))
}

/// Levenberg-Marquardt from `start`; returns the model, its SSR, `J^T J` at the
/// solution and the iterations used.
fn levenberg_marquardt(t: &[f64], y: &[f64], start: DampedSine) -> (DampedSine, f64, Matrix5<f64>, usize) {
    let normal = |m: &DampedSine| {
        let mut jtj = Matrix5::<f64>::zeros();
        let mut jtr = Vector5::<f64>::zeros();
        let mut ssr = 0.0;
        for (&ti, &yi) in t.iter().zip(y) {
            let tau = ti - m.t0;
            let e = (-m.sigma * tau).exp();
            let (s, c) = (m.omega_d * tau).sin_cos();
            let osc = m.a * c + m.b * s;
            let r = yi - (e * osc + m.offset);
            let g = Vector5::new(e * c, e * s, 1.0, -tau * e * osc, tau * e * (-m.a * s + m.b * c));
            jtj += g * g.transpose();
            jtr += g * r;
            ssr += r * r;
        }
        (jtj, jtr, ssr)
    };
    let mut m = start;
    let (mut jtj, mut jtr, mut ssr) = normal(&m);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for _ in 0..200 {
        iterations += 1;
        let mut a = jtj;
        for k in 0..5 {
            a[(k, k)] += lambda * jtj[(k, k)].max(1e-300);
        }
        let Some(step) = a.lu().solve(&jtr) else {
            lambda *= 10.0;
            continue;
        };
        let p = m.params() + step;
        let mut cand = m.with_params(&p);
        if cand.omega_d < 0.0 {
            cand.omega_d = -cand.omega_d;
            cand.b = -cand.b;
        }
        let (cjtj, cjtr, cssr) = normal(&cand);
        if cssr.is_finite() && cssr <= ssr {
            let improvement = ssr - cssr;
            let small_step = step
                .iter()
                .zip(p.iter())
                .all(|(s, v)| s.abs() <= 1e-10 * (v.abs() + 1e-12));
            m = cand;
            jtj = cjtj;
            jtr = cjtr;
            ssr = cssr;
            lambda = (lambda / 3.0).max(1e-12);
            if small_step || improvement <= 1e-14 * ssr.max(1e-300) {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e12 {
                break;
            }
        }
    }
    (m, ssr, jtj, iterations)
}

/// Fit the damped sinusoid of eq. (19)'s free response to samples `(t, y)` (s, rad) that
/// start at the release. At least 20 samples spanning more than one oscillation period
/// are needed for a meaningful answer.
pub fn fit_free_response(t: &[f64], y: &[f64]) -> Result<FreeResponseFit, IdentError> {
    check_series(t, y, 20)?;
    let t0 = t[0];
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let sst: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
    if sst <= 0.0 {
        return Err(IdentError::NoOscillation("the signal is constant".into()));
    }
    let mut best: Option<(DampedSine, f64, Matrix5<f64>, usize)> = None;
    for guess in [crossing_guess(t, y), grid_guess(t, y)].into_iter().flatten() {
        let Some((p, _)) = linear_part(t, y, t0, guess.0, guess.1) else {
            continue;
        };
        let start = DampedSine {
            t0,
            a: p[0],
            b: p[1],
            offset: p[2],
            sigma: p[3],
            omega_d: p[4],
        };
        let fit = levenberg_marquardt(t, y, start);
        let accept = fit.1.is_finite() && fit.0.omega_d > 0.0;
        if accept && best.as_ref().is_none_or(|b| fit.1 < b.1) {
            best = Some(fit);
        }
        // A clean first answer needs no fallback.
        if let Some(b) = &best
            && b.1 < 1e-4 * sst
        {
            break;
        }
    }
    let Some((model, ssr, jtj, iterations)) = best else {
        return Err(IdentError::NoOscillation(
            "no zero crossings above the noise and no oscillation found".into(),
        ));
    };
    let n = t.len();
    let s2 = ssr / (n - 5) as f64;
    let cov = jtj.try_inverse().map(|c| c * s2);
    let (wn, sig, wd) = (model.omega_n(), model.sigma, model.omega_d);
    let (std_sigma, std_omega_n, std_delta) = match cov {
        Some(c) => {
            let (vs, vw, cw) = (c[(3, 3)], c[(4, 4)], c[(3, 4)]);
            let g_wn = (sig / wn, wd / wn);
            let var_wn = g_wn.0 * g_wn.0 * vs + g_wn.1 * g_wn.1 * vw + 2.0 * g_wn.0 * g_wn.1 * cw;
            let wn3 = wn * wn * wn;
            let g_d = (wd * wd / wn3, -sig * wd / wn3);
            let var_d = g_d.0 * g_d.0 * vs + g_d.1 * g_d.1 * vw + 2.0 * g_d.0 * g_d.1 * cw;
            (vs.max(0.0).sqrt(), var_wn.max(0.0).sqrt(), var_d.max(0.0).sqrt())
        }
        None => (f64::NAN, f64::NAN, f64::NAN),
    };
    Ok(FreeResponseFit {
        model,
        samples: n,
        rms_residual: (ssr / n as f64).sqrt(),
        r_squared: 1.0 - ssr / sst,
        iterations,
        std_omega_n,
        std_delta,
        std_sigma,
    })
}

/// How [`detect_release`] recognises a release made by hand.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReleaseDetector {
    /// The joint counts as held away when `|theta - rest|` exceeds this, rad.
    pub min_deflection: f64,
    /// It must be held away at least this long, s.
    pub min_hold_s: f64,
    /// The release: the joint moves back toward rest faster than this, rad/s.
    pub speed_threshold: f64,
    /// Speed is measured over this interval, s.
    pub speed_window_s: f64,
}

impl Default for ReleaseDetector {
    fn default() -> Self {
        ReleaseDetector {
            min_deflection: 3f64.to_radians(),
            min_hold_s: 0.5,
            speed_threshold: 1.0,
            speed_window_s: 0.005,
        }
    }
}

/// Find a release in a recording `(t, theta)` (s, rad) of a joint at rest at `rest`
/// (rad): after being held away from rest by more than `min_deflection` for at least
/// `min_hold_s`, the joint moves back toward rest faster than `speed_threshold`. Returns
/// the index where the free response starts (the start of the first speed window in
/// which the joint moved back fast enough: within that window of the release), or `None`
/// if there is no release (yet).
#[must_use]
pub fn detect_release(t: &[f64], theta: &[f64], rest: f64, det: &ReleaseDetector) -> Option<usize> {
    let n = t.len().min(theta.len());
    if n < 3 {
        return None;
    }
    let mut held_since: Option<usize> = None;
    let mut back = 0usize;
    for i in 0..n {
        let d = theta[i] - rest;
        if d.abs() <= det.min_deflection {
            held_since = None;
            continue;
        }
        let Some(h0) = held_since else {
            held_since = Some(i);
            continue;
        };
        // The speed-window start: the sample about speed_window_s back.
        while back + 1 < i && t[i] - t[back + 1] >= det.speed_window_s {
            back += 1;
        }
        if back < h0 || t[back] - t[h0] < det.min_hold_s {
            continue;
        }
        let dt = t[i] - t[back];
        if dt <= 0.0 {
            continue;
        }
        let toward_rest = -(theta[i] - theta[back]) * d.signum() / dt;
        if toward_rest > det.speed_threshold {
            // The motion started within this speed window; a free response from rest looks
            // the same as the held joint for its first milliseconds, so starting the fit at
            // the window's start loses nothing and never includes the hand.
            return Some(back);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::Noise;

    /// Samples of the free response of (j, k, b) from theta0 at rest, 1 kHz, with white
    /// noise of `noise` rad and quantisation to `q` rad, plus an offset.
    fn synth(p: &JointParams, theta0: f64, offset: f64, seconds: f64, noise: f64, q: f64) -> (Vec<f64>, Vec<f64>) {
        let mut rng = Noise::new(7);
        let n = (seconds * 1000.0) as usize;
        let t: Vec<f64> = (0..n).map(|i| 1.234 + i as f64 * 1e-3).collect();
        let y = t
            .iter()
            .map(|&ti| {
                let v = free_response(p, theta0, 0.0, ti - t[0]) + offset + rng.gauss(noise);
                if q > 0.0 { (v / q).round() * q } else { v }
            })
            .collect();
        (t, y)
    }

    #[test]
    fn recovers_table_one_parameters_from_noisy_quantised_releases() {
        let j = 2.44e-3;
        // The paper's Table I: identified (k, b).
        for (k, b) in [(12.57, 0.15), (10.88, 0.11), (6.37, 0.04), (5.83, 0.03)] {
            let truth = JointParams::from_physical(j, k, b);
            let (t, y) = synth(&truth, 10f64.to_radians(), 0.002, 2.0, 2e-4, 1.278e-4);
            let fit = fit_free_response(&t, &y).expect("fit");
            let got = fit.joint(j);
            let ek = (got.stiffness - k).abs() / k;
            let eb = (got.damping - b).abs() / b;
            assert!(ek < 2e-3, "k {k}: got {} ({ek:.2e})", got.stiffness);
            assert!(eb < 0.02, "b {b}: got {} ({eb:.2e})", got.damping);
            assert!((fit.model.offset - 0.002).abs() < 1e-4);
            assert!(fit.r_squared > 0.999, "R^2 {}", fit.r_squared);
            assert!(fit.rms_residual < 4e-4);
            // The formal errors are of the right size: the truth lies within a few of them.
            assert!((got.stiffness - k).abs() < 6.0 * got.std_stiffness + 1e-6);
            assert!((got.delta - truth.delta).abs() < 0.01);
        }
    }

    #[test]
    fn noise_free_data_are_fitted_exactly() {
        let p = JointParams::from_physical(2.44e-3, 7.0, 0.06);
        let (t, y) = synth(&p, 0.17, -0.01, 1.5, 0.0, 0.0);
        let fit = fit_free_response(&t, &y).expect("fit");
        let got = fit.joint(2.44e-3);
        assert!((got.stiffness - 7.0).abs() < 1e-8, "{}", got.stiffness);
        assert!((got.damping - 0.06).abs() < 1e-9, "{}", got.damping);
        assert!(fit.rms_residual < 1e-10);
        for &ti in &t {
            let want = free_response(&p, 0.17, 0.0, ti - t[0]) - 0.01;
            assert!((fit.model.eval(ti) - want).abs() < 1e-9);
        }
        assert!((fit.model.amplitude() * fit.model.phase().cos() - fit.model.a).abs() < 1e-12);
    }

    #[test]
    fn starts_anywhere_in_the_swing_and_with_a_bad_crossing_guess() {
        // A window starting mid-swing (nonzero velocity), heavily damped: the grid start
        // is needed when only two lobes rise above the noise.
        let p = JointParams::from_physical(2.44e-3, 13.0, 0.25);
        let (t, y) = synth(&p, 0.17, 0.0, 1.0, 1e-4, 0.0);
        let (t, y) = (&t[7..], &y[7..]);
        let fit = fit_free_response(t, y).expect("fit");
        let got = fit.joint(2.44e-3);
        assert!((got.stiffness - 13.0).abs() / 13.0 < 5e-3, "{}", got.stiffness);
        assert!((got.damping - 0.25).abs() / 0.25 < 0.03, "{}", got.damping);
    }

    #[test]
    fn bad_inputs_are_rejected() {
        assert!(matches!(
            fit_free_response(&[0.0, 1.0], &[1.0, 2.0]),
            Err(IdentError::TooFewSamples { .. })
        ));
        let t: Vec<f64> = (0..50).map(f64::from).collect();
        assert!(matches!(fit_free_response(&t, &t[..49]), Err(IdentError::Invalid(_))));
        assert!(matches!(
            fit_free_response(&t, &[0.5; 50]),
            Err(IdentError::NoOscillation(_))
        ));
        let mut bad = t.clone();
        bad[3] = f64::NAN;
        assert!(matches!(fit_free_response(&t, &bad), Err(IdentError::Invalid(_))));
    }

    #[test]
    fn free_response_matches_the_ode_in_every_damping_regime() {
        // Against a fine RK4 integration of J x'' + b x' + k x = 0.
        for b in [0.03, 2.0 * (7.0f64 * 2.44e-3).sqrt(), 0.6] {
            let p = JointParams::from_physical(2.44e-3, 7.0, b);
            let (mut x, mut v) = (0.1, 0.5);
            let f = |x: f64, v: f64| (v, -(p.damping * v + p.stiffness * x) / p.inertia);
            let h = 1e-5;
            for step in 1..=30_000 {
                let (k1x, k1v) = f(x, v);
                let (k2x, k2v) = f(x + 0.5 * h * k1x, v + 0.5 * h * k1v);
                let (k3x, k3v) = f(x + 0.5 * h * k2x, v + 0.5 * h * k2v);
                let (k4x, k4v) = f(x + h * k3x, v + h * k3v);
                x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
                if step % 5000 == 0 {
                    let want = free_response(&p, 0.1, 0.5, f64::from(step) * h);
                    assert!(
                        (x - want).abs() < 1e-9,
                        "b {b}, t {}: {x} vs {want}",
                        f64::from(step) * h
                    );
                }
            }
        }
    }

    #[test]
    fn a_release_by_hand_is_found_at_the_extreme_deflection() {
        // At rest, pushed to 10 deg over 0.4 s, held 1 s with a little wobble, released.
        let p = JointParams::from_physical(2.44e-3, 7.0, 0.05);
        let mut rng = Noise::new(3);
        let (mut t, mut y) = (Vec::new(), Vec::new());
        let a = 10f64.to_radians();
        let release_at = 2000u32;
        for i in 0..4000u32 {
            let ti = f64::from(i) * 1e-3;
            let v = if i < 600 {
                0.0
            } else if i < 1000 {
                a * (f64::from(i - 600) / 400.0)
            } else if i < release_at {
                a + 0.002 * (ti * 9.0).sin()
            } else {
                free_response(&p, a + 0.002 * (2.0f64 * 9.0).sin(), 0.0, ti - 2.0)
            };
            t.push(ti);
            y.push(v + rng.gauss(1e-4));
        }
        let det = ReleaseDetector::default();
        let got = detect_release(&t, &y, 0.0, &det).expect("release found");
        let at = release_at as usize;
        assert!(got >= at - 2 && got <= at + 6, "release at sample {got}");
        // Not before the release has happened.
        assert_eq!(detect_release(&t[..at], &y[..at], 0.0, &det), None);
        // A fast push away from rest is no release.
        let push: Vec<f64> = (0..2000).map(|i| (f64::from(i) * 1e-3 * 20.0).min(0.3)).collect();
        assert_eq!(detect_release(&t[..2000], &push, 0.0, &det), None);
    }
}
