//! Topic-agnostic access for tools such as `vsj echo <topic>`.

use serde::Serialize;

use crate::bus::{Bus, Subscriber};
use crate::error::{PortError, ReceiveError, WaitError};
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

        impl Bus {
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
