//! The feasible `(theta_j, S_j)` region of a rig.

use serde::Serialize;

use crate::inversion::{ExactInverter, StiffnessRange};

/// The feasible stiffness range at one joint angle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnvelopePoint {
    /// Joint angle, rad.
    pub theta_j: f64,
    /// Feasible stiffness range there with no external torque, N m/rad; `None` where no
    /// taut configuration exists within the limits.
    pub range: Option<StiffnessRange>,
}

/// The envelope at `n >= 2` joint angles evenly spread over the whole joint range, with
/// no external torque: lower edge the zero-tension floor, upper edge the motor torque or
/// angle limit.
pub fn envelope(inv: &ExactInverter, n: usize) -> Vec<EnvelopePoint> {
    let n = n.max(2);
    let lim = inv.limits.theta_j_max;
    (0..n)
        .map(|k| {
            let theta_j = -lim + 2.0 * lim * (k as f64) / ((n - 1) as f64);
            EnvelopePoint {
                theta_j,
                range: inv.range(theta_j, 0.0).ok(),
            }
        })
        .collect()
}
