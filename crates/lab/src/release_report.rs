//! The files of a release test: the figure, the raw data and the report.

use std::path::Path;

use vsj_bus::{SensorSample, SimTruth};
use vsj_ident::plot::{Figure, release_panel, render};
use vsj_ident::table::Table;

use crate::LabError;
use crate::files::{command_line, pct, timestamp, where_run, write_table};
use crate::release::{ReleaseRun, ReportContext};

/// `release.png` (from 0.1 s before the release) and `release.csv` (every recorded sample).
pub(crate) fn write_release_files(run: &ReleaseRun, dir: &Path, title: &str) -> Result<(), LabError> {
    let t = run.times();
    let s = &run.rec.sensors;
    let fitted: Vec<f64> = t
        .iter()
        .enumerate()
        .map(|(i, &ti)| {
            if i >= run.start {
                run.fit.model.eval(ti)
            } else {
                f64::NAN
            }
        })
        .collect();
    // The figure: from 0.1 s before the release.
    let from = t.iter().position(|&x| x >= -0.1).unwrap_or(0);
    let theta: Vec<f64> = s.iter().map(|s| s.theta_j).collect();
    let panel = release_panel(title, &t[from..run.end], &theta[from..run.end], &fitted[from..run.end]);
    render(
        &Figure {
            caption: String::new(),
            grid: (1, 1),
            size: (1000, 620),
            panels: vec![panel],
        },
        &dir.join("release.png"),
    )
    .map_err(LabError::ident("release.png"))?;
    // Raw data, with the truth of the same frame on the simulator.
    let truth_of = |f: fn(&SimTruth) -> f64| -> Vec<f64> {
        let mut j = 0;
        s.iter()
            .map(|x| {
                while j < run.rec.truths.len() && run.rec.truths[j].seq < x.seq {
                    j += 1;
                }
                run.rec.truths.get(j).filter(|t| t.seq == x.seq).map_or(f64::NAN, f)
            })
            .collect()
    };
    let col = |f: fn(&SensorSample) -> f64| -> Vec<f64> { s.iter().map(f).collect() };
    let in_window = (0..s.len()).map(|i| f64::from(u8::from((run.start..run.end).contains(&i))));
    let mut table = Table::new()
        .column("t_since_release", "s", t.iter().copied())
        .column("seq", "1", s.iter().map(|x| x.seq as f64))
        .column("theta_j", "rad", col(|x| x.theta_j))
        .column("omega_j", "rad/s", col(|x| x.omega_j))
        .column("theta_a", "rad", col(|x| x.theta_a))
        .column("theta_b", "rad", col(|x| x.theta_b))
        .column("force_a", "N", col(|x| x.force_a))
        .column("force_b", "N", col(|x| x.force_b))
        .column("tau_e_commanded", "N m", run.rec.tau_cmd.iter().copied())
        .column("fitted", "rad", fitted)
        .column("in_fit_window", "1", in_window);
    if run.simulator {
        table = table
            .column("truth_theta_j", "rad", truth_of(|t| t.theta_j))
            .column("truth_stiffness", "N m/rad", truth_of(|t| t.stiffness))
            .column("truth_damping", "N m s/rad", truth_of(|t| t.damping))
            .column("truth_tau_e", "N m", truth_of(|t| t.tau_e));
    }
    write_table(&dir.join("release.csv"), &table)
}

