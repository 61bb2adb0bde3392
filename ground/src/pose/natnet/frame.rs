//! NatNet frame-of-data parsing (message id 7), all of it: the rigid bodies this crate flies on, and
//! the frame suffix whose high-resolution stamps give the per-frame latency.
//!
//! Layout (little-endian), NatNet 3.0 and later; `[n]` marks the section byte count of 4.1+:
//!
//! ```text
//! u16 message id (7), u16 payload length [bytes] (counts everything after the header, EOD tag included)
//! i32 frame number
//! i32 marker sets [n], per set: name (NUL-terminated), i32 markers, markers × 3 f32
//! i32 legacy other markers [n], × 3 f32
//! i32 rigid bodies [n], × 38 bytes: i32 id, 3 f32 position [m], 4 f32 quaternion (qx qy qz qw),
//!     f32 mean marker error [m], i16 params (bit 0: tracking valid)
//! i32 skeletons [n], per skeleton: i32 id, i32 bodies, bodies × 38 bytes
//! (4.1+) i32 assets [n], skipped by their byte count
//! i32 labeled markers [n], × 26 bytes: i32 id, 3 f32, f32 size, i16 params, f32 residual
//! i32 force plates [n], per plate: i32 id, i32 channels, per channel: i32 frames, frames × f32
//! i32 devices [n], same shape as force plates
//! u32 timecode, u32 timecode sub-frame, f64 timestamp [s],
//! u64 camera mid-exposure, u64 camera data received, u64 transmit [host clock ticks],
//! (4.1+) u32 precision timestamp [s], u32 precision fraction [2⁻³² s],
//! i16 params (bit 0 recording, bit 1 tracked models changed),
//! i32 end-of-data tag (0)
//! ```
//!
//! Every Motive frame ends with the 4-byte end-of-data tag and its header length counts it
//! (NaturalPoint's PacketClient reads params at `nBytes - 6`). A frame that stops right after the
//! params, as sim-link and the fixtures used to write, is accepted too: nothing is lost without the
//! tag. Any other amount of trailing data is an error, since it means the layout was misread.

use super::version::NatNetVersion;

/// `NAT_FRAMEOFDATA`.
pub const MESSAGE_FRAME_OF_DATA: u16 = 7;
/// Bytes of one rigid body in NatNet 3.0+.
pub const RIGID_BODY_LEN: usize = 38;
/// Bytes of one labeled marker in NatNet 3.0+.
pub const LABELED_MARKER_LEN: usize = 26;
/// Bytes of the end-of-data tag.
pub const EOD_LEN: usize = 4;

/// Why a packet was not a usable frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NatNetError {
    /// Shorter than its own header or than what its counts promise.
    #[error("NatNet packet truncated at byte {0}")]
    Truncated(usize),
    /// A message other than frame-of-data (server info, model definitions, ...).
    #[error("NatNet message id {0} is not a frame of data")]
    NotFrame(u16),
    /// The header's length disagrees with the datagram.
    #[error("NatNet header says {header} payload bytes, datagram has {actual}")]
    Length {
        /// Length from the header [bytes].
        header: usize,
        /// Payload bytes present [bytes].
        actual: usize,
    },
    /// A count that is negative or absurd.
    #[error("NatNet count {0} is out of range")]
    Count(i32),
    /// A 4.1+ section whose byte count disagrees with its content.
    #[error("NatNet section byte count {declared} disagrees with its content ({parsed} bytes)")]
    SectionSize {
        /// Declared [bytes].
        declared: i32,
        /// Parsed [bytes].
        parsed: usize,
    },
    /// Bytes left after the suffix that are not an end-of-data tag: the layout was misread.
    #[error("{0} bytes after the frame suffix (expected 0 or a 4-byte end-of-data tag)")]
    Trailing(usize),
}

/// One rigid body from a frame, still in Motive's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidBody {
    /// Streaming id set in Motive's rigid-body properties.
    pub id: i32,
    /// Position [m], Motive frame.
    pub pos: [f32; 3],
    /// Orientation quaternion (qx, qy, qz, qw), Motive frame.
    pub quat: [f32; 4],
    /// Mean marker error [m].
    pub mean_error: f32,
    /// Whether Motive tracked the body in this frame.
    pub tracking_valid: bool,
}

/// The frame suffix's clocks.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameStamps {
    /// Motive's software timestamp [s].
    pub timestamp: f64,
    /// Camera mid-exposure [host clock ticks].
    pub mid_exposure: u64,
    /// Camera data received by the host [host clock ticks].
    pub data_received: u64,
    /// Frame handed to the network [host clock ticks].
    pub transmit: u64,
}

