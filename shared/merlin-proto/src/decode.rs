//! Streaming decoder: feed it any chunks of received bytes; it yields each
//! frame when that frame's closing 0x00 arrives.
//!
//! Resynchronisation is by construction: COBS leaves 0x00 only as a
//! delimiter, so whatever garbage, truncation or corruption came before, the
//! next 0x00 starts a fresh packet. A damaged packet costs one error and
//! nothing beyond its own delimiters. The decoder holds one fixed-size body
//! buffer, so memory is bounded and nothing is allocated: the `cobs` crate's
//! buffer-less state machine unstuffs byte by byte into it, and this decoder
//! keeps the counting (a packet too long for the buffer is still unstuffed to
//! its end, then refused as one error).

use cobs::{DecodeResult, DecoderState};

use crate::crc::crc16;
use crate::frame::{self, CRC_LEN, Direction, Frame, FrameType, HEADER_LEN, MAX_BODY_LEN};

/// Why a packet (the bytes between two 0x00) was not accepted as a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A COBS code byte promised more bytes than the packet held (truncated
    /// frame or garbage). Counted as a framing error.
    #[error("malformed byte stuffing in a {encoded_len}-byte packet (truncated frame or garbage)")]
    Stuffing {
        /// Bytes between the delimiters.
        encoded_len: usize,
    },
    /// Fewer bytes than a header and CRC. Counted as a framing error.
    #[error("{len}-byte packet is shorter than a header and CRC ({} bytes)", HEADER_LEN + CRC_LEN)]
    TooShort {
        /// Decoded length.
        len: usize,
    },
    /// Longer than any defined frame. Counted as a framing error.
    #[error("{encoded_len}-byte packet is longer than any frame (max body {MAX_BODY_LEN} bytes)")]
    TooLong {
        /// Bytes between the delimiters.
        encoded_len: usize,
    },
    /// CRC mismatch; `type_code` and `seq` are as received, so unreliable.
    /// Counted as a CRC error.
    #[error(
        "CRC mismatch in packet claiming type 0x{type_code:02x} seq {seq}: received 0x{received:04x}, computed 0x{computed:04x}"
    )]
    Crc {
        /// Type byte as received.
        type_code: u8,
        /// Seq byte as received.
        seq: u8,
        /// CRC carried by the packet.
        received: u16,
        /// CRC computed over it.
        computed: u16,
    },
    /// The `len` field disagrees with the packet's size. Framing error.
    #[error(
        "frame type 0x{type_code:02x} seq {seq}: len field says {field} payload bytes, packet has {actual}"
    )]
    LengthField {
        /// Type byte.
        type_code: u8,
        /// Seq byte.
        seq: u8,
        /// The `len` field.
        field: u8,
        /// Payload bytes present.
        actual: usize,
    },
    /// Type byte not defined in this protocol version. Framing error.
    #[error("unknown frame type 0x{type_code:02x} (seq {seq})")]
    UnknownType {
        /// Type byte.
        type_code: u8,
        /// Seq byte.
        seq: u8,
    },
    /// A frame of the direction this decoder does not receive (a loop-back or
    /// crossed wiring). Framing error.
    #[error("{frame_type} seq {seq} travels {}, this end receives {}", frame_type.direction(), frame_type.direction().reverse())]
    WrongDirection {
        /// The frame's type.
        frame_type: FrameType,
        /// Seq byte.
        seq: u8,
    },
    /// Payload length wrong for the type. Framing error.
    #[error("{frame_type} seq {seq}: payload is {len} bytes, expected {expected}")]
    PayloadLength {
        /// The frame's type.
        frame_type: FrameType,
        /// Seq byte.
        seq: u8,
        /// Payload bytes present.
        len: usize,
        /// Payload bytes this type has.
        expected: usize,
    },
    /// A field value the protocol does not define. Framing error.
    #[error("{frame_type} seq {seq}: field `{field}` has undefined value 0x{value:x}")]
    BadField {
        /// The frame's type.
        frame_type: FrameType,
        /// Seq byte.
        seq: u8,
        /// Field name.
        field: &'static str,
        /// Its raw value.
        value: u32,
    },
}

