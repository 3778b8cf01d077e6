//! Cost of one link cycle's protocol work: encode a frame, decode a frame.

use criterion::{Criterion, criterion_group, criterion_main};
use reflex_merlin_proto::*;
use std::hint::black_box;

fn state() -> Message {
    Message::JointState(JointState {
        servo_tick: 123_456,
        status: ServoStatus::default().with(ServoStatus::ENABLED, true),
        ack_seq: 9,
        positions: [12_732, -400_000, 0, 65_536, -1, 300_001],
    })
}

fn codec(c: &mut Criterion) {
    let mut writer = FrameWriter::new(Direction::ServoToHost);
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    c.bench_function("encode JointState", |b| {
        b.iter(|| writer.encode(black_box(&state()), &mut buf))
    });

    let n = FrameWriter::new(Direction::ServoToHost)
        .encode(&state(), &mut buf)
        .unwrap_or(0);
    let wire = buf;
    let mut decoder = Decoder::new(Direction::ServoToHost);
    c.bench_function("decode JointState (41 bytes)", |b| {
        b.iter(|| decoder.feed(black_box(&wire[..n])).count())
    });

    let mut one = Decoder::new(Direction::ServoToHost);
    c.bench_function("decode JointState byte at a time", |b| {
        b.iter(|| {
            let mut events = 0;
            for &byte in black_box(&wire[..n]) {
                events += usize::from(one.push(byte).is_some());
            }
            events
        })
    });
}

criterion_group!(benches, codec);
criterion_main!(benches);
