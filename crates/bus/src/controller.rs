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

use crate::HealthState;
use core::time::Duration;

use crate::bus::{Bus, Publisher, Subscriber};
use crate::error::{OpenError, PortError, ReceiveError, RpcError, WaitError};
use crate::rpc::ActivateClient;
use crate::time::monotonic_ns;
use crate::topic::Instance;
use crate::types::{ActivateRequest, Health, MotorReference, SensorSample, TorqueCommand};
use crate::wait::{Arrival, CycleWaiter, WaitConfigError, WaitMode, WaitPolicy, WaitSource, Waited, Waiter};

/// Environment variable with the controller id the launcher assigned (decimal).
pub const CONTROLLER_ID_ENV: &str = "VSJ_CONTROLLER_ID";
/// Environment variable that, when `1` (or `true`), starts the controller in standby.
pub const STANDBY_ENV: &str = "VSJ_STANDBY";
/// Environment variable with the `SCHED_FIFO` priority (1..=99) a controller takes while
/// its loop runs; set by the launcher from the launch file's `realtime_priority`.
///
/// A controller shares vsj-io's core and priority, so whatever it does at that priority
/// outside its loop (starting up, opening its ports, shutting down) would keep vsj-io
/// from the rig. So the launcher starts controllers time-shared, and [`ControllerNode`]
/// runs at that priority only while it is the controller vsj-io obeys, one below in
/// standby (beside the loop's core, see [`LOOP_CPUS_ENV`], or on it, computing after
/// vsj-io's cycle, never inside it), and time-shared again once its loop ends.
pub const REALTIME_PRIORITY_ENV: &str = "VSJ_REALTIME_PRIORITY";
/// Environment variable with the CPUs (comma-separated) of the loop's core, which a
/// controller moves to while vsj-io obeys it; set by the launcher from the launch file's
/// `cpus`.
///
/// The launcher starts a controller on the other CPUs, so that its start-up (exec,
/// page faults, opening its ports) and, in standby, its cycles run beside vsj-io rather
/// than on its core. [`ControllerNode`] moves to these CPUs once it is active (after it
/// has answered that cycle), and back to the CPUs it started on when it is in standby
/// again or its loop ends, so that its shut-down is off the loop's core too.
pub const LOOP_CPUS_ENV: &str = "VSJ_LOOP_CPUS";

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
    /// `VSJ_WAIT` or `VSJ_SPIN_LIMIT_US` is malformed.
    #[error(transparent)]
    WaitConfig(#[from] WaitConfigError),
    /// `VSJ_REALTIME_PRIORITY` is not a priority.
    #[error("{REALTIME_PRIORITY_ENV}={0:?} is not a priority within 1..=99")]
    BadPriority(String),
    /// `VSJ_LOOP_CPUS` is not a list of CPUs.
    #[error("{LOOP_CPUS_ENV}={0:?}: expected CPU numbers separated by commas")]
    BadLoopCpus(String),
}

/// One control cycle as the controller sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// The newest sensor sample (older ones are past their deadline and skipped).
    pub sample: SensorSample,
    /// The newest motor reference, if the inverter has published one.
    pub reference: Option<MotorReference>,
    /// Whether vsj-io applies this controller's answer in this cycle: it is vsj-io's
    /// active controller ([`Cycle::selected`]) and vsj-io's safety policy lets the
    /// controller drive ([`SensorSample::controller_drives`]: readings valid, no
    /// re-enable, E-stop or fault under way). While this is false, track
    /// [`Cycle::applied`] (reset integrators) so that the first driving answer continues
    /// what the rig applies (a bumpless re-enable).
    pub active: bool,
    /// Whether vsj-io has made this controller its active one (its answers drive the
    /// motors whenever the safety policy lets a controller drive).
    pub selected: bool,
    /// The torques the rig applies now (what vsj-io sent last cycle), N m.
    pub applied: (f64, f64),
    /// Time since the previous cycle on the rig clock, s (1 ms for the first).
    pub dt: f64,
}

/// The priority in [`REALTIME_PRIORITY_ENV`], if set.
fn realtime_priority_from_env() -> Result<Option<u8>, ControllerError> {
    let Ok(v) = std::env::var(REALTIME_PRIORITY_ENV) else {
        return Ok(None);
    };
    v.trim()
        .parse::<u8>()
        .ok()
        .filter(|p| (1..=99).contains(p))
        .map(Some)
        .ok_or(ControllerError::BadPriority(v))
}

