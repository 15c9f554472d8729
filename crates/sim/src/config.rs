//! `config/sim.toml`: the simulated rig's sensors, firmware, initial state and faults.

use std::path::Path;

use serde::{Deserialize, Serialize};
use vsj_model::config::{Checker, ConfigError, load_toml, parse_toml};

/// The simulator's configuration. Physics comes from the rig file; this file says how
/// the simulated hardware measures and misbehaves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Integration and frame rates.
    pub timing: Timing,
    /// Motor encoders.
    pub encoder: EncoderModel,
    /// String force sensors.
    pub force_sensor: ForceSensorModel,
    /// Absolute joint angle sensor.
    pub joint_sensor: JointSensorModel,
    /// Motor drivers.
    pub motor_driver: MotorDriverModel,
    /// Mechanical end stops of the link.
    pub end_stops: EndStopModel,
    /// Firmware behaviour.
    pub firmware: FirmwareModel,
    /// State at power-up.
    pub initial: InitialState,
    /// Faults injected on purpose, for tests.
    pub faults: Faults,
}

/// Integration and frame rates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Plant integration rate (RK4 steps per second), Hz. At least 10 kHz.
    pub physics_rate_hz: u32,
    /// Sensor frames per second, Hz. Must divide `physics_rate_hz`.
    pub frame_rate_hz: u32,
}

/// The motor encoders.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EncoderModel {
    /// Counts per motor revolution (after quadrature).
    pub counts_per_rev: f64,
}

/// The string force sensors: `raw = zero + round((F + bias + noise) / scale)`, clipped to
/// the ADC range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSensorModel {
    /// N per count.
    pub newtons_per_count: f64,
    /// Reading at zero force, counts.
    pub zero_counts: i32,
    /// Highest reading (ADC full scale), counts; readings saturate at 0 and this.
    pub full_scale_counts: i32,
    /// Standard deviation of white Gaussian noise, N.
    pub noise_std_n: f64,
    /// Constant offset error of sensor A, N.
    pub bias_a_n: f64,
    /// Constant offset error of sensor B, N.
    pub bias_b_n: f64,
    /// Gain error of sensor A: it reads `gain_a * F + bias_a_n` (default 1).
    #[serde(default = "unit_gain")]
    pub gain_a: f64,
    /// Gain error of sensor B (default 1).
    #[serde(default = "unit_gain")]
    pub gain_b: f64,
}

fn unit_gain() -> f64 {
    1.0
}

/// The absolute joint sensor: `raw = zero + round(theta_j / scale)`, saturating at the
/// edge of its range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointSensorModel {
    /// rad per count.
    pub rad_per_count: f64,
    /// Reading at theta_j = 0, counts.
    pub zero_counts: i32,
    /// Measuring range `+-range_deg`, degrees; outside it the reading saturates.
    pub range_deg: f64,
}

/// The motor drivers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorDriverModel {
    /// N m per DAC count of a torque command.
    pub nm_per_count: f64,
}

/// Mechanical end stops just past the joint range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EndStopModel {
    /// Where the stops engage, `|theta_j|`, degrees.
    pub angle_deg: f64,
    /// Contact stiffness, N m/rad.
    pub stiffness_nm_per_rad: f64,
    /// Contact damping, N m s/rad.
    pub damping_nms: f64,
}

/// Firmware behaviour.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FirmwareModel {
    /// No valid command for this long disarms the rig, ms. 0: the watchdog never trips
    /// (a deliberately non-conforming firmware, for conformance-check tests).
    pub watchdog_ms: u32,
    /// Apply commands that arrive out of order instead of ignoring them
    /// (`docs/protocol.md` section 11): a deliberately non-conforming firmware, for
    /// conformance-check tests. Default false.
    #[serde(default)]
    pub accept_out_of_order: bool,
}

impl FirmwareModel {
    /// Whether this firmware breaks a rule of `docs/protocol.md` on purpose; the names
    /// of the rules it breaks.
    #[must_use]
    pub fn non_conforming(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.watchdog_ms == 0 {
            v.push("no command watchdog (section 12)");
        }
        if self.accept_out_of_order {
            v.push("applies out-of-order commands (section 11)");
        }
        v
    }
}

/// The state at power-up (motors disabled).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// Each motor's twist this far below the twist at which its string becomes taut at
    /// `theta_j_deg` (strings slack), rad; used for a motor without an explicit angle,
    /// so the simulator starts slack on any rig file.
    #[serde(default = "default_slack_rad")]
    pub slack_rad: f64,
    /// Motor A twist, rad (default: from `slack_rad`).
    #[serde(default)]
    pub theta_a_rad: Option<f64>,
    /// Motor B twist, rad (default: from `slack_rad`).
    #[serde(default)]
    pub theta_b_rad: Option<f64>,
    /// Joint angle, degrees.
    pub theta_j_deg: f64,
}

fn default_slack_rad() -> f64 {
    4.0
}

impl InitialState {
    /// The motor twists at power-up on `rig`, rad: the explicit ones, else `slack_rad`
    /// below each string's taut onset `sqrt(L0^2 - p^2) / r` at the initial joint angle.
    #[must_use]
    pub fn motor_angles(&self, rig: &vsj_model::RigParams) -> (f64, f64) {
        let joint = rig.joint();
        let (pa, pb) = joint.lengths(self.theta_j_deg.to_radians());
        let (l0, r) = (rig.strings.unloaded_length_m, rig.strings.radius_m);
        let onset = |p: f64| (l0 * l0 - p * p).max(0.0).sqrt() / r;
        let slack = |p: f64| (onset(p) - self.slack_rad).max(rig.motor.theta_min_rad);
        (
            self.theta_a_rad.unwrap_or_else(|| slack(pa)),
            self.theta_b_rad.unwrap_or_else(|| slack(pb)),
        )
    }
}

