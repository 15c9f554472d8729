//! The rig parameter file (`config/rig.toml`): loading with serde + toml, and validation.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::dynamics::{EndStops, JointDamping, MotorParams, Plant};
use crate::joint::{JointModel, LinkParams};
use crate::tsa::StringParams;

/// One rig's physical parameters, as read from a rig file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigParams {
    /// Short name of the parameter set (for example `"M"`).
    pub name: String,
    /// What this rig is.
    #[serde(default)]
    pub description: String,
    /// The strings of both actuators.
    pub strings: StringParams,
    /// The link and its pulley.
    pub link: LinkParams,
    /// Both motors.
    pub motor: MotorParams,
    /// The link damping model.
    pub damping: JointDamping,
    /// Raw sensor and actuator units on the serial line, and their conversion to SI.
    pub calibration: Calibration,
    /// The serial line to the rig.
    pub serial: SerialSettings,
    /// vsj-io's deadline and safety hold.
    pub io: IoSettings,
    /// The controllers tuned for this rig.
    #[serde(default)]
    pub control: ControlSettings,
}

/// The controllers tuned for a rig: motor loop gains depend on its motor inertia and
/// torque limit, so the rig file names them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControlSettings {
    /// vsj-pid's gains file, relative to the rig file's directory (default `pid.toml`).
    pub pid_gains: String,
}

impl Default for ControlSettings {
    fn default() -> Self {
        Self {
            pid_gains: "pid.toml".to_owned(),
        }
    }
}

impl ControlSettings {
    /// The gains file for the rig file `rig_file`: `pid_gains` resolved against its
    /// directory (an absolute `pid_gains` stays as it is).
    #[must_use]
    pub fn pid_gains_path(&self, rig_file: &Path) -> PathBuf {
        rig_file
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(&self.pid_gains)
    }
}

/// vsj-io's timing and its hold law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IoSettings {
    /// How long after a sensor frame arrives vsj-io waits for the active controller's
    /// command before it applies the hold law for that cycle, us.
    pub command_deadline_us: u32,
    /// The rig's sensor frame rate, Hz (`docs/protocol.md` section 11). vsj-io measures
    /// the rate on the rig's clock and does not enable the motors while it differs from
    /// this by more than 2 %; the controllers' gains are checked at this rate.
    #[serde(default = "default_frame_rate_hz")]
    pub frame_rate_hz: f64,
    /// Whether the motors come back by themselves after the rig's watchdog tripped
    /// (`auto`), or only after the operator's `vsj arm` (`operator`). An E-stop always
    /// needs the operator.
    #[serde(default)]
    pub rearm_after_watchdog: RearmPolicy,
    /// The hold law.
    pub hold: HoldLaw,
}

fn default_frame_rate_hz() -> f64 {
    1000.0
}

/// Who re-arms the motors after a watchdog trip (`io.rearm_after_watchdog`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RearmPolicy {
    /// vsj-io re-arms the rig as soon as it answers again (the default: a watchdog trip is
    /// a lost link, not an operator's decision).
    #[default]
    Auto,
    /// The motors stay off until the operator runs `vsj arm`.
    Operator,
}

impl IoSettings {
    /// The rig's frame period, s.
    #[must_use]
    pub fn frame_period_s(&self) -> f64 {
        1.0 / self.frame_rate_hz
    }
}

/// vsj-io's hold law: each motor held where it was when the hold engaged, by a
/// torque-limited PD plus the load torque computed from the measured string force.
/// Never zero torque: the strings would unwind and the joint would go limp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoldLaw {
    /// Position gain, N m/rad.
    pub kp: f64,
    /// Velocity gain, N m s/rad.
    pub kd: f64,
    /// Torque limit of the hold, N m (at most the motor limit).
    pub torque_limit_nm: f64,
}

/// Conversion between the raw integers on the wire and SI units.
///
/// SI value = (raw - zero) * scale. Torques go the other way: raw = round(torque / scale).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Motor encoder counts per motor revolution (after quadrature decoding), both motors.
    pub encoder_counts_per_rev: f64,
    /// Encoder count of motor A at zero twist.
    pub encoder_a_zero_counts: i32,
    /// Encoder count of motor B at zero twist.
    pub encoder_b_zero_counts: i32,
    /// Force sensor scale, N per ADC count, both sensors.
    pub force_newtons_per_count: f64,
    /// Force sensor A reading at zero force, counts.
    pub force_a_zero_counts: i32,
    /// Force sensor B reading at zero force, counts.
    pub force_b_zero_counts: i32,
    /// Force sensor A's gain: it reads `gain * F` (default 1; `vsj calibrate` fits it).
    /// SI force = (raw - zero) * scale / gain.
    #[serde(default = "unit_gain", skip_serializing_if = "is_unit_gain")]
    pub force_a_gain: f64,
    /// Force sensor B's gain (default 1).
    #[serde(default = "unit_gain", skip_serializing_if = "is_unit_gain")]
    pub force_b_gain: f64,
    /// Joint sensor scale, rad per count.
    pub joint_rad_per_count: f64,
    /// Joint sensor reading at theta_j = 0, counts.
    pub joint_zero_counts: i32,
    /// Motor torque command scale, N m per DAC count.
    pub torque_nm_per_count: f64,
}