impl FrameStamps {
    /// The server's system latency, mid-exposure to transmit [s], with the host clock's frequency
    /// [ticks/s] from `NAT_SERVERINFO`; `None` when the stamps are absent (zero), out of order, or
    /// implausible (over 1 s).
    pub fn system_latency(&self, clock_hz: u64) -> Option<f64> {
        if clock_hz == 0 || self.mid_exposure == 0 || self.transmit < self.mid_exposure {
            return None;
        }
        let s = (self.transmit - self.mid_exposure) as f64 / clock_hz as f64;
        (s < 1.0).then_some(s)
    }
}

/// A parsed frame of data.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Motive's frame counter.
    pub frame_number: i32,
    /// Every rigid body in the frame (skeleton bones not included).
    pub rigid_bodies: Vec<RigidBody>,
    /// The suffix's clocks.
    pub stamps: FrameStamps,
    /// The suffix's params (bit 0 recording, bit 1 tracked models changed).
    pub params: u16,
    /// Whether the frame ended with the end-of-data tag.
    pub has_eod: bool,
}

impl Frame {
    /// The body with streaming id `id`, if present.
    pub fn body(&self, id: i32) -> Option<&RigidBody> {
        self.rigid_bodies.iter().find(|b| b.id == id)
    }

    /// Whether Motive flagged a change of the tracked model list (re-read the model definitions).
    pub fn models_changed(&self) -> bool {
        self.params & 0x02 != 0
    }
}

pub(crate) struct Reader<'a> {
    pub(crate) b: &'a [u8],
    pub(crate) at: usize,
}

impl<'a> Reader<'a> {
    pub(crate) fn take(&mut self, n: usize) -> Result<&'a [u8], NatNetError> {
        let end = self
            .at
            .checked_add(n)
            .ok_or(NatNetError::Truncated(self.at))?;
        let s = self
            .b
            .get(self.at..end)
            .ok_or(NatNetError::Truncated(self.at))?;
        self.at = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], NatNetError> {
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }
    pub(crate) fn i32(&mut self) -> Result<i32, NatNetError> {
        Ok(i32::from_le_bytes(self.array()?))
    }
    pub(crate) fn u16(&mut self) -> Result<u16, NatNetError> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, NatNetError> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    pub(crate) fn f32(&mut self) -> Result<f32, NatNetError> {
        Ok(f32::from_le_bytes(self.array()?))
    }
    fn f64(&mut self) -> Result<f64, NatNetError> {
        Ok(f64::from_le_bytes(self.array()?))
    }
    pub(crate) fn count(&mut self) -> Result<usize, NatNetError> {
        let n = self.i32()?;
        // A datagram is at most 64 KiB, so no honest section holds more than that many entries.
        if !(0..=65_536).contains(&n) {
            return Err(NatNetError::Count(n));
        }
        Ok(n as usize)
    }
    pub(crate) fn cstr(&mut self) -> Result<&'a [u8], NatNetError> {
        let rest = self
            .b
            .get(self.at..)
            .ok_or(NatNetError::Truncated(self.at))?;
        let nul = rest
            .iter()
            .position(|&c| c == 0)
            .ok_or(NatNetError::Truncated(self.b.len()))?;
        self.at += nul + 1;
        Ok(&rest[..nul])
    }
    pub(crate) fn remaining(&self) -> usize {
        self.b.len().saturating_sub(self.at)
    }
}

/// A section count and, in 4.1+, its byte count.
fn section_head(r: &mut Reader<'_>, v: NatNetVersion) -> Result<(usize, Option<i32>), NatNetError> {
    let n = r.count()?;
    let size = if v.has_section_sizes() {
        Some(r.i32()?)
    } else {
        None
    };
    Ok((n, size))
}

/// Checks a parsed 4.1+ section against its byte count.
fn check_size(size: Option<i32>, start: usize, r: &Reader<'_>) -> Result<(), NatNetError> {
    match size {
        Some(d) if usize::try_from(d).ok() != Some(r.at - start) => Err(NatNetError::SectionSize {
            declared: d,
            parsed: r.at - start,
        }),
        _ => Ok(()),
    }
}

