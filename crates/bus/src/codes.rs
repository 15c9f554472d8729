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
