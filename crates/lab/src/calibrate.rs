//! `vsj calibrate`: release tests at several stiffnesses on a live instance, the rig
//! model's parameters fitted to them (`vsj_ident::calibration`), and a calibrated rig
//! file written next to a report.
//!
//! The experiments are the release tests of Table I (each stays at `theta_j = 0`, inside
//! the envelope and the torque limits; Ctrl-C leaves the joint held). From every test's
//! free response the fit takes `k_j`, `b_j` and, sample by sample, the measured string
//! forces against the rig file's model at the measured angles.

use std::path::{Path, PathBuf};

use serde::Serialize;
use vsj_ident::calibration::{CalibrationFit, CalibrationTest, Fitted, Nominal, Thresholds, fit};
use vsj_model::{JointDamping, RigParams};

use crate::LabError;
use crate::files::{command_line, timestamp, where_run, write_json, write_text};
use crate::progress::Progress;
use crate::release::{ReleaseOptions, ReleaseResult, ReleaseRun, run_release, run_release_on_lab_model, write_release};
use crate::session::Lab;

/// What `vsj calibrate` does.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrateOptions {
    /// Commanded stiffnesses of the release tests, N m/rad (at least 3 for damping and
    /// the force sensors).
    pub stiffnesses: Vec<f64>,
    /// Each release test's options.
    pub release: ReleaseOptions,
    /// The rig file the stack runs on (read, never written unless it is also `out`).
    pub rig_file: PathBuf,
    /// Where to write the calibrated rig file.
    pub out: PathBuf,
    /// Overwrite `out` if it exists (required when it is the input).
    pub overwrite: bool,
    /// After the fit, run the release tests again with the motors where the calibrated
    /// file puts them, and report that Table I too.
    pub verify: bool,
}

/// The result, as written to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CalibrateResult {
    /// `"calibrate"`.
    pub kind: &'static str,
    /// The report's directory.
    pub out_dir: String,
    /// Whether it ran on the simulator.
    pub simulator: bool,
    /// The rig file the stack ran on.
    pub rig_in: String,
    /// The calibrated rig file written.
    pub rig_out: String,
    /// The fitted parameters.
    pub fit: CalibrationFit,
    /// The release tests, on the input rig file.
    pub tests: Vec<ReleaseResult>,
    /// The model's stiffness at each test's angles, with the rig file's and with the
    /// calibrated parameters, N m/rad (the Table I of after, predicted; `verify`
    /// measures it).
    pub predicted_after: Vec<f64>,
    /// With `verify`: the release tests again, with the motors held at the calibrated
    /// model's angles for each commanded stiffness (empty without).
    pub verified: Vec<ReleaseResult>,
    /// Report as markdown.
    #[serde(skip)]
    pub markdown: String,
}

