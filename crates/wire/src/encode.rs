//! Encoding a typed frame into a caller's buffer.

use crate::frame::{CommandFrame, Frame, FrameType, Header, PROTOCOL_VERSION, SensorFrame};
use crate::{CONFIG, CRC16, DELIMITER, MAX_PAYLOAD_LEN, cobs};

/// Why a frame could not be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The output buffer is shorter than the frame.
    #[error("output buffer holds {available} bytes, the frame needs {needed}")]
    BufferTooSmall {
        /// Bytes the frame needs, delimiter included.
        needed: usize,
        /// Length of the buffer given.
        available: usize,
    },
    /// The header's version or type byte does not match the body being encoded.
    #[error(
        "header says version {version} type {frame_type}, \
         but this encoder writes version {PROTOCOL_VERSION} type {expected_type}"
    )]
    HeaderMismatch {
        /// `header.version`.
        version: u8,
        /// `header.frame_type`.
        frame_type: u8,
        /// The type byte of the body given.
        expected_type: u8,
    },
    /// bincode refused the header or body (cannot happen for the fixed-size types of
    /// this crate; kept so that encoding never panics).
    #[error("bincode could not serialise the frame")]
    Serialize,
}

/// Encodes a sensor frame into `out` as `COBS(header ‖ body ‖ crc16_le) ‖ 0x00`.
/// Returns the number of bytes written, always [`SENSOR_FRAME_LEN`](crate::SENSOR_FRAME_LEN).
///
/// `header` must be a version-1 sensor header (use [`Header::sensor`]).
pub fn encode_sensor(header: &Header, body: &SensorFrame, out: &mut [u8]) -> Result<usize, EncodeError> {
    encode_typed(header, FrameType::Sensor, body, out)
}

/// Encodes a command frame into `out` as `COBS(header ‖ body ‖ crc16_le) ‖ 0x00`.
/// Returns the number of bytes written, always [`COMMAND_FRAME_LEN`](crate::COMMAND_FRAME_LEN).
///
/// `header` must be a version-1 command header (use [`Header::command`]).
pub fn encode_command(header: &Header, body: &CommandFrame, out: &mut [u8]) -> Result<usize, EncodeError> {
    encode_typed(header, FrameType::Command, body, out)
}

/// Encodes any [`Frame`]; see [`encode_sensor`] and [`encode_command`].
pub fn encode_frame(frame: &Frame, out: &mut [u8]) -> Result<usize, EncodeError> {
    match frame {
        Frame::Sensor { header, body } => encode_sensor(header, body, out),
        Frame::Command { header, body } => encode_command(header, body, out),
    }
}

fn encode_typed<B: bincode::Encode>(
    header: &Header,
    frame_type: FrameType,
    body: &B,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    if header.version != PROTOCOL_VERSION || header.frame_type != frame_type.as_u8() {
        return Err(EncodeError::HeaderMismatch {
            version: header.version,
            frame_type: header.frame_type,
            expected_type: frame_type.as_u8(),
        });
    }
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let head_len = bincode::encode_into_slice(header, &mut payload, CONFIG).map_err(|_| EncodeError::Serialize)?;
    let rest = payload.get_mut(head_len..).ok_or(EncodeError::Serialize)?;
    let body_len = bincode::encode_into_slice(body, rest, CONFIG).map_err(|_| EncodeError::Serialize)?;
    let data = payload.get(..head_len + body_len).ok_or(EncodeError::Serialize)?;
    seal(data, out)
}

/// Appends the CRC to `data` (header ‖ body), COBS-encodes and delimits it into `out`.
pub(crate) fn seal(data: &[u8], out: &mut [u8]) -> Result<usize, EncodeError> {
    let crc = CRC16.checksum(data).to_le_bytes();
    let needed = cobs::max_encoded_len(data.len() + crc.len()) + 1;
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    let n = cobs::encode(data.iter().copied().chain(crc), out).ok_or(EncodeError::BufferTooSmall {
        needed,
        available: out.len(),
    })?;
    let delim = out
        .get_mut(n)
        .ok_or(EncodeError::BufferTooSmall { needed, available: n })?;
    *delim = DELIMITER;
    Ok(n + 1)
}
