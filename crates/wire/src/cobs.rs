//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999), allocation-free.
//!
//! The encoded form contains no 0x00, so 0x00 can delimit frames. Encoded data is a
//! sequence of blocks: a code byte `c` (1..=255) followed by `c - 1` data bytes. A block
//! with `c < 255` stands for its data bytes followed by one 0x00, except that the 0x00
//! after the last block of a frame is dropped. A block with `c == 255` has no 0x00 after
//! it. The frame delimiter itself is not part of the encoding.

/// The most bytes [`encode`] can produce for `n` input bytes (no delimiter).
/// For `n < 254`, the encoding of any `n` bytes is exactly `n + 1` long.
#[must_use]
pub const fn max_encoded_len(n: usize) -> usize {
    n + n / 254 + 1
}

/// COBS-encodes `src` into `dst`, without the trailing delimiter. Returns the encoded
/// length, or `None` if `dst` is too small.
///
/// Produces the canonical encoding (as in the paper and the common C reference): a
/// 255-code block that ends exactly at the end of the input is not followed by an
/// empty block.
pub fn encode(src: impl IntoIterator<Item = u8>, dst: &mut [u8]) -> Option<usize> {
    let mut src = src.into_iter().peekable();
    let mut code_at = 0usize;
    let mut code: u8 = 1;
    let mut write = 1usize;
    // A block is open (its code byte reserved at `code_at`, not yet written).
    let mut open = true;
    // Reserve the first code byte; fail early on an empty buffer.
    *dst.get_mut(code_at)? = 0;
    while let Some(byte) = src.next() {
        if byte != 0 {
            *dst.get_mut(write)? = byte;
            write += 1;
            code += 1;
        }
        if byte == 0 || code == 0xFF {
            *dst.get_mut(code_at)? = code;
            code = 1;
            code_at = write;
            open = byte == 0 || src.peek().is_some();
            if open {
                *dst.get_mut(code_at)? = 0;
                write += 1;
            }
        }
    }
    if open {
        *dst.get_mut(code_at)? = code;
    }
    Some(write)
}

/// Why a run of bytes is not a COBS frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CobsError {
    /// The decoded data would not fit the buffer.
    Oversize,
    /// The run ended (at a delimiter) inside a block, or contained a 0x00.
    Invalid,
}

/// A streaming COBS decoder into a fixed buffer of `N` bytes. Feed it the non-zero bytes
/// of one run with [`push`](Self::push), then call [`finish`](Self::finish) at the
/// delimiter and [`reset`](Self::reset) before the next run.
#[derive(Debug, Clone)]
pub struct CobsDecoder<const N: usize> {
    buf: [u8; N],
    len: usize,
    /// Data bytes still expected in the current block; 0 means the next byte is a code.
    block_left: u8,
    /// The current block has `code < 255`: a 0x00 follows it unless it is the last one.
    zero_pending: bool,
}

