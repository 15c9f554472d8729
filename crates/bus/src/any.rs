//! Topic-agnostic access for tools such as `vsj echo <topic>` (subscribe to a topic
//! chosen at run time) and `vsj replay` (publish one).

use serde::Serialize;

use crate::bus::{Bus, Publisher, Subscriber};
use crate::error::{PortError, PublishError, ReceiveError, WaitError};
use crate::topic::Topic;
use crate::types::{
    CycleTiming, ExternalTorque, Health, IoStatus, JointSetpoint, MotorReference, ProcessTable, SensorSample,
    SetpointStatus, SimFault, SimTruth, StiffnessEstimate, SwapRequest, SwapStatus, TorqueCommand,
};
use crate::wait::Waiter;

macro_rules! any_topic {
    ($($topic:ident($ty:ty)),* $(,)?) => {
        /// A sample of any topic.
        // The process table (~1 KB) is much larger than the rest; boxing it would cost
        // `Copy`, and tools handle one sample at a time.
        #[allow(clippy::large_enum_variant)]
        #[derive(Debug, Clone, Copy, PartialEq, Serialize)]
        #[serde(tag = "topic", content = "sample", rename_all = "kebab-case")]
        pub enum AnySample {
            $(
                #[doc = concat!("A [`", stringify!($ty), "`].")]
                $topic($ty),
            )*
        }

        impl AnySample {
            /// The topic it came from.
            #[must_use]
            pub fn topic(&self) -> Topic {
                match self {
                    $(AnySample::$topic(_) => Topic::$topic,)*
                }
            }

            /// Serializes the sample alone (its fields, without the topic tag), as
            /// `vsj echo <topic> --json` prints it.
            ///
            /// # Errors
            /// As the serializer's.
            pub fn serialize_sample<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
                match self {
                    $(AnySample::$topic(v) => v.serialize(serializer),)*
                }
            }
        }

        /// A subscriber on a topic chosen at run time.
        #[derive(Debug)]
        pub enum AnySubscriber {
            $(
                #[doc = concat!("On [`Topic::", stringify!($topic), "`].")]
                $topic(Subscriber<$ty>),
            )*
        }

        impl AnySubscriber {
            /// The topic.
            #[must_use]
            pub fn topic(&self) -> Topic {
                match self {
                    $(AnySubscriber::$topic(_) => Topic::$topic,)*
                }
            }

            /// Calls `f` with every unread sample, oldest first; returns how many.
            ///
            /// # Errors
            /// As [`Subscriber::drain`].
            pub fn drain(&self, mut f: impl FnMut(AnySample)) -> Result<usize, ReceiveError> {
                match self {
                    $(AnySubscriber::$topic(s) => s.drain(|v| f(AnySample::$topic(v))),)*
                }
            }

            /// A waiter that wakes when the topic is notified.
            ///
            /// # Errors
            /// As [`Subscriber::waiter`].
            pub fn waiter(&self) -> Result<Waiter, WaitError> {
                match self {
                    $(AnySubscriber::$topic(s) => s.waiter(),)*
                }
            }

            /// Adds the topic to `waiter`.
            ///
            /// # Errors
            /// As [`Waiter::watch`].
            pub fn watch_with(&self, waiter: &mut Waiter) -> Result<(), WaitError> {
                match self {
                    $(AnySubscriber::$topic(s) => waiter.watch(s),)*
                }
            }
        }

        /// A publisher on a topic chosen at run time.
        #[derive(Debug)]
        pub enum AnyPublisher {
            $(
                #[doc = concat!("On [`Topic::", stringify!($topic), "`].")]
                $topic(Publisher<$ty>),
            )*
        }

        impl AnyPublisher {
            /// The topic.
            #[must_use]
            pub fn topic(&self) -> Topic {
                match self {
                    $(AnyPublisher::$topic(_) => Topic::$topic,)*
                }
            }

            /// Publishes `sample` without waking anyone; returns how many subscribers it
            /// reached.
            ///
            /// # Errors
            /// [`AnyPublishError::WrongTopic`] if `sample` is of another topic (nothing is
            /// published then); [`AnyPublishError::Publish`] as [`Publisher::publish`].
            pub fn publish(&self, sample: AnySample) -> Result<usize, AnyPublishError> {
                match (self, sample) {
                    $((AnyPublisher::$topic(p), AnySample::$topic(v)) => Ok(p.publish(v)?),)*
                    (p, s) => Err(AnyPublishError::WrongTopic {
                        publisher: p.topic(),
                        sample: s.topic(),
                    }),
                }
            }

            /// [`AnyPublisher::publish`], then wakes the topic's waiters, as the
            /// sample's own publisher does on a live stack.
            ///
            /// # Errors
            /// As [`AnyPublisher::publish`] and [`Publisher::notify`].
            pub fn publish_and_notify(&self, sample: AnySample) -> Result<usize, AnyPublishError> {
                let delivered = self.publish(sample)?;
                self.notify()?;
                Ok(delivered)
            }

            /// Wakes the topic's waiters without publishing.
            ///
            /// # Errors
            /// As [`Publisher::notify`].
            pub fn notify(&self) -> Result<(), PublishError> {
                match self {
                    $(AnyPublisher::$topic(p) => p.notify(),)*
                }
            }

            /// Connects to subscribers created since the last publish (and hands them
            /// the history of state-like topics).
            ///
            /// # Errors
            /// As [`Publisher::update_connections`].
            pub fn update_connections(&self) -> Result<(), PublishError> {
                match self {
                    $(AnyPublisher::$topic(p) => p.update_connections(),)*
                }
            }
        }

        impl Bus {
            /// A publisher on `topic`, for samples of that topic only
            /// ([`AnyPublisher::publish`] refuses others).
            ///
            /// # Errors
            /// As [`Bus::publisher`].
            pub fn publisher_any(&self, topic: Topic) -> Result<AnyPublisher, PortError> {
                Ok(match topic {
                    $(Topic::$topic => AnyPublisher::$topic(self.publisher::<$ty>()?),)*
                })
            }

            /// A subscriber on `topic` with the topic's full buffer.
            ///
            /// # Errors
            /// As [`Bus::subscriber`].
            pub fn subscribe_any(&self, topic: Topic) -> Result<AnySubscriber, PortError> {
                Ok(match topic {
                    $(Topic::$topic => AnySubscriber::$topic(self.subscriber::<$ty>()?),)*
                })
            }
        }
    };
}