/// Skips a section: by its byte count when there is one, else with `walk` (which parses it).
fn skip_section(
    r: &mut Reader<'_>,
    v: NatNetVersion,
    walk: impl FnOnce(&mut Reader<'_>, usize) -> Result<(), NatNetError>,
) -> Result<(), NatNetError> {
    let (n, size) = section_head(r, v)?;
    let start = r.at;
    walk(r, n)?;
    check_size(size, start, r)
}

fn rigid_body(r: &mut Reader<'_>) -> Result<RigidBody, NatNetError> {
    let id = r.i32()?;
    let pos = [r.f32()?, r.f32()?, r.f32()?];
    let quat = [r.f32()?, r.f32()?, r.f32()?, r.f32()?];
    let mean_error = r.f32()?;
    let params = r.u16()?;
    Ok(RigidBody {
        id,
        pos,
        quat,
        mean_error,
        tracking_valid: params & 1 != 0,
    })
}

/// Force plates and devices: per item an id and channels of f32 frames.
fn channels(r: &mut Reader<'_>, n: usize) -> Result<(), NatNetError> {
    for _ in 0..n {
        r.i32()?;
        let ch = r.count()?;
        for _ in 0..ch {
            let frames = r.count()?;
            r.take(frames * 4)?;
        }
    }
    Ok(())
}

/// Parses one UDP datagram from the data port (or, in unicast, the command port) as `version`.
pub fn parse_frame(datagram: &[u8], version: NatNetVersion) -> Result<Frame, NatNetError> {
    let mut r = Reader { b: datagram, at: 0 };
    let id = r.u16()?;
    let len = usize::from(r.u16()?);
    if id != MESSAGE_FRAME_OF_DATA {
        return Err(NatNetError::NotFrame(id));
    }
    if len > datagram.len() - 4 {
        return Err(NatNetError::Length {
            header: len,
            actual: datagram.len() - 4,
        });
    }
    // Parse only inside the declared payload.
    let mut r = Reader {
        b: &datagram[..4 + len],
        at: 4,
    };
    let v = version;
    let frame_number = r.i32()?;
    skip_section(&mut r, v, |r, n| {
        for _ in 0..n {
            r.cstr()?;
            let m = r.count()?;
            r.take(m * 12)?;
        }
        Ok(())
    })?;
    skip_section(&mut r, v, |r, n| r.take(n * 12).map(|_| ()))?;
    let (bodies, size) = section_head(&mut r, v)?;
    let start = r.at;
    let mut rigid_bodies = Vec::with_capacity(bodies.min(64));
    for _ in 0..bodies {
        rigid_bodies.push(rigid_body(&mut r)?);
    }
    check_size(size, start, &r)?;
    skip_section(&mut r, v, |r, n| {
        for _ in 0..n {
            r.i32()?;
            let b = r.count()?;
            r.take(b * RIGID_BODY_LEN)?;
        }
        Ok(())
    })?;
    if v.has_assets() {
        // Always 4.1+, so always sized: skip by the byte count.
        let (_, size) = section_head(&mut r, v)?;
        let size = size.unwrap_or(0);
        r.take(usize::try_from(size).map_err(|_| NatNetError::Count(size))?)?;
    }
    skip_section(&mut r, v, |r, n| r.take(n * LABELED_MARKER_LEN).map(|_| ()))?;
    skip_section(&mut r, v, channels)?; // force plates
    skip_section(&mut r, v, channels)?; // devices
    r.take(8)?; // timecode, sub-frame
    let stamps = FrameStamps {
        timestamp: r.f64()?,
        mid_exposure: r.u64()?,
        data_received: r.u64()?,
        transmit: r.u64()?,
    };
    if v.has_precision_timestamp() {
        r.take(8)?;
    }
    let params = r.u16()?;
    let has_eod = match r.remaining() {
        0 => false,
        EOD_LEN => true,
        n => return Err(NatNetError::Trailing(n)),
    };
    Ok(Frame {
        frame_number,
        rigid_bodies,
        stamps,
        params,
        has_eod,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_other_messages_and_truncation() {
        let v = NatNetVersion::V3;
        assert_eq!(parse_frame(&[1, 0, 0, 0], v), Err(NatNetError::NotFrame(1)));
        assert!(matches!(
            parse_frame(&[7, 0, 200, 0, 1, 2], v),
            Err(NatNetError::Length { .. })
        ));
        // Header fine, payload promises one marker set but ends.
        let p = [7u8, 0, 8, 0, 1, 0, 0, 0, 1, 0, 0, 0];
        assert!(matches!(parse_frame(&p, v), Err(NatNetError::Truncated(_))));
        let p = [7u8, 0, 8, 0, 1, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF];
        assert_eq!(parse_frame(&p, v), Err(NatNetError::Count(-1)));
        assert!(parse_frame(&[7], v).is_err());
    }

    #[test]
    fn stamps_give_the_system_latency() {
        let s = FrameStamps {
            timestamp: 1.0,
            mid_exposure: 10_000_000,
            data_received: 10_030_000,
            transmit: 10_055_000,
        };
        let l = s.system_latency(10_000_000).expect("latency");
        assert!((l - 0.0055).abs() < 1e-12, "{l}");
        assert_eq!(s.system_latency(0), None);
        assert_eq!(FrameStamps::default().system_latency(10_000_000), None);
        let backwards = FrameStamps { transmit: 1, ..s };
        assert_eq!(backwards.system_latency(10_000_000), None);
        let stale = FrameStamps {
            transmit: s.mid_exposure + 20_000_000,
            ..s
        };
        assert_eq!(stale.system_latency(10_000_000), None);
    }
}
