//! Link statistics kept by the [`crate::Decoder`].

use crate::wire::telemetry::LinkCounters;

/// What the decoder has seen since it was created. All counts saturate at `u64::MAX` (never in practice).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct LinkStats {
    /// Valid frames decoded.
    pub frames: u64,
    /// Frames missing according to the sequence numbers: a forward jump of `d` (1 ≤ d ≤ 128) counts
    /// `d - 1`; a repeat or a backwards jump (sender restart) counts nothing.
    pub lost: u64,
    /// Candidate frames (valid header byte, full length received) whose CRC did not match.
    pub crc_errors: u64,
    /// Times a valid frame was decoded after one or more bytes had been discarded.
    pub resyncs: u64,
    /// Bytes that were not part of any valid frame.
    pub bytes_discarded: u64,
    /// Candidate frames whose CRC matched but whose payload held a value no encoder emits; counted
    /// separately because, past the CRC, this means a collision or a non-conforming sender.
    pub malformed: u64,
    /// Keyed links: authenticated frames refused because their counter was at or below the
    /// highest accepted one (outside the reorder window, or seen already). Never counted as lost.
    pub replays: u64,
    /// Keyed links: authenticated frames with a valid CRC and a wrong tag.
    pub mac_failures: u64,
    /// Keyed links: valid version-1 (unauthenticated) frames, all refused.
    pub downgrades: u64,
    /// Keyed links: frames accepted late, inside the reorder window (not counted as lost).
    pub reorders: u64,
}

/// The counts as the daemons log them: `frames N lost N crc_errors N malformed N replays N
/// mac_failures N downgrades N reorders N resyncs N`.
impl core::fmt::Display for LinkStats {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "frames {} lost {} crc_errors {} malformed {} replays {} mac_failures {} downgrades {} \
             reorders {} resyncs {}",
            self.frames,
            self.lost,
            self.crc_errors,
            self.malformed,
            self.replays,
            self.mac_failures,
            self.downgrades,
            self.reorders,
            self.resyncs
        )
    }
}

impl LinkStats {
    /// The 16-bit wrapping counters sent in telemetry.
    pub fn counters(&self) -> LinkCounters {
        LinkCounters {
            received: self.frames as u16,
            lost: self.lost as u16,
            crc_errors: self.crc_errors as u16,
            resyncs: self.resyncs as u16,
        }
    }
}
