//! Typed views of the code fields in the samples (`SetpointStatus::reason`,
//! `SwapStatus::stage`, ...). The samples keep their plain integer fields (their layouts
//! are the wire format, and another publisher may put any value there); these enums
//! give the compiler the known values, a fallible conversion from the wire value, and
//! `Display` for logs and tools. An unknown value stays representable: it is the field
//! itself, and converting it fails with [`UnknownCode`].

/// A code field held a value this build does not know (a newer or foreign publisher).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("unknown code {0}")]
pub struct UnknownCode(pub u64);

/// Declares a code enum: its wire type, variants with their values and names, a
/// `TryFrom` of the wire type, `code()`, `Display`, and `name_of(raw)` (`"unknown"` for
/// values it does not know).
macro_rules! wire_code {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident: $wire:ty {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal => $text:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr($wire)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant = $value, )+
        }

        impl $name {
            /// Every value, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The value on the wire.
            #[must_use]
            pub const fn code(self) -> $wire {
                self as $wire
            }

            /// The short name (as in logs, `vsj status` and JSON).
            #[must_use]
            pub const fn name(self) -> &'static str {
                match self {
                    $( $name::$variant => $text, )+
                }
            }

            /// The name of a raw wire value, `"unknown"` if this build does not know it.
            #[must_use]
            pub fn name_of(raw: $wire) -> &'static str {
                $name::try_from(raw).map_or("unknown", $name::name)
            }
        }

        impl TryFrom<$wire> for $name {
            type Error = $crate::codes::UnknownCode;

            fn try_from(raw: $wire) -> Result<Self, Self::Error> {
                match raw {
                    $( $value => Ok($name::$variant), )+
                    other => Err($crate::codes::UnknownCode(u64::from(other))),
                }
            }
        }

        impl From<$name> for $wire {
            fn from(v: $name) -> $wire {
                v.code()
            }
        }

        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

wire_code! {
    /// Why vsj-inverter accepted or rejected a setpoint ([`SetpointStatus::reason`](crate::SetpointStatus::reason)).
    pub enum SetpointReason: u32 {
        /// Accepted.
        Ok = 0 => "ok",
        /// The joint angle is outside the joint limits.
        OutOfRange = 1 => "out-of-range",
        /// The stiffness is below the feasible minimum (a string would go slack).
        BelowFloor = 2 => "below-floor",
        /// The stiffness is above the feasible maximum (motor angle or torque limits).
        AboveCeiling = 3 => "above-ceiling",
        /// Not a number, infinite, or otherwise malformed.
        Invalid = 4 => "invalid",
    }
}

wire_code! {
    /// Where a controller swap is ([`SwapStatus::stage`](crate::SwapStatus::stage)).
    pub enum SwapStage: u32 {
        /// The new process is starting (in standby).
        Starting = 0 => "starting",
        /// vsj-io made the new controller active; the old one is being stopped.
        Switched = 1 => "switched",
        /// Done: the old process is stopped.
        Done = 2 => "done",
        /// Nothing changed: the old controller is still active (see the message).
        Failed = 3 => "failed",
    }
}

wire_code! {
    /// What a process says of itself ([`Health::state`](crate::Health::state)).
    pub enum HealthState: u8 {
        /// Initialising.
        Starting = 0 => "starting",
        /// Doing its job (non-controllers).
        Running = 1 => "running",
        /// A controller computing commands that vsj-io does not apply yet.
        Standby = 2 => "standby",
        /// The controller whose commands vsj-io applies.
        Active = 3 => "active",
        /// Shutting down.
        Stopping = 4 => "stopping",
        /// Stopped working because of an error.
        Fault = 5 => "fault",
        /// Alive, waiting for something outside vsj before it can do its job (vsj-io: the
        /// rig's port is not there yet). The launcher keeps waiting, up to the process's
        /// `ready_timeout_ms`, and says so.
        Waiting = 6 => "waiting",
    }
}