/// The CPUs in [`LOOP_CPUS_ENV`], if set.
fn loop_cpus_from_env() -> Result<Option<Vec<usize>>, ControllerError> {
    let Ok(v) = std::env::var(LOOP_CPUS_ENV) else {
        return Ok(None);
    };
    let cpus: Option<Vec<usize>> = v
        .split(',')
        .map(|c| c.trim().parse::<usize>().ok().filter(|&c| c < vsj_rt::MAX_CPUS))
        .collect();
    match cpus {
        Some(c) if !c.is_empty() => Ok(Some(c)),
        _ => Err(ControllerError::BadLoopCpus(v)),
    }
}

/// Where a controller runs: the loop's core while active, the CPUs it started on
/// otherwise (see [`LOOP_CPUS_ENV`]).
#[derive(Debug)]
struct Placement {
    loop_cpus: Vec<usize>,
    standby_cpus: Vec<usize>,
    /// Whether it is on the loop's CPUs now.
    on_loop: bool,
}

/// The period assumed until the samples' rig clock tells the real one.
const NOMINAL_PERIOD: Duration = Duration::from_millis(1);

/// A jump in `seq` larger than this is a restart, not lost samples.
const MAX_SLOT_GAP: u64 = 1_000;

/// The newest sensor sample, woken by its waiter.
struct Samples<'a> {
    sensors: &'a Subscriber<SensorSample>,
    waiter: &'a mut Waiter,
    /// Connected to new subscribers while no sample is in (the slack), so that a
    /// recorder or a dashboard subscribing does not make the mappings inside a cycle.
    torque: &'a Publisher<TorqueCommand>,
}

impl WaitSource for Samples<'_> {
    type Item = SensorSample;
    type Error = ControllerError;

    fn take(&mut self) -> Result<Option<SensorSample>, ControllerError> {
        // Older queued samples are past their deadline: only the newest is answered. A
        // stale one (vsj-io published it but answers a newer frame) is no cycle: the newer
        // sample follows at once.
        let newest = self.sensors.latest()?.filter(|s| !s.has_io_flag(SensorSample::STALE));
        if newest.is_none()
            && let Err(e) = self.torque.update_connections()
        {
            tracing::debug!("torque publisher connections: {e}");
        }
        Ok(newest)
    }

    fn fds(&mut self) -> &mut [libc::pollfd] {
        self.waiter.fds_mut()
    }

    fn clear(&mut self) -> Result<(), ControllerError> {
        Ok(self.waiter.clear()?)
    }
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
    last_seq: Option<u64>,
    reference: Option<MotorReference>,
    health: Health,
    last_health_ns: u64,
    sensors: Subscriber<SensorSample>,
    references: Subscriber<MotorReference>,
    torque: Publisher<TorqueCommand>,
    health_pub: Publisher<Health>,
    waiter: Waiter,
    cycle_wait: CycleWaiter,
    /// The real-time priority to run at while active (from the environment), if any.
    realtime_priority: Option<u8>,
    /// The `SCHED_FIFO` priority this thread runs at now (None: time-shared).
    running_at: Option<u8>,
    /// Where it runs, if the launcher gave it the loop's CPUs.
    placement: Option<Placement>,
    /// The wait mode of its policy (used while active).
    wait_mode: WaitMode,
    client: ActivateClient,
    // Dropped last.
    bus: Bus,
}

impl Drop for ControllerNode {
    fn drop(&mut self) {
        // Before the ports are torn down (iceoryx2 removes files and mappings).
        self.give_up_realtime_priority();
    }
}

/// A fresh controller id: the pid in the high bits, the start time in the low bits.
#[must_use]
pub fn fresh_controller_id() -> u64 {
    ((u64::from(std::process::id()) << 32) | (monotonic_ns() & 0xFFFF_FFFF)).max(1)
}

impl ControllerNode {
    /// A controller named `name` in `instance` with controller `id` (non-zero). In
    /// `standby` it never asks to be activated itself. It waits for samples by the
    /// policy in the environment (`VSJ_WAIT`, default `hybrid`: see [`WaitPolicy`]).
    pub fn open(instance: &Instance, name: &str, id: u64, standby: bool) -> Result<ControllerNode, ControllerError> {
        ControllerNode::open_with(instance, name, id, standby, WaitPolicy::from_env()?)
    }

