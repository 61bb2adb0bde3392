//! Extending a value sent as its low 32 bits back to 64 bits: the authenticated frames' counter
//! (docs/protocol.md §11.3) and the preview's MissionClock (§4.11) share this rule.

/// The integer `C ≡ low (mod 2³²)` nearest to `reference`, in `reference − 2³¹ ≤ C <
/// reference + 2³¹`: `C = reference + sign_extend_32(low − (reference mod 2³²))`. Unique for any
/// reference; it is the value sent if that lies within 2³¹ of the reference. Saturates at the
/// ends of `i64` (never reached by the callers: counters below 2⁴⁸, times in µs).
pub fn extend_nearest(reference: i64, low: u32) -> i64 {
    reference.saturating_add(i64::from(low.wrapping_sub(reference as u32) as i32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_value_with_those_low_bits() {
        let w = 1i64 << 32;
        assert_eq!(extend_nearest(0, 5), 5);
        assert_eq!(extend_nearest(0, u32::MAX), -1);
        assert_eq!(extend_nearest(w - 1, 8), w + 8);
        assert_eq!(extend_nearest(w + 8, u32::MAX), w - 1);
        // The window is [reference − 2³¹, reference + 2³¹).
        assert_eq!(extend_nearest(w, 1 << 31), w - (1 << 31));
        assert_eq!(extend_nearest(w, (1 << 31) - 1), w + (1 << 31) - 1);
        // A negative reference reads its low bits two's complement.
        assert_eq!(extend_nearest(-3, 2), 2);
        assert_eq!(extend_nearest(3 * w + 7, 7), 3 * w + 7);
    }
}
