//! A motor position PID loop with an explicit `dt`, after the paper's motor-side control.
//!
//! - **Derivative on the measurement**, so a step in the reference does not kick the
//!   output, and the loop is the paper's second-order low-pass (`kp / (J s^2 + kd s + kp)`,
//!   about 90 Hz with the default gains). Optionally a share of the reference's own
//!   velocity is fed forward ([`PidGains::velocity_feedforward`]): less tracking lag, but
//!   the zero it adds turns the low-pass into a resonant loop with a higher cut-off.
//! - **Anti-windup by clamping**: the integrator only moves in a direction that does not
//!   push a saturated output further into saturation, and its own contribution is bounded.
//! - **Torque feed-forward**: the static load torque at the reference, from the model, so
//!   the integrator only has to absorb model error.
//! - **Bumpless start**: [`Pid::initialize`] sets the integrator so the first output equals
//!   the torque already applied (a swapped-in controller takes over without a step).
//!
//! Each term's contribution is returned so a dashboard can show P, I, D and feed-forward.

use serde::{Deserialize, Serialize};

/// Gains and limits of one motor position loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidGains {
    /// Proportional gain, N m/rad.
    pub kp: f64,
    /// Integral gain, N m/(rad s).
    pub ki: f64,
    /// Derivative gain, N m s/rad.
    pub kd: f64,
    /// Cut-off of the first-order filter on the measured velocity, Hz (0: no filter,
    /// the plain backward difference).
    pub derivative_filter_hz: f64,
    /// Output torque limit `|tau| <= torque_limit`, N m.
    pub torque_limit: f64,
    /// Limit on the integrator's own contribution, N m.
    pub integral_limit: f64,
    /// Share of the reference velocity fed forward through `kd`, 0 ..= 1: the derivative
    /// term is `kd (velocity_feedforward * omega_ref - omega_measured)`. 0 (default): the
    /// derivative acts on the measurement only.
    #[serde(default)]
    pub velocity_feedforward: f64,
}

impl PidGains {
    /// Problems with these gains, as `(field, reason)`.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        for (k, v) in [
            ("kp", self.kp),
            ("ki", self.ki),
            ("kd", self.kd),
            ("derivative_filter_hz", self.derivative_filter_hz),
            ("integral_limit", self.integral_limit),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                out.push((k, format!("must be a finite number >= 0 (got {v})")));
            }
        }
        if !(0.0..=1.0).contains(&self.velocity_feedforward) {
            out.push((
                "velocity_feedforward",
                format!("must be within 0 ..= 1 (got {})", self.velocity_feedforward),
            ));
        }
        if !(self.torque_limit.is_finite() && self.torque_limit > 0.0) {
            out.push((
                "torque_limit",
                format!("must be a finite number > 0 (got {})", self.torque_limit),
            ));
        }
        out
    }
}

impl PidGains {
    /// Problems with running these gains on a motor of inertia `inertia` (kg m^2) and
    /// torque limit `torque_max` (N m), sampled every `period` (s) with each command
    /// applied `latency` (s) after its sample: the torque limit above the motor's, or a
    /// sampled loop that is unstable ([`PidGains::sampled_pole_radius`] >= 1).
    pub fn problems_on(&self, inertia: f64, torque_max: f64, period: f64, latency: f64) -> Vec<(&'static str, String)> {
        let mut out = Vec::new();
        if self.torque_limit > torque_max {
            out.push((
                "torque_limit",
                format!(
                    "{} N m exceeds the rig's motor limit of {torque_max} N m",
                    self.torque_limit
                ),
            ));
        }
        let radius = self.sampled_pole_radius(inertia, period, latency);
        if radius.is_nan() || radius >= 1.0 {
            out.push((
                "kp",
                format!(
                    "the loop is unstable on this rig: with J_m = {inertia:e} kg m^2, a {:.0} Hz loop and commands \
                     {:.0} us after their sample its largest pole has |z| = {radius:.3} >= 1 \
                     (kp T^2/J_m = {:.3}, kd T/J_m = {:.3}); use gains tuned for this rig",
                    1.0 / period,
                    latency * 1e6,
                    self.kp * period * period / inertia,
                    self.kd * period / inertia
                ),
            ));
        }
        out
    }

