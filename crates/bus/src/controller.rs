//! The controller side of the control loop, for vsj-pid and for a user's own controller:
//! wake on each [`SensorSample`], answer it with a [`TorqueCommand`] of the same `seq`,
//! know whether vsj-io obeys this controller (active) or not (standby), and ask to be
//! made active when started on its own.
//!
//! A controller started by `vsj swap` gets `VSJ_STANDBY=1` and `VSJ_CONTROLLER_ID` in its
//! environment: it stays in standby until vsj-io switches to it at a cycle boundary.
//! While in standby a controller should output the torque already applied
//! ([`Cycle::applied`]) and set its state from the measurement, so that its first
//! active command continues the last one (a bumpless transfer).
//!
//! ```no_run
//! use std::time::Duration;
//! use vsj_bus::controller::ControllerNode;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let mut node = ControllerNode::from_env("my-controller")?;
//! while let Some(cycle) = node.next(Duration::from_millis(200))? {
//!     let (ta, tb) = if cycle.active { (0.0, 0.0) /* your law */ } else { cycle.applied };
//!     node.send(&cycle, ta, tb)?;
//! }
//! # Ok(()) }
//! ```

use core::time::Duration;

use crate::bus::{Bus, Publisher, Subscriber};
use crate::error::{OpenError, PortError, ReceiveError, RpcError, WaitError};
use crate::rpc::ActivateClient;
use crate::time::monotonic_ns;
use crate::topic::Instance;
use crate::types::{ActivateRequest, Health, MotorReference, SensorSample, TorqueCommand};
use crate::wait::{WaitOutcome, Waiter};

/// Environment variable with the controller id the launcher assigned (decimal).
pub const CONTROLLER_ID_ENV: &str = "VSJ_CONTROLLER_ID";
/// Environment variable that, when `1` (or `true`), starts the controller in standby.
pub const STANDBY_ENV: &str = "VSJ_STANDBY";

