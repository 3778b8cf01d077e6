//! Encoding and decoding allocate nothing: a counting global allocator proves it.

use reflex_merlin_proto::*;
use reflex_status::MERLIN_JOINTS;
use reflex_test_kit::alloc::allocations;

#[test]
fn encode_and_decode_do_not_allocate() {
    let mut host = FrameWriter::new(Direction::HostToServo);
    let mut servo = FrameWriter::new(Direction::ServoToHost);
    let mut at_servo = Decoder::new(Direction::HostToServo);
    let mut at_host = Decoder::new(Direction::ServoToHost);
    let mut buf = [0u8; MAX_FRAME_WIRE_BYTES];
    let garbage = [0x13u8, 0x00, 0xFF, 0x42, 0x00];
    let before = allocations();
    let mut frames = 0u32;
    for i in 0..1_000i32 {
        let targets = Message::JointTargets(JointTargets {
            flags: TargetFlags::empty().with(TargetFlags::ENABLE, true),
            targets: [i, -i, 0, i << 8, 7, i32::MAX - i],
        });
        let n = host.encode(&targets, &mut buf).unwrap_or(0);
        frames += at_servo.feed(&buf[..n]).filter(Result::is_ok).count() as u32;
        let state = Message::JointState(JointState {
            servo_tick: i as u32,
            positions: [i; MERLIN_JOINTS],
            ..JointState::default()
        });
        let n = servo.encode(&state, &mut buf).unwrap_or(0);
        frames += at_host.feed(&garbage).filter(Result::is_ok).count() as u32;
        frames += at_host.feed(&buf[..n]).filter(Result::is_ok).count() as u32;
    }
    let after = allocations();
    assert_eq!(frames, 2_000);
    assert_eq!(after - before, 0, "the frame path allocated");
    // Each garbage chunk is two bad packets, except the first, whose first
    // packet is skipped while the decoder joins the stream.
    assert_eq!(at_host.stats().errors(), 2 * 1_000 - 1);
    assert_eq!(at_host.stats().bytes_skipped, 1);
}
