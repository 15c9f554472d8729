//! Unit tests: sizes, CRC, round trips, every counter, the worked examples of
//! `docs/protocol.md`.

use super::*;

use crate::examples::{example_command, example_sensor};

fn sensor_bytes(header: &Header, body: &SensorFrame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_sensor(header, body, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

fn command_bytes(header: &Header, body: &CommandFrame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_command(header, body, &mut buf).expect("encodes");
    buf[..n].to_vec()
}

/// bincode encoding of any value with the crate's configuration.
fn bin<T: bincode::Encode>(v: &T) -> Vec<u8> {
    bincode::encode_to_vec(v, CONFIG).expect("bincode encodes")
}

/// A delimited frame around arbitrary `data` (header ‖ body), with a correct CRC.
fn sealed(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8; cobs::max_encoded_len(data.len() + CRC_LEN) + 1];
    let n = encode::seal(data, &mut out).expect("buffer is large enough");
    out.truncate(n);
    out
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect::<Vec<_>>().join(" ")
}

/// Feeds `bytes` and returns the results of every classified run.
fn feed_all(d: &mut Decoder, bytes: &[u8]) -> Vec<Result<Frame, DecodeError>> {
    bytes.iter().filter_map(|&b| d.feed(b)).collect()
}

#[test]
fn encoded_sizes_match_the_constants() {
    assert_eq!(bin(&Header::sensor(u32::MAX, u64::MAX)).len(), HEADER_LEN);
    assert_eq!(bin(&SensorFrame::default()).len(), SENSOR_BODY_LEN);
    assert_eq!(bin(&CommandFrame::default()).len(), COMMAND_BODY_LEN);
    assert_eq!(MAX_PAYLOAD_LEN, 44);
    assert_eq!(MAX_FRAME_LEN, 46);
    assert_eq!(SENSOR_FRAME_LEN, 46);
    assert_eq!(COMMAND_FRAME_LEN, 34);
}

#[test]
fn fields_are_little_endian_in_declaration_order() {
    let h = Header {
        version: 0x01,
        frame_type: 0x02,
        seq: 0x0403_0201,
        time_us: 0x0c0b_0a09_0807_0605,
    };
    assert_eq!(
        bin(&h),
        [1, 2, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
        "version, type, seq LE, time LE"
    );
    let c = CommandFrame {
        answers_seq: 1,
        torque_a_raw: -2,
        torque_b_raw: 3,
        enable: EnableFlags::ENABLE_B,
    };
    assert_eq!(bin(&c), [1, 0, 0, 0, 0xfe, 0xff, 0xff, 0xff, 3, 0, 0, 0, 2, 0, 0, 0]);
}

#[test]
fn crc_is_x25_with_the_catalogue_check_value() {
    assert_eq!(CRC16.checksum(b"123456789"), 0x906E);
    assert_eq!(CRC16.checksum(b""), 0x0000);
}

#[test]
fn crc_is_appended_little_endian() {
    let (h, b) = example_sensor();
    let mut data = bin(&h);
    data.extend(bin(&b));
    let crc = CRC16.checksum(&data);
    let frame = sensor_bytes(&h, &b);
    let mut decoded = cobs::CobsDecoder::<64>::new();
    for &byte in &frame[..frame.len() - 1] {
        decoded.push(byte).expect("valid COBS");
    }
    let payload = decoded.finish().expect("valid COBS");
    assert_eq!(&payload[..data.len()], &data[..]);
    assert_eq!(payload[data.len()..], crc.to_le_bytes());
}

#[test]
fn round_trip_sensor_and_command() {
    let (sh, sb) = example_sensor();
    let (ch, cb) = example_command();
    let s = sensor_bytes(&sh, &sb);
    let c = command_bytes(&ch, &cb);
    assert_eq!(s.len(), SENSOR_FRAME_LEN);
    assert_eq!(c.len(), COMMAND_FRAME_LEN);
    for bytes in [&s, &c] {
        assert_eq!(bytes.last(), Some(&0));
        assert!(!bytes[..bytes.len() - 1].contains(&0), "no 0x00 inside");
    }
    assert_eq!(decode_frame(&s), Ok(Frame::Sensor { header: sh, body: sb }));
    assert_eq!(
        decode_frame(&c[..c.len() - 1]),
        Ok(Frame::Command { header: ch, body: cb })
    );
    let mut d = Decoder::new();
    let mut got = Vec::new();
    let n = d.push(&[s.as_slice(), c.as_slice()].concat(), |f| got.push(f));
    assert_eq!(n, 2);
    assert_eq!(
        got,
        [
            Frame::Sensor { header: sh, body: sb },
            Frame::Command { header: ch, body: cb }
        ]
    );
    assert_eq!(
        d.counters(),
        DecodeCounters {
            frames_ok: 2,
            ..DecodeCounters::default()
        }
    );
}

#[test]
fn encode_frame_dispatches_on_the_variant() {
    let (sh, sb) = example_sensor();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode_frame(&Frame::Sensor { header: sh, body: sb }, &mut buf).expect("encodes");
    assert_eq!(buf[..n], sensor_bytes(&sh, &sb)[..]);
}

#[test]
fn encode_rejects_a_mismatched_header() {
    let (_, sb) = example_sensor();
    let mut buf = [0u8; MAX_FRAME_LEN];
    assert_eq!(
        encode_sensor(&Header::command(1, 2), &sb, &mut buf),
        Err(EncodeError::HeaderMismatch {
            version: 1,
            frame_type: 2,
            expected_type: 1
        })
    );
    let mut h = Header::sensor(1, 2);
    h.version = 7;
    assert!(matches!(
        encode_sensor(&h, &sb, &mut buf),
        Err(EncodeError::HeaderMismatch { version: 7, .. })
    ));
}

#[test]
fn encode_reports_a_short_buffer_for_every_short_length() {
    let (sh, sb) = example_sensor();
    let (ch, cb) = example_command();
    for len in 0..SENSOR_FRAME_LEN {
        let mut buf = vec![0u8; len];
        assert_eq!(
            encode_sensor(&sh, &sb, &mut buf),
            Err(EncodeError::BufferTooSmall {
                needed: SENSOR_FRAME_LEN,
                available: len
            })
        );
    }
    for len in 0..COMMAND_FRAME_LEN {
        let mut buf = vec![0u8; len];
        assert!(matches!(
            encode_command(&ch, &cb, &mut buf),
            Err(EncodeError::BufferTooSmall { needed: 34, .. })
        ));
    }
    let mut exact = [0u8; COMMAND_FRAME_LEN];
    assert_eq!(encode_command(&ch, &cb, &mut exact), Ok(COMMAND_FRAME_LEN));
}

#[test]
fn bad_crc_is_counted_and_the_next_frame_decodes() {
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    // Flip one bit of a data byte (byte 3 is the seq's low byte, 0xe8; not a COBS
    // code byte, and not turned into 0x00).
    let mut bad = good.clone();
    bad[3] ^= 0x01;
    let mut d = Decoder::new();
    let results = feed_all(&mut d, &[bad.as_slice(), good.as_slice()].concat());
    assert!(matches!(results[0], Err(DecodeError::Crc { .. })), "{results:?}");
    assert_eq!(results[1], Ok(Frame::Sensor { header: h, body: b }));
    let c = d.counters();
    assert_eq!(c.crc_errors, 1);
    assert_eq!(c.frames_ok, 1);
    assert_eq!(c.resyncs, 1);
    assert_eq!(c.rejected(), 1);
}

#[test]
fn truncated_frames_are_counted() {
    let mut d = Decoder::new();
    // Valid COBS of 0 bytes, of 1 byte, and of 15 bytes (header + CRC needs 16).
    let mut stream = vec![0x01, 0x00, 0x02, 0x33, 0x00];
    stream.push(0x10);
    stream.extend(1..=15u8);
    stream.push(0x00);
    let results = feed_all(&mut d, &stream);
    assert_eq!(
        results,
        [
            Err(DecodeError::Truncated { len: 0 }),
            Err(DecodeError::Truncated { len: 1 }),
            Err(DecodeError::Truncated { len: 15 }),
        ]
    );
    assert_eq!(d.counters().truncated, 3);
    assert_eq!(d.counters().rejected(), 3);
    // A 16-byte run is long enough: it fails the CRC instead.
    let mut sixteen = vec![0x11];
    sixteen.extend(1..=16u8);
    sixteen.push(0);
    assert!(matches!(feed_all(&mut d, &sixteen)[..], [Err(DecodeError::Crc { .. })]));
    assert_eq!(d.counters().truncated, 3);
    assert_eq!(d.counters().crc_errors, 1);
}

#[test]
fn unknown_version_is_counted_only_for_intact_frames() {
    let (mut h, b) = example_sensor();
    h.version = 2;
    let mut data = bin(&h);
    data.extend(bin(&b));
    let frame = sealed(&data);
    let mut d = Decoder::new();
    assert_eq!(feed_all(&mut d, &frame), [Err(DecodeError::UnknownVersion(2))]);
    assert_eq!(d.counters().unknown_version, 1);
    assert_eq!(d.counters().rejected(), 1);
    // Version 0 too.
    data[0] = 0;
    assert_eq!(decode_frame(&sealed(&data)), Err(DecodeError::UnknownVersion(0)));
}

#[test]
fn unknown_type_is_counted() {
    let mut d = Decoder::new();
    for ty in [0u8, 3, 0xff] {
        let h = Header {
            version: PROTOCOL_VERSION,
            frame_type: ty,
            seq: 7,
            time_us: 8,
        };
        let mut data = bin(&h);
        data.extend([1, 2, 3, 4]);
        assert_eq!(feed_all(&mut d, &sealed(&data)), [Err(DecodeError::UnknownType(ty))]);
    }
    assert_eq!(d.counters().unknown_type, 3);
    assert_eq!(d.counters().rejected(), 3);
}

#[test]
fn wrong_body_length_is_a_body_error() {
    let mut d = Decoder::new();
    let (h, b) = example_sensor();
    // A sensor header with a command-sized body; a command header with one byte too
    // many; a command header with no body.
    let mut short = bin(&h);
    short.extend(bin(&example_command().1));
    let (ch, cb) = example_command();
    let mut long = bin(&ch);
    long.extend(bin(&cb));
    long.push(0x55);
    let empty = bin(&Header::command(1, 1));
    let _ = b;
    let stream = [sealed(&short), sealed(&long), sealed(&empty)].concat();
    assert_eq!(
        feed_all(&mut d, &stream),
        [
            Err(DecodeError::BadBody {
                frame_type: 1,
                len: 16,
                expected: 28
            }),
            Err(DecodeError::BadBody {
                frame_type: 2,
                len: 17,
                expected: 16
            }),
            Err(DecodeError::BadBody {
                frame_type: 2,
                len: 0,
                expected: 16
            }),
        ]
    );
    assert_eq!(d.counters().body_errors, 3);
}

#[test]
fn cobs_invalid_runs_are_garbage() {
    let mut d = Decoder::new();
    // Code 0x05 promises four data bytes, the delimiter comes after two.
    assert_eq!(
        feed_all(&mut d, &[0x05, 0x11, 0x22, 0x00]),
        [Err(DecodeError::CobsInvalid)]
    );
    // A good frame that lost its last bytes on the line.
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    // Byte 26 is a code byte 0x03 announcing two data bytes; cut after the first.
    assert_eq!(good[26], 0x03);
    let mut cut = good[..28].to_vec();
    cut.push(0);
    assert_eq!(feed_all(&mut d, &cut), [Err(DecodeError::CobsInvalid)]);
    assert_eq!(d.counters().garbage, 2);
    assert_eq!(d.counters().rejected(), 2);
    assert_eq!(d.counters().resyncs, 0);
    assert_eq!(feed_all(&mut d, &good), [Ok(Frame::Sensor { header: h, body: b })]);
    assert_eq!(d.counters().resyncs, 1);
}

#[test]
fn an_oversize_run_is_garbage_once_and_skipped_to_the_next_delimiter() {
    let mut d = Decoder::new();
    let long = vec![0x42u8; 1000];
    let results = feed_all(&mut d, &long);
    assert_eq!(results, [Err(DecodeError::Oversize)], "reported as it grows");
    assert!(!d.is_idle());
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    // The delimiter ends the skipped run without counting it again.
    let results = feed_all(&mut d, &[&[0u8][..], &good].concat());
    assert_eq!(results, [Ok(Frame::Sensor { header: h, body: b })]);
    let c = d.counters();
    assert_eq!(c.garbage, 1);
    assert_eq!(c.frames_ok, 1);
    assert_eq!(c.resyncs, 1);
    assert!(d.is_idle());
}

#[test]
fn one_byte_over_the_longest_frame_is_oversize() {
    let mut d = Decoder::new();
    // 14 + 29 + 2 = 45 decoded bytes: one more than a sensor frame.
    let mut data = bin(&Header::sensor(1, 1));
    data.extend([0x77; SENSOR_BODY_LEN + 1]);
    assert_eq!(feed_all(&mut d, &sealed(&data)), [Err(DecodeError::Oversize)]);
    assert_eq!(d.counters().garbage, 1);
    assert_eq!(d.counters().body_errors, 0);
}

#[test]
fn empty_runs_are_not_counted() {
    let mut d = Decoder::new();
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    let stream = [&[0u8, 0, 0][..], &good, &[0, 0], &good].concat();
    assert_eq!(feed_all(&mut d, &stream).len(), 2);
    assert_eq!(
        d.counters(),
        DecodeCounters {
            frames_ok: 2,
            ..DecodeCounters::default()
        }
    );
}

#[test]
fn a_burst_of_errors_is_one_resync() {
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    let mut bad_crc = good.clone();
    bad_crc[3] ^= 0x80;
    let stream = [
        &good[..],
        &[0x05, 0x01, 0x00], // garbage
        &bad_crc,            // crc
        &[0x01, 0x00],       // truncated
        &good,
        &good,
        &bad_crc,
        &good,
    ]
    .concat();
    let mut d = Decoder::new();
    assert_eq!(d.push(&stream, |_| {}), 4);
    let c = d.counters();
    assert_eq!(
        c,
        DecodeCounters {
            frames_ok: 4,
            garbage: 1,
            truncated: 1,
            crc_errors: 2,
            resyncs: 2,
            ..DecodeCounters::default()
        }
    );
    assert_eq!(c.runs(), 8);
}

#[test]
fn joining_mid_frame_counts_one_garbage_run_and_one_resync() {
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    let stream = [&good[20..], &good[..]].concat();
    let mut d = Decoder::new();
    let mut got = Vec::new();
    d.push(&stream, |f| got.push(f));
    assert_eq!(got, [Frame::Sensor { header: h, body: b }]);
    assert_eq!(d.counters().rejected(), 1);
    assert_eq!(d.counters().resyncs, 1);
}

#[test]
fn reset_drops_the_partial_run_uncounted() {
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    let mut d = Decoder::new();
    d.push(&good[..20], |_| {});
    assert!(!d.is_idle());
    d.reset();
    assert!(d.is_idle());
    assert_eq!(d.push(&good, |_| {}), 1);
    assert_eq!(
        d.counters(),
        DecodeCounters {
            frames_ok: 1,
            ..DecodeCounters::default()
        }
    );
    d.reset_counters();
    assert_eq!(d.counters(), DecodeCounters::default());
}

#[test]
fn decode_frame_rejects_inner_delimiters_and_empty_input() {
    let (h, b) = example_sensor();
    let good = sensor_bytes(&h, &b);
    assert_eq!(decode_frame(&[]), Err(DecodeError::Truncated { len: 0 }));
    assert_eq!(decode_frame(&[0]), Err(DecodeError::Truncated { len: 0 }));
    let two = [good.as_slice(), good.as_slice()].concat();
    assert_eq!(decode_frame(&two), Err(DecodeError::CobsInvalid));
    assert_eq!(decode_frame(&[0x42; 100]), Err(DecodeError::Oversize));
}

#[test]
fn errors_have_messages() {
    let e = DecodeError::Crc {
        received: 0x1234,
        computed: 0xabcd,
    };
    assert_eq!(
        e.to_string(),
        "CRC mismatch: frame carries 0x1234, header + body give 0xabcd"
    );
    assert_eq!(
        EncodeError::BufferTooSmall {
            needed: 46,
            available: 3
        }
        .to_string(),
        "output buffer holds 3 bytes, the frame needs 46"
    );
}

/// The worked examples in `docs/protocol.md`. If this fails, update the document.
#[test]
fn worked_examples_in_protocol_md() {
    let (sh, sb) = example_sensor();
    let (ch, cb) = example_command();
    let s = sensor_bytes(&sh, &sb);
    let c = command_bytes(&ch, &cb);
    let mut s_data = bin(&sh);
    s_data.extend(bin(&sb));
    let mut c_data = bin(&ch);
    c_data.extend(bin(&cb));
    println!("sensor header+body: {}", hex(&s_data));
    println!("sensor crc: {:#06x}", CRC16.checksum(&s_data));
    println!("sensor frame: {}", hex(&s));
    println!("command header+body: {}", hex(&c_data));
    println!("command crc: {:#06x}", CRC16.checksum(&c_data));
    println!("command frame: {}", hex(&c));
    assert_eq!(
        hex(&s_data),
        "01 01 e8 03 00 00 40 42 0f 00 00 00 00 00 \
         39 30 00 00 7b e5 ff ff 00 08 00 00 c6 07 00 00 00 20 00 00 03 00 00 00 e6 03 00 00"
    );
    assert_eq!(CRC16.checksum(&s_data), 0x7f4a);
    assert_eq!(
        hex(&s),
        "05 01 01 e8 03 01 04 40 42 0f 01 01 01 01 03 39 30 01 05 7b e5 ff ff 02 08 01 03 \
         c6 07 01 01 02 20 01 02 03 01 01 03 e6 03 01 03 4a 7f 00"
    );
    assert_eq!(
        hex(&c_data),
        "01 02 e7 03 00 00 40 42 0f 00 00 00 00 00 \
         e8 03 00 00 6a ff ff ff a4 01 00 00 03 00 00 00"
    );
    assert_eq!(CRC16.checksum(&c_data), 0x932a);
    assert_eq!(
        hex(&c),
        "05 01 02 e7 03 01 04 40 42 0f 01 01 01 01 03 e8 03 01 07 6a ff ff ff a4 01 01 02 03 \
         01 01 03 2a 93 00"
    );
}
