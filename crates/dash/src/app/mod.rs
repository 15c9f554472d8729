//! The dashboard's state: latest samples, chart history, the event log, the control
//! target. Pure: [`App::update`] takes a [`Snapshot`] and the clock it carries, never
//! the bus or the terminal, so tests drive it with synthetic samples.
//!
//! [`App`] and [`App::update`] are here; the parts of the state, each with the methods
//! that fold into it and its tests, are in submodules whose items are re-exported:
//! - `intake`: the newest samples, setpoints and verdicts, port and hold transitions,
//!   health reports, live or stale.
//! - `history`: the chart series ([`Series`], [`Charts`]).
//! - `events`: the event log ([`LogEntry`], [`Severity`]).
//! - `processes`: the process rows ([`ProcessRow`]) and their events.
//! - `control`: the control target and the keys' actions ([`Action`], [`Command`],
//!   [`Control`], [`SendState`], [`Prompt`]).
//! - `safety`: vsj-io's safety state: live or stale values, the [`Banner`] under the
//!   header (motors off and how to arm them), safety events.

mod control;
mod events;
mod history;
mod intake;
mod processes;
mod safety;

use std::collections::VecDeque;

use vsj_bus::{
    Health, IoStatus, JointSetpoint, MotorReference, ProcessTable, SensorSample, SetpointStatus, SimTruth,
    StiffnessEstimate,
};

pub use control::{
    ANGLE_STEP_RAD, AUTO_SEND_DELAY_NS, Action, Command, Control, Prompt, SETPOINT_ANSWER_NS, STIFFNESS_STEP, SendState,
};
pub use events::{BRIEF_HOLD_NS, EVENT_CAPACITY, LogEntry, Severity, clock_utc};
pub use history::{CHART_POINT_NS, Charts, Series};
pub use intake::HEALTH_STALE_NS;
pub use processes::{ProcessRow, TABLE_STALE_NS};
pub use safety::Banner;

/// No sensor sample for this long: the stack is shown as not running.
pub const STALE_AFTER_NS: u64 = 1_000_000_000;
/// A string counts as taut above this force, N.
pub const TAUT_FORCE_N: f64 = 0.5;

/// Everything the feed read from the bus in one tick, plus the clocks of that moment.
/// Streams hold every sample since the last tick, oldest first.
#[derive(Debug, Clone, Default)]
pub struct Snapshot {
    /// `CLOCK_MONOTONIC` at the poll, ns ([`vsj_bus::monotonic_ns`]).
    pub now_ns: u64,
    /// Wall clock at the poll, ms since the Unix epoch (event timestamps, UTC).
    pub wall_ms: u64,
    /// Sensor samples.
    pub sensors: Vec<SensorSample>,
    /// Motor references.
    pub references: Vec<MotorReference>,
    /// Stiffness estimates.
    pub stiffness: Vec<StiffnessEstimate>,
    /// Simulator truth.
    pub truth: Vec<SimTruth>,
    /// vsj-io status reports.
    pub io: Vec<IoStatus>,
    /// Joint setpoints seen on the bus (from anyone).
    pub setpoints: Vec<JointSetpoint>,
    /// The inverter's verdicts.
    pub setpoint_status: Vec<SetpointStatus>,
    /// Health reports.
    pub health: Vec<Health>,
    /// The newest process table, if one arrived.
    pub processes: Option<ProcessTable>,
    /// A problem of the feed itself (cannot open the bus, receive failed), if any.
    pub feed_error: Option<String>,
    /// The instance is a replay (`vsj replay`): `replay of FILE (vsj replay, pid N)`.
    pub replay: Option<String>,
}

/// What the dashboard is told at start.
#[derive(Debug, Clone, PartialEq)]
pub struct AppConfig {
    /// The instance watched (shown in the header and the "not running" notice).
    pub instance: String,
    /// Keys may change the setpoint and start a swap.
    pub control: bool,
    /// Plain characters only.
    pub ascii: bool,
    /// Chart time window, s.
    pub window_s: f64,
}

