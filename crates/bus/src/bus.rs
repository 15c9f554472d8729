//! The node of a process and the typed publishers and subscribers built from it.

use core::time::Duration;
use std::sync::Once;
use std::sync::atomic::{AtomicBool, Ordering};

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerCreateError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::port::publisher::{Publisher as IoxPublisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber as IoxSubscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event as event_factory, publish_subscribe};
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};

use crate::error::{OpenError, PortError, PortKind, PublishError, ReceiveError, src};
use crate::topic::{Instance, Message, Topic};
use crate::wait::WaitOutcome;

/// The iceoryx2 service variant used everywhere: inter-process, single-threaded ports.
pub(crate) type Svc = ipc::Service;

type PsFactory<T> = publish_subscribe::PortFactory<Svc, T, ()>;
type EventFactory = event_factory::PortFactory<Svc>;

/// How often a transient open failure (another process creating or removing the same
/// service at that moment) is retried, and how long to wait in between.
const OPEN_RETRIES: u32 = 20;
const OPEN_RETRY_DELAY: Duration = Duration::from_millis(10);

static SHUTDOWN: AtomicBool = AtomicBool::new(false);

/// Whether a shutdown has been requested in this process: SIGINT or SIGTERM seen by
/// any [`Waiter`](crate::Waiter) or [`Bus`] wait, or [`request_shutdown`] called.
/// Once true it stays true.
///
/// This only reads the latch; [`Bus::shutdown_requested`] also polls for a signal
/// that no wait has seen yet.
#[must_use]
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::Relaxed)
}

/// Requests a shutdown of this process as if SIGTERM had arrived: every following
/// wait returns [`WaitOutcome::Interrupted`]. The latch is process-wide and cannot be
/// reset.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::Relaxed);
}

fn init_logging() {
    static ONCE: Once = Once::new();
    // iceoryx2 logs at Info/Warn by default ("No config file was loaded" in every
    // process); vsj wants errors only unless the user asks for more.
    ONCE.call_once(|| set_log_level_from_env_or(LogLevel::Error));
}

/// The iceoryx2 configuration of `instance`: built from iceoryx2's defaults (never from
/// a config file on the machine, so every process agrees), with the instance's prefix
/// and root directory.
pub(crate) fn config_for(instance: &Instance) -> Result<Config, OpenError> {
    init_logging();
    crate::wait::sys::install_shutdown_latch();
    let mut config = Config::default();
    let prefix = instance.prefix();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| OpenError::Config {
        instance: instance.clone(),
        what: format!("prefix {prefix:?}: {e}"),
    })?;
    let root = instance.root_path();
    let root_path = Path::new(root.as_bytes()).map_err(|e| OpenError::Config {
        instance: instance.clone(),
        what: format!("root path {root:?}: {e}"),
    })?;
    config.global.set_root_path(&root_path);
    Ok(config)
}

/// Where `vsj up` writes the iceoryx2 config of `instance` for other tools:
/// `<runtime dir>/config/iceoryx2.toml` (`/tmp/vsj-run/<instance>/config/iceoryx2.toml`).
///
/// iceoryx2 0.10's own CLI (`iox2`) takes no config option and reads no environment
/// variable; it loads `config/iceoryx2.toml` relative to the current directory first.
/// So `iox2` run in [`Instance::runtime_dir`] sees the instance (docs/data.md).
#[must_use]
pub fn iceoryx2_config_path(instance: &Instance) -> std::path::PathBuf {
    instance.runtime_dir().join("config").join("iceoryx2.toml")
}