/// Runs the tests, fits, writes `out` and the report into `dir`.
///
/// # Errors
/// Bad options (fewer than 2 stiffnesses, `out` exists without `overwrite`), a failed
/// release test, the bus or a file.
pub fn calibrate(lab: &mut Lab, opts: &CalibrateOptions, dir: &Path) -> Result<CalibrateResult, LabError> {
    if opts.stiffnesses.len() < 2 {
        return Err(LabError::BadOptions(
            "calibration needs release tests at 2 or more stiffnesses (3 or more for damping and the force sensors)"
                .into(),
        ));
    }
    if opts.out.exists() && !opts.overwrite {
        return Err(LabError::BadOptions(format!(
            "{} exists: choose another --out, or --overwrite",
            opts.out.display()
        )));
    }
    let rig_text = std::fs::read_to_string(&opts.rig_file).map_err(LabError::file(&opts.rig_file))?;
    std::fs::create_dir_all(dir).map_err(LabError::file(dir))?;
    let mut results = Vec::new();
    let mut tests = Vec::new();
    let n = opts.stiffnesses.len();
    for (i, &k) in opts.stiffnesses.iter().enumerate() {
        let mut progress = Progress::new(format!("calibrate {}/{n}: release {k} N m/rad", i + 1));
        let run = run_release(lab, k, &opts.release, &mut progress)?;
        drop(progress);
        let sub = dir.join(format!("k{k}"));
        let result = write_release(lab, &run, &sub, &format!("Calibration test {}: {k} N m/rad", i + 1))?;
        tests.push(test_of(&lab.rig, &run, &result));
        results.push(result);
    }
    let (b0, per_newton) = match lab.rig.damping {
        JointDamping::Tension { b0_nms, per_newton_nms } => (b0_nms, per_newton_nms),
        JointDamping::Constant { b_nms } => (b_nms, 0.0),
        JointDamping::None => (0.0, 0.0),
    };
    let nominal = Nominal {
        string_stiffness_n: lab.rig.strings.stiffness_n,
        b0_nms: b0,
        per_newton_nms: per_newton,
    };
    let fitted = fit(&tests, &nominal, &Thresholds::default());
    let scale = fitted.string_stiffness_n.value / nominal.string_stiffness_n;
    let predicted_after: Vec<f64> = tests.iter().map(|t| t.model_stiffness * scale).collect();
    let text = calibrated_rig_text(&rig_text, &lab.rig, &fitted, &opts.rig_file, lab.sim)?;
    // The new file must load, and say what was fitted.
    let params = RigParams::from_toml_str(&text, &opts.out).map_err(|e| LabError::BadFile {
        path: opts.out.display().to_string(),
        message: format!("the calibrated rig file does not load: {e}"),
    })?;
    debug_assert!((params.strings.stiffness_n - fitted.string_stiffness_n.value).abs() < 1e-6);
    if let Some(parent) = opts.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(LabError::file(parent))?;
    }
    write_text(&opts.out, &text)?;
    let mut verified = Vec::new();
    if opts.verify {
        // The calibrated file as loaded, as the stack would load it.
        lab.use_rig(params);
        for (i, &k) in opts.stiffnesses.iter().enumerate() {
            let mut progress = Progress::new(format!("verify {}/{n}: release {k} N m/rad", i + 1));
            let run = run_release_on_lab_model(lab, k, &opts.release, &mut progress)?;
            drop(progress);
            let sub = dir.join("verify").join(format!("k{k}"));
            verified.push(write_release(
                lab,
                &run,
                &sub,
                &format!("Verification test {}: {k} N m/rad on the calibrated file", i + 1),
            )?);
        }
    }
    calibration_figure(&results, &predicted_after, &verified, &dir.join("calibration.png"))?;
    let markdown = report(lab, opts, &fitted, &results, &predicted_after, &verified);
    write_text(&dir.join("report.md"), &markdown)?;
    let result = CalibrateResult {
        kind: "calibrate",
        out_dir: dir.display().to_string(),
        simulator: lab.sim,
        rig_in: opts.rig_file.display().to_string(),
        rig_out: opts.out.display().to_string(),
        fit: fitted,
        tests: results,
        predicted_after,
        verified,
        markdown,
    };
    write_json(&dir.join("result.json"), &result)?;
    Ok(result)
}

/// A release test as the fit sees it: the model's view of its free response's samples.
fn test_of(rig: &RigParams, run: &ReleaseRun, r: &ReleaseResult) -> CalibrationTest {
    let joint = rig.joint();
    let samples = run.rec.sensors.get(run.start..run.end).unwrap_or_default();
    let mut stiffness = 0.0;
    let mut tension = 0.0;
    let mut force_a = Vec::with_capacity(samples.len());
    let mut force_b = Vec::with_capacity(samples.len());
    let mut n = 0usize;
    for s in samples.iter().filter(|s| s.readings_valid()) {
        let st = joint.state(s.theta_a, s.theta_b, s.theta_j);
        if !(st.a.taut && st.b.taut && st.stiffness.is_finite()) {
            continue;
        }
        stiffness += st.stiffness;
        tension += st.a.force + st.b.force;
        force_a.push((s.force_a, st.a.force));
        force_b.push((s.force_b, st.b.force));
        n += 1;
    }
    let mean = |x: f64| if n > 0 { x / n as f64 } else { f64::NAN };
    CalibrationTest {
        commanded: r.commanded_stiffness,
        k_j: r.k_j,
        k_j_std: r.k_j_std,
        b_j: r.b_j,
        b_j_std: r.b_j_std,
        model_stiffness: mean(stiffness),
        model_tension: mean(tension),
        force_a,
        force_b,
    }
}

