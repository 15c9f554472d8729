//! The typed contents of a frame: header and bodies.
//!
//! Every struct here is encoded by bincode 2 with the crate's fixed-int little-endian
//! configuration: fields in
//! declaration order, each integer fixed-size little-endian, no padding, no length
//! prefixes. `docs/protocol.md` gives the resulting byte offsets.

use crate::flags::{EnableFlags, StatusFlags};

/// The protocol version this crate speaks (header byte 0).
pub const PROTOCOL_VERSION: u8 = 1;

/// The frame types of protocol version 1 (header byte 1). Values 0 and 3..=255 are
/// reserved and counted as `unknown_type` by the decoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum FrameType {
    /// [`SensorFrame`], rig -> host, once per control cycle.
    Sensor = 1,
    /// [`CommandFrame`], host -> rig, one per sensor frame.
    Command = 2,
}

impl FrameType {
    /// The type byte on the wire.
    #[must_use]
    pub const fn as_u8(self) -> u8 {
        self as u8
    }

    /// The frame type for a type byte, or `None` for a reserved value.
    #[must_use]
    pub const fn from_u8(byte: u8) -> Option<Self> {
        match byte {
            1 => Some(Self::Sensor),
            2 => Some(Self::Command),
            _ => None,
        }
    }

    /// The exact body length of this frame type, in bytes.
    #[must_use]
    pub const fn body_len(self) -> usize {
        match self {
            Self::Sensor => crate::SENSOR_BODY_LEN,
            Self::Command => crate::COMMAND_BODY_LEN,
        }
    }

    /// The exact length of a whole frame of this type on the wire, delimiter included.
    #[must_use]
    pub const fn frame_len(self) -> usize {
        crate::cobs::max_encoded_len(crate::HEADER_LEN + self.body_len() + crate::CRC_LEN) + 1
    }
}

/// The frame header, [`HEADER_LEN`](crate::HEADER_LEN) = 14 bytes, first in every frame.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, bincode::Encode, bincode::Decode, serde::Serialize, serde::Deserialize,
)]
pub struct Header {
    /// Protocol version, [`PROTOCOL_VERSION`] (offset 0, u8).
    pub version: u8,
    /// Frame type, a [`FrameType`] value (offset 1, u8).
    pub frame_type: u8,
    /// Sequence number (offset 2, u32): each sender counts its own frames, +1 per frame
    /// sent, wrapping from `u32::MAX` to 0.
    pub seq: u32,
    /// Time in microseconds on the rig's clock (offset 6, u64). Sensor frames: when the
    /// sensors were sampled. Command frames: the host echoes the `time_us` of the sensor
    /// frame it answers (the firmware may use it to measure the round trip, or ignore it).
    pub time_us: u64,
}

impl Header {
    /// A version-1 header of the given type.
    #[must_use]
    pub const fn new(frame_type: FrameType, seq: u32, time_us: u64) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            frame_type: frame_type.as_u8(),
            seq,
            time_us,
        }
    }

    /// A version-1 sensor frame header.
    #[must_use]
    pub const fn sensor(seq: u32, time_us: u64) -> Self {
        Self::new(FrameType::Sensor, seq, time_us)
    }

    /// A version-1 command frame header.
    #[must_use]
    pub const fn command(seq: u32, time_us: u64) -> Self {
        Self::new(FrameType::Command, seq, time_us)
    }
}

/// Rig -> host, frame type 1: one sample of every sensor, raw integer units as the
/// hardware gives them. [`SENSOR_BODY_LEN`](crate::SENSOR_BODY_LEN) = 28 bytes.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    bincode::Encode,
    bincode::Decode,
    serde::Serialize,
    serde::Deserialize,
)]
pub struct SensorFrame {
    /// Motor A encoder, counts (body offset 0, i32).
    pub encoder_a: i32,
    /// Motor B encoder, counts (body offset 4, i32).
    pub encoder_b: i32,
    /// String A force sensor, ADC counts (body offset 8, i32).
    pub force_a_raw: i32,
    /// String B force sensor, ADC counts (body offset 12, i32).
    pub force_b_raw: i32,
    /// Absolute joint angle sensor, counts (body offset 16, i32).
    pub joint_raw: i32,
    /// Status flags (body offset 20, u32).
    pub status: StatusFlags,
    /// Header `seq` of the last command frame the firmware applied (body offset 24, u32).
    pub last_command_seq: u32,
}

