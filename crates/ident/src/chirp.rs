//! Logarithmic sine sweeps (chirps) for frequency-response experiments.
//!
//! `x(t) = A(t) sin(phi(t))` for `0 <= t <= T`, with the instantaneous frequency
//! `f(t) = f0 (f1/f0)^(t/T)` (equal time per octave) and
//! `phi(t) = 2 pi f0 T / ln(f1/f0) ((f1/f0)^(t/T) - 1)`. The amplitude
//! `A(t) = A0 e(f(t)) w(t)` has
//! - an acceleration limit: above the corner `f_c`, `e(f) = (f_c/f)^2`, so the peak
//!   acceleration `A (2 pi f)^2` never exceeds `A0 (2 pi f_c)^2` — what keeps a motor
//!   within its torque limit (see [`corner_for_acceleration`]);
//! - raised-cosine fades `w(t)` at both ends, so the sweep starts and ends at rest.
//!
//! A frequency response `Y/U` does not depend on the input's amplitude, so the envelope
//! costs only signal-to-noise ratio at the high end.

use std::f64::consts::{PI, TAU};

use serde::Serialize;

/// A logarithmic sweep; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LogChirp {
    /// Start frequency, Hz.
    pub f0_hz: f64,
    /// End frequency, Hz.
    pub f1_hz: f64,
    /// Sweep duration `T`, s.
    pub duration_s: f64,
    /// Amplitude `A0` below the corner, in the signal's unit.
    pub amplitude: f64,
    /// Corner of the acceleration limit, Hz (`None`: constant amplitude).
    pub corner_hz: Option<f64>,
    /// Raised-cosine fade-in, s.
    pub fade_in_s: f64,
    /// Raised-cosine fade-out, s.
    pub fade_out_s: f64,
}

/// The corner frequency (Hz) at which a sweep of amplitude `amplitude` reaches the peak
/// acceleration `max_acceleration` (same unit per s^2): `sqrt(a / A) / (2 pi)`.
#[must_use]
pub fn corner_for_acceleration(amplitude: f64, max_acceleration: f64) -> f64 {
    (max_acceleration / amplitude).sqrt() / TAU
}

impl LogChirp {
    fn rate(&self) -> f64 {
        (self.f1_hz / self.f0_hz).ln() / self.duration_s
    }

    /// Instantaneous frequency at `t` (clamped to the sweep), Hz.
    #[must_use]
    pub fn frequency_hz(&self, t: f64) -> f64 {
        self.f0_hz * (self.rate() * t.clamp(0.0, self.duration_s)).exp()
    }

    /// Phase `phi(t)`, rad.
    #[must_use]
    pub fn phase(&self, t: f64) -> f64 {
        let r = self.rate();
        TAU * self.f0_hz / r * ((r * t).exp() - 1.0)
    }

    /// `(A(t), dA/dt)`.
    fn envelope(&self, t: f64) -> (f64, f64) {
        let f = self.frequency_hz(t);
        let (e, de_dt) = match self.corner_hz {
            Some(fc) if f > fc => {
                let e = (fc / f).powi(2);
                // de/dt = de/df df/dt = (-2 e / f) (f r).
                (e, -2.0 * e * self.rate())
            }
            _ => (1.0, 0.0),
        };
        let fade = |x: f64, len: f64| -> (f64, f64) {
            if len > 0.0 && x < len {
                let u = (x / len).max(0.0);
                (0.5 * (1.0 - (PI * u).cos()), 0.5 * PI / len * (PI * u).sin())
            } else {
                (1.0, 0.0)
            }
        };
        let (wi, dwi) = fade(t, self.fade_in_s);
        let (wo, dwo) = fade(self.duration_s - t, self.fade_out_s);
        let w = wi * wo;
        let dw = dwi * wo - wi * dwo;
        (self.amplitude * e * w, self.amplitude * (de_dt * w + e * dw))
    }

    /// The amplitude envelope `A(t)`.
    #[must_use]
    pub fn amplitude_at(&self, t: f64) -> f64 {
        if (0.0..=self.duration_s).contains(&t) {
            self.envelope(t).0
        } else {
            0.0
        }
    }

