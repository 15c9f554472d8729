//! Topics, their service names and QoS, and the instance a process set runs in.

use core::fmt;
use core::str::FromStr;
use std::sync::atomic::{AtomicU32, Ordering};

use iceoryx2::prelude::ZeroCopySend;

use crate::error::{InstanceError, ParseTopicError};
use crate::types::{
    CycleTiming, ExternalTorque, Health, IoStatus, JointSetpoint, MotorReference, ProcessTable, SensorSample,
    SetpointStatus, SimFault, SimTruth, StiffnessEstimate, SwapRequest, SwapStatus, TorqueCommand,
};

/// A publish-subscribe topic of the vsj process set. Each topic has exactly one
/// payload type ([`Message::TOPIC`]) and is served as `vsj/<topic>` (plus an event
/// service of the same name for wake-ups).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    /// [`SensorSample`], vsj-io -> everyone, once per rig cycle.
    Sensors,
    /// [`TorqueCommand`], controllers -> vsj-io, once per cycle.
    Torque,
    /// [`MotorReference`], vsj-inverter -> controllers.
    Reference,
    /// [`JointSetpoint`], `vsj setpoint` / vsj-dash -> vsj-inverter.
    Setpoint,
    /// [`SetpointStatus`], vsj-inverter -> senders of setpoints.
    SetpointStatus,
    /// [`StiffnessEstimate`], vsj-estimator -> dash, status, logs.
    Stiffness,
    /// [`IoStatus`], vsj-io -> launcher, dash.
    IoStatus,
    /// [`SimTruth`], vsj-rig-sim -> tests, dash.
    SimTruth,
    /// [`Health`], every process -> launcher, dash.
    Health,
    /// [`ExternalTorque`], experiments -> vsj-rig-sim.
    ExternalTorque,
    /// [`ProcessTable`], the launcher (`vsj up`) -> `vsj status`, dash.
    Processes,
    /// [`CycleTiming`], vsj-io -> `vsj bench loop`, dash; once per cycle.
    CycleTiming,
    /// [`SwapRequest`], `vsj swap` / dash -> the launcher.
    SwapRequest,
    /// [`SwapStatus`], the launcher -> `vsj swap`, dash.
    SwapStatus,
    /// [`SimFault`], `vsj fault` -> vsj-rig-sim (fault injection).
    SimFault,
}

impl Topic {
    /// Every topic, in a stable order.
    pub const ALL: [Topic; 15] = [
        Topic::Sensors,
        Topic::Torque,
        Topic::Reference,
        Topic::Setpoint,
        Topic::SetpointStatus,
        Topic::Stiffness,
        Topic::IoStatus,
        Topic::SimTruth,
        Topic::Health,
        Topic::ExternalTorque,
        Topic::Processes,
        Topic::CycleTiming,
        Topic::SwapRequest,
        Topic::SwapStatus,
        Topic::SimFault,
    ];

    /// The short name used on the command line (`vsj echo sensors`) and in the
    /// service name.
    #[must_use]
    pub const fn as_str(self) -> &'static str {
        match self {
            Topic::Sensors => "sensors",
            Topic::Torque => "torque",
            Topic::Reference => "reference",
            Topic::Setpoint => "setpoint",
            Topic::SetpointStatus => "setpoint-status",
            Topic::Stiffness => "stiffness",
            Topic::IoStatus => "io-status",
            Topic::SimTruth => "sim-truth",
            Topic::Health => "health",
            Topic::ExternalTorque => "external-torque",
            Topic::Processes => "processes",
            Topic::CycleTiming => "cycle-timing",
            Topic::SwapRequest => "swap-request",
            Topic::SwapStatus => "swap-status",
            Topic::SimFault => "sim-fault",
        }
    }

    /// The iceoryx2 service name, `vsj/<topic>`, the same in every instance (the
    /// instance separates through the config prefix and root, not the name).
    #[must_use]
    pub fn service_name(self) -> String {
        format!("{SERVICE_NAME_ROOT}/{}", self.as_str())
    }

    /// The quality of service of this topic. Every process opens the topic with
    /// exactly these settings, so `open_or_create` never disagrees.
    #[must_use]
    pub const fn qos(self) -> Qos {
        match self {
            // 1 kHz streams: a deep buffer (~1 s) so a subscriber that is descheduled
            // or a publisher's catch-up burst loses nothing; no history.
            Topic::Sensors | Topic::Reference | Topic::Stiffness | Topic::SimTruth | Topic::CycleTiming => Qos {
                max_publishers: 4,
                ..Qos::STREAM
            },
            // Old and new controller during a swap, a user's controller, and headroom
            // for a restart while the old port is not cleaned up yet.
            Topic::Torque => Qos {
                max_publishers: 8,
                ..Qos::STREAM
            },
            // State-like topics: a late subscriber gets the last value of each live
            // publisher (history 1).
            Topic::Setpoint => Qos {
                max_publishers: 8,
                ..Qos::STATE
            },
            // Processes: only the launcher publishes; a late `vsj status` gets the last
            // table (history 1).
            // A request acts once: no history, so a restarted launcher never replays one.
            Topic::SwapRequest | Topic::SimFault => Qos {
                max_publishers: 8,
                history_size: 0,
                ..Qos::STATE
            },
            Topic::SetpointStatus | Topic::IoStatus | Topic::ExternalTorque | Topic::Processes | Topic::SwapStatus => {
                Qos {
                    max_publishers: 4,
                    ..Qos::STATE
                }
            }
            // Every process publishes its own health.
            Topic::Health => Qos {
                max_publishers: MAX_NODES,
                ..Qos::STATE
            },
        }
    }
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for Topic {
    type Err = ParseTopicError;

    /// Parses the [`Topic::as_str`] name; `_` is accepted for `-`, and case is ignored.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let wanted = s.trim().to_ascii_lowercase().replace('_', "-");
        Topic::ALL
            .into_iter()
            .find(|t| t.as_str() == wanted)
            .ok_or_else(|| ParseTopicError { input: s.to_owned() })
    }
}