fn unit_gain() -> f64 {
    1.0
}

#[allow(clippy::trivially_copy_pass_by_ref, clippy::float_cmp)]
fn is_unit_gain(g: &f64) -> bool {
    *g == 1.0
}

impl Calibration {
    /// Motor angle (rad) from encoder counts of motor A (`b == false`) or B.
    #[inline]
    pub fn motor_angle(&self, counts: i32, b: bool) -> f64 {
        let zero = if b {
            self.encoder_b_zero_counts
        } else {
            self.encoder_a_zero_counts
        };
        (f64::from(counts) - f64::from(zero)) * std::f64::consts::TAU / self.encoder_counts_per_rev
    }
    /// Encoder counts for a motor angle (rad): the inverse of [`Calibration::motor_angle`].
    #[inline]
    pub fn motor_counts(&self, theta: f64, b: bool) -> i32 {
        let zero = if b {
            self.encoder_b_zero_counts
        } else {
            self.encoder_a_zero_counts
        };
        saturate_i32((theta * self.encoder_counts_per_rev / std::f64::consts::TAU).round() + f64::from(zero))
    }
    /// String force (N) from force sensor counts of side A (`b == false`) or B.
    #[inline]
    pub fn force(&self, counts: i32, b: bool) -> f64 {
        let (zero, gain) = if b {
            (self.force_b_zero_counts, self.force_b_gain)
        } else {
            (self.force_a_zero_counts, self.force_a_gain)
        };
        (f64::from(counts) - f64::from(zero)) * self.force_newtons_per_count / gain
    }
    /// Force sensor counts for a force (N): the inverse of [`Calibration::force`].
    #[inline]
    pub fn force_counts(&self, force: f64, b: bool) -> i32 {
        let (zero, gain) = if b {
            (self.force_b_zero_counts, self.force_b_gain)
        } else {
            (self.force_a_zero_counts, self.force_a_gain)
        };
        saturate_i32((force * gain / self.force_newtons_per_count).round() + f64::from(zero))
    }
    /// Joint angle (rad) from joint sensor counts.
    #[inline]
    pub fn joint_angle(&self, counts: i32) -> f64 {
        (f64::from(counts) - f64::from(self.joint_zero_counts)) * self.joint_rad_per_count
    }
    /// Joint sensor counts for a joint angle (rad).
    #[inline]
    pub fn joint_counts(&self, theta_j: f64) -> i32 {
        saturate_i32((theta_j / self.joint_rad_per_count).round() + f64::from(self.joint_zero_counts))
    }
    /// DAC counts for a motor torque (N m), saturating at the i32 range.
    #[inline]
    pub fn torque_counts(&self, torque: f64) -> i32 {
        saturate_i32((torque / self.torque_nm_per_count).round())
    }
    /// Motor torque (N m) for DAC counts.
    #[inline]
    pub fn torque(&self, counts: i32) -> f64 {
        f64::from(counts) * self.torque_nm_per_count
    }
}

/// `v` as i32, saturating at the range (NaN gives 0).
#[inline]
fn saturate_i32(v: f64) -> i32 {
    if v.is_nan() {
        0
    } else {
        v.clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }
}

/// Where the rig's serial line is.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SerialSettings {
    /// The device, e.g. `/dev/ttyUSB0`; `"sim"` means the pseudo-terminal that the rig
    /// simulator of the same instance announces.
    pub port: String,
    /// Line rate, baud (8N1: 10 bits per byte on the line).
    pub baud: u32,
}

/// One thing wrong with a rig file: where, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The dotted key, e.g. `link.p0_m`.
    pub key: String,
    /// Why the value is rejected.
    pub reason: String,
}