    /// The part of the reference velocity (rad/s) the derivative term feeds forward, rad/s
    /// (0 for a non-finite one).
    fn fed_forward_velocity(&self, reference_velocity: f64) -> f64 {
        self.velocity_feedforward * finite_or_zero(reference_velocity)
    }

    /// The largest pole radius |z| of one motor loop closed around a free inertia
    /// `inertia` (kg m^2), sampled every `period` (s), each command applied `latency` (s,
    /// less than `period`) after its sample and held (the linear loop, without torque
    /// limit or velocity filter). Below 1 the loop is stable; the closer to 1, the less
    /// damped. Not finite for invalid arguments.
    #[must_use]
    pub fn sampled_pole_radius(&self, inertia: f64, period: f64, latency: f64) -> f64 {
        if !(inertia > 0.0 && period > 0.0 && (0.0..period).contains(&latency)) {
            return f64::NAN;
        }
        // State [theta, omega, theta_prev, integral, u_prev]; the command u_k (from
        // sample k) acts from `latency` after the sample, u_{k-1} until then.
        let (t, j, d) = (period, inertia, latency);
        let h = t - d;
        let g = self;
        // u_k as a row over the state at sample k (reference 0): integrate first, as
        // `Pid::update` does, then P + I + D on the measurement.
        let u = [-g.kp - g.ki * t - g.kd / t, 0.0, g.kd / t, 1.0, 0.0];
        let mut a = nalgebra::SMatrix::<f64, 5, 5>::zeros();
        // theta' = theta + omega T + u_prev d (T - d/2)/J + u h^2/(2J)
        // omega' = omega + (u_prev d + u h)/J
        for (c, uc) in u.iter().enumerate() {
            a[(0, c)] = uc * h * h / (2.0 * j);
            a[(1, c)] = uc * h / j;
            a[(4, c)] = *uc;
        }
        a[(0, 0)] += 1.0;
        a[(0, 1)] += t;
        a[(0, 4)] += d * (t - d / 2.0) / j;
        a[(1, 1)] += 1.0;
        a[(1, 4)] += d / j;
        a[(2, 0)] = 1.0;
        a[(3, 0)] = -g.ki * t;
        a[(3, 3)] = 1.0;
        a.complex_eigenvalues().iter().map(|z| z.norm()).fold(0.0, f64::max)
    }
}

/// One update's output, term by term (N m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PidOutput {
    /// Proportional term, N m.
    pub p: f64,
    /// Integral term, N m.
    pub i: f64,
    /// Derivative term `kd (velocity_feedforward * omega_ref - omega_measured)`, N m.
    pub d: f64,
    /// Feed-forward torque, N m.
    pub ff: f64,
    /// The commanded torque after the limit, N m.
    pub torque: f64,
    /// Whether the output hit the torque limit.
    pub saturated: bool,
}

/// One motor position loop.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    gains: PidGains,
    integral: f64,
    velocity: f64,
    last_measurement: Option<f64>,
    /// P + D + feed-forward of the previous [`Pid::track`] cycle.
    last_rest: Option<f64>,
}

impl Pid {
    /// A loop with zero state.
    pub fn new(gains: PidGains) -> Pid {
        Pid {
            gains,
            integral: 0.0,
            velocity: 0.0,
            last_measurement: None,
            last_rest: None,
        }
    }

    /// The gains.
    pub fn gains(&self) -> &PidGains {
        &self.gains
    }

    /// Replace the gains, keeping the state (the integrator is re-clamped).
    pub fn set_gains(&mut self, gains: PidGains) {
        self.gains = gains;
        self.integral = self.integral.clamp(-gains.integral_limit, gains.integral_limit);
    }

