//! The analysis of a chirp experiment (paper Fig. 7 and 8), apart from how the record was
//! taken: the frequency response of the reference each cycle used to the response, the
//! second-order low-pass fit, the measured -3 dB crossing, the gain at a frequency, and
//! for the joint the comparison with eq. (18) for identified `k_j`, `b_j`.

use crate::IdentError;
use crate::freq::{FrOptions, FrequencyResponse, Spectrum, frequency_response, spectrum};
use crate::lowpass::{LowpassFit, LowpassOptions, SecondOrder, fit_lowpass, measured_cutoff_hz};
use crate::release::JointParams;
use crate::table::Table;

/// Everything measured from one chirp record.
#[derive(Debug, Clone)]
pub struct SweepAnalysis {
    /// The frequency-response options used (band, bands per decade, validity limits).
    pub options: FrOptions,
    /// `H(f) = Y/U` by bands.
    pub fr: FrequencyResponse,
    /// The low-pass fit to `fr`.
    pub fit: LowpassFit,
    /// Where the valid bands cross -3 dB, Hz (`None`: not inside the band).
    pub measured_cutoff_hz: Option<f64>,
    /// The spectrum of the input `u`.
    pub u_spectrum: Spectrum,
    /// The spectrum of the response `y`.
    pub y_spectrum: Spectrum,
    /// The comparison with eq. (18), when joint parameters were given.
    pub eq18: Option<Eq18Comparison>,
}

/// The measured joint response against eq. (18) with identified parameters.
#[derive(Debug, Clone)]
pub struct Eq18Comparison {
    /// The parameters (from a release test).
    pub params: JointParams,
    /// Eq. (18) normalised to unit static gain.
    pub model: SecondOrder,
    /// The comparison covers the valid bands up to twice the natural frequency, Hz.
    pub compared_up_to_hz: f64,
    /// The largest |measured - eq. (18)| there, dB.
    pub max_deviation_db: f64,
    /// The RMS of the deviation there, dB.
    pub rms_deviation_db: f64,
    /// How many bands were compared.
    pub bands_compared: usize,
    /// Whether every compared band is within 1 dB and the valid bands reach 0.95 of
    /// `compared_up_to_hz`.
    pub within_1_db: bool,
}

/// Analyses a record sampled every `dt_s` s: `u` is the input each cycle really used and
/// `y` the response, on a gap-free grid; `band_hz` the swept band. `joint`, when given,
/// adds the comparison with eq. (18).
pub fn analyse_sweep(
    u: &[f64],
    y: &[f64],
    dt_s: f64,
    band_hz: (f64, f64),
    joint: Option<&JointParams>,
) -> Result<SweepAnalysis, IdentError> {
    let options = FrOptions {
        band_hz,
        ..FrOptions::default()
    };
    let fr = frequency_response(u, y, dt_s, &options)?;
    let fit = fit_lowpass(&fr, &LowpassOptions::default())?;
    let eq18 = joint.map(|p| compare_eq18(&fr, p));
    Ok(SweepAnalysis {
        measured_cutoff_hz: measured_cutoff_hz(&fr, 0.0),
        u_spectrum: spectrum(u, dt_s),
        y_spectrum: spectrum(y, dt_s),
        options,
        fr,
        fit,
        eq18,
    })
}

/// `fr`'s valid bands against eq. (18) with `p`, up to twice its natural frequency.
pub fn compare_eq18(fr: &FrequencyResponse, p: &JointParams) -> Eq18Comparison {
    let model = SecondOrder::eq18_normalised(p);
    let up_to = 2.0 * p.natural_hz();
    let dev: Vec<f64> = fr
        .valid()
        .filter(|q| q.freq_hz <= up_to)
        .map(|q| q.magnitude_db() - model.magnitude_db(q.freq_hz))
        .collect();
    let max = dev.iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
    let rms = (dev.iter().map(|v| v * v).sum::<f64>() / dev.len().max(1) as f64).sqrt();
    Eq18Comparison {
        params: *p,
        model,
        compared_up_to_hz: up_to,
        max_deviation_db: max,
        rms_deviation_db: rms,
        bands_compared: dev.len(),
        within_1_db: !dev.is_empty() && max <= 1.0 && fr.valid().any(|q| q.freq_hz >= 0.95 * up_to),
    }
}

impl SweepAnalysis {
    /// The measured magnitude at `f_hz`, dB, interpolated (in log frequency) between the
    /// valid bands around it; `None` where no valid bands enclose it.
    pub fn magnitude_db_at(&self, f_hz: f64) -> Option<f64> {
        magnitude_db_at(&self.fr, f_hz)
    }

    /// Every band: frequency, magnitude, unwrapped phase, coherence, random error,
    /// validity, DFT bins, the fit and eq. (18) there (`frequency_response.csv`).
    pub fn bands_table(&self) -> Table {
        let p = &self.fr.points;
        let fit = &self.fit.model;
        let eq18 = self.eq18.as_ref().map(|e| e.model);
        Table::new()
            .column("frequency", "Hz", p.iter().map(|q| q.freq_hz))
            .column("magnitude", "dB", p.iter().map(|q| q.magnitude_db()))
            .column("phase", "deg", self.fr.phase_deg_unwrapped())
            .column("coherence", "1", p.iter().map(|q| q.coherence))
            .column("relative_error", "1", p.iter().map(|q| q.relative_error))
            .column("valid", "1", p.iter().map(|q| f64::from(u8::from(q.valid))))
            .column("bins", "1", p.iter().map(|q| q.bins as f64))
            .column("fit_magnitude", "dB", p.iter().map(|q| fit.magnitude_db(q.freq_hz)))
            .column("fit_phase", "deg", p.iter().map(|q| fit.phase_deg(q.freq_hz)))
            .column(
                "eq18_magnitude",
                "dB",
                p.iter().map(|q| eq18.map_or(f64::NAN, |m| m.magnitude_db(q.freq_hz))),
            )
    }
}

