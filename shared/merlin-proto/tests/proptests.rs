//! Property tests (proptest, a fixed number of cases from a fixed seed; see
//! `reflex_test_kit::mutate::proptest_seed`) of the frame decoder and the
//! link config parser: arbitrary byte streams and damaged valid streams never
//! panic, the decoder consumes every byte with bounded work, every rejection
//! is one named `DecodeError`, valid frames round-trip and are recovered
//! after garbage; a damaged `merlin-link.toml` is refused by an error naming
//! the file and the key or line. `cargo +nightly fuzz run merlin_frame` runs
//! the decoder property longer (docs/testing.md).

use std::path::Path;

use proptest::prelude::*;
use reflex_merlin_proto::*;
use reflex_status::MERLIN_JOINTS;
use reflex_test_kit::mutate::{self, Edit, Rejection, proptest_config as config};

fn flags() -> impl Strategy<Value = TargetFlags> {
    any::<u8>().prop_map(|b| TargetFlags::from_bits(b & TargetFlags::ALL).expect("masked"))
}

fn status() -> impl Strategy<Value = ServoStatus> {
    any::<u32>().prop_map(|b| ServoStatus::from_bits(b & ServoStatus::ALL).expect("masked"))
}

fn heartbeat() -> impl Strategy<Value = Heartbeat> {
    (any::<u8>(), any::<u32>(), any::<u32>(), any::<u16>()).prop_map(
        |(protocol_version, period_us, uptime_ms, scale_fingerprint)| Heartbeat {
            protocol_version,
            period_us,
            uptime_ms,
            scale_fingerprint,
        },
    )
}

/// Joint values with many zero bytes (COBS blocks) as well as arbitrary ones.
fn joints() -> impl Strategy<Value = [i32; MERLIN_JOINTS]> {
    let value = prop_oneof![
        any::<i32>(),
        -1000..1000i32,
        Just(0),
        any::<i32>().prop_map(|v| v & 0x00FF_00FF),
    ];
    proptest::array::uniform6(value)
}

fn message(direction: Direction) -> BoxedStrategy<Message> {
    match direction {
        Direction::HostToServo => prop_oneof![
            3 => (flags(), joints())
                .prop_map(|(flags, targets)| Message::JointTargets(JointTargets { flags, targets })),
            1 => heartbeat().prop_map(Message::HostHeartbeat),
        ]
        .boxed(),
        Direction::ServoToHost => prop_oneof![
            3 => (any::<u32>(), status(), any::<u8>(), joints()).prop_map(
                |(servo_tick, status, ack_seq, positions)| Message::JointState(JointState {
                    servo_tick,
                    status,
                    ack_seq,
                    positions,
                })
            ),
            1 => heartbeat().prop_map(Message::ServoHeartbeat),
            1 => (any::<u8>(), proptest::option::of(0..MERLIN_JOINTS as u8), any::<u32>(), any::<i32>())
                .prop_map(|(code, joint, servo_tick, value)| Message::Fault(Fault {
                    code: FaultCode(code),
                    joint,
                    servo_tick,
                    value,
                })),
        ]
        .boxed(),
    }
}

fn direction() -> impl Strategy<Value = Direction> {
    prop_oneof![Just(Direction::HostToServo), Just(Direction::ServoToHost)]
}

/// A direction and 1..=8 frames of it with consecutive seqs.
fn frames() -> impl Strategy<Value = (Direction, Vec<Frame>)> {
    (direction(), any::<u8>()).prop_flat_map(|(direction, start)| {
        proptest::collection::vec(message(direction), 1..=8).prop_map(move |messages| {
            let frames = messages
                .into_iter()
                .enumerate()
                .map(|(i, message)| Frame {
                    seq: start.wrapping_add(i as u8),
                    message,
                })
                .collect();
            (direction, frames)
        })
    })
}

fn wire(frame: &Frame) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let n = encode(frame, &mut buf).expect("a valid frame fits the largest buffer");
    buf[..n].to_vec()
}

/// The variant of a rejection, by name: the match is exhaustive, so a new
/// variant must be named here (and counted) before this compiles.
fn variant(e: &DecodeError) -> &'static str {
    match e {
        DecodeError::Stuffing { .. } => "Stuffing",
        DecodeError::TooShort { .. } => "TooShort",
        DecodeError::TooLong { .. } => "TooLong",
        DecodeError::Crc { .. } => "Crc",
        DecodeError::LengthField { .. } => "LengthField",
        DecodeError::UnknownType { .. } => "UnknownType",
        DecodeError::WrongDirection { .. } => "WrongDirection",
        DecodeError::PayloadLength { .. } => "PayloadLength",
        DecodeError::BadField { .. } => "BadField",
    }
}

/// Everything one decode of `bytes` in `chunks` produced.
#[derive(Debug, PartialEq)]
struct Outcome {
    events: Vec<Event>,
    stats: DecoderStats,
    pending: usize,
}

