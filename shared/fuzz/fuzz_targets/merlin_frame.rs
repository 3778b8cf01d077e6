//! The Merlin frame decoder on arbitrary bytes in arbitrary chunks: never a
//! panic; every event costs at least one byte and a chunk yields at most one
//! event per 0x00; every byte and every rejection is counted; the chunking
//! changes nothing; every accepted frame re-encodes to bytes that decode to
//! itself.
#![no_main]

use libfuzzer_sys::fuzz_target;
use reflex_merlin_proto::{Decoder, Direction, Event, MAX_FRAME_WIRE_BYTES, encode};

fn decode(direction: Direction, bytes: &[u8], chunk: usize) -> (Vec<Event>, Decoder) {
    let mut decoder = Decoder::new(direction);
    let mut events = Vec::new();
    for piece in bytes.chunks(chunk.max(1)) {
        let mut feed = decoder.feed(piece);
        let mut before = feed.remaining();
        let mut yielded = 0;
        while let Some(event) = feed.next() {
            assert!(
                feed.remaining() < before,
                "an event without consuming a byte"
            );
            before = feed.remaining();
            yielded += 1;
            events.push(event);
        }
        assert_eq!(feed.remaining(), 0);
        drop(feed);
        assert!(yielded <= piece.iter().filter(|&&b| b == 0).count());
    }
    let stats = decoder.stats();
    assert_eq!(stats.bytes, bytes.len() as u64);
    let errors = events.iter().filter(|e| e.is_err()).count() as u64;
    assert_eq!(stats.errors(), errors);
    assert_eq!(stats.frames, events.len() as u64 - errors);
    for e in events.iter().filter_map(|e| e.as_ref().err()) {
        assert!(!e.to_string().is_empty());
    }
    (events, decoder)
}

fuzz_target!(|data: &[u8]| {
    let Some((&control, bytes)) = data.split_first() else {
        return;
    };
    let direction = if control & 1 == 0 {
        Direction::HostToServo
    } else {
        Direction::ServoToHost
    };
    let chunk = usize::from(control >> 1) + 1;
    let (whole, a) = decode(direction, bytes, bytes.len());
    let (chunked, b) = decode(direction, bytes, chunk);
    assert_eq!(whole, chunked);
    assert_eq!(a.stats(), b.stats());
    assert_eq!(a.pending_len(), b.pending_len());
    let mut wire = [0u8; MAX_FRAME_WIRE_BYTES];
    for received in whole.iter().filter_map(|e| e.as_ref().ok()) {
        let n = encode(&received.frame, &mut wire).expect("an accepted frame encodes");
        let (again, _) = decode(direction, &wire[..n], n);
        assert_eq!(again.len(), 1);
        assert_eq!(again[0].map(|r| r.frame), Ok(received.frame));
    }
});