/// The iceoryx2 config of `instance` as iceoryx2's TOML: the two keys in which it
/// differs from iceoryx2's defaults, `global.root-path` and `global.prefix`, exactly as
/// every vsj process sets them (every other key is iceoryx2's default in vsj too).
#[must_use]
pub fn iceoryx2_config_toml(instance: &Instance) -> String {
    // Instance names are [A-Za-z0-9-] and the root base is a constant, so both values
    // are plain TOML basic strings without escapes.
    format!(
        "# iceoryx2 config of vsj instance {instance}, written by `vsj up`.\n\
         # For iox2 (run it in the directory above this one), Python, C and C++ clients:\n\
         # docs/data.md. Every key not set here is iceoryx2's default, as in vsj.\n\
         [global]\n\
         root-path = \"{}\"\n\
         prefix = \"{}\"\n",
        instance.root_path(),
        instance.prefix()
    )
}

/// Writes [`iceoryx2_config_toml`] to [`iceoryx2_config_path`] (atomically: a reader
/// sees the old file or the new one) and returns the path.
///
/// # Errors
/// [`AdminError::Io`](crate::AdminError::Io) if the directory or file cannot be written.
pub fn write_iceoryx2_config(instance: &Instance) -> Result<std::path::PathBuf, crate::AdminError> {
    let path = iceoryx2_config_path(instance);
    let io_error = |path: &std::path::Path| {
        let instance = instance.clone();
        let path = path.display().to_string();
        move |source| crate::AdminError::Io { instance, path, source }
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
    }
    let tmp = path.with_extension(format!("toml.{}.tmp", std::process::id()));
    std::fs::write(&tmp, iceoryx2_config_toml(instance)).map_err(io_error(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(io_error(&path))?;
    Ok(path)
}

pub(crate) fn service_name(name: &str) -> Result<ServiceName, iceoryx2::service::service_name::ServiceNameError> {
    ServiceName::new(name)
}

/// One process's connection to a vsj instance: an iceoryx2 node configured for the
/// instance, from which all ports are made.
///
/// Opening a bus also installs iceoryx2's handler for SIGINT and SIGTERM: from then on
/// these signals no longer kill the process but make every wait return
/// [`WaitOutcome::Interrupted`], so the process can shut down in order. A loop that
/// does not wait on the bus must poll [`Bus::shutdown_requested`].
///
/// Ports are not `Send` (single-threaded iceoryx2 ports); the `Bus` itself is, so it
/// can be moved into the thread that does the bus work.
#[derive(Debug)]
pub struct Bus {
    node: Node<Svc>,
    instance: Instance,
    name: String,
}

impl Bus {
    /// Opens the bus of `instance` for a process called `node_name` (shown by
    /// [`list_nodes`](crate::list_nodes); need not be unique).
    ///
    /// Also reads the slow-wake fault injection ([`SLOW_WAKE_ENV`](crate::SLOW_WAKE_ENV)).
    ///
    /// # Errors
    /// [`OpenError`] if the name is invalid, `VSJ_SLOW_WAKE_US` is malformed, or
    /// iceoryx2 cannot create the node.
    pub fn open(instance: &Instance, node_name: &str) -> Result<Bus, OpenError> {
        let config = config_for(instance)?;
        crate::wait::slow_wake::init_slow_wake().map_err(|e| OpenError::Config {
            instance: instance.clone(),
            what: e.to_string(),
        })?;
        let name = NodeName::new(node_name).map_err(|e| OpenError::InvalidNodeName {
            instance: instance.clone(),
            name: node_name.to_owned(),
            source: src(e),
        })?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<Svc>()
            .map_err(|e| OpenError::Node {
                instance: instance.clone(),
                name: node_name.to_owned(),
                source: src(e),
            })?;
        // iceoryx2 installs its signal handler lazily, on the first wait. Do it now so
        // that SIGTERM behaves the same before and after the first wait.
        if let Err(NodeWaitFailure::TerminationRequest) = node.wait(Duration::ZERO) {
            request_shutdown();
        }
        Ok(Bus {
            node,
            instance: instance.clone(),
            name: node_name.to_owned(),
        })
    }

    /// The instance this bus belongs to.
    #[must_use]
    pub fn instance(&self) -> &Instance {
        &self.instance
    }

    /// The node name given to [`Bus::open`].
    #[must_use]
    pub fn node_name(&self) -> &str {
        &self.name
    }

    /// A publisher on `T`'s topic.
    ///
    /// # Errors
    /// [`PortError`] if the topic cannot be opened (e.g. a process of another vsj
    /// version uses it) or all publisher slots are taken.
    pub fn publisher<T: Message>(&self) -> Result<Publisher<T>, PortError> {
        let topic = T::TOPIC;
        let service = self.open_pubsub::<T>()?;
        let event = self.open_event(topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| self.port_error(topic, PortKind::Publisher, e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| self.port_error(topic, PortKind::Notifier, e))?;
        Ok(Publisher {
            publisher,
            notifier,
            _service: service,
            _event: event,
        })
    }

    /// A subscriber on `T`'s topic with the topic's full buffer
    /// ([`Qos::subscriber_max_buffer_size`](crate::Qos::subscriber_max_buffer_size)).
    ///
    /// A subscriber only receives what is published after it exists, plus, on
    /// state-like topics, the last sample of each live publisher (history), delivered
    /// when that publisher next publishes or calls
    /// [`Publisher::update_connections`].
    ///
    /// # Errors
    /// [`PortError`] if the topic cannot be opened or all subscriber slots are taken.
    pub fn subscriber<T: Message>(&self) -> Result<Subscriber<T>, PortError> {
        self.subscriber_with_buffer(T::TOPIC.qos().subscriber_max_buffer_size)
    }

    /// A subscriber on `T`'s topic keeping at most `buffer` unread samples per
    /// publisher (the oldest is overwritten when full).
    ///
    /// # Errors
    /// [`PortError::BufferTooLarge`] if `buffer` exceeds the topic's maximum; otherwise
    /// as [`Bus::subscriber`].
    pub fn subscriber_with_buffer<T: Message>(&self, buffer: usize) -> Result<Subscriber<T>, PortError> {
        let topic = T::TOPIC;
        let qos = topic.qos();
        if buffer > qos.subscriber_max_buffer_size {
            return Err(PortError::BufferTooLarge {
                topic,
                requested: buffer,
                max: qos.subscriber_max_buffer_size,
            });
        }
        let buffer = buffer.max(1);
        let service = self.open_pubsub::<T>()?;
        let event = self.open_event(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(buffer)
            .history_request(qos.history_size.min(buffer))
            .create()
            .map_err(|e| self.port_error(topic, PortKind::Subscriber, e))?;
        Ok(Subscriber {
            subscriber,
            event,
            _service: service,
            instance: self.instance.clone(),
            drain_limit: buffer.saturating_mul(qos.max_publishers).max(1),
        })
    }

    /// Sleeps for `duration` unless a shutdown is requested first; for loops that are
    /// paced by time rather than by samples.
    ///
    /// Returns [`WaitOutcome::Timeout`] after sleeping (possibly a little less if
    /// another signal arrived) and [`WaitOutcome::Interrupted`] on SIGINT/SIGTERM or
    /// [`request_shutdown`].
    pub fn sleep(&self, duration: Duration) -> WaitOutcome {
        sleep_unless_stopped(duration)
    }

    /// Whether SIGINT or SIGTERM has arrived (or [`request_shutdown`] was called).
    /// Cheap (an atomic read of iceoryx2's signal latch, no system call); call it once
    /// per cycle in loops that block on something other than the bus.
    #[must_use]
    pub fn shutdown_requested(&self) -> bool {
        crate::wait::sys::poll_signals()
    }

    /// Removes the resources of dead processes of this instance; returns how many
    /// nodes were cleaned up. iceoryx2 also does this when a node is created and when a
    /// service is opened.
    pub fn cleanup_dead_nodes(&self) -> usize {
        let state = self.node.try_cleanup_dead_nodes();
        usize::try_from(state.cleanups).unwrap_or(usize::MAX)
    }

    pub(crate) fn node(&self) -> &Node<Svc> {
        &self.node
    }

    fn open_pubsub<T: Message>(&self) -> Result<PsFactory<T>, PortError> {
        let topic = T::TOPIC;
        let qos = topic.qos();
        self.open_service(
            topic,
            |node, name| {
                node.service_builder(name)
                    .publish_subscribe::<T>()
                    .max_publishers(qos.max_publishers)
                    .max_subscribers(qos.max_subscribers)
                    .max_nodes(qos.max_nodes)
                    .subscriber_max_buffer_size(qos.subscriber_max_buffer_size)
                    .subscriber_max_borrowed_samples(qos.subscriber_max_borrowed_samples)
                    .history_size(qos.history_size)
                    .enable_safe_overflow(qos.enable_safe_overflow)
                    .open_or_create()
            },
            pubsub_is_transient,
            pubsub_is_incompatible,
        )
        .map_err(|e| match e {
            PortError::Incompatible { source, .. } => {
                self.diagnose(topic, MessagingPattern::PublishSubscribe, source, || {
                    TypeDetail::new::<T>(TypeVariant::FixedSize)
                })
            }
            other => other,
        })
    }

    pub(crate) fn open_event(&self, topic: Topic) -> Result<EventFactory, PortError> {
        let qos = topic.qos();
        self.open_service(
            topic,
            |node, name| {
                node.service_builder(name)
                    .event()
                    .max_listeners(qos.max_listeners)
                    .max_notifiers(qos.max_notifiers)
                    .max_nodes(qos.max_nodes)
                    .open_or_create()
            },
            event_is_transient,
            event_is_incompatible,
        )
        .map_err(|e| match e {
            PortError::Incompatible { source, .. } => {
                self.diagnose(topic, MessagingPattern::Event, source, TypeDetail::default)
            }
            other => other,
        })
    }

    /// Why `topic`'s service could not be opened with vsj's settings: reads the
    /// service's static configuration and nodes, and names the payload type (blaming
    /// versions only when it differs) or each QoS value that differs, and the live
    /// nodes that hold the service. Falls back to [`PortError::Incompatible`].
    fn diagnose(
        &self,
        topic: Topic,
        pattern: MessagingPattern,
        source: crate::error::Source,
        ours: impl FnOnce() -> TypeDetail,
    ) -> PortError {
        let fallback = |source| PortError::Incompatible {
            instance: self.instance.clone(),
            topic,
            source,
        };
        let service = topic.service_name();
        let (Ok(name), Ok(config)) = (service_name(&service), config_for(&self.instance)) else {
            return fallback(source);
        };
        let Ok(Some(details)) = <Svc as iceoryx2::service::Service>::details(&name, &config, pattern) else {
            return fallback(source);
        };
        let holders = holders(details.dynamic_details.as_ref());
        let qos = topic.qos();
        let mut differences = Vec::new();
        let mut differ = |what: &str, found: String, vsj: String| {
            if found != vsj {
                differences.push(format!("{what} {found} (vsj: {vsj})"));
            }
        };
        let pattern_name = if pattern == MessagingPattern::Event {
            let e = details.static_details.event();
            differ(
                "max_listeners",
                e.max_listeners().to_string(),
                qos.max_listeners.to_string(),
            );
            differ(
                "max_notifiers",
                e.max_notifiers().to_string(),
                qos.max_notifiers.to_string(),
            );
            differ("max_nodes", e.max_nodes().to_string(), qos.max_nodes.to_string());
            "event"
        } else {
            let ps = details.static_details.publish_subscribe();
            let found = &ps.message_type_details().payload;
            let ours = ours();
            let describe = |t: &TypeDetail| format!("{} ({} B, align {})", t.type_name(), t.size(), t.alignment());
            if found.type_name() != ours.type_name()
                || found.size() != ours.size()
                || found.alignment() != ours.alignment()
            {
                return PortError::TypeMismatch(Box::new(crate::error::TypeConflict {
                    instance: self.instance.clone(),
                    topic,
                    found: describe(found),
                    expected: describe(&ours),
                    holders,
                    source,
                }));
            }
            differ(
                "max_publishers",
                ps.max_publishers().to_string(),
                qos.max_publishers.to_string(),
            );
            differ(
                "max_subscribers",
                ps.max_subscribers().to_string(),
                qos.max_subscribers.to_string(),
            );
            differ("max_nodes", ps.max_nodes().to_string(), qos.max_nodes.to_string());
            differ(
                "subscriber_max_buffer_size",
                ps.subscriber_max_buffer_size().to_string(),
                qos.subscriber_max_buffer_size.to_string(),
            );
            differ(
                "subscriber_max_borrowed_samples",
                ps.subscriber_max_borrowed_samples().to_string(),
                qos.subscriber_max_borrowed_samples.to_string(),
            );
            differ(
                "history_size",
                ps.history_size().to_string(),
                qos.history_size.to_string(),
            );
            differ(
                "enable_safe_overflow",
                ps.has_safe_overflow().to_string(),
                qos.enable_safe_overflow.to_string(),
            );
            "publish-subscribe"
        };
        if differences.is_empty() {
            return fallback(source);
        }
        PortError::QosMismatch(Box::new(crate::error::QosConflict {
            instance: self.instance.clone(),
            topic,
            pattern: pattern_name,
            differences: differences.join(", "),
            holders,
            source,
        }))
    }

    /// Opens or creates `topic`'s service with `build`, retrying a transient failure
    /// (another process creating it at the same moment) up to `OPEN_RETRIES` times.
    fn open_service<S, E: Copy + std::error::Error + Send + Sync + 'static>(
        &self,
        topic: Topic,
        mut build: impl FnMut(&Node<Svc>, &ServiceName) -> Result<S, E>,
        transient: fn(E) -> bool,
        incompatible: fn(E) -> bool,
    ) -> Result<S, PortError> {
        let name = service_name(&topic.service_name()).map_err(|e| PortError::Service {
            instance: self.instance.clone(),
            topic,
            source: src(e),
        })?;
        let mut attempt = 0;
        loop {
            match build(&self.node, &name) {
                Ok(service) => return Ok(service),
                Err(e) if attempt < OPEN_RETRIES && transient(e) => {
                    attempt += 1;
                    std::thread::sleep(OPEN_RETRY_DELAY);
                }
                Err(e) if incompatible(e) => {
                    return Err(PortError::Incompatible {
                        instance: self.instance.clone(),
                        topic,
                        source: src(e),
                    });
                }
                Err(e) => {
                    return Err(PortError::Service {
                        instance: self.instance.clone(),
                        topic,
                        source: src(e),
                    });
                }
            }
        }
    }

    fn port_error<E: PortCreateError>(&self, topic: Topic, kind: PortKind, e: E) -> PortError {
        port_error(&self.instance, topic, kind, e)
    }
}

/// The live nodes of a service as `name (pid N), ...`, or why there are none to name.
fn holders(dynamic: Option<&iceoryx2::service::ServiceDynamicDetails<Svc>>) -> String {
    use iceoryx2::node::{NodeState, NodeView};
    let Some(dynamic) = dynamic else {
        return "nodes unknown (no access to the service's dynamic state)".to_owned();
    };
    let mut alive = Vec::new();
    let mut dead = 0;
    for node in &dynamic.nodes {
        match node {
            NodeState::Alive(view) => alive.push(match view.details() {
                Some(d) => format!("{} (pid {})", d.name().as_str(), d.process_id().value()),
                None => format!("node {} (details unreadable)", view.id().value()),
            }),
            NodeState::Dead(_) => dead += 1,
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
    }
    match (alive.is_empty(), dead) {
        (false, _) => format!("live node(s) {}", alive.join(", ")),
        (true, 0) => "no live node".to_owned(),
        (true, n) => format!("no live node ({n} dead, cleaned up at the next open)"),
    }
}

pub(crate) trait PortCreateError: std::error::Error + Send + Sync + 'static {
    fn exceeds_max(&self) -> bool;
}

impl PortCreateError for PublisherCreateError {
    fn exceeds_max(&self) -> bool {
        *self == PublisherCreateError::ExceedsMaxSupportedPublishers
    }
}

impl PortCreateError for SubscriberCreateError {
    fn exceeds_max(&self) -> bool {
        *self == SubscriberCreateError::ExceedsMaxSupportedSubscribers
    }
}

impl PortCreateError for NotifierCreateError {
    fn exceeds_max(&self) -> bool {
        *self == NotifierCreateError::ExceedsMaxSupportedNotifiers
    }
}

impl PortCreateError for ListenerCreateError {
    fn exceeds_max(&self) -> bool {
        *self == ListenerCreateError::ExceedsMaxSupportedListeners
    }
}

pub(crate) fn port_error<E: PortCreateError>(instance: &Instance, topic: Topic, kind: PortKind, e: E) -> PortError {
    if e.exceeds_max() {
        PortError::TooManyPorts {
            instance: instance.clone(),
            topic,
            kind,
            source: src(e),
        }
    } else {
        PortError::Port {
            instance: instance.clone(),
            topic,
            kind,
            source: src(e),
        }
    }
}

fn pubsub_is_transient(e: PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    use PublishSubscribeOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::PublishSubscribeOpenError(O::IsMarkedForDestruction | O::DoesNotExist)
            | E::PublishSubscribeCreateError(C::AlreadyExists | C::IsBeingCreatedByAnotherInstance)
    )
}

fn pubsub_is_incompatible(e: PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenError as O;
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            O::IncompatibleTypes
                | O::IncompatibleMessagingPattern
                | O::IncompatibleAttributes
                | O::IncompatibleOverflowBehavior
                | O::DoesNotSupportRequestedMinBufferSize
                | O::DoesNotSupportRequestedMinHistorySize
                | O::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | O::DoesNotSupportRequestedAmountOfPublishers
                | O::DoesNotSupportRequestedAmountOfSubscribers
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::VersionMismatch
        )
    )
}

