//! Errors, one enum per family of operations. Each variant names what was being done
//! and where (instance, topic); the iceoryx2 error, when there is one, is the
//! [`source`](std::error::Error::source), so it shows up in an `anyhow` chain without
//! iceoryx2 types leaking into this crate's API.

use crate::topic::{Instance, Topic};

/// The underlying (iceoryx2 or OS) error.
pub type Source = Box<dyn std::error::Error + Send + Sync + 'static>;

pub(crate) fn src<E: std::error::Error + Send + Sync + 'static>(e: E) -> Source {
    Box::new(e)
}

/// An invalid instance name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InstanceError {
    /// The name is empty.
    #[error("instance name is empty")]
    Empty,
    /// The name is longer than 32 bytes.
    #[error("instance name {name:?} is {len} bytes long, at most 32 are allowed")]
    TooLong {
        /// The rejected name.
        name: String,
        /// Its length in bytes.
        len: usize,
    },
    /// The name has a character outside `[A-Za-z0-9-]`.
    #[error("instance name {name:?} contains {ch:?}; only A-Z, a-z, 0-9 and '-' are allowed")]
    InvalidChar {
        /// The rejected name.
        name: String,
        /// The first offending character.
        ch: char,
    },
}

/// An unknown topic name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown topic {input:?}; known topics: {}", known_topics())]
pub struct ParseTopicError {
    /// What was given.
    pub input: String,
}

fn known_topics() -> String {
    Topic::ALL.map(Topic::as_str).join(", ")
}

/// Opening the bus ([`Bus::open`](crate::Bus::open)) failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The node name is not a valid iceoryx2 node name.
    #[error("invalid node name {name:?} in instance {instance}")]
    InvalidNodeName {
        /// The instance.
        instance: Instance,
        /// The rejected name.
        name: String,
        /// Why.
        #[source]
        source: Source,
    },
    /// The iceoryx2 configuration (prefix or root path) could not be built for the
    /// instance.
    #[error("cannot configure iceoryx2 for instance {instance}: {what}")]
    Config {
        /// The instance.
        instance: Instance,
        /// What was rejected.
        what: String,
    },
    /// iceoryx2 could not create the node (permissions on the root directory or
    /// `/dev/shm`, resources).
    #[error("cannot create iceoryx2 node {name:?} in instance {instance}")]
    Node {
        /// The instance.
        instance: Instance,
        /// The node name.
        name: String,
        /// Why.
        #[source]
        source: Source,
    },
}

/// The kind of port that could not be created.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortKind {
    /// A publisher.
    Publisher,
    /// A subscriber.
    Subscriber,
    /// The event notifier beside a publisher.
    Notifier,
    /// The event listener of a waiter.
    Listener,
}

impl core::fmt::Display for PortKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            PortKind::Publisher => "publisher",
            PortKind::Subscriber => "subscriber",
            PortKind::Notifier => "notifier",
            PortKind::Listener => "listener",
        })
    }
}

/// Opening a topic or creating one of its ports failed.
#[derive(Debug, thiserror::Error)]
pub enum PortError {
    /// The service exists with another payload type name or layout: the processes were
    /// built from different versions of vsj-bus (or a client mirrors a type wrongly).
    #[error(transparent)]
    TypeMismatch(Box<TypeConflict>),
    /// The service exists with the right type but other QoS than vsj's: a client created
    /// it first (with `open_or_create()` and its own settings) instead of opening it.
    #[error(transparent)]
    QosMismatch(Box<QosConflict>),
    /// The service exists but cannot be opened with vsj's settings, for a reason its
    /// static configuration does not show (iceoryx2's error says which).
    #[error("topic {topic} in instance {instance} is in use with settings vsj cannot open it with")]
    Incompatible {
        /// The instance.
        instance: Instance,
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// The publish-subscribe or event service could not be opened or created for
    /// another reason (permissions, resources, a crashed creator).
    #[error("cannot open topic {topic} in instance {instance}")]
    Service {
        /// The instance.
        instance: Instance,
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// All port slots of this kind are taken (by live ports or by dead processes not
    /// cleaned up yet; see [`cleanup_dead_nodes`](crate::cleanup_dead_nodes)).
    #[error("topic {topic} in instance {instance} has no free {kind} slot")]
    TooManyPorts {
        /// The instance.
        instance: Instance,
        /// The topic.
        topic: Topic,
        /// What kind of port.
        kind: PortKind,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// A port could not be created for another reason.
    #[error("cannot create a {kind} on topic {topic} in instance {instance}")]
    Port {
        /// The instance.
        instance: Instance,
        /// The topic.
        topic: Topic,
        /// What kind of port.
        kind: PortKind,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// A subscriber asked for a buffer larger than the topic allows.
    #[error("subscriber buffer {requested} on topic {topic} exceeds the topic's maximum {max}")]
    BufferTooLarge {
        /// The topic.
        topic: Topic,
        /// The requested buffer.
        requested: usize,
        /// The topic's `subscriber_max_buffer_size`.
        max: usize,
    },
}

/// A topic in use with another payload type ([`PortError::TypeMismatch`]).
#[derive(Debug, thiserror::Error)]
#[error(
    "topic {topic} in instance {instance} is in use with payload type {found}, this build has {expected} \
     (processes built from different vsj versions?); held by {holders}"
)]
pub struct TypeConflict {
    /// The instance.
    pub instance: Instance,
    /// The topic.
    pub topic: Topic,
    /// The payload type found: name, size and alignment in bytes.
    pub found: String,
    /// This build's payload type, the same way.
    pub expected: String,
    /// The live nodes that have the service open, with their pids.
    pub holders: String,
    /// The iceoryx2 error.
    #[source]
    pub source: Source,
}

/// A topic in use with other QoS than vsj's ([`PortError::QosMismatch`]).
#[derive(Debug, thiserror::Error)]
#[error(
    "topic {topic} in instance {instance} was created with other QoS than vsj's \
     ({pattern} service {service}: {differences}); held by {holders}. \
     A client created it before vsj: stop that client; clients must open() vsj's topics, \
     not create them (docs/data.md)",
    service = .topic.service_name()
)]
pub struct QosConflict {
    /// The instance.
    pub instance: Instance,
    /// The topic.
    pub topic: Topic,
    /// `"publish-subscribe"` or `"event"`.
    pub pattern: &'static str,
    /// Each setting that differs: `max_publishers 2 (vsj: 4)`, ...
    pub differences: String,
    /// The live nodes that have the service open, with their pids.
    pub holders: String,
    /// The iceoryx2 error.
    #[source]
    pub source: Source,
}

