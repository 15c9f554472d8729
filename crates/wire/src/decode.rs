//! Decoding: the streaming [`Decoder`] and the one-shot [`decode_frame`].

use crate::cobs::{CobsDecoder, CobsError};
use crate::frame::{Frame, FrameType, Header, PROTOCOL_VERSION};
use crate::{CONFIG, CRC16, DELIMITER, HEADER_LEN, MAX_FRAME_LEN, MAX_PAYLOAD_LEN, MIN_PAYLOAD_LEN};

/// Why a run of bytes (the bytes between two 0x00 delimiters) was rejected.
///
/// Each variant maps to exactly one [`DecodeCounters`] field, named in its doc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum DecodeError {
    /// The run is not valid COBS: it ended inside a block (counted in `garbage`).
    #[error("run is not valid COBS (it ends inside a block)")]
    CobsInvalid,
    /// The run decodes to more than `MAX_PAYLOAD_LEN` bytes; the decoder skips to the
    /// next delimiter (counted in `garbage`).
    #[error("run is longer than a frame ({MAX_FRAME_LEN} bytes with delimiter)")]
    Oversize,
    /// Valid COBS, but shorter than header + CRC (counted in `truncated`).
    #[error("frame of {len} bytes is shorter than header + CRC ({MIN_PAYLOAD_LEN} bytes)")]
    Truncated {
        /// Decoded length.
        len: usize,
    },
    /// The CRC does not match header + body (counted in `crc_errors`).
    #[error("CRC mismatch: frame carries {received:#06x}, header + body give {computed:#06x}")]
    Crc {
        /// The CRC in the frame.
        received: u16,
        /// The CRC computed over the frame's header and body.
        computed: u16,
    },
    /// Intact frame (CRC good) of another protocol version (counted in `unknown_version`).
    #[error("protocol version {0} is not supported (this decoder speaks {PROTOCOL_VERSION})")]
    UnknownVersion(u8),
    /// Intact version-1 frame of a reserved frame type (counted in `unknown_type`).
    #[error("frame type {0} is not defined in protocol version {PROTOCOL_VERSION}")]
    UnknownType(u8),
    /// Intact frame of a known type whose body has the wrong length (counted in
    /// `body_errors`).
    #[error("body of frame type {frame_type} is {len} bytes, expected {expected}")]
    BadBody {
        /// The frame type byte.
        frame_type: u8,
        /// The body length received.
        len: usize,
        /// The body length of that type.
        expected: usize,
    },
}

impl From<CobsError> for DecodeError {
    fn from(e: CobsError) -> Self {
        match e {
            CobsError::Oversize => Self::Oversize,
            CobsError::Invalid => Self::CobsInvalid,
        }
    }
}

/// What a [`Decoder`] has seen since it was created (or since
/// [`reset_counters`](Decoder::reset_counters)).
///
/// The input is split into *runs*: the bytes between two 0x00 delimiters. Empty runs
/// (several 0x00 in a row, e.g. a sender's idle filler or leading delimiter) are ignored
/// and not counted. Every non-empty run that ends in a delimiter is counted in exactly one
/// of `frames_ok`, `garbage`, `truncated`, `crc_errors`, `unknown_version`,
/// `unknown_type`, `body_errors`; an oversize run is counted when it grows too long, even
/// before its delimiter arrives. The checks are made in that order: COBS and length
/// first, then CRC, then version, type and body, so the last three count only frames that
/// arrived intact.
///
/// All counters saturate at `u64::MAX`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
pub struct DecodeCounters {
    /// Frames decoded and delivered.
    pub frames_ok: u64,
    /// Runs that are not COBS frames: COBS-invalid (ended inside a block), or oversize
    /// (would decode to more than `MAX_PAYLOAD_LEN` bytes; the rest of such a run is
    /// skipped up to the next delimiter, and the whole run counts once). A frame that
    /// lost bytes on the line usually lands here or in `crc_errors`.
    pub garbage: u64,
    /// Valid COBS runs that decode to fewer than `MIN_PAYLOAD_LEN` (header + CRC = 16)
    /// bytes.
    pub truncated: u64,
    /// Runs long enough for a header and CRC whose CRC-16 does not match.
    pub crc_errors: u64,
    /// Intact frames (CRC good) whose version byte is not `PROTOCOL_VERSION`.
    pub unknown_version: u64,
    /// Intact version-1 frames with a reserved frame type byte.
    pub unknown_type: u64,
    /// Intact frames of a known type whose body length is not that type's.
    pub body_errors: u64,
    /// Times the decoder regained synchronisation: incremented when a frame is decoded
    /// after one or more rejected runs (counted in any of the error counters above) since
    /// the previous good frame or since the start. A burst of errors between two good
    /// frames is one resync, however many runs it spoiled. Always
    /// `resyncs <= frames_ok` and `resyncs <= rejected()`.
    pub resyncs: u64,
}