/// First component of every vsj service name.
pub const SERVICE_NAME_ROOT: &str = "vsj";

/// Service name of the controller activation request-response service.
pub const ACTIVATE_SERVICE_NAME: &str = "vsj/activate";

/// Nodes that may open one service at once: the whole process set (rig-sim, io,
/// inverter, two controllers during a swap, estimator, dash, launcher) plus CLI tools
/// and user controllers, with room to spare.
pub const MAX_NODES: usize = 32;

/// Subscriber buffer of the 1 kHz streams: about one second.
pub const STREAM_BUFFER: usize = 1024;

/// Subscriber buffer of the state-like topics.
pub const STATE_BUFFER: usize = 64;

/// Settings of one publish-subscribe topic and its event service.
///
/// iceoryx2 preallocates a publisher's shared memory for about
/// `max_subscribers * (subscriber_max_buffer_size + subscriber_max_borrowed_samples)`
/// samples plus the history; with the payloads here that is a few MiB per publisher
/// at most.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Publishers that may exist at once (iceoryx2's default 2 is too few for a
    /// make-before-break swap).
    pub max_publishers: usize,
    /// Subscribers that may exist at once.
    pub max_subscribers: usize,
    /// Nodes (processes) that may have the service open at once.
    pub max_nodes: usize,
    /// Largest buffer a subscriber may ask for; also the default subscriber buffer
    /// here. (iceoryx2's default of 2 silently overwrites samples on any hiccup.)
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold at once. The wrappers copy payloads out and never
    /// hold any, so the minimum is plenty.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples each publisher keeps for subscribers that connect later.
    pub history_size: usize,
    /// When a subscriber's buffer is full, overwrite its oldest sample (true) instead
    /// of blocking or failing the publisher. Always true: a slow dashboard must never
    /// stall vsj-io. Subscribers detect the loss from `seq` gaps.
    pub enable_safe_overflow: bool,
    /// Listeners (waiters) that may exist on the topic's event service.
    pub max_listeners: usize,
    /// Notifiers that may exist on the topic's event service (one per publisher).
    pub max_notifiers: usize,
}

impl Qos {
    /// Base settings of the 1 kHz streams.
    pub const STREAM: Qos = Qos {
        max_publishers: 4,
        max_subscribers: 16,
        max_nodes: MAX_NODES,
        subscriber_max_buffer_size: STREAM_BUFFER,
        subscriber_max_borrowed_samples: 2,
        history_size: 0,
        enable_safe_overflow: true,
        max_listeners: 16,
        max_notifiers: MAX_NODES,
    };

    /// Base settings of the state-like topics.
    pub const STATE: Qos = Qos {
        max_publishers: 4,
        max_subscribers: 16,
        max_nodes: MAX_NODES,
        subscriber_max_buffer_size: STATE_BUFFER,
        subscriber_max_borrowed_samples: 2,
        history_size: 1,
        enable_safe_overflow: true,
        max_listeners: 16,
        max_notifiers: MAX_NODES,
    };
}

/// Settings of the activation request-response service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RpcQos {
    /// Servers at once (vsj-io, and a restarted vsj-io before the old one is cleaned up).
    pub max_servers: usize,
    /// Clients at once (launcher, CLI tools, tests).
    pub max_clients: usize,
    /// Nodes that may have the service open at once.
    pub max_nodes: usize,
    /// Requests in flight per client.
    pub max_active_requests_per_client: usize,
    /// Responses buffered per request.
    pub max_response_buffer_size: usize,
}