impl Default for AppConfig {
    fn default() -> Self {
        Self {
            instance: vsj_bus::DEFAULT_INSTANCE.to_owned(),
            control: false,
            ascii: false,
            window_s: 10.0,
        }
    }
}

/// Whether the program keeps running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    /// Drawing and polling.
    Running,
    /// `q` or Ctrl-C: leave the loop and restore the terminal.
    Quit,
}

/// Whether the stack is delivering data.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// No sensor sample seen yet.
    Waiting,
    /// Sensor samples are arriving.
    Live,
    /// The last sensor sample is older than [`STALE_AFTER_NS`]; since when (ns).
    Stale {
        /// Monotonic time of the last sensor sample received, ns.
        last_ns: u64,
    },
}

/// The setpoint the inverter tracks, as far as the dash knows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveSetpoint {
    /// Joint angle, rad.
    pub theta_j: f64,
    /// Stiffness, N m/rad.
    pub stiffness: f64,
    /// Feasible stiffness range at the angle, if the inverter said.
    pub feasible: Option<(f64, f64)>,
    /// Known from a [`SetpointStatus`] (true) or only from a [`JointSetpoint`] seen.
    pub confirmed: bool,
}

/// The dashboard state.
#[derive(Debug, Clone)]
pub struct App {
    /// Settings from the command line.
    pub config: AppConfig,
    /// Running or quitting.
    pub state: RunState,
    /// Whether data arrives.
    pub link: Link,
    /// Charts frozen by `p`, if paused.
    pub frozen: Option<Charts>,
    /// Live chart histories.
    pub charts: Charts,
    /// Monotonic time of the latest snapshot, ns.
    pub now_ns: u64,
    /// Wall clock of the latest snapshot, ms since the epoch.
    pub wall_ms: u64,
    /// Newest sensor sample.
    pub sensor: Option<SensorSample>,
    /// Newest motor reference.
    pub reference: Option<MotorReference>,
    /// Newest stiffness estimate.
    pub stiffness: Option<StiffnessEstimate>,
    /// Newest simulator truth, and when it arrived (ns).
    pub truth: Option<(SimTruth, u64)>,
    /// Newest vsj-io status.
    pub io: Option<IoStatus>,
    /// Newest process table, and when it arrived (ns).
    pub processes: Option<(ProcessTable, u64)>,
    /// The rig file vsj-io runs on, read when its pid changes (`None`: unknown).
    pub rig_file: Option<(u32, crate::status::RigFile)>,
    /// Latest health report per pid, and when each arrived (ns).
    pub health: Vec<(Health, u64)>,
    /// The setpoint in effect.
    pub active: Option<ActiveSetpoint>,
    /// The control target (control mode only).
    pub control: Option<Control>,
    /// The question on the screen, waiting for `y` or `n`.
    pub prompt: Option<Prompt>,
    /// Event log, newest first.
    pub events: VecDeque<LogEntry>,
    /// The latest feed problem, if any.
    pub feed_error: Option<String>,
    /// The instance is a replay: what it replays ([`Snapshot::replay`]).
    pub replay: Option<String>,
    /// Frames drawn (for the dash's own health report).
    pub frames: u64,
    /// Something changed since the last draw.
    pub dirty: bool,
    t0_ns: Option<u64>,
    last_sensor_ns: Option<u64>,
    last_point_ns: u64,
    hold: Option<bool>,
    hold_since_ns: u64,
    controller: Option<u64>,
    recent_setpoints: VecDeque<JointSetpoint>,
    answered: VecDeque<(u64, u64, u64, u32, u8)>,
    commands: Vec<Command>,
}

impl App {
    /// A dashboard that has seen nothing yet.
    #[must_use]
    pub fn new(config: AppConfig) -> Self {
        let control = config.control.then(Control::default);
        Self {
            config,
            state: RunState::Running,
            link: Link::Waiting,
            frozen: None,
            charts: Charts::default(),
            now_ns: 0,
            wall_ms: 0,
            sensor: None,
            reference: None,
            stiffness: None,
            truth: None,
            io: None,
            processes: None,
            rig_file: None,
            health: Vec::new(),
            active: None,
            control,
            prompt: None,
            events: VecDeque::new(),
            feed_error: None,
            replay: None,
            frames: 0,
            dirty: true,
            t0_ns: None,
            last_sensor_ns: None,
            last_point_ns: 0,
            hold: None,
            hold_since_ns: 0,
            controller: None,
            recent_setpoints: VecDeque::new(),
            answered: VecDeque::new(),
            commands: Vec::new(),
        }
    }