/// A rig file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read")]
    Read {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema (a missing or unknown key,
    /// a wrong type). toml's message names the key.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// toml's message, with line and column.
        message: String,
    },
    /// Values parsed but are physically invalid.
    #[error("{file}: {}", ProblemList(.problems))]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Every problem found.
        problems: Vec<Problem>,
    },
}

struct ProblemList<'a>(&'a [Problem]);

impl fmt::Display for ProblemList<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "key `{}`: {}", p.key, p.reason)?;
        }
        Ok(())
    }
}

/// Parse TOML text into `T`, naming `file` in errors. For use by every vsj config file.
pub fn parse_toml<T: serde::de::DeserializeOwned>(text: &str, file: &Path) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_path_buf(),
        message: describe_toml_error(&e, text),
    })
}

/// toml's message on one line, prefixed with the line number where it points.
fn describe_toml_error(e: &toml::de::Error, text: &str) -> String {
    let msg = e.message().trim().to_string();
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            // Name the table too: toml's "missing field" points at the table, not the key.
            let line_end = text[before.len()..].find('\n').map_or(text.len(), |i| before.len() + i);
            let table = text[..line_end]
                .lines()
                .rev()
                .map(str::trim)
                .find(|l| l.starts_with('[') && l.ends_with(']'));
            match table {
                Some(t) => format!("line {line} (in {t}): {msg}"),
                None => format!("line {line}: {msg}"),
            }
        }
        None => msg,
    }
}

/// Read and parse a TOML file into `T`, naming the file in errors.
pub fn load_toml<T: serde::de::DeserializeOwned>(file: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(file).map_err(|source| ConfigError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    parse_toml(&text, file)
}

/// Collects validation problems with their keys.
#[derive(Debug, Default)]
pub struct Checker {
    problems: Vec<Problem>,
}

impl Checker {
    /// Record a problem at `key`.
    pub fn fail(&mut self, key: &str, reason: impl Into<String>) {
        self.problems.push(Problem {
            key: key.to_string(),
            reason: reason.into(),
        });
    }

    /// Require a finite value `> 0`.
    pub fn positive(&mut self, key: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.fail(key, format!("must be a finite number > 0 (got {v})"));
        }
    }

    /// Require a finite value `>= 0`.
    pub fn non_negative(&mut self, key: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.fail(key, format!("must be a finite number >= 0 (got {v})"));
        }
    }

    /// Whether nothing has failed so far.
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// The problems, as a [`ConfigError::Invalid`] for `file`, or `Ok` if none.
    pub fn finish(self, file: &Path) -> Result<(), ConfigError> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::Invalid {
                file: file.to_path_buf(),
                problems: self.problems,
            })
        }
    }
}

impl RigParams {
    /// Load and validate a rig file.
    pub fn load(file: &Path) -> Result<RigParams, ConfigError> {
        let rig: RigParams = load_toml(file)?;
        rig.validate(file)?;
        Ok(rig)
    }

    /// Parse and validate rig TOML text; `file` is used in error messages.
    pub fn from_toml_str(text: &str, file: &Path) -> Result<RigParams, ConfigError> {
        let rig: RigParams = parse_toml(text, file)?;
        rig.validate(file)?;
        Ok(rig)
    }

