//! The files of a sweep: figures, the record, the frequency response, the report.

use std::path::Path;

use vsj_ident::chirp::LogChirp;
use vsj_ident::plot::{SweepLabels, SweepPlotData, sweep_figures};
use vsj_ident::table::Table;

use crate::LabError;
use crate::files::{command_line, timestamp, where_run, write_json, write_table, write_text};
use crate::session::Lab;
use crate::sweep::{Eq18Result, MAX_DISTURBED_PER_1000, MOTOR_CHECK_HZ, Measured, SweepResult, SweepTarget};
use crate::sweep_run::SweepData;

/// What a sweep was set up to do.
pub(crate) struct SweepPlan {
    pub(crate) target: SweepTarget,
    pub(crate) chirp: LogChirp,
    /// Joint stiffness during the sweep, N m/rad.
    pub(crate) stiffness: f64,
    /// Torque the chirp's acceleration may use, N m.
    pub(crate) torque_budget: f64,
    /// How the amplitude was chosen (for the report).
    pub(crate) amplitude_note: String,
    /// Where eq. (18)'s parameters came from (joint sweep).
    pub(crate) model_source: Option<String>,
}

/// Writes the sweep's files into `dir` and returns its result.
pub(crate) fn write_sweep(lab: &Lab, plan: &SweepPlan, m: &Measured, dir: &Path) -> Result<SweepResult, LabError> {
    let (d, an, chirp, stiffness, torque_budget) =
        (&m.data, &m.analysis, &plan.chirp, plan.stiffness, plan.torque_budget);
    let (fr, fit, opts) = (&an.fr, &an.fit, &an.options);
    let measured_cutoff = an.measured_cutoff_hz;
    let kind = plan.target.name();
    let eq18 = an.eq18.as_ref().map(|e| Eq18Result {
        k_j: e.params.stiffness,
        b_j: e.params.damping,
        j_j: e.params.inertia,
        natural_hz: e.params.natural_hz(),
        delta: e.params.delta,
        source: plan.model_source.clone().unwrap_or_default(),
        compared_up_to_hz: e.compared_up_to_hz,
        max_deviation_db: e.max_deviation_db,
        rms_deviation_db: e.rms_deviation_db,
        bands_compared: e.bands_compared,
        within_1_db: e.within_1_db,
    });
    // Figures.
    let eq18_model = an.eq18.as_ref().map(|e| e.model);
    let labels = match plan.target {
        SweepTarget::Motor => SweepLabels {
            what: "Motor A response".into(),
            reference: "θ_A ref − base (rad)".into(),
            response: "θ_A − base (rad)".into(),
            unit: "rad".into(),
        },
        SweepTarget::Joint => SweepLabels {
            what: format!("Joint response at {stiffness} N m/rad"),
            reference: "θ_jd (deg)".into(),
            response: "θ_j (deg)".into(),
            unit: "deg".into(),
        },
    };
    let figures = sweep_figures(
        dir,
        "sweep",
        &labels,
        &SweepPlotData {
            t: &d.t,
            u: &d.u,
            y: &d.y,
            u_spectrum: &an.u_spectrum,
            y_spectrum: &an.y_spectrum,
            fr,
            fit: &fit.model,
            model: eq18_model
                .as_ref()
                .map(|m| (m, "eq. (18), identified k_j, b_j".to_string())),
            band_hz: (chirp.f0_hz, chirp.f1_hz),
            display_scale: if plan.target == SweepTarget::Joint {
                180.0 / std::f64::consts::PI
            } else {
                1.0
            },
        },
    )
    .map_err(LabError::ident("the sweep's figures"))?;
    // Raw data and the frequency response.
    let record = Table::new()
        .column("t", "s", d.t.iter().copied())
        .column("chirp", "rad", d.chirp.iter().copied())
        .column("reference_used", "rad", d.u.iter().copied())
        .column("response", "rad", d.y.iter().copied())
        .column("theta_a_ref", "rad", d.theta_a_ref.iter().copied())
        .column("theta_b_ref", "rad", d.theta_b_ref.iter().copied())
        .column("theta_a", "rad", d.theta_a.iter().copied())
        .column("theta_b", "rad", d.theta_b.iter().copied())
        .column("theta_j", "rad", d.theta_j.iter().copied())
        .column("torque_a", "N m", d.torque_a.iter().copied())
        .column("torque_b", "N m", d.torque_b.iter().copied())
        .column("torque_at_limit", "1", d.clamped.iter().copied())
        .column("io_hold", "1", d.held.iter().copied());
    write_table(&dir.join("sweep.csv"), &record)?;
    write_table(&dir.join("frequency_response.csv"), &an.bands_table())?;
    let clamped = d.torque_limit_cycles();
    let mut json = SweepResult {
        kind: "sweep",
        target: plan.target,
        out_dir: dir.display().to_string(),
        simulator: lab.sim,
        stiffness,
        from_hz: chirp.f0_hz,
        to_hz: chirp.f1_hz,
        seconds: chirp.duration_s,
        amplitude: chirp.amplitude,
        corner_hz: chirp.corner_hz.unwrap_or(f64::INFINITY),
        torque_budget,
        fit_natural_hz: fit.model.natural_hz(),
        fit_delta: fit.model.delta,
        fit_gain: fit.model.gain,
        fit_delay_s: fit.model.delay_s,
        fit_cutoff_hz: fit.model.cutoff_hz(),
        fit_rms_db: fit.rms_db,
        fit_rms_phase_deg: fit.rms_phase_deg,
        measured_cutoff_hz: measured_cutoff,
        gain_db_at_90_hz: if plan.target == SweepTarget::Motor {
            an.magnitude_db_at(MOTOR_CHECK_HZ)
        } else {
            None
        },
        valid_bands: fr.valid().count(),
        filled_samples: d.filled,
        torque_limit_cycles: clamped,
        peak_torque: d.torque_a.iter().chain(&d.torque_b).fold(0.0f64, |m, t| m.max(t.abs())),
        unanswered_cycles: d.unanswered,
        stale_reference_cycles: d.stale,
        ambiguous_reference_cycles: d.ambiguous,
        hold_cycles: d.hold,
        disturbed_cycles: d.disturbed_cycles(),
        record_cycles: d.t.len(),
        disturbed: m.disturbed,
        attempts: m.attempts,
        eq18: eq18.clone(),
        summary: String::new(),
    };
    write_json(&dir.join("result.json"), &json)?;
    // The report.
    let mut md = format!(
        "# Sweep of the {what}\n\nCommand: `{cmd}` — instance `{inst}`, rig `{rig}` ({desc}), {where_}, {ts} UTC.\n\n",
        what = if plan.target == SweepTarget::Motor {
            "motor A position loop (Fig. 7)"
        } else {
            "joint (Fig. 8)"
        },
        cmd = command_line(),
        inst = lab.instance,
        rig = lab.rig.name,
        desc = lab.rig.description,
        where_ = where_run(lab.sim),
        ts = timestamp()
    );
    md += &format!(
        "Input: a logarithmic chirp {} → {} Hz over {} s, amplitude {:.4} rad ({:.2} deg) up to {:.2} Hz and \
         falling as 1/f² above (peak acceleration held to what a torque budget of {:.3} N m allows: the \
         motor torque limit is {} N m), with raised-cosine fades, 0.3 s of rest before and 0.7 s after; \
         stiffness {stiffness:.3} N m/rad.{} {}\n\n",
        chirp.f0_hz,
        chirp.f1_hz,
        chirp.duration_s,
        chirp.amplitude,
        chirp.amplitude.to_degrees(),
        chirp.corner_hz.unwrap_or(f64::INFINITY),
        torque_budget,
        lab.rig.motor.torque_max_nm,
        plan.amplitude_note,
        if plan.target == SweepTarget::Motor {
            "The experiment publishes motor A's position reference (motor B held at its reference) with the \
             chirp's velocity and the model's static load torque as feed-forward, as the inverter does; each \
             cycle's reference goes out once the controller has answered the cycle before, so it is used in \
             exactly its cycle. The response is the measured motor A angle."
        } else {
            "The experiment publishes the motor references of the exact static inversion of the chirp \
             θ_jd(t) at the fixed stiffness, with their velocities and the static load torques as \
             feed-forward; each cycle's reference goes out once the controller has answered the cycle \
             before. The response is the measured joint angle."
        }
    );
    md += &format!(
        "Estimate: H(f) = Y/U from one DFT of the whole record ({:.2} s, {:.3} Hz resolution), averaged \
         (H1) in {} log-spaced bands per decade; a band is used where it lies in the swept band, its \
         coherence γ² is at least {} and the random error of its estimate, sqrt((1 − γ²)/(2 n γ²)) for n DFT \
         bins, is at most {} %. {} of {} bands valid; {} samples were missing and interpolated; the \
         motor torque was at its limit in {} cycles{}; vsj-io held or lost the controller in {} cycles; \
         the controller's answer was not seen within 0.7 ms in {} cycles. The input U is the reference \
         each cycle really used (from the time stamps of the references and of the controller's commands): \
         {} cycles used the previous cycle's reference because the experiment was late, {} were \
         ambiguous.\n\n",
        fr.record_s,
        fr.resolution_hz,
        opts.bands_per_decade,
        opts.min_coherence,
        100.0 * opts.max_relative_error,
        fr.valid().count(),
        fr.points.len(),
        d.filled,
        clamped,
        if clamped > 0 {
            " (the loop saturated there: the response is not linear; lower --amplitude or --torque-share)"
        } else {
            ""
        },
        d.hold,
        d.unanswered,
        d.stale,
        d.ambiguous
    );
    if m.attempts > 1 {
        md += &format!(
            "{} sweeps were run: a record with more than {MAX_DISTURBED_PER_1000} of 1000 cycles disturbed \
             (held, at the torque limit or unanswered: a busy or stalled host), or a disturbed one without \
             its result, is measured again; the best record is analysed ({} disturbed cycles).\n\n",
            m.attempts,
            d.disturbed_cycles()
        );
    }
    let disturbed = disturbance(d, clamped);
    if let Some(w) = &disturbed {
        md += &format!("**Warning: {w}.**\n\n");
    }
    md += "| quantity | value |\n|---|---|\n";
    md += &format!(
        "| fitted low-pass g ω_n²/(s² + 2δω_n s + ω_n²) e^(−sτ) | f_n {:.2} Hz, δ {:.3}, g {:.4}, τ {:.3} ms |\n",
        fit.model.natural_hz(),
        fit.model.delta,
        fit.model.gain,
        fit.model.delay_s * 1e3
    );
    md += &format!("| cut-off of the fit (−3 dB) | **{:.1} Hz** |\n", fit.model.cutoff_hz());
    md += &format!(
        "| measured −3 dB crossing | {} |\n",
        measured_cutoff.map_or(format!("not reached up to {} Hz", chirp.f1_hz), |f| format!(
            "{f:.1} Hz"
        ))
    );
    md += &format!(
        "| fit misfit (RMS) | {:.3} dB, {:.2} deg over {} bands |\n",
        fit.rms_db, fit.rms_phase_deg, fit.bands
    );
    if let Some(g) = json.gain_db_at_90_hz {
        md += &format!("| measured gain at {MOTOR_CHECK_HZ} Hz | {g:.2} dB |\n");
    }
    if let Some(e) = &eq18 {
        md += &format!(
            "| eq. (18) with k_j {:.3} N m/rad, b_j {:.4} N m s/rad ({}) | f_n {:.2} Hz, δ {:.3} |\n",
            e.k_j, e.b_j, e.source, e.natural_hz, e.delta
        );
        md += &format!(
            "| measured − eq. (18) up to 2 f_n = {:.1} Hz | max {:.2} dB, RMS {:.2} dB over {} bands: {} |\n",
            e.compared_up_to_hz,
            e.max_deviation_db,
            e.rms_deviation_db,
            e.bands_compared,
            if e.within_1_db {
                "within 1 dB"
            } else {
                "NOT within 1 dB"
            }
        );
    }
    md += &format!(
        "\n![time response]({})\n\n![spectra]({})\n\n![Bode plot]({})\n\n",
        figures[0], figures[1], figures[2]
    );
    md += "Files: `sweep_time.png` (reference and response, Fig. 7a/8a), `sweep_spectra.png` (their spectra, \
           Fig. 7b/8b), `sweep_bode.png` (Bode plot with the fit, Fig. 7c/8c), `sweep.csv` (the record, 1 kHz), \
           `frequency_response.csv` (every band), `timing.csv` (per cycle: when the sample arrived, when the \
           controller answered, when the reference meant for the cycle became visible; seconds from the first \
           sample), `result.json`.\n";
    write_text(&dir.join("report.md"), &md)?;
    json.summary = {
        let mut s = format!(
            "{kind} sweep {}..{} Hz: 2nd-order fit f_n {:.2} Hz, delta {:.3}, gain {:.4}, delay {:.3} ms, cut-off {:.1} Hz; measured -3 dB {}",
            chirp.f0_hz,
            chirp.f1_hz,
            fit.model.natural_hz(),
            fit.model.delta,
            fit.model.gain,
            fit.model.delay_s * 1e3,
            fit.model.cutoff_hz(),
            measured_cutoff.map_or(format!("not reached up to {} Hz", chirp.f1_hz), |f| format!(
                "at {f:.1} Hz"
            ))
        );
        if let Some(g) = json.gain_db_at_90_hz {
            s += &format!("; {g:.2} dB at 90 Hz");
        }
        if let Some(e) = &eq18 {
            s += &format!(
                "; vs eq. (18) (f_n {:.2} Hz, delta {:.3}) up to {:.1} Hz: max {:.2} dB ({})",
                e.natural_hz,
                e.delta,
                e.compared_up_to_hz,
                e.max_deviation_db,
                if e.within_1_db {
                    "within 1 dB"
                } else {
                    "NOT within 1 dB"
                }
            );
        }
        if let Some(w) = &disturbed {
            s += &format!("\nwarning: {w}");
        }
        s
    };
    Ok(json)
}

/// Why a sweep's record may not show the linear loop, if it may not.
fn disturbance(d: &SweepData, at_limit: usize) -> Option<String> {
    let n = d.t.len().max(1);
    let mut why = Vec::new();
    if d.hold > 0 {
        why.push(format!("vsj-io held the motors (controller late) in {} cycles", d.hold));
    }
    if at_limit > 0 {
        why.push(format!("the motor torque was at its limit in {at_limit} cycles"));
    }
    if d.unanswered > 0 {
        why.push(format!(
            "the controller's answer was not seen in time in {} cycles",
            d.unanswered
        ));
    }
    if d.stale * 100 > n {
        why.push(format!(
            "{} % of the cycles used a stale reference",
            (100 * d.stale).div_ceil(n)
        ));
    }
    (!why.is_empty()).then(|| {
        format!(
            "{}; the record is not all linear response (a loaded machine delays the loop and this \
             experiment: repeat when it is quieter; see docs/identification.md)",
            why.join(", ")
        )
    })
}