/// The activation service's settings.
pub const ACTIVATE_QOS: RpcQos = RpcQos {
    max_servers: 2,
    max_clients: 8,
    max_nodes: MAX_NODES,
    max_active_requests_per_client: 4,
    max_response_buffer_size: 4,
};

mod sealed {
    pub trait Sealed {}
}

/// A payload type that has a topic of its own. Implemented by the sample types of
/// this crate only (sealed): types are defined once, here.
pub trait Message: sealed::Sealed + fmt::Debug + Copy + Default + PartialEq + ZeroCopySend + 'static {
    /// The topic this type is published on.
    const TOPIC: Topic;
}

macro_rules! message {
    ($($ty:ty => $topic:ident),* $(,)?) => {
        $(
            impl sealed::Sealed for $ty {}
            impl Message for $ty {
                const TOPIC: Topic = Topic::$topic;
            }
        )*
    };
}

message! {
    SensorSample => Sensors,
    TorqueCommand => Torque,
    MotorReference => Reference,
    JointSetpoint => Setpoint,
    SetpointStatus => SetpointStatus,
    StiffnessEstimate => Stiffness,
    IoStatus => IoStatus,
    SimTruth => SimTruth,
    Health => Health,
    ExternalTorque => ExternalTorque,
    ProcessTable => Processes,
    CycleTiming => CycleTiming,
    SwapRequest => SwapRequest,
    SwapStatus => SwapStatus,
    SimFault => SimFault,
}

/// Name of an isolated vsj instance: `[A-Za-z0-9-]{1,32}`.
///
/// Each instance gets its own iceoryx2 prefix (`vsj_<name>_`) and root directory
/// (`/tmp/vsj-iox2/<name>/`), so two stacks or parallel tests never see each other.
/// `_` is not allowed because it ends the instance in the prefix: with it, instance
/// `a`'s prefix `vsj_a_` would also be a prefix of instance `a_b`'s files.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Instance(String);

/// Environment variable naming the instance (`--instance` overrides it).
pub const INSTANCE_ENV: &str = "VSJ_INSTANCE";

/// The instance used when none is given.
pub const DEFAULT_INSTANCE: &str = "default";

/// Directory under which every instance has its iceoryx2 root.
pub const ROOT_BASE: &str = "/tmp/vsj-iox2";

impl Instance {
    /// Longest instance name.
    pub const MAX_LEN: usize = 32;

    /// Validates `name`.
    ///
    /// # Errors
    /// [`InstanceError`] if it is empty, longer than 32 bytes, or has a character
    /// outside `[A-Za-z0-9-]`.
    pub fn new(name: &str) -> Result<Self, InstanceError> {
        if name.is_empty() {
            return Err(InstanceError::Empty);
        }
        if name.len() > Self::MAX_LEN {
            return Err(InstanceError::TooLong {
                name: name.to_owned(),
                len: name.len(),
            });
        }
        if let Some(ch) = name.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '-')) {
            return Err(InstanceError::InvalidChar {
                name: name.to_owned(),
                ch,
            });
        }
        Ok(Self(name.to_owned()))
    }

    /// The instance named by `arg` (a `--instance` value) if given, else by
    /// `$VSJ_INSTANCE` if set and non-empty, else `"default"`.
    ///
    /// # Errors
    /// [`InstanceError`] if the chosen name is invalid (also when it came from the
    /// environment: a typo there must not silently select the default instance).
    pub fn from_env_or(arg: Option<&str>) -> Result<Self, InstanceError> {
        if let Some(name) = arg {
            return Self::new(name);
        }
        match std::env::var(INSTANCE_ENV) {
            Ok(name) if !name.is_empty() => Self::new(&name),
            Ok(_) | Err(std::env::VarError::NotPresent) => Self::new(DEFAULT_INSTANCE),
            Err(std::env::VarError::NotUnicode(raw)) => Err(InstanceError::InvalidChar {
                name: raw.to_string_lossy().into_owned(),
                ch: char::REPLACEMENT_CHARACTER,
            }),
        }
    }

    /// A fresh instance name for a test: `t<pid>-<n>-<tag>`, unique within the
    /// machine while this process lives. `tag` is reduced to allowed characters and
    /// shortened to fit.
    #[must_use]
    pub fn unique(tag: &str) -> Self {
        static COUNTER: AtomicU32 = AtomicU32::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let mut name = format!("t{}-{}-", std::process::id(), n);
        name.extend(
            tag.chars()
                .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
                .take(Self::MAX_LEN.saturating_sub(name.len())),
        );
        let name = name.trim_end_matches('-').to_owned();
        Self(name)
    }

    /// The name.
    #[must_use]
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// The iceoryx2 `global.prefix` of this instance: `vsj_<name>_`. Every shared
    /// memory object of the instance in `/dev/shm` starts with it.
    #[must_use]
    pub fn prefix(&self) -> String {
        format!("vsj_{}_", self.0)
    }

    /// The iceoryx2 root directory of this instance: `/tmp/vsj-iox2/<name>/`.
    #[must_use]
    pub fn root_path(&self) -> String {
        format!("{ROOT_BASE}/{}/", self.0)
    }

    /// The instance's run-time directory for files that are not iceoryx2's:
    /// `/tmp/vsj-run/<name>/` (the simulator's pty link `rig.pty`, logs).
    #[must_use]
    pub fn runtime_dir(&self) -> std::path::PathBuf {
        std::path::Path::new(RUNTIME_BASE).join(&self.0)
    }
}