impl DecodeError {
    /// True for a CRC error, false for a framing error.
    pub const fn is_crc(&self) -> bool {
        matches!(self, Self::Crc { .. })
    }
}

/// How a frame's sequence number relates to the previous accepted frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeqCheck {
    /// First frame since the decoder was created or reset.
    First,
    /// Previous seq + 1.
    InOrder,
    /// `lost` frames (1..=127) are missing before this one.
    Gap {
        /// Frames missing.
        lost: u8,
    },
    /// Same seq as the previous frame: a duplicate. Receivers count and
    /// discard it.
    Repeat,
    /// Seq moved backwards (or jumped ≥ 128): the peer restarted or the
    /// stream is stale.
    OutOfOrder,
}

/// One accepted frame and its sequence verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Received {
    /// The frame.
    pub frame: Frame,
    /// Its sequence number against the previous one.
    pub seq_check: SeqCheck,
}

/// One decoder event: a frame, or a rejected packet.
pub type Event = Result<Received, DecodeError>;

/// Counters since the decoder was created (`reset` keeps them).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct DecoderStats {
    /// Bytes fed.
    pub bytes: u64,
    /// Bytes discarded before the first delimiter (joining mid-stream);
    /// not counted as errors.
    pub bytes_skipped: u64,
    /// Frames accepted (including repeats and out-of-order ones).
    pub frames: u64,
    /// Packets rejected for a CRC mismatch.
    pub crc_errors: u64,
    /// Packets rejected for anything else (stuffing, size, length field,
    /// type, direction, field values).
    pub framing_errors: u64,
    /// Accepted frames preceded by a gap in seq.
    pub seq_gaps: u64,
    /// Sum of the gap sizes: frames known to be lost.
    pub frames_lost: u64,
    /// Accepted frames repeating the previous seq.
    pub seq_repeats: u64,
    /// Accepted frames whose seq moved backwards or jumped ≥ 128.
    pub seq_out_of_order: u64,
}

impl DecoderStats {
    /// CRC plus framing errors.
    pub const fn errors(&self) -> u64 {
        self.crc_errors + self.framing_errors
    }

    /// Sequence anomalies of any kind.
    pub const fn seq_errors(&self) -> u64 {
        self.seq_gaps + self.seq_repeats + self.seq_out_of_order
    }
}

/// Streaming frame decoder for one receiving end.
#[derive(Debug)]
pub struct Decoder {
    receives: Direction,
    /// Before the first 0x00 we may be mid-frame: skip, don't count errors.
    hunting: bool,
    in_packet: bool,
    encoded_len: usize,
    overflow: bool,
    block: DecoderState,
    len: usize,
    body: [u8; MAX_BODY_LEN],
    last_seq: Option<u8>,
    stats: DecoderStats,
}

impl Decoder {
    /// A decoder for the frames travelling `receives` (the host decodes
    /// `ServoToHost`, the servo `HostToServo`).
    pub const fn new(receives: Direction) -> Self {
        Self {
            receives,
            hunting: true,
            in_packet: false,
            encoded_len: 0,
            overflow: false,
            block: DecoderState::Idle,
            len: 0,
            body: [0; MAX_BODY_LEN],
            last_seq: None,
            stats: DecoderStats {
                bytes: 0,
                bytes_skipped: 0,
                frames: 0,
                crc_errors: 0,
                framing_errors: 0,
                seq_gaps: 0,
                frames_lost: 0,
                seq_repeats: 0,
                seq_out_of_order: 0,
            },
        }
    }

    /// The direction this decoder accepts.
    pub const fn receives(&self) -> Direction {
        self.receives
    }

    /// Counters so far.
    pub const fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes of the packet still open (received since the last 0x00): a frame
    /// whose closing delimiter has not arrived yet, or garbage.
    pub const fn pending_len(&self) -> usize {
        self.encoded_len
    }

