//! Sample types, service names and thin iceoryx2 wrappers for the vsj process set.
//!
//! This is the only vsj crate that imports iceoryx2. Processes exchange fixed-size,
//! `#[repr(C)]` samples ([`SensorSample`], [`TorqueCommand`], ...) over shared memory,
//! one [`Topic`] per type, inside an isolated [`Instance`].
//!
//! - [`Bus::open`] creates the process's iceoryx2 node, configured for the instance
//!   (prefix `vsj_<instance>_`, root `/tmp/vsj-iox2/<instance>/`).
//! - [`Bus::publisher`] / [`Bus::subscriber`] make typed ports; the topic follows from
//!   the type, and every process opens a topic with the same [`Qos`]
//!   ([`Topic::qos`]).
//! - [`Publisher::publish_and_notify`] + [`Waiter`] give the event-driven loop: the
//!   controller sleeps until vsj-io's sample arrives. SIGINT/SIGTERM end waits with
//!   [`WaitOutcome::Interrupted`].
//! - [`Bus::activate_server`] / [`Bus::activate_client`]: the request-response of the
//!   controller swap.
//! - [`list_nodes`], [`cleanup_dead_nodes`], [`remove_instance_files`]: for the
//!   launcher, tools and tests.
//!
//! # Example: a controller's loop
//!
//! ```no_run
//! use core::time::Duration;
//! use vsj_bus::{Bus, Instance, SensorSample, TorqueCommand, WaitOutcome, monotonic_ns};
//!
//! fn main() -> Result<(), Box<dyn std::error::Error>> {
//!     let instance = Instance::from_env_or(None)?;
//!     let bus = Bus::open(&instance, "my-controller")?;
//!     let sensors = bus.subscriber::<SensorSample>()?;
//!     let torque = bus.publisher::<TorqueCommand>()?;
//!     let waiter = sensors.waiter()?;
//!     let controller_id = 42;
//!
//!     loop {
//!         match waiter.wait(Duration::from_millis(100))? {
//!             WaitOutcome::Interrupted => break, // Ctrl-C or SIGTERM: stop cleanly
//!             WaitOutcome::Timeout => continue, // no rig frames: vsj-io holds
//!             WaitOutcome::Notified => {}
//!         }
//!         let Some(s) = sensors.latest()? else { continue };
//!         let command = TorqueCommand {
//!             seq: s.seq, // answers this sample
//!             controller_id,
//!             torque_a: 0.1 * (0.0 - s.theta_a),
//!             torque_b: 0.1 * (0.0 - s.theta_b),
//!             sent_ns: monotonic_ns(),
//!         };
//!         torque.publish_and_notify(command)?;
//!     }
//!     Ok(())
//! }
//! ```
//!
//! # Pitfalls handled here (iceoryx2 0.10)
//! - The default subscriber buffer (2) silently overwrites samples on any scheduling
//!   hiccup; topics here have buffers of 1024 (streams) or 64 (state).
//! - The default `max_publishers` (2) is too few for a make-before-break swap; Torque
//!   allows 8.
//! - Held samples block `receive`; this crate copies payloads out and never holds one.
//! - iceoryx2 compares only type name, size and alignment: every type name carries a
//!   layout version (`vsj::SensorSampleV1`), and sizes are checked at compile time.
//! - iceoryx2 logs warnings in every process; the level is Error unless
//!   `IOX2_LOG_LEVEL` is set.
//! - The configuration is iceoryx2's built-in default plus the instance's prefix and
//!   root, never a config file found on the machine, so all processes agree.
//! - iceoryx2 consumes a signal when it reports it; this crate latches the first
//!   SIGINT/SIGTERM ([`shutdown_requested`]) so every later wait sees it too.

#![warn(missing_docs)]

mod admin;
mod any;
mod bus;
pub mod client;
mod codes;
pub mod controller;
mod error;
mod replay;
mod rpc;
mod time;
mod topic;
mod types;
pub mod wait;

pub use admin::{NodeInfo, NodeLiveness, cleanup_dead_nodes, list_nodes, remove_instance_files};
pub use any::{AnyPublishError, AnyPublisher, AnySample, AnySubscriber};
pub use bus::{
    Bus, Publisher, Subscriber, iceoryx2_config_path, iceoryx2_config_toml, request_shutdown, shutdown_requested,
    write_iceoryx2_config,
};
pub use codes::{
    ExitKind, HealthState, PortState, ProcessRole, ProcessState, SafetyState, SetpointReason, SwapStage, UnknownCode,
};
pub use error::{
    AdminError, InstanceError, OpenError, ParseTopicError, PortError, PortKind, PublishError, QosConflict,
    ReceiveError, RpcError, Source, TypeConflict, WaitError,
};
pub use replay::{
    IO_NODE, LiveReplay, REPLAY_NODE, live_nodes_named, live_replay, remove_replay_marker, replay_marker_path,
    write_replay_marker,
};
pub use rpc::{ActivateClient, ActivateServer, IncomingActivation};
pub use time::monotonic_ns;
pub use topic::{
    ACTIVATE_QOS, ACTIVATE_SERVICE_NAME, DEFAULT_INSTANCE, INSTANCE_ENV, Instance, MAX_NODES, Message, Qos, ROOT_BASE,
    RUNTIME_BASE, RpcQos, SERVICE_NAME_ROOT, STATE_BUFFER, STREAM_BUFFER, Topic,
};
pub use types::{
    ActivateRequest, ActivateResponse, CycleTiming, ExternalTorque, Health, IoStatus, JointSetpoint, MAX_PROCESSES,
    MotorReference, PROCESS_NAME_LEN, ProcessEntry, ProcessTable, SWAP_TEXT_LEN, SensorSample, SetpointStatus,
    SimFault, SimTruth, StiffnessEstimate, SwapRequest, SwapStatus, TorqueCommand, WaitReport,
};
pub use wait::slow_wake::{SLOW_WAKE_ENV, slow_wake};
pub use wait::sys::install_shutdown_latch;
pub use wait::{
    Arrival, Caught, CycleWaiter, Pacer, SPIN_LIMIT_ENV, WAIT_ENV, WaitConfigError, WaitMode, WaitOutcome, WaitPolicy,
    WaitSource, WaitStats, Waited, Waiter,
};
