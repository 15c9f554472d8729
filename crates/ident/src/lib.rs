//! System identification of the variable-stiffness joint (paper sec. V): pure numerics, no
//! bus, no real time.
//!
//! - [`release`]: the release test. A damped sinusoid `A e^(-delta w_n t) cos(w_d t + phi) + c`
//!   is fitted to the free response after release (Levenberg-Marquardt, started from zero
//!   crossings and peaks) and turned into the parameters of eq. (19):
//!   `k_j = J w_n^2`, `b_j = 2 J delta w_n`, `K = 1/k_j` (eq. 21). Also the detection of a
//!   release made by hand, and eq. (18)'s free response for given `J`, `k`, `b`.
//! - [`freq`]: spectra (rustfft) and the frequency response `H(f) = Y/U` of a chirp
//!   experiment, averaged over log-spaced bands, with a per-band coherence.
//! - [`lowpass`]: the fit of a second-order low-pass `g w_n^2/(s^2 + 2 delta w_n s + w_n^2)`
//!   (optionally times a pure delay) to a frequency response; its -3 dB cut-off; eq. (18).
//! - [`calibration`]: the rig model's parameters (string stiffness, damping, force
//!   sensors) from release tests at several stiffnesses, with confidence intervals.
//! - [`chirp`]: logarithmic sweeps with a torque-limited amplitude envelope.
//! - [`plot`]: the figures (the paper's Fig. 6, 7 and 8) as PNG files.
//! - [`table`]: named columns with units, written as CSV (the raw data) or markdown.
//! - [`sweep`]: the analysis of a chirp record: frequency response, low-pass fit, the
//!   gain at a frequency, and the comparison with eq. (18).
//!
//! Units are SI throughout: s, rad, rad/s, Hz only where a name says `_hz`.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod calibration;
pub mod chirp;
pub mod freq;
pub mod lowpass;
pub mod plot;
pub mod release;
pub mod sweep;
pub mod table;

pub use rustfft::num_complex::Complex64;

/// Why an identification step failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentError {
    /// Too few samples for the fit.
    #[error("too few samples: {got} (need at least {need})")]
    TooFewSamples {
        /// Samples given.
        got: usize,
        /// Samples needed.
        need: usize,
    },
    /// The inputs are malformed (lengths differ, not finite, not increasing).
    #[error("invalid input: {0}")]
    Invalid(String),
    /// The data show no oscillation to fit (no zero crossings above the noise).
    #[error("no oscillation in the data: {0}")]
    NoOscillation(String),
    /// The iteration did not produce a usable answer.
    #[error("the fit did not converge: {0}")]
    NoConvergence(String),
    /// A figure could not be drawn or written.
    #[error("plot {path}: {message}")]
    Plot {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

#[cfg(test)]
pub(crate) mod testutil {
    //! A deterministic Gaussian noise source for the tests (xorshift64* + Box-Muller).

    /// Gaussian noise with a fixed seed.
    pub struct Noise {
        state: u64,
        spare: Option<f64>,
    }

    impl Noise {
        pub fn new(seed: u64) -> Noise {
            Noise {
                state: seed.max(1),
                spare: None,
            }
        }

        fn uniform(&mut self) -> f64 {
            let mut x = self.state;
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            self.state = x;
            let v = x.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
            (v as f64 + 0.5) / (1u64 << 53) as f64
        }

        /// One sample of N(0, std^2).
        pub fn gauss(&mut self, std: f64) -> f64 {
            if let Some(s) = self.spare.take() {
                return s * std;
            }
            let (u1, u2) = (self.uniform(), self.uniform());
            let r = (-2.0 * u1.ln()).sqrt();
            let a = std::f64::consts::TAU * u2;
            self.spare = Some(r * a.sin());
            r * a.cos() * std
        }
    }
}
