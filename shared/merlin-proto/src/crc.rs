//! CRC-16/CCITT-FALSE (catalogued as CRC-16/IBM-3740): width 16, poly 0x1021,
//! init 0xFFFF, no reflection, xorout 0x0000, check("123456789") = 0x29B1.
//!
//! Chosen because poly 0x1021 keeps Hamming distance 4 far beyond our longest
//! frame, and the non-zero init catches leading zero bytes that a zero-init
//! CRC would not see.
//!
//! Computed by the `crc` crate from its catalogue entry; the tests below pin
//! the parameters and the check value, so a catalogue change cannot silently
//! change the wire format.

/// The catalogue entry of the `crc` crate with exactly these parameters.
const ALGORITHM: &crc::Algorithm<u16> = &crc::CRC_16_IBM_3740;
const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(ALGORITHM);

/// Parameters, for the spec and for anyone re-implementing the link.
pub const CRC16_POLY: u16 = ALGORITHM.poly;
/// Initial register value.
pub const CRC16_INIT: u16 = ALGORITHM.init;
/// The published check value: the CRC of the ASCII bytes `123456789`.
pub const CRC16_CHECK: u16 = ALGORITHM.check;

/// CRC-16/CCITT-FALSE of `data`.
pub const fn crc16(data: &[u8]) -> u16 {
    CRC16.checksum(data)
}

/// Continues a CRC-16/CCITT-FALSE over more bytes (start from [`CRC16_INIT`]).
pub const fn crc16_update(reg: u16, data: &[u8]) -> u16 {
    // No reflection and no final xor: the register is the CRC so far, so it
    // can seed the next digest as it is.
    let mut digest = CRC16.digest_with_initial(reg);
    digest.update(data);
    digest.finalize()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-at-a-time reference, straight from the parameter definition.
    fn crc16_bitwise(data: &[u8]) -> u16 {
        let mut reg = CRC16_INIT;
        for &byte in data {
            reg ^= u16::from(byte) << 8;
            for _ in 0..8 {
                reg = if reg & 0x8000 != 0 {
                    (reg << 1) ^ CRC16_POLY
                } else {
                    reg << 1
                };
            }
        }
        reg
    }

    #[test]
    fn published_check_value() {
        assert_eq!(crc16(b"123456789"), CRC16_CHECK);
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    /// The wire format: the catalogue entry must keep the documented algorithm.
    #[test]
    fn catalogue_entry_is_ccitt_false() {
        assert_eq!((CRC16_POLY, CRC16_INIT), (0x1021, 0xFFFF));
        assert_eq!((ALGORITHM.width, ALGORITHM.xorout), (16, 0x0000));
        assert!(!ALGORITHM.refin && !ALGORITHM.refout);
    }

    #[test]
    fn empty_input_is_init() {
        assert_eq!(crc16(&[]), 0xFFFF);
    }

    #[test]
    fn table_matches_bitwise_reference_and_is_incremental() {
        let data: Vec<u8> = (0..=255u8).chain((0..=255u8).rev()).collect();
        assert_eq!(crc16(&data), crc16_bitwise(&data));
        let (a, b) = data.split_at(123);
        assert_eq!(crc16_update(crc16(a), b), crc16(&data));
    }
}