    /// The measured velocity the derivative uses, rad/s.
    pub fn velocity(&self) -> f64 {
        self.velocity
    }

    /// Bumpless start: take `measurement` (rad) and `velocity` (rad/s) as the current state
    /// and set the integrator so that an update with this reference (rad), reference
    /// velocity (rad/s) and feed-forward (N m) outputs `applied_torque` (N m).
    pub fn initialize(
        &mut self,
        reference: f64,
        reference_velocity: f64,
        feed_forward: f64,
        measurement: f64,
        velocity: f64,
        applied_torque: f64,
    ) {
        self.last_measurement = Some(measurement);
        self.velocity = velocity;
        let g = &self.gains;
        let ref_velocity = g.fed_forward_velocity(reference_velocity);
        let rest = g.kp * (reference - measurement) + g.kd * (ref_velocity - velocity) + feed_forward;
        self.integral = (applied_torque - rest).clamp(-g.integral_limit, g.integral_limit);
    }

    /// Standby tracking, once per cycle while another controller is in charge: update the
    /// velocity estimate exactly as [`Pid::update`] would, and set the integrator so that
    /// this cycle's output equals `applied` (N m), the torque the rig applies. The first
    /// real update then continues from it with the same increments the controller in
    /// charge would have made: a bumpless transfer.
    pub fn track(
        &mut self,
        reference: f64,
        reference_velocity: f64,
        feed_forward: f64,
        measurement: f64,
        dt: f64,
        applied: f64,
    ) {
        let g = self.gains;
        if !(dt.is_finite() && dt > 0.0 && measurement.is_finite() && reference.is_finite() && applied.is_finite()) {
            return;
        }
        self.measure_velocity(measurement, dt);
        let ref_velocity = g.fed_forward_velocity(reference_velocity);
        let ff = finite_or_zero(feed_forward);
        let error = reference - measurement;
        let rest = g.kp * error + g.kd * (ref_velocity - self.velocity) + ff;
        // `applied` is the torque commanded one cycle ago: anchor the integrator to the
        // previous cycle's terms, then integrate this cycle as `update` would, so that
        // this loop's output would be what the controller in charge commands now.
        let integral = match self.last_rest {
            Some(prev) => applied - prev + g.ki * error * dt,
            None => applied - rest,
        };
        self.integral = integral.clamp(-g.integral_limit, g.integral_limit);
        self.last_rest = Some(rest);
    }

    /// The velocity estimate the derivative acts on: the backward difference of the
    /// measurement (rad/s), through the optional first-order filter.
    fn measure_velocity(&mut self, measurement: f64, dt: f64) {
        let raw = self.last_measurement.map_or(0.0, |m| (measurement - m) / dt);
        self.last_measurement = Some(measurement);
        let fc = self.gains.derivative_filter_hz;
        self.velocity = if fc > 0.0 {
            let a = (-std::f64::consts::TAU * fc * dt).exp();
            a * self.velocity + (1.0 - a) * raw
        } else {
            raw
        };
    }

