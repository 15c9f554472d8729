//! The paper's identification experiments (sec. V), run on a live vsj instance.
//!
//! - [`release`]: hold `theta_j = 0` at a stiffness, deflect the link, release it, fit
//!   eq. (19) to the free response (Fig. 6). On the simulator the deflection is an
//!   external torque on the bus; on a real rig the operator deflects and releases by hand.
//! - [`table`]: release tests at several stiffnesses (Table I).
//! - [`sweep`]: a logarithmic chirp on motor A's position reference or on the joint
//!   angle; the frequency response and a second-order low-pass fit (Fig. 7, Fig. 8); for
//!   the joint, eq. (18) with the identified `k_j`, `b_j` beside it.
//!
//! A [`Lab`] is the bus session every experiment runs in: it reads the sensor samples,
//! sends setpoints, the simulator's external torque and (for sweeps) the motor
//! references, and leaves the rig safe when an experiment stops early
//! ([`Lab::make_safe`], called by [`run_safely`]). The numerics are in `vsj-ident`; this
//! crate takes the records and writes each experiment's directory: `report.md`, the
//! figures, the raw data as CSV and `result.json`.
//!
//! [`offline`] re-analyses a release test from a recording of the stack (`vsj identify
//! release --from FILE`) with the same analysis as the live run.
//!
//! A sweep publishes the motor references itself (`setpoint_id` =
//! `MotorReference::EXPERIMENT_SETPOINT_ID`): the inverter stands aside while such
//! references arrive (see `docs/identification.md`).
#![warn(missing_docs)]
#![forbid(unsafe_code)]

pub mod calibrate;
mod files;
pub mod offline;
mod progress;
pub mod release;
mod release_report;
mod session;
pub mod sweep;
mod sweep_report;
mod sweep_run;
pub mod table;

pub use files::output_dir;
pub use release::{ReleaseOptions, ReleaseResult};
pub use session::Lab;
pub use sweep::{SweepOptions, SweepResult, SweepTarget};
pub use table::TableResult;

/// Why an experiment could not run or stopped.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    /// Ctrl-C or SIGTERM.
    #[error("interrupted")]
    Interrupted,
    /// No sensor samples: the stack is not up.
    #[error("no sensor samples in instance `{0}` (is the stack up? `vsj up`)")]
    NoSamples(String),
    /// The sensor samples stopped for 2 s.
    #[error("sensor samples stopped arriving (is the stack still up?)")]
    SamplesStopped,
    /// The experiment's options are out of their range.
    #[error("{0}")]
    BadOptions(String),
    /// The inverter rejected a setpoint.
    #[error(
        "setpoint {:.2} deg, {stiffness} N m/rad rejected ({reason}); feasible there: {feasible_min:.3}..{feasible_max:.3} N m/rad",
        theta_j.to_degrees()
    )]
    Rejected {
        /// Joint angle asked, rad.
        theta_j: f64,
        /// Stiffness asked, N m/rad.
        stiffness: f64,
        /// The inverter's reason.
        reason: String,
        /// Feasible stiffness range at that angle, N m/rad.
        feasible_min: f64,
        /// See `feasible_min`.
        feasible_max: f64,
    },
    /// The joint kept moving.
    #[error("the joint did not settle within {timeout_s:.0} s (moving over {moving_deg:.3} deg)")]
    NotSettled {
        /// How long it was given, s.
        timeout_s: f64,
        /// Its range of motion over the last 0.3 s, deg.
        moving_deg: f64,
    },
    /// A release by hand was not seen.
    #[error("no release detected within 120 s")]
    NoRelease,
    /// No inverter publishes motor references.
    #[error("no motor references on the bus: is the inverter running?")]
    NoReferences,
    /// The static load leaves no torque for the sweep.
    #[error("no torque left for the sweep: the static load is {load:.3} N m of {limit:.3} N m")]
    NoTorqueBudget {
        /// Static load torque, N m.
        load: f64,
        /// Motor torque limit, N m.
        limit: f64,
    },
    /// The inverter goes on publishing while an experiment does.
    #[error(
        "the inverter keeps publishing motor references (setpoint {setpoint_id}) while the experiment does: \
         it must pause for references with setpoint_id {} (docs/identification.md)",
        vsj_bus::MotorReference::EXPERIMENT_SETPOINT_ID
    )]
    InverterNotStandingAside {
        /// The inverter's setpoint id.
        setpoint_id: u64,
    },
    /// The joint target of a sweep cannot be inverted.
    #[error("the sweep reaches {:.1} deg", theta_j.to_degrees())]
    Unreachable {
        /// Joint angle, rad.
        theta_j: f64,
        /// Why.
        source: vsj_control::InversionError,
    },
    /// A fit, an analysis or a figure failed.
    #[error("{what}")]
    Ident {
        /// What was being done.
        what: &'static str,
        /// Why.
        source: vsj_ident::IdentError,
    },
    /// A file could not be read or written.
    #[error("{path}")]
    File {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A file's contents are not what was expected.
    #[error("{path}: {message}")]
    BadFile {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// Opening the bus failed.
    #[error("cannot open the bus")]
    Open(#[from] vsj_bus::OpenError),
    /// A port failed.
    #[error(transparent)]
    Port(#[from] vsj_bus::PortError),
    /// Publishing failed.
    #[error(transparent)]
    Publish(#[from] vsj_bus::PublishError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] vsj_bus::ReceiveError),
    /// Waiting failed.
    #[error(transparent)]
    Wait(#[from] vsj_bus::WaitError),
    /// A request to the inverter failed.
    #[error(transparent)]
    Client(#[from] vsj_bus::client::ClientError),
    /// The experiment stopped; the rig was left as `safe` says.
    #[error("experiment stopped ({safe})")]
    Stopped {
        /// What [`Lab::make_safe`] did.
        safe: String,
        /// Why it stopped.
        source: Box<LabError>,
    },
    /// Interrupted; the rig was left as `safe` says.
    #[error("interrupted: {safe}")]
    InterruptedSafe {
        /// What [`Lab::make_safe`] did.
        safe: String,
    },
}

impl LabError {
    /// A failed identification step, saying what it was.
    pub(crate) fn ident(what: &'static str) -> impl FnOnce(vsj_ident::IdentError) -> LabError {
        move |source| LabError::Ident { what, source }
    }

    /// A failed file operation on `path`.
    pub(crate) fn file(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LabError + '_ {
        move |source| LabError::File {
            path: path.display().to_string(),
            source,
        }
    }
}

/// Runs `experiment` in `lab`; if it fails or is interrupted, leaves the rig safe first
/// ([`Lab::make_safe`]) and says so in the error.
pub fn run_safely<T>(lab: &mut Lab, experiment: impl FnOnce(&mut Lab) -> Result<T, LabError>) -> Result<T, LabError> {
    match experiment(lab) {
        Ok(v) => Ok(v),
        Err(LabError::Interrupted) => Err(LabError::InterruptedSafe { safe: lab.make_safe() }),
        Err(e) => Err(LabError::Stopped {
            safe: lab.make_safe(),
            source: Box::new(e),
        }),
    }
}
