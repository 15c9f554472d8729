//! Bit-flag words carried in the frame bodies: [`StatusFlags`] (rig -> host) and
//! [`EnableFlags`] (host -> rig).
//!
//! Both are `u32` newtypes so they go over the wire as one little-endian `u32`.
//! Bits that this protocol version does not define are *reserved*: a sender sets
//! them to 0, a receiver ignores them, and the newtypes keep them (so a host can
//! log exactly what the firmware sent).

use core::fmt;
use core::ops::{BitAnd, BitAndAssign, BitOr, BitOrAssign, Sub, SubAssign};

macro_rules! flag_word {
    (
        $(#[$meta:meta])*
        $name:ident {
            $( $(#[$fmeta:meta])* $flag:ident = $bit:literal; )+
        }
    ) => {
        $(#[$meta])*
        #[derive(
            Clone, Copy, PartialEq, Eq, Hash, Default,
            bincode::Encode, bincode::Decode, serde::Serialize, serde::Deserialize,
        )]
        #[serde(transparent)]
        pub struct $name(pub u32);

        impl $name {
            $(
                $(#[$fmeta])*
                #[doc = concat!("\n\nBit ", stringify!($bit), " (mask `1 << ", stringify!($bit), "`).")]
                pub const $flag: Self = Self(1 << $bit);
            )+

            /// No flag set.
            pub const EMPTY: Self = Self(0);

            /// Every flag this protocol version defines; all other bits are reserved.
            pub const ALL: Self = Self(0 $( | (1 << $bit) )+);

            /// Names and values of the defined flags, lowest bit first.
            pub const NAMED: &'static [(&'static str, Self)] = &[ $( (stringify!($flag), Self::$flag) ),+ ];

            /// The raw word as it goes on the wire.
            #[must_use]
            pub const fn bits(self) -> u32 {
                self.0
            }

            /// Wraps a raw word, keeping reserved bits.
            #[must_use]
            pub const fn from_bits(bits: u32) -> Self {
                Self(bits)
            }

            /// True if every bit of `other` is set in `self`.
            #[must_use]
            pub const fn contains(self, other: Self) -> bool {
                self.0 & other.0 == other.0
            }

            /// True if any bit of `other` is set in `self`.
            #[must_use]
            pub const fn intersects(self, other: Self) -> bool {
                self.0 & other.0 != 0
            }

            /// True if no bit at all (defined or reserved) is set.
            #[must_use]
            pub const fn is_empty(self) -> bool {
                self.0 == 0
            }

            /// The bits of `self` or `other`.
            #[must_use]
            pub const fn union(self, other: Self) -> Self {
                Self(self.0 | other.0)
            }

            /// The bits of `self` that are not in `other`.
            #[must_use]
            pub const fn difference(self, other: Self) -> Self {
                Self(self.0 & !other.0)
            }

            /// The set bits that this protocol version does not define.
            #[must_use]
            pub const fn reserved_bits(self) -> u32 {
                self.0 & !Self::ALL.0
            }

            /// Sets the bits of `other`.
            pub fn insert(&mut self, other: Self) {
                self.0 |= other.0;
            }

            /// Clears the bits of `other`.
            pub fn remove(&mut self, other: Self) {
                self.0 &= !other.0;
            }

            /// Sets (`on`) or clears the bits of `other`.
            pub fn set(&mut self, other: Self, on: bool) {
                if on {
                    self.insert(other);
                } else {
                    self.remove(other);
                }
            }

            /// The names of the defined flags that are set, lowest bit first.
            pub fn names(self) -> impl Iterator<Item = &'static str> {
                Self::NAMED
                    .iter()
                    .filter(move |(_, f)| self.contains(*f))
                    .map(|(n, _)| *n)
            }
        }

        impl BitOr for $name {
            type Output = Self;
            fn bitor(self, rhs: Self) -> Self {
                self.union(rhs)
            }
        }

        impl BitOrAssign for $name {
            fn bitor_assign(&mut self, rhs: Self) {
                self.insert(rhs);
            }
        }

        impl BitAnd for $name {
            type Output = Self;
            fn bitand(self, rhs: Self) -> Self {
                Self(self.0 & rhs.0)
            }
        }

        impl BitAndAssign for $name {
            fn bitand_assign(&mut self, rhs: Self) {
                self.0 &= rhs.0;
            }
        }

        impl Sub for $name {
            type Output = Self;
            fn sub(self, rhs: Self) -> Self {
                self.difference(rhs)
            }
        }

        impl SubAssign for $name {
            fn sub_assign(&mut self, rhs: Self) {
                self.remove(rhs);
            }
        }

        /// Prints the set flag names, e.g. `StatusFlags(MOTOR_A_ENABLED | END_STOP)`,
        /// reserved bits as hex, `StatusFlags(EMPTY)` for 0.
        impl fmt::Debug for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(concat!(stringify!($name), "("))?;
                let mut first = true;
                for name in self.names() {
                    if !first {
                        f.write_str(" | ")?;
                    }
                    f.write_str(name)?;
                    first = false;
                }
                let reserved = self.reserved_bits();
                if reserved != 0 {
                    if !first {
                        f.write_str(" | ")?;
                    }
                    write!(f, "{reserved:#x}")?;
                    first = false;
                }
                if first {
                    f.write_str("EMPTY")?;
                }
                f.write_str(")")
            }
        }
    };
}