/// The measured magnitude at `f_hz`, dB, interpolated in log frequency between the valid
/// bands of `fr` around it.
pub fn magnitude_db_at(fr: &FrequencyResponse, f_hz: f64) -> Option<f64> {
    let pts: Vec<(f64, f64)> = fr.valid().map(|p| (p.freq_hz, p.magnitude_db())).collect();
    pts.windows(2).find_map(|w| {
        let ((f0, m0), (f1, m1)) = (w[0], w[1]);
        (f0 <= f_hz && f_hz <= f1).then(|| {
            let u = (f_hz.ln() - f0.ln()) / (f1.ln() - f0.ln());
            m0 + u * (m1 - m0)
        })
    })
}

/// The peak of `|w_n^2 / (s^2 + 2 delta w_n s + w_n^2)|`: `1/(2 delta sqrt(1 - delta^2))`
/// below `delta = 1/sqrt(2)`, else 1.
pub fn resonance_gain(delta: f64) -> f64 {
    if delta > 0.0 && delta < std::f64::consts::FRAC_1_SQRT_2 {
        1.0 / (2.0 * delta * (1.0 - delta * delta).sqrt())
    } else {
        1.0
    }
}

/// Values `v` sampled at `seqs` (increasing sample numbers), on the gap-free grid
/// `seqs[0]..=seqs[last]`, missing samples linearly interpolated. Returns the grid values
/// and how many were filled in. `v` must be as long as `seqs`.
pub fn fill_gaps(seqs: &[u64], v: &[f64]) -> (Vec<f64>, usize) {
    let (Some(&first), Some(&last)) = (seqs.first(), seqs.last()) else {
        return (Vec::new(), 0);
    };
    let n = usize::try_from(last.saturating_sub(first) + 1).unwrap_or(0);
    let mut out = Vec::with_capacity(n);
    let mut filled = 0;
    for (i, (&seq, &value)) in seqs.iter().zip(v).enumerate() {
        out.push(value);
        if let (Some(&next), Some(&next_value)) = (seqs.get(i + 1), v.get(i + 1)) {
            let gap = next.saturating_sub(seq);
            for k in 1..gap {
                let u = k as f64 / gap as f64;
                out.push(value + u * (next_value - value));
                filled += 1;
            }
        }
    }
    (out, filled)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chirp::LogChirp;

    #[test]
    fn gaps_are_filled_linearly() {
        let (v, n) = fill_gaps(&[5, 6, 9, 10], &[0.0, 1.0, 4.0, 5.0]);
        assert_eq!(v, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(n, 2);
        assert_eq!(fill_gaps(&[], &[]).0, Vec::<f64>::new());
    }

    #[test]
    fn resonance_gain_is_the_peak_of_a_second_order() {
        assert!((resonance_gain(0.1) - 1.0 / (0.2 * 0.99f64.sqrt())).abs() < 1e-12);
        assert_eq!(resonance_gain(0.8), 1.0);
    }

    /// A chirp through eq. (18) itself: the analysis finds eq. (18) within a fraction of
    /// a dB, the fit's natural frequency, and the gain at the natural frequency near the
    /// resonance peak.
    #[test]
    fn a_chirp_through_eq18_matches_eq18() {
        let p = JointParams::from_physical(1.6e-3, 8.0, 0.02);
        let model = SecondOrder::eq18_normalised(&p);
        let dt = 1e-3;
        let chirp = LogChirp {
            f0_hz: 0.5,
            f1_hz: 60.0,
            duration_s: 20.0,
            amplitude: 0.01,
            corner_hz: None,
            fade_in_s: 0.5,
            fade_out_s: 0.25,
        };
        let n = 21_000;
        let u: Vec<f64> = (0..n).map(|i| chirp.value(i as f64 * dt - 0.3)).collect();
        // Simulate the second order by semi-implicit Euler at a fine step.
        let (w, d) = (model.omega_n, model.delta);
        let (mut x, mut v) = (0.0f64, 0.0f64);
        let sub = 20;
        let h = dt / f64::from(sub);
        let mut y = Vec::with_capacity(n);
        for &ui in &u {
            for _ in 0..sub {
                let a = w * w * (ui - x) - 2.0 * d * w * v;
                v += a * h;
                x += v * h;
            }
            y.push(x);
        }
        let a = analyse_sweep(&u, &y, dt, (0.5, 60.0), Some(&p)).expect("analysis");
        let e = a.eq18.as_ref().expect("eq. 18 compared");
        assert!(e.bands_compared > 10, "{e:?}");
        assert!(e.max_deviation_db < 1.0, "{e:?}");
        assert!((a.fit.model.natural_hz() - p.natural_hz()).abs() < 0.05 * p.natural_hz());
        let at_peak = a.magnitude_db_at(p.natural_hz()).expect("valid bands around f_n");
        assert!((at_peak - model.magnitude_db(p.natural_hz())).abs() < 1.0, "{at_peak}");
        assert_eq!(a.bands_table().rows(), a.fr.points.len());
    }
}
