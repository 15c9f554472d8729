//! The bus side: subscriptions to every topic the dashboard shows, drained into a
//! [`Snapshot`] once per tick; the setpoint publisher of control mode; the dash's own
//! health report. Re-opens everything when the stack has been gone for a while, so a
//! stack that comes back (even after its shared memory was cleaned up) is seen again.

use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use vsj_bus::HealthState;

use vsj_bus::{
    Bus, Health, Instance, IoStatus, JointSetpoint, MotorReference, ProcessTable, Publisher, SensorSample,
    SetpointStatus, SimTruth, StiffnessEstimate, Subscriber, monotonic_ns,
};

use crate::app::Snapshot;

/// Node name of the dashboard on the bus.
pub const NODE_NAME: &str = "vsj-dash";
/// While no sensor sample arrives, the ports are re-created this often.
const REOPEN_PERIOD: Duration = Duration::from_secs(3);
/// After failing to open the bus, try again this often.
const RETRY_PERIOD: Duration = Duration::from_secs(1);
/// The dash's own health report period.
const HEALTH_PERIOD: Duration = Duration::from_secs(1);
/// How often the instance is checked for a replay (`vsj replay`).
const REPLAY_CHECK_PERIOD: Duration = Duration::from_secs(1);

/// All ports of one bus connection.
struct Ports {
    bus: Bus,
    sensors: Subscriber<SensorSample>,
    references: Subscriber<MotorReference>,
    stiffness: Subscriber<StiffnessEstimate>,
    truth: Subscriber<SimTruth>,
    io: Subscriber<IoStatus>,
    setpoints: Subscriber<JointSetpoint>,
    status: Subscriber<SetpointStatus>,
    health: Subscriber<Health>,
    processes: Subscriber<ProcessTable>,
    setpoint_out: Option<Publisher<JointSetpoint>>,
    health_out: Publisher<Health>,
    opened: Instant,
}

impl Ports {
    fn open(instance: &Instance, control: bool) -> Result<Ports, String> {
        let bus = Bus::open(instance, NODE_NAME).map_err(|e| e.to_string())?;
        let e = |e: vsj_bus::PortError| e.to_string();
        Ok(Ports {
            sensors: bus.subscriber().map_err(e)?,
            references: bus.subscriber().map_err(e)?,
            stiffness: bus.subscriber().map_err(e)?,
            truth: bus.subscriber().map_err(e)?,
            io: bus.subscriber().map_err(e)?,
            setpoints: bus.subscriber().map_err(e)?,
            status: bus.subscriber().map_err(e)?,
            health: bus.subscriber().map_err(e)?,
            processes: bus.subscriber().map_err(e)?,
            setpoint_out: if control {
                Some(bus.publisher().map_err(e)?)
            } else {
                None
            },
            health_out: bus.publisher().map_err(e)?,
            opened: Instant::now(),
            bus,
        })
    }

    fn drain(&self, snap: &mut Snapshot) -> Result<(), vsj_bus::ReceiveError> {
        self.sensors.drain(|s| snap.sensors.push(s))?;
        self.references.drain(|s| snap.references.push(s))?;
        self.stiffness.drain(|s| snap.stiffness.push(s))?;
        self.truth.drain(|s| snap.truth.push(s))?;
        self.io.drain(|s| snap.io.push(s))?;
        self.setpoints.drain(|s| snap.setpoints.push(s))?;
        self.status.drain(|s| snap.setpoint_status.push(s))?;
        self.health.drain(|s| snap.health.push(s))?;
        // Several tables can only come from two launchers; the newest stamp wins.
        self.processes.drain(|t| {
            if snap.processes.is_none_or(|o| o.stamp_ns <= t.stamp_ns) {
                snap.processes = Some(t);
            }
        })?;
        Ok(())
    }
}

/// The dashboard's connection to an instance's bus.
pub struct Feed {
    instance: Instance,
    control: bool,
    ports: Option<Ports>,
    last_attempt: Option<Instant>,
    last_sensor: Option<Instant>,
    last_health: Option<Instant>,
    error: Option<String>,
    health: Health,
    replay: Option<String>,
    last_replay_check: Option<Instant>,
}

