//! Heartbeat (both ways, 1–5 Hz): who is talking, how long it has been up, and its view of the vehicle
//! state. 6 bytes:
//!
//! | bytes | field | encoding |
//! | --- | --- | --- |
//! | 0 | role | 0 = ground, 1 = vehicle |
//! | 1 | state | arm code (bits 0..4) \| failsafe code << 4 |
//! | 2..6 | uptime | u32 LE \[ms\], wraps after 49.7 days |

use super::state::{ArmState, FailsafeState, pack, unpack};
use crate::DecodeError;

mod field {
    pub const ROLE: usize = 0;
    pub const STATE: usize = 1;
    pub const UPTIME: core::ops::Range<usize> = 2..6;
}

/// Which end sent a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Role {
    /// The ground station. Code 0.
    #[default]
    Ground,
    /// The vehicle. Code 1.
    Vehicle,
}

/// Liveness message. The ground station sends the vehicle state it last saw (or `Disarmed`/`Nominal`
/// before any telemetry); the vehicle sends its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Heartbeat {
    /// Sender.
    pub role: Role,
    /// Time since the sender started \[ms\], wrapping.
    pub uptime_ms: u32,
    /// Arming state.
    pub arm: ArmState,
    /// Failsafe stage.
    pub failsafe: FailsafeState,
}

impl Heartbeat {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 6;

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[field::ROLE] = match self.role {
            Role::Ground => 0,
            Role::Vehicle => 1,
        };
        out[field::STATE] = pack(self.arm, self.failsafe);
        out[field::UPTIME].copy_from_slice(&self.uptime_ms.to_le_bytes());
    }

    /// Reads a payload; unknown role or state codes are `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let role = match b[field::ROLE] {
            0 => Role::Ground,
            1 => Role::Vehicle,
            _ => return Err(DecodeError::Malformed),
        };
        let (arm, failsafe) = unpack(b[field::STATE])?;
        let uptime_ms = u32::from_le_bytes([b[2], b[3], b[4], b[5]]);
        Ok(Heartbeat {
            role,
            uptime_ms,
            arm,
            failsafe,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_good_bytes() {
        let hb = Heartbeat {
            role: Role::Vehicle,
            uptime_ms: 123_456,
            arm: ArmState::Armed,
            failsafe: FailsafeState::Nominal,
        };
        let bytes = [0x01, 0x01, 0x40, 0xE2, 0x01, 0x00];
        let mut out = [0u8; 6];
        hb.emit(&mut out);
        assert_eq!(out, bytes);
        assert_eq!(Heartbeat::parse(&bytes), Ok(hb));
    }

    #[test]
    fn rejects_unknown_codes() {
        assert_eq!(
            Heartbeat::parse(&[2, 0, 0, 0, 0, 0]),
            Err(DecodeError::Malformed)
        );
        assert_eq!(
            Heartbeat::parse(&[0, 0x05, 0, 0, 0, 0]),
            Err(DecodeError::Malformed)
        );
    }

    #[test]
    fn round_trips_extremes() {
        for uptime_ms in [0, 1, u32::MAX] {
            let hb = Heartbeat {
                uptime_ms,
                arm: ArmState::Killed,
                failsafe: FailsafeState::LevelDescend,
                ..Default::default()
            };
            let mut out = [0u8; 6];
            hb.emit(&mut out);
            assert_eq!(Heartbeat::parse(&out), Ok(hb));
        }
    }
}
