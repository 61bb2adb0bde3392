//! Vehicle state codes shared by heartbeat and telemetry: one byte, arming state in bits 0..4,
//! failsafe stage in bits 4..8.

use crate::DecodeError;

/// Arming state of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum ArmState {
    /// Motors stopped; an arm command with fresh setpoints may start them. Code 0.
    #[default]
    Disarmed,
    /// Motors follow the control law. Code 1.
    Armed,
    /// Descending to touchdown after a land command or failsafe; disarms on touchdown. Code 2.
    Landing,
    /// Motors stopped by a kill command; latched until a disarm. Code 3.
    Killed,
}

/// Link-loss stage of the onboard failsafe supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum FailsafeState {
    /// Setpoints are fresh. Code 0.
    #[default]
    Nominal,
    /// Setpoints stale: holding the last one, extrapolated by its rates. Code 1.
    Hold,
    /// Setpoints stale for longer: levelling and descending. Code 2.
    LevelDescend,
}

impl ArmState {
    /// Wire code (0..=3).
    pub fn code(self) -> u8 {
        match self {
            ArmState::Disarmed => 0,
            ArmState::Armed => 1,
            ArmState::Landing => 2,
            ArmState::Killed => 3,
        }
    }

    /// Inverse of [`ArmState::code`].
    pub fn from_code(code: u8) -> Result<Self, DecodeError> {
        Ok(match code {
            0 => ArmState::Disarmed,
            1 => ArmState::Armed,
            2 => ArmState::Landing,
            3 => ArmState::Killed,
            _ => return Err(DecodeError::Malformed),
        })
    }
}

impl FailsafeState {
    /// Wire code (0..=2).
    pub fn code(self) -> u8 {
        match self {
            FailsafeState::Nominal => 0,
            FailsafeState::Hold => 1,
            FailsafeState::LevelDescend => 2,
        }
    }

    /// Inverse of [`FailsafeState::code`].
    pub fn from_code(code: u8) -> Result<Self, DecodeError> {
        Ok(match code {
            0 => FailsafeState::Nominal,
            1 => FailsafeState::Hold,
            2 => FailsafeState::LevelDescend,
            _ => return Err(DecodeError::Malformed),
        })
    }
}

/// `arm | failsafe << 4`.
pub(crate) fn pack(arm: ArmState, failsafe: FailsafeState) -> u8 {
    arm.code() | failsafe.code() << 4
}

/// Inverse of [`pack`]; unknown codes in either nibble are malformed.
pub(crate) fn unpack(byte: u8) -> Result<(ArmState, FailsafeState), DecodeError> {
    Ok((
        ArmState::from_code(byte & 0x0F)?,
        FailsafeState::from_code(byte >> 4)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_good_bytes() {
        assert_eq!(pack(ArmState::Armed, FailsafeState::Hold), 0x11);
        assert_eq!(pack(ArmState::Killed, FailsafeState::LevelDescend), 0x23);
        assert_eq!(
            unpack(0x02),
            Ok((ArmState::Landing, FailsafeState::Nominal))
        );
        assert_eq!(unpack(0x04), Err(DecodeError::Malformed));
        assert_eq!(unpack(0x30), Err(DecodeError::Malformed));
    }

    #[test]
    fn every_byte_round_trips_or_is_rejected() {
        let mut valid = 0;
        for b in 0..=255u8 {
            if let Ok((a, f)) = unpack(b) {
                assert_eq!(pack(a, f), b);
                valid += 1;
            }
        }
        assert_eq!(valid, 4 * 3);
    }
}
