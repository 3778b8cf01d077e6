//! Round trips of every frame type, wire sizes, and refusal of bad frames.

use crate::common;

use common::{Rng, wire_from_body};
use reflex_merlin_proto::*;
use reflex_status::MERLIN_JOINTS;

fn decode_all(direction: Direction, bytes: &[u8]) -> (Vec<Event>, DecoderStats) {
    let mut decoder = Decoder::new(direction);
    let events: Vec<Event> = decoder.feed(bytes).collect();
    (events, *decoder.stats())
}

fn samples() -> Vec<Message> {
    vec![
        Message::JointTargets(JointTargets {
            flags: TargetFlags::empty()
                .with(TargetFlags::ENABLE, true)
                .with(TargetFlags::RESET_FAULTS, true),
            targets: [0, -1, i32::MAX, i32::MIN, 12_732, -400_000],
        }),
        Message::JointTargets(JointTargets::default()),
        Message::HostHeartbeat(Heartbeat::new(&EncoderScale::DEFAULT, 4_000, 123_456)),
        Message::JointState(JointState {
            servo_tick: u32::MAX,
            status: ServoStatus::default()
                .with(ServoStatus::ENABLED, true)
                .with(ServoStatus::TRACKING, true)
                .with(ServoStatus::HAS_COMMAND, true)
                .with_at_limit(4, true)
                .with_joint_fault(0, true),
            ack_seq: 255,
            positions: [1, 2, 3, -4, 0, 0x0100_0000],
        }),
        Message::JointState(JointState {
            status: ServoStatus::from_bits(ServoStatus::ALL).expect("all defined bits"),
            ..JointState::default()
        }),
        Message::ServoHeartbeat(Heartbeat::new(&EncoderScale::DEFAULT, 1_000, 0)),
        Message::Fault(Fault {
            code: FaultCode::FOLLOWING_ERROR,
            joint: Some(5),
            servo_tick: 42,
            value: -9_000,
        }),
        Message::Fault(Fault {
            code: FaultCode(200),
            joint: None,
            servo_tick: 0,
            value: 0,
        }),
    ]
}

#[test]
fn every_frame_type_round_trips_with_its_documented_size() {
    let messages = samples();
    for t in FrameType::ALL {
        assert!(
            messages.iter().any(|m| m.frame_type() == t),
            "no sample for {t}"
        );
    }
    for (i, message) in messages.iter().enumerate() {
        let frame = Frame {
            seq: (i as u8).wrapping_mul(37),
            message: *message,
        };
        let mut buf = [0xAAu8; MAX_FRAME_WIRE_BYTES];
        let n = encode(&frame, &mut buf).expect("buffer holds any frame");
        assert_eq!(n, frame_wire_bytes(message.frame_type()));
        assert_eq!(buf[0], 0);
        assert_eq!(buf[n - 1], 0);
        assert!(buf[1..n - 1].iter().all(|&b| b != 0));
        let (events, stats) = decode_all(message.frame_type().direction(), &buf[..n]);
        assert_eq!(
            events,
            vec![Ok(Received {
                frame,
                seq_check: SeqCheck::First
            })]
        );
        assert_eq!(stats.frames, 1);
        assert_eq!(stats.errors(), 0);
    }
}

#[test]
fn documented_wire_sizes() {
    assert_eq!(frame_wire_bytes(FrameType::JointTargets), 33);
    assert_eq!(frame_wire_bytes(FrameType::JointState), 41);
    assert_eq!(frame_wire_bytes(FrameType::HostHeartbeat), 19);
    assert_eq!(frame_wire_bytes(FrameType::ServoHeartbeat), 19);
    assert_eq!(frame_wire_bytes(FrameType::Fault), 18);
    assert_eq!(MAX_FRAME_WIRE_BYTES, 41);
    assert_eq!(MAX_BODY_LEN, 38);
}

#[test]
fn known_byte_layout_of_a_joint_targets_frame() {
    // flags = ENABLE, targets 1, 0, 0, 0, 0, -1; seq 7.
    let frame = Frame {
        seq: 7,
        message: Message::JointTargets(JointTargets {
            flags: TargetFlags::empty().with(TargetFlags::ENABLE, true),
            targets: [1, 0, 0, 0, 0, -1],
        }),
    };
    let mut body = vec![0x01, 7, 25, 0x01, 1, 0, 0, 0];
    body.extend_from_slice(&[0; 16]);
    body.extend_from_slice(&[0xFF; 4]);
    let expected = wire_from_body(&body);
    let mut buf = [0u8; 64];
    let n = encode(&frame, &mut buf).expect("fits");
    assert_eq!(&buf[..n], &expected[..]);
    // The worked example in docs/merlin-link.md.
    let documented: [u8; 33] = [
        0x00, 0x06, 0x01, 0x07, 0x19, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01,
        0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x01, 0x07, 0xFF, 0xFF, 0xFF, 0xFF,
        0xD7, 0xF1, 0x00,
    ];
    assert_eq!(&buf[..n], &documented[..]);
}

