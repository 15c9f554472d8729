//! The full dynamics, eqs. (11)-(13), as a state-space ODE with a fixed-step RK4 integrator.

use serde::{Deserialize, Serialize};

use crate::joint::JointModel;

/// The two identical DC motors (eqs. 11-12).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Rotor inertia `J_m`, kg m^2.
    pub inertia_kg_m2: f64,
    /// Viscous friction `B_m`, N m s/rad.
    pub viscous_friction_nms: f64,
    /// Torque limit `|tau| <= tau_max`, N m.
    pub torque_max_nm: f64,
    /// Lowest allowed motor angle (twist), rad.
    pub theta_min_rad: f64,
    /// Highest allowed motor angle (twist), rad.
    pub theta_max_rad: f64,
}

/// Viscous damping of the link, `b_j`, which may vary with the string configuration.
///
/// The paper neglects joint friction in eq. (13) but identifies a damping that grows with
/// the commanded stiffness (Table I); model notes item 9 asks a simulator to reproduce that.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "snake_case", deny_unknown_fields)]
pub enum JointDamping {
    /// No damping on the link (eq. 13 as printed).
    None,
    /// A constant `b_j`.
    Constant {
        /// `b_j`, N m s/rad.
        b_nms: f64,
    },
    /// `b_j = b0 + c (F_LA + F_LB)`: damping grows with the total string tension.
    Tension {
        /// Damping with slack strings, N m s/rad.
        b0_nms: f64,
        /// Added damping per newton of total string tension, N m s/(rad N).
        per_newton_nms: f64,
    },
}

impl JointDamping {
    /// The link damping `b_j` (N m s/rad) when the strings carry `force_a + force_b` (N).
    #[inline]
    pub fn coefficient(&self, force_a: f64, force_b: f64) -> f64 {
        match *self {
            JointDamping::None => 0.0,
            JointDamping::Constant { b_nms } => b_nms,
            JointDamping::Tension { b0_nms, per_newton_nms } => b0_nms + per_newton_nms * (force_a + force_b),
        }
    }
}

/// Hard end stops on the link: a stiff, damped spring beyond `|theta_j| > angle`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndStops {
    /// Where the stops engage, `|theta_j|`, rad.
    pub angle_rad: f64,
    /// Contact stiffness, N m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Contact damping, N m s/rad (acts only while in contact).
    pub damping_nms: f64,
}

impl EndStops {
    /// Torque of the stops on the link at `theta_j`, `omega_j` (rad, rad/s), N m.
    #[inline]
    pub fn torque(&self, theta_j: f64, omega_j: f64) -> f64 {
        let over = if theta_j > self.angle_rad {
            theta_j - self.angle_rad
        } else if theta_j < -self.angle_rad {
            theta_j + self.angle_rad
        } else {
            return 0.0;
        };
        -self.stiffness_nm_per_rad * over - self.damping_nms * omega_j
    }
}

/// The plant state: both motors and the link.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantState {
    /// Motor A angle, rad.
    pub theta_a: f64,
    /// Motor A velocity, rad/s.
    pub omega_a: f64,
    /// Motor B angle, rad.
    pub theta_b: f64,
    /// Motor B velocity, rad/s.
    pub omega_b: f64,
    /// Link angle, rad.
    pub theta_j: f64,
    /// Link velocity, rad/s.
    pub omega_j: f64,
}

/// The plant inputs, held constant over one integration step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantInput {
    /// Torque applied by motor A, N m.
    pub tau_a: f64,
    /// Torque applied by motor B, N m.
    pub tau_b: f64,
    /// External torque on the link, N m.
    pub tau_e: f64,
}

impl PlantState {
    fn axpy(&self, k: f64, d: &PlantState) -> PlantState {
        PlantState {
            theta_a: self.theta_a + k * d.theta_a,
            omega_a: self.omega_a + k * d.omega_a,
            theta_b: self.theta_b + k * d.theta_b,
            omega_b: self.omega_b + k * d.omega_b,
            theta_j: self.theta_j + k * d.theta_j,
            omega_j: self.omega_j + k * d.omega_j,
        }
    }
}