/// The input rig file with the determined parameters replaced (its comments and layout
/// kept) and a header saying when and from what they were fitted.
fn calibrated_rig_text(
    text: &str,
    rig: &RigParams,
    f: &CalibrationFit,
    from: &Path,
    simulator: bool,
) -> Result<String, LabError> {
    let bad = |message: String| LabError::BadFile {
        path: from.display().to_string(),
        message,
    };
    let mut doc: toml_edit::DocumentMut = text.parse().map_err(|e| bad(format!("not TOML: {e}")))?;
    let mut set = |table: &str, key: &str, value: toml_edit::Value| -> Result<(), LabError> {
        let t = doc
            .get_mut(table)
            .and_then(toml_edit::Item::as_table_like_mut)
            .ok_or_else(|| bad(format!("no [{table}] table")))?;
        match t.get_mut(key).and_then(toml_edit::Item::as_value_mut) {
            Some(v) => {
                let decor = v.decor().clone();
                *v = value;
                *v.decor_mut() = decor;
            }
            None => {
                t.insert(key, toml_edit::Item::Value(value));
            }
        }
        Ok(())
    };
    // Paths in the rig file are relative to it: the new file may live elsewhere.
    let gains = rig.control.pid_gains_path(from);
    let gains = std::fs::canonicalize(&gains).unwrap_or(gains);
    if !Path::new(&rig.control.pid_gains).is_absolute() {
        set("control", "pid_gains", gains.display().to_string().into())?;
    }
    let mut changed = Vec::new();
    if f.string_stiffness_n.determined {
        set(
            "strings",
            "stiffness_n",
            round_sig(f.string_stiffness_n.value, 6).into(),
        )?;
        changed.push(line("strings.stiffness_n", &f.string_stiffness_n, "N"));
    }
    // The fitted damping is the tension model's; a rig file with another model keeps it.
    let tension_model = matches!(rig.damping, JointDamping::Tension { .. });
    if f.b0_nms.determined && tension_model {
        set("damping", "b0_nms", round_sig(f.b0_nms.value, 4).into())?;
        changed.push(line("damping.b0_nms", &f.b0_nms, "N m s/rad"));
    }
    if f.per_newton_nms.determined && tension_model {
        set("damping", "per_newton_nms", round_sig(f.per_newton_nms.value, 4).into())?;
        changed.push(line("damping.per_newton_nms", &f.per_newton_nms, "N m s/(rad N)"));
    }
    let cal = &rig.calibration;
    for (side, gain, offset, zero, old_gain) in [
        (
            "a",
            &f.force_a_gain,
            &f.force_a_offset_n,
            cal.force_a_zero_counts,
            cal.force_a_gain,
        ),
        (
            "b",
            &f.force_b_gain,
            &f.force_b_offset_n,
            cal.force_b_zero_counts,
            cal.force_b_gain,
        ),
    ] {
        if offset.determined {
            // measured = g F + o  =>  F = (raw - zero - o/scale) * scale / g.
            let shift = (offset.value / cal.force_newtons_per_count * old_gain).round();
            let new_zero = i64::from(zero) + shift as i64;
            set("calibration", &format!("force_{side}_zero_counts"), new_zero.into())?;
            changed.push(line(&format!("force sensor {side} offset"), offset, "N"));
        }
        if gain.determined {
            set(
                "calibration",
                &format!("force_{side}_gain"),
                round_sig(gain.value * old_gain, 5).into(),
            )?;
            changed.push(line(&format!("calibration.force_{side}_gain"), gain, ""));
        }
    }
    let mut header = format!(
        "# Calibrated by `vsj calibrate` at {} UTC {} from {}:\n#   {}\n",
        timestamp(),
        where_run(simulator),
        from.display(),
        command_line()
    );
    if changed.is_empty() {
        header.push_str("#   no parameter was determined by the data: the values are the input's\n");
    }
    for c in &changed {
        header.push_str(&format!("#   {c}\n"));
    }
    let body = doc.to_string();
    Ok(format!("{header}{body}"))
}

fn line(name: &str, p: &Fitted, unit: &str) -> String {
    format!(
        "{name}: {} -> {} ± {} {unit} (95 %)",
        fmt_sig(p.nominal),
        fmt_sig(p.value),
        fmt_sig(p.ci95)
    )
    .trim_end()
    .to_string()
}

fn round_sig(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let m = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * m).round() / m
}

