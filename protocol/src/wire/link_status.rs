//! LinkStatus (vehicle → ground, 1 Hz), 32 bytes: the vehicle decoder's security and error counts,
//! so the ground sees replays, forgeries and downgrades aimed at the vehicle while it flies.
//!
//! | bytes | field | meaning |
//! | --- | --- | --- |
//! | 0..4 | frames | frames accepted |
//! | 4..8 | lost | frames missing (counter or sequence gaps) |
//! | 8..12 | crc_errors | candidates refused by the CRC |
//! | 12..16 | malformed | CRC (and tag) valid, payload no encoder emits |
//! | 16..20 | replays | authenticated frames refused for their counter |
//! | 20..24 | mac_failures | authenticated frames with a wrong tag |
//! | 24..28 | downgrades | valid unauthenticated frames refused by a keyed receiver |
//! | 28..32 | reorders | frames accepted late, inside the reorder window |
//!
//! Each is a u32, little-endian, counted since the vehicle daemon started and **saturating** at
//! 2³² − 1 (never wrapping: a flood cannot bring a counter back to a harmless-looking value). Every
//! value is valid, so a LinkStatus payload is never malformed.

use crate::stats::LinkStats;

/// Rate the vehicle sends LinkStatus at \[Hz\].
pub const LINK_STATUS_HZ: u32 = 1;

/// The vehicle decoder's counters, as sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct LinkStatus {
    /// Frames accepted.
    pub frames: u32,
    /// Frames missing according to the counters (sequence numbers on an unauthenticated link).
    pub lost: u32,
    /// Candidate frames whose CRC did not match.
    pub crc_errors: u32,
    /// Frames whose check matched but whose payload was invalid.
    pub malformed: u32,
    /// Authenticated frames refused as replays.
    pub replays: u32,
    /// Authenticated frames with a wrong tag.
    pub mac_failures: u32,
    /// Unauthenticated frames refused by a keyed receiver.
    pub downgrades: u32,
    /// Frames accepted out of order, inside the reorder window.
    pub reorders: u32,
}

impl LinkStatus {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 32;

    fn fields(&self) -> [u32; 8] {
        [
            self.frames,
            self.lost,
            self.crc_errors,
            self.malformed,
            self.replays,
            self.mac_failures,
            self.downgrades,
            self.reorders,
        ]
    }

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        for (i, v) in self.fields().into_iter().enumerate() {
            out[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Reads a payload (every byte pattern is valid).
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Self {
        let f = |i: usize| u32::from_le_bytes([b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]]);
        LinkStatus {
            frames: f(0),
            lost: f(1),
            crc_errors: f(2),
            malformed: f(3),
            replays: f(4),
            mac_failures: f(5),
            downgrades: f(6),
            reorders: f(7),
        }
    }
}

impl From<&LinkStats> for LinkStatus {
    fn from(s: &LinkStats) -> Self {
        let c = |v: u64| u32::try_from(v).unwrap_or(u32::MAX);
        LinkStatus {
            frames: c(s.frames),
            lost: c(s.lost),
            crc_errors: c(s.crc_errors),
            malformed: c(s.malformed),
            replays: c(s.replays),
            mac_failures: c(s.mac_failures),
            downgrades: c(s.downgrades),
            reorders: c(s.reorders),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::LINK_STATUS;

    #[test]
    fn known_good_bytes_and_saturation() {
        let mut out = [0u8; 32];
        LINK_STATUS.emit(&mut out);
        assert_eq!(&out[..8], &[0xE8, 0x03, 0, 0, 3, 0, 0, 0]);
        assert_eq!(&out[16..20], &[76, 0, 0, 0]);
        assert_eq!(LinkStatus::parse(&out), LINK_STATUS);
        let s = LinkStats {
            replays: u64::from(u32::MAX) + 5,
            downgrades: 7,
            ..LinkStats::default()
        };
        let l = LinkStatus::from(&s);
        assert_eq!((l.replays, l.downgrades), (u32::MAX, 7));
        assert_eq!(LinkStatus::parse(&[0xFF; 32]).frames, u32::MAX);
    }
}
