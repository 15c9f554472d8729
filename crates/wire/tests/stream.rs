//! Property tests of the public API: round trips, resynchronisation, chunking, and an
//! independent reference decoder (written from `docs/protocol.md`, without bincode or the
//! crate's COBS code) that the streaming decoder must agree with on any byte stream.

use proptest::prelude::*;
use vsj_wire::{
    COMMAND_FRAME_LEN, CommandFrame, DecodeCounters, DecodeError, Decoder, EnableFlags, Frame, Header, MAX_FRAME_LEN,
    SENSOR_FRAME_LEN, SensorFrame, StatusFlags, decode_frame, encode_frame,
};

const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_SDLC);

// ---------------------------------------------------------------------------------------
// Strategies

fn arb_sensor() -> impl Strategy<Value = Frame> {
    (
        any::<u32>(),
        any::<u64>(),
        any::<[i32; 5]>(),
        any::<u32>(),
        any::<u32>(),
    )
        .prop_map(|(seq, t, v, status, last)| Frame::Sensor {
            header: Header::sensor(seq, t),
            body: SensorFrame {
                encoder_a: v[0],
                encoder_b: v[1],
                force_a_raw: v[2],
                force_b_raw: v[3],
                joint_raw: v[4],
                status: StatusFlags::from_bits(status),
                last_command_seq: last,
            },
        })
}

fn arb_command() -> impl Strategy<Value = Frame> {
    (
        any::<u32>(),
        any::<u64>(),
        any::<u32>(),
        any::<i32>(),
        any::<i32>(),
        any::<u32>(),
    )
        .prop_map(|(seq, t, answers, a, b, en)| Frame::Command {
            header: Header::command(seq, t),
            body: CommandFrame {
                answers_seq: answers,
                torque_a_raw: a,
                torque_b_raw: b,
                enable: EnableFlags::from_bits(en),
            },
        })
}

/// Frames whose fields are often small (so their encodings have many zero bytes and
/// COBS code bytes), or arbitrary.
fn arb_frame() -> impl Strategy<Value = Frame> {
    let small = (0u32..3, 0u64..3, -2i32..3, 0u32..4).prop_flat_map(|(seq, t, v, bits)| {
        prop_oneof![
            Just(Frame::Sensor {
                header: Header::sensor(seq, t),
                body: SensorFrame {
                    encoder_a: v,
                    encoder_b: -v,
                    force_a_raw: 0,
                    force_b_raw: v,
                    joint_raw: 0,
                    status: StatusFlags::from_bits(bits),
                    last_command_seq: seq,
                },
            }),
            Just(Frame::Command {
                header: Header::command(seq, t),
                body: CommandFrame {
                    answers_seq: seq,
                    torque_a_raw: v,
                    torque_b_raw: 0,
                    enable: EnableFlags::from_bits(bits),
                },
            }),
        ]
    });
    prop_oneof![arb_sensor(), arb_command(), small]
}

fn encode(frame: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_frame(frame, &mut buf).expect("a valid frame encodes");
    buf[..n].to_vec()
}

/// Naive COBS encoder (blocks of at most 254 data bytes), for building test frames.
fn naive_cobs_encode(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for mut piece in data.split(|&b| b == 0) {
        while piece.len() >= 254 {
            out.push(0xFF);
            out.extend_from_slice(&piece[..254]);
            piece = &piece[254..];
        }
        out.push(u8::try_from(piece.len() + 1).expect("< 255"));
        out.extend_from_slice(piece);
    }
    out
}

/// `data` with a correct CRC, COBS-encoded and delimited: intact, but not necessarily a
/// valid header or body.
fn sealed(data: &[u8]) -> Vec<u8> {
    let mut payload = data.to_vec();
    payload.extend_from_slice(&CRC16.checksum(data).to_le_bytes());
    let mut out = naive_cobs_encode(&payload);
    out.push(0);
    out
}

/// One segment of a hostile stream: a valid frame or garbage.
fn arb_segment() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![1 => arb_frame().prop_map(|f| encode(&f)), 4 => arb_garbage()]
}