#[test]
fn short_buffers_are_refused_without_panicking() {
    let frame = Frame {
        seq: 0,
        message: samples()[3],
    };
    let needed = frame_wire_bytes(FrameType::JointState);
    for len in 0..needed {
        let mut buf = vec![0u8; len];
        assert_eq!(
            encode(&frame, &mut buf),
            Err(EncodeError::BufferTooSmall {
                needed,
                available: len
            })
        );
    }
}

#[test]
fn invalid_fields_are_refused_on_encode() {
    let frame = Frame {
        seq: 0,
        message: Message::Fault(Fault {
            joint: Some(6),
            ..Fault::default()
        }),
    };
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    assert!(matches!(
        encode(&frame, &mut buf),
        Err(EncodeError::InvalidField { field: "joint", .. })
    ));
    assert!(matches!(
        encode_raw(0x01, 0, &[0u8; MAX_RAW_PAYLOAD_LEN + 1], &mut [0u8; 300]),
        Err(EncodeError::PayloadTooLong { .. })
    ));
}

#[test]
fn writer_stamps_wrapping_sequence_and_refuses_the_other_direction() {
    let mut writer = FrameWriter::new(Direction::HostToServo);
    let mut decoder = Decoder::new(Direction::HostToServo);
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let targets = Message::JointTargets(JointTargets::default());
    let state = Message::JointState(JointState::default());
    let err = writer.encode(&state, &mut buf).unwrap_err();
    assert_eq!(
        err,
        EncodeError::WrongDirection {
            frame_type: FrameType::JointState,
            writer: Direction::HostToServo
        }
    );
    assert_eq!(writer.next_seq(), 0, "a refused frame uses no seq");
    for i in 0..300u32 {
        let n = writer.encode(&targets, &mut buf).expect("fits");
        let events: Vec<_> = decoder.feed(&buf[..n]).collect();
        let expected = if i == 0 {
            SeqCheck::First
        } else {
            SeqCheck::InOrder
        };
        assert_eq!(events.len(), 1);
        let received = events[0].expect("valid frame");
        assert_eq!(received.frame.seq, i as u8);
        assert_eq!(received.seq_check, expected);
    }
    assert_eq!(decoder.stats().seq_errors(), 0);
}

#[test]
fn a_looped_back_frame_is_a_framing_error() {
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let n = encode(
        &Frame {
            seq: 3,
            message: Message::JointTargets(JointTargets::default()),
        },
        &mut buf,
    )
    .expect("fits");
    let (events, stats) = decode_all(Direction::ServoToHost, &buf[..n]);
    assert_eq!(
        events,
        vec![Err(DecodeError::WrongDirection {
            frame_type: FrameType::JointTargets,
            seq: 3
        })]
    );
    assert_eq!(
        (stats.framing_errors, stats.crc_errors, stats.frames),
        (1, 0, 0)
    );
}