    /// One update: reference angle (rad) and velocity (rad/s), feed-forward torque (N m),
    /// measured angle (rad), time since the last update `dt` (s).
    pub fn update(
        &mut self,
        reference: f64,
        reference_velocity: f64,
        feed_forward: f64,
        measurement: f64,
        dt: f64,
    ) -> PidOutput {
        self.last_rest = None;
        let g = self.gains;
        if !(dt.is_finite() && dt > 0.0 && measurement.is_finite() && reference.is_finite()) {
            // Nothing sensible to compute: hold the last integrator output, no P or D.
            let torque = (self.integral + feed_forward).clamp(-g.torque_limit, g.torque_limit);
            return PidOutput {
                i: self.integral,
                ff: feed_forward,
                torque,
                saturated: false,
                ..PidOutput::default()
            };
        }
        self.measure_velocity(measurement, dt);
        let ref_velocity = g.fed_forward_velocity(reference_velocity);
        let ff = finite_or_zero(feed_forward);
        let error = reference - measurement;
        let p = g.kp * error;
        let d = g.kd * (ref_velocity - self.velocity);
        // Integrate, then undo the step if it deepens saturation (clamping anti-windup).
        let candidate = (self.integral + g.ki * error * dt).clamp(-g.integral_limit, g.integral_limit);
        let unsat_with = p + candidate + d + ff;
        let winds_up = unsat_with.abs() > g.torque_limit && (candidate - self.integral).signum() == unsat_with.signum();
        if !winds_up {
            self.integral = candidate;
        }
        let unsat = p + self.integral + d + ff;
        let torque = unsat.clamp(-g.torque_limit, g.torque_limit);
        PidOutput {
            p,
            i: self.integral,
            d,
            ff,
            torque,
            saturated: torque != unsat,
        }
    }
}

/// `v`, or 0 when it is not finite (a missing feed-forward or reference velocity).
fn finite_or_zero(v: f64) -> f64 {
    if v.is_finite() { v } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> PidGains {
        PidGains {
            kp: 3.2,
            ki: 20.0,
            kd: 8e-3,
            derivative_filter_hz: 0.0,
            torque_limit: 1.0,
            integral_limit: 0.8,
            velocity_feedforward: 0.0,
        }
    }

    /// A motor `J theta'' = tau - load`, stepped at 1 kHz with 10 sub-steps.
    fn simulate(pid: &mut Pid, reference: f64, load: f64, steps: usize) -> (f64, f64) {
        let (j, mut th, mut w) = (1e-5, 0.0f64, 0.0f64);
        let mut max_torque = 0.0f64;
        for _ in 0..steps {
            let out = pid.update(reference, 0.0, 0.0, th, 1e-3);
            max_torque = max_torque.max(out.torque.abs());
            for _ in 0..10 {
                w += (out.torque - load) / j * 1e-4;
                th += w * 1e-4;
            }
        }
        (th, max_torque)
    }

    #[test]
    fn integral_removes_steady_state_error_under_load() {
        let mut pid = Pid::new(gains());
        let (th, _) = simulate(&mut pid, 1.0, 0.3, 3000);
        assert!((th - 1.0).abs() < 1e-4, "theta {th}");
        assert!((pid.update(1.0, 0.0, 0.0, th, 1e-3).i - 0.3).abs() < 0.01);
    }

    #[test]
    fn saturated_output_does_not_wind_up() {
        let mut pid = Pid::new(gains());
        // A far target: the output saturates; the integrator must not run to its limit.
        for _ in 0..500 {
            let out = pid.update(100.0, 0.0, 0.0, 0.0, 1e-3);
            assert!(out.torque <= 1.0 && out.saturated);
        }
        assert_eq!(pid.update(100.0, 0.0, 0.0, 0.0, 1e-3).i, 0.0);
    }

    #[test]
    fn reference_steps_do_not_kick_the_derivative() {
        let mut pid = Pid::new(gains());
        pid.update(0.0, 0.0, 0.0, 0.0, 1e-3);
        let out = pid.update(0.1, 0.0, 0.0, 0.0, 1e-3);
        assert_eq!(out.d, 0.0, "derivative acts on the measurement only");
        assert!((out.p - 0.32).abs() < 1e-12);
    }

    #[test]
    fn bumpless_initialisation_outputs_the_applied_torque() {
        let mut pid = Pid::new(gains());
        pid.initialize(10.0, 0.0, 0.05, 10.01, 0.0, 0.2);
        let out = pid.update(10.0, 0.0, 0.05, 10.01, 1e-3);
        assert!((out.torque - 0.2).abs() < 1e-3, "first torque {}", out.torque);
    }

    #[test]
    fn tracking_then_taking_over_continues_the_controller_in_charge() {
        // Two identical loops see the same samples; one is in charge from the start, the
        // other tracks its output and takes over: from then on their outputs agree.
        let (mut leader, mut follower) = (Pid::new(gains()), Pid::new(gains()));
        let mut th = 0.0f64;
        let mut last = 0.0;
        for k in 0..200 {
            let reference = 0.2 * (k as f64 * 0.01).sin();
            let out = leader.update(reference, 0.0, 0.05, th, 1e-3);
            if k < 100 {
                follower.track(reference, 0.0, 0.05, th, 1e-3, last);
            } else {
                let f = follower.update(reference, 0.0, 0.05, th, 1e-3);
                assert!(
                    (f.torque - out.torque).abs() < 1e-9,
                    "cycle {k}: {} vs {}",
                    f.torque,
                    out.torque
                );
            }
            last = out.torque;
            th += 0.5 * (reference - th) + 1e-4 * ((k * 37) % 7) as f64;
        }
    }

    #[test]
    fn bad_dt_or_nan_measurement_holds_without_panic() {
        let mut pid = Pid::new(gains());
        let out = pid.update(1.0, 0.0, 0.1, f64::NAN, 1e-3);
        assert!(out.torque.is_finite());
        let out = pid.update(1.0, 0.0, 0.1, 0.0, 0.0);
        assert!(out.torque.is_finite());
    }
}