/// A chunk of garbage, mostly ending in a delimiter: random bytes, broken frames,
/// intact frames with a bad version, type or length.
fn arb_garbage() -> impl Strategy<Value = Vec<u8>> {
    prop_oneof![
        // Arbitrary bytes (which may contain delimiters themselves).
        2 => prop::collection::vec(any::<u8>(), 0..80).prop_map(|mut v| {
            v.push(0);
            v
        }),
        // Bytes drawn from the values that make COBS structure.
        2 => prop::collection::vec(prop_oneof![Just(0u8), 1u8..6, Just(0xFF), any::<u8>()], 0..60),
        // A valid frame with one byte changed (never into a delimiter).
        2 => (arb_frame(), any::<prop::sample::Index>(), 1u8..=255).prop_map(|(f, at, mask)| {
            let mut v = encode(&f);
            let i = at.index(v.len() - 1);
            let changed = v[i] ^ mask;
            v[i] = if changed == 0 { v[i].wrapping_add(1).max(1) } else { changed };
            v
        }),
        // A valid frame cut short (the delimiter arrives early).
        2 => (arb_frame(), any::<prop::sample::Index>()).prop_map(|(f, at)| {
            let mut v = encode(&f);
            let cut = at.index(v.len() - 1);
            v.truncate(cut);
            v.push(0);
            v
        }),
        // Intact (good CRC) data with version / type / length variations.
        3 => (
            prop_oneof![Just(1u8), Just(2u8), any::<u8>()],
            prop_oneof![Just(1u8), Just(2u8), any::<u8>()],
            prop_oneof![
                3 => prop::collection::vec(any::<u8>(), 12..=40),
                1 => prop::collection::vec(any::<u8>(), 0..46),
            ],
        )
            .prop_map(|(v, t, rest)| {
                let mut data = vec![v, t];
                data.extend(rest);
                sealed(&data)
            }),
    ]
}

fn arb_stream() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(arb_segment(), 0..24).prop_map(|s| s.concat())
}

/// Cuts `bytes` into chunks at the given (sorted, deduplicated) points.
fn chunks<'a>(bytes: &'a [u8], cuts: &[prop::sample::Index]) -> Vec<&'a [u8]> {
    let mut points: Vec<usize> = cuts.iter().map(|c| c.index(bytes.len() + 1)).collect();
    points.sort_unstable();
    points.dedup();
    let mut out = Vec::new();
    let mut start = 0;
    for p in points {
        out.push(&bytes[start..p]);
        start = p;
    }
    out.push(&bytes[start..]);
    out
}

// ---------------------------------------------------------------------------------------
// The reference decoder

/// What the reference decoder makes of one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    Ok(Frame),
    Garbage,
    Truncated,
    Crc,
    UnknownVersion,
    UnknownType,
    Body,
}

impl Class {
    fn of(result: &Result<Frame, DecodeError>) -> Self {
        match result {
            Ok(f) => Self::Ok(*f),
            Err(DecodeError::CobsInvalid | DecodeError::Oversize) => Self::Garbage,
            Err(DecodeError::Truncated { .. }) => Self::Truncated,
            Err(DecodeError::Crc { .. }) => Self::Crc,
            Err(DecodeError::UnknownVersion(_)) => Self::UnknownVersion,
            Err(DecodeError::UnknownType(_)) => Self::UnknownType,
            Err(DecodeError::BadBody { .. }) => Self::Body,
        }
    }
}

fn naive_cobs_decode(run: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < run.len() {
        let code = usize::from(run[i]);
        if code == 0 || i + code > run.len() {
            return None;
        }
        out.extend_from_slice(&run[i + 1..i + code]);
        i += code;
        if code < 0xFF && i < run.len() {
            out.push(0);
        }
    }
    Some(out)
}

