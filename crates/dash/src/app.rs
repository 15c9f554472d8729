//! The dashboard's state: latest samples, chart history, the event log, the control
//! target. Pure: [`App::update`] takes a [`Snapshot`] and the clock it carries, never
//! the bus or the terminal, so tests drive it with synthetic samples.

use std::collections::VecDeque;
use std::fmt::Write as _;
use vsj_bus::HealthState;
use vsj_bus::PortState;
use vsj_bus::ProcessRole;
use vsj_bus::ProcessState;

use vsj_bus::{
    Health, IoStatus, JointSetpoint, MotorReference, ProcessEntry, ProcessTable, SensorSample, SetpointReason,
    SetpointStatus, SimTruth, StiffnessEstimate,
};

/// No sensor sample for this long: the stack is shown as not running.
pub const STALE_AFTER_NS: u64 = 1_000_000_000;
/// A process table older than this is from a launcher that went away.
pub const TABLE_STALE_NS: u64 = 2_000_000_000;
/// A health report older than this is from a process that went away.
pub const HEALTH_STALE_NS: u64 = 2_000_000_000;
/// How long the inverter may take to answer a setpoint the dash sent.
pub const SETPOINT_ANSWER_NS: u64 = 2_000_000_000;
/// With auto-send on, a target is sent this long after the last key that changed it.
pub const AUTO_SEND_DELAY_NS: u64 = 300_000_000;
/// Chart points are kept at most this often (the streams arrive at 1 kHz; a chart is
/// at most a few hundred dots wide).
pub const CHART_POINT_NS: u64 = 20_000_000;
/// Entries kept in the event log.
pub const EVENT_CAPACITY: usize = 200;
/// A string counts as taut above this force, N.
pub const TAUT_FORCE_N: f64 = 0.5;
/// Joint angle step of the arrow keys, rad (5 degrees).
pub const ANGLE_STEP_RAD: f64 = 5.0 * core::f64::consts::PI / 180.0;
/// Stiffness step of the arrow keys, N m/rad.
pub const STIFFNESS_STEP: f64 = 0.5;
/// A hold shorter than this is logged as one "briefly" line.
pub const BRIEF_HOLD_NS: u64 = 1_000_000_000;
/// The event-log text of a hold that engaged.
const HOLD_ENGAGED: &str = "hold engaged (vsj-io applies its hold law)";
/// Recent setpoints remembered to describe their verdicts.
const RECENT_SETPOINTS: usize = 32;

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

/// A user action, already decoded from a key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Leave.
    Quit,
    /// Freeze or unfreeze the charts.
    TogglePause,
    /// Joint angle target by this many steps of [`ANGLE_STEP_RAD`].
    Angle(i32),
    /// Stiffness target by this many steps of [`STIFFNESS_STEP`].
    Stiffness(i32),
    /// Send the target now.
    Send,
    /// Toggle sending each change automatically.
    ToggleAuto,
    /// Start a controller swap.
    Swap,
}

/// Something the runner must do for the app (the app itself touches nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Publish this setpoint, then report with [`App::setpoint_sent`].
    SendSetpoint(JointSetpoint),
    /// Swap the `pid` controller through the launcher, then report with
    /// [`App::swap_finished`].
    Swap,
}

/// Kind of an event-log entry, for its colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Severity {
    /// Normal operation (swaps, accepted setpoints, recoveries).
    Info,
    /// Worth a look (hold engaged, restarts, rejected setpoints).
    Warn,
    /// Something is broken (port lost, a process failed, stack gone).
    Error,
}

/// One line of the event log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogEntry {
    /// Wall clock, ms since the Unix epoch.
    pub wall_ms: u64,
    /// How serious.
    pub severity: Severity,
    /// What happened.
    pub text: String,
    /// How many times in a row it happened (identical consecutive entries merge).
    pub count: u32,
}

impl LogEntry {
    /// `HH:MM:SS` of [`LogEntry::wall_ms`], UTC (the time zone of the process logs).
    #[must_use]
    pub fn clock(&self) -> String {
        clock_utc(self.wall_ms)
    }
}

/// `HH:MM:SS` in UTC of a Unix time in ms.
#[must_use]
pub fn clock_utc(wall_ms: u64) -> String {
    let s = (wall_ms / 1000) % 86_400;
    format!("{:02}:{:02}:{:02}", s / 3600, (s / 60) % 60, s % 60)
}

/// One time series of a chart: (seconds since the dashboard started, value), oldest
/// first, no older than the window plus some slack.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Series {
    points: Vec<(f64, f64)>,
}

impl Series {
    /// The points, oldest first.
    #[must_use]
    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }

    fn push(&mut self, t: f64, v: f64) {
        if v.is_finite() {
            self.points.push((t, v));
        }
    }

    /// Drops points older than `oldest`; in bulk, so the cost per point stays O(1).
    fn trim(&mut self, oldest: f64) {
        let n = self.points.partition_point(|p| p.0 < oldest);
        if n > 0 && n * 4 >= self.points.len() {
            self.points.drain(..n);
        }
    }
}

/// The chart histories.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Charts {
    /// Measured joint angle, deg.
    pub theta_deg: Series,
    /// Joint angle setpoint in effect, deg.
    pub setpoint_deg: Series,
    /// Commanded stiffness, N m/rad.
    pub k_commanded: Series,
    /// Force-model estimate (when valid).
    pub k_force: Series,
    /// Position-model estimate (when valid).
    pub k_position: Series,
    /// Online estimate (when valid).
    pub k_online: Series,
    /// The simulator's true stiffness.
    pub k_truth: Series,
    /// Right end of the time axis, s since start.
    pub end_s: f64,
}

