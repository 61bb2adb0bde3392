//! The UDP datagrams between sim-link and the ground daemon when the pose source is `sim`.
//!
//! Two datagrams, both little-endian, both starting with a 4-byte magic and a version byte:
//!
//! * [`PoseDatagram`] (sim-link → ground, 100 Hz): what a motion-capture system would report — position in
//!   NED and heading — plus the frame counter and how old the measurement already is when sent, so the
//!   ground can stamp it with its capture time.
//! * [`StatusDatagram`] (ground → sim-link, at the law rate): the mission clock and the reference the
//!   ground is tracking. sim-link needs the mission clock to apply the scenario's perturbations (17) at
//!   mission time and to score tracking error against the reference the ground really used.
//!
//! ```text
//! PoseDatagram, 48 bytes                      StatusDatagram, 72 bytes
//!  0..4   magic "QPOS"                          0..4   magic "QSTA"
//!  4      version = 1                           4      version = 1
//!  5..8   reserved, 0                           5      phase (MissionPhase::code)
//!  8..12  frame counter u32                     6..8   reserved, 0
//! 12..16  latency already elapsed u32 [µs]      8..16  mission time f64 [s] (NaN before takeoff)
//! 16..40  x, y, z f64 [m] (NED)                16..40  reference x, y, z f64 [m] (NED)
//! 40..48  ψ f64 [rad]                          40..48  reference ψ f64 [rad]
//!                                              48..56  frames sent so far u64
//!                                              56..72  β1z, β1ψ, β2x, β2y f32
//! ```

use core::time::Duration;

use nalgebra::Vector3;

const POSE_MAGIC: [u8; 4] = *b"QPOS";
const STATUS_MAGIC: [u8; 4] = *b"QSTA";
const VERSION: u8 = 1;

/// Length of an encoded [`PoseDatagram`] [bytes].
pub const POSE_LEN: usize = 48;
/// Length of an encoded [`StatusDatagram`] [bytes].
pub const STATUS_LEN: usize = 72;

/// Why a datagram was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    /// Not the expected length.
    #[error("datagram is {got} bytes, expected {want}")]
    Length {
        /// Bytes received.
        got: usize,
        /// Bytes expected.
        want: usize,
    },
    /// Wrong magic: not one of ours.
    #[error("datagram magic {0:02x?} is not ours")]
    Magic([u8; 4]),
    /// A version this build does not speak.
    #[error("datagram version {0} is not supported (this build speaks 1)")]
    Version(u8),
    /// A field that must be finite is not.
    #[error("datagram carries a non-finite value")]
    NotFinite,
}

/// One motion-capture sample as sim-link sends it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseDatagram {
    /// Frame counter, +1 per capture [frames].
    pub frame: u32,
    /// How long ago the sample was captured when the datagram left sim-link [s].
    pub latency: Duration,
    /// Position in NED [m].
    pub pos: Vector3<f64>,
    /// Heading ψ [rad].
    pub psi: f64,
}

impl PoseDatagram {
    /// Encodes into exactly [`POSE_LEN`] bytes.
    pub fn encode(&self) -> [u8; POSE_LEN] {
        let mut b = [0u8; POSE_LEN];
        b[0..4].copy_from_slice(&POSE_MAGIC);
        b[4] = VERSION;
        b[8..12].copy_from_slice(&self.frame.to_le_bytes());
        let us = u32::try_from(self.latency.as_micros()).unwrap_or(u32::MAX);
        b[12..16].copy_from_slice(&us.to_le_bytes());
        put_f64s(&mut b[16..40], self.pos.as_slice());
        b[40..48].copy_from_slice(&self.psi.to_le_bytes());
        b
    }

    /// Decodes and validates one datagram.
    pub fn decode(b: &[u8]) -> Result<Self, WireError> {
        check_header(b, POSE_LEN, POSE_MAGIC)?;
        let frame = u32::from_le_bytes([b[8], b[9], b[10], b[11]]);
        let latency =
            Duration::from_micros(u64::from(u32::from_le_bytes([b[12], b[13], b[14], b[15]])));
        let pos = Vector3::new(f64_at(b, 16), f64_at(b, 24), f64_at(b, 32));
        let psi = f64_at(b, 40);
        if !pos.iter().all(|v| v.is_finite()) || !psi.is_finite() {
            return Err(WireError::NotFinite);
        }
        Ok(Self {
            frame,
            latency,
            pos,
            psi,
        })
    }
}

/// The ground's mission clock and reference, sent back to sim-link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusDatagram {
    /// [`crate::station::MissionPhase`] as its wire code.
    pub phase: u8,
    /// Mission time [s]; NaN while the mission has not started.
    pub mission_t: f64,
    /// Reference position in NED [m].
    pub ref_pos: Vector3<f64>,
    /// Reference heading [rad].
    pub ref_psi: f64,
    /// Setpoint frames sent so far [frames].
    pub frames_sent: u64,
    /// The ground law's extended states [β1z, β1ψ, β2x, β2y] [m/s², rad/s², m/s², m/s²].
    pub beta12: [f32; 4],
}