fn event_is_transient(e: EventOpenOrCreateError) -> bool {
    use EventCreateError as C;
    use EventOpenError as O;
    use EventOpenOrCreateError as E;
    matches!(
        e,
        E::SystemInFlux
            | E::EventOpenError(O::IsMarkedForDestruction | O::DoesNotExist)
            | E::EventCreateError(C::AlreadyExists | C::IsBeingCreatedByAnotherInstance)
    )
}

fn event_is_incompatible(e: EventOpenOrCreateError) -> bool {
    use EventOpenError as O;
    matches!(
        e,
        EventOpenOrCreateError::EventOpenError(
            O::IncompatibleMessagingPattern
                | O::IncompatibleAttributes
                | O::IncompatibleDeadline
                | O::IncompatibleNotifierCreatedEvent
                | O::IncompatibleNotifierDroppedEvent
                | O::IncompatibleNotifierDeadEvent
                | O::DoesNotSupportRequestedAmountOfNotifiers
                | O::DoesNotSupportRequestedAmountOfListeners
                | O::DoesNotSupportRequestedMaxEventId
                | O::DoesNotSupportRequestedAmountOfNodes
                | O::VersionMismatch
        )
    )
}

/// Publishes `T` on its topic, optionally waking the topic's [`Waiter`](crate::Waiter)s.
#[derive(Debug)]
pub struct Publisher<T: Message> {
    // Ports first: fields drop in order, ports before their services.
    publisher: IoxPublisher<Svc, T, ()>,
    notifier: Notifier<Svc>,
    _service: PsFactory<T>,
    _event: EventFactory,
}

