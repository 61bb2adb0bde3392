//! The trajectory preview (docs/protocol.md §4.11): the ground uploads an analytic description of
//! the reference before arm, in chunks; the vehicle acknowledges each chunk with what it holds; a
//! periodic mission-clock message ties the setpoints' sequence numbers to mission time.
//!
//! PreviewChunk (ground → vehicle), 19 bytes:
//!
//! | bytes | field | encoding |
//! | --- | --- | --- |
//! | 0 | upload | u8, the upload's id (a new id starts a new upload) |
//! | 1 | index | u8, 0..count |
//! | 2 | count | u8, 1..=[`MAX_CHUNKS`] |
//! | 3..19 | data | [`CHUNK_DATA_LEN`] bytes of the description's blob |
//!
//! PreviewAck (vehicle → ground), 8 bytes:
//!
//! | bytes | field | encoding |
//! | --- | --- | --- |
//! | 0 | upload | u8, the upload acknowledged |
//! | 1 | status | [`PreviewStatus`] code |
//! | 2..4 | received | u16 LE, bit i set: chunk i held |
//! | 4..8 | crc | u32 LE, CRC-32C of the assembled blob (accepted), else 0 |
//!
//! MissionClock (ground → vehicle), 5 bytes:
//!
//! | bytes | field | encoding |
//! | --- | --- | --- |
//! | 0 | seq | u8, the sequence number of a Setpoint frame already sent |
//! | 1..5 | t | u32 LE \[µs\], the mission time that setpoint was computed for modulo 2³² (wraps every 71.6 min, [`MissionClock::wire_time`]; the vehicle unwraps it against its last clock); [`MissionClock::WITHHELD_US`]: the ground is withholding setpoints |

use crate::DecodeError;

/// Blob bytes per chunk.
pub const CHUNK_DATA_LEN: usize = 16;
/// Most chunks of one upload (the `received` mask's width): 256 bytes of blob.
pub const MAX_CHUNKS: usize = 16;
/// Rate of MissionClock frames the ground sends \[Hz\] (docs/protocol.md §8).
pub const MISSION_CLOCK_HZ: u32 = 1;

/// One chunk of an upload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PreviewChunk {
    /// The upload's id.
    pub upload: u8,
    /// This chunk's index, `< count`.
    pub index: u8,
    /// Chunks in the upload, 1..=[`MAX_CHUNKS`].
    pub count: u8,
    /// The blob's bytes `16·index .. 16·index + 16`.
    pub data: [u8; CHUNK_DATA_LEN],
}

impl PreviewChunk {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 3 + CHUNK_DATA_LEN;

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[0] = self.upload;
        out[1] = self.index;
        out[2] = self.count;
        out[3..].copy_from_slice(&self.data);
    }

    /// Reads a payload; a count of 0 or above [`MAX_CHUNKS`], or an index not below it, is
    /// `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let (index, count) = (b[1], b[2]);
        if count == 0 || usize::from(count) > MAX_CHUNKS || index >= count {
            return Err(DecodeError::Malformed);
        }
        let mut data = [0u8; CHUNK_DATA_LEN];
        data.copy_from_slice(&b[3..]);
        Ok(PreviewChunk {
            upload: b[0],
            index,
            count,
            data,
        })
    }
}

/// What the vehicle holds of an upload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PreviewStatus {
    /// Chunks missing (see `received`). Code 0.
    Receiving,
    /// Complete and valid: the vehicle previews with it. Code 1.
    Accepted,
    /// Refused: the vehicle is armed (the reference cannot change under a flying vehicle). Code 2.
    RefusedArmed,
    /// Complete but not a valid description (format, bounds, non-finite). Code 3.
    Invalid,
}

impl PreviewStatus {
    /// Wire code.
    pub fn code(self) -> u8 {
        match self {
            PreviewStatus::Receiving => 0,
            PreviewStatus::Accepted => 1,
            PreviewStatus::RefusedArmed => 2,
            PreviewStatus::Invalid => 3,
        }
    }

    /// Inverse of [`Self::code`].
    pub fn from_code(code: u8) -> Result<Self, DecodeError> {
        Ok(match code {
            0 => PreviewStatus::Receiving,
            1 => PreviewStatus::Accepted,
            2 => PreviewStatus::RefusedArmed,
            3 => PreviewStatus::Invalid,
            _ => return Err(DecodeError::Malformed),
        })
    }
}

/// The vehicle's answer to a chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PreviewAck {
    /// The upload acknowledged.
    pub upload: u8,
    /// Its state.
    pub status: PreviewStatus,
    /// Bit i set: chunk i held.
    pub received: u16,
    /// CRC-32C of the assembled blob when accepted, else 0.
    pub crc: u32,
}

