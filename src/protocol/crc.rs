//! The two checksums of the protocol.
//!
//! - Packets: CRC-32/ISO-HDLC (zlib's `crc32`) over type, flags, length and payload.
//! - Force blocks: CRC-16/CCITT-FALSE (poly `0x1021`, init `0xFFFF`, no reflection,
//!   no final xor), stored big-endian.
//!
//! Both come from well-kept crates: `crc32fast` uses the carry-less multiply
//! instructions, which is what keeps the parser above 1 GB/s.

const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC-32 (ISO-HDLC) of `data`.
#[must_use]
pub fn crc32(data: &[u8]) -> u32 {
    crc32fast::hash(data)
}

/// CRC-16/CCITT-FALSE of `data` (the catalogue's name for it is CRC-16/IBM-3740).
#[must_use]
pub fn crc16_ccitt_false(data: &[u8]) -> u16 {
    CRC16.checksum(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn catalogue_check_values() {
        // The check values of the CRC catalogue, over the ASCII digits 1..9.
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(crc16_ccitt_false(b"123456789"), 0x29B1);
    }

    #[test]
    fn crc16_matches_bitwise_definition() {
        // An independent bit-at-a-time CRC-16/CCITT-FALSE, straight from its definition.
        fn bitwise(data: &[u8]) -> u16 {
            let mut c: u16 = 0xFFFF;
            for &b in data {
                c ^= u16::from(b) << 8;
                for _ in 0..8 {
                    c = if c & 0x8000 != 0 {
                        (c << 1) ^ 0x1021
                    } else {
                        c << 1
                    };
                }
            }
            c
        }
        for len in 0..64u8 {
            let data: Vec<u8> = (0..len)
                .map(|i| i.wrapping_mul(37).wrapping_add(11))
                .collect();
            assert_eq!(crc16_ccitt_false(&data), bitwise(&data), "len {len}");
        }
    }
}