impl<T: Message> Publisher<T> {
    /// The topic.
    #[must_use]
    pub fn topic(&self) -> Topic {
        T::TOPIC
    }

    /// Copies `value` into shared memory and delivers it to every connected
    /// subscriber without waking anyone; returns how many subscribers it reached.
    ///
    /// # Errors
    /// [`PublishError::Send`] if shared memory is exhausted or a connection broke.
    pub fn publish(&self, value: T) -> Result<usize, PublishError> {
        self.publisher.send_copy(value).map_err(|e| PublishError::Send {
            topic: T::TOPIC,
            source: src(e),
        })
    }

    /// [`Publisher::publish`], then wakes the topic's waiters: what vsj-io does with
    /// every sensor sample and a controller with every command. Returns how many
    /// subscribers the sample reached.
    ///
    /// # Errors
    /// [`PublishError::Send`] as for `publish` (nobody is notified then);
    /// [`PublishError::Notify`] if the sample went out but the wake-up did not.
    pub fn publish_and_notify(&self, value: T) -> Result<usize, PublishError> {
        let delivered = self.publish(value)?;
        self.notify()?;
        Ok(delivered)
    }

    /// Wakes the topic's waiters without publishing.
    ///
    /// # Errors
    /// [`PublishError::Notify`] if a listener's socket could not be written.
    pub fn notify(&self) -> Result<(), PublishError> {
        self.notifier.notify().map(|_| ()).map_err(|e| PublishError::Notify {
            topic: T::TOPIC,
            source: src(e),
        })
    }