/// Publishing through an [`AnyPublisher`] failed.
#[derive(Debug, thiserror::Error)]
pub enum AnyPublishError {
    /// The sample is of another topic than the publisher's: nothing was published.
    #[error("a sample of topic {sample} cannot be published on topic {publisher}")]
    WrongTopic {
        /// The publisher's topic.
        publisher: Topic,
        /// The sample's topic.
        sample: Topic,
    },
    /// Publishing or notifying failed.
    #[error(transparent)]
    Publish(#[from] PublishError),
}

impl AnySample {
    /// Moves every `CLOCK_MONOTONIC` stamp of the sample by `delta_ns` (a stamp of 0,
    /// "none", stays 0; a result below 0 becomes 0). Durations, counters and readings
    /// are left as they are. `vsj replay` uses it to put a recorded sample on the
    /// replaying host's clock, so that what judges freshness by stamps (`vsj status`,
    /// the dashboard's charts) sees it as current.
    pub fn shift_stamps(&mut self, delta_ns: i64) {
        let shift = |t: &mut u64| {
            if *t != 0 {
                *t = u64::try_from((i128::from(*t) + i128::from(delta_ns)).max(0)).unwrap_or(u64::MAX);
            }
        };
        match self {
            AnySample::Sensors(s) => shift(&mut s.host_rx_ns),
            AnySample::Torque(s) => shift(&mut s.sent_ns),
            AnySample::Reference(s) => shift(&mut s.stamp_ns),
            AnySample::Setpoint(s) => shift(&mut s.stamp_ns),
            AnySample::SetpointStatus(s) => shift(&mut s.stamp_ns),
            AnySample::Stiffness(s) => shift(&mut s.stamp_ns),
            AnySample::IoStatus(s) => {
                shift(&mut s.stamp_ns);
                shift(&mut s.last_frame_ns);
            }
            AnySample::SimTruth(s) => shift(&mut s.sent_ns),
            AnySample::Health(s) => shift(&mut s.stamp_ns),
            AnySample::ExternalTorque(s) => shift(&mut s.stamp_ns),
            AnySample::Processes(s) => {
                shift(&mut s.stamp_ns);
                for e in &mut s.entries {
                    shift(&mut e.started_ns);
                }
            }
            AnySample::CycleTiming(s) => {
                for t in [
                    &mut s.rx_ns,
                    &mut s.published_ns,
                    &mut s.command_ns,
                    &mut s.encoded_ns,
                    &mut s.tx_ns,
                ] {
                    shift(t);
                }
            }
            AnySample::SwapRequest(s) => shift(&mut s.stamp_ns),
            AnySample::SwapStatus(s) => shift(&mut s.stamp_ns),
            AnySample::SimFault(_) => {}
        }
    }
}

any_topic! {
    Sensors(SensorSample),
    Torque(TorqueCommand),
    Reference(MotorReference),
    Setpoint(JointSetpoint),
    SetpointStatus(SetpointStatus),
    Stiffness(StiffnessEstimate),
    IoStatus(IoStatus),
    SimTruth(SimTruth),
    Health(Health),
    ExternalTorque(ExternalTorque),
    Processes(ProcessTable),
    CycleTiming(CycleTiming),
    SwapRequest(SwapRequest),
    SwapStatus(SwapStatus),
    SimFault(SimFault),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topic::Instance;

    #[test]
    fn any_publisher_publishes_its_topic_only() {
        let instance = Instance::unique("any-pub");
        let bus = Bus::open(&instance, "any-pub-test").unwrap();
        let sub = bus.subscribe_any(Topic::Sensors).unwrap();
        let publisher = bus.publisher_any(Topic::Sensors).unwrap();
        assert_eq!(publisher.topic(), Topic::Sensors);
        let sample = AnySample::Sensors(SensorSample {
            seq: 5,
            theta_j: 0.25,
            ..SensorSample::default()
        });
        assert_eq!(publisher.publish_and_notify(sample).unwrap(), 1);
        let wrong = AnySample::Stiffness(StiffnessEstimate::default());
        assert!(matches!(
            publisher.publish(wrong),
            Err(AnyPublishError::WrongTopic {
                publisher: Topic::Sensors,
                sample: Topic::Stiffness
            })
        ));
        let mut got = Vec::new();
        sub.drain(|s| got.push(s)).unwrap();
        assert_eq!(got, vec![sample], "the right sample once, the wrong one never");
        drop((sub, publisher, bus));
        let _ = crate::remove_instance_files(&instance);
    }

    #[test]
    fn stamps_shift_and_zero_stays_none() {
        let mut s = AnySample::CycleTiming(CycleTiming {
            seq: 3,
            rx_ns: 1_000,
            command_ns: 0,
            tx_ns: 2_000,
            ..CycleTiming::default()
        });
        s.shift_stamps(500);
        let AnySample::CycleTiming(c) = s else { unreachable!() };
        assert_eq!((c.seq, c.rx_ns, c.command_ns, c.tx_ns), (3, 1_500, 0, 2_500));
        let mut s = AnySample::Sensors(SensorSample {
            host_rx_ns: 100,
            theta_j: 0.5,
            ..SensorSample::default()
        });
        s.shift_stamps(-1_000);
        let AnySample::Sensors(v) = s else { unreachable!() };
        assert_eq!((v.host_rx_ns, v.theta_j), (0, 0.5));
    }
}
