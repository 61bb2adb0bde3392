//! Commands (ground → vehicle) and their acknowledgements (vehicle → ground).
//!
//! Command, 2 bytes: `kind` (1 = arm, 2 = disarm, 3 = kill, 4 = land), then `!kind` (its bitwise
//! complement). With the CRC-32C every Command frame carries (docs/protocol.md §4.4), a command born
//! from line noise needs a header byte, a valid kind, its complement and a 32-bit check to match.
//! CommandAck, 2 bytes: `kind`, then a status: 1 = accepted, 0 = refused without a reason (vehicles
//! before the reason codes), 2..=8 and 0x10..=0x18 refused for a named [`RefusalReason`].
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

/// Why the vehicle refused a command: byte 1 of a [`CommandAck`] (docs/protocol.md §4.4).
///
/// Codes 2..=8 are the supervisor's refusals, 0x10..=0x18 the onboard pre-flight checks
/// ([`PreflightCheck`]); 9..=0x0F and 0x19..=0xFF are not assigned (malformed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum RefusalReason {
    /// Refused, no reason given: what a vehicle from before the reason codes sends. Code 0.
    Unspecified,
    /// Arm without a setpoint within the vehicle's `stale_after_s`. Code 2.
    StaleSetpoints,
    /// Arm without an IMU sample within the vehicle's `imu_timeout_s`. Code 3.
    StaleImu,
    /// Arm tilted beyond the vehicle's `arm_max_tilt`. Code 4.
    NotLevel,
    /// Land while disarmed. Code 5.
    NotFlying,
    /// Arm or Land while killed (a Disarm clears the kill). Code 6.
    Killed,
    /// Arm of a vehicle flying the PID baseline before the ground asked which controller it
    /// runs (docs/baseline.md). Code 7.
    ControllerUnconfirmed,
    /// Arm while armed or landing (past the window in which a resend is accepted again). Code 8.
    AlreadyArmed,
    /// Arm refused by the onboard pre-flight check named. Codes 0x10..=0x18.
    Preflight(PreflightCheck),
}

/// Which onboard pre-flight check refused an Arm (the vehicle's `preflight.rs`); the code is
/// `0x10 + index` in this order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PreflightCheck {
    /// The vehicle's serial port is not open. Code 0x10.
    NoLink,
    /// No IMU sample in the last second. Code 0x11.
    NoImu,
    /// The gyro's start-up bias calibration has not finished. Code 0x12.
    GyroNotCalibrated,
    /// A gyro rate above the stillness limit in the last second. Code 0x13.
    GyroNotStill,
    /// Too many loop deadlines missed in the last second. Code 0x14.
    LoopMissedTicks,
    /// A loop tick took longer than its period in the last second. Code 0x15.
    LoopOverrun,
    /// Motor (PWM) writes failed in the last second. Code 0x16.
    PwmWritesFailing,
    /// A battery input is configured but gives no fresh reading. Code 0x17.
    NoBatteryReading,
    /// The pack voltage is below the arming minimum. Code 0x18.
    BatteryLow,
}

impl PreflightCheck {
    /// Every check, in code order (`ALL[i]` has code `0x10 + i`).
    pub const ALL: [PreflightCheck; 9] = [
        PreflightCheck::NoLink,
        PreflightCheck::NoImu,
        PreflightCheck::GyroNotCalibrated,
        PreflightCheck::GyroNotStill,
        PreflightCheck::LoopMissedTicks,
        PreflightCheck::LoopOverrun,
        PreflightCheck::PwmWritesFailing,
        PreflightCheck::NoBatteryReading,
        PreflightCheck::BatteryLow,
    ];
}

/// First pre-flight code.
const PREFLIGHT_CODE0: u8 = 0x10;

impl RefusalReason {
    /// Whether the refusal is for something that passes by itself within a second: setpoints not
    /// (yet) heard (a loss burst at the arm, a slow start), or the loop missing deadlines or
    /// overrunning (a scheduling stall). The ground resends such an Arm a few times; every other
    /// reason needs a person (level the vehicle, calibrate, charge, clear the kill).
    pub fn is_transient(self) -> bool {
        matches!(
            self,
            RefusalReason::StaleSetpoints
                | RefusalReason::Preflight(
                    PreflightCheck::LoopMissedTicks | PreflightCheck::LoopOverrun
                )
        )
    }

    /// Wire code (byte 1 of the ack): 0, 2..=8 or 0x10..=0x18.
    pub fn code(self) -> u8 {
        match self {
            RefusalReason::Unspecified => 0,
            RefusalReason::StaleSetpoints => 2,
            RefusalReason::StaleImu => 3,
            RefusalReason::NotLevel => 4,
            RefusalReason::NotFlying => 5,
            RefusalReason::Killed => 6,
            RefusalReason::ControllerUnconfirmed => 7,
            RefusalReason::AlreadyArmed => 8,
            RefusalReason::Preflight(c) => PREFLIGHT_CODE0 + c as u8,
        }
    }

