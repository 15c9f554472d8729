//! Spectra and frequency responses from sampled input/output records (rustfft).
//!
//! [`frequency_response`] estimates `H(f) = Y(f)/U(f)` from one record of a swept-sine
//! (chirp) experiment: both signals are detrended (the straight line between their start
//! and end levels is removed, so a record that starts and ends at rest has no step at the
//! wrap-around), transformed over the whole record, and the DFT bins are grouped into
//! log-spaced bands. In each band the estimate is `H1 = sum(Y U*) / sum(|U|^2)`, and the
//! band's coherence `|sum(Y U*)|^2 / (sum |U|^2 sum |Y|^2)` says how much of the output in
//! the band is explained linearly by the input (1: all of it; noise, nonlinearity or a
//! response that varies within the band lower it). A band counts as valid when it lies in
//! the excited band, has input energy above a floor, its coherence reaches a floor, and
//! the random error of its estimate, `sqrt((1 - coh) / (2 n coh))` for `n` bins, is small:
//! a band of many bins gives a precise estimate even at a modest coherence. The coherence
//! of a band of `n` bins is about `1/n` for unrelated signals, so it only screens bands
//! with many bins (a 20 s record has 0.05 Hz bins: at 40 bands per decade about 1.2 f
//! bins per band, f in Hz); below a few Hz the input-energy floor and the excited band do
//! the screening.

use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;
use serde::Serialize;

use crate::IdentError;

/// A single-sided amplitude spectrum.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Spectrum {
    /// Bin frequencies, Hz (`k / (N dt)`, `k = 0..=N/2`).
    pub freq_hz: Vec<f64>,
    /// Amplitude of a sinusoid at each bin, in the signal's unit: `2 |X_k| / N` (`|X_0| / N`
    /// at DC).
    pub amplitude: Vec<f64>,
}

/// `x` minus the straight line from the mean of its first `n` samples to the mean of
/// its last `n` samples.
#[must_use]
pub fn detrend_endpoints(x: &[f64], n: usize) -> Vec<f64> {
    let len = x.len();
    if len < 2 {
        return x.to_vec();
    }
    let n = n.clamp(1, len / 2);
    let start = x[..n].iter().sum::<f64>() / n as f64;
    let end = x[len - n..].iter().sum::<f64>() / n as f64;
    // The means sit at the centres of their windows.
    let (c0, c1) = ((n - 1) as f64 / 2.0, (len - 1) as f64 - (n - 1) as f64 / 2.0);
    let slope = if c1 > c0 { (end - start) / (c1 - c0) } else { 0.0 };
    x.iter()
        .enumerate()
        .map(|(i, v)| v - (start + slope * (i as f64 - c0)))
        .collect()
}

/// The DFT of a real signal, bins `0..=N/2`.
fn rfft(x: &[f64]) -> Vec<Complex64> {
    let mut buf: Vec<Complex64> = x.iter().map(|&v| Complex64::new(v, 0.0)).collect();
    let mut planner = FftPlanner::<f64>::new();
    planner.plan_fft_forward(buf.len()).process(&mut buf);
    buf.truncate(x.len() / 2 + 1);
    buf
}

/// The single-sided amplitude spectrum of `x` sampled every `dt` seconds.
#[must_use]
pub fn spectrum(x: &[f64], dt: f64) -> Spectrum {
    let n = x.len();
    if n == 0 {
        return Spectrum {
            freq_hz: Vec::new(),
            amplitude: Vec::new(),
        };
    }
    let bins = rfft(x);
    let df = 1.0 / (n as f64 * dt);
    let freq_hz = (0..bins.len()).map(|k| k as f64 * df).collect();
    let amplitude = bins
        .iter()
        .enumerate()
        .map(|(k, c)| {
            let one_sided = k != 0 && !(n.is_multiple_of(2) && k == n / 2);
            c.norm() / n as f64 * if one_sided { 2.0 } else { 1.0 }
        })
        .collect();
    Spectrum { freq_hz, amplitude }
}

/// How [`frequency_response`] groups and screens the bins.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrOptions {
    /// The excited band, Hz: only bands inside it can be valid.
    pub band_hz: (f64, f64),
    /// Log-spaced bands per decade.
    pub bands_per_decade: usize,
    /// A band is valid only with at least this coherence.
    pub min_coherence: f64,
    /// A band is valid only if the random error of its estimate,
    /// `sqrt((1 - coh) / (2 n coh))` relative to `|H|` for `n` bins, is at most this.
    pub max_relative_error: f64,
    /// A band is valid only if its mean input power per bin is at least this fraction of
    /// the largest band's (screens out bands the input hardly reaches).
    pub min_relative_input: f64,
    /// Samples averaged at each end for the detrend.
    pub detrend_samples: usize,
}

