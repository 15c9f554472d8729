//! The rig's serial frame format: COBS framing, header, bincode body, CRC.
//!
//! Pure: no I/O, no allocation, never panics on input. Every frame on the line is
//!
//! ```text
//! COBS( header ‖ body ‖ crc16 ) ‖ 0x00
//! ```
//!
//! - `header` ([`Header`], 14 bytes): protocol version (u8 = 1), frame type (u8),
//!   sequence number (u32), rig time in microseconds (u64);
//! - `body`: a [`SensorFrame`] (type 1, rig -> host, 28 bytes) or a [`CommandFrame`]
//!   (type 2, host -> rig, 16 bytes);
//! - `crc16`: CRC-16/IBM-SDLC (also called X-25) over header ‖ body, appended
//!   **little-endian** (low byte first);
//! - header and body are encoded by bincode 2 with
//!   `bincode::config::standard().with_fixed_int_encoding().with_little_endian()`:
//!   fields in declaration order, each integer fixed-size little-endian, no padding.
//!
//! So a sensor frame is always exactly [`SENSOR_FRAME_LEN`] = 46 bytes on the wire and a
//! command frame [`COMMAND_FRAME_LEN`] = 34 bytes. `docs/protocol.md` describes every
//! byte, the timing, the watchdog and the re-enable rule for firmware authors.
//!
//! Encode into a caller's buffer with [`encode_sensor`] / [`encode_command`] /
//! [`encode_frame`]; decode a byte stream with a [`Decoder`], which resynchronises at the
//! next 0x00 after any error and counts what it rejected in [`DecodeCounters`].
//!
//! ```
//! use vsj_wire::{
//!     CommandFrame, Decoder, EnableFlags, Frame, Header, MAX_FRAME_LEN, SensorFrame,
//!     StatusFlags, encode_command, encode_sensor,
//! };
//!
//! // The rig sends a sensor frame ...
//! let header = Header::sensor(1000, 1_000_000);
//! let body = SensorFrame {
//!     encoder_a: 12_345,
//!     encoder_b: -6_789,
//!     force_a_raw: 2_048,
//!     force_b_raw: 1_990,
//!     joint_raw: 8_192,
//!     status: StatusFlags::MOTOR_A_ENABLED | StatusFlags::MOTOR_B_ENABLED,
//!     last_command_seq: 998,
//! };
//! let mut line = [0u8; 2 * MAX_FRAME_LEN];
//! let n = encode_sensor(&header, &body, &mut line)?;
//!
//! // ... and the host decodes it from the byte stream, in chunks of any size.
//! let mut decoder = Decoder::new();
//! let mut got = Vec::new();
//! decoder.push(&line[..10], |frame| got.push(frame));
//! decoder.push(&line[10..n], |frame| got.push(frame));
//! assert_eq!(got, [Frame::Sensor { header, body }]);
//! assert_eq!(decoder.counters().frames_ok, 1);
//!
//! // The host answers with a command frame carrying the same seq.
//! let command = CommandFrame {
//!     answers_seq: header.seq,
//!     torque_a_raw: -150,
//!     torque_b_raw: 420,
//!     enable: EnableFlags::ENABLE_A | EnableFlags::ENABLE_B,
//! };
//! let m = encode_command(&Header::command(999, header.time_us), &command, &mut line)?;
//! let frame = vsj_wire::decode_frame(&line[..m])?;
//! assert_eq!(frame.as_command().map(|(_, c)| c.answers_seq), Some(1000));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![cfg_attr(
    not(test),
    deny(
        clippy::indexing_slicing,
        clippy::panic,
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::unreachable,
        clippy::todo,
        clippy::unimplemented
    )
)]

mod cobs;
mod decode;
mod encode;
pub mod examples;
mod flags;
mod frame;

pub use decode::{DecodeCounters, DecodeError, Decoder, decode_frame};
pub use encode::{EncodeError, encode_command, encode_frame, encode_sensor};
pub use flags::{EnableFlags, StatusFlags};
pub use frame::{CommandFrame, Frame, FrameType, Header, PROTOCOL_VERSION, SensorFrame, seq_at_or_after};

/// The frame delimiter. It never occurs inside a COBS-encoded frame.
pub const DELIMITER: u8 = 0x00;
/// Length of the encoded [`Header`].
pub const HEADER_LEN: usize = 14;
/// Length of the encoded [`SensorFrame`] body.
pub const SENSOR_BODY_LEN: usize = 28;
/// Length of the encoded [`CommandFrame`] body.
pub const COMMAND_BODY_LEN: usize = 16;
/// Length of the CRC-16 trailer.
pub const CRC_LEN: usize = 2;
/// The shortest decoded frame that is not `truncated`: header + CRC.
pub const MIN_PAYLOAD_LEN: usize = HEADER_LEN + CRC_LEN;
/// The longest decoded frame (header + largest body + CRC); anything longer is garbage.
pub const MAX_PAYLOAD_LEN: usize = HEADER_LEN + max(SENSOR_BODY_LEN, COMMAND_BODY_LEN) + CRC_LEN;
/// A whole sensor frame on the wire, delimiter included (46).
pub const SENSOR_FRAME_LEN: usize = FrameType::Sensor.frame_len();
/// A whole command frame on the wire, delimiter included (34).
pub const COMMAND_FRAME_LEN: usize = FrameType::Command.frame_len();
/// The longest frame on the wire, delimiter included: a buffer this long fits any frame.
pub const MAX_FRAME_LEN: usize = cobs::max_encoded_len(MAX_PAYLOAD_LEN) + 1;

const fn max(a: usize, b: usize) -> usize {
    if a > b { a } else { b }
}

/// bincode configuration of header and bodies: fixed-size little-endian integers.
const CONFIG: bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Fixint,
    bincode::config::NoLimit,
> = bincode::config::standard()
    .with_fixed_int_encoding()
    .with_little_endian();

/// CRC-16/IBM-SDLC (X-25): poly 0x1021 reflected, init 0xFFFF, xorout 0xFFFF, check 0x906E.
const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_SDLC);

#[cfg(test)]
mod tests;
