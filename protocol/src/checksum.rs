//! The frame check sequence: CRC-16/M17 (poly 0x5935, init 0xFFFF, no reflection, no final xor).
//!
//! Why this polynomial: Koopman's tables give 0xAC9A (0x5935 in normal form) Hamming distance 5 for data
//! words up to 241 bits, so any 4 bit errors in a setpoint frame (112 data bits) are detected, where
//! CRC-16/CCITT (0x1021) only guarantees HD 4. Init 0xFFFF makes leading zero bytes count; the
//! parameter set is catalogued as CRC-16/M17 (check value of "123456789" = 0x772B), so other
//! implementations can pick it from any CRC catalogue. `tests` re-derives the Hamming distance.

use crc::{CRC_16_M17, Crc};

/// The CRC engine (256-entry table built at compile time).
const CRC: Crc<u16> = Crc::<u16>::new(&CRC_16_M17);

/// CRC polynomial in normal (MSB-first, implicit x^16) form.
pub const POLY: u16 = 0x5935;
/// Initial register value.
pub const INIT: u16 = 0xFFFF;
/// CRC of the ASCII bytes "123456789".
pub const CHECK: u16 = 0x772B;

/// CRC-16/M17 of `bytes`.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC.checksum(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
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

    /// Syndrome of a single flipped bit at position `bit` of a codeword with `data_bits` data bits
    /// followed by the 16 CRC bits. The CRC is affine, so a pattern of errors goes undetected exactly
    /// when the XOR of its bits' syndromes is zero.
    fn syndromes(data_bytes: usize) -> std::vec::Vec<u16> {
        let lin = |bytes: &[u8]| crc16(bytes) ^ crc16(&std::vec![0u8; bytes.len()]);
        let mut out = std::vec::Vec::new();
        for bit in 0..data_bytes * 8 {
            let mut e = std::vec![0u8; data_bytes];
            e[bit / 8] = 0x80 >> (bit % 8);
            out.push(lin(&e));
        }
        for bit in 0..16 {
            out.push(1u16 << bit);
        }
        out
    }

    /// Smallest number of bit errors (up to 4) that can go undetected, or 5 if none up to 4 can.
    fn hamming_distance(data_bytes: usize) -> u32 {
        let s = syndromes(data_bytes);
        let n = s.len();
        if s.contains(&0) {
            return 1;
        }
        let mut seen = std::collections::HashSet::new();
        for &x in &s {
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
        // Weight 4: two disjoint pairs with the same XOR (overlapping pairs would mean weight 2).
        let mut pairs = std::collections::HashMap::new();
        for i in 0..n {
            for j in i + 1..n {
                if let Some(&(a, b)) = pairs.get(&(s[i] ^ s[j])) {
                    if a != i && a != j && b != i && b != j {
                        return 4;
                    }
                } else {
                    pairs.insert(s[i] ^ s[j], (i, j));
                }
            }
        }
        5
    }

    #[test]
    fn setpoint_frame_has_hamming_distance_5() {
        // Header (2) + setpoint payload (12) = 112 data bits.
        assert_eq!(hamming_distance(14), 5);
        // Koopman: HD 5 holds up to 241 data bits = 30 whole bytes, and fails beyond.
        assert_eq!(hamming_distance(30), 5);
        assert_eq!(hamming_distance(31), 4);
    }
}