impl DecodeCounters {
    /// Runs rejected for any reason: the sum of the six error counters.
    #[must_use]
    pub const fn rejected(&self) -> u64 {
        self.garbage
            .saturating_add(self.truncated)
            .saturating_add(self.crc_errors)
            .saturating_add(self.unknown_version)
            .saturating_add(self.unknown_type)
            .saturating_add(self.body_errors)
    }

    /// Runs classified so far: `frames_ok + rejected()`.
    #[must_use]
    pub const fn runs(&self) -> u64 {
        self.frames_ok.saturating_add(self.rejected())
    }

    fn count(&mut self, result: &Result<Frame, DecodeError>) {
        let field = match result {
            Ok(_) => &mut self.frames_ok,
            Err(DecodeError::CobsInvalid | DecodeError::Oversize) => &mut self.garbage,
            Err(DecodeError::Truncated { .. }) => &mut self.truncated,
            Err(DecodeError::Crc { .. }) => &mut self.crc_errors,
            Err(DecodeError::UnknownVersion(_)) => &mut self.unknown_version,
            Err(DecodeError::UnknownType(_)) => &mut self.unknown_type,
            Err(DecodeError::BadBody { .. }) => &mut self.body_errors,
        };
        *field = field.saturating_add(1);
    }
}

/// A streaming frame decoder with a fixed internal buffer (no allocation, no panics).
///
/// Feed it bytes as they arrive, in chunks of any size; it decodes COBS on the fly into a
/// `MAX_PAYLOAD_LEN`-byte buffer and classifies each run at its delimiter. After any
/// error it resynchronises at the next 0x00: since the delimiter never occurs inside a
/// COBS frame, the next frame after it decodes normally. See [`DecodeCounters`] for what
/// is counted.
///
/// The decoder accepts both frame types; a host ignores command frames (e.g. an echo)
/// and a firmware ignores sensor frames.
#[derive(Debug, Clone, Default)]
pub struct Decoder {
    cobs: CobsDecoder<MAX_PAYLOAD_LEN>,
    /// At least one non-zero byte since the last delimiter.
    in_run: bool,
    /// The current run was already rejected (oversize); skip to the next delimiter.
    skipping: bool,
    /// A run was rejected since the last good frame (or since the start).
    rejected_since_ok: bool,
    counters: DecodeCounters,
}