/// Faults injected on purpose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Faults {
    /// Probability that a sensor frame gets one byte flipped on the line (0 = never).
    pub corrupt_probability: f64,
    /// Seed of the noise and fault generator.
    pub seed: u64,
}

impl SimConfig {
    /// Load and validate a simulator file.
    pub fn load(file: &Path) -> Result<SimConfig, ConfigError> {
        let c: SimConfig = load_toml(file)?;
        c.validate(file)?;
        Ok(c)
    }

    /// Parse and validate simulator TOML text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<SimConfig, ConfigError> {
        let c: SimConfig = parse_toml(text, file)?;
        c.validate(file)?;
        Ok(c)
    }

    /// Check every value; all problems at once.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let mut c = Checker::default();
        let t = &self.timing;
        if t.physics_rate_hz < 10_000 {
            c.fail(
                "timing.physics_rate_hz",
                format!("must be at least 10000 Hz (got {})", t.physics_rate_hz),
            );
        }
        if t.frame_rate_hz == 0
            || t.frame_rate_hz > t.physics_rate_hz
            || !t.physics_rate_hz.is_multiple_of(t.frame_rate_hz)
        {
            c.fail(
                "timing.frame_rate_hz",
                format!(
                    "must be > 0 and divide timing.physics_rate_hz = {} (got {})",
                    t.physics_rate_hz, t.frame_rate_hz
                ),
            );
        }
        c.positive("encoder.counts_per_rev", self.encoder.counts_per_rev);
        let f = &self.force_sensor;
        c.positive("force_sensor.newtons_per_count", f.newtons_per_count);
        c.non_negative("force_sensor.noise_std_n", f.noise_std_n);
        if f.full_scale_counts <= f.zero_counts || f.zero_counts < 0 {
            c.fail(
                "force_sensor.full_scale_counts",
                "must exceed force_sensor.zero_counts, which must be >= 0",
            );
        }
        for (k, v) in [
            ("force_sensor.bias_a_n", f.bias_a_n),
            ("force_sensor.bias_b_n", f.bias_b_n),
        ] {
            if !v.is_finite() {
                c.fail(k, "must be finite");
            }
        }
        c.positive("force_sensor.gain_a", f.gain_a);
        c.positive("force_sensor.gain_b", f.gain_b);
        c.positive("joint_sensor.rad_per_count", self.joint_sensor.rad_per_count);
        c.positive("joint_sensor.range_deg", self.joint_sensor.range_deg);
        c.positive("motor_driver.nm_per_count", self.motor_driver.nm_per_count);
        c.positive("end_stops.angle_deg", self.end_stops.angle_deg);
        c.non_negative("end_stops.stiffness_nm_per_rad", self.end_stops.stiffness_nm_per_rad);
        c.non_negative("end_stops.damping_nms", self.end_stops.damping_nms);
        c.non_negative("initial.slack_rad", self.initial.slack_rad);
        for (k, v) in [
            ("initial.theta_a_rad", self.initial.theta_a_rad.unwrap_or(0.0)),
            ("initial.theta_b_rad", self.initial.theta_b_rad.unwrap_or(0.0)),
            ("initial.theta_j_deg", self.initial.theta_j_deg),
        ] {
            if !v.is_finite() {
                c.fail(k, "must be finite");
            }
        }
        if !(0.0..=1.0).contains(&self.faults.corrupt_probability) {
            c.fail(
                "faults.corrupt_probability",
                format!("must be in [0, 1] (got {})", self.faults.corrupt_probability),
            );
        }
        c.finish(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn config(file: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../config")
            .join(file)
    }

    #[test]
    fn the_simulator_starts_slack_on_either_rig_file() {
        let sim = SimConfig::load(&config("sim.toml")).expect("sim.toml");
        for rig_file in ["rig.toml", "rig-dyneema.toml"] {
            let rig = vsj_model::RigParams::load(&config(rig_file)).expect("rig");
            let (a, b) = sim.initial.motor_angles(&rig);
            let joint = rig.joint();
            let theta_j = sim.initial.theta_j_deg.to_radians();
            let state = joint.state(a, b, theta_j);
            assert!(!state.a.taut && !state.b.taut, "{rig_file}: {state:?}");
            // ... and only `slack_rad` from taut: 5 rad more twist makes both taut.
            let state = joint.state(a + 5.0, b + 5.0, theta_j);
            assert!(state.a.taut && state.b.taut, "{rig_file}: {state:?}");
            assert!(
                a >= rig.motor.theta_min_rad && a < rig.motor.theta_max_rad,
                "{rig_file}: {a}"
            );
        }
        // Set M: the onset is 484.1 rad at 0 deg.
        let rig = vsj_model::RigParams::load(&config("rig.toml")).expect("rig");
        let (a, _) = sim.initial.motor_angles(&rig);
        assert!((a - 480.1).abs() < 0.1, "{a}");
        // Explicit angles win.
        let explicit = InitialState {
            theta_a_rad: Some(300.0),
            ..sim.initial
        };
        assert_eq!(explicit.motor_angles(&rig).0, 300.0);
    }
}
