//! Table I of the paper: release tests at several stiffnesses in a row, with Fig. 6 of
//! all of them.

use std::path::Path;

use serde::Serialize;
use vsj_ident::plot::{Figure, release_panel, render};
use vsj_ident::table::Table;

use crate::LabError;
use crate::files::{command_line, pct, timestamp, where_run, write_json, write_table, write_text};
use crate::progress::Progress;
use crate::release::{ReleaseOptions, ReleaseResult, ReleaseRun, run_release, write_release};
use crate::session::Lab;

/// Table I's result, as written to `result.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableResult {
    /// `"table"`.
    pub kind: &'static str,
    /// The directory of its files.
    pub out_dir: String,
    /// Whether it ran on the simulator.
    pub simulator: bool,
    /// One release test per commanded stiffness, in order.
    pub experiments: Vec<ReleaseResult>,
    /// Table I as markdown (one column per experiment, as in the paper).
    #[serde(skip)]
    pub markdown: String,
}

/// Runs a release test at each of `stiffnesses` (N m/rad) and writes `dir`: one
/// sub-directory `k<stiffness>` per test, `fig6.png`, `table.csv`, `report.md` and
/// `result.json`. `each` sees every test's result as it completes.
///
/// # Errors
/// No stiffness given, or as [`crate::release::release`].
pub fn table(
    lab: &mut Lab,
    stiffnesses: &[f64],
    opts: &ReleaseOptions,
    dir: &Path,
    mut each: impl FnMut(&ReleaseResult),
) -> Result<TableResult, LabError> {
    if stiffnesses.is_empty() {
        return Err(LabError::BadOptions("--stiffness needs at least one value".into()));
    }
    let mut runs = Vec::new();
    let n = stiffnesses.len();
    for (i, &k) in stiffnesses.iter().enumerate() {
        let mut progress = Progress::new(format!("table {}/{n}: release {k} N m/rad", i + 1));
        let run = run_release(lab, k, opts, &mut progress)?;
        drop(progress);
        let sub = dir.join(format!("k{k}"));
        let result = write_release(lab, &run, &sub, &format!("Exp. {}: {k} N m/rad", i + 1))?;
        each(&result);
        runs.push((run, sub, result));
    }
    // Fig. 6: all experiments.
    let panels = runs
        .iter()
        .enumerate()
        .map(|(i, (r, _, _))| {
            let t = r.times();
            let from = t.iter().position(|&x| x >= -0.05).unwrap_or(0);
            let theta: Vec<f64> = r.rec.sensors.iter().map(|s| s.theta_j).collect();
            let fitted: Vec<f64> = t
                .iter()
                .map(|&x| if x >= 0.0 { r.fit.model.eval(x) } else { f64::NAN })
                .collect();
            let end = r.end.min(r.start + 1000);
            release_panel(
                &format!(
                    "({}) k* {} N m/rad: k_j {:.2}, b_j {:.3}",
                    char::from(b'a' + u8::try_from(i % 26).unwrap_or(0)),
                    r.commanded,
                    r.params.stiffness,
                    r.params.damping
                ),
                &t[from..end],
                &theta[from..end],
                &fitted[from..end],
            )
        })
        .collect::<Vec<_>>();
    let cols = if n == 1 { 1 } else { 2 };
    let rows = n.div_ceil(cols);
    render(
        &Figure {
            caption: "Identification of the joint characteristics (release tests)".into(),
            grid: (rows, cols),
            size: (1300, u32::try_from(rows * 430 + 60).unwrap_or(1000)),
            panels,
        },
        &dir.join("fig6.png"),
    )
    .map_err(LabError::ident("fig6.png"))?;
    let table = table_text(&runs.iter().map(|(r, _, _)| r).collect::<Vec<_>>());
    let get = |f: &dyn Fn(&ReleaseRun) -> f64| -> Vec<f64> { runs.iter().map(|(r, _, _)| f(r)).collect() };
    let csv = Table::new()
        .column("commanded_stiffness", "N m/rad", get(&|r| r.commanded))
        .column("k_j", "N m/rad", get(&|r| r.params.stiffness))
        .column("k_j_std", "N m/rad", get(&|r| r.params.std_stiffness))
        .column("b_j", "N m s/rad", get(&|r| r.params.damping))
        .column("b_j_std", "N m s/rad", get(&|r| r.params.std_damping))
        .column("omega_n", "rad/s", get(&|r| r.params.omega_n))
        .column("delta", "1", get(&|r| r.params.delta))
        .column("true_stiffness", "N m/rad", get(&|r| r.truth_k.unwrap_or(f64::NAN)))
        .column("true_damping", "N m s/rad", get(&|r| r.truth_b.unwrap_or(f64::NAN)));
    write_table(&dir.join("table.csv"), &csv)?;
    let mut md = format!(
        "# Table I: release tests\n\nCommand: `{}` — instance `{}`, rig `{}` ({}), {}, {} UTC.\n\n\
         Each column is one release test (deflection {:.1} deg, {:.1} s of free response); see the \
         sub-directories for each test's report, figure and raw data.\n\n{table}\n![Fig. 6](fig6.png)\n\n",
        command_line(),
        lab.instance,
        lab.rig.name,
        lab.rig.description,
        where_run(lab.sim),
        timestamp(),
        opts.deflect.to_degrees(),
        opts.record_s
    );
    for (r, sub, _) in &runs {
        let name = sub
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        md += &format!(
            "- [{name}]({name}/report.md): fit RMS {:.4} deg, R² {:.6}\n",
            r.fit.rms_residual.to_degrees(),
            r.fit.r_squared
        );
    }
    md += "\nFiles: `fig6.png`, `table.csv`, `result.json`, and one directory per test.\n";
    write_text(&dir.join("report.md"), &md)?;
    let result = TableResult {
        kind: "table",
        out_dir: dir.display().to_string(),
        simulator: lab.sim,
        experiments: runs.into_iter().map(|(_, _, result)| result).collect(),
        markdown: table,
    };
    write_json(&dir.join("result.json"), &result)?;
    Ok(result)
}
/// Table I as markdown (one column per experiment, as in the paper).
fn table_text(runs: &[&ReleaseRun]) -> String {
    let mut s = String::from("| symbol | unit |");
    for i in 0..runs.len() {
        s += &format!(" Exp. {} |", i + 1);
    }
    s += "\n|---|---|";
    s += &"---|".repeat(runs.len());
    s += "\n";
    let row = |name: &str, unit: &str, f: &dyn Fn(&ReleaseRun) -> String| {
        let mut r = format!("| {name} | {unit} |");
        for run in runs {
            r += &format!(" {} |", f(run));
        }
        r + "\n"
    };
    s += &row("J_j", "kg m^2", &|r| format!("{:.3e}", r.params.inertia));
    s += &row("k_j*", "N m/rad", &|r| format!("{}", r.commanded));
    s += &row("k_j", "N m/rad", &|r| format!("{:.3}", r.params.stiffness));
    s += &row("b_j", "N m s/rad", &|r| format!("{:.4}", r.params.damping));
    s += &row("delta", "1", &|r| format!("{:.3}", r.params.delta));
    s += &row("f_n", "Hz", &|r| format!("{:.2}", r.params.natural_hz()));
    if runs.iter().all(|r| r.truth_k.is_some()) {
        let t = |v: Option<f64>| v.unwrap_or(f64::NAN);
        s += &row("k_j true (sim)", "N m/rad", &|r| format!("{:.3}", t(r.truth_k)));
        s += &row("k_j error", "%", &|r| {
            format!("{:+.2}", pct(r.params.stiffness, t(r.truth_k)))
        });
        s += &row("b_j true (sim)", "N m s/rad", &|r| format!("{:.4}", t(r.truth_b)));
        s += &row("b_j error", "%", &|r| {
            format!("{:+.2}", pct(r.params.damping, t(r.truth_b)))
        });
    }
    s
}