impl Charts {
    fn all_mut(&mut self) -> [&mut Series; 7] {
        [
            &mut self.theta_deg,
            &mut self.setpoint_deg,
            &mut self.k_commanded,
            &mut self.k_force,
            &mut self.k_position,
            &mut self.k_online,
            &mut self.k_truth,
        ]
    }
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

/// The last answer to a setpoint the dash sent.
#[derive(Debug, Clone, PartialEq)]
pub enum SendState {
    /// Nothing sent yet.
    Idle,
    /// Sent, waiting for the inverter.
    Waiting {
        /// The setpoint id.
        id: u64,
        /// When it was sent, ns.
        sent_ns: u64,
    },
    /// Accepted.
    Accepted {
        /// The setpoint id.
        id: u64,
    },
    /// Rejected.
    Rejected {
        /// The setpoint id.
        id: u64,
        /// [`SetpointReason::name_of`].
        reason: &'static str,
        /// The feasible stiffness range there, N m/rad.
        feasible: (f64, f64),
    },
    /// Could not be sent, or no answer.
    Failed(String),
}

/// The target the keys edit (control mode only).
#[derive(Debug, Clone, PartialEq)]
pub struct Control {
    /// Joint angle target, rad.
    pub theta_j: f64,
    /// Stiffness target, N m/rad.
    pub stiffness: f64,
    /// External torque passed on unchanged (from the last setpoint seen), N m.
    pub tau_e: f64,
    /// The target was set from the stack (setpoint or measurement) or by a key.
    pub initialised: bool,
    /// A key changed the target since the last send.
    pub dirty: bool,
    /// Send each change automatically.
    pub auto: bool,
    /// When a key last changed the target, ns.
    pub edited_ns: u64,
    /// The last setpoint id sent (ids increase).
    pub last_id: u64,
    /// The answer to the last one sent.
    pub send: SendState,
    /// A swap started by the dash is running.
    pub swap_running: bool,
}

impl Default for Control {
    fn default() -> Self {
        Self {
            theta_j: 0.0,
            stiffness: 1.0,
            tau_e: 0.0,
            initialised: false,
            dirty: false,
            auto: false,
            edited_ns: 0,
            last_id: 0,
            send: SendState::Idle,
            swap_running: false,
        }
    }
}

/// A process as shown: from the launcher's table, or from health reports alone.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessRow {
    /// Name (launch-file name, or the health report's name).
    pub name: String,
    /// Pid, 0 while none runs.
    pub pid: u32,
    /// Launcher state name, or the health state without a launcher.
    pub state: &'static str,
    /// The launcher state is [`ProcessState::Failed.code()`] or the health is FAULT.
    pub bad: bool,
    /// Restarts (launcher only).
    pub restarts: Option<u32>,
    /// Role name (launcher only).
    pub role: Option<&'static str>,
    /// Health state name from the process's own report.
    pub health: Option<&'static str>,
    /// Controller id if it is a controller.
    pub controller_id: u64,
    /// It is the controller vsj-io obeys.
    pub active: bool,
    /// It is a controller in standby.
    pub standby: bool,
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
    /// Latest health report per pid, and when each arrived (ns).
    pub health: Vec<(Health, u64)>,
    /// The setpoint in effect.
    pub active: Option<ActiveSetpoint>,
    /// The control target (control mode only).
    pub control: Option<Control>,
    /// Event log, newest first.
    pub events: VecDeque<LogEntry>,
    /// The latest feed problem, if any.
    pub feed_error: Option<String>,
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
            health: Vec::new(),
            active: None,
            control,
            events: VecDeque::new(),
            feed_error: None,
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

    /// Seconds since the dashboard's first snapshot of a monotonic time.
    fn secs(&self, ns: u64) -> f64 {
        let t0 = self.t0_ns.unwrap_or(ns);
        (ns as i128 - t0 as i128) as f64 * 1e-9
    }

    /// The charts to draw: frozen ones while paused.
    #[must_use]
    pub fn shown_charts(&self) -> &Charts {
        self.frozen.as_ref().unwrap_or(&self.charts)
    }