/// Publishing or notifying failed.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// The sample could not be loaned or delivered (shared memory exhausted, a broken
    /// connection to a subscriber).
    #[error("cannot publish on topic {topic}")]
    Send {
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// The sample was published but the waiters could not be woken.
    #[error("published on topic {topic}, but cannot notify its waiters")]
    Notify {
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// Connecting to new subscribers failed.
    #[error("cannot update the connections of a publisher on topic {topic}")]
    Connections {
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
}

/// Receiving failed.
#[derive(Debug, thiserror::Error)]
pub enum ReceiveError {
    /// iceoryx2 could not receive (a corrupted connection to a publisher).
    #[error("cannot receive on topic {topic}")]
    Receive {
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
}

/// Setting up or running a [`Waiter`](crate::Waiter) or a wait of a
/// [`CycleWaiter`](crate::CycleWaiter) failed.
#[derive(Debug, thiserror::Error)]
pub enum WaitError {
    /// Pending notifications could not be read from a listener.
    #[error("cannot read the notifications of topic {topic}")]
    Listener {
        /// The topic.
        topic: Topic,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// Polling the listeners' descriptors failed (not a timeout and not a signal).
    #[error("polling the listeners failed")]
    Poll {
        /// The system error.
        #[source]
        source: std::io::Error,
    },
    /// A waiter watches at most this many topics.
    #[error("a waiter watches at most {max} topics")]
    TooManyTopics {
        /// The limit.
        max: usize,
    },
    /// The waiter watches no topic, so waiting would never wake.
    #[error("the waiter watches no topic")]
    Empty,
    /// The listener for a topic could not be created (e.g. no free listener slot).
    #[error(transparent)]
    Port(#[from] PortError),
}

/// The controller activation request-response failed.
#[derive(Debug, thiserror::Error)]
pub enum RpcError {
    /// The activation service could not be opened or created.
    #[error("cannot open the activation service in instance {instance}")]
    Service {
        /// The instance.
        instance: Instance,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// The client or server port could not be created.
    #[error("cannot create the activation {what} in instance {instance}")]
    Port {
        /// The instance.
        instance: Instance,
        /// `"client"` or `"server"`.
        what: &'static str,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// The request could not be sent.
    #[error("cannot send the activation request in instance {instance}")]
    Send {
        /// The instance.
        instance: Instance,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// No server (vsj-io) was connected when the request was sent.
    #[error("no activation server (vsj-io) in instance {instance}")]
    NoServer {
        /// The instance.
        instance: Instance,
    },
    /// No response arrived in time.
    #[error("no activation response within {timeout:?} in instance {instance}")]
    Timeout {
        /// The instance.
        instance: Instance,
        /// How long was waited.
        timeout: core::time::Duration,
    },
    /// A shutdown signal arrived while waiting for the response.
    #[error("interrupted while waiting for the activation response")]
    Interrupted,
    /// Receiving a request or a response failed.
    #[error("cannot receive on the activation service in instance {instance}")]
    Receive {
        /// The instance.
        instance: Instance,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// The response could not be sent back.
    #[error("cannot send the activation response in instance {instance}")]
    Respond {
        /// The instance.
        instance: Instance,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
}

/// Listing or cleaning up an instance failed.
#[derive(Debug, thiserror::Error)]
pub enum AdminError {
    /// The iceoryx2 configuration could not be built for the instance.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The nodes of the instance could not be listed.
    #[error("cannot list the nodes of instance {instance}")]
    List {
        /// The instance.
        instance: Instance,
        /// The iceoryx2 error.
        #[source]
        source: Source,
    },
    /// The instance still has live nodes, so its files must not be removed.
    #[error("instance {instance} still has {alive} live node(s); stop them first")]
    InUse {
        /// The instance.
        instance: Instance,
        /// How many nodes are alive.
        alive: usize,
    },
    /// A file or directory could not be removed.
    #[error("cannot remove {path} of instance {instance}")]
    Io {
        /// The instance.
        instance: Instance,
        /// The path.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}