/// Why a controller node stopped.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The instance name is invalid.
    #[error("instance: {0}")]
    Instance(#[from] crate::error::InstanceError),
    /// The bus could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// A port could not be created.
    #[error(transparent)]
    Port(#[from] PortError),
    /// Waiting failed.
    #[error(transparent)]
    Wait(#[from] WaitError),
    /// Receiving failed.
    #[error(transparent)]
    Receive(#[from] ReceiveError),
    /// Publishing failed.
    #[error(transparent)]
    Publish(#[from] crate::error::PublishError),
    /// The activation service failed.
    #[error(transparent)]
    Rpc(#[from] RpcError),
    /// `VSJ_CONTROLLER_ID` is not a non-zero integer.
    #[error("{CONTROLLER_ID_ENV}={0:?} is not a non-zero integer")]
    BadId(String),
}

/// One control cycle as the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// The newest sensor sample (older ones are past their deadline and skipped).
    pub sample: SensorSample,
    /// The newest motor reference, if the inverter has published one.
    pub reference: Option<MotorReference>,
    /// Whether vsj-io obeys this controller in this cycle.
    pub active: bool,
    /// The torques the rig applies now (what vsj-io sent last cycle), N m.
    pub applied: (f64, f64),
    /// Time since the previous cycle on the rig clock, s (1 ms for the first).
    pub dt: f64,
}

/// A controller's connection to the stack.
#[derive(Debug)]
pub struct ControllerNode {
    name: String,
    id: u64,
    wants_activation: bool,
    started_in_standby: bool,
    has_been_active: bool,
    answered: u64,
    last_rig_us: Option<u64>,
    reference: Option<MotorReference>,
    health: Health,
    last_health_ns: u64,
    sensors: Subscriber<SensorSample>,
    references: Subscriber<MotorReference>,
    torque: Publisher<TorqueCommand>,
    health_pub: Publisher<Health>,
    waiter: Waiter,
    client: ActivateClient,
    // Dropped last.
    bus: Bus,
}

/// A fresh controller id: the pid in the high bits, the start time in the low bits.
#[must_use]
pub fn fresh_controller_id() -> u64 {
    ((u64::from(std::process::id()) << 32) | (monotonic_ns() & 0xFFFF_FFFF)).max(1)
}

impl ControllerNode {
    /// A controller named `name` in `instance` with controller `id` (non-zero). In
    /// `standby` it never asks to be activated itself.
    pub fn open(instance: &Instance, name: &str, id: u64, standby: bool) -> Result<ControllerNode, ControllerError> {
        let bus = Bus::open(instance, name)?;
        let sensors = bus.subscriber::<SensorSample>()?;
        let references = bus.subscriber::<MotorReference>()?;
        let torque = bus.publisher::<TorqueCommand>()?;
        let health_pub = bus.publisher::<Health>()?;
        let waiter = sensors.waiter()?;
        let client = bus.activate_client()?;
        // Samples queued before the first wait would not wake us.
        sensors.drain(|_| {})?;
        let mut health = Health::new(name, Health::STANDBY);
        health.controller_id = id;
        let mut node = ControllerNode {
            name: name.to_string(),
            id,
            wants_activation: !standby,
            started_in_standby: standby,
            has_been_active: false,
            answered: 0,
            last_rig_us: None,
            reference: None,
            health,
            last_health_ns: 0,
            sensors,
            references,
            torque,
            health_pub,
            waiter,
            client,
            bus,
        };
        node.publish_health();
        tracing::info!(
            "{name}: controller id {id}, {}",
            if standby {
                "standby until activated"
            } else {
                "will ask to be active"
            }
        );
        Ok(node)
    }

    /// Like [`ControllerNode::open`], with the instance from `VSJ_INSTANCE`, the id from
    /// `VSJ_CONTROLLER_ID` (or a fresh one) and standby from `VSJ_STANDBY=1`.
    pub fn from_env(name: &str) -> Result<ControllerNode, ControllerError> {
        let instance = Instance::from_env_or(None)?;
        let id = match std::env::var(CONTROLLER_ID_ENV) {
            Ok(v) => v
                .trim()
                .parse::<u64>()
                .ok()
                .filter(|&i| i != 0)
                .ok_or(ControllerError::BadId(v))?,
            Err(_) => fresh_controller_id(),
        };
        let standby = std::env::var(STANDBY_ENV).is_ok_and(|v| matches!(v.trim(), "1" | "true" | "yes"));
        ControllerNode::open(&instance, name, id, standby)
    }

    /// This controller's id.
    #[must_use]
    pub fn id(&self) -> u64 {
        self.id
    }

    /// The bus (for extra topics).
    #[must_use]
    pub fn bus(&self) -> &Bus {
        &self.bus
    }

    fn publish_health(&mut self) {
        self.health.stamp_ns = monotonic_ns();
        self.last_health_ns = self.health.stamp_ns;
        if let Err(e) = self.health_pub.publish(self.health) {
            tracing::debug!("health publish failed: {e}");
        }
    }

    /// Wait for the next sensor sample (at most `timeout` at a time; the wait repeats
    /// while nothing arrives). `None` when the process is asked to stop (SIGINT/SIGTERM).
    pub fn next(&mut self, timeout: Duration) -> Result<Option<Cycle>, ControllerError> {
        loop {
            match self.waiter.wait(timeout)? {
                WaitOutcome::Interrupted => {
                    self.health.state = Health::STOPPING;
                    self.publish_health();
                    return Ok(None);
                }
                WaitOutcome::Timeout => {
                    if monotonic_ns().saturating_sub(self.last_health_ns) > 100_000_000 {
                        self.publish_health();
                    }
                    continue;
                }
                WaitOutcome::Notified => {}
            }
            if let Some(r) = self.references.latest()? {
                self.reference = Some(r);
            }
            let Some(s) = self.sensors.latest()? else { continue };
            let dt = self
                .last_rig_us
                .map_or(1e-3, |t| s.rig_time_us.saturating_sub(t) as f64 * 1e-6);
            self.last_rig_us = Some(s.rig_time_us);
            return Ok(Some(Cycle {
                sample: s,
                reference: self.reference,
                active: s.controller_id == self.id,
                applied: (s.torque_a, s.torque_b),
                dt: if dt > 0.0 && dt < 0.1 { dt } else { 1e-3 },
            }));
        }
    }

    /// Answer `cycle` with motor torques (N m).
    pub fn send(&mut self, cycle: &Cycle, torque_a: f64, torque_b: f64) -> Result<(), ControllerError> {
        let cmd = TorqueCommand {
            seq: cycle.sample.seq,
            controller_id: self.id,
            torque_a,
            torque_b,
            sent_ns: monotonic_ns(),
        };
        self.torque.publish_and_notify(cmd)?;
        self.answered += 1;
        let state = if cycle.active { Health::ACTIVE } else { Health::STANDBY };
        self.health.cycles += 1;
        if state != self.health.state || monotonic_ns().saturating_sub(self.last_health_ns) > 100_000_000 {
            self.health.state = state;
            self.publish_health();
        }
        if cycle.active {
            self.wants_activation = false;
            self.has_been_active = true;
        } else if cycle.sample.controller_id == 0 && (self.has_been_active || !self.started_in_standby) {
            // vsj-io obeys nobody (it restarted): ask again, as at start.
            self.wants_activation = true;
        }
        if !cycle.active && self.wants_activation && self.answered >= 3 {
            // vsj-io accepts once it has seen our commands for the last few cycles.
            let req = ActivateRequest {
                controller_id: self.id,
                from_seq: cycle.sample.seq + 1,
            };
            match self.client.activate(req, Duration::from_millis(50)) {
                Ok(r) if r.is_accepted() => {
                    tracing::info!("{}: active from cycle {}", self.name, r.switched_at_seq);
                    self.wants_activation = false;
                }
                Ok(r) => tracing::debug!("{}: activation not yet (reason {})", self.name, r.reason),
                Err(e) => tracing::debug!("{}: activation request: {e}", self.name),
            }
            self.answered = 0;
        }
        Ok(())
    }
}