/// The joint's equations of motion (eqs. 11-13 plus link damping and optional end stops).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    /// Strings and link.
    pub joint: JointModel,
    /// Motors.
    pub motor: MotorParams,
    /// Link damping model.
    pub damping: JointDamping,
    /// End stops, if modelled.
    pub end_stops: Option<EndStops>,
}

impl Plant {
    /// The link damping `b_j` (N m s/rad) in state `x`.
    pub fn damping_at(&self, x: &PlantState) -> f64 {
        let (pa, pb) = self.joint.lengths(x.theta_j);
        let s = &self.joint.strings;
        self.damping.coefficient(s.force(x.theta_a, pa), s.force(x.theta_b, pb))
    }

    /// The time derivative of the state (units of the state per second).
    #[inline]
    pub fn derivative(&self, x: &PlantState, u: &PlantInput) -> PlantState {
        let (pa, pb) = self.joint.lengths(x.theta_j);
        let s = &self.joint.strings;
        let (fa, fb) = (s.force(x.theta_a, pa), s.force(x.theta_b, pb));
        let (tla, tlb) = (s.torque(x.theta_a, pa), s.torque(x.theta_b, pb));
        let m = &self.motor;
        let link = &self.joint.link;
        let stop = self.end_stops.map_or(0.0, |e| e.torque(x.theta_j, x.omega_j));
        let b_j = self.damping.coefficient(fa, fb);
        PlantState {
            theta_a: x.omega_a,
            omega_a: (u.tau_a - m.viscous_friction_nms * x.omega_a - tla) / m.inertia_kg_m2,
            theta_b: x.omega_b,
            omega_b: (u.tau_b - m.viscous_friction_nms * x.omega_b - tlb) / m.inertia_kg_m2,
            theta_j: x.omega_j,
            omega_j: (link.pulley_radius_m * (fa - fb) + u.tau_e - b_j * x.omega_j + stop) / link.inertia_kg_m2,
        }
    }

    /// Advance `x` by `dt` seconds with the classic 4th-order Runge-Kutta method, the
    /// inputs held constant over the step. Allocation-free.
    ///
    /// At 10 kHz (`dt = 1e-4 s`) this resolves the fastest closed-loop motor mode of the
    /// default rig (~570 rad/s) with `omega dt < 0.06`.
    #[inline]
    pub fn step_rk4(&self, x: &PlantState, u: &PlantInput, dt: f64) -> PlantState {
        let k1 = self.derivative(x, u);
        let k2 = self.derivative(&x.axpy(0.5 * dt, &k1), u);
        let k3 = self.derivative(&x.axpy(0.5 * dt, &k2), u);
        let k4 = self.derivative(&x.axpy(dt, &k3), u);
        PlantState {
            theta_a: x.theta_a + dt / 6.0 * (k1.theta_a + 2.0 * k2.theta_a + 2.0 * k3.theta_a + k4.theta_a),
            omega_a: x.omega_a + dt / 6.0 * (k1.omega_a + 2.0 * k2.omega_a + 2.0 * k3.omega_a + k4.omega_a),
            theta_b: x.theta_b + dt / 6.0 * (k1.theta_b + 2.0 * k2.theta_b + 2.0 * k3.theta_b + k4.theta_b),
            omega_b: x.omega_b + dt / 6.0 * (k1.omega_b + 2.0 * k2.omega_b + 2.0 * k3.omega_b + k4.omega_b),
            theta_j: x.theta_j + dt / 6.0 * (k1.theta_j + 2.0 * k2.theta_j + 2.0 * k3.theta_j + k4.theta_j),
            omega_j: x.omega_j + dt / 6.0 * (k1.omega_j + 2.0 * k2.omega_j + 2.0 * k3.omega_j + k4.omega_j),
        }
    }
}