    /// Check every value; all problems are reported at once.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let mut c = Checker::default();
        self.check(&mut c);
        c.finish(file)
    }

    /// Add this rig's problems to `c` (for files that embed a rig).
    pub fn check(&self, c: &mut Checker) {
        let s = &self.strings;
        c.positive("strings.radius_m", s.radius_m);
        c.positive("strings.unloaded_length_m", s.unloaded_length_m);
        c.positive("strings.stiffness_n", s.stiffness_n);
        let l = &self.link;
        c.positive("link.pulley_radius_m", l.pulley_radius_m);
        c.positive("link.p0_m", l.p0_m);
        c.positive("link.inertia_kg_m2", l.inertia_kg_m2);
        if !(l.theta_max_deg.is_finite() && l.theta_max_deg > 0.0 && l.theta_max_deg < 90.0) {
            c.fail(
                "link.theta_max_deg",
                format!("must be in (0, 90) degrees (got {})", l.theta_max_deg),
            );
        }
        let m = &self.motor;
        c.positive("motor.inertia_kg_m2", m.inertia_kg_m2);
        c.non_negative("motor.viscous_friction_nms", m.viscous_friction_nms);
        c.positive("motor.torque_max_nm", m.torque_max_nm);
        c.non_negative("motor.theta_min_rad", m.theta_min_rad);
        c.positive("motor.theta_max_rad", m.theta_max_rad);
        if m.theta_max_rad <= m.theta_min_rad {
            c.fail(
                "motor.theta_max_rad",
                format!(
                    "must exceed motor.theta_min_rad ({} <= {})",
                    m.theta_max_rad, m.theta_min_rad
                ),
            );
        }
        match self.damping {
            JointDamping::None => {}
            JointDamping::Constant { b_nms } => c.non_negative("damping.b_nms", b_nms),
            JointDamping::Tension { b0_nms, per_newton_nms } => {
                c.non_negative("damping.b0_nms", b0_nms);
                c.non_negative("damping.per_newton_nms", per_newton_nms);
            }
        }
        let cal = &self.calibration;
        c.positive("calibration.encoder_counts_per_rev", cal.encoder_counts_per_rev);
        c.positive("calibration.force_newtons_per_count", cal.force_newtons_per_count);
        for (key, gain) in [
            ("calibration.force_a_gain", cal.force_a_gain),
            ("calibration.force_b_gain", cal.force_b_gain),
        ] {
            if !(gain.is_finite() && (0.5..=2.0).contains(&gain)) {
                c.fail(key, "must be within 0.5..2 (a sensor's gain error)");
            }
        }
        c.positive("calibration.joint_rad_per_count", cal.joint_rad_per_count);
        c.positive("calibration.torque_nm_per_count", cal.torque_nm_per_count);
        if cal.torque_nm_per_count > 0.0 && m.torque_max_nm / cal.torque_nm_per_count > f64::from(i32::MAX) {
            c.fail(
                "calibration.torque_nm_per_count",
                "too small: the torque limit would overflow the 32-bit DAC value",
            );
        }
        if self.serial.port.trim().is_empty() {
            c.fail("serial.port", "must name a device (e.g. /dev/ttyUSB0) or \"sim\"");
        }
        if self.serial.baud == 0 {
            c.fail("serial.baud", "must be > 0");
        }
        if self.io.command_deadline_us == 0 {
            c.fail("io.command_deadline_us", "must be > 0");
        }
        if !(self.io.frame_rate_hz.is_finite() && (1.0..=100_000.0).contains(&self.io.frame_rate_hz)) {
            c.fail("io.frame_rate_hz", "must be within 1..=100000 Hz");
        }
        c.non_negative("io.hold.kp", self.io.hold.kp);
        c.non_negative("io.hold.kd", self.io.hold.kd);
        c.positive("io.hold.torque_limit_nm", self.io.hold.torque_limit_nm);
        if self.io.hold.torque_limit_nm > m.torque_max_nm {
            c.fail(
                "io.hold.torque_limit_nm",
                format!("must not exceed motor.torque_max_nm = {}", m.torque_max_nm),
            );
        }
        if self.control.pid_gains.trim().is_empty() {
            c.fail("control.pid_gains", "must name a gains file (e.g. \"pid.toml\")");
        }
        if !c.ok() {
            return; // the geometric checks below assume positive values
        }
        if l.p0_m >= s.unloaded_length_m {
            c.fail(
                "link.p0_m",
                format!(
                    "p0 = {} m must be shorter than the unloaded string length {} m: the untwisted \
                     transmission would already be stretched, and twisting could never set the tension",
                    l.p0_m, s.unloaded_length_m
                ),
            );
            return;
        }
        let travel = l.pulley_radius_m * l.theta_max();
        if travel >= l.p0_m {
            c.fail(
                "link.pulley_radius_m",
                format!(
                    "r_j * theta_max = {travel:.4} m reaches p0 = {} m: a transmission length would \
                     drop to zero inside the joint range",
                    l.p0_m
                ),
            );
            return;
        }
        let onset = s.taut_onset_angle(l.p0_m - travel);
        if m.theta_max_rad <= onset {
            c.fail(
                "motor.theta_max_rad",
                format!(
                    "{} rad cannot make the strings taut at the joint limit (needs more than {onset:.1} rad)",
                    m.theta_max_rad
                ),
            );
        }
    }

    /// The static joint model of this rig.
    pub fn joint(&self) -> JointModel {
        JointModel {
            strings: self.strings,
            link: self.link,
        }
    }

    /// The full dynamics of this rig, without end stops.
    pub fn plant(&self) -> Plant {
        Plant {
            joint: self.joint(),
            motor: self.motor,
            damping: self.damping,
            end_stops: None,
        }
    }

    /// The full dynamics of this rig with the given end stops.
    pub fn plant_with_stops(&self, stops: EndStops) -> Plant {
        Plant {
            end_stops: Some(stops),
            ..self.plant()
        }
    }
}
