//! Consistent Overhead Byte Stuffing (Cheshire & Baker, 1999).
//!
//! The encoded form contains no 0x00 byte, so 0x00 can delimit frames on the
//! wire and a receiver re-synchronises at the next 0x00 whatever came before.
//! For inputs shorter than 254 bytes (all our frames) the overhead is exactly
//! one byte. Decoding is done incrementally inside the streaming decoder
//! (`decode.rs`); this module holds the encoder and the block bookkeeping.

/// Worst-case encoded length of `len` input bytes (without delimiters).
pub(crate) const fn max_encoded_len(len: usize) -> usize {
    len + len / 254 + 1
}

/// Encodes `src` into `dst`, returning the encoded length, or `None` when
/// `dst` is shorter than [`max_encoded_len`]`(src.len())`.
pub(crate) fn encode(src: &[u8], dst: &mut [u8]) -> Option<usize> {
    if dst.len() < max_encoded_len(src.len()) {
        return None;
    }
    // Indexing below stays within max_encoded_len(src.len()) <= dst.len():
    // every output byte is either an input byte or one code byte per block
    // of at most 254 input bytes, plus the first code byte.
    let mut code_at = 0;
    let mut out = 1;
    let mut code: u8 = 1;
    for &byte in src {
        if byte == 0 {
            dst[code_at] = code;
            code_at = out;
            out += 1;
            code = 1;
        } else {
            dst[out] = byte;
            out += 1;
            code += 1;
            if code == 0xFF {
                dst[code_at] = code;
                code_at = out;
                out += 1;
                code = 1;
            }
        }
    }
    dst[code_at] = code;
    Some(out)
}

/// Incremental decoder state for one packet (the bytes between two 0x00).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BlockState {
    /// Data bytes still expected in the current block.
    remaining: u8,
    /// Code byte of the current block (0 before the first block).
    code: u8,
}

/// What one encoded byte means for the decoded output.
pub(crate) enum Step {
    /// A code byte that emits nothing.
    Nothing,
    /// A code byte that first closes the previous block with an implicit 0x00.
    Zero,
    /// A data byte.
    Data(u8),
}

impl BlockState {
    /// State at the start of a packet.
    pub(crate) const fn new() -> Self {
        Self {
            remaining: 0,
            code: 0,
        }
    }

    /// Interprets one non-zero encoded byte.
    pub(crate) fn step(&mut self, byte: u8) -> Step {
        if self.remaining == 0 {
            // A 0xFF block carries no implied zero; the very first block has
            // no predecessor to close.
            let closes_previous = self.code != 0 && self.code != 0xFF;
            self.code = byte;
            self.remaining = byte - 1;
            if closes_previous {
                Step::Zero
            } else {
                Step::Nothing
            }
        } else {
            self.remaining -= 1;
            Step::Data(byte)
        }
    }

    /// True when the packet ended inside a block (its code promised more bytes).
    pub(crate) fn truncated(&self) -> bool {
        self.remaining != 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(encoded: &[u8]) -> Option<Vec<u8>> {
        let mut state = BlockState::new();
        let mut out = Vec::new();
        for &b in encoded {
            if b == 0 {
                return None;
            }
            match state.step(b) {
                Step::Nothing => {}
                Step::Zero => out.push(0),
                Step::Data(d) => out.push(d),
            }
        }
        (!state.truncated()).then_some(out)
    }

    fn roundtrip(src: &[u8]) {
        let mut dst = vec![0u8; max_encoded_len(src.len())];
        let n = encode(src, &mut dst).expect("buffer sized by max_encoded_len");
        assert!(dst[..n].iter().all(|&b| b != 0), "no zero in {src:?}");
        assert_eq!(decode(&dst[..n]).as_deref(), Some(src));
    }

    #[test]
    fn known_vectors() {
        let mut dst = [0u8; 8];
        assert_eq!(encode(&[], &mut dst), Some(1));
        assert_eq!(dst[0], 0x01);
        assert_eq!(encode(&[0x00], &mut dst), Some(2));
        assert_eq!(&dst[..2], &[0x01, 0x01]);
        assert_eq!(encode(&[0x11, 0x22, 0x00, 0x33], &mut dst), Some(5));
        assert_eq!(&dst[..5], &[0x03, 0x11, 0x22, 0x02, 0x33]);
        assert_eq!(encode(&[0x11, 0x00, 0x00, 0x00], &mut dst), Some(5));
        assert_eq!(&dst[..5], &[0x02, 0x11, 0x01, 0x01, 0x01]);
    }

    #[test]
    fn roundtrips_including_long_blocks() {
        roundtrip(&[]);
        roundtrip(&[0, 0, 0]);
        for len in [1usize, 253, 254, 255, 508, 600] {
            let nonzero: Vec<u8> = (0..len).map(|i| (i % 255 + 1) as u8).collect();
            roundtrip(&nonzero);
            let mixed: Vec<u8> = (0..len).map(|i| (i * 7 % 256) as u8).collect();
            roundtrip(&mixed);
        }
    }

    #[test]
    fn short_destination_is_refused() {
        let mut dst = [0u8; 3];
        assert_eq!(encode(&[1, 2, 3], &mut dst), None);
    }

    #[test]
    fn truncated_block_is_detected() {
        assert_eq!(decode(&[0x05, 0x11, 0x22]), None);
    }
}