fn le_u32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn le_i32(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// Classifies one non-empty run by the rules of `docs/protocol.md`.
fn classify(run: &[u8]) -> Class {
    let Some(p) = naive_cobs_decode(run) else {
        return Class::Garbage;
    };
    if p.len() > 44 {
        return Class::Garbage;
    }
    if p.len() < 16 {
        return Class::Truncated;
    }
    let (data, crc) = p.split_at(p.len() - 2);
    if CRC16.checksum(data).to_le_bytes() != crc {
        return Class::Crc;
    }
    if data[0] != 1 {
        return Class::UnknownVersion;
    }
    let header = Header {
        version: data[0],
        frame_type: data[1],
        seq: le_u32(data, 2),
        time_us: u64::from_le_bytes(data[6..14].try_into().expect("8 bytes")),
    };
    let body = &data[14..];
    match (data[1], body.len()) {
        (1, 28) => Class::Ok(Frame::Sensor {
            header,
            body: SensorFrame {
                encoder_a: le_i32(body, 0),
                encoder_b: le_i32(body, 4),
                force_a_raw: le_i32(body, 8),
                force_b_raw: le_i32(body, 12),
                joint_raw: le_i32(body, 16),
                status: StatusFlags::from_bits(le_u32(body, 20)),
                last_command_seq: le_u32(body, 24),
            },
        }),
        (2, 16) => Class::Ok(Frame::Command {
            header,
            body: CommandFrame {
                answers_seq: le_u32(body, 0),
                torque_a_raw: le_i32(body, 4),
                torque_b_raw: le_i32(body, 8),
                enable: EnableFlags::from_bits(le_u32(body, 12)),
            },
        }),
        (1 | 2, _) => Class::Body,
        _ => Class::UnknownType,
    }
}

/// The reference result for a whole stream whose last byte is a delimiter.
fn reference(stream: &[u8]) -> (Vec<Class>, DecodeCounters) {
    let mut classes = Vec::new();
    let mut c = DecodeCounters::default();
    let mut bad_since_ok = false;
    let body = stream.strip_suffix(&[0]).unwrap_or(stream);
    for run in body.split(|&b| b == 0).filter(|r| !r.is_empty()) {
        let class = classify(run);
        match class {
            Class::Ok(_) => {
                c.frames_ok += 1;
                if bad_since_ok {
                    c.resyncs += 1;
                }
                bad_since_ok = false;
            }
            Class::Garbage => c.garbage += 1,
            Class::Truncated => c.truncated += 1,
            Class::Crc => c.crc_errors += 1,
            Class::UnknownVersion => c.unknown_version += 1,
            Class::UnknownType => c.unknown_type += 1,
            Class::Body => c.body_errors += 1,
        }
        if !matches!(class, Class::Ok(_)) {
            bad_since_ok = true;
        }
        classes.push(class);
    }
    (classes, c)
}

// ---------------------------------------------------------------------------------------
// Properties

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    /// Encoding then decoding gives the frame back; sizes are fixed; no 0x00 inside.
    #[test]
    fn round_trip(frame in arb_frame()) {
        let bytes = encode(&frame);
        let expected_len = match frame {
            Frame::Sensor { .. } => SENSOR_FRAME_LEN,
            Frame::Command { .. } => COMMAND_FRAME_LEN,
        };
        prop_assert_eq!(bytes.len(), expected_len);
        prop_assert_eq!(bytes.iter().position(|&b| b == 0), Some(bytes.len() - 1));
        prop_assert_eq!(decode_frame(&bytes), Ok(frame));
        let mut d = Decoder::new();
        let mut got = Vec::new();
        d.push(&bytes, |f| got.push(f));
        prop_assert_eq!(got, vec![frame]);
    }

    /// Any byte stream: no panic, and the decoder agrees with the reference decoder on
    /// every run and on every counter, however the stream is chunked.
    #[test]
    fn any_stream_matches_the_reference(
        stream in prop_oneof![
            arb_stream(),
            prop::collection::vec(any::<u8>(), 0..2000),
        ],
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..12),
    ) {
        let mut stream = stream;
        stream.push(0);
        let (expected, expected_counters) = reference(&stream);

        // Byte by byte through feed().
        let mut d = Decoder::new();
        let got: Vec<Class> = stream.iter().filter_map(|&b| d.feed(b)).map(|r| Class::of(&r)).collect();
        prop_assert_eq!(&got, &expected);
        prop_assert_eq!(d.counters(), expected_counters);
        prop_assert!(d.is_idle());

        // In chunks through push().
        let mut d2 = Decoder::new();
        let mut frames = Vec::new();
        let mut delivered = 0;
        for chunk in chunks(&stream, &cuts) {
            delivered += d2.push(chunk, |f| frames.push(f));
        }
        let expected_frames: Vec<Frame> = expected
            .iter()
            .filter_map(|c| if let Class::Ok(f) = c { Some(*f) } else { None })
            .collect();
        prop_assert_eq!(&frames, &expected_frames);
        prop_assert_eq!(delivered, frames.len());
        let c = d2.counters();
        prop_assert_eq!(c, expected_counters);
        prop_assert_eq!(c.runs(), expected.len() as u64);
        prop_assert_eq!(c.frames_ok, frames.len() as u64);
        prop_assert!(c.resyncs <= c.frames_ok && c.resyncs <= c.rejected());
    }

    /// Without a final delimiter, counters only ever grow and never exceed what the
    /// terminated stream gives.
    #[test]
    fn unterminated_streams_never_panic(stream in prop::collection::vec(any::<u8>(), 0..3000)) {
        let mut d = Decoder::new();
        let mut last = DecodeCounters::default();
        for &b in &stream {
            let _ = d.feed(b);
            let c = d.counters();
            prop_assert!(c.runs() >= last.runs() && c.runs() <= last.runs() + 1);
            last = c;
        }
        let mut terminated = stream.clone();
        terminated.push(0);
        prop_assert!(d.counters().runs() <= reference(&terminated).1.runs());
    }

    /// Valid frames embedded between arbitrary garbage (which may itself contain 0x00,
    /// broken frames and intact junk), each frame separated from the garbage by at least
    /// one 0x00, all come out, exactly and in order.
    #[test]
    fn frames_survive_garbage(
        parts in prop::collection::vec(
            (prop::collection::vec(arb_garbage(), 0..3), 0usize..3, arb_frame()),
            1..12,
        ),
        tail in prop::collection::vec(any::<u8>(), 0..100),
        cuts in prop::collection::vec(any::<prop::sample::Index>(), 0..8),
    ) {
        let mut stream = Vec::new();
        let mut sent = Vec::new();
        for (garbage, extra_zeros, frame) in &parts {
            // Garbage segments mostly end in 0x00 already; arbitrary bytes need the
            // separator.
            let mut junk = garbage.concat();
            junk.push(0);
            // Should the garbage happen to hold a good frame (as likely as a CRC-16
            // collision, or an untouched frame from the generator), drop it, so that the
            // only good frames are the ones we embed.
            if reference(&junk).0.iter().any(|c| matches!(c, Class::Ok(_))) {
                junk = vec![0];
            }
            stream.extend_from_slice(&junk);
            stream.extend(std::iter::repeat_n(0u8, *extra_zeros));
            stream.extend(encode(frame));
            sent.push(*frame);
        }
        stream.extend_from_slice(&tail);

        let mut d = Decoder::new();
        let mut got = Vec::new();
        for chunk in chunks(&stream, &cuts) {
            d.push(chunk, |f| got.push(f));
        }
        prop_assert_eq!(&got, &sent);
        prop_assert_eq!(d.counters().frames_ok, sent.len() as u64);
    }

    /// A frame split at any byte boundary across two push() calls decodes the same,
    /// also when the decoder was mid-garbage before it.
    #[test]
    fn split_anywhere(
        frame in arb_frame(),
        before in prop::collection::vec(any::<u8>(), 0..60),
    ) {
        let bytes = encode(&frame);
        for i in 0..=bytes.len() {
            let mut d = Decoder::new();
            d.push(&before, |_| {});
            d.push(&[0], |_| {});
            let ok_before = d.counters().frames_ok;
            let mut got = Vec::new();
            d.push(&bytes[..i], |f| got.push(f));
            prop_assert!(got.is_empty() || i == bytes.len());
            d.push(&bytes[i..], |f| got.push(f));
            prop_assert_eq!(&got, &vec![frame], "split at {}", i);
            prop_assert_eq!(d.counters().frames_ok, ok_before + 1);
        }
    }
}

