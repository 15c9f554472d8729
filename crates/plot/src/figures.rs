//! The data of each figure: what every grid cell shows.

use vsj_control::poly::admissible_band;
use vsj_control::{ExactInverter, InversionError, JointTarget, PolyInverter, envelope};
use vsj_model::{JointModel, RigParams};

use crate::colormap::ColorScale;
use crate::heatmap::{Axis, Cell, Grid, HeatMap};
use crate::{FigureOptions, PlotError};

/// Fig. 2 cell: the joint stiffness (N m/rad) at the static equilibrium with no external
/// load, or infeasible when there is no equilibrium within `+-limit` (rad) or a side is
/// slack there.
pub(crate) fn stiffness_cell(joint: &JointModel, theta_a: f64, theta_b: f64, limit: f64) -> Cell {
    match joint.equilibrium_angle(theta_a, theta_b, 0.0, limit) {
        Some(theta_j) => {
            let s = joint.state(theta_a, theta_b, theta_j);
            if s.a.taut && s.b.taut {
                Cell::Value(s.stiffness)
            } else {
                Cell::Infeasible
            }
        }
        None => Cell::Infeasible,
    }
}

/// Fig. 3 cell: the external torque (N m) that holds the joint at `theta_j = 0` with the
/// motors at `theta_a`, `theta_b` (rad), `-tau_net`; infeasible when a side is slack there.
pub(crate) fn torque_cell(joint: &JointModel, theta_a: f64, theta_b: f64) -> Cell {
    let s = joint.state(theta_a, theta_b, 0.0);
    if s.a.taut && s.b.taut {
        Cell::Value(-s.tau_net)
    } else {
        Cell::Infeasible
    }
}

/// The motor-angle range of Figs. 2 and 3, rad: from the lowest angle at which a string can
/// be taut anywhere in the joint range (the taut onset at the longest transmission, at the
/// joint limit) up to the highest angle the motor torque and angle limits allow.
fn motor_axis(exact: &ExactInverter) -> Option<(f64, f64)> {
    let band = admissible_band(exact, 61);
    let lo = band.iter().map(|s| s.1).reduce(f64::min)?;
    let hi = band.iter().map(|s| s.1).reduce(f64::max)?;
    (hi > lo).then_some((lo, hi))
}

