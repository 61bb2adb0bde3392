//! Frame check sequences.
//!
//! CRC-16/M17 (poly 0x5935, init 0xFFFF, no reflection, no final xor) for every frame whose header and
//! payload fit in 30 bytes, i.e. all but telemetry. Why: Koopman's tables give 0xAC9A (0x5935 in normal
//! form) Hamming distance 5 for data words up to 241 bits, so any 4 bit errors in a setpoint frame (112
//! data bits) are detected, where CRC-16/CCITT (0x1021) only guarantees HD 4. Init 0xFFFF makes leading
//! zero bytes count. The parameter set is catalogued as CRC-16/M17 (check value of "123456789" =
//! 0x772B), so other implementations can pick it from any CRC catalogue.
//!
//! Past 241 data bits this polynomial drops to HD 2 (its period is 257 bits: two flips 257 bits apart
//! cancel; `tests` shows it), so the one longer frame, telemetry (35 data bytes = 280 bits), carries
//! CRC-32C (Castagnoli, as in iSCSI/ext4) instead, which keeps HD >= 5 at that length.

#[cfg(test)]
use crc::CRC_16_M17;
use crc::{CRC_32_ISCSI, Crc};

/// Slice-by-8 tables: `TABLES[k][x]` is the CRC register contribution of byte `x` followed by `k`
/// zero bytes, starting from a zero register. Eight bytes per step shorten the serial dependency
/// chain of the bytewise algorithm, which is what bounds decode time: a 14-byte setpoint body takes
/// three dependent steps (8 + 4 + 2 bytes) instead of fourteen. 4 KiB of tables. Kept over the `crc`
/// crate's `Table<16>` because that one is bytewise below 16 bytes: one checksum of a setpoint body
/// takes 2.3× as long with it (docs/benchmarks.md, "CRC-16 implementations"; `benches/crc16.rs`).
const TABLES: [[u16; 256]; 8] = build_tables();

const fn build_tables() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut x = 0;
    while x < 256 {
        let mut reg = (x as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            reg = if reg & 0x8000 != 0 {
                (reg << 1) ^ POLY
            } else {
                reg << 1
            };
            bit += 1;
        }
        t[0][x] = reg;
        x += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut x = 0;
        while x < 256 {
            let prev = t[k - 1][x];
            t[k][x] = (prev << 8) ^ t[0][(prev >> 8) as usize];
            x += 1;
        }
        k += 1;
    }
    t
}

/// CRC polynomial in normal (MSB-first, implicit x^16) form.
pub const POLY: u16 = 0x5935;
/// Initial register value.
pub const INIT: u16 = 0xFFFF;
/// CRC of the ASCII bytes "123456789".
pub const CHECK: u16 = 0x772B;

/// CRC-16/M17 of `bytes`.
#[inline]
pub fn crc16(bytes: &[u8]) -> u16 {
    let t = &TABLES;
    let mut reg = INIT;
    let mut rest = bytes;
    // The register is folded into the first two bytes of each block; after that every byte's
    // contribution is a table lookup independent of the others.
    while let Some((b, tail)) = rest.split_first_chunk::<8>() {
        let c = reg ^ u16::from_be_bytes([b[0], b[1]]);
        reg = t[7][usize::from(c >> 8)]
            ^ t[6][usize::from(c & 0xFF)]
            ^ t[5][usize::from(b[2])]
            ^ t[4][usize::from(b[3])]
            ^ t[3][usize::from(b[4])]
            ^ t[2][usize::from(b[5])]
            ^ t[1][usize::from(b[6])]
            ^ t[0][usize::from(b[7])];
        rest = tail;
    }
    if let Some((b, tail)) = rest.split_first_chunk::<4>() {
        let c = reg ^ u16::from_be_bytes([b[0], b[1]]);
        reg = t[3][usize::from(c >> 8)]
            ^ t[2][usize::from(c & 0xFF)]
            ^ t[1][usize::from(b[2])]
            ^ t[0][usize::from(b[3])];
        rest = tail;
    }
    if let Some((b, tail)) = rest.split_first_chunk::<2>() {
        let c = reg ^ u16::from_be_bytes([b[0], b[1]]);
        reg = t[1][usize::from(c >> 8)] ^ t[0][usize::from(c & 0xFF)];
        rest = tail;
    }
    if let Some(&b) = rest.first() {
        reg = (reg << 8) ^ t[0][usize::from((reg >> 8) as u8 ^ b)];
    }
    reg
}

/// The CRC-32C engine (reflected, init and final xor 0xFFFFFFFF).
const CRC32C: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