    /// `x(t)`; 0 outside `0..=T`.
    #[must_use]
    pub fn value(&self, t: f64) -> f64 {
        if !(0.0..=self.duration_s).contains(&t) {
            return 0.0;
        }
        self.envelope(t).0 * self.phase(t).sin()
    }

    /// `dx/dt`, analytic; 0 outside `0..=T`.
    #[must_use]
    pub fn derivative(&self, t: f64) -> f64 {
        if !(0.0..=self.duration_s).contains(&t) {
            return 0.0;
        }
        let (a, da) = self.envelope(t);
        let (s, c) = self.phase(t).sin_cos();
        da * s + a * TAU * self.frequency_hz(t) * c
    }

    /// The largest `|d^2x/dt^2|` over the sweep, estimated on a fine grid by differences of
    /// the analytic derivative.
    #[must_use]
    pub fn peak_acceleration(&self) -> f64 {
        let h = (0.02 / self.f1_hz).min(1e-4);
        let n = (self.duration_s / h) as usize;
        (1..n)
            .map(|i| {
                let t = i as f64 * h;
                ((self.derivative(t + 0.5 * h) - self.derivative(t - 0.5 * h)) / h).abs()
            })
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chirp() -> LogChirp {
        LogChirp {
            f0_hz: 0.1,
            f1_hz: 200.0,
            duration_s: 20.0,
            amplitude: 2.0,
            corner_hz: Some(20.0),
            fade_in_s: 0.5,
            fade_out_s: 0.25,
        }
    }

    #[test]
    fn frequency_sweeps_logarithmically_and_phase_is_its_integral() {
        let c = chirp();
        assert!((c.frequency_hz(0.0) - 0.1).abs() < 1e-12);
        assert!((c.frequency_hz(20.0) - 200.0).abs() < 1e-9);
        assert!((c.frequency_hz(10.0) - (0.1f64 * 200.0).sqrt()).abs() < 1e-9);
        let h = 1e-6;
        for t in [0.3, 5.0, 17.0] {
            let dphi = (c.phase(t + h) - c.phase(t - h)) / (2.0 * h);
            assert!((dphi / TAU - c.frequency_hz(t)).abs() < 1e-4 * c.frequency_hz(t));
        }
    }

    #[test]
    fn starts_and_ends_at_rest_and_the_derivative_is_exact() {
        let c = chirp();
        assert_eq!(c.value(0.0), 0.0);
        assert!(c.value(20.0).abs() < 1e-12);
        assert!(c.derivative(0.0).abs() < 1e-12 && c.derivative(20.0).abs() < 1e-9);
        assert_eq!(c.value(-1.0), 0.0);
        assert_eq!(c.value(21.0), 0.0);
        let h = 1e-7;
        for t in [0.2, 3.0, 12.0, 18.0, 19.9] {
            let num = (c.value(t + h) - c.value(t - h)) / (2.0 * h);
            let d = c.derivative(t);
            assert!((num - d).abs() < 1e-5 * d.abs().max(1.0), "t {t}: {num} vs {d}");
        }
    }

    #[test]
    fn the_envelope_limits_the_acceleration() {
        let c = chirp();
        let limit = c.amplitude * (TAU * 20.0f64).powi(2);
        let peak = c.peak_acceleration();
        // Derivatives of the envelope add a little near the corner.
        assert!(peak < 1.15 * limit, "{peak} vs {limit}");
        assert!(peak > 0.8 * limit);
        assert!((corner_for_acceleration(2.0, limit) - 20.0).abs() < 1e-9);
        let free = LogChirp { corner_hz: None, ..c };
        assert!(free.peak_acceleration() > 50.0 * limit);
        assert!((c.amplitude_at(5.0) - 2.0).abs() < 1e-12);
        // At 40 Hz, twice the corner: a quarter of the amplitude.
        let t40 = c.duration_s * (40.0f64 / 0.1).ln() / (200.0f64 / 0.1).ln();
        assert!((c.amplitude_at(t40) - 0.5).abs() < 1e-9);
    }
}