flag_word! {
    /// The rig's status word in every [`SensorFrame`](crate::SensorFrame), as the firmware
    /// saw it when it sampled the sensors for that frame.
    ///
    /// Bits 11..=31 are reserved (sent as 0, ignored on receipt).
    StatusFlags {
        /// Motor A's driver is enabled (it applies the commanded torque).
        MOTOR_A_ENABLED = 0;
        /// Motor B's driver is enabled.
        MOTOR_B_ENABLED = 1;
        /// The command watchdog tripped (no valid command frame for 50 ms while armed)
        /// and disarmed the rig. Cleared when the host re-arms it (see `docs/protocol.md`,
        /// "Re-enable rule"); [`DISARMED`](Self::DISARMED) is set with it.
        WATCHDOG_TRIPPED = 2;
        /// Motor A's commanded torque was outside the firmware's limit and was clamped.
        TORQUE_CLAMPED_A = 3;
        /// Motor B's commanded torque was outside the firmware's limit and was clamped.
        TORQUE_CLAMPED_B = 4;
        /// The joint is at a mechanical end stop or limit switch.
        END_STOP = 5;
        /// A valid command frame received since the previous sensor frame was refused
        /// (an enable request while [`DISARMED`](Self::DISARMED)); its seq is not in
        /// `last_command_seq`.
        COMMAND_REJECTED = 6;
        /// At least one sensor reading in this frame is invalid or stale (e.g. ADC timeout,
        /// encoder error); the raw values must not be trusted.
        SENSOR_FAULT = 7;
        /// The firmware's own decoder rejected at least one received frame (COBS, CRC,
        /// version, type or length) since the previous sensor frame.
        RX_ERROR = 8;
        /// The hardware emergency stop is active; the motors are off regardless of commands.
        ESTOP = 9;
        /// The rig is disarmed: motors off, enable requests refused until the host re-arms
        /// it with a disable command that answers a sensor frame carrying this flag. Set
        /// at power-up, on a watchdog trip and on an emergency stop (see
        /// `docs/protocol.md`, "Re-enable rule").
        DISARMED = 10;
    }
}

flag_word! {
    /// The motor enable word in every [`CommandFrame`](crate::CommandFrame).
    ///
    /// A command with both bits clear asks the firmware to disable both motors (and, if the
    /// rig is disarmed, may re-arm it: see `docs/protocol.md`, "Re-enable rule").
    /// Bits 2..=31 are reserved (sent as 0, ignored on receipt).
    EnableFlags {
        /// Enable motor A and apply `torque_a_raw`.
        ENABLE_A = 0;
        /// Enable motor B and apply `torque_b_raw`.
        ENABLE_B = 1;
    }
}

impl EnableFlags {
    /// Both motors enabled.
    pub const BOTH: Self = Self(Self::ENABLE_A.0 | Self::ENABLE_B.0);

    /// True if this word asks the firmware to disable both motors (no defined enable bit).
    #[must_use]
    pub const fn is_disable(self) -> bool {
        !self.intersects(Self::ALL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bit_values_are_the_documented_ones() {
        assert_eq!(StatusFlags::MOTOR_A_ENABLED.bits(), 0x001);
        assert_eq!(StatusFlags::MOTOR_B_ENABLED.bits(), 0x002);
        assert_eq!(StatusFlags::WATCHDOG_TRIPPED.bits(), 0x004);
        assert_eq!(StatusFlags::TORQUE_CLAMPED_A.bits(), 0x008);
        assert_eq!(StatusFlags::TORQUE_CLAMPED_B.bits(), 0x010);
        assert_eq!(StatusFlags::END_STOP.bits(), 0x020);
        assert_eq!(StatusFlags::COMMAND_REJECTED.bits(), 0x040);
        assert_eq!(StatusFlags::SENSOR_FAULT.bits(), 0x080);
        assert_eq!(StatusFlags::RX_ERROR.bits(), 0x100);
        assert_eq!(StatusFlags::ESTOP.bits(), 0x200);
        assert_eq!(StatusFlags::DISARMED.bits(), 0x400);
        assert_eq!(StatusFlags::ALL.bits(), 0x7ff);
        assert_eq!(EnableFlags::ENABLE_A.bits(), 1);
        assert_eq!(EnableFlags::ENABLE_B.bits(), 2);
        assert_eq!(EnableFlags::BOTH.bits(), 3);
        assert_eq!(EnableFlags::ALL, EnableFlags::BOTH);
    }

    #[test]
    fn set_operations() {
        let mut s = StatusFlags::MOTOR_A_ENABLED | StatusFlags::END_STOP;
        assert!(s.contains(StatusFlags::END_STOP));
        assert!(!s.contains(StatusFlags::END_STOP | StatusFlags::ESTOP));
        assert!(s.intersects(StatusFlags::END_STOP | StatusFlags::ESTOP));
        s.remove(StatusFlags::END_STOP);
        assert_eq!(s, StatusFlags::MOTOR_A_ENABLED);
        s.set(StatusFlags::ESTOP, true);
        assert_eq!(s.bits(), 0x201);
        s -= StatusFlags::MOTOR_A_ENABLED;
        assert_eq!(s, StatusFlags::ESTOP);
        assert!(StatusFlags::EMPTY.is_empty());
        assert!(EnableFlags::EMPTY.is_disable());
        assert!(EnableFlags::from_bits(0x8000_0000).is_disable());
        assert!(!EnableFlags::ENABLE_B.is_disable());
    }

    #[test]
    fn debug_names_flags_and_reserved_bits() {
        let s = StatusFlags::from_bits(0x8000_0021);
        assert_eq!(format!("{s:?}"), "StatusFlags(MOTOR_A_ENABLED | END_STOP | 0x80000000)");
        assert_eq!(format!("{:?}", StatusFlags::EMPTY), "StatusFlags(EMPTY)");
        assert_eq!(format!("{:?}", EnableFlags::BOTH), "EnableFlags(ENABLE_A | ENABLE_B)");
        assert_eq!(s.reserved_bits(), 0x8000_0000);
    }
}