fn fmt_sig(v: f64) -> String {
    if v.is_finite() {
        format!("{}", round_sig(v, 4))
    } else {
        "-".into()
    }
}

/// `calibration.png`: Table I as a figure. Identified against commanded stiffness before
/// calibration, the calibrated model's prediction, and (with `--verify`) the measured
/// values after, beside the line identified = commanded; and each one's error in %.
fn calibration_figure(
    tests: &[ReleaseResult],
    predicted_after: &[f64],
    verified: &[ReleaseResult],
    path: &Path,
) -> Result<(), LabError> {
    use vsj_ident::plot::{FITTED, Figure, GREY, Legend, MEASURED, Panel, REFERENCE, Style, Trace, render};
    let commanded: Vec<f64> = tests.iter().map(|t| t.commanded_stiffness).collect();
    let (lo, hi) = commanded
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &c| (a.min(c), b.max(c)));
    // Points off the frame's edges.
    let pad = (0.08 * (hi - lo)).max(0.5);
    let (lo, hi) = (lo - pad, hi + pad);
    let identified =
        |rs: &[ReleaseResult]| -> Vec<(f64, f64)> { rs.iter().map(|r| (r.commanded_stiffness, r.k_j)).collect() };
    let off = |pts: &[(f64, f64)]| -> Vec<(f64, f64)> { pts.iter().map(|&(c, k)| (c, 100.0 * (k - c) / c)).collect() };
    let before = identified(tests);
    let predicted: Vec<(f64, f64)> = commanded.iter().copied().zip(predicted_after.iter().copied()).collect();
    let after = identified(verified);
    let mut table = vec![
        Trace::new("identified = commanded", vec![(lo, lo), (hi, hi)], GREY, Style::Dashed),
        Trace::new("before (rig file)", before.clone(), FITTED, Style::Markers),
    ];
    let mut errors = vec![
        Trace::new("", vec![(lo, 0.0), (hi, 0.0)], GREY, Style::Dashed),
        Trace::new("before (rig file)", off(&before), FITTED, Style::Markers),
    ];
    if after.is_empty() {
        table.push(Trace::new(
            "model after calibration (predicted)",
            predicted,
            REFERENCE,
            Style::HollowMarkers,
        ));
    } else {
        table.push(Trace::new(
            "after, measured (--verify)",
            after.clone(),
            MEASURED,
            Style::Markers,
        ));
        errors.push(Trace::new(
            "after, measured (--verify)",
            off(&after),
            MEASURED,
            Style::Markers,
        ));
    }
    render(
        &Figure {
            caption: "Calibration: Table I before and after".into(),
            grid: (1, 2),
            size: (1300, 520),
            panels: vec![
                Panel {
                    title: "identified against commanded stiffness".into(),
                    x_label: "commanded stiffness (N m/rad)".into(),
                    y_label: "identified stiffness k_j (N m/rad)".into(),
                    traces: table,
                    x_range: Some((lo, hi)),
                    legend: Legend::UpperLeft,
                    ..Panel::default()
                },
                Panel {
                    title: "identified against commanded, off by".into(),
                    x_label: "commanded stiffness (N m/rad)".into(),
                    y_label: "(k_j - commanded) / commanded (%)".into(),
                    traces: errors,
                    x_range: Some((lo, hi)),
                    legend: Legend::UpperRight,
                    ..Panel::default()
                },
            ],
        },
        path,
    )
    .map_err(LabError::ident("calibration.png"))
}

