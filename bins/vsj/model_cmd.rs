//! `vsj model`, `vsj invert`, `vsj envelope`, `vsj plot`: the static model on the command line.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::builder::PossibleValue;
use clap::{Args, Subcommand, ValueEnum};
use serde::Serialize;
use vsj_control::{ExactInverter, JointTarget, Method, PolyInverter};
use vsj_model::RigParams;

use crate::args::{Output, parse_angle, parse_finite};

#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// One actuator at a motor angle and transmission length.
    Tsa {
        /// Motor angle (twist), rad (or `deg`).
        #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
        theta: f64,
        /// Transmission length p, m.
        #[arg(long, value_parser = parse_finite, allow_hyphen_values = true)]
        p: f64,
    },
    /// The joint at given motor and joint angles.
    Joint {
        /// Motor A angle, rad (or `deg`).
        #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
        theta_a: f64,
        /// Motor B angle, rad (or `deg`).
        #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
        theta_b: f64,
        /// Joint angle, rad (or `deg`).
        #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
        theta_j: f64,
    },
}

/// `--method`: a [`Method`] as a command-line value (vsj-control does not depend on clap,
/// and the orphan rule keeps `ValueEnum` for its type out of this crate).
#[derive(Debug, Clone, Copy)]
pub struct MethodArg(pub Method);

impl ValueEnum for MethodArg {
    fn value_variants<'a>() -> &'a [Self] {
        &[MethodArg(Method::Exact), MethodArg(Method::Poly)]
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        let help = match self.0 {
            Method::Exact => "Exact: one cubic per request (model notes item 6)",
            Method::Poly => "The paper's polynomial fit of 1/sqrt(p^2 + r^2 theta^2)",
        };
        Some(PossibleValue::new(self.0.name()).help(help))
    }
}

#[derive(Debug, Args)]
pub struct InvertArgs {
    /// Desired joint angle, rad (or `deg`).
    #[arg(long, value_parser = parse_angle, allow_hyphen_values = true)]
    theta_j: f64,
    /// Desired joint stiffness, N m/rad.
    #[arg(long, value_parser = parse_finite, allow_hyphen_values = true)]
    stiffness: f64,
    /// External torque the joint must hold, N m.
    #[arg(long, value_parser = parse_finite, allow_hyphen_values = true, default_value_t = 0.0)]
    tau_e: f64,
    /// Inversion method.
    #[arg(long, value_enum, default_value_t = MethodArg(Method::Exact))]
    method: MethodArg,
    /// Total order of the polynomial (method poly).
    #[arg(long, default_value_t = 3)]
    order: usize,
}

#[derive(Debug, Args)]
pub struct EnvelopeArgs {
    /// Number of joint angles over the joint range.
    #[arg(long, default_value_t = 13)]
    points: usize,
}

#[derive(Debug, Subcommand)]
pub enum PlotCommand {
    /// PNGs of the paper's Fig. 2, 3, 4a, 4b and the polynomial method's error map.
    Figures {
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Total order of the polynomial for the error map.
        #[arg(long, default_value_t = 3)]
        order: usize,
        /// Grid cells per axis.
        #[arg(long, default_value_t = 120)]
        grid: usize,
    },
}

fn load(rig: &Path) -> anyhow::Result<RigParams> {
    Ok(RigParams::load(rig)?)
}

#[derive(Serialize)]
struct TsaOut {
    force: f64,
    torque: f64,
    stiffness: f64,
    taut: bool,
    length: f64,
    strain: f64,
    helix_angle: f64,
}

#[derive(Serialize)]
struct JointOut {
    tau_net: f64,
    stiffness: f64,
    force_a: f64,
    force_b: f64,
    taut_a: bool,
    taut_b: bool,
    torque_a: f64,
    torque_b: f64,
    p_a: f64,
    p_b: f64,
}

pub fn model(rig: &Path, cmd: &ModelCommand, out: Output) -> anyhow::Result<()> {
    let rig = load(rig)?;
    match *cmd {
        ModelCommand::Tsa { theta, p } => {
            let s = rig.strings.state(theta, p);
            let v = TsaOut {
                force: s.force,
                torque: s.torque,
                stiffness: s.stiffness,
                taut: s.taut,
                length: s.length,
                strain: s.strain,
                helix_angle: s.helix_angle,
            };
            out.emit(&v, || {
                format!(
                    "actuator at theta = {theta} rad, p = {p} m ({}):\n  force      {:.6} N\n  torque     {:.6} N m\n  stiffness  {:.3} N/m\n  strain     {:.4} %\n  helix      {:.2} deg\n",
                    if s.taut { "taut" } else { "slack" },
                    s.force,
                    s.torque,
                    s.stiffness,
                    100.0 * s.strain,
                    s.helix_angle.to_degrees()
                )
            })
        }
        ModelCommand::Joint {
            theta_a,
            theta_b,
            theta_j,
        } => {
            let s = rig.joint().state(theta_a, theta_b, theta_j);
            let v = JointOut {
                tau_net: s.tau_net,
                stiffness: s.stiffness,
                force_a: s.a.force,
                force_b: s.b.force,
                taut_a: s.a.taut,
                taut_b: s.b.taut,
                torque_a: s.a.torque,
                torque_b: s.b.torque,
                p_a: s.p_a,
                p_b: s.p_b,
            };
            let side = |t: bool| if t { "taut" } else { "slack" };
            out.emit(&v, || {
                format!(
                    "joint at theta_A = {theta_a} rad, theta_B = {theta_b} rad, theta_j = {:.3} deg:\n  tau_net    {:.6} N m\n  stiffness  {:.6} N m/rad\n  side A     {:.4} N ({}), p_A = {:.5} m\n  side B     {:.4} N ({}), p_B = {:.5} m\n",
                    theta_j.to_degrees(),
                    s.tau_net,
                    s.stiffness,
                    s.a.force,
                    side(s.a.taut),
                    s.p_a,
                    s.b.force,
                    side(s.b.taut),
                    s.p_b
                )
            })
        }
    }
}