#[test]
fn well_formed_but_meaningless_frames_are_refused_by_name() {
    let mut buf = [0u8; 300];
    let cases: Vec<(Vec<u8>, Direction, DecodeError)> = vec![
        (
            {
                let n = encode_raw(0x7E, 9, &[1, 2, 3], &mut buf).expect("fits");
                buf[..n].to_vec()
            },
            Direction::HostToServo,
            DecodeError::UnknownType {
                type_code: 0x7E,
                seq: 9,
            },
        ),
        (
            {
                let n = encode_raw(0x81, 4, &[5u8; 32], &mut buf).expect("fits");
                buf[..n].to_vec()
            },
            Direction::ServoToHost,
            DecodeError::PayloadLength {
                frame_type: FrameType::JointState,
                seq: 4,
                len: 32,
                expected: 33,
            },
        ),
        (
            {
                let mut payload = [0u8; 25];
                payload[0] = 0x08;
                let n = encode_raw(0x01, 1, &payload, &mut buf).expect("fits");
                buf[..n].to_vec()
            },
            Direction::HostToServo,
            DecodeError::BadField {
                frame_type: FrameType::JointTargets,
                seq: 1,
                field: "flags",
                value: 8,
            },
        ),
        (
            {
                let payload = [3u8, 6, 0, 0, 0, 0, 0, 0, 0, 0];
                let n = encode_raw(0x83, 2, &payload, &mut buf).expect("fits");
                buf[..n].to_vec()
            },
            Direction::ServoToHost,
            DecodeError::BadField {
                frame_type: FrameType::Fault,
                seq: 2,
                field: "joint",
                value: 6,
            },
        ),
        (
            {
                let mut payload = [0u8; 33];
                payload[7] = 0x80; // status bit 31
                let n = encode_raw(0x81, 2, &payload, &mut buf).expect("fits");
                buf[..n].to_vec()
            },
            Direction::ServoToHost,
            DecodeError::BadField {
                frame_type: FrameType::JointState,
                seq: 2,
                field: "status",
                value: 0x8000_0000,
            },
        ),
        (
            // len field says 24, 25 payload bytes follow, CRC correct.
            wire_from_body(&[&[0x01u8, 0, 24][..], &[0u8; 25][..]].concat()),
            Direction::HostToServo,
            DecodeError::LengthField {
                type_code: 0x01,
                seq: 0,
                field: 24,
                actual: 25,
            },
        ),
        (
            wire_from_body(&[0x01, 0]),
            Direction::HostToServo,
            DecodeError::TooShort { len: 4 },
        ),
        (
            vec![0, 0x05, 1, 2, 0],
            Direction::HostToServo,
            DecodeError::Stuffing { encoded_len: 3 },
        ),
        (
            [&[0u8][..], &[0x11u8; 60][..], &[0u8][..]].concat(),
            Direction::HostToServo,
            DecodeError::TooLong { encoded_len: 60 },
        ),
    ];
    for (wire, direction, expected) in cases {
        let (events, stats) = decode_all(direction, &wire);
        assert_eq!(events, vec![Err(expected)], "wire {wire:02x?}");
        assert_eq!(stats.framing_errors, 1);
        assert_eq!(stats.crc_errors, 0);
        assert!(!expected.to_string().is_empty());
    }
}

#[test]
fn crc_error_names_the_frame() {
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let n = encode(
        &Frame {
            seq: 77,
            message: Message::JointTargets(JointTargets {
                flags: TargetFlags::empty(),
                targets: [0x0101_0101; 6],
            }),
        },
        &mut buf,
    )
    .expect("fits");
    buf[10] ^= 0x40; // a payload byte; 0x01 ^ 0x40 is not a delimiter
    let (events, stats) = decode_all(Direction::HostToServo, &buf[..n]);
    match events.as_slice() {
        [
            Err(
                e @ DecodeError::Crc {
                    type_code: 0x01,
                    seq: 77,
                    ..
                },
            ),
        ] => {
            assert!(e.to_string().contains("seq 77"), "{e}");
        }
        other => panic!("expected one CRC error, got {other:?}"),
    }
    assert_eq!((stats.crc_errors, stats.framing_errors), (1, 0));
}

#[test]
fn sequence_gaps_repeats_and_restarts_are_classified() {
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let mut wire = Vec::new();
    let seqs = [250u8, 251, 252, 255, 0, 1, 1, 100, 30, 31];
    for seq in seqs {
        let n = encode(
            &Frame {
                seq,
                message: Message::ServoHeartbeat(Heartbeat::default()),
            },
            &mut buf,
        )
        .expect("fits");
        wire.extend_from_slice(&buf[..n]);
    }
    let (events, stats) = decode_all(Direction::ServoToHost, &wire);
    let checks: Vec<SeqCheck> = events
        .iter()
        .map(|e| e.expect("valid frames").seq_check)
        .collect();
    assert_eq!(
        checks,
        vec![
            SeqCheck::First,
            SeqCheck::InOrder,
            SeqCheck::InOrder,
            SeqCheck::Gap { lost: 2 },
            SeqCheck::InOrder,
            SeqCheck::InOrder,
            SeqCheck::Repeat,
            SeqCheck::Gap { lost: 98 },
            SeqCheck::OutOfOrder,
            SeqCheck::InOrder,
        ]
    );
    assert_eq!(stats.seq_gaps, 2);
    assert_eq!(stats.frames_lost, 100);
    assert_eq!(stats.seq_repeats, 1);
    assert_eq!(stats.seq_out_of_order, 1);
    assert_eq!(stats.frames, 10);

    // reset forgets the sequence but keeps the counters.
    let mut decoder = Decoder::new(Direction::ServoToHost);
    let _ = decoder.feed(&wire).count();
    decoder.reset();
    let first: Vec<_> = decoder
        .feed(&wire[..frame_wire_bytes(FrameType::ServoHeartbeat)])
        .collect();
    assert_eq!(first[0].expect("valid").seq_check, SeqCheck::First);
    assert_eq!(decoder.stats().frames, 11);
}