    /// Inverse of [`RefusalReason::code`]; 1 (accepted) and unassigned codes are `Malformed`.
    pub fn from_code(code: u8) -> Result<Self, DecodeError> {
        Ok(match code {
            0 => RefusalReason::Unspecified,
            2 => RefusalReason::StaleSetpoints,
            3 => RefusalReason::StaleImu,
            4 => RefusalReason::NotLevel,
            5 => RefusalReason::NotFlying,
            6 => RefusalReason::Killed,
            7 => RefusalReason::ControllerUnconfirmed,
            8 => RefusalReason::AlreadyArmed,
            c => RefusalReason::Preflight(
                *PreflightCheck::ALL
                    .get(usize::from(c.wrapping_sub(PREFLIGHT_CODE0)))
                    .ok_or(DecodeError::Malformed)?,
            ),
        })
    }

    /// What an operator reads, e.g. "pre-flight failed: gyro not calibrated".
    pub fn text(self) -> &'static str {
        match self {
            RefusalReason::Unspecified => "no reason given (see the vehicle's log)",
            RefusalReason::StaleSetpoints => "no fresh setpoints",
            RefusalReason::StaleImu => "no fresh IMU sample",
            RefusalReason::NotLevel => "not level",
            RefusalReason::NotFlying => "not flying",
            RefusalReason::Killed => "killed (a disarm clears it)",
            RefusalReason::ControllerUnconfirmed => {
                "controller not confirmed (the ground did not ask which controller it runs)"
            }
            RefusalReason::AlreadyArmed => "already armed",
            RefusalReason::Preflight(c) => match c {
                PreflightCheck::NoLink => "pre-flight failed: no link",
                PreflightCheck::NoImu => "pre-flight failed: no IMU sample",
                PreflightCheck::GyroNotCalibrated => "pre-flight failed: gyro not calibrated",
                PreflightCheck::GyroNotStill => "pre-flight failed: gyro not still",
                PreflightCheck::LoopMissedTicks => "pre-flight failed: loop missing deadlines",
                PreflightCheck::LoopOverrun => "pre-flight failed: loop overrunning its period",
                PreflightCheck::PwmWritesFailing => "pre-flight failed: PWM writes failing",
                PreflightCheck::NoBatteryReading => "pre-flight failed: no battery reading",
                PreflightCheck::BatteryLow => "pre-flight failed: battery low",
            },
        }
    }
}

impl core::fmt::Display for RefusalReason {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.text())
    }
}

/// Byte 1 of a [`CommandAck`]: 1 = accepted, anything else a refusal and its reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AckStatus {
    /// Carried out. Code 1.
    Accepted,
    /// Not carried out, and why.
    Refused(RefusalReason),
}

impl AckStatus {
    /// Wire code.
    pub fn code(self) -> u8 {
        match self {
            AckStatus::Accepted => 1,
            AckStatus::Refused(r) => r.code(),
        }
    }

    /// Inverse of [`AckStatus::code`]; unassigned codes are `Malformed`.
    pub fn from_code(code: u8) -> Result<Self, DecodeError> {
        if code == 1 {
            Ok(AckStatus::Accepted)
        } else {
            RefusalReason::from_code(code).map(AckStatus::Refused)
        }
    }

    /// The refusal's reason, `None` if accepted.
    pub fn refusal(self) -> Option<RefusalReason> {
        match self {
            AckStatus::Accepted => None,
            AckStatus::Refused(r) => Some(r),
        }
    }
}

/// The vehicle's answer to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CommandAck {
    /// The kind of command answered.
    pub kind: CommandKind,
    /// Carried out, or refused and why (e.g. arm is refused without fresh setpoints).
    pub status: AckStatus,
}

impl CommandAck {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 2;

    /// An ack saying `kind` was carried out.
    pub const fn accepted(kind: CommandKind) -> Self {
        Self {
            kind,
            status: AckStatus::Accepted,
        }
    }

    /// An ack saying `kind` was refused for `reason`.
    pub const fn refused(kind: CommandKind, reason: RefusalReason) -> Self {
        Self {
            kind,
            status: AckStatus::Refused(reason),
        }
    }