    /// Whether the charts are paused.
    #[must_use]
    pub fn paused(&self) -> bool {
        self.frozen.is_some()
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

    /// Takes the commands the runner must carry out.
    pub fn take_commands(&mut self) -> Vec<Command> {
        std::mem::take(&mut self.commands)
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

        self.fold_processes(&snap);
        self.fold_health(&snap);
        self.fold_setpoints(&snap);
        self.fold_io(&snap);
        self.fold_streams(&snap);
        self.fold_link(&snap);
        self.tick_control();

        let end = self.secs(now);
        self.charts.end_s = end;
        let oldest = end - self.config.window_s - 1.0;
        for s in self.charts.all_mut() {
            s.trim(oldest);
        }
    }

    fn fold_streams(&mut self, snap: &Snapshot) {
        if let Some(r) = snap.references.last() {
            self.reference = Some(*r);
            self.dirty = true;
        }
        if let Some(t) = snap.truth.last() {
            self.truth = Some((*t, snap.now_ns));
            self.dirty = true;
        }
        if let Some(k) = snap.stiffness.last() {
            self.stiffness = Some(*k);
            self.dirty = true;
        }
        for s in &snap.sensors {
            // Controller swaps, seen per cycle.
            if self.controller != Some(s.controller_id) {
                let old = self.controller.replace(s.controller_id);
                self.controller_changed(old, s.controller_id);
            }
            let stamp = if s.host_rx_ns != 0 { s.host_rx_ns } else { snap.now_ns };
            if stamp >= self.last_point_ns + CHART_POINT_NS || stamp < self.last_point_ns {
                self.last_point_ns = stamp;
                let t = self.secs(stamp);
                self.charts.theta_deg.push(t, s.theta_j.to_degrees());
                if let Some(a) = self.active {
                    self.charts.setpoint_deg.push(t, a.theta_j.to_degrees());
                    self.charts.k_commanded.push(t, a.stiffness);
                }
                if let Some(k) = self.stiffness {
                    if k.valid & StiffnessEstimate::FORCE_MODEL_VALID != 0 {
                        self.charts.k_force.push(t, k.force_model);
                    }
                    if k.valid & StiffnessEstimate::POSITION_MODEL_VALID != 0 {
                        self.charts.k_position.push(t, k.position_model);
                    }
                    if k.valid & StiffnessEstimate::ONLINE_VALID != 0 {
                        self.charts.k_online.push(t, k.online);
                    }
                }
                if let Some((tr, _)) = self.truth {
                    self.charts.k_truth.push(t, tr.stiffness);
                }
            }
        }
        if let Some(s) = snap.sensors.last() {
            let hold = s.has_io_flag(SensorSample::HOLD_ACTIVE);
            if self.hold != Some(hold) {
                let was = self.hold.replace(hold);
                if was.is_some() || hold {
                    self.hold_changed(hold);
                }
            }
            self.sensor = Some(*s);
            self.last_sensor_ns = Some(snap.now_ns);
            self.dirty = true;
        }
    }

    /// Logs a hold transition. A hold released within [`BRIEF_HOLD_NS`] replaces its
    /// "engaged" line with one "hold engaged briefly", so a flapping hold is one line
    /// with a count instead of a screenful.
    fn hold_changed(&mut self, hold: bool) {
        if hold {
            self.hold_since_ns = self.now_ns;
            self.log(Severity::Warn, HOLD_ENGAGED.to_owned());
            return;
        }
        let brief = self.now_ns.saturating_sub(self.hold_since_ns) < BRIEF_HOLD_NS;
        if brief && self.events.front().is_some_and(|e| e.text == HOLD_ENGAGED) {
            if let Some(top) = self.events.front_mut() {
                top.count -= 1;
                if top.count == 0 {
                    self.events.pop_front();
                }
            }
            self.log(Severity::Warn, "hold engaged briefly".to_owned());
        } else {
            self.log(Severity::Info, "hold released".to_owned());
        }
    }

    fn controller_changed(&mut self, old: Option<u64>, new: u64) {
        let name = |app: &App, id: u64| -> String {
            app.health
                .iter()
                .find(|(h, _)| h.controller_id == id && id != 0)
                .map(|(h, _)| format!(" ({})", h.name_str()))
                .unwrap_or_default()
        };
        match (old, new) {
            (None, 0) => {}
            (None, id) => {
                let n = name(self, id);
                self.log(Severity::Info, format!("controller {} active{n}", short_id(id)));
            }
            (Some(_), 0) => self.log(Severity::Warn, "no active controller (vsj-io holds)".to_owned()),
            (Some(0), id) => {
                let n = name(self, id);
                self.log(Severity::Info, format!("controller {} active{n}", short_id(id)));
            }
            (Some(a), b) => {
                let (na, nb) = (name(self, a), name(self, b));
                self.log(
                    Severity::Info,
                    format!("swap: controller {}{na} -> {}{nb}", short_id(a), short_id(b)),
                );
            }
        }
    }

    fn fold_io(&mut self, snap: &Snapshot) {
        let Some(new) = snap.io.last().copied() else { return };
        if let Some(old) = self.io
            && old.port_state != new.port_state
        {
            let name = PortState::name_of(new.port_state);
            match new.port_state() {
                Ok(PortState::Connected) => self.log(Severity::Info, "serial port recovered (connected)".to_owned()),
                Ok(PortState::Lost) => self.log(Severity::Error, "serial port lost (no valid frame)".to_owned()),
                _ => self.log(Severity::Warn, format!("serial port {name}")),
            }
        } else if self.io.is_none() && new.port_state != PortState::Connected.code() {
            let name = PortState::name_of(new.port_state);
            self.log(Severity::Warn, format!("serial port {name}"));
        }
        if self.hold.is_none() && self.io.is_some_and(|o| o.hold_active != new.hold_active) {
            // No sensor samples to tell: go by the status report.
            self.hold_changed(new.hold_active != 0);
        }
        self.io = Some(new);
        self.dirty = true;
    }

    fn fold_processes(&mut self, snap: &Snapshot) {
        let Some(new) = snap.processes else { return };
        if let Some((old, _)) = &self.processes {
            let old = *old;
            if old.launcher_pid != new.launcher_pid {
                self.log(
                    Severity::Warn,
                    format!("launcher restarted (vsj up, pid {})", new.launcher_pid),
                );
            }
            for e in new.processes() {
                let name = e.name_str();
                match old.find(name) {
                    None => self.log(Severity::Info, format!("process {name} added")),
                    Some(o) => self.process_changed(o, e),
                }
            }
        }
        self.processes = Some((new, snap.now_ns));
        self.dirty = true;
    }

    fn process_changed(&mut self, old: &ProcessEntry, new: &ProcessEntry) {
        let name = new.name_str();
        if new.restarts > old.restarts {
            self.log(
                Severity::Warn,
                format!("{name} restarted (pid {}, {} restart(s))", new.pid, new.restarts),
            );
        }
        if old.state == new.state {
            return;
        }
        let exit = describe_exit(new);
        match new.state() {
            Ok(ProcessState::Failed) => self.log(Severity::Error, format!("{name} FAILED, given up{exit}")),
            Ok(ProcessState::Restarting) => self.log(Severity::Error, format!("{name} died{exit}")),
            Ok(ProcessState::Stopped) if old.state() != Ok(ProcessState::Stopping) => {
                self.log(Severity::Warn, format!("{name} stopped{exit}"));
            }
            Ok(ProcessState::Stopping) => self.log(Severity::Info, format!("{name} stopping")),
            _ => {}
        }
    }

    fn fold_health(&mut self, snap: &Snapshot) {
        for h in &snap.health {
            match self.health.iter_mut().find(|(o, _)| o.pid == h.pid) {
                Some((o, seen)) => {
                    if o.state != h.state && h.state == HealthState::Fault.code() {
                        let (name, pid) = (h.name_str().to_owned(), h.pid);
                        *o = *h;
                        *seen = snap.now_ns;
                        self.log(Severity::Error, format!("{name} (pid {pid}) reports a fault"));
                        continue;
                    }
                    *o = *h;
                    *seen = snap.now_ns;
                }
                None => {
                    if h.state == HealthState::Fault.code() {
                        self.log(
                            Severity::Error,
                            format!("{} (pid {}) reports a fault", h.name_str(), h.pid),
                        );
                    }
                    self.health.push((*h, snap.now_ns));
                }
            }
            self.dirty = true;
        }
        let now = snap.now_ns;
        let before = self.health.len();
        self.health
            .retain(|(_, seen)| now.saturating_sub(*seen) <= HEALTH_STALE_NS);
        if self.health.len() != before {
            self.dirty = true;
        }
    }

    fn fold_setpoints(&mut self, snap: &Snapshot) {
        for sp in &snap.setpoints {
            if self.recent_setpoints.iter().any(|o| o.id == sp.id) {
                continue;
            }
            if self.recent_setpoints.len() >= RECENT_SETPOINTS {
                self.recent_setpoints.pop_front();
            }
            self.recent_setpoints.push_back(*sp);
            if self.active.is_none_or(|a| !a.confirmed) {
                self.active = Some(ActiveSetpoint {
                    theta_j: sp.theta_j,
                    stiffness: sp.stiffness,
                    feasible: None,
                    confirmed: false,
                });
            }
            if let Some(c) = &mut self.control {
                c.tau_e = sp.tau_e;
            }
            self.dirty = true;
        }
        for st in &snap.setpoint_status {
            // A verdict with the same content as one shown is a replay (topic history
            // after a re-subscribe, the inverter re-offering its initial setpoint).
            let key = (
                st.setpoint_id,
                st.active_theta_j.to_bits(),
                st.active_stiffness.to_bits(),
                st.reason,
                st.accepted,
            );
            if self.answered.contains(&key) {
                continue;
            }
            if self.answered.len() >= RECENT_SETPOINTS {
                self.answered.pop_front();
            }
            self.answered.push_back(key);
            self.active = Some(ActiveSetpoint {
                theta_j: st.active_theta_j,
                stiffness: st.active_stiffness,
                feasible: Some((st.feasible_min, st.feasible_max)),
                confirmed: true,
            });
            let requested = self.recent_setpoints.iter().find(|s| s.id == st.setpoint_id).map(|s| {
                format!(
                    "{:+.1} deg, {:.2} N m/rad",
                    tidy(s.theta_j.to_degrees(), 1),
                    s.stiffness
                )
            });
            let reason = SetpointReason::name_of(st.reason);
            if st.setpoint_id == 0 {
                // No setpoint received yet: the inverter offers the one it starts with.
                let what = format!(
                    "{:+.1} deg, {:.2} N m/rad",
                    tidy(st.active_theta_j.to_degrees(), 1),
                    st.active_stiffness
                );
                self.log_at(
                    st.stamp_ns,
                    Severity::Info,
                    format!("inverter holds its initial setpoint {what}"),
                );
            } else if st.is_accepted() {
                let what = requested.unwrap_or_else(|| {
                    format!(
                        "{:+.1} deg, {:.2} N m/rad",
                        tidy(st.active_theta_j.to_degrees(), 1),
                        st.active_stiffness
                    )
                });
                self.log_at(st.stamp_ns, Severity::Info, format!("setpoint accepted: {what}"));
            } else {
                let asked = requested.map(|r| format!(" (asked {r})")).unwrap_or_default();
                self.log_at(
                    st.stamp_ns,
                    Severity::Warn,
                    format!(
                        "setpoint rejected: {reason}; feasible {:.2}..{:.2} N m/rad{asked}",
                        st.feasible_min, st.feasible_max
                    ),
                );
            }
            if let Some(c) = &mut self.control {
                let mine = match c.send {
                    SendState::Waiting { id, .. } => id == st.setpoint_id,
                    _ => false,
                };
                if mine {
                    c.send = if st.is_accepted() {
                        SendState::Accepted { id: st.setpoint_id }
                    } else {
                        SendState::Rejected {
                            id: st.setpoint_id,
                            reason,
                            feasible: (st.feasible_min, st.feasible_max),
                        }
                    };
                }
            }
            self.dirty = true;
        }
    }

    fn fold_link(&mut self, snap: &Snapshot) {
        let now = snap.now_ns;
        let link = match self.last_sensor_ns {
            None => Link::Waiting,
            Some(t) if now.saturating_sub(t) > STALE_AFTER_NS => Link::Stale { last_ns: t },
            Some(_) => Link::Live,
        };
        let was = self.link;
        if std::mem::discriminant(&was) != std::mem::discriminant(&link) {
            match (was, link) {
                (Link::Waiting, Link::Live) => {
                    let seq = self.sensor.map_or(0, |s| s.seq);
                    self.log(Severity::Info, format!("stack running (seq {seq})"));
                }
                (Link::Stale { .. }, Link::Live) => {
                    let seq = self.sensor.map_or(0, |s| s.seq);
                    self.log(Severity::Info, format!("stack back (seq {seq})"));
                }
                (_, Link::Stale { .. }) => {
                    self.log(
                        Severity::Error,
                        "stack not running: no sensor sample for 1 s".to_owned(),
                    );
                    // Whatever comes next is a new run: report its first state afresh.
                    self.hold = None;
                    self.controller = None;
                }
                _ => {}
            }
            self.dirty = true;
        }
        self.link = link;
    }

    fn tick_control(&mut self) {
        // The target follows the setpoint in effect until a key changes it (and not
        // while an answer is awaited); before any setpoint is known, it starts where
        // the joint is.
        let now = self.now_ns;
        let from_active = self.active.map(|a| (a.theta_j, a.stiffness));
        let from_measure = self.sensor.map(|s| {
            let k = self
                .stiffness
                .filter(|k| k.valid & StiffnessEstimate::POSITION_MODEL_VALID != 0)
                .map_or(1.0, |k| (k.position_model * 2.0).round() / 2.0);
            (s.theta_j.to_degrees().round().to_radians(), k)
        });
        if let Some(c) = &mut self.control
            && !c.dirty
            && !matches!(c.send, SendState::Waiting { .. })
        {
            let target = from_active.or(if c.initialised { None } else { from_measure });
            if let Some((th, k)) = target
                && (!c.initialised || c.theta_j != th || c.stiffness != k)
            {
                c.theta_j = th;
                c.stiffness = k;
                c.initialised = true;
                self.dirty = true;
            }
        }
        let mut timed_out = None;
        let mut send = false;
        if let Some(c) = &mut self.control {
            if let SendState::Waiting { id, sent_ns } = c.send
                && now.saturating_sub(sent_ns) > SETPOINT_ANSWER_NS
            {
                c.send = SendState::Failed("no answer from vsj-inverter".to_owned());
                timed_out = Some(id);
            }
            send = c.auto && c.dirty && now.saturating_sub(c.edited_ns) >= AUTO_SEND_DELAY_NS;
        }
        if let Some(id) = timed_out {
            self.log(
                Severity::Warn,
                format!(
                    "setpoint #{} got no answer in 2 s (is vsj-inverter running?)",
                    short_id(id)
                ),
            );
        }
        if send {
            self.send_target();
        }
    }

    /// Applies a user action.
    pub fn apply(&mut self, action: Action) {
        self.dirty = true;
        match action {
            Action::Quit => self.state = RunState::Quit,
            Action::TogglePause => {
                self.frozen = match self.frozen.take() {
                    Some(_) => None,
                    None => Some(self.charts.clone()),
                };
            }
            Action::Angle(_) | Action::Stiffness(_) | Action::Send | Action::ToggleAuto | Action::Swap
                if self.control.is_none() =>
            {
                self.log(
                    Severity::Info,
                    "read-only: start vsj-dash with --control to change the setpoint or swap".to_owned(),
                );
            }
            Action::Angle(n) => self.edit(|c| c.theta_j += f64::from(n) * ANGLE_STEP_RAD),
            Action::Stiffness(n) => {
                self.edit(|c| c.stiffness = (c.stiffness + f64::from(n) * STIFFNESS_STEP).max(0.0));
            }
            Action::Send => self.send_target(),
            Action::ToggleAuto => {
                let auto = self.control.as_mut().map(|c| {
                    c.auto = !c.auto;
                    c.auto
                });
                let text = if auto == Some(true) {
                    "auto-send on"
                } else {
                    "auto-send off"
                };
                self.log(Severity::Info, text.to_owned());
            }
            Action::Swap => {
                let running = self.control.as_ref().is_some_and(|c| c.swap_running);
                if running {
                    self.log(Severity::Info, "swap: one is already running".to_owned());
                } else {
                    if let Some(c) = &mut self.control {
                        c.swap_running = true;
                    }
                    self.log(Severity::Info, "swap: starting (pid, through the launcher)".to_owned());
                    self.commands.push(Command::Swap);
                }
            }
        }
    }

    fn edit(&mut self, f: impl FnOnce(&mut Control)) {
        let now = self.now_ns;
        if let Some(c) = &mut self.control {
            f(c);
            c.initialised = true;
            c.dirty = true;
            c.edited_ns = now;
        }
    }

    fn send_target(&mut self) {
        let now = self.now_ns;
        let Some(c) = &mut self.control else { return };
        let id = now.max(c.last_id + 1);
        c.last_id = id;
        c.dirty = false;
        c.send = SendState::Waiting { id, sent_ns: now };
        let sp = JointSetpoint {
            id,
            theta_j: c.theta_j,
            stiffness: c.stiffness,
            tau_e: c.tau_e,
            stamp_ns: now,
        };
        self.commands.push(Command::SendSetpoint(sp));
    }

    /// Reports how publishing a setpoint went.
    pub fn setpoint_sent(&mut self, sp: &JointSetpoint, result: Result<(), String>) {
        self.dirty = true;
        match result {
            Ok(()) => self.log(
                Severity::Info,
                format!(
                    "sent setpoint #{}: {:+.1} deg, {:.2} N m/rad",
                    short_id(sp.id),
                    tidy(sp.theta_j.to_degrees(), 1),
                    sp.stiffness
                ),
            ),
            Err(e) => {
                if let Some(c) = &mut self.control {
                    c.send = SendState::Failed(e.clone());
                }
                self.log(Severity::Error, format!("setpoint not sent: {e}"));
            }
        }
    }

    /// Reports how a swap ended: `Ok(output)` on success, `Err(message)` otherwise.
    pub fn swap_finished(&mut self, result: Result<String, String>) {
        self.dirty = true;
        if let Some(c) = &mut self.control {
            c.swap_running = false;
        }
        match result {
            Ok(out) if out.is_empty() => self.log(Severity::Info, "swap: done".to_owned()),
            Ok(out) => self.log(Severity::Info, format!("swap: {out}")),
            Err(e) => self.log(Severity::Error, format!("swap failed: {e}")),
        }
    }

    /// Adds an event that happened at monotonic time `stamp_ns` (a sample's stamp):
    /// its wall time is reckoned back from the snapshot's clocks, so an old sample
    /// replayed from a topic's history shows when it happened, not when it was read.
    pub fn log_at(&mut self, stamp_ns: u64, severity: Severity, text: String) {
        let age_ms = self.now_ns.checked_sub(stamp_ns).map(|d| d / 1_000_000);
        self.log(severity, text);
        if let (Some(age_ms), Some(top)) = (age_ms, self.events.front_mut())
            && stamp_ns != 0
            && age_ms < 86_400_000
        {
            top.wall_ms = self.wall_ms.saturating_sub(age_ms);
        }
    }

    /// Adds an event (merging it into the newest one if identical).
    pub fn log(&mut self, severity: Severity, text: String) {
        self.dirty = true;
        if let Some(top) = self.events.front_mut()
            && top.text == text
            && top.severity == severity
        {
            top.count += 1;
            top.wall_ms = self.wall_ms;
            return;
        }
        if self.events.len() >= EVENT_CAPACITY {
            self.events.pop_back();
        }
        self.events.push_front(LogEntry {
            wall_ms: self.wall_ms,
            severity,
            text,
            count: 1,
        });
    }

    /// The processes to show: the launcher's table joined with the health reports, or
    /// the health reports alone when no launcher publishes.
    #[must_use]
    pub fn process_rows(&self) -> Vec<ProcessRow> {
        let active = self.active_controller().unwrap_or(0);
        let health_of = |pid: u32| {
            self.health
                .iter()
                .find(|(h, _)| pid != 0 && h.pid == pid)
                .map(|(h, _)| *h)
        };
        let controller = |h: Option<Health>| -> (u64, bool, bool) {
            match h {
                Some(h) if h.controller_id != 0 => (
                    h.controller_id,
                    h.controller_id == active || h.state == HealthState::Active.code(),
                    h.controller_id != active && h.state == HealthState::Standby.code(),
                ),
                _ => (0, false, false),
            }
        };
        if let Some((table, _)) = &self.processes {
            return table
                .processes()
                .iter()
                .map(|e| {
                    let h = health_of(e.pid);
                    let health_state = h
                        .map(|h| h.state)
                        .or((e.health != ProcessEntry::NO_HEALTH).then_some(e.health));
                    let (controller_id, is_active, standby) = controller(h);
                    ProcessRow {
                        name: e.name_str().to_owned(),
                        pid: e.pid,
                        state: ProcessState::name_of(e.state),
                        bad: e.state == ProcessState::Failed.code() || health_state == Some(HealthState::Fault.code()),
                        restarts: Some(e.restarts),
                        role: Some(ProcessRole::name_of(e.role)),
                        health: health_state.map(HealthState::name_of),
                        controller_id,
                        active: is_active,
                        standby,
                    }
                })
                .collect();
        }
        let mut rows: Vec<ProcessRow> = self
            .health
            .iter()
            .map(|(h, _)| {
                let (controller_id, is_active, standby) = controller(Some(*h));
                ProcessRow {
                    name: h.name_str().to_owned(),
                    pid: h.pid,
                    state: HealthState::name_of(h.state),
                    bad: h.state == HealthState::Fault.code(),
                    restarts: None,
                    role: None,
                    health: Some(HealthState::name_of(h.state)),
                    controller_id,
                    active: is_active,
                    standby,
                }
            })
            .collect();
        rows.sort_by(|a, b| a.name.cmp(&b.name).then(a.pid.cmp(&b.pid)));
        rows
    }

    /// Whether the process table is from a launcher that stopped publishing.
    #[must_use]
    pub fn table_stale(&self) -> bool {
        self.processes
            .as_ref()
            .is_some_and(|(_, at)| self.now_ns.saturating_sub(*at) > TABLE_STALE_NS)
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

    /// A one-line description of the control target and its last answer.
    #[must_use]
    pub fn control_line(&self) -> Option<String> {
        let c = self.control.as_ref()?;
        let mut s = String::new();
        if c.initialised {
            let _ = write!(
                s,
                "target {:+.1} deg {:.2} N m/rad",
                tidy(c.theta_j.to_degrees(), 1),
                c.stiffness
            );
        } else {
            s.push_str("target - (no setpoint or sample yet)");
        }
        if c.dirty {
            s.push_str(if c.auto { " (sending...)" } else { " (Enter sends)" });
        }
        match &c.send {
            SendState::Idle => {}
            SendState::Waiting { id, .. } => {
                let _ = write!(s, " | #{} sent, waiting", short_id(*id));
            }
            SendState::Accepted { id } => {
                let _ = write!(s, " | #{} accepted", short_id(*id));
            }
            SendState::Rejected { id, reason, feasible } => {
                let _ = write!(
                    s,
                    " | #{} REJECTED {reason}, feasible {:.2}..{:.2}",
                    short_id(*id),
                    feasible.0,
                    feasible.1
                );
            }
            SendState::Failed(e) => {
                let _ = write!(s, " | {e}");
            }
        }
        if c.auto {
            s.push_str(" | auto");
        }
        if c.swap_running {
            s.push_str(" | swapping");
        }
        Some(s)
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

/// `" (exit status 1)"`, `" (killed by SIGKILL)"`, or `""`.
fn describe_exit(e: &ProcessEntry) -> String {
    e.last_exit_description().map(|d| format!(" ({d})")).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn sensor(seq: u64, t_ns: u64, theta_deg: f64) -> SensorSample {
        SensorSample {
            seq,
            host_rx_ns: t_ns,
            theta_j: theta_deg.to_radians(),
            controller_id: 7,
            io_flags: SensorSample::MOTORS_ENABLED,
            ..SensorSample::default()
        }
    }

    fn snap(now_ns: u64) -> Snapshot {
        Snapshot {
            now_ns,
            wall_ms: 1_700_000_000_000 + now_ns / MS,
            ..Snapshot::default()
        }
    }

    #[test]
    fn stale_after_one_second_and_back() {
        let mut app = App::new(AppConfig::default());
        app.update(snap(1_000 * MS));
        assert_eq!(app.link, Link::Waiting);
        let mut s = snap(1_010 * MS);
        s.sensors.push(sensor(1, 1_009 * MS, 1.0));
        app.update(s);
        assert_eq!(app.link, Link::Live);
        app.update(snap(1_900 * MS));
        assert_eq!(app.link, Link::Live);
        app.update(snap(2_100 * MS));
        assert!(matches!(app.link, Link::Stale { .. }));
        let mut s = snap(5_000 * MS);
        s.sensors.push(sensor(2, 4_999 * MS, 1.0));
        app.update(s);
        assert_eq!(app.link, Link::Live);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        let pos = |p: &str| texts.iter().position(|t| t.starts_with(p));
        assert!(pos("stack back").is_some(), "{texts:?}");
        assert!(pos("stack back") < pos("stack not running"), "newest first: {texts:?}");
    }

    #[test]
    fn chart_points_are_decimated_and_trimmed() {
        let mut app = App::new(AppConfig::default());
        let mut t = 0;
        for tick in 0..(30 * 30) {
            let mut s = snap(t + 33 * MS);
            for _ in 0..33 {
                t += MS;
                s.sensors.push(sensor(t / MS, t, 0.0));
            }
            app.update(s);
            let _ = tick;
        }
        let n = app.charts.theta_deg.points().len();
        // 10 s window + 1 s slack at one point per 20 ms, trimmed in bulk.
        assert!(n <= (11 * 50) * 4 / 3 + 2, "{n} points kept");
        assert!(n >= 10 * 50, "{n} points kept");
    }

    #[test]
    fn swap_and_hold_events() {
        let mut app = App::new(AppConfig::default());
        let mut s = snap(10 * MS);
        s.sensors.push(sensor(1, 10 * MS, 0.0));
        app.update(s);
        let mut s = snap(20 * MS);
        let mut x = sensor(2, 20 * MS, 0.0);
        x.controller_id = 9;
        x.io_flags |= SensorSample::HOLD_ACTIVE;
        s.sensors.push(x);
        app.update(s);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        assert!(
            texts
                .iter()
                .any(|t| t.starts_with("swap: controller 0007") && t.contains("0009")),
            "{texts:?}"
        );
        assert!(texts.iter().any(|t| t.starts_with("hold engaged")), "{texts:?}");
    }

    #[test]
    fn a_flapping_hold_is_one_line() {
        let mut app = App::new(AppConfig::default());
        let mut t = 10 * MS;
        for i in 0..10 {
            let mut s = snap(t);
            let mut x = sensor(i, t, 0.0);
            if i % 2 == 1 {
                x.io_flags |= SensorSample::HOLD_ACTIVE;
            }
            s.sensors.push(x);
            app.update(s);
            t += 100 * MS;
        }
        let holds: Vec<&LogEntry> = app.events.iter().filter(|e| e.text.starts_with("hold")).collect();
        assert_eq!(holds.len(), 2, "{holds:?}");
        assert_eq!(holds[0].text, HOLD_ENGAGED, "the last one is still on");
        assert_eq!((holds[1].text.as_str(), holds[1].count), ("hold engaged briefly", 4));
    }

    #[test]
    fn rejected_setpoint_is_logged_with_reason_and_range_once() {
        let mut app = App::new(AppConfig::default());
        let mut s = snap(10 * MS);
        s.setpoints.push(JointSetpoint {
            id: 42,
            theta_j: 20f64.to_radians(),
            stiffness: 0.2,
            ..JointSetpoint::default()
        });
        let st = SetpointStatus {
            setpoint_id: 42,
            feasible_min: 0.8,
            feasible_max: 6.2,
            reason: SetpointReason::BelowFloor.code(),
            accepted: 0,
            ..SetpointStatus::default()
        };
        s.setpoint_status.push(st);
        app.update(s);
        let mut s = snap(20 * MS);
        s.setpoint_status.push(st); // history replay after a re-subscribe
        app.update(s);
        let rejected: Vec<&LogEntry> = app.events.iter().filter(|e| e.text.contains("rejected")).collect();
        assert_eq!(rejected.len(), 1);
        assert_eq!(rejected[0].count, 1);
        assert!(rejected[0].text.contains("below-floor"), "{}", rejected[0].text);
        assert!(rejected[0].text.contains("0.80..6.20"), "{}", rejected[0].text);
        assert!(rejected[0].text.contains("+20.0 deg"), "{}", rejected[0].text);
    }

    #[test]
    fn control_keys_send_fresh_ids_and_track_the_answer() {
        let mut app = App::new(AppConfig {
            control: true,
            ..AppConfig::default()
        });
        let mut s = snap(100 * MS);
        s.setpoint_status.push(SetpointStatus {
            setpoint_id: 1,
            active_theta_j: 0.0,
            active_stiffness: 2.0,
            accepted: 1,
            feasible_min: 0.5,
            feasible_max: 5.0,
            ..SetpointStatus::default()
        });
        app.update(s);
        app.apply(Action::Angle(1));
        app.apply(Action::Stiffness(-1));
        app.apply(Action::Send);
        let cmds = app.take_commands();
        let [Command::SendSetpoint(sp)] = cmds[..] else {
            panic!("{cmds:?}")
        };
        assert!((sp.theta_j.to_degrees() - 5.0).abs() < 1e-9);
        assert!((sp.stiffness - 1.5).abs() < 1e-12);
        app.apply(Action::Send);
        let cmds = app.take_commands();
        let [Command::SendSetpoint(sp2)] = cmds[..] else {
            panic!("{cmds:?}")
        };
        assert!(sp2.id > sp.id);
        let mut s = snap(200 * MS);
        s.setpoint_status.push(SetpointStatus {
            setpoint_id: sp2.id,
            reason: SetpointReason::AboveCeiling.code(),
            feasible_min: 0.5,
            feasible_max: 1.0,
            ..SetpointStatus::default()
        });
        app.update(s);
        let line = app.control_line().unwrap_or_default();
        assert!(line.contains("REJECTED above-ceiling"), "{line}");
    }

    #[test]
    fn read_only_refuses_control_keys() {
        let mut app = App::new(AppConfig::default());
        app.apply(Action::Angle(1));
        app.apply(Action::Swap);
        assert!(app.take_commands().is_empty());
        assert!(app.events[0].text.starts_with("read-only"));
        assert_eq!(app.events[0].count, 2, "identical events merge");
    }

    #[test]
    fn process_restart_and_failure_events() {
        let mut app = App::new(AppConfig::default());
        let mut table = ProcessTable {
            launcher_pid: 1,
            ..ProcessTable::default()
        };
        let mut e = ProcessEntry {
            pid: 100,
            state: ProcessState::Running.code(),
            ..ProcessEntry::default()
        };
        e.set_name("io");
        table.push(e);
        let mut s = snap(MS);
        s.processes = Some(table);
        app.update(s);
        assert!(app.events.is_empty());
        table.entries[0].state = ProcessState::Restarting.code();
        table.entries[0].last_exit_kind = vsj_bus::ExitKind::Signal.code();
        table.entries[0].last_exit = 9;
        let mut s = snap(2 * MS);
        s.processes = Some(table);
        app.update(s);
        table.entries[0].state = ProcessState::Running.code();
        table.entries[0].restarts = 1;
        table.entries[0].pid = 101;
        let mut s = snap(3 * MS);
        s.processes = Some(table);
        app.update(s);
        let texts: Vec<&str> = app.events.iter().map(|e| e.text.as_str()).collect();
        assert_eq!(
            texts,
            ["io restarted (pid 101, 1 restart(s))", "io died (killed by SIGKILL)"]
        );
    }

    #[test]
    fn clock_is_utc() {
        assert_eq!(clock_utc(0), "00:00:00");
        assert_eq!(clock_utc((13 * 3600 + 4 * 60 + 5) * 1000 + 999), "13:04:05");
    }
}
