//! CDR message bodies (little-endian, ROS 2 style) in a reused buffer.

use byteorder::LittleEndian;
use serde::Serialize;

/// RTPS encapsulation header for plain CDR, little-endian (`CDR_LE`), with
/// zero options. ROS 2 readers (mcap-ros2-support, Foxglove) require it.
pub const ENCAPSULATION_CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Encodes messages into one buffer that is kept between calls, so the
/// steady-state write path does not allocate.
#[derive(Debug, Default)]
pub struct CdrBuffer {
    buf: Vec<u8>,
}

impl CdrBuffer {
    /// An empty buffer with room for `bytes` bytes of encoded message before it grows.
    pub fn with_capacity(bytes: usize) -> Self {
        CdrBuffer {
            buf: Vec::with_capacity(bytes),
        }
    }

    /// The encoded message (header + body). The serializer counts bytes from
    /// its own start, so alignment is relative to the body after the 4-byte
    /// header, as the ROS 2 CDR rules require.
    pub fn encode<T: Serialize + ?Sized>(
        &mut self,
        value: &T,
    ) -> Result<&[u8], cdr_encoding::Error> {
        self.buf.clear();
        self.buf.extend_from_slice(&ENCAPSULATION_CDR_LE);
        value.serialize(&mut cdr_encoding::CdrSerializer::<_, LittleEndian>::new(
            &mut self.buf,
        ))?;
        Ok(&self.buf)
    }
}

/// Decodes a message produced by [`CdrBuffer::encode`] (for tests and tools).
pub fn decode<'de, T: serde::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, DecodeError> {
    let body = bytes
        .strip_prefix(&ENCAPSULATION_CDR_LE[..])
        .ok_or(DecodeError::Header)?;
    let (value, _) = cdr_encoding::from_bytes::<T, LittleEndian>(body)?;
    Ok(value)
}

/// Why [`decode`] rejected a message.
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    /// The bytes do not start with [`ENCAPSULATION_CDR_LE`].
    #[error("message does not start with the CDR_LE encapsulation header 00 01 00 00")]
    Header,
    /// The body after the header is not valid CDR for the target type.
    #[error(transparent)]
    Cdr(#[from] cdr_encoding::Error),
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Serialize, Deserialize, Debug, PartialEq)]
    struct Mixed {
        flag: u8,
        value: f64,
        name: String,
    }

    #[test]
    fn header_then_body_aligned_from_body_start() {
        let mut b = CdrBuffer::default();
        let m = Mixed {
            flag: 7,
            value: 1.5,
            name: "ab".into(),
        };
        let bytes = b.encode(&m).unwrap().to_vec();
        assert_eq!(&bytes[..4], &ENCAPSULATION_CDR_LE);
        // u8 at body offset 0, f64 padded to body offset 8 (file offset 12).
        assert_eq!(bytes[4], 7);
        assert_eq!(&bytes[12..20], &1.5f64.to_le_bytes());
        // string: u32 length incl. NUL, bytes, NUL.
        assert_eq!(&bytes[20..24], &3u32.to_le_bytes());
        assert_eq!(&bytes[24..27], b"ab\0");
        assert_eq!(decode::<Mixed>(&bytes).unwrap(), m);
    }

    #[test]
    fn buffer_is_reused() {
        let mut b = CdrBuffer::with_capacity(256);
        let cap = b.buf.capacity();
        for i in 0..100u64 {
            b.encode(&(i, i as f64)).unwrap();
        }
        assert_eq!(b.buf.capacity(), cap);
    }

    #[test]
    fn missing_header_is_rejected() {
        assert!(matches!(
            decode::<u32>(&[1, 0, 0, 0]),
            Err(DecodeError::Header)
        ));
    }
}