/// The reference decoder itself must reject what it should (so that agreement with it
/// means something).
#[test]
fn reference_decoder_sanity() {
    let frame = Frame::Command {
        header: Header::command(1, 2),
        body: CommandFrame::disable(1),
    };
    let good = encode(&frame);
    assert_eq!(reference(&good).0, [Class::Ok(frame)]);
    assert_eq!(reference(&[5, 1, 2, 0]).0, [Class::Garbage]);
    assert_eq!(reference(&[1, 0]).0, [Class::Truncated]);
    let mut bad = good.clone();
    bad[3] ^= 4;
    assert_eq!(reference(&bad).0, [Class::Crc]);
    assert_eq!(
        reference(&sealed(&[2, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])).0,
        [Class::UnknownVersion]
    );
    assert_eq!(
        reference(&sealed(&[1, 9, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0])).0,
        [Class::UnknownType]
    );
    assert_eq!(
        reference(&sealed(&[1, 2, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 7])).0,
        [Class::Body]
    );
    assert_eq!(naive_cobs_encode(&[0x11, 0x22, 0x00, 0x33]), [3, 0x11, 0x22, 2, 0x33]);
}

/// The hostile-stream generator reaches every class of run, so that agreeing with the
/// reference decoder on its streams covers every check.
#[test]
fn generated_streams_cover_every_class() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let mut total = DecodeCounters::default();
    for _ in 0..128 {
        let generated = arb_stream().new_tree(&mut runner).expect("a value").current();
        let stream = [generated, vec![0]].concat();
        let c = reference(&stream).1;
        total.frames_ok += c.frames_ok;
        total.garbage += c.garbage;
        total.truncated += c.truncated;
        total.crc_errors += c.crc_errors;
        total.unknown_version += c.unknown_version;
        total.unknown_type += c.unknown_type;
        total.body_errors += c.body_errors;
        total.resyncs += c.resyncs;
    }
    println!("{total:?}");
    for (name, n) in [
        ("frames_ok", total.frames_ok),
        ("garbage", total.garbage),
        ("truncated", total.truncated),
        ("crc_errors", total.crc_errors),
        ("unknown_version", total.unknown_version),
        ("unknown_type", total.unknown_type),
        ("body_errors", total.body_errors),
        ("resyncs", total.resyncs),
    ] {
        assert!(n >= 10, "{name} only {n} times in {total:?}");
    }
}
