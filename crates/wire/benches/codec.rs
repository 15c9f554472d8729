//! Encode and decode of one sensor frame and one command frame.
//!
//! `cargo bench -p vsj-wire --bench codec -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use vsj_wire::{Decoder, MAX_FRAME_LEN, encode_command, encode_sensor};

use vsj_wire::examples::{example_command as command, example_sensor as sensor};

/// Decodes `bytes` (one whole frame) with a long-lived decoder, as vsj-io does.
fn decode_one(decoder: &mut Decoder, bytes: &[u8]) -> usize {
    let mut seen = 0u32;
    decoder.push(bytes, |frame| seen = seen.wrapping_add(frame.header().seq));
    black_box(seen) as usize
}

fn codec(c: &mut Criterion) {
    let (sh, sb) = sensor();
    let (ch, cb) = command();
    let mut buf = [0u8; MAX_FRAME_LEN];

    let mut group = c.benchmark_group("sensor");
    let n = encode_sensor(&sh, &sb, &mut buf).expect("encodes");
    let sensor_bytes = buf[..n].to_vec();
    group.throughput(Throughput::Bytes(n as u64));
    group.bench_function("encode", |b| {
        b.iter(|| encode_sensor(black_box(&sh), black_box(&sb), black_box(&mut buf)))
    });
    let mut decoder = Decoder::new();
    group.bench_function("decode", |b| {
        b.iter(|| decode_one(&mut decoder, black_box(&sensor_bytes)))
    });
    assert_eq!(decoder.counters().rejected(), 0);
    group.finish();

    let mut group = c.benchmark_group("command");
    let n = encode_command(&ch, &cb, &mut buf).expect("encodes");
    let command_bytes = buf[..n].to_vec();
    group.throughput(Throughput::Bytes(n as u64));
    group.bench_function("encode", |b| {
        b.iter(|| encode_command(black_box(&ch), black_box(&cb), black_box(&mut buf)))
    });
    let mut decoder = Decoder::new();
    group.bench_function("decode", |b| {
        b.iter(|| decode_one(&mut decoder, black_box(&command_bytes)))
    });
    assert_eq!(decoder.counters().rejected(), 0);
    group.finish();
}

criterion_group!(benches, codec);
criterion_main!(benches);
