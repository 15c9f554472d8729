//! Feeds arbitrary bytes to the streaming decoder.
//!
//! `cargo +nightly fuzz run decode` (from the repository root).
//!
//! Checks, besides "never panics": byte-by-byte `feed` and chunked `push` agree on the
//! frames and the counters; every classified run is counted exactly once; the resync
//! counter stays within its bounds; every decoded frame re-encodes to bytes that decode
//! to the same frame.
#![no_main]

use libfuzzer_sys::fuzz_target;
use vsj_wire::{Decoder, MAX_FRAME_LEN, decode_frame, encode_frame};

fuzz_target!(|data: &[u8]| {
    // The first byte picks a chunk size for the push() pass.
    let (chunk, stream) = match data.split_first() {
        Some((&c, rest)) => (usize::from(c).max(1), rest),
        None => (1, data),
    };

    let mut by_byte = Decoder::new();
    let mut frames = Vec::new();
    let mut classified = 0u64;
    for &b in stream {
        if let Some(result) = by_byte.feed(b) {
            classified += 1;
            if let Ok(frame) = result {
                frames.push(frame);
            }
        }
    }
    let c = by_byte.counters();
    assert_eq!(c.runs(), classified);
    assert_eq!(c.frames_ok, frames.len() as u64);
    assert!(c.resyncs <= c.frames_ok && c.resyncs <= c.rejected());

    let mut chunked = Decoder::new();
    let mut frames2 = Vec::new();
    for part in stream.chunks(chunk) {
        chunked.push(part, |f| frames2.push(f));
    }
    assert_eq!(frames, frames2);
    assert_eq!(c, chunked.counters());

    let mut buf = [0u8; MAX_FRAME_LEN];
    for frame in &frames {
        let n = encode_frame(frame, &mut buf).expect("a decoded frame re-encodes");
        assert_eq!(decode_frame(&buf[..n]), Ok(*frame));
    }
});