/// Feeds `bytes` in chunks of the given sizes (cycled; 0 = the rest) and
/// checks the decoder's progress on the way: every event costs at least one
/// byte of the chunk, a chunk yields at most one event per 0x00 in it, and
/// every byte is counted.
fn decode(direction: Direction, bytes: &[u8], chunks: &[usize]) -> Result<Outcome, TestCaseError> {
    let mut decoder = Decoder::new(direction);
    let mut events = Vec::new();
    let mut rest = bytes;
    let mut sizes = chunks.iter().cycle();
    while !rest.is_empty() {
        let size = match sizes.next() {
            Some(&s) if s > 0 => s.min(rest.len()),
            _ => rest.len(),
        };
        let (chunk, tail) = rest.split_at(size);
        rest = tail;
        let mut feed = decoder.feed(chunk);
        let mut before = feed.remaining();
        let mut yielded = 0;
        while let Some(event) = feed.next() {
            let after = feed.remaining();
            prop_assert!(after < before, "an event without consuming a byte");
            before = after;
            yielded += 1;
            events.push(event);
        }
        prop_assert_eq!(feed.remaining(), 0);
        let zeros = chunk.iter().filter(|&&b| b == 0).count();
        prop_assert!(
            yielded <= zeros,
            "{} events from {} delimiters",
            yielded,
            zeros
        );
    }
    let stats = *decoder.stats();
    prop_assert_eq!(stats.bytes, bytes.len() as u64);
    let pending = decoder.pending_len();
    let since_delimiter = bytes.iter().rev().take_while(|&&b| b != 0).count();
    prop_assert!(pending <= since_delimiter);
    // Every rejection is counted once, as a CRC or a framing error.
    let errors: Vec<&DecodeError> = events.iter().filter_map(|e| e.as_ref().err()).collect();
    prop_assert_eq!(stats.errors(), errors.len() as u64);
    prop_assert_eq!(
        stats.crc_errors,
        errors.iter().filter(|e| variant(e) == "Crc").count() as u64
    );
    for e in &errors {
        prop_assert!(
            !e.to_string().is_empty(),
            "{} without a message",
            variant(e)
        );
    }
    prop_assert_eq!(stats.frames, (events.len() - errors.len()) as u64);
    Ok(Outcome {
        events,
        stats,
        pending,
    })
}

fn accepted(outcome: &Outcome) -> Vec<Frame> {
    outcome
        .events
        .iter()
        .filter_map(|e| e.as_ref().ok().map(|r| r.frame))
        .collect()
}

/// Whether `sub` appears in `all` in order (not necessarily adjacent).
fn is_subsequence(sub: &[Frame], all: &[Frame]) -> bool {
    let mut rest = all.iter();
    sub.iter().all(|f| rest.any(|g| g == f))
}

/// One kind of damage to one frame's wire bytes.
#[derive(Clone, Copy, Debug)]
enum Damage {
    /// XOR of a byte with a non-zero mask.
    Flip { at: usize, mask: u8 },
    /// The frame cut short after `keep` bytes, at least its opening
    /// delimiter and one more (a frame cut to its delimiter alone is no
    /// longer there to be detected).
    Truncate { keep: usize },
    /// One byte removed.
    Drop { at: usize },
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        (any::<usize>(), 1..=255u8).prop_map(|(at, mask)| Damage::Flip { at, mask }),
        any::<usize>().prop_map(|keep| Damage::Truncate { keep }),
        any::<usize>().prop_map(|at| Damage::Drop { at }),
    ]
}

fn apply(damage: Damage, bytes: &mut Vec<u8>) {
    let n = bytes.len();
    match damage {
        Damage::Flip { at, mask } => bytes[at % n] ^= mask,
        Damage::Truncate { keep } => bytes.truncate(2 + keep % (n - 2)),
        Damage::Drop { at } => {
            bytes.remove(at % n);
        }
    }
}