/// CRC-32C polynomial in normal form (0x82F63B78 reflected).
pub const POLY32: u32 = 0x1EDC_6F41;
/// CRC-32C of the ASCII bytes "123456789".
pub const CHECK32: u32 = 0xE306_9283;

/// CRC-32C of `bytes`.
pub fn crc32c(bytes: &[u8]) -> u32 {
    CRC32C.checksum(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    use std::collections::HashSet;
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn check_value() {
        assert_eq!(crc32c(b"123456789"), CHECK32);
        assert_eq!(CRC_16_M17.check, CHECK);
        let catalogue = Crc::<u16>::new(&CRC_16_M17);
        let data: Vec<u8> = (0..200u32).map(|i| (i * 131 + 7) as u8).collect();
        for n in 0..data.len() {
            assert_eq!(
                crc16(&data[..n]),
                catalogue.checksum(&data[..n]),
                "length {n}"
            );
        }
        assert_eq!(crc16(b"123456789"), CHECK);
        assert_eq!(CRC_16_M17.poly, POLY);
        assert_eq!(CRC_16_M17.init, INIT);
    }

    /// Bitwise reference implementation, written from the parameters alone, agrees with the table one.
    #[test]
    fn matches_bitwise_reference() {
        fn reference(bytes: &[u8]) -> u16 {
            let mut reg = INIT;
            for &b in bytes {
                reg ^= u16::from(b) << 8;
                for _ in 0..8 {
                    reg = if reg & 0x8000 != 0 {
                        (reg << 1) ^ POLY
                    } else {
                        reg << 1
                    };
                }
            }
            reg
        }
        let mut data = [0u8; 64];
        for (i, b) in data.iter_mut().enumerate() {
            *b = (i as u8).wrapping_mul(37).wrapping_add(11);
        }
        for n in 0..data.len() {
            assert_eq!(crc16(&data[..n]), reference(&data[..n]), "length {n}");
        }
    }

    /// Syndromes of single flipped bits in a codeword of `data_bytes` data bytes followed by a
    /// `crc_bits` check value, for the CRC `crc`. The CRC is affine, so a pattern of errors goes
    /// undetected exactly when the XOR of its bits' syndromes is zero. (For a reflected CRC the check
    /// bits are numbered differently, which does not change the set of undetected patterns.)
    fn syndromes(data_bytes: usize, crc_bits: u32, crc: impl Fn(&[u8]) -> u32) -> Vec<u32> {
        let zero = crc(&vec![0u8; data_bytes]);
        let mut out = Vec::new();
        for bit in 0..data_bytes * 8 {
            let mut e = vec![0u8; data_bytes];
            e[bit / 8] = 0x80 >> (bit % 8);
            out.push(crc(&e) ^ zero);
        }
        for bit in 0..crc_bits {
            out.push(1u32 << bit);
        }
        out
    }

    /// Smallest number of bit errors (up to 4) that can go undetected, or 5 if none up to 4 can.
    fn hamming_distance(s: &[u32]) -> u32 {
        let n = s.len();
        if s.contains(&0) {
            return 1;
        }
        let mut seen = HashSet::new();
        for &x in s {
            if !seen.insert(x) {
                return 2;
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                if seen.contains(&(s[i] ^ s[j])) {
                    return 3;
                }
            }
        }
        // Weight 4: two pairs with the same XOR; they are disjoint, since pairs sharing an index
        // would mean two equal syndromes (weight 2, already excluded).
        let mut pairs = HashSet::new();
        for i in 0..n {
            for j in i + 1..n {
                if !pairs.insert(s[i] ^ s[j]) {
                    return 4;
                }
            }
        }
        5
    }

    fn hd16(data_bytes: usize) -> u32 {
        hamming_distance(&syndromes(data_bytes, 16, |b| u32::from(crc16(b))))
    }

    #[test]
    fn crc16_hamming_distance_is_5_up_to_30_bytes_then_2() {
        // Header (2) + setpoint payload (12) = 112 data bits.
        assert_eq!(hd16(14), 5);
        // Koopman: HD 5 holds up to 241 data bits, i.e. 30 whole bytes...
        assert_eq!(hd16(30), 5);
        // ...and one byte more it collapses to 2 (period 257).
        assert_eq!(hd16(31), 2);
    }

    #[test]
    fn every_frame_type_has_hamming_distance_5() {
        for ty in crate::MessageType::ALL {
            let data = ty.frame_len() - ty.fcs_len();
            let hd = match ty.fcs_len() {
                2 => hd16(data),
                4 => hamming_distance(&syndromes(data, 32, crc32c)),
                n => panic!("unexpected FCS length {n}"),
            };
            assert_eq!(hd, 5, "{ty:?} ({data} data bytes)");
        }
    }
}