impl PreviewAck {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 8;

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[0] = self.upload;
        out[1] = self.status.code();
        out[2..4].copy_from_slice(&self.received.to_le_bytes());
        out[4..8].copy_from_slice(&self.crc.to_le_bytes());
    }

    /// Reads a payload; an unknown status is `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        Ok(PreviewAck {
            upload: b[0],
            status: PreviewStatus::from_code(b[1])?,
            received: u16::from_le_bytes([b[2], b[3]]),
            crc: u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
        })
    }
}

/// Which mission time a setpoint was computed for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MissionClock {
    /// Sequence number of the Setpoint frame named.
    pub seq: u8,
    /// Mission time it was computed for \[µs\], modulo 2³² ([`Self::wire_time`]), or
    /// [`Self::WITHHELD_US`].
    pub t_us: u32,
}

impl MissionClock {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 5;

    /// `t_us` of the "withheld" mark: the ground is withholding setpoints because it cannot see
    /// the vehicle (pose stale or lost), so a gap is not a lossy link and the vehicle must not fly
    /// its preview open loop through it. The ground never sends this time as a real one.
    pub const WITHHELD_US: u32 = u32::MAX;

    /// The `t_us` that carries mission time `mission_us` \[µs\]: its low 32 bits (the field
    /// wraps every 2³² µs = 71.6 min), except that a time whose low bits are the mark's is sent
    /// 1 µs early, as `WITHHELD_US − 1`: a real time is never the mark, and the early value stays
    /// in the same wrap cycle (no carry into the next), so every time below 2³² − 1 µs is sent as
    /// before the wrap was defined.
    pub fn wire_time(mission_us: u64) -> u32 {
        // Truncation intended: the low 32 bits.
        (mission_us as u32).min(Self::WITHHELD_US - 1)
    }

    /// The "withheld" mark ([`Self::WITHHELD_US`]).
    pub fn withheld() -> Self {
        MissionClock {
            seq: 0,
            t_us: Self::WITHHELD_US,
        }
    }

    /// Whether this is the "withheld" mark.
    pub fn is_withheld(&self) -> bool {
        self.t_us == Self::WITHHELD_US
    }

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[0] = self.seq;
        out[1..5].copy_from_slice(&self.t_us.to_le_bytes());
    }

    /// Reads a payload (every byte pattern is valid).
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Self {
        MissionClock {
            seq: b[0],
            t_us: u32::from_le_bytes([b[1], b[2], b[3], b[4]]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_good_bytes_and_round_trips() {
        let c = PreviewChunk {
            upload: 7,
            index: 2,
            count: 11,
            data: [0xAB; CHUNK_DATA_LEN],
        };
        let mut b = [0u8; PreviewChunk::WIRE_LEN];
        c.emit(&mut b);
        assert_eq!(&b[..4], &[7, 2, 11, 0xAB]);
        assert_eq!(PreviewChunk::parse(&b), Ok(c));
        for (index, count) in [(0, 0), (11, 11), (0, 17)] {
            let mut bad = b;
            bad[1] = index;
            bad[2] = count;
            assert_eq!(PreviewChunk::parse(&bad), Err(DecodeError::Malformed));
        }
        let a = PreviewAck {
            upload: 7,
            status: PreviewStatus::Accepted,
            received: 0x07FF,
            crc: 0x1234_5678,
        };
        let mut b = [0u8; PreviewAck::WIRE_LEN];
        a.emit(&mut b);
        assert_eq!(b, [7, 1, 0xFF, 0x07, 0x78, 0x56, 0x34, 0x12]);
        assert_eq!(PreviewAck::parse(&b), Ok(a));
        b[1] = 4;
        assert_eq!(PreviewAck::parse(&b), Err(DecodeError::Malformed));
        let m = MissionClock {
            seq: 0x42,
            t_us: 12_345_678,
        };
        let mut b = [0u8; MissionClock::WIRE_LEN];
        m.emit(&mut b);
        assert_eq!(b, [0x42, 0x4E, 0x61, 0xBC, 0x00]);
        assert_eq!(MissionClock::parse(&b), m);
    }

    #[test]
    fn the_wire_time_wraps_every_2_32_us_and_is_never_the_mark() {
        let w = 1u64 << 32;
        assert_eq!(MissionClock::wire_time(12_345_678), 12_345_678);
        assert_eq!(MissionClock::wire_time(w - 2), u32::MAX - 1);
        // The mark's bits: 1 µs early, in every cycle.
        for cycle in 0..3 {
            assert_eq!(MissionClock::wire_time(cycle * w + w - 1), u32::MAX - 1);
        }
        assert_eq!(MissionClock::wire_time(w), 0);
        assert_eq!(MissionClock::wire_time(w + 12_345_678), 12_345_678);
        assert_eq!(MissionClock::wire_time(2 * w + 5), 5);
        assert!(
            !MissionClock {
                seq: 0,
                t_us: MissionClock::wire_time(w - 1)
            }
            .is_withheld()
        );
    }
}