wire_code! {
    /// vsj-io's safety state ([`IoStatus::safety`](crate::IoStatus::safety)): why the
    /// motors are (not) driven by the controller. See docs/protocol.md, "What vsj-io does".
    pub enum SafetyState: u8 {
        /// The controller drives the motors (or vsj-io's hold law when it is late).
        Normal = 0 => "normal",
        /// The rig is disarmed (power-up, watchdog): vsj-io answers with disables to re-arm it.
        Disarmed = 1 => "disarmed",
        /// Re-enabling after an outage: hold law, controllers re-initialising.
        Reenabling = 2 => "re-enabling",
        /// The rig flags its sensors faulty: torques frozen at their recent mean.
        SensorFault = 3 => "sensor-fault",
        /// The sensor fault lasted too long: motors off until it clears.
        SensorFaultOff = 4 => "sensor-fault-off",
        /// E-stop pressed, or released and not yet re-armed by the operator (`vsj arm`).
        Estop = 5 => "e-stop",
        /// The rig's watchdog tripped and the rig file asks for the operator (`vsj arm`).
        WatchdogAwaitingArm = 6 => "watchdog-awaiting-arm",
        /// The joint is at an end stop: hold law, then (after 200 ms) the controller, torque-limited.
        EndStop = 7 => "end-stop",
        /// The measured frame rate differs from `io.frame_rate_hz`: motors not enabled.
        RateMismatch = 8 => "rate-mismatch",
        /// A new link (connect, rig restart): checking the frames are live before enabling.
        CheckingLink = 9 => "checking-link",
        /// vsj-io is stopping: disables sent.
        Stopping = 10 => "stopping",
        /// No frames from the rig.
        NoLink = 11 => "no-link",
    }
}

wire_code! {
    /// Where the launcher has a process ([`ProcessEntry::state`](crate::ProcessEntry::state)).
    pub enum ProcessState: u8 {
        /// Started, not ready yet.
        Starting = 0 => "starting",
        /// Ready and running.
        Running = 1 => "running",
        /// Exited; waiting out the back-off before it is started again.
        Restarting = 2 => "restarting",
        /// Asked to stop (SIGTERM sent), not gone yet.
        Stopping = 3 => "stopping",
        /// Not running, and not going to be restarted (shutdown, or a clean exit its
        /// restart policy does not restart).
        Stopped = 4 => "stopped",
        /// Given up on (too many restarts within the window, or it failed and its policy
        /// does not restart it); the rest of the stack runs on without it.
        Failed = 5 => "failed",
        /// Not started yet (waiting for the processes it starts after).
        Pending = 6 => "pending",
    }
}

wire_code! {
    /// What a process is for ([`ProcessEntry::role`](crate::ProcessEntry::role)); the
    /// names are the launch file's `role` values.
    pub enum ProcessRole: u8 {
        /// Anything else.
        Other = 0 => "other",
        /// The rig simulator.
        Sim = 1 => "sim",
        /// The serial I/O bridge (vsj-io).
        Io = 2 => "io",
        /// A controller (sends torque commands).
        Controller = 3 => "controller",
        /// An estimator.
        Estimator = 4 => "estimator",
        /// A tool or an auxiliary process (inverter, logger, dashboard).
        Tool = 5 => "tool",
    }
}

wire_code! {
    /// How a process's last run ended ([`ProcessEntry::last_exit_kind`](crate::ProcessEntry::last_exit_kind)).
    pub enum ExitKind: u8 {
        /// It has not exited yet.
        None = 0 => "none",
        /// It exited with the code in `last_exit`.
        Code = 1 => "code",
        /// It was killed by the signal in `last_exit`.
        Signal = 2 => "signal",
    }
}

wire_code! {
    /// The state of vsj-io's serial port ([`IoStatus::port_state`](crate::IoStatus::port_state)).
    pub enum PortState: u8 {
        /// Not opened yet, or closed on shutdown.
        Closed = 0 => "closed",
        /// Frames arriving.
        Connected = 1 => "connected",
        /// No valid frame for longer than the link timeout.
        Lost = 2 => "lost",
        /// Reopening the port.
        Reconnecting = 3 => "reconnecting",
    }
}

impl SwapStage {
    /// Whether the swap is over (done or failed).
    #[must_use]
    pub fn is_final(self) -> bool {
        matches!(self, SwapStage::Done | SwapStage::Failed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_values_are_kept() {
        for &r in SetpointReason::ALL {
            assert_eq!(SetpointReason::try_from(r.code()), Ok(r));
        }
        assert_eq!(SetpointReason::try_from(9), Err(UnknownCode(9)));
        assert_eq!(SetpointReason::name_of(2), "below-floor");
        assert_eq!(SetpointReason::name_of(77), "unknown");
        assert_eq!(SwapStage::Done.to_string(), "done");
        assert!(SwapStage::Failed.is_final() && !SwapStage::Switched.is_final());
    }
}