impl Default for FrOptions {
    fn default() -> Self {
        FrOptions {
            band_hz: (0.1, 20.0),
            bands_per_decade: 40,
            min_coherence: 0.3,
            max_relative_error: 0.05,
            min_relative_input: 1e-12,
            detrend_samples: 20,
        }
    }
}

/// The frequency response in one band.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrPoint {
    /// Input-power-weighted mean frequency of the band's bins, Hz.
    pub freq_hz: f64,
    /// Real part of `H1 = sum(Y U*) / sum(|U|^2)`.
    pub re: f64,
    /// Imaginary part of `H1`.
    pub im: f64,
    /// Band coherence, 0..=1.
    pub coherence: f64,
    /// Random error of the estimate relative to `|H|`, `sqrt((1 - coh) / (2 n coh))` for
    /// `n` bins (Bendat and Piersol's normalised random error of a frequency response
    /// magnitude; the phase error is about the same in radians).
    pub relative_error: f64,
    /// Input amplitude in the band (root of the summed single-sided bin powers), input unit.
    pub input_amplitude: f64,
    /// Output amplitude in the band, output unit.
    pub output_amplitude: f64,
    /// DFT bins in the band.
    pub bins: usize,
    /// Whether the band passes the screens of [`FrOptions`].
    pub valid: bool,
}

impl FrPoint {
    /// `H` as a complex number.
    #[must_use]
    pub fn h(&self) -> Complex64 {
        Complex64::new(self.re, self.im)
    }

    /// `20 log10 |H|`, dB.
    #[must_use]
    pub fn magnitude_db(&self) -> f64 {
        20.0 * self.h().norm().log10()
    }
}

/// A frequency response estimate.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrequencyResponse {
    /// The bands, in increasing frequency (empty bands are left out).
    pub points: Vec<FrPoint>,
    /// Record length, s.
    pub record_s: f64,
    /// Frequency resolution of the DFT, Hz.
    pub resolution_hz: f64,
}

impl FrequencyResponse {
    /// The valid bands only.
    pub fn valid(&self) -> impl Iterator<Item = &FrPoint> {
        self.points.iter().filter(|p| p.valid)
    }

    /// The phase of every band in degrees, unwrapped along frequency (continuous from the
    /// first band, whose phase is taken in (-180, 180]).
    #[must_use]
    pub fn phase_deg_unwrapped(&self) -> Vec<f64> {
        unwrap_deg(self.points.iter().map(|p| p.h().arg().to_degrees()))
    }
}

/// Unwrap a sequence of angles in degrees: add multiples of 360 so that consecutive
/// values differ by at most 180.
pub fn unwrap_deg(angles: impl IntoIterator<Item = f64>) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for a in angles {
        let v = match out.last() {
            Some(&prev) => a + 360.0 * ((prev - a) / 360.0).round(),
            None => a,
        };
        out.push(v);
    }
    out
}

/// The DFT bin ranges `k0..k1` of the log-spaced bands, for bins `df` Hz apart (`nbins`
/// of them, up to the Nyquist frequency `nyquist`); empty bands are left out.
fn band_bins(df: f64, nbins: usize, nyquist: f64, opts: &FrOptions) -> Vec<(usize, usize)> {
    let (lo, hi) = opts.band_hz;
    // Band edges: log-spaced from a little below the band to a little above it.
    let step = 10f64.powf(1.0 / opts.bands_per_decade as f64);
    let mut edges = vec![(lo / step).max(df)];
    while let Some(&last) = edges.last()
        && last < nyquist.min(hi * step)
    {
        edges.push(last * step);
    }
    edges
        .windows(2)
        .map(|w| {
            (
                ((w[0] / df).ceil() as usize).max(1),
                ((w[1] / df).ceil() as usize).min(nbins),
            )
        })
        .filter(|(k0, k1)| k0 < k1)
        .collect()
}

