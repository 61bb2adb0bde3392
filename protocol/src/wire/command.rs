//! Commands (ground → vehicle) and their acknowledgements (vehicle → ground).
//!
//! Command, 2 bytes: `kind` (1 = arm, 2 = disarm, 3 = kill, 4 = land), then `!kind` (its bitwise
//! complement). With the CRC-32C every Command frame carries (docs/protocol.md §4.4), a command born
//! from line noise needs a header byte, a valid kind, its complement and a 32-bit check to match.
//! CommandAck, 2 bytes: `kind`, then `accepted` (0 = refused, 1 = accepted).
//!
//! The ground station resends a command until it sees an ack of the same kind; commands are
//! idempotent (arming an armed vehicle is accepted again), so a lost ack costs nothing but a resend.

use crate::DecodeError;

/// What a command asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandKind {
    /// Start the motors (only with fresh setpoints). Code 1.
    Arm,
    /// Stop the motors (also clears a kill latch). Code 2.
    Disarm,
    /// Stop the motors immediately, whatever the state; latched until disarm. Code 3.
    Kill,
    /// Descend and disarm on touchdown. Code 4.
    Land,
}

impl CommandKind {
    /// Wire code (1..=4).
    pub fn code(self) -> u8 {
        match self {
            CommandKind::Arm => 1,
            CommandKind::Disarm => 2,
            CommandKind::Kill => 3,
            CommandKind::Land => 4,
        }
    }

    /// Inverse of [`CommandKind::code`].
    pub fn from_code(code: u8) -> Result<Self, DecodeError> {
        Ok(match code {
            1 => CommandKind::Arm,
            2 => CommandKind::Disarm,
            3 => CommandKind::Kill,
            4 => CommandKind::Land,
            _ => return Err(DecodeError::Malformed),
        })
    }
}

/// A command to the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Command {
    /// What to do.
    pub kind: CommandKind,
}

impl Command {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 2;

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[0] = self.kind.code();
        out[1] = !self.kind.code();
    }

    /// Reads a payload; unknown kinds and a second byte other than the complement of the first are
    /// `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        if b[1] != !b[0] {
            return Err(DecodeError::Malformed);
        }
        Ok(Command {
            kind: CommandKind::from_code(b[0])?,
        })
    }
}

/// The vehicle's answer to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandAck {
    /// The kind of command answered.
    pub kind: CommandKind,
    /// Whether the vehicle carried it out (e.g. arm is refused without fresh setpoints).
    pub accepted: bool,
}

impl CommandAck {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 2;

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[0] = self.kind.code();
        out[1] = u8::from(self.accepted);
    }

    /// Reads a payload; unknown kinds and `accepted` bytes other than 0/1 are `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let accepted = match b[1] {
            0 => false,
            1 => true,
            _ => return Err(DecodeError::Malformed),
        };
        Ok(CommandAck {
            kind: CommandKind::from_code(b[0])?,
            accepted,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const KINDS: [CommandKind; 4] = [
        CommandKind::Arm,
        CommandKind::Disarm,
        CommandKind::Kill,
        CommandKind::Land,
    ];

    #[test]
    fn known_good_bytes() {
        let mut out = [0u8; 2];
        Command {
            kind: CommandKind::Kill,
        }
        .emit(&mut out);
        assert_eq!(out, [0x03, 0xFC]);
        let mut out = [0u8; 2];
        CommandAck {
            kind: CommandKind::Arm,
            accepted: true,
        }
        .emit(&mut out);
        assert_eq!(out, [0x01, 0x01]);
        assert_eq!(
            CommandAck::parse(&[0x04, 0x00]),
            Ok(CommandAck {
                kind: CommandKind::Land,
                accepted: false
            })
        );
    }

    #[test]
    fn every_byte_round_trips_or_is_rejected() {
        let mut valid = 0;
        for b0 in 0..=255u8 {
            for b1 in 0..=255u8 {
                if let Ok(c) = Command::parse(&[b0, b1]) {
                    let mut out = [0u8; 2];
                    c.emit(&mut out);
                    assert_eq!(out, [b0, b1]);
                    valid += 1;
                }
            }
        }
        // 4 of the 65536 payloads are commands.
        assert_eq!(valid, 4);
        for kind in KINDS {
            for accepted in [false, true] {
                let ack = CommandAck { kind, accepted };
                let mut out = [0u8; 2];
                ack.emit(&mut out);
                assert_eq!(CommandAck::parse(&out), Ok(ack));
            }
        }
        assert_eq!(
            CommandAck::parse(&[0x01, 0x02]),
            Err(DecodeError::Malformed)
        );
        assert_eq!(
            CommandAck::parse(&[0x00, 0x01]),
            Err(DecodeError::Malformed)
        );
    }
}