/// Parent of every instance's [`Instance::runtime_dir`].
pub const RUNTIME_BASE: &str = "/tmp/vsj-run";

impl fmt::Display for Instance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl FromStr for Instance {
    type Err = InstanceError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topic_names_round_trip() {
        for t in Topic::ALL {
            assert_eq!(t.as_str().parse::<Topic>(), Ok(t));
            assert_eq!(t.service_name(), format!("vsj/{}", t.as_str()));
        }
        assert_eq!("IO_STATUS".parse::<Topic>(), Ok(Topic::IoStatus));
        assert!("nope".parse::<Topic>().is_err());
    }

    #[test]
    fn qos_is_generous_enough() {
        for t in Topic::ALL {
            let q = t.qos();
            assert!(q.max_publishers >= 4, "{t}");
            assert!(q.max_subscribers >= 16, "{t}");
            assert!(q.subscriber_max_buffer_size >= 64, "{t}");
            assert!(q.subscriber_max_buffer_size >= q.history_size, "{t}");
            assert!(q.max_notifiers >= q.max_publishers, "{t}");
            assert!(q.max_listeners >= q.max_subscribers, "{t}");
        }
        assert!(Topic::Torque.qos().max_publishers >= 4);
        assert_eq!(Topic::Setpoint.qos().history_size, 1);
        assert_eq!(Topic::IoStatus.qos().history_size, 1);
        assert_eq!(Topic::SetpointStatus.qos().history_size, 1);
        assert_eq!(Topic::Processes.qos().history_size, 1);
    }

    #[test]
    fn message_topics_are_distinct() {
        let topics = [
            SensorSample::TOPIC,
            TorqueCommand::TOPIC,
            MotorReference::TOPIC,
            JointSetpoint::TOPIC,
            SetpointStatus::TOPIC,
            StiffnessEstimate::TOPIC,
            IoStatus::TOPIC,
            SimTruth::TOPIC,
            Health::TOPIC,
            ExternalTorque::TOPIC,
            ProcessTable::TOPIC,
            CycleTiming::TOPIC,
            SwapRequest::TOPIC,
            SwapStatus::TOPIC,
            SimFault::TOPIC,
        ];
        let mut sorted = topics.to_vec();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), Topic::ALL.len());
    }

    #[test]
    fn instance_validation() {
        assert!(Instance::new("default").is_ok());
        assert!(Instance::new("rig-2").is_ok());
        assert_eq!(Instance::new(""), Err(InstanceError::Empty));
        assert!(matches!(
            Instance::new(&"x".repeat(33)),
            Err(InstanceError::TooLong { len: 33, .. })
        ));
        assert!(matches!(
            Instance::new("a_b"),
            Err(InstanceError::InvalidChar { ch: '_', .. })
        ));
        assert!(Instance::new("a/b").is_err());
        assert!(Instance::new("a b").is_err());
        let i = Instance::new("rig-2").unwrap();
        assert_eq!(i.prefix(), "vsj_rig-2_");
        assert_eq!(i.root_path(), "/tmp/vsj-iox2/rig-2/");
    }

    #[test]
    fn instance_from_arg_wins() {
        assert_eq!(Instance::from_env_or(Some("abc")).unwrap().as_str(), "abc");
        assert!(Instance::from_env_or(Some("a b")).is_err());
    }

    #[test]
    fn unique_instances_are_valid_and_distinct() {
        let a = Instance::unique("round_trip test with a very long tag indeed");
        let b = Instance::unique("round_trip test with a very long tag indeed");
        assert_ne!(a, b);
        assert!(Instance::new(a.as_str()).is_ok(), "{a}");
        assert!(a.as_str().len() <= Instance::MAX_LEN);
    }
}