/// Estimate `H(f) = Y/U` from input `u` and output `y`, both sampled every `dt` seconds
/// over the same record; see the module documentation.
pub fn frequency_response(u: &[f64], y: &[f64], dt: f64, opts: &FrOptions) -> Result<FrequencyResponse, IdentError> {
    if u.len() != y.len() {
        return Err(IdentError::Invalid(format!(
            "input has {} samples, output {}",
            u.len(),
            y.len()
        )));
    }
    if u.len() < 16 {
        return Err(IdentError::TooFewSamples { got: u.len(), need: 16 });
    }
    if !(dt.is_finite() && dt > 0.0) || u.iter().chain(y).any(|v| !v.is_finite()) {
        return Err(IdentError::Invalid("non-finite sample or sample interval".into()));
    }
    let (lo, hi) = opts.band_hz;
    if !(lo > 0.0 && hi > lo) || opts.bands_per_decade == 0 {
        return Err(IdentError::Invalid(format!("bad band {lo}..{hi} Hz")));
    }
    let n = u.len();
    let uf = rfft(&detrend_endpoints(u, opts.detrend_samples));
    let yf = rfft(&detrend_endpoints(y, opts.detrend_samples));
    let df = 1.0 / (n as f64 * dt);
    let mut points = Vec::new();
    for (k0, k1) in band_bins(df, uf.len(), 0.5 / dt, opts) {
        let (mut suy, mut suu, mut syy, mut fw) = (Complex64::new(0.0, 0.0), 0.0, 0.0, 0.0);
        for k in k0..k1 {
            let (uk, yk) = (uf[k], yf[k]);
            suy += yk * uk.conj();
            let pu = uk.norm_sqr();
            suu += pu;
            syy += yk.norm_sqr();
            fw += k as f64 * df * pu;
        }
        if suu <= 0.0 {
            continue;
        }
        let h = suy / suu;
        let coherence = if syy > 0.0 {
            (suy.norm_sqr() / (suu * syy)).min(1.0)
        } else {
            0.0
        };
        let relative_error = if coherence > 0.0 {
            ((1.0 - coherence) / (2.0 * (k1 - k0) as f64 * coherence)).sqrt()
        } else {
            f64::INFINITY
        };
        let scale = 2.0 / n as f64;
        points.push(FrPoint {
            freq_hz: fw / suu,
            re: h.re,
            im: h.im,
            coherence,
            relative_error,
            input_amplitude: suu.sqrt() * scale,
            output_amplitude: syy.sqrt() * scale,
            bins: k1 - k0,
            valid: false,
        });
    }
    let max_input = points
        .iter()
        .filter(|p| p.freq_hz >= lo && p.freq_hz <= hi)
        .map(|p| p.input_amplitude.powi(2) / p.bins as f64)
        .fold(0.0f64, f64::max);
    for p in &mut points {
        let density = p.input_amplitude.powi(2) / p.bins as f64;
        p.valid = p.freq_hz >= lo
            && p.freq_hz <= hi
            && p.coherence >= opts.min_coherence
            && p.relative_error <= opts.max_relative_error
            && density >= opts.min_relative_input * max_input
            && p.h().norm().is_finite();
    }
    Ok(FrequencyResponse {
        points,
        record_s: n as f64 * dt,
        resolution_hz: df,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chirp::LogChirp;
    use crate::lowpass::SecondOrder;
    use crate::testutil::Noise;

    #[test]
    fn a_sinusoid_has_its_amplitude_at_its_bin() {
        let dt = 1e-3;
        let x: Vec<f64> = (0..2000)
            .map(|i| 0.3 + 1.5 * (std::f64::consts::TAU * 12.5 * f64::from(i) * dt).sin())
            .collect();
        let s = spectrum(&x, dt);
        assert_eq!(s.freq_hz.len(), 1001);
        let k = s.freq_hz.iter().position(|&f| (f - 12.5).abs() < 1e-9).expect("bin");
        assert!((s.amplitude[k] - 1.5).abs() < 1e-9, "{}", s.amplitude[k]);
        assert!((s.amplitude[0] - 0.3).abs() < 1e-9);
        assert!(s.amplitude[k + 3] < 1e-9);
    }

    #[test]
    fn detrend_removes_the_line_through_the_ends() {
        let x: Vec<f64> = (0..100).map(|i| 2.0 + 0.5 * f64::from(i)).collect();
        assert!(detrend_endpoints(&x, 5).iter().all(|v| v.abs() < 1e-9));
    }

    /// Integrates `x'' + 2 d w x' + w^2 x = g w^2 u(t)` with RK4 at 20 kHz, sampled at 1 kHz.
    fn simulate(sys: &SecondOrder, input: &dyn Fn(f64) -> f64, seconds: f64) -> (Vec<f64>, Vec<f64>) {
        let (w, d, g) = (sys.omega_n, sys.delta, sys.gain);
        let f = |t: f64, x: f64, v: f64| (v, g * w * w * input(t) - 2.0 * d * w * v - w * w * x);
        let sub = 20;
        let h = 1e-3 / f64::from(sub);
        let (mut x, mut v) = (0.0, 0.0);
        let n = (seconds * 1000.0) as usize;
        let (mut us, mut ys) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let t0 = i as f64 * 1e-3;
            us.push(input(t0));
            ys.push(x);
            for s in 0..sub {
                let t = t0 + f64::from(s) * h;
                let (k1x, k1v) = f(t, x, v);
                let (k2x, k2v) = f(t + 0.5 * h, x + 0.5 * h * k1x, v + 0.5 * h * k1v);
                let (k3x, k3v) = f(t + 0.5 * h, x + 0.5 * h * k2x, v + 0.5 * h * k2v);
                let (k4x, k4v) = f(t + h, x + h * k3x, v + h * k3v);
                x += h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
                v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
            }
        }
        (us, ys)
    }

    #[test]
    fn the_estimate_of_a_known_second_order_system_matches_its_analytic_response() {
        // A joint-like system (11.6 Hz, delta 0.42 and 0.13) driven by a 0.1..40 Hz log
        // chirp with a torque-limited envelope, 1 s of rest after it; noise on the output.
        for delta in [0.42, 0.13] {
            let sys = SecondOrder {
                omega_n: std::f64::consts::TAU * 11.6,
                delta,
                gain: 1.0,
                delay_s: 0.0,
            };
            let chirp = LogChirp {
                f0_hz: 0.1,
                f1_hz: 40.0,
                duration_s: 30.0,
                amplitude: 0.17,
                corner_hz: Some(6.0),
                fade_in_s: 0.5,
                fade_out_s: 0.25,
            };
            let input = |t: f64| chirp.value(t - 0.2);
            let (u, mut y) = simulate(&sys, &input, 31.5);
            let mut rng = Noise::new(11);
            for v in &mut y {
                *v += rng.gauss(1e-4);
            }
            let opts = FrOptions {
                band_hz: (0.2, 30.0),
                ..FrOptions::default()
            };
            let fr = frequency_response(&u, &y, 1e-3, &opts).expect("estimate");
            let valid: Vec<&FrPoint> = fr.valid().collect();
            assert!(valid.len() > 60, "{} valid bands", valid.len());
            // The band estimate is the input-power weighted mean of H over the band's bins:
            // against that mean it must agree closely; against H at the band's mean
            // frequency it differs by the curvature of H within the band (largest at a
            // sharp resonance: ~0.15 dB at delta 0.13 with 40 bands per decade).
            let uf = rfft(&detrend_endpoints(&u, opts.detrend_samples));
            let df = 1.0 / fr.record_s;
            let bands = band_bins(df, uf.len(), 500.0, &opts);
            for p in valid {
                let &(k0, k1) = bands
                    .iter()
                    .find(|(k0, k1)| (*k0 as f64 * df..*k1 as f64 * df).contains(&p.freq_hz))
                    .expect("band");
                let (mut num, mut den) = (Complex64::new(0.0, 0.0), 0.0);
                for (k, uk) in uf.iter().enumerate().take(k1).skip(k0) {
                    let w = uk.norm_sqr();
                    num += sys.response(k as f64 * df) * w;
                    den += w;
                }
                let band_mean = num / den;
                let at_f = sys.response(p.freq_hz);
                let db = p.magnitude_db() - 20.0 * at_f.norm().log10();
                let deg = (p.h() / at_f).arg().to_degrees();
                assert!(db.abs() < 0.2, "delta {delta}, {:.2} Hz: {db:.3} dB off", p.freq_hz);
                assert!(deg.abs() < 1.0, "delta {delta}, {:.2} Hz: {deg:.3} deg off", p.freq_hz);
                let rel = (p.h() / band_mean - 1.0).norm();
                assert!(
                    rel < 0.02,
                    "delta {delta}, {:.2} Hz: {rel:.4} from the band mean",
                    p.freq_hz
                );
                assert!(
                    p.coherence > 0.95,
                    "delta {delta}, {:.2} Hz: coherence {}",
                    p.freq_hz,
                    p.coherence
                );
            }
            // Above the excited band the input is only leakage: no valid bands there.
            assert!(fr.points.iter().filter(|p| p.freq_hz > 45.0).all(|p| !p.valid));
        }
    }

    #[test]
    fn noise_without_input_correlation_has_low_coherence() {
        let mut rng = Noise::new(5);
        let u: Vec<f64> = (0..4000).map(|_| rng.gauss(1.0)).collect();
        let y: Vec<f64> = (0..4000).map(|_| rng.gauss(1.0)).collect();
        let opts = FrOptions {
            band_hz: (1.0, 400.0),
            ..FrOptions::default()
        };
        let fr = frequency_response(&u, &y, 1e-3, &opts).expect("estimate");
        // The coherence of a band of n independent bins is about 1/n for unrelated
        // signals: only bands with many bins can tell.
        let wide: Vec<&FrPoint> = fr.points.iter().filter(|p| p.bins >= 20).collect();
        assert!(wide.len() > 10);
        let mean_coh: f64 = wide.iter().map(|p| p.coherence).sum::<f64>() / wide.len() as f64;
        assert!(mean_coh < 0.15, "{mean_coh}");
        assert!(wide.iter().all(|p| !p.valid));
    }

    #[test]
    fn phases_unwrap() {
        assert_eq!(
            unwrap_deg([170.0, -170.0, -10.0, 170.0]),
            vec![170.0, 190.0, 350.0, 530.0]
        );
        assert_eq!(unwrap_deg([-10.0, -100.0, 170.0]), vec![-10.0, -100.0, -190.0]);
    }
}