#[derive(Serialize)]
struct InvertOut {
    method: &'static str,
    theta_a: f64,
    theta_b: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    order: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    torque_error: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    stiffness_error: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    angle_error: Option<f64>,
}

pub fn invert(rig: &Path, a: &InvertArgs, out: Output) -> anyhow::Result<()> {
    let rig = load(rig)?;
    let exact = ExactInverter::new(&rig);
    let target = JointTarget {
        theta_j: a.theta_j,
        stiffness: a.stiffness,
        tau_e: a.tau_e,
    };
    let v = match a.method.0 {
        Method::Exact => {
            let m = exact.invert(&target)?;
            InvertOut {
                method: "exact",
                theta_a: m.theta_a,
                theta_b: m.theta_b,
                order: None,
                torque_error: None,
                stiffness_error: None,
                angle_error: None,
            }
        }
        Method::Poly => {
            let p = PolyInverter::new(exact, a.order)?;
            let r = p.invert_checked(&target)?;
            InvertOut {
                method: "poly",
                theta_a: r.angles.theta_a,
                theta_b: r.angles.theta_b,
                order: Some(a.order),
                torque_error: Some(r.torque_error),
                stiffness_error: Some(r.stiffness_error),
                angle_error: Some(r.angle_error),
            }
        }
    };
    out.emit(&v, || {
        let mut s = format!(
            "theta_j = {:.3} deg, S_j = {} N m/rad, tau_e = {} N m ({} method):\n  theta_A  {:.9} rad\n  theta_B  {:.9} rad\n",
            a.theta_j.to_degrees(),
            a.stiffness,
            a.tau_e,
            v.method,
            v.theta_a,
            v.theta_b
        );
        if let (Some(te), Some(se), Some(ae)) = (v.torque_error, v.stiffness_error, v.angle_error) {
            let _ = write!(
                s,
                "  exact model at these angles (order {} fit):\n    torque error     {te:.3e} N m\n    joint angle err  {:.4} deg\n    stiffness error  {se:.3e} N m/rad ({:.4} %)\n",
                a.order,
                ae.to_degrees(),
                100.0 * se / a.stiffness
            );
        }
        s
    })
}

#[derive(Serialize)]
struct EnvelopeRow {
    theta_j: f64,
    min: Option<f64>,
    max: Option<f64>,
}

#[derive(Serialize)]
struct EnvelopeOut {
    rig: String,
    points: Vec<EnvelopeRow>,
}

pub fn envelope(rig: &Path, a: &EnvelopeArgs, out: Output) -> anyhow::Result<()> {
    let rig = load(rig)?;
    let inv = ExactInverter::new(&rig);
    let rows: Vec<EnvelopeRow> = vsj_control::envelope(&inv, a.points)
        .into_iter()
        .map(|p| EnvelopeRow {
            theta_j: p.theta_j,
            min: p.range.map(|r| r.min),
            max: p.range.map(|r| r.max),
        })
        .collect();
    let v = EnvelopeOut {
        rig: rig.name.clone(),
        points: rows,
    };
    out.emit(&v, || {
        let mut s = format!(
            "feasible joint stiffness of rig {} (no external torque)\n  lower edge: zero-tension floor; upper edge: motor torque ({} N m) or angle ({} rad) limit\n\n  theta_j [deg]   S_j min [N m/rad]   S_j max [N m/rad]\n",
            rig.name, rig.motor.torque_max_nm, rig.motor.theta_max_rad
        );
        for r in &v.points {
            match (r.min, r.max) {
                (Some(lo), Some(hi)) => {
                    let _ = writeln!(s, "  {:>13.1}   {lo:>17.3}   {hi:>17.3}", r.theta_j.to_degrees());
                }
                _ => {
                    let _ = writeln!(s, "  {:>13.1}   {:>17}   {:>17}", r.theta_j.to_degrees(), "infeasible", "-");
                }
            }
        }
        s
    })
}

#[derive(Serialize)]
struct PlotOut {
    files: Vec<PathBuf>,
}

pub fn plot(rig: &Path, cmd: &PlotCommand, out: Output) -> anyhow::Result<()> {
    let rig = load(rig)?;
    match cmd {
        PlotCommand::Figures { out: dir, order, grid } => {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
            let opts = vsj_plot::FigureOptions {
                grid: *grid,
                poly_order: *order,
            };
            let files = vsj_plot::paper_figures(&rig, dir, &opts)?;
            let v = PlotOut { files };
            out.emit(&v, || {
                let mut s = String::new();
                for f in &v.files {
                    let _ = writeln!(s, "wrote {}", f.display());
                }
                s
            })
        }
    }
}