impl Decoder {
    /// A decoder with an empty buffer and zero counters.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            cobs: CobsDecoder::new(),
            in_run: false,
            skipping: false,
            rejected_since_ok: false,
            counters: DecodeCounters {
                frames_ok: 0,
                garbage: 0,
                truncated: 0,
                crc_errors: 0,
                unknown_version: 0,
                unknown_type: 0,
                body_errors: 0,
                resyncs: 0,
            },
        }
    }

    /// Takes one byte. Returns `Some` when a run was classified: `Ok(frame)` for a good
    /// frame (at its delimiter), `Err` for a rejected run (at its delimiter, or as soon as
    /// it is oversize). Returns `None` otherwise, including for empty runs.
    pub fn feed(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        if byte == DELIMITER {
            let in_run = core::mem::replace(&mut self.in_run, false);
            let skipping = core::mem::replace(&mut self.skipping, false);
            let result = if in_run && !skipping {
                Some(self.cobs.finish().map_err(DecodeError::from).and_then(decode_payload))
            } else {
                None
            };
            self.cobs.reset();
            return result.map(|r| self.account(r));
        }
        self.in_run = true;
        if self.skipping {
            return None;
        }
        match self.cobs.push(byte) {
            Ok(()) => None,
            Err(e) => {
                self.skipping = true;
                self.cobs.reset();
                Some(self.account(Err(e.into())))
            }
        }
    }

    /// Takes a chunk of bytes and calls `on_frame` for every good frame completed in it,
    /// in order. Rejected runs are only counted (use [`feed`](Self::feed) to see their
    /// errors). Returns the number of frames delivered.
    pub fn push(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Frame)) -> usize {
        let mut delivered = 0;
        for &byte in bytes {
            if let Some(Ok(frame)) = self.feed(byte) {
                on_frame(frame);
                delivered += 1;
            }
        }
        delivered
    }

    /// The counters so far.
    #[must_use]
    pub const fn counters(&self) -> DecodeCounters {
        self.counters
    }

    /// Zeroes the counters (the buffered partial run is kept).
    pub fn reset_counters(&mut self) {
        self.counters = DecodeCounters::default();
        self.rejected_since_ok = false;
    }

    /// Drops the buffered partial run, uncounted (e.g. after the port was reopened); the
    /// counters are kept. The next run starts with the next byte.
    pub fn reset(&mut self) {
        self.cobs.reset();
        self.in_run = false;
        self.skipping = false;
    }

    /// True if no partial run is buffered (the last byte fed was a delimiter, or nothing
    /// was fed since the start or [`reset`](Self::reset)).
    #[must_use]
    pub const fn is_idle(&self) -> bool {
        !self.in_run
    }

    fn account(&mut self, result: Result<Frame, DecodeError>) -> Result<Frame, DecodeError> {
        self.counters.count(&result);
        if result.is_ok() {
            if self.rejected_since_ok {
                self.counters.resyncs = self.counters.resyncs.saturating_add(1);
            }
            self.rejected_since_ok = false;
        } else {
            self.rejected_since_ok = true;
        }
        result
    }
}

/// Decodes one complete frame: its COBS bytes, with or without the trailing 0x00
/// delimiter. A 0x00 anywhere else is [`DecodeError::CobsInvalid`]; an empty input is
/// [`DecodeError::Truncated`]. For a byte stream use a [`Decoder`].
pub fn decode_frame(bytes: &[u8]) -> Result<Frame, DecodeError> {
    let encoded = match bytes.split_last() {
        Some((&DELIMITER, rest)) => rest,
        _ => bytes,
    };
    let mut cobs = CobsDecoder::<MAX_PAYLOAD_LEN>::new();
    for &byte in encoded {
        cobs.push(byte)?;
    }
    if encoded.is_empty() {
        return Err(DecodeError::Truncated { len: 0 });
    }
    decode_payload(cobs.finish()?)
}

/// Checks and decodes one COBS-decoded payload: header ‖ body ‖ crc16_le.
fn decode_payload(payload: &[u8]) -> Result<Frame, DecodeError> {
    if payload.len() < MIN_PAYLOAD_LEN {
        return Err(DecodeError::Truncated { len: payload.len() });
    }
    let (data, crc) = payload
        .split_last_chunk::<2>()
        .ok_or(DecodeError::Truncated { len: payload.len() })?;
    let received = u16::from_le_bytes(*crc);
    let computed = CRC16.checksum(data);
    if received != computed {
        return Err(DecodeError::Crc { received, computed });
    }
    let (head, body) = data
        .split_at_checked(HEADER_LEN)
        .ok_or(DecodeError::Truncated { len: payload.len() })?;
    let (header, _): (Header, usize) =
        bincode::decode_from_slice(head, CONFIG).map_err(|_| DecodeError::Truncated { len: payload.len() })?;
    if header.version != PROTOCOL_VERSION {
        return Err(DecodeError::UnknownVersion(header.version));
    }
    let frame_type = FrameType::from_u8(header.frame_type).ok_or(DecodeError::UnknownType(header.frame_type))?;
    let bad_body = DecodeError::BadBody {
        frame_type: header.frame_type,
        len: body.len(),
        expected: frame_type.body_len(),
    };
    if body.len() != frame_type.body_len() {
        return Err(bad_body);
    }
    match frame_type {
        FrameType::Sensor => {
            let (body, _) = bincode::decode_from_slice(body, CONFIG).map_err(|_| bad_body)?;
            Ok(Frame::Sensor { header, body })
        }
        FrameType::Command => {
            let (body, _) = bincode::decode_from_slice(body, CONFIG).map_err(|_| bad_body)?;
            Ok(Frame::Command { header, body })
        }
    }
}