/// Host -> rig, frame type 2: the answer to one sensor frame.
/// [`COMMAND_BODY_LEN`](crate::COMMAND_BODY_LEN) = 16 bytes.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    Default,
    bincode::Encode,
    bincode::Decode,
    serde::Serialize,
    serde::Deserialize,
)]
pub struct CommandFrame {
    /// Header `seq` of the sensor frame this command answers (body offset 0, u32).
    pub answers_seq: u32,
    /// Motor A torque, raw DAC units (body offset 4, i32).
    pub torque_a_raw: i32,
    /// Motor B torque, raw DAC units (body offset 8, i32).
    pub torque_b_raw: i32,
    /// Motor enable flags (body offset 12, u32). Both clear: disable both motors.
    pub enable: EnableFlags,
}

impl CommandFrame {
    /// A command that disables both motors (zero torque, no enable flag), answering
    /// sensor frame `answers_seq`. Also the re-arm command when the rig reports
    /// [`StatusFlags::DISARMED`].
    #[must_use]
    pub const fn disable(answers_seq: u32) -> Self {
        Self {
            answers_seq,
            torque_a_raw: 0,
            torque_b_raw: 0,
            enable: EnableFlags::EMPTY,
        }
    }
}

/// One decoded frame: header plus typed body.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Frame {
    /// A sensor frame (type 1).
    Sensor {
        /// The frame header.
        header: Header,
        /// The body.
        body: SensorFrame,
    },
    /// A command frame (type 2).
    Command {
        /// The frame header.
        header: Header,
        /// The body.
        body: CommandFrame,
    },
}

impl Frame {
    /// The header.
    #[must_use]
    pub const fn header(&self) -> &Header {
        match self {
            Self::Sensor { header, .. } | Self::Command { header, .. } => header,
        }
    }

    /// The frame type.
    #[must_use]
    pub const fn frame_type(&self) -> FrameType {
        match self {
            Self::Sensor { .. } => FrameType::Sensor,
            Self::Command { .. } => FrameType::Command,
        }
    }

    /// The sensor frame, if this is one.
    #[must_use]
    pub const fn as_sensor(&self) -> Option<(&Header, &SensorFrame)> {
        match self {
            Self::Sensor { header, body } => Some((header, body)),
            Self::Command { .. } => None,
        }
    }

    /// The command frame, if this is one.
    #[must_use]
    pub const fn as_command(&self) -> Option<(&Header, &CommandFrame)> {
        match self {
            Self::Command { header, body } => Some((header, body)),
            Self::Sensor { .. } => None,
        }
    }
}

/// Serial-number comparison of two wrapping `u32` sequence numbers (RFC 1982 style):
/// true if `seq` is `reference` or up to 2^31 - 1 steps after it.
///
/// The firmware's re-arm rule uses it (the disable command must answer a sensor frame sent
/// at or after the one that first reported `DISARMED`); a host can use it to recognise
/// stale `last_command_seq` values.
#[must_use]
pub const fn seq_at_or_after(seq: u32, reference: u32) -> bool {
    seq.wrapping_sub(reference) < 0x8000_0000
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_type_bytes() {
        assert_eq!(FrameType::Sensor.as_u8(), 1);
        assert_eq!(FrameType::Command.as_u8(), 2);
        assert_eq!(FrameType::from_u8(1), Some(FrameType::Sensor));
        assert_eq!(FrameType::from_u8(2), Some(FrameType::Command));
        assert_eq!(FrameType::from_u8(0), None);
        assert_eq!(FrameType::from_u8(3), None);
        assert_eq!(FrameType::Sensor.frame_len(), 46);
        assert_eq!(FrameType::Command.frame_len(), 34);
    }

    #[test]
    fn seq_comparison_wraps() {
        assert!(seq_at_or_after(5, 5));
        assert!(seq_at_or_after(6, 5));
        assert!(!seq_at_or_after(4, 5));
        assert!(seq_at_or_after(2, u32::MAX - 1));
        assert!(!seq_at_or_after(u32::MAX - 1, 2));
        assert!(seq_at_or_after(0x7fff_ffff, 0));
        assert!(!seq_at_or_after(0x8000_0000, 0));
    }
}