    /// Whether the command was carried out.
    pub fn is_accepted(&self) -> bool {
        self.status == AckStatus::Accepted
    }

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        out[0] = self.kind.code();
        out[1] = self.status.code();
    }

    /// Reads a payload; unknown kinds and unassigned status codes are `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        Ok(CommandAck {
            kind: CommandKind::from_code(b[0])?,
            status: AckStatus::from_code(b[1])?,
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

    /// Every status code with its meaning, as the table in docs/protocol.md §4.4 lists them.
    const STATUS_CODES: [(u8, AckStatus); 18] = [
        (0x00, AckStatus::Refused(RefusalReason::Unspecified)),
        (0x01, AckStatus::Accepted),
        (0x02, AckStatus::Refused(RefusalReason::StaleSetpoints)),
        (0x03, AckStatus::Refused(RefusalReason::StaleImu)),
        (0x04, AckStatus::Refused(RefusalReason::NotLevel)),
        (0x05, AckStatus::Refused(RefusalReason::NotFlying)),
        (0x06, AckStatus::Refused(RefusalReason::Killed)),
        (
            0x07,
            AckStatus::Refused(RefusalReason::ControllerUnconfirmed),
        ),
        (0x08, AckStatus::Refused(RefusalReason::AlreadyArmed)),
        (0x10, preflight(PreflightCheck::NoLink)),
        (0x11, preflight(PreflightCheck::NoImu)),
        (0x12, preflight(PreflightCheck::GyroNotCalibrated)),
        (0x13, preflight(PreflightCheck::GyroNotStill)),
        (0x14, preflight(PreflightCheck::LoopMissedTicks)),
        (0x15, preflight(PreflightCheck::LoopOverrun)),
        (0x16, preflight(PreflightCheck::PwmWritesFailing)),
        (0x17, preflight(PreflightCheck::NoBatteryReading)),
        (0x18, preflight(PreflightCheck::BatteryLow)),
    ];

    const fn preflight(c: PreflightCheck) -> AckStatus {
        AckStatus::Refused(RefusalReason::Preflight(c))
    }

    #[test]
    fn known_good_bytes() {
        let mut out = [0u8; 2];
        Command {
            kind: CommandKind::Kill,
        }
        .emit(&mut out);
        assert_eq!(out, [0x03, 0xFC]);
        let mut out = [0u8; 2];
        CommandAck::accepted(CommandKind::Arm).emit(&mut out);
        assert_eq!(out, [0x01, 0x01]);
        // What a vehicle from before the reason codes sends for a refusal.
        assert_eq!(
            CommandAck::parse(&[0x04, 0x00]),
            Ok(CommandAck::refused(
                CommandKind::Land,
                RefusalReason::Unspecified
            ))
        );
        CommandAck::refused(
            CommandKind::Arm,
            RefusalReason::Preflight(PreflightCheck::GyroNotCalibrated),
        )
        .emit(&mut out);
        assert_eq!(out, [0x01, 0x12]);
        CommandAck::refused(CommandKind::Land, RefusalReason::NotFlying).emit(&mut out);
        assert_eq!(out, [0x04, 0x05]);
    }

    #[test]
    fn every_status_code_is_the_documented_one_and_reads_back() {
        for (code, status) in STATUS_CODES {
            assert_eq!(status.code(), code, "{status:?}");
            for kind in KINDS {
                let ack = CommandAck { kind, status };
                let mut out = [0u8; 2];
                ack.emit(&mut out);
                assert_eq!(out, [kind.code(), code]);
                assert_eq!(CommandAck::parse(&out), Ok(ack));
                assert_eq!(ack.is_accepted(), code == 1);
            }
        }
        // The pre-flight table is the enum, in order.
        for (i, c) in PreflightCheck::ALL.into_iter().enumerate() {
            assert_eq!(RefusalReason::Preflight(c).code(), 0x10 + i as u8);
        }
        // Operator texts: distinct, and the pre-flight ones say so.
        let texts: Vec<&str> = STATUS_CODES
            .iter()
            .filter_map(|(_, s)| s.refusal())
            .map(RefusalReason::text)
            .collect();
        assert_eq!(texts.len(), 17);
        for (i, t) in texts.iter().enumerate() {
            assert!(!texts[..i].contains(t), "{t} twice");
        }
        assert_eq!(
            RefusalReason::Preflight(PreflightCheck::GyroNotCalibrated).to_string(),
            "pre-flight failed: gyro not calibrated"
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
        let mut acks = 0;
        for b0 in 0..=255u8 {
            for b1 in 0..=255u8 {
                match CommandAck::parse(&[b0, b1]) {
                    Ok(a) => {
                        let mut out = [0u8; 2];
                        a.emit(&mut out);
                        assert_eq!(out, [b0, b1]);
                        acks += 1;
                    }
                    Err(e) => assert_eq!(e, DecodeError::Malformed),
                }
            }
        }
        // 4 kinds × 18 status codes; every other payload (unassigned codes 9..=0x0F,
        // 0x19..=0xFF, kinds 0 and 5..) is malformed.
        assert_eq!(acks, 4 * STATUS_CODES.len());
        for bad in [
            [0x01, 0x09],
            [0x01, 0x0F],
            [0x01, 0x19],
            [0x01, 0xFF],
            [0x00, 0x01],
        ] {
            assert_eq!(
                CommandAck::parse(&bad),
                Err(DecodeError::Malformed),
                "{bad:?}"
            );
        }
    }
}