    /// Drops any partial packet and forgets the last seq (for a reopened
    /// port); counters are kept. Bytes up to the next 0x00 are skipped.
    pub fn reset(&mut self) {
        self.hunting = true;
        self.last_seq = None;
        self.clear_packet();
    }

    /// Feeds one byte; returns an event when it closed a packet.
    pub fn push(&mut self, byte: u8) -> Option<Event> {
        self.stats.bytes += 1;
        if self.hunting {
            if byte == 0 {
                self.hunting = false;
            } else {
                self.stats.bytes_skipped += 1;
            }
            return None;
        }
        if byte == 0 {
            if !self.in_packet {
                // Back-to-back delimiters: an empty packet, nothing to report.
                return None;
            }
            // Well stuffed only if the delimiter comes where the last code
            // byte said its block ends.
            let stuffed = matches!(self.block.feed(0), Ok(DecodeResult::DataComplete));
            let event = self.finish_packet(stuffed);
            self.clear_packet();
            return Some(event);
        }
        self.in_packet = true;
        self.encoded_len = self.encoded_len.saturating_add(1);
        // A non-zero byte is data, an implied zero, or a code byte that emits
        // nothing; completion and errors come only with a 0x00 (above).
        if let Ok(DecodeResult::DataContinue(d)) = self.block.feed(byte) {
            self.store(d);
        }
        None
    }

    /// Feeds a chunk; iterate the result for its events. Dropping the
    /// iterator early still feeds the rest of the chunk (its events are then
    /// only counted), so no byte is ever silently unfed.
    pub fn feed<'d, 'b>(&'d mut self, bytes: &'b [u8]) -> Feed<'d, 'b> {
        Feed {
            decoder: self,
            rest: bytes,
        }
    }

    fn store(&mut self, byte: u8) {
        if let Some(slot) = self.body.get_mut(self.len) {
            *slot = byte;
            self.len += 1;
        } else {
            self.overflow = true;
        }
    }

    fn clear_packet(&mut self) {
        self.in_packet = false;
        self.encoded_len = 0;
        self.overflow = false;
        self.block = DecoderState::Idle;
        self.len = 0;
    }

    fn finish_packet(&mut self, stuffed: bool) -> Event {
        let result = self.parse(stuffed);
        match &result {
            Ok(_) => self.stats.frames += 1,
            Err(e) if e.is_crc() => self.stats.crc_errors += 1,
            Err(_) => self.stats.framing_errors += 1,
        }
        let frame = result?;
        let seq_check = self.check_seq(frame.seq);
        Ok(Received { frame, seq_check })
    }

    fn parse(&self, stuffed: bool) -> Result<Frame, DecodeError> {
        let encoded_len = self.encoded_len;
        if self.overflow {
            return Err(DecodeError::TooLong { encoded_len });
        }
        if !stuffed {
            return Err(DecodeError::Stuffing { encoded_len });
        }
        let body = &self.body[..self.len];
        if body.len() < HEADER_LEN + CRC_LEN {
            return Err(DecodeError::TooShort { len: body.len() });
        }
        let (covered, crc_bytes) = body.split_at(body.len() - CRC_LEN);
        let received = u16::from_le_bytes([crc_bytes[0], crc_bytes[1]]);
        let computed = crc16(covered);
        let (type_code, seq, len_field) = (covered[0], covered[1], covered[2]);
        if received != computed {
            return Err(DecodeError::Crc {
                type_code,
                seq,
                received,
                computed,
            });
        }
        let payload = &covered[HEADER_LEN..];
        if usize::from(len_field) != payload.len() {
            return Err(DecodeError::LengthField {
                type_code,
                seq,
                field: len_field,
                actual: payload.len(),
            });
        }
        let frame_type =
            FrameType::from_code(type_code).ok_or(DecodeError::UnknownType { type_code, seq })?;
        if frame_type.direction() != self.receives {
            return Err(DecodeError::WrongDirection { frame_type, seq });
        }
        if payload.len() != frame_type.payload_len() {
            return Err(DecodeError::PayloadLength {
                frame_type,
                seq,
                len: payload.len(),
                expected: frame_type.payload_len(),
            });
        }
        let message =
            frame::read_payload(frame_type, payload).map_err(|bad| DecodeError::BadField {
                frame_type,
                seq,
                field: bad.field,
                value: bad.value,
            })?;
        Ok(Frame { seq, message })
    }

