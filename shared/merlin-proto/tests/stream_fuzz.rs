//! Seeded property tests of the streaming decoder: random valid streams with
//! garbage inserted, bytes dropped and bytes flipped. Asserts that nothing
//! panics, every intact frame is recovered, nothing unsent is accepted,
//! counters add up, and chunking does not change the result.

use crate::common;

use common::Rng;
use reflex_merlin_proto::*;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Origin {
    Frame(usize),
    Garbage,
}

#[derive(Clone, Copy, Debug)]
struct WireByte {
    value: u8,
    origin: Origin,
    /// Index within its frame's wire bytes; `usize::MAX` once modified.
    index: usize,
}

struct Stream {
    direction: Direction,
    sent: Vec<Frame>,
    wire: Vec<WireByte>,
}

fn build_stream(rng: &mut Rng, max_frames: usize, garbage_p: f64) -> Stream {
    let direction = if rng.chance(0.5) {
        Direction::HostToServo
    } else {
        Direction::ServoToHost
    };
    let start = rng.byte();
    let count = 1 + rng.below(max_frames);
    let mut sent = Vec::with_capacity(count);
    let mut wire = Vec::new();
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    for i in 0..count {
        if rng.chance(garbage_p) {
            push_garbage(rng, &mut wire);
        }
        let frame = Frame {
            seq: start.wrapping_add(i as u8),
            message: rng.message(direction),
        };
        let n = encode(&frame, &mut buf).expect("buffer holds any frame");
        wire.extend(buf[..n].iter().enumerate().map(|(index, &value)| WireByte {
            value,
            origin: Origin::Frame(i),
            index,
        }));
        sent.push(frame);
    }
    if rng.chance(garbage_p) {
        push_garbage(rng, &mut wire);
    }
    Stream {
        direction,
        sent,
        wire,
    }
}

fn garbage_byte(rng: &mut Rng) -> u8 {
    // Extra zeros so that garbage also splits into packets of its own.
    if rng.chance(0.1) { 0 } else { rng.byte() }
}

fn push_garbage(rng: &mut Rng, wire: &mut Vec<WireByte>) {
    for _ in 0..1 + rng.below(24) {
        wire.push(WireByte {
            value: garbage_byte(rng),
            origin: Origin::Garbage,
            index: 0,
        });
    }
}

fn corrupt(rng: &mut Rng, wire: &mut Vec<WireByte>) {
    for _ in 0..1 + rng.below(3) {
        if wire.is_empty() {
            return;
        }
        let at = rng.below(wire.len());
        match rng.below(3) {
            0 => {
                wire.remove(at);
            }
            1 => {
                let flip = 1 + rng.below(255) as u8;
                wire[at].value ^= flip;
                wire[at].index = usize::MAX;
            }
            _ => {
                let value = garbage_byte(rng);
                wire.insert(
                    at,
                    WireByte {
                        value,
                        origin: Origin::Garbage,
                        index: 0,
                    },
                );
            }
        }
    }
}

/// Frames whose wire bytes all arrive unmodified and contiguous.
fn intact_frames(stream: &Stream) -> Vec<bool> {
    let mut next_index = vec![0usize; stream.sent.len()];
    let mut broken = vec![false; stream.sent.len()];
    let mut prev: Option<Origin> = None;
    for byte in &stream.wire {
        if let Origin::Frame(f) = byte.origin {
            let contiguous = next_index[f] == 0 || prev == Some(Origin::Frame(f));
            if byte.index != next_index[f] || !contiguous {
                broken[f] = true;
            }
            next_index[f] += 1;
        }
        prev = Some(byte.origin);
    }
    (0..stream.sent.len())
        .map(|f| {
            !broken[f] && next_index[f] == frame_wire_bytes(stream.sent[f].message.frame_type())
        })
        .collect()
}

fn decode_whole(direction: Direction, bytes: &[u8]) -> (Vec<Event>, DecoderStats, usize) {
    let mut decoder = Decoder::new(direction);
    let events = decoder.feed(bytes).collect();
    (events, *decoder.stats(), decoder.pending_len())
}

fn decode_bytewise(direction: Direction, bytes: &[u8]) -> (Vec<Event>, DecoderStats) {
    let mut decoder = Decoder::new(direction);
    let events = bytes.iter().filter_map(|&b| decoder.push(b)).collect();
    (events, *decoder.stats())
}