fn report(
    lab: &Lab,
    opts: &CalibrateOptions,
    f: &CalibrationFit,
    tests: &[ReleaseResult],
    predicted_after: &[f64],
    verified: &[ReleaseResult],
) -> String {
    let mut o = String::new();
    o.push_str(&format!(
        "# Calibration of rig {} {}\n\nInstance `{}`, {} UTC. `{}`\n\nRig file in: `{}`; calibrated rig file: `{}`.\n\n",
        lab.rig.name,
        where_run(lab.sim),
        lab.instance,
        timestamp(),
        command_line(),
        opts.rig_file.display(),
        opts.out.display()
    ));
    o.push_str("## Parameters (95 % confidence intervals)\n\n| parameter | rig file | fitted | ± 95 % | determined |\n|---|---|---|---|---|\n");
    for (name, p) in [
        ("string stiffness K, N", &f.string_stiffness_n),
        ("damping b0, N m s/rad", &f.b0_nms),
        ("damping per newton, N m s/(rad N)", &f.per_newton_nms),
        ("force sensor A gain", &f.force_a_gain),
        ("force sensor A offset, N", &f.force_a_offset_n),
        ("force sensor B gain", &f.force_b_gain),
        ("force sensor B offset, N", &f.force_b_offset_n),
    ] {
        o.push_str(&format!(
            "| {name} | {} | {} | {} | {} |\n",
            fmt_sig(p.nominal),
            fmt_sig(p.value),
            fmt_sig(p.ci95),
            if p.determined { "yes" } else { "no: kept the rig file's" }
        ));
    }
    o.push_str(&format!(
        "| string length L0, m | {} | not fitted | - | no: kept the rig file's |\n",
        fmt_sig(lab.rig.strings.unloaded_length_m)
    ));
    o.push_str(&format!(
        "\nThe string lengths are not fitted: the release tests (all at `theta_j = 0`) fit `K` alone, and a \
         length error would show only as a stiffness ratio that changes with the motor angles (the reduced \
         chi-square below); measure the lengths on the rig.\n\nReduced chi-square of the stiffness ratio \
         over the tests: {:.2}.\n\n",
        f.k_chi2_reduced
    ));
    o.push_str("## Table I: commanded against identified\n\n| commanded, N m/rad | identified (rig file), N m/rad | off | model after calibration, N m/rad | off |");
    if lab.sim {
        o.push_str(" simulator truth |");
    }
    o.push_str("\n|---|---|---|---|---|");
    if lab.sim {
        o.push_str("---|");
    }
    o.push('\n');
    for (t, after) in tests.iter().zip(predicted_after) {
        o.push_str(&format!(
            "| {:.3} | {:.4} ± {:.4} | {:+.2} % | {:.4} | {:+.2} % |",
            t.commanded_stiffness,
            t.k_j,
            t.k_j_std,
            100.0 * (t.k_j - t.commanded_stiffness) / t.commanded_stiffness,
            after,
            100.0 * (t.k_j - after) / after,
        ));
        if lab.sim {
            o.push_str(&format!(
                " {} |",
                t.true_stiffness.map_or("-".into(), |v| format!("{v:.4}"))
            ));
        }
        o.push('\n');
    }
    o.push_str(
        "\n\"model after calibration\" is the calibrated model's stiffness at each test's motor angles: \
         what the identified value is compared with once the stack runs on the new file (which commands \
         other motor angles for the same stiffness).\n",
    );
    if verified.is_empty() {
        o.push_str(
            "\nNot verified: `vsj calibrate --verify` measures Table I after, or run the stack on the new \
             file (`vsj up --rig FILE`) and `vsj identify table`.\n",
        );
    } else {
        o.push_str(
            "\n## Table I after calibration, measured (`--verify`)\n\nThe same release tests, with the motors \
             held where the calibrated file puts them for each commanded stiffness (the stack kept running on \
             its own file; the experiment published those references in the inverter's place).\n\n\
             | commanded, N m/rad | identified, N m/rad | off | before calibration, off |",
        );
        if lab.sim {
            o.push_str(" simulator truth |");
        }
        o.push_str("\n|---|---|---|---|");
        if lab.sim {
            o.push_str("---|");
        }
        o.push('\n');
        for (v, t) in verified.iter().zip(tests) {
            o.push_str(&format!(
                "| {:.3} | {:.4} ± {:.4} | {:+.2} % | {:+.2} % |",
                v.commanded_stiffness,
                v.k_j,
                v.k_j_std,
                100.0 * (v.k_j - v.commanded_stiffness) / v.commanded_stiffness,
                100.0 * (t.k_j - t.commanded_stiffness) / t.commanded_stiffness,
            ));
            if lab.sim {
                o.push_str(&format!(
                    " {} |",
                    v.true_stiffness.map_or("-".into(), |x| format!("{x:.4}"))
                ));
            }
            o.push('\n');
        }
    }
    o.push_str(
        "\n![Table I before and after](calibration.png)\n\nEach test's report and plots are in its \
         `k<stiffness>` directory (the verification's in `verify/`).\n",
    );
    o
}