/// Every figure, in output order, with its file name.
pub(crate) fn all(rig: &RigParams, opts: &FigureOptions) -> Result<Vec<(&'static str, HeatMap)>, PlotError> {
    let joint = rig.joint();
    let exact = ExactInverter::new(rig);
    let n = opts.grid;
    let limit = exact.limits.theta_j_max;
    // The configured value, not `limit.to_degrees()`: the round trip gives 59.999..., which
    // loses the end tick labels.
    let limit_deg = rig.link.theta_max_deg;
    let no_data = |figure: &str| PlotError::NoData {
        figure: figure.to_string(),
        rig: rig.name.clone(),
    };
    let rig_name = &rig.name;
    let mut out = Vec::with_capacity(6);

    // Figs. 2 and 3: over the motor angles.
    let (m_lo, m_hi) = motor_axis(&exact).ok_or_else(|| no_data("fig2_stiffness.png"))?;
    let ax_a = Axis::new("Motor A angle θ_A (rad)", m_lo, m_hi);
    let ax_b = Axis::new("Motor B angle θ_B (rad)", m_lo, m_hi);
    let fig2 = Grid::build(ax_a.clone(), ax_b.clone(), n, n, |ta, tb| {
        stiffness_cell(&joint, ta, tb, limit)
    });
    let fig3 = Grid::build(ax_a, ax_b, n, n, |ta, tb| torque_cell(&joint, ta, tb));
    let trend = match diagonal_trend(&fig2) {
        Some(true) => "grows",
        Some(false) => "falls",
        None => "varies",
    };
    out.push((
        "fig2_stiffness.png",
        HeatMap {
            title: format!("Joint stiffness over the motor positions (Fig. 2), rig {rig_name}"),
            subtitle: format!(
                "S_j = r_j²(S_A + S_B) at the static equilibrium θ_j with no external load (τ_e = 0).\n\
                 S_j {trend} along θ_A + θ_B; the equilibrium θ_j moves along θ_A − θ_B \
                 (θ_j = 0 on the diagonal)."
            ),
            value_label: "Joint stiffness S_j (N m/rad)".into(),
            grid: fig2,
            scale: None,
            lines: Vec::new(),
            line_label: String::new(),
            infeasible_label: format!("infeasible: no taut equilibrium within\u{a0}±{limit_deg:.0}°"),
            failed_label: "not computable".into(),
        },
    ));
    let tau_max = fig3.max_abs().ok_or_else(|| no_data("fig3_external_torque.png"))?;
    out.push((
        "fig3_external_torque.png",
        HeatMap {
            title: format!("Admissible external torque (Fig. 3), rig {rig_name}"),
            subtitle: "τ_e = −τ_net(θ_A, θ_B, 0): the external torque that holds the joint at θ_j = 0.\n\
                       τ_e varies along θ_A − θ_B, S_j (Fig. 2) along θ_A + θ_B: almost orthogonal."
                .into(),
            value_label: "External torque τ_e (N m)".into(),
            grid: fig3,
            scale: Some(ColorScale::new(-tau_max, tau_max)),
            lines: Vec::new(),
            line_label: String::new(),
            infeasible_label: "infeasible: a string is slack at θ_j = 0".into(),
            failed_label: "not computable".into(),
        },
    ));

    // Fig. 4 and the polynomial error: over (theta_jd, S_jd), within the envelope.
    let env = envelope(&exact, 4 * n + 1);
    let s_lo = env.iter().filter_map(|e| e.range.map(|r| r.min)).reduce(f64::min);
    let s_hi = env.iter().filter_map(|e| e.range.map(|r| r.max)).reduce(f64::max);
    let (Some(s_lo), Some(s_hi)) = (s_lo, s_hi) else {
        return Err(no_data("fig4a_motor_a.png"));
    };
    let pad = 0.03 * (s_hi - s_lo);
    let ax_j = Axis::new("Joint position θ_jd (deg)", -limit_deg, limit_deg);
    let ax_s = Axis::new("Joint stiffness S_jd (N m/rad)", (s_lo - pad).max(0.0), s_hi + pad);
    let edges = envelope_edges(&env);
    let edge_label = "envelope edges: zero-tension floor, motor torque or angle limit";
    let target = |tj_deg: f64, s: f64| JointTarget {
        theta_j: tj_deg.to_radians(),
        stiffness: s,
        tau_e: 0.0,
    };
    let mut angles_b = Vec::with_capacity(n * n);
    let fig4a = Grid::build(ax_j.clone(), ax_s.clone(), n, n, |tj, s| {
        match exact.invert(&target(tj, s)) {
            Ok(m) => {
                angles_b.push(Cell::Value(m.theta_b));
                Cell::Value(m.theta_a)
            }
            Err(_) => {
                angles_b.push(Cell::Infeasible);
                Cell::Infeasible
            }
        }
    });
    let fig4b = Grid {
        cells: angles_b,
        ..fig4a.clone()
    };
    let infeasible_env = "infeasible: outside the envelope";
    for (file, motor, grid) in [("fig4a_motor_a.png", "A", fig4a), ("fig4b_motor_b.png", "B", fig4b)] {
        let panel = if motor == "A" { "4(a)" } else { "4(b)" };
        out.push((
            file,
            HeatMap {
                title: format!("Reference position of motor {motor} (Fig. {panel}), rig {rig_name}"),
                subtitle: format!(
                    "θ_{motor} from the exact inversion of eqs. (13) and (16) for the setpoint (θ_jd, S_jd),\n\
                     no external load (τ_e = 0); inside the feasible envelope."
                ),
                value_label: format!("Motor {motor} reference θ_{motor} (rad)"),
                grid,
                scale: None,
                lines: edges.clone(),
                line_label: edge_label.into(),
                infeasible_label: infeasible_env.into(),
                failed_label: "not computable".into(),
            },
        ));
    }

    let order = opts.poly_order;
    let poly = PolyInverter::new(exact, order).map_err(|source| PlotError::Fit { order, source })?;
    let mut stiff_err = Vec::with_capacity(n * n);
    let angle_err = Grid::build(ax_j, ax_s, n, n, |tj, s| match poly.invert_checked(&target(tj, s)) {
        Ok(r) if poly_is_valid(&poly, &r, tj) => {
            stiff_err.push(Cell::Value(100.0 * r.stiffness_error / s));
            Cell::Value(r.angle_error.to_degrees())
        }
        // The references leave a string slack in the exact model (set M, close to the
        // zero-tension floor), lie beyond the motor range (set P: a high-strain root), or
        // Newton found no solution.
        Ok(_) | Err(InversionError::NotConverged { .. } | InversionError::PolyInadmissible { .. }) => {
            stiff_err.push(Cell::Failed);
            Cell::Failed
        }
        Err(_) => {
            stiff_err.push(Cell::Infeasible);
            Cell::Infeasible
        }
    });
    let stiff_err = Grid {
        cells: stiff_err,
        ..angle_err.clone()
    };
    let poly_failed = "polynomial method fails: a string slack, beyond the motor range, or no solution";
    let symmetric = |g: &Grid| g.max_abs().map(|m| ColorScale::new(-m, m));
    let poly_what = format!("order-{order} polynomial fit of 1/√(p² + r²θ²) (paper, sec. IV)");
    out.push((
        "poly_error.png",
        HeatMap {
            title: format!("Polynomial inversion: joint position error, rig {rig_name}"),
            subtitle: format!(
                "Static joint angle error of the motor references from the {poly_what},\n\
                 against the exact model: residual torque / S_j, τ_e = 0. Zero at θ_jd = 0 by symmetry."
            ),
            value_label: "Joint angle error (deg)".into(),
            scale: symmetric(&angle_err),
            grid: angle_err,
            lines: edges.clone(),
            line_label: edge_label.into(),
            infeasible_label: infeasible_env.into(),
            failed_label: poly_failed.into(),
        },
    ));
    out.push((
        "poly_stiffness_error.png",
        HeatMap {
            title: format!("Polynomial inversion: relative stiffness error, rig {rig_name}"),
            subtitle: format!(
                "(S_j − S_jd) / S_jd of the motor references from the {poly_what},\n\
                 S_j from the exact model at θ_jd, τ_e = 0."
            ),
            value_label: "Stiffness error (%)".into(),
            scale: symmetric(&stiff_err),
            grid: stiff_err,
            lines: edges,
            line_label: edge_label.into(),
            infeasible_label: infeasible_env.into(),
            failed_label: poly_failed.into(),
        },
    ));
    Ok(out)
}