/// The markdown table of one release test.
pub(crate) fn release_table_md(run: &ReleaseRun) -> String {
    let p = &run.params;
    let mut md = String::new();
    let truth = |v: Option<f64>, got: f64, digits: usize| match v {
        Some(t) => format!("{t:.digits$} | {:+.2} %", pct(got, t)),
        None => "– | –".into(),
    };
    md += "| quantity | identified | simulator truth | error |\n|---|---|---|---|\n";
    md += &format!(
        "| k_j (N m/rad) | {:.4} ± {:.1e} | {} |\n",
        p.stiffness,
        p.std_stiffness,
        truth(run.truth_k, p.stiffness, 4)
    );
    md += &format!(
        "| b_j (N m s/rad) | {:.5} ± {:.1e} | {} |\n",
        p.damping,
        p.std_damping,
        truth(run.truth_b, p.damping, 5)
    );
    md += &format!(
        "| ω_n (rad/s) | {:.3} | | |\n| f_n (Hz) | {:.3} | | |\n| δ | {:.4} | | |\n",
        p.omega_n,
        p.natural_hz(),
        p.delta
    );
    md += &format!(
        "| K = 1/k_j (rad/(N m)) | {:.5} | | |\n| J_j (kg m², rig file) | {:.3e} | | |\n",
        p.gain, p.inertia
    );
    md += &format!("| commanded k_j* (N m/rad) | {} | | |\n", run.commanded);
    md
}

pub(crate) fn release_quality_md(run: &ReleaseRun) -> String {
    let f = &run.fit;
    format!(
        "Fit: {} samples over {:.2} s from the release (deflection there {:.2} deg), damped sinusoid \
         `A e^(-δ ω_n t) cos(ω_d t + φ) + c` by Levenberg-Marquardt: RMS residual {:.4} deg, R² = {:.6}, \
         equilibrium offset c = {:.3} deg, {} iterations. The ± are formal standard errors \
         (white independent residuals assumed; quantisation makes them optimistic).\n",
        f.samples,
        (run.rec.sensors[run.end - 1].rig_time_us - run.rec.sensors[run.start].rig_time_us) as f64 * 1e-6,
        run.deflection.to_degrees(),
        f.rms_residual.to_degrees(),
        f.r_squared,
        f.model.offset.to_degrees(),
        f.iterations
    )
}

/// The report of one release test, `report.md`.
pub(crate) fn release_report(run: &ReleaseRun, ctx: &ReportContext<'_>, dir: &Path) -> String {
    let from = ctx.from.map_or(String::new(), |f| {
        format!(
            " Re-analysed from the recording `{}` (the samples the live experiment saw, the same analysis).",
            f.display()
        )
    });
    format!(
        "# Release test at {k} N m/rad\n\n\
         Command: `{cmd}` — instance `{inst}`, rig `{rig}` ({desc}), {where_}, {ts} UTC.{from}\n\n\
         Procedure (paper sec. V): the joint is held at θ_j = 0 with the commanded stiffness; {how}; \
         the free response is recorded at 1 kHz from the vsj-io sensor samples and eq. (19), \
         J θ'' + b θ' + k θ = 0 about an equilibrium offset, is fitted to it; eq. (21) gives \
         k_j = J ω_n², b_j = 2 J δ ω_n, K = 1/k_j with J_j from the rig file.{truth_note}\n\n\
         {table}\n{quality}\n![release test](release.png)\n\n\
         Files: `release.png` (measured and fitted response, like Fig. 6), `release.csv` (every \
         recorded sample from the deflection on; columns with units in the header, `in_fit_window` \
         marks the fitted samples), `result.json` (the numbers, SI). Directory: `{dir}`.\n",
        k = run.commanded,
        cmd = command_line(),
        inst = ctx.instance,
        rig = ctx.rig.name,
        desc = ctx.rig.description,
        where_ = where_run(run.simulator),
        ts = timestamp(),
        how = if run.simulator {
            "an external torque k·deflection is ramped onto the link over 0.5 s (corrected once to reach the \
             deflection), held until the link is still, and set to zero at once (the release)"
        } else {
            "the operator deflects the link by hand and lets go; the release is detected from the joint \
             moving back toward rest after being held away"
        },
        truth_note = if run.simulator {
            " The simulator's truth (small-signal stiffness S_j and damping b_j) is averaged over the fitted window."
        } else {
            ""
        },
        table = release_table_md(run),
        quality = release_quality_md(run),
        dir = dir.display()
    )
}
