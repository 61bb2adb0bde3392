//! One example of every message with its frame bytes, as listed in `docs/protocol.md`.
//!
//! Used by the tests, the benchmarks, the fuzz corpus and anyone writing a second implementation.
//! The bytes were cross-checked against an independent bitwise CRC implementation (see
//! `docs/protocol.md`).

use crate::frame::Message;
use crate::wire::command::{Command, CommandAck, CommandKind};
use crate::wire::heartbeat::{Heartbeat, Role};
use crate::wire::param::{ParamGet, ParamSet, ParamValue};
use crate::wire::setpoint::Setpoint;
use crate::wire::state::{ArmState, FailsafeState};
use crate::wire::telemetry::{LinkCounters, Telemetry};

/// θd 0.1 rad, φd -0.05 rad, θ̇d 0.5 rad/s, φ̇d -1.25 rad/s, ũ 9.81 m/s², τ̃ψ 0 rad/s².
pub const SETPOINT: Setpoint = Setpoint {
    theta_d: 0.1,
    phi_d: -0.05,
    theta_rate_d: 0.5,
    phi_rate_d: -1.25,
    u_tilde: 9.81,
    tau_psi_tilde: 0.0,
};

/// A telemetry sample with every field non-trivial.
pub const TELEMETRY: Telemetry = Telemetry {
    attitude_rad: [0.01, -0.02, 1.5],
    rates_rad_s: [0.25, -0.5, 0.0],
    beta3: [1.0, -0.75],
    pwm_duty: [0.5, 0.55, 0.6, 0.4215],
    arm: ArmState::Armed,
    failsafe: FailsafeState::Nominal,
    link: LinkCounters {
        received: 1000,
        lost: 3,
        crc_errors: 2,
        resyncs: 1,
    },
};

/// One message of each type, in type-code order; `SAMPLE_FRAMES[i]` is `MESSAGES[i]` encoded with
/// sequence number `SAMPLE_SEQ0 + i`.
pub const MESSAGES: [Message; 8] = [
    Message::Setpoint(SETPOINT),
    Message::Heartbeat(Heartbeat {
        role: Role::Vehicle,
        uptime_ms: 123_456,
        arm: ArmState::Armed,
        failsafe: FailsafeState::Nominal,
    }),
    Message::Command(Command {
        kind: CommandKind::Kill,
    }),
    Message::CommandAck(CommandAck {
        kind: CommandKind::Arm,
        accepted: true,
    }),
    Message::Telemetry(TELEMETRY),
    Message::ParamGet(ParamGet { id: 0x0102 }),
    Message::ParamSet(ParamSet { id: 7, value: 2.5 }),
    Message::ParamValue(ParamValue {
        id: 7,
        value: 2.5,
        ok: true,
    }),
];

/// Sequence number of `SAMPLE_FRAMES[0]`.
pub const SAMPLE_SEQ0: u8 = 0x10;

/// Known-good frames.
pub const SAMPLE_FRAMES: [&[u8]; 8] = [
    &[
        0xA0, 0x10, 0x66, 0x06, 0xCD, 0xFC, 0x00, 0x04, 0x00, 0xF6, 0x3D, 0x27, 0x00, 0x00, 0x01,
        0x1B,
    ],
    &[0xA1, 0x11, 0x01, 0x01, 0x40, 0xE2, 0x01, 0x00, 0xBF, 0x01],
    &[0xA2, 0x12, 0x03, 0x89, 0x66],
    &[0xA3, 0x13, 0x01, 0x01, 0xEB, 0xF8],
    &[
        0xA4, 0x14, 0x52, 0x00, 0x5C, 0xFF, 0x00, 0x30, 0x00, 0x01, 0x00, 0xFE, 0x00, 0x00, 0x00,
        0x02, 0x80, 0xFE, 0x88, 0x13, 0x7C, 0x15, 0x70, 0x17, 0x77, 0x10, 0x01, 0xE8, 0x03, 0x03,
        0x00, 0x02, 0x00, 0x01, 0x00, 0x17, 0x8E, 0xE4, 0x38,
    ],
    &[0xA5, 0x15, 0x02, 0x01, 0xF4, 0xCA],
    &[0xA6, 0x16, 0x07, 0x00, 0x00, 0x00, 0x20, 0x40, 0xE7, 0xD0],
    &[
        0xA7, 0x17, 0x07, 0x00, 0x00, 0x00, 0x20, 0x40, 0x01, 0xD4, 0x4A,
    ],
];