impl StatusDatagram {
    /// Encodes into exactly [`STATUS_LEN`] bytes.
    pub fn encode(&self) -> [u8; STATUS_LEN] {
        let mut b = [0u8; STATUS_LEN];
        b[0..4].copy_from_slice(&STATUS_MAGIC);
        b[4] = VERSION;
        b[5] = self.phase;
        b[8..16].copy_from_slice(&self.mission_t.to_le_bytes());
        put_f64s(&mut b[16..40], self.ref_pos.as_slice());
        b[40..48].copy_from_slice(&self.ref_psi.to_le_bytes());
        b[48..56].copy_from_slice(&self.frames_sent.to_le_bytes());
        for (i, v) in self.beta12.iter().enumerate() {
            b[56 + 4 * i..60 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
        b
    }

    /// Decodes and validates one datagram (mission time may be NaN, the reference may not).
    pub fn decode(b: &[u8]) -> Result<Self, WireError> {
        check_header(b, STATUS_LEN, STATUS_MAGIC)?;
        let ref_pos = Vector3::new(f64_at(b, 16), f64_at(b, 24), f64_at(b, 32));
        let ref_psi = f64_at(b, 40);
        if !ref_pos.iter().all(|v| v.is_finite()) || !ref_psi.is_finite() {
            return Err(WireError::NotFinite);
        }
        let mut frames = [0u8; 8];
        frames.copy_from_slice(&b[48..56]);
        let mut beta12 = [0f32; 4];
        for (i, v) in beta12.iter_mut().enumerate() {
            let at = 56 + 4 * i;
            *v = f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
        }
        Ok(Self {
            beta12,
            phase: b[5],
            mission_t: f64_at(b, 8),
            ref_pos,
            ref_psi,
            frames_sent: u64::from_le_bytes(frames),
        })
    }
}

fn check_header(b: &[u8], len: usize, magic: [u8; 4]) -> Result<(), WireError> {
    if b.len() != len {
        return Err(WireError::Length {
            got: b.len(),
            want: len,
        });
    }
    let got = [b[0], b[1], b[2], b[3]];
    if got != magic {
        return Err(WireError::Magic(got));
    }
    if b[4] != VERSION {
        return Err(WireError::Version(b[4]));
    }
    Ok(())
}

fn put_f64s(dst: &mut [u8], vals: &[f64]) {
    for (chunk, v) in dst.chunks_exact_mut(8).zip(vals) {
        chunk.copy_from_slice(&v.to_le_bytes());
    }
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    f64::from_le_bytes(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_known_bytes() {
        let d = PoseDatagram {
            frame: 0x0102_0304,
            latency: Duration::from_micros(10_000),
            pos: Vector3::new(1.0, -2.0, -0.5),
            psi: 0.25,
        };
        let b = d.encode();
        assert_eq!(&b[0..16], b"QPOS\x01\0\0\0\x04\x03\x02\x01\x10\x27\0\0");
        // 1.0 as f64 little-endian.
        assert_eq!(&b[16..24], &[0, 0, 0, 0, 0, 0, 0xF0, 0x3F]);
        assert_eq!(PoseDatagram::decode(&b), Ok(d));
    }

    #[test]
    fn status_round_trips_with_nan_mission_time() {
        let s = StatusDatagram {
            phase: 2,
            mission_t: f64::NAN,
            ref_pos: Vector3::new(0.0, 0.0, -1.0),
            ref_psi: 0.0,
            frames_sent: 7,
            beta12: [0.5, -0.25, 0.0, 1.0],
        };
        let back = StatusDatagram::decode(&s.encode()).expect("decodes");
        assert!(back.mission_t.is_nan());
        assert_eq!(back.frames_sent, 7);
        assert_eq!(back.ref_pos, s.ref_pos);
        assert_eq!(back.beta12, s.beta12);
    }

    #[test]
    fn rejects_bad_datagrams() {
        let mut b = PoseDatagram {
            frame: 1,
            latency: Duration::ZERO,
            pos: Vector3::zeros(),
            psi: 0.0,
        }
        .encode();
        assert!(matches!(
            PoseDatagram::decode(&b[..40]),
            Err(WireError::Length { .. })
        ));
        b[4] = 9;
        assert_eq!(PoseDatagram::decode(&b), Err(WireError::Version(9)));
        b[4] = 1;
        b[16..24].copy_from_slice(&f64::INFINITY.to_le_bytes());
        assert_eq!(PoseDatagram::decode(&b), Err(WireError::NotFinite));
        b[0] = b'X';
        assert!(matches!(PoseDatagram::decode(&b), Err(WireError::Magic(_))));
        assert!(StatusDatagram::decode(&[0u8; STATUS_LEN]).is_err());
    }
}
