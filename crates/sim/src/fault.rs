//! Faults injected into the simulated rig on purpose (`vsj fault`, tests): what each
//! does, and a [`FaultWindow`] that measures the transient after one.

use crate::rig::Truth;

/// The longest sensor fault that can be injected, us (60 s).
pub const MAX_SENSOR_FAULT_US: u64 = 60_000_000;

/// One fault, applied with [`Rig::inject`](crate::Rig::inject).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// For `duration_us` of rig time the rig sets SENSOR_FAULT and reports a bogus
    /// `encoder_a` of 0 counts (1 us to [`MAX_SENSOR_FAULT_US`]).
    Sensor {
        /// How long, us.
        duration_us: u64,
    },
    /// The emergency stop is pressed: motors off, DISARMED and ESTOP while pressed.
    EstopPress,
    /// The emergency stop is released: ESTOP clears, the rig stays DISARMED until the
    /// host re-arms it (section 12).
    EstopRelease,
    /// The rig power-cycles: seq and rig time restart at 0, the firmware at power-up
    /// (disarmed, motors off); the joint stays where it is.
    Restart,
}

/// A fault that cannot be injected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FaultError {
    /// The sensor fault's duration is outside 1 us ..= [`MAX_SENSOR_FAULT_US`].
    #[error("a sensor fault lasts 1 us to {} s (got {got} us)", MAX_SENSOR_FAULT_US / 1_000_000)]
    Duration {
        /// The duration asked for, us.
        got: u64,
    },
}

impl Fault {
    /// A sensor fault of `duration_us`, checked.
    ///
    /// # Errors
    /// [`FaultError::Duration`] outside 1 us ..= [`MAX_SENSOR_FAULT_US`].
    pub fn sensor(duration_us: u64) -> Result<Fault, FaultError> {
        if (1..=MAX_SENSOR_FAULT_US).contains(&duration_us) {
            Ok(Fault::Sensor { duration_us })
        } else {
            Err(FaultError::Duration { got: duration_us })
        }
    }

    /// A short name for logs: `sensor 550 ms`, `estop press`, `estop release`, `restart`.
    #[must_use]
    pub fn describe(&self) -> String {
        match self {
            Fault::Sensor { duration_us } => format!("sensor fault for {} ms", *duration_us as f64 / 1000.0),
            Fault::EstopPress => "E-stop pressed".into(),
            Fault::EstopRelease => "E-stop released".into(),
            Fault::Restart => "rig restart".into(),
        }
    }
}

/// The transient after a fault, from the ground truth of every frame since it: the
/// peak |applied torque| of each motor and how far each motor moved from where it was
/// when the fault came.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultWindow {
    /// The fault.
    pub fault: Fault,
    /// Simulated time when it was injected (continuous across restarts), us.
    pub start_us: u64,
    /// Simulated time of the last frame seen, us.
    pub end_us: u64,
    /// Motor angles when it was injected, rad.
    pub theta0: (f64, f64),
    /// Peak |applied torque| of motors A and B since, N m.
    pub peak_torque_nm: (f64, f64),
    /// Largest |motor angle - angle at injection| of motors A and B since, rad.
    pub max_motion_rad: (f64, f64),
}

impl FaultWindow {
    /// A window opening at `start_us` (continuous simulated time) with `truth` as the
    /// rig was then.
    #[must_use]
    pub fn open(fault: Fault, start_us: u64, truth: &Truth) -> FaultWindow {
        FaultWindow {
            fault,
            start_us,
            end_us: start_us,
            theta0: (truth.state.theta_a, truth.state.theta_b),
            peak_torque_nm: (0.0, 0.0),
            max_motion_rad: (0.0, 0.0),
        }
    }

    /// Takes in the truth of one frame at continuous simulated time `now_us`.
    pub fn observe(&mut self, now_us: u64, truth: &Truth) {
        self.end_us = now_us;
        let max = |a: f64, b: f64| if b.is_finite() { a.max(b.abs()) } else { a };
        self.peak_torque_nm = (
            max(self.peak_torque_nm.0, truth.torque_a),
            max(self.peak_torque_nm.1, truth.torque_b),
        );
        self.max_motion_rad = (
            max(self.max_motion_rad.0, truth.state.theta_a - self.theta0.0),
            max(self.max_motion_rad.1, truth.state.theta_b - self.theta0.1),
        );
    }
}

impl std::fmt::Display for FaultWindow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} over {:.3} s: peak |torque| A {:.3} B {:.3} N m, max |motor motion| A {:.3} B {:.3} rad",
            self.fault.describe(),
            self.end_us.saturating_sub(self.start_us) as f64 * 1e-6,
            self.peak_torque_nm.0,
            self.peak_torque_nm.1,
            self.max_motion_rad.0,
            self.max_motion_rad.1,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sensor_fault_durations_are_checked() {
        assert_eq!(Fault::sensor(550_000), Ok(Fault::Sensor { duration_us: 550_000 }));
        assert_eq!(Fault::sensor(0), Err(FaultError::Duration { got: 0 }));
        assert!(Fault::sensor(MAX_SENSOR_FAULT_US).is_ok());
        assert!(Fault::sensor(MAX_SENSOR_FAULT_US + 1).is_err());
        assert_eq!(
            Fault::sensor(550_000).map(|f| f.describe()),
            Ok("sensor fault for 550 ms".into())
        );
    }

    #[test]
    fn a_window_keeps_the_peaks_of_torque_and_motion() {
        let mut t = Truth::default();
        t.state.theta_a = 480.0;
        t.state.theta_b = 470.0;
        let mut w = FaultWindow::open(Fault::Restart, 1_000, &t);
        t.torque_a = -0.4;
        t.torque_b = 0.2;
        t.state.theta_a = 480.3;
        w.observe(2_000, &t);
        t.torque_a = 0.1;
        t.state.theta_a = 479.9;
        t.state.theta_b = 469.5;
        w.observe(3_000, &t);
        assert_eq!(w.peak_torque_nm, (0.4, 0.2));
        assert!((w.max_motion_rad.0 - 0.3).abs() < 1e-9 && (w.max_motion_rad.1 - 0.5).abs() < 1e-9);
        assert_eq!(w.end_us, 3_000);
        assert!(
            w.to_string()
                .starts_with("rig restart over 0.002 s: peak |torque| A 0.400"),
            "{w}"
        );
    }
}