    /// Whether the stack is shown as not running.
    #[must_use]
    pub fn stale(&self) -> bool {
        !matches!(self.link, Link::Live)
    }

    /// Whether vsj-io's hold law is on (from the newest sensor sample, else io status).
    #[must_use]
    pub fn hold_active(&self) -> Option<bool> {
        self.hold.or_else(|| self.io.map(|s| s.hold_active != 0))
    }

    /// The controller vsj-io obeys (0: none).
    #[must_use]
    pub fn active_controller(&self) -> Option<u64> {
        self.controller.or_else(|| self.io.map(|s| s.active_controller_id))
    }

    /// Folds one tick of bus data into the state and derives events by comparing it
    /// with what was there before.
    pub fn update(&mut self, snap: Snapshot) {
        let now = snap.now_ns;
        self.t0_ns.get_or_insert(now);
        if snap.wall_ms / 1000 != self.wall_ms / 1000 {
            self.dirty = true; // the clock in the header moved
        }
        self.now_ns = now;
        self.wall_ms = snap.wall_ms;
        if self.feed_error != snap.feed_error {
            if let Some(e) = &snap.feed_error {
                self.log(Severity::Error, format!("bus: {e}"));
            }
            self.feed_error = snap.feed_error.clone();
            self.dirty = true;
        }

        if self.replay != snap.replay {
            match &snap.replay {
                Some(r) => self.log(Severity::Warn, format!("{r}: recorded data, no rig")),
                None => self.log(Severity::Info, "the replay ended".to_owned()),
            }
            self.replay.clone_from(&snap.replay);
            self.dirty = true;
        }
        self.fold_processes(&snap);
        self.fold_health(&snap);
        self.fold_setpoints(&snap);
        self.fold_io(&snap);
        self.fold_streams(&snap);
        self.fold_link(&snap);
        self.tick_control();

        self.trim_charts(now);
    }

    /// Whether the simulator's truth is recent (it is shown only then).
    #[must_use]
    pub fn truth_live(&self) -> Option<SimTruth> {
        self.truth
            .filter(|(_, at)| self.now_ns.saturating_sub(*at) <= STALE_AFTER_NS)
            .map(|(t, _)| t)
    }

    /// Seconds since the last sensor sample, if one was ever seen.
    #[must_use]
    pub fn data_age_s(&self) -> Option<f64> {
        self.last_sensor_ns.map(|t| self.now_ns.saturating_sub(t) as f64 * 1e-9)
    }
}

/// `v` without a negative zero after rounding to `decimals` ("-0.0" reads as a sign
/// that is not there).
#[must_use]
pub fn tidy(v: f64, decimals: i32) -> f64 {
    let scale = 10f64.powi(decimals);
    if (v * scale).round() == 0.0 { 0.0 } else { v }
}

/// A controller or setpoint id, short enough for a column: the low 16 bits in hex.
#[must_use]
pub fn short_id(id: u64) -> String {
    format!("{:04x}", id & 0xffff)
}

/// Synthetic samples and snapshots for the submodules' tests.
#[cfg(test)]
mod fixtures {
    use super::*;

    pub(super) const MS: u64 = 1_000_000;

    pub(super) fn sensor(seq: u64, t_ns: u64, theta_deg: f64) -> SensorSample {
        SensorSample {
            seq,
            host_rx_ns: t_ns,
            theta_j: theta_deg.to_radians(),
            controller_id: 7,
            io_flags: SensorSample::MOTORS_ENABLED,
            ..SensorSample::default()
        }
    }

    pub(super) fn snap(now_ns: u64) -> Snapshot {
        Snapshot {
            now_ns,
            wall_ms: 1_700_000_000_000 + now_ns / MS,
            ..Snapshot::default()
        }
    }
}