fn decode_chunked(rng: &mut Rng, direction: Direction, bytes: &[u8]) -> (Vec<Event>, DecoderStats) {
    let mut decoder = Decoder::new(direction);
    let mut events = Vec::new();
    let mut rest = bytes;
    while !rest.is_empty() {
        let take = (1 + rng.below(64)).min(rest.len());
        let (chunk, tail) = rest.split_at(take);
        events.extend(decoder.feed(chunk));
        rest = tail;
    }
    (events, *decoder.stats())
}

#[derive(Default, Debug)]
struct Tally {
    streams: u64,
    frames_sent: u64,
    intact: u64,
    recovered: u64,
    crc_errors: u64,
    framing_errors: u64,
    false_accepts: u64,
}

/// Checks one stream; returns false if the CRC accepted a frame that was not
/// sent (possible with probability ~2⁻¹⁶ per corrupted packet).
fn check_stream(rng: &mut Rng, stream: &Stream, tally: &mut Tally) -> bool {
    let bytes: Vec<u8> = stream.wire.iter().map(|b| b.value).collect();
    let (events, stats, pending) = decode_whole(stream.direction, &bytes);
    let bytewise = decode_bytewise(stream.direction, &bytes);
    let chunked = decode_chunked(rng, stream.direction, &bytes);
    assert_eq!(bytewise, (events.clone(), stats), "byte-at-a-time differs");
    assert_eq!(chunked, (events.clone(), stats), "chunked differs");

    assert_eq!(stats.bytes, bytes.len() as u64);
    let errors: Vec<&DecodeError> = events.iter().filter_map(|e| e.as_ref().err()).collect();
    assert_eq!(stats.errors(), errors.len() as u64);
    assert_eq!(
        stats.crc_errors,
        errors.iter().filter(|e| e.is_crc()).count() as u64
    );

    let start = stream.sent[0].seq;
    let mut recovered = Vec::new();
    for received in events.iter().filter_map(|e| e.as_ref().ok()) {
        let index = usize::from(received.frame.seq.wrapping_sub(start));
        if stream.sent.get(index) != Some(&received.frame) {
            return false;
        }
        recovered.push((index, received.seq_check));
    }
    assert_eq!(stats.frames, recovered.len() as u64);

    // Recovered frames come in send order with the right sequence verdicts.
    let mut lost = 0u64;
    let mut gaps = 0u64;
    for (k, &(index, check)) in recovered.iter().enumerate() {
        let expected = match k {
            0 => SeqCheck::First,
            _ => {
                let prev = recovered[k - 1].0;
                assert!(index > prev, "frames out of order: {recovered:?}");
                let missing = index - prev - 1;
                lost += missing as u64;
                if missing == 0 {
                    SeqCheck::InOrder
                } else {
                    gaps += 1;
                    SeqCheck::Gap {
                        lost: missing as u8,
                    }
                }
            }
        };
        assert_eq!(check, expected);
    }
    assert_eq!(stats.frames_lost, lost);
    assert_eq!(stats.seq_gaps, gaps);
    assert_eq!(stats.seq_repeats + stats.seq_out_of_order, 0);

    // Every intact frame is recovered, whatever surrounded it.
    let intact = intact_frames(stream);
    for (f, &ok) in intact.iter().enumerate() {
        if ok {
            assert!(
                recovered.iter().any(|&(i, _)| i == f),
                "intact frame {f} lost; events {events:?}"
            );
        }
    }
    // A frame that is missing left its bytes somewhere: in a rejected packet,
    // skipped while joining the stream, or in the packet still open at the end.
    if recovered.len() < stream.sent.len() {
        assert!(stats.errors() > 0 || stats.bytes_skipped > 0 || pending > 0);
    }

    tally.streams += 1;
    tally.frames_sent += stream.sent.len() as u64;
    tally.intact += intact.iter().filter(|&&ok| ok).count() as u64;
    tally.recovered += recovered.len() as u64;
    tally.crc_errors += stats.crc_errors;
    tally.framing_errors += stats.framing_errors;
    true
}

#[test]
fn random_streams_with_garbage_drops_and_flips() {
    let mut rng = Rng::new(0x5EED_0001);
    let mut tally = Tally::default();
    for _ in 0..100_000 {
        let mut stream = build_stream(&mut rng, 8, 0.3);
        if rng.chance(0.5) {
            corrupt(&mut rng, &mut stream.wire);
        }
        if !check_stream(&mut rng, &stream, &mut tally) {
            tally.false_accepts += 1;
        }
    }
    eprintln!("{tally:?}");
    // Expected false accepts over the run: well below one.
    assert!(tally.false_accepts <= 1, "{tally:?}");
    // The run exercised every path.
    assert!(tally.intact < tally.frames_sent, "{tally:?}");
    assert!(
        tally.recovered > tally.intact,
        "delimiter damage alone loses nothing: {tally:?}"
    );
    assert!(
        tally.crc_errors > 1_000 && tally.framing_errors > 1_000,
        "{tally:?}"
    );
}