#[test]
fn joining_mid_frame_skips_without_counting_an_error() {
    let mut rng = Rng::new(5);
    let mut writer = FrameWriter::new(Direction::ServoToHost);
    let mut wire = Vec::new();
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    for _ in 0..3 {
        let n = writer
            .encode(&rng.message(Direction::ServoToHost), &mut buf)
            .expect("fits");
        wire.extend_from_slice(&buf[..n]);
    }
    let first_len = wire
        .iter()
        .skip(1)
        .position(|&b| b == 0)
        .expect("delimiter")
        + 2;
    // Start 5 bytes into frame 0: its rest is skipped, frames 1 and 2 decode.
    let (events, stats) = decode_all(Direction::ServoToHost, &wire[5..]);
    assert_eq!(events.len(), 2);
    assert!(events.iter().all(Result::is_ok));
    assert_eq!(stats.bytes_skipped, (first_len - 1 - 5) as u64);
    assert_eq!(stats.errors(), 0);
}

#[test]
fn dropping_the_feed_iterator_still_feeds_every_byte() {
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let mut writer = FrameWriter::new(Direction::HostToServo);
    let mut wire = Vec::new();
    for _ in 0..4 {
        let n = writer
            .encode(&Message::JointTargets(JointTargets::default()), &mut buf)
            .expect("fits");
        wire.extend_from_slice(&buf[..n]);
    }
    let mut decoder = Decoder::new(Direction::HostToServo);
    let mut feed = decoder.feed(&wire);
    assert!(feed.next().is_some());
    assert!(feed.remaining() > 0);
    drop(feed);
    assert_eq!(decoder.stats().frames, 4);
    assert_eq!(decoder.stats().bytes, wire.len() as u64);
}

#[test]
fn heartbeat_handshake_detects_version_and_scale_mismatch() {
    let scale = EncoderScale::DEFAULT;
    let ok = Heartbeat::new(&scale, 1_000, 5);
    assert_eq!(ok.check(&scale), Ok(()));
    let old = Heartbeat {
        protocol_version: 0,
        ..ok
    };
    assert_eq!(
        old.check(&scale),
        Err(HandshakeError::ProtocolVersion { peer: 0 })
    );
    let other = EncoderScale::new([1000; MERLIN_JOINTS]).expect("valid scale");
    assert!(matches!(
        Heartbeat::new(&other, 1_000, 5).check(&scale),
        Err(HandshakeError::ScaleMismatch { .. })
    ));
}

#[test]
fn link_rate_arithmetic() {
    // 41-byte JointState × 10 bits = 410 bits; 115200 / 410 = 280.98 Hz at 100 %.
    let full = max_frame_rate(115_200, &CYCLE_SERVO_TO_HOST);
    assert!((full - 115_200.0 / 410.0).abs() < 1e-9);
    assert!((max_frame_rate(115_200, &CYCLE_HOST_TO_SERVO) - 115_200.0 / 330.0).abs() < 1e-9);
    assert!(
        (max_frame_rate(115_200, &[FrameType::JointState, FrameType::Fault]) - 115_200.0 / 590.0)
            .abs()
            < 1e-9
    );
    assert_eq!(max_frame_rate(0, &CYCLE_SERVO_TO_HOST), 0.0);

    let budget = check_link_rate(115_200, 250.0).expect("250 Hz fits 115200 baud");
    assert!((budget.load - 250.0 * 410.0 / 115_200.0).abs() < 1e-12);
    assert!((budget.max_rate_hz - 0.9 * 115_200.0 / 410.0).abs() < 1e-9);
    assert_eq!(
        (budget.servo_to_host_bytes, budget.host_to_servo_bytes),
        (41, 33)
    );

    let err = check_link_rate(115_200, 300.0).unwrap_err();
    assert!(matches!(err, LinkRateError::TooFast { .. }));
    let text = err.to_string();
    assert!(
        text.contains("300.0 Hz") && text.contains("115200") && text.contains("252.9"),
        "{text}"
    );
    assert!(check_link_rate(57_600, 250.0).is_err());
    assert!(check_link_rate(230_400, 500.0).is_ok());
    assert_eq!(check_link_rate(0, 250.0), Err(LinkRateError::ZeroBaud));
    assert!(matches!(
        check_link_rate(115_200, f64::NAN),
        Err(LinkRateError::BadRate { .. })
    ));
    assert!(check_link_rate(115_200, -1.0).is_err());

    // 410 bits at 115200 baud = 3.559027.. ms, rounded up to the ns.
    assert_eq!(
        frame_time(FrameType::JointState, 115_200),
        std::time::Duration::from_nanos(3_559_028)
    );
    assert_eq!(
        wire_time(1, 9_600),
        std::time::Duration::from_nanos(1_041_667)
    );
    assert_eq!(wire_time(1, 0), std::time::Duration::MAX);
}