    /// Connects to subscribers created since the last publish and hands them the
    /// history (state-like topics). Publishing does this too; call it periodically in
    /// a process that publishes rarely, so late subscribers get the last value.
    ///
    /// # Errors
    /// [`PublishError::Connections`] if a connection could not be set up.
    ///
    /// It also connects the notifier to waiters created since. A process on a deadline
    /// calls it in its slack (vsj-io: while it waits for the rig's frame), so that the
    /// shared-memory mappings a new subscriber needs are not made inside a cycle.
    pub fn update_connections(&self) -> Result<(), PublishError> {
        // Infallible in iceoryx2 0.10.
        let _ = self.notifier.update_connections();
        self.publisher
            .update_connections()
            .map_err(|e| PublishError::Connections {
                topic: T::TOPIC,
                source: src(e),
            })
    }
}

/// Receives `T` from its topic. Payloads are copied out and the shared-memory sample
/// released at once, so a subscriber never holds samples (holding them would make
/// iceoryx2's `receive` fail with `ExceedsMaxBorrows`).
#[derive(Debug)]
pub struct Subscriber<T: Message> {
    subscriber: IoxSubscriber<Svc, T, ()>,
    event: EventFactory,
    _service: PsFactory<T>,
    instance: Instance,
    drain_limit: usize,
}

