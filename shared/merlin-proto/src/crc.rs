//! CRC-16/CCITT-FALSE (catalogued as CRC-16/IBM-3740): width 16, poly 0x1021,
//! init 0xFFFF, no reflection, xorout 0x0000, check("123456789") = 0x29B1.
//!
//! Chosen because poly 0x1021 keeps Hamming distance 4 far beyond our longest
//! frame, and the non-zero init catches leading zero bytes that a zero-init
//! CRC would not see.

/// Parameters, for the spec and for anyone re-implementing the link.
pub const CRC16_POLY: u16 = 0x1021;
/// Initial register value.
pub const CRC16_INIT: u16 = 0xFFFF;
/// The published check value: the CRC of the ASCII bytes `123456789`.
pub const CRC16_CHECK: u16 = 0x29B1;

const TABLE: [u16; 256] = build_table();

const fn build_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut reg = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            reg = if reg & 0x8000 != 0 {
                (reg << 1) ^ CRC16_POLY
            } else {
                reg << 1
            };
            bit += 1;
        }
        table[i] = reg;
        i += 1;
    }
    table
}

/// CRC-16/CCITT-FALSE of `data`.
pub const fn crc16(data: &[u8]) -> u16 {
    crc16_update(CRC16_INIT, data)
}

/// Continues a CRC-16/CCITT-FALSE over more bytes (start from [`CRC16_INIT`]).
pub const fn crc16_update(mut reg: u16, data: &[u8]) -> u16 {
    let mut i = 0;
    while i < data.len() {
        let index = ((reg >> 8) as u8 ^ data[i]) as usize;
        reg = (reg << 8) ^ TABLE[index];
        i += 1;
    }
    reg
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