#[cfg(test)]
mod sampled_stability {
    use super::*;

    fn gains(kp: f64, ki: f64, kd: f64) -> PidGains {
        PidGains {
            kp,
            ki,
            kd,
            derivative_filter_hz: 0.0,
            torque_limit: 1.0,
            integral_limit: 0.5,
            velocity_feedforward: 0.0,
        }
    }

    #[test]
    fn the_delay_margins_match_the_closed_loop_simulation() {
        // The default gains on set M: stable up to 0.8 ms of command latency, unstable
        // at 0.9 ms (crates/nodes/tests/closed_loop.rs saw ringing at 0.8, oscillation at 0.9).
        let default = gains(1.6, 15.0, 5e-3);
        for d in [0.0, 0.3e-3, 0.8e-3] {
            assert!(default.sampled_pole_radius(1e-5, 1e-3, d) < 1.0, "latency {d}");
        }
        assert!(default.sampled_pole_radius(1e-5, 1e-3, 0.9e-3) > 1.0);
        // The model notes' continuous-time tuning: unstable from ~0.37 ms.
        let first = gains(3.2, 30.0, 7e-3);
        assert!(first.sampled_pole_radius(1e-5, 1e-3, 0.3e-3) < 1.0);
        assert!(first.sampled_pole_radius(1e-5, 1e-3, 0.4e-3) > 1.0);
    }

    #[test]
    fn gains_for_another_motor_inertia_are_refused() {
        let default = gains(1.6, 15.0, 5e-3);
        assert!(default.problems_on(1e-5, 1.0, 1e-3, 0.25e-3).is_empty());
        // Set P's motor is ten times lighter: the same gains are violently unstable.
        let problems = default.problems_on(1e-6, 0.1, 1e-3, 0.25e-3);
        let text = format!("{problems:?}");
        assert!(text.contains("unstable on this rig"), "{text}");
        assert!(text.contains("exceeds the rig's motor limit"), "{text}");
        // Scaled by the inertia ratio they behave as on set M.
        let scaled = PidGains {
            torque_limit: 0.1,
            ..gains(0.16, 1.5, 5e-4)
        };
        assert!(scaled.problems_on(1e-6, 0.1, 1e-3, 0.25e-3).is_empty());
        let (a, b) = (
            scaled.sampled_pole_radius(1e-6, 1e-3, 0.25e-3),
            default.sampled_pole_radius(1e-5, 1e-3, 0.25e-3),
        );
        assert!((a - b).abs() < 1e-9);
        assert!(default.sampled_pole_radius(1e-5, 1e-3, 1e-3).is_nan());
    }
}