#[test]
fn pure_random_bytes_never_panic_and_are_all_rejected() {
    let mut rng = Rng::new(0x5EED_0002);
    let mut decoder = Decoder::new(Direction::ServoToHost);
    let mut buf = [0u8; 256];
    let mut accepted = 0u64;
    for _ in 0..20_000 {
        let len = rng.below(buf.len());
        for b in &mut buf[..len] {
            *b = garbage_byte(&mut rng);
        }
        accepted += decoder.feed(&buf[..len]).filter(Result::is_ok).count() as u64;
    }
    assert_eq!(accepted, 0, "random bytes passed as frames");
    assert!(decoder.stats().errors() > 10_000);
}

#[test]
fn garbage_between_frames_costs_exactly_one_error_per_chunk() {
    let mut rng = Rng::new(0x5EED_0003);
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    for _ in 0..5_000 {
        let direction = if rng.chance(0.5) {
            Direction::HostToServo
        } else {
            Direction::ServoToHost
        };
        let mut writer = FrameWriter::new(direction);
        let mut wire = Vec::new();
        let mut chunks = 0u64;
        let frames = 2 + rng.below(8);
        for i in 0..frames {
            // Zero-free garbage forms one packet between two frames' delimiters.
            if i > 0 && rng.chance(0.5) {
                for _ in 0..1 + rng.below(40) {
                    wire.push(1 + rng.below(255) as u8);
                }
                chunks += 1;
            }
            let n = writer
                .encode(&rng.message(direction), &mut buf)
                .expect("fits");
            wire.extend_from_slice(&buf[..n]);
        }
        let mut decoder = Decoder::new(direction);
        let ok = decoder.feed(&wire).filter(Result::is_ok).count();
        let stats = decoder.stats();
        assert_eq!(ok, frames);
        assert_eq!(stats.errors(), chunks);
        assert_eq!(stats.seq_errors(), 0);
    }
}

#[test]
fn one_damaged_frame_costs_one_error_and_one_lost_frame() {
    let mut rng = Rng::new(0x5EED_0004);
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    for case in 0..20_000 {
        let direction = if rng.chance(0.5) {
            Direction::HostToServo
        } else {
            Direction::ServoToHost
        };
        let mut writer = FrameWriter::new(direction);
        let mut frames = Vec::new();
        for _ in 0..3 {
            let n = writer
                .encode(&rng.message(direction), &mut buf)
                .expect("fits");
            frames.push(buf[..n].to_vec());
        }
        let middle = &mut frames[1];
        let inner = 1..middle.len() - 1;
        let truncate = case % 2 == 0;
        if truncate {
            // Cut the middle frame short, keeping its closing delimiter.
            let keep = 1 + rng.below(inner.len() - 1);
            middle.drain(1 + keep..middle.len() - 1);
        } else {
            // Flip one data byte (not a COBS code byte) to another non-zero
            // value: a single-byte error, which CRC-16 always detects.
            let codes = code_positions(middle);
            let candidates: Vec<usize> = inner.filter(|i| !codes.contains(i)).collect();
            let at = candidates[rng.below(candidates.len())];
            let old = middle[at];
            let mut new = old;
            while new == old || new == 0 {
                new = rng.byte();
            }
            middle[at] = new;
        }
        let wire = frames.concat();
        let mut decoder = Decoder::new(direction);
        let ok = decoder.feed(&wire).filter(Result::is_ok).count();
        let stats = *decoder.stats();
        assert_eq!(ok, 2, "case {case}");
        assert_eq!(stats.errors(), 1, "case {case}: {stats:?}");
        if !truncate {
            assert_eq!(stats.crc_errors, 1, "case {case}");
        }
        assert_eq!((stats.seq_gaps, stats.frames_lost), (1, 1), "case {case}");
    }
}

/// Positions of COBS code bytes within one frame's wire bytes.
fn code_positions(wire: &[u8]) -> Vec<usize> {
    let mut positions = Vec::new();
    let mut at = 1;
    while at < wire.len() - 1 {
        positions.push(at);
        at += usize::from(wire[at]);
    }
    positions
}