    fn check_seq(&mut self, seq: u8) -> SeqCheck {
        let verdict = match self.last_seq {
            None => SeqCheck::First,
            Some(last) => match seq.wrapping_sub(last.wrapping_add(1)) {
                0 => SeqCheck::InOrder,
                255 => SeqCheck::Repeat,
                lost @ 1..=127 => SeqCheck::Gap { lost },
                _ => SeqCheck::OutOfOrder,
            },
        };
        match verdict {
            SeqCheck::Gap { lost } => {
                self.stats.seq_gaps += 1;
                self.stats.frames_lost += u64::from(lost);
            }
            SeqCheck::Repeat => self.stats.seq_repeats += 1,
            SeqCheck::OutOfOrder => self.stats.seq_out_of_order += 1,
            SeqCheck::First | SeqCheck::InOrder => {}
        }
        self.last_seq = Some(seq);
        verdict
    }
}

// By hand: `cobs::DecoderState` is not `Clone`, but its variants are public.
impl Clone for Decoder {
    fn clone(&self) -> Self {
        #[allow(
            clippy::needless_match,
            reason = "the state is not Copy: rebuilding it is the copy"
        )]
        let block = match self.block {
            DecoderState::Idle => DecoderState::Idle,
            DecoderState::Grab(n) => DecoderState::Grab(n),
            DecoderState::GrabChain(n) => DecoderState::GrabChain(n),
        };
        Self { block, ..*self }
    }
}

/// Iterator over the events of one fed chunk (see [`Decoder::feed`]).
#[derive(Debug)]
pub struct Feed<'d, 'b> {
    decoder: &'d mut Decoder,
    rest: &'b [u8],
}

impl Feed<'_, '_> {
    /// Bytes of the chunk not yet fed.
    pub fn remaining(&self) -> usize {
        self.rest.len()
    }
}

impl Iterator for Feed<'_, '_> {
    type Item = Event;

    fn next(&mut self) -> Option<Event> {
        while let Some((&byte, rest)) = self.rest.split_first() {
            self.rest = rest;
            if let Some(event) = self.decoder.push(byte) {
                return Some(event);
            }
        }
        None
    }
}

impl Drop for Feed<'_, '_> {
    fn drop(&mut self) {
        for &byte in self.rest {
            // Events past an early drop are counted in stats, not returned.
            let _ = self.decoder.push(byte);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{JointTargets, MAX_FRAME_WIRE_BYTES, Message, encode};
    use crate::status::TargetFlags;

    /// The hand-written `Clone` must carry the unstuffing state: a clone taken
    /// mid-frame finishes that frame exactly as the original does.
    #[test]
    fn a_clone_taken_mid_frame_decodes_the_same() {
        let frame = Frame {
            seq: 3,
            message: Message::JointTargets(JointTargets {
                flags: TargetFlags::empty().with(TargetFlags::ENABLE, true),
                // Zero bytes inside the payload give several COBS blocks.
                targets: [0, 1, -1, 0x0100, 0x7fff_0000, 5],
            }),
        };
        let mut wire = [0u8; MAX_FRAME_WIRE_BYTES];
        let n = encode(&frame, &mut wire).expect("buffer holds any frame");
        for split in 1..n {
            let mut original = Decoder::new(Direction::HostToServo);
            assert!(original.feed(&wire[..split]).next().is_none());
            let mut copy = original.clone();
            let a: Vec<Event> = original.feed(&wire[split..n]).collect();
            let b: Vec<Event> = copy.feed(&wire[split..n]).collect();
            assert_eq!(a, b, "split at {split}");
            assert_eq!(a.len(), 1, "split at {split}");
            assert_eq!(a[0].map(|r| r.frame), Ok(frame), "split at {split}");
            assert_eq!(original.stats(), copy.stats());
        }
    }
}
