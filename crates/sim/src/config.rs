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
    /// No valid command for this long disarms the rig, ms.
    pub watchdog_ms: u32,
}

/// The state at power-up (motors disabled).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InitialState {
    /// Motor A twist, rad.
    pub theta_a_rad: f64,
    /// Motor B twist, rad.
    pub theta_b_rad: f64,
    /// Joint angle, degrees.
    pub theta_j_deg: f64,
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
        c.positive("joint_sensor.rad_per_count", self.joint_sensor.rad_per_count);
        c.positive("joint_sensor.range_deg", self.joint_sensor.range_deg);
        c.positive("motor_driver.nm_per_count", self.motor_driver.nm_per_count);
        c.positive("end_stops.angle_deg", self.end_stops.angle_deg);
        c.non_negative("end_stops.stiffness_nm_per_rad", self.end_stops.stiffness_nm_per_rad);
        c.non_negative("end_stops.damping_nms", self.end_stops.damping_nms);
        if self.firmware.watchdog_ms == 0 {
            c.fail("firmware.watchdog_ms", "must be > 0");
        }
        for (k, v) in [
            ("initial.theta_a_rad", self.initial.theta_a_rad),
            ("initial.theta_b_rad", self.initial.theta_b_rad),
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