impl<const N: usize> Default for CobsDecoder<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> CobsDecoder<N> {
    /// An empty decoder.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            buf: [0; N],
            len: 0,
            block_left: 0,
            zero_pending: false,
        }
    }

    /// Forgets the current run.
    pub fn reset(&mut self) {
        self.len = 0;
        self.block_left = 0;
        self.zero_pending = false;
    }

    fn put(&mut self, byte: u8) -> Result<(), CobsError> {
        let slot = self.buf.get_mut(self.len).ok_or(CobsError::Oversize)?;
        *slot = byte;
        self.len += 1;
        Ok(())
    }

    /// Takes one encoded byte of the current run (a 0x00 is an error: the caller
    /// handles delimiters).
    pub fn push(&mut self, byte: u8) -> Result<(), CobsError> {
        if byte == 0 {
            return Err(CobsError::Invalid);
        }
        if self.block_left == 0 {
            // A code byte: the previous block (if any) may owe a zero.
            if self.zero_pending {
                self.put(0)?;
            }
            self.block_left = byte - 1;
            self.zero_pending = byte != 0xFF;
            Ok(())
        } else {
            self.put(byte)?;
            self.block_left -= 1;
            Ok(())
        }
    }

    /// Ends the run (the delimiter arrived) and returns the decoded bytes.
    pub fn finish(&self) -> Result<&[u8], CobsError> {
        if self.block_left != 0 {
            return Err(CobsError::Invalid);
        }
        self.buf.get(..self.len).ok_or(CobsError::Oversize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn enc(src: &[u8]) -> Vec<u8> {
        let mut out = vec![0u8; max_encoded_len(src.len())];
        let n = encode(src.iter().copied(), &mut out).expect("buffer is max_encoded_len");
        out.truncate(n);
        out
    }

    fn dec(src: &[u8]) -> Result<Vec<u8>, CobsError> {
        let mut d = CobsDecoder::<600>::new();
        for &b in src {
            d.push(b)?;
        }
        d.finish().map(<[u8]>::to_vec)
    }

    /// The examples from the COBS article on Wikipedia (delimiter removed).
    fn vectors() -> Vec<(Vec<u8>, Vec<u8>)> {
        let r = |a: u8, b: u8| (a..=b).collect::<Vec<u8>>();
        let cat = |parts: &[&[u8]]| parts.concat();
        vec![
            (vec![], vec![0x01]),
            (vec![0x00], vec![0x01, 0x01]),
            (vec![0x00, 0x00], vec![0x01, 0x01, 0x01]),
            (vec![0x00, 0x11, 0x00], vec![0x01, 0x02, 0x11, 0x01]),
            (vec![0x11, 0x22, 0x00, 0x33], vec![0x03, 0x11, 0x22, 0x02, 0x33]),
            (vec![0x11, 0x22, 0x33, 0x44], vec![0x05, 0x11, 0x22, 0x33, 0x44]),
            (vec![0x11, 0x00, 0x00, 0x00], vec![0x02, 0x11, 0x01, 0x01, 0x01]),
            (r(0x01, 0xFE), cat(&[&[0xFF], &r(0x01, 0xFE)])),
            (cat(&[&[0x00], &r(0x01, 0xFE)]), cat(&[&[0x01, 0xFF], &r(0x01, 0xFE)])),
            (r(0x01, 0xFF), cat(&[&[0xFF], &r(0x01, 0xFE), &[0x02, 0xFF]])),
            (
                cat(&[&r(0x02, 0xFF), &[0x00]]),
                cat(&[&[0xFF], &r(0x02, 0xFF), &[0x01, 0x01]]),
            ),
            (
                cat(&[&r(0x03, 0xFF), &[0x00, 0x01]]),
                cat(&[&[0xFE], &r(0x03, 0xFF), &[0x02, 0x01]]),
            ),
        ]
    }

    #[test]
    fn wikipedia_vectors_encode() {
        for (raw, cobs) in vectors() {
            assert_eq!(enc(&raw), cobs, "encoding {raw:02x?}");
        }
    }

    #[test]
    fn wikipedia_vectors_decode() {
        for (raw, cobs) in vectors() {
            assert_eq!(dec(&cobs), Ok(raw), "decoding {cobs:02x?}");
        }
    }

    #[test]
    fn non_canonical_trailing_empty_block_decodes() {
        let mut cobs = vec![0xFF];
        cobs.extend(1..=254u8);
        cobs.push(0x01);
        assert_eq!(dec(&cobs), Ok((1..=254u8).collect()));
    }

    #[test]
    fn run_ending_inside_a_block_is_invalid() {
        assert_eq!(dec(&[0x05, 0x11, 0x22]), Err(CobsError::Invalid));
        assert_eq!(dec(&[0x02]), Err(CobsError::Invalid));
        assert_eq!(dec(&[0x11, 0x00]), Err(CobsError::Invalid));
    }

    #[test]
    fn oversize_is_detected_while_pushing() {
        let mut d = CobsDecoder::<4>::new();
        for &b in &[0x05, 1, 2, 3, 4] {
            assert_eq!(d.push(b), Ok(()));
        }
        assert_eq!(d.finish(), Ok(&[1u8, 2, 3, 4][..]));
        // The pending zero of a following block does not fit.
        assert_eq!(d.push(0x02), Err(CobsError::Oversize));
    }

    #[test]
    fn encode_reports_a_small_buffer() {
        let mut out = [0u8; 4];
        assert_eq!(encode([1u8, 2, 3, 4], &mut out), None);
        assert_eq!(encode([1u8, 2, 3], &mut out), Some(4));
        assert_eq!(encode([], &mut []), None);
    }
}