/// Whether the stiffness rises along the diagonal `theta_A = theta_B` of a square grid,
/// comparing its first and last feasible cells; `None` with fewer than two.
fn diagonal_trend(g: &Grid) -> Option<bool> {
    let diag: Vec<f64> = (0..g.nx.min(g.ny))
        .filter_map(|k| match g.cells[k * g.nx + k] {
            Cell::Value(v) => Some(v),
            _ => None,
        })
        .collect();
    match diag.as_slice() {
        [first, .., last] => Some(last > first),
        _ => None,
    }
}

/// Whether the polynomial method's motor references for joint angle `theta_jd_deg` (deg)
/// are usable: within the motor angle range, with both strings taut in the exact model
/// (and so a finite angle error).
fn poly_is_valid(poly: &PolyInverter, r: &vsj_control::PolyInversion, theta_jd_deg: f64) -> bool {
    let lim = &poly.exact.limits;
    let in_range = |t: f64| t >= lim.theta_min && t <= lim.theta_max;
    let s = poly
        .exact
        .joint
        .state(r.angles.theta_a, r.angles.theta_b, theta_jd_deg.to_radians());
    in_range(r.angles.theta_a) && in_range(r.angles.theta_b) && s.a.taut && s.b.taut && r.angle_error.is_finite()
}