proptest! {
    #![proptest_config(config(4096))]

    /// Any bytes in any chunking: no panic, bounded progress, each
    /// rejection named and counted, and the chunking changes nothing.
    #[test]
    fn arbitrary_bytes_never_panic_and_always_progress(
        direction in direction(),
        bytes in prop_oneof![
            proptest::collection::vec(any::<u8>(), 0..1024),
            // Sparse zeros: long packets, past any frame's length.
            proptest::collection::vec(prop_oneof![15 => 1..=255u8, 1 => Just(0u8)], 0..1024),
        ],
        chunks in proptest::collection::vec(0..80usize, 1..8),
    ) {
        let whole = decode(direction, &bytes, &[0])?;
        let chunked = decode(direction, &bytes, &chunks)?;
        let bytewise = decode(direction, &bytes, &[1])?;
        prop_assert_eq!(&chunked, &whole);
        prop_assert_eq!(&bytewise, &whole);
    }

    /// encode → decode is the identity, one event per frame, of the
    /// announced wire length.
    #[test]
    fn valid_frames_round_trip((direction, frames) in frames()) {
        let mut bytes = Vec::new();
        for frame in &frames {
            let w = wire(frame);
            prop_assert_eq!(w.len(), frame_wire_bytes(frame.message.frame_type()));
            bytes.extend(w);
        }
        let outcome = decode(direction, &bytes, &[0])?;
        prop_assert_eq!(accepted(&outcome), frames.clone());
        prop_assert_eq!(outcome.stats.errors() + outcome.stats.seq_errors(), 0);
        prop_assert_eq!(outcome.pending, 0);
        // The other end refuses every one of them as travelling the wrong way.
        let crossed = decode(direction.reverse(), &bytes, &[0])?;
        prop_assert!(accepted(&crossed).is_empty());
        prop_assert_eq!(crossed.stats.framing_errors, frames.len() as u64);
    }

    /// Garbage before, between and after the frames costs the garbage only:
    /// every frame is recovered, in order.
    #[test]
    fn frames_are_recovered_after_garbage(
        (direction, frames) in frames(),
        garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..64), 9),
        chunks in proptest::collection::vec(0..80usize, 1..8),
    ) {
        let mut bytes = Vec::new();
        for (frame, junk) in frames.iter().zip(&garbage) {
            bytes.extend(junk);
            bytes.extend(wire(frame));
        }
        bytes.extend(&garbage[8]);
        let outcome = decode(direction, &bytes, &chunks)?;
        let got = accepted(&outcome);
        prop_assert!(is_subsequence(&frames, &got), "sent {:?}, accepted {:?}", frames, got);
        // The decoder never made up a frame from garbage here (each extra one
        // would need a CRC match and a valid header: far below one in 10⁶).
        prop_assert_eq!(got.len(), frames.len());
    }

    /// One frame bit-flipped, cut short or missing a byte: the others are all
    /// recovered, nothing that was not sent is accepted, and the damaged
    /// frame is either refused (a named error, a skipped or pending packet)
    /// or, when only a delimiter was lost, recovered intact.
    #[test]
    fn one_damaged_frame_costs_that_frame_only(
        (direction, frames) in frames(),
        victim in any::<usize>(),
        damage in damage(),
        garbage in proptest::collection::vec(1..=255u8, 0..16),
    ) {
        let victim = victim % frames.len();
        let mut bytes = Vec::new();
        for (i, frame) in frames.iter().enumerate() {
            let mut w = wire(frame);
            if i == victim {
                apply(damage, &mut w);
                // Zero-free garbage right after it: the damage is not always
                // mended by the next frame's opening delimiter.
                w.extend(&garbage);
            }
            bytes.extend(w);
        }
        let outcome = decode(direction, &bytes, &[0])?;
        let got = accepted(&outcome);
        let others: Vec<Frame> = frames
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != victim)
            .map(|(_, f)| *f)
            .collect();
        prop_assert!(is_subsequence(&others, &got), "sent {:?}, accepted {:?}", frames, got);
        prop_assert!(is_subsequence(&got, &frames), "accepted {:?} not sent {:?}", got, frames);
        if got.len() < frames.len() {
            prop_assert!(
                outcome.stats.errors() > 0 || outcome.stats.bytes_skipped > 0 || outcome.pending > 0,
                "a frame vanished without trace: {:?}", outcome
            );
        }
    }
}

fn shipped_link() -> (String, &'static Path) {
    let (text, _) = reflex_test_kit::repo::read("config/merlin-link.toml");
    (text, Path::new("config/merlin-link.toml"))
}

fn check_link(
    text: &str,
    file: &Path,
    mutant: Option<&mutate::Mutant>,
) -> Result<(), TestCaseError> {
    let result = LinkConfig::from_toml_str(text, &file.display().to_string());
    let display = result
        .as_ref()
        .err()
        .map(ToString::to_string)
        .unwrap_or_default();
    let rejection = result.as_ref().err().map(|e| Rejection {
        file: &e.file,
        key: &e.key,
        line: e.line,
        message: &e.message,
        display: &display,
    });
    mutate::check_rejection(file, text, mutant, &[], rejection).map_err(TestCaseError::fail)
}

proptest! {
    #![proptest_config(config(1024))]

    /// The shipped `merlin-link.toml` with one edit: parsed, or refused by an
    /// error naming the file and key or line (at the edit, where the edit
    /// cannot be valid).
    #[test]
    fn damaged_link_configs_are_refused_by_key_and_line(
        edit in proptest::sample::select(Edit::ALL.to_vec()),
        pick in any::<usize>(),
    ) {
        let (text, file) = shipped_link();
        if let Some(m) = mutate::mutate(&text, edit, pick) {
            check_link(&m.text, file, Some(&m))?;
        }
    }

    /// TOML-like text from the file's own words.
    #[test]
    fn tomlish_link_configs_never_panic(picks in proptest::collection::vec(any::<usize>(), 0..48)) {
        let (text, file) = shipped_link();
        let text = mutate::tomlish(&mutate::vocabulary(&text), &picks);
        check_link(&text, file, None)?;
    }
}