impl<T: Message> Subscriber<T> {
    /// The topic.
    #[must_use]
    pub fn topic(&self) -> Topic {
        T::TOPIC
    }

    /// Unread samples this subscriber keeps per publisher.
    #[must_use]
    pub fn buffer_size(&self) -> usize {
        self.subscriber.buffer_size()
    }

    /// The oldest unread sample, if any.
    ///
    /// # Errors
    /// [`ReceiveError`] if the connection to a publisher is corrupted.
    pub fn receive(&self) -> Result<Option<T>, ReceiveError> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(ReceiveError::Receive {
                topic: T::TOPIC,
                source: src(e),
            }),
        }
    }

    /// Calls `f` with every unread sample, oldest first; returns how many.
    ///
    /// Stops after `buffer_size * max_publishers` samples (everything that can be
    /// queued), so a publisher that keeps publishing cannot hold the caller forever.
    ///
    /// # Errors
    /// [`ReceiveError`] as for [`Subscriber::receive`]; samples before the error have
    /// been passed to `f`.
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<usize, ReceiveError> {
        let mut n = 0;
        while n < self.drain_limit {
            match self.receive()? {
                Some(value) => {
                    f(value);
                    n += 1;
                }
                None => break,
            }
        }
        Ok(n)
    }

    /// Drains all unread samples and returns the newest (the last received); `None`
    /// if there was nothing new.
    ///
    /// With several publishers on the topic, "newest" is the last one read, which is
    /// the newest of the last publisher read; use a `seq` or stamp to pick across
    /// publishers.
    ///
    /// # Errors
    /// [`ReceiveError`] as for [`Subscriber::receive`].
    pub fn latest(&self) -> Result<Option<T>, ReceiveError> {
        let mut last = None;
        self.drain(|v| last = Some(v))?;
        Ok(last)
    }

    /// Connects to publishers created (and lets go of those gone) since the last
    /// receive. Receiving does this too; a process on a deadline calls it in its slack
    /// (vsj-io: while it waits for the rig's frame), so that mapping a new publisher's
    /// shared memory is not done inside a cycle.
    ///
    /// # Errors
    /// [`ReceiveError`] if a connection could not be set up.
    pub fn update_connections(&self) -> Result<(), ReceiveError> {
        self.subscriber.update_connections().map_err(|e| ReceiveError::Receive {
            topic: T::TOPIC,
            source: src(e),
        })
    }

    /// Whether unread samples are waiting.
    ///
    /// # Errors
    /// [`ReceiveError`] if the connection to a publisher is corrupted.
    pub fn has_samples(&self) -> Result<bool, ReceiveError> {
        self.subscriber.has_samples().map_err(|e| ReceiveError::Receive {
            topic: T::TOPIC,
            source: src(e),
        })
    }

    /// A [`Waiter`](crate::Waiter) that wakes when a publisher on this topic notifies.
    ///
    /// # Errors
    /// [`WaitError`](crate::WaitError) if no listener slot is free or the wait set
    /// cannot be created.
    pub fn waiter(&self) -> Result<crate::Waiter, crate::WaitError> {
        let mut waiter = crate::Waiter::new()?;
        waiter.watch(self)?;
        Ok(waiter)
    }

    pub(crate) fn listener(&self) -> Result<Listener<Svc>, PortError> {
        self.event
            .listener_builder()
            .create()
            .map_err(|e| port_error(&self.instance, T::TOPIC, PortKind::Listener, e))
    }
}