/// The lower and upper envelope edges as polylines in (deg, N m/rad), split where the
/// envelope is empty.
fn envelope_edges(env: &[vsj_control::EnvelopePoint]) -> Vec<Vec<(f64, f64)>> {
    let mut lines = Vec::new();
    for pick in [
        |r: vsj_control::StiffnessRange| r.min,
        |r: vsj_control::StiffnessRange| r.max,
    ] {
        let mut cur = Vec::new();
        for e in env {
            match e.range {
                Some(r) => cur.push((e.theta_j.to_degrees(), pick(r))),
                None if !cur.is_empty() => lines.push(std::mem::take(&mut cur)),
                None => {}
            }
        }
        if !cur.is_empty() {
            lines.push(cur);
        }
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::heatmap::INFEASIBLE_GREY;

    fn rig() -> RigParams {
        RigParams::from_toml_str(include_str!("../../../config/rig.toml"), "config/rig.toml".as_ref())
            .expect("config/rig.toml loads")
    }

    #[test]
    fn slack_motor_pairs_are_infeasible_and_grey() {
        let rig = rig();
        let j = rig.joint();
        let lim = j.link.theta_max();
        let scale = ColorScale::new(0.0, 20.0);
        // Both strings slack everywhere: no equilibrium at all.
        for cell in [stiffness_cell(&j, 0.0, 0.0, lim), torque_cell(&j, 0.0, 0.0)] {
            assert_eq!(cell, Cell::Infeasible);
            assert_eq!(cell.color(&scale), INFEASIBLE_GREY);
        }
        // Both slack at theta_j = 0 (onset there is ~484 rad), taut only near the limits:
        // the "equilibrium" is inside the slack band, so it is no equilibrium at all.
        assert_eq!(stiffness_cell(&j, 460.0, 460.0, lim), Cell::Infeasible);
        // One side pulled hard, the other slack: the joint runs to the limit.
        assert_eq!(stiffness_cell(&j, 650.0, 300.0, lim), Cell::Infeasible);
        assert_eq!(torque_cell(&j, 650.0, 300.0), Cell::Infeasible);
    }

    #[test]
    fn taut_cells_carry_the_model_values() {
        let rig = rig();
        let j = rig.joint();
        // The crate docs of vsj-model: S_j(500, 500, 0) = 5.8674... N m/rad, balanced.
        match stiffness_cell(&j, 500.0, 500.0, j.link.theta_max()) {
            Cell::Value(s) => assert!((s - 5.867417637825974).abs() < 1e-6, "{s}"),
            other => panic!("{other:?}"),
        }
        match torque_cell(&j, 500.0, 500.0) {
            Cell::Value(t) => assert!(t.abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        // Motor A twisted more: tau_net = r_j (F_A - F_B) > 0, so holding the joint at 0
        // takes a negative external torque.
        match torque_cell(&j, 560.0, 520.0) {
            Cell::Value(t) => assert!(t < 0.0, "{t}"),
            other => panic!("{other:?}"),
        }
        let scale = ColorScale::new(4.0, 19.0);
        assert_ne!(Cell::Value(10.0).color(&scale), INFEASIBLE_GREY);
    }

    #[test]
    fn motor_axis_of_set_m() {
        let (lo, hi) = motor_axis(&ExactInverter::new(&rig())).expect("set M has a band");
        // Taut onset at p0 + r_j theta_max: sqrt(L0^2 - p^2)/r = 456.7 rad; the 1 N m torque
        // limit is reached near 650..670 rad, below the 700 rad motor limit.
        assert!((lo - 456.7).abs() < 0.5, "{lo}");
        assert!(hi > 640.0 && hi < 700.0, "{hi}");
    }
}