impl Feed {
    /// A feed for `instance`; opens the bus at the first [`Feed::poll`]. With
    /// `control`, it also publishes setpoints.
    #[must_use]
    pub fn new(instance: Instance, control: bool) -> Self {
        Self {
            instance,
            control,
            ports: None,
            last_attempt: None,
            last_sensor: None,
            last_health: None,
            error: None,
            health: Health::new(NODE_NAME, HealthState::Running),
            replay: None,
            last_replay_check: None,
        }
    }

    /// Whether SIGINT or SIGTERM arrived (iceoryx2 latches them once a bus is open).
    #[must_use]
    pub fn shutdown_requested(&self) -> bool {
        match &self.ports {
            Some(p) => p.bus.shutdown_requested(),
            None => vsj_bus::shutdown_requested(),
        }
    }

    /// Everything that arrived since the last poll. `frames` is the dash's redraw
    /// count, reported in its health.
    pub fn poll(&mut self, frames: u64) -> Snapshot {
        let now = Instant::now();
        self.reconnect_if_needed(now);
        let mut snap = Snapshot::default();
        if let Some(p) = &self.ports {
            match p.drain(&mut snap) {
                Ok(()) => {
                    if !snap.sensors.is_empty() {
                        self.last_sensor = Some(now);
                    }
                    if self.last_health.is_none_or(|t| now.duration_since(t) >= HEALTH_PERIOD) {
                        self.last_health = Some(now);
                        self.health.cycles = frames;
                        self.health.stamp_ns = monotonic_ns();
                        // Advisory only: a failure shows nowhere but here.
                        let _ = p.health_out.publish(self.health);
                    }
                }
                Err(e) => {
                    self.error = Some(format!("receive failed: {e}; re-opening"));
                    self.ports = None;
                }
            }
        }
        if self
            .last_replay_check
            .is_none_or(|t| now.duration_since(t) >= REPLAY_CHECK_PERIOD)
        {
            self.last_replay_check = Some(now);
            self.replay = vsj_bus::live_replay(&self.instance)
                .ok()
                .flatten()
                .map(|r| r.describe());
        }
        snap.replay.clone_from(&self.replay);
        snap.feed_error.clone_from(&self.error);
        snap.now_ns = monotonic_ns();
        snap.wall_ms = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX));
        snap
    }

    /// Opens the ports if there are none, and re-opens them while no sensor sample
    /// arrives: a stack that was stopped and cleaned up may come back with new
    /// shared memory that the old ports cannot see.
    fn reconnect_if_needed(&mut self, now: Instant) {
        let stale = self
            .last_sensor
            .is_none_or(|t| now.duration_since(t) > Duration::from_secs(1));
        if let Some(p) = &self.ports {
            if !(stale && now.duration_since(p.opened) >= REOPEN_PERIOD) {
                return;
            }
            self.ports = None; // drop the old node first: one dash node at a time
        }
        if self.last_attempt.is_some_and(|t| now.duration_since(t) < RETRY_PERIOD) {
            return;
        }
        self.last_attempt = Some(now);
        match Ports::open(&self.instance, self.control) {
            Ok(p) => {
                self.ports = Some(p);
                self.error = None;
            }
            Err(e) => self.error = Some(format!("cannot open the bus of instance {}: {e}", self.instance)),
        }
    }

    /// Publishes a setpoint (control mode).
    ///
    /// # Errors
    /// A message if there is no bus or no setpoint publisher, or publishing failed.
    pub fn send_setpoint(&mut self, sp: JointSetpoint) -> Result<(), String> {
        let p = self.ports.as_ref().ok_or("no bus connection")?;
        let out = p.setpoint_out.as_ref().ok_or("read-only (no --control)")?;
        out.publish_and_notify(sp).map(|_| ()).map_err(|e| e.to_string())
    }
}