/// [`Bus::sleep`], for code that holds ports but not the [`Bus`] (the bus clients).
pub(crate) fn sleep_unless_stopped(duration: Duration) -> WaitOutcome {
    use crate::wait::sys;
    if sys::poll_signals() {
        return WaitOutcome::Interrupted;
    }
    let deadline = crate::time::monotonic_ns().saturating_add(u64::try_from(duration.as_nanos()).unwrap_or(u64::MAX));
    match sys::block(&mut [], Some(deadline)) {
        // A signal cut the sleep short: SIGINT/SIGTERM end it, others only shorten it.
        Ok(sys::Woke::Signal) if sys::poll_signals() => WaitOutcome::Interrupted,
        Ok(_) => WaitOutcome::Timeout,
        // ppoll with no descriptors fails only for a bad timeout: sleep plainly.
        Err(_) => {
            std::thread::sleep(duration);
            WaitOutcome::Timeout
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The file other tools load is the config every vsj process builds.
    #[test]
    fn written_config_is_what_vsj_uses() {
        let instance = Instance::unique("config-file");
        let dir = std::env::temp_dir().join(format!("vsj-config-test-{instance}"));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("iceoryx2.toml");
        std::fs::write(&file, iceoryx2_config_toml(&instance)).unwrap();
        let path = FilePath::new(file.display().to_string().as_bytes()).unwrap();
        let loaded = Config::from_file(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(loaded, config_for(&instance).unwrap());
        assert_eq!(
            iceoryx2_config_path(&instance),
            instance.runtime_dir().join("config/iceoryx2.toml")
        );
    }
}