    /// [`ControllerNode::open`] with an explicit wait policy.
    pub fn open_with(
        instance: &Instance,
        name: &str,
        id: u64,
        standby: bool,
        policy: WaitPolicy,
    ) -> Result<ControllerNode, ControllerError> {
        let bus = Bus::open(instance, name)?;
        let sensors = bus.subscriber::<SensorSample>()?;
        let references = bus.subscriber::<MotorReference>()?;
        let torque = bus.publisher::<TorqueCommand>()?;
        let health_pub = bus.publisher::<Health>()?;
        let waiter = sensors.waiter()?;
        let client = bus.activate_client()?;
        // Samples queued before the first wait would not wake us.
        sensors.drain(|_| {})?;
        let mut health = Health::new(name, HealthState::Standby);
        health.controller_id = id;
        let mut node = ControllerNode {
            name: name.to_string(),
            id,
            wants_activation: !standby,
            started_in_standby: standby,
            has_been_active: false,
            answered: 0,
            last_rig_us: None,
            last_seq: None,
            reference: None,
            health,
            last_health_ns: 0,
            sensors,
            references,
            torque,
            health_pub,
            waiter,
            cycle_wait: CycleWaiter::new(policy, NOMINAL_PERIOD),
            realtime_priority: None,
            running_at: None,
            placement: None,
            wait_mode: policy.mode,
            client,
            bus,
        };
        node.realtime_priority = realtime_priority_from_env()?;
        node.placement = loop_cpus_from_env()?.and_then(|loop_cpus| {
            let standby_cpus = vsj_rt::affinity_of(0).ok()?;
            let on_loop = standby_cpus == loop_cpus;
            Some(Placement {
                loop_cpus,
                standby_cpus,
                on_loop,
            })
        });
        if node.placement.as_ref().is_some_and(|p| !p.on_loop) {
            node.cycle_wait.set_mode(WaitMode::Event);
        }
        node.set_priority_for(false);
        node.publish_health();
        tracing::info!(
            "{name}: controller id {id}, {}, waits for samples by {}",
            if standby {
                "standby until activated"
            } else {
                "will ask to be active"
            },
            policy.mode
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
        self.health.wait = self.cycle_wait.report();
        self.health.stamp_ns = monotonic_ns();
        self.last_health_ns = self.health.stamp_ns;
        if let Err(e) = self.health_pub.publish(self.health) {
            tracing::debug!("health publish failed: {e}");
        }
    }

    /// Runs at the real-time priority of [`REALTIME_PRIORITY_ENV`] if `active`, one below
    /// in standby; nothing to do without it, or when already there.
    fn set_priority_for(&mut self, active: bool) {
        let Some(p) = self.realtime_priority else { return };
        let want = if active {
            Some(p)
        } else {
            // Beside the loop's core it wakes at once, for the hand-over; on vsj-io's
            // core it computes after vsj-io's cycle, never inside it.
            p.checked_sub(1).filter(|&q| q >= 1)
        };
        if want == self.running_at {
            return;
        }
        let result = match want {
            Some(q) => vsj_rt::set_fifo(0, q),
            None => vsj_rt::set_time_sharing(0),
        };
        match result {
            Ok(()) => self.running_at = want,
            Err(e) => {
                tracing::warn!(
                    "{}: real-time priority {p} (SCHED_FIFO) refused ({e}): it needs root, CAP_SYS_NICE or an \
                     rtprio limit; it runs time-shared and may miss deadlines under load",
                    self.name
                );
                // Do not try every cycle.
                self.realtime_priority = None;
            }
        }
    }

    /// Gives the real-time priority up (the loop is over: what follows must not keep
    /// vsj-io from its core).
    fn give_up_realtime_priority(&mut self) {
        if self.running_at.take().is_some()
            && let Err(e) = vsj_rt::set_time_sharing(0)
        {
            tracing::warn!("{}: cannot give up the real-time priority: {e}", self.name);
        }
        self.realtime_priority = None;
        self.place_for(false);
        self.placement = None;
    }

    /// Moves to the loop's CPUs if `active`, back to the ones it started on if not;
    /// nothing to do without [`LOOP_CPUS_ENV`], or when already there.
    fn place_for(&mut self, active: bool) {
        let Some(p) = self.placement.as_mut() else { return };
        if p.on_loop == active {
            return;
        }
        let cpus = if active { &p.loop_cpus } else { &p.standby_cpus };
        match vsj_rt::pin_current_thread(cpus) {
            Ok(()) => {
                p.on_loop = active;
                // Beside the loop's core, in standby, by events: a poll there would
                // keep the kernel's workers (the pty's) from the core the rig's frames
                // need. On it, as configured.
                self.cycle_wait
                    .set_mode(if active { self.wait_mode } else { WaitMode::Event });
            }
            Err(e) => {
                tracing::warn!(
                    "{}: cannot move to CPUs {cpus:?} ({e}); it stays where it is",
                    self.name
                );
                self.placement = None;
            }
        }
    }

    /// The waiting counters (how samples were caught, time spent polling).
    #[must_use]
    pub fn wait_stats(&self) -> crate::wait::WaitStats {
        self.cycle_wait.stats()
    }

    /// Wait for the next sensor sample (at most `timeout` at a time; the wait repeats
    /// while nothing arrives). `None` when the process is asked to stop (SIGINT/SIGTERM).
    pub fn next(&mut self, timeout: Duration) -> Result<Option<Cycle>, ControllerError> {
        loop {
            let mut source = Samples {
                sensors: &self.sensors,
                waiter: &mut self.waiter,
                torque: &self.torque,
            };
            let (s, arrival) = match self.cycle_wait.wait(&mut source, timeout)? {
                Waited::Interrupted => {
                    self.give_up_realtime_priority();
                    self.health.state = HealthState::Stopping.code();
                    self.publish_health();
                    tracing::info!(
                        "{}: sample waits ({}): {}",
                        self.name,
                        self.cycle_wait.policy().mode,
                        self.cycle_wait.stats()
                    );
                    return Ok(None);
                }
                Waited::Timeout => {
                    if monotonic_ns().saturating_sub(self.last_health_ns) > 100_000_000 {
                        self.publish_health();
                    }
                    continue;
                }
                Waited::Item(s, arrival) => (s, arrival),
            };
            self.note_arrival(&s, arrival);
            // vsj-io's priority while it obeys us, one below in standby.
            self.set_priority_for(s.controller_id == self.id);
            if let Some(r) = self.references.latest()? {
                self.reference = Some(r);
            }
            let dt = self
                .last_rig_us
                .map_or(1e-3, |t| s.rig_time_us.saturating_sub(t) as f64 * 1e-6);
            self.last_rig_us = Some(s.rig_time_us);
            return Ok(Some(Cycle {
                sample: s,
                reference: self.reference,
                active: s.controller_id == self.id && s.controller_drives(),
                selected: s.controller_id == self.id,
                applied: (s.torque_a, s.torque_b),
                dt: if dt > 0.0 && dt < 0.1 { dt } else { 1e-3 },
            }));
        }
    }

    /// Tells the waiter when the sample came and how many rig periods after the last,
    /// and the period on the rig's own clock.
    fn note_arrival(&mut self, s: &SensorSample, arrival: Arrival) {
        let slots = match self.last_seq {
            Some(last) if s.seq > last && s.seq - last < MAX_SLOT_GAP => s.seq - last,
            Some(last) if s.seq == last => 0,
            // The first sample, or vsj-io (or the rig) restarted: start the cadence anew.
            _ => {
                self.cycle_wait.reset();
                1
            }
        };
        if let (Some(last_seq), Some(last_us)) = (self.last_seq, self.last_rig_us)
            && slots > 0
            && s.rig_time_us > last_us
            && s.seq > last_seq
        {
            let per_slot_us = (s.rig_time_us - last_us) / slots;
            if (1..=100_000).contains(&per_slot_us) {
                self.cycle_wait.set_period(Duration::from_micros(per_slot_us));
            }
        }
        self.cycle_wait.arrived(arrival, slots);
        self.last_seq = Some(s.seq);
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
        // Hand the core back to vsj-io if it shares it (same priority): it sends the
        // command before this process does its bookkeeping or goes back to sleep.
        std::thread::yield_now();
        // On the loop's core while vsj-io obeys us, beside it otherwise: after the
        // answer, so that the move never delays one.
        self.place_for(cycle.selected);
        self.answered += 1;
        let state = if cycle.selected {
            HealthState::Active.code()
        } else {
            HealthState::Standby.code()
        };
        self.health.cycles += 1;
        if state != self.health.state || monotonic_ns().saturating_sub(self.last_health_ns) > 100_000_000 {
            self.health.state = state;
            self.publish_health();
        }
        if cycle.selected {
            self.wants_activation = false;
            self.has_been_active = true;
        } else if cycle.sample.controller_id == 0 && (self.has_been_active || !self.started_in_standby) {
            // vsj-io obeys nobody (it restarted): ask again, as at start.
            self.wants_activation = true;
        }
        if !cycle.selected && self.wants_activation && self.answered >= 3 {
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
