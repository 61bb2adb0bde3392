//! Telemetry (vehicle → ground, 10–50 Hz), 36 bytes, all little-endian:
//!
//! | bytes | field | encoding | range | resolution |
//! | --- | --- | --- | --- | --- |
//! | 0..6 | φ, θ, ψ | 3 × i16, LSB 2⁻¹³ rad | ±3.99988 rad | 1.22e-4 rad |
//! | 6..12 | φ̇, θ̇, ψ̇ (Euler rates) | 3 × i16, LSB 2⁻¹⁰ rad/s | ±31.999 rad/s | 9.77e-4 rad/s |
//! | 12..16 | β3 (θ, φ) | 2 × i16, LSB 2⁻⁹ rad/s² | ±63.998 rad/s² | 1.95e-3 rad/s² |
//! | 16..24 | PWM duty 1..4 | 4 × u16, code = duty × 10000 | 0..=10000 | 1e-4 |
//! | 24 | state | arm code \| failsafe code << 4 | | |
//! | 25..33 | link counters | 4 × u16: received, lost, crc_errors, resyncs (wrapping) | | |
//! | 33 | echo seq | u8: sequence number of the newest setpoint accepted (0 when none) | | |
//! | 34..36 | echo age | u16, LSB 0.1 ms: that setpoint's age on the vehicle's clock when this frame was queued; 0xFFFF = no setpoint yet | 0..6.5534 s (saturating) | 0.1 ms |
//!
//! The echo lets the ground measure the link's delay (round trip minus the vehicle-side age:
//! docs/latency.md). An echo age of 0xFFFF with a seq other than 0 is malformed, so every accepted
//! payload re-encodes to its own bytes.
//!
//! Signed fields saturate at ±32767 like the setpoint; duties are clipped into 0..=1 (a duty code
//! above 10000 is malformed). Non-finite values are refused at encode time.

use super::fixed::{
    dequantize_i16, dequantize_unit, get_i16, get_u16, put_i16, put_u16, quantize_i16,
    quantize_unit,
};
use super::state::{ArmState, FailsafeState, pack, unpack};
use crate::{DecodeError, EncodeError};

mod field {
    pub const ATTITUDE: usize = 0;
    pub const RATES: usize = 6;
    pub const BETA3: usize = 12;
    pub const PWM: usize = 16;
    pub const STATE: usize = 24;
    pub const LINK: usize = 25;
    pub const ECHO_SEQ: usize = 33;
    pub const ECHO_AGE: usize = 34;
}

/// Echo age code meaning "no setpoint accepted yet".
pub const ECHO_NONE: u16 = 0xFFFF;
/// Largest echo age code: 6.5534 s; older setpoints are sent as this (saturated).
pub const ECHO_AGE_MAX_CODE: u16 = 0xFFFE;
/// Resolution of the echo age \[s\] (0.1 ms).
pub const ECHO_AGE_LSB_S: f64 = 1e-4;

/// The newest setpoint the vehicle accepted, echoed in telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct SetpointEcho {
    /// Its frame's sequence number (on an authenticated link: its counter's low byte).
    pub seq: u8,
    /// Its age on the vehicle's clock when the telemetry frame was queued \[0.1 ms\],
    /// 0..=[`ECHO_AGE_MAX_CODE`] (saturating).
    pub age_code: u16,
}

impl SetpointEcho {
    /// The echo of the setpoint `seq`, `age_s` seconds old (saturated to 6.5534 s; negative or
    /// NaN ages read 0).
    pub fn new(seq: u8, age_s: f64) -> Self {
        // Rounded half up by hand: `f64::round` is not in `core` (the crate builds `no_std`).
        let code = age_s / ECHO_AGE_LSB_S + 0.5;
        let age_code = if code >= f64::from(ECHO_AGE_MAX_CODE) {
            ECHO_AGE_MAX_CODE
        } else if code > 0.0 {
            code as u16
        } else {
            0
        };
        SetpointEcho { seq, age_code }
    }

    /// The age \[s\].
    pub fn age_s(&self) -> f64 {
        f64::from(self.age_code) * ECHO_AGE_LSB_S
    }
}

/// Resolution of the attitude angles \[rad\].
pub const ATTITUDE_LSB: f32 = 1.0 / 8192.0;
/// Resolution of the Euler rates [rad/s].
pub const RATE_LSB: f32 = 1.0 / 1024.0;
/// Resolution of the β3 estimates [rad/s²].
pub const BETA_LSB: f32 = 1.0 / 512.0;
/// Duty code of 100 % (resolution 1e-4 of full scale).
pub const PWM_FULL_CODE: u16 = 10_000;

/// Link statistics as the vehicle sees them; 16-bit wrapping counters (take differences with
/// `wrapping_sub`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct LinkCounters {
    /// Valid frames received.
    pub received: u16,
    /// Frames missing from sequence gaps.
    pub lost: u16,
    /// Frames rejected by the CRC.
    pub crc_errors: u16,
    /// Times the decoder regained sync after discarding bytes.
    pub resyncs: u16,
}

/// The vehicle's state for the ground station.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry {
    /// φ, θ, ψ \[rad\].
    pub attitude_rad: [f32; 3],
    /// φ̇, θ̇, ψ̇ Euler rates [rad/s].
    pub rates_rad_s: [f32; 3],
    /// β3 extended-state estimates for θ and φ [rad/s²].
    pub beta3: [f32; 2],
    /// Motor duties 1..4, 0..=1 (1 = 100 %).
    pub pwm_duty: [f32; 4],
    /// Arming state.
    pub arm: ArmState,
    /// Failsafe stage.
    pub failsafe: FailsafeState,
    /// Link statistics of the vehicle's decoder.
    pub link: LinkCounters,
    /// The newest setpoint accepted and its age (`None` before the first).
    pub echo: Option<SetpointEcho>,
}

impl Telemetry {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 36;

    /// Writes the payload. Nothing is written if any value is NaN or infinite.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) -> Result<(), EncodeError> {
        let mut b = [0u8; Self::WIRE_LEN];
        for (i, &x) in self.attitude_rad.iter().enumerate() {
            put_i16(
                &mut b,
                field::ATTITUDE + 2 * i,
                quantize_i16(x, ATTITUDE_LSB)?,
            );
        }
        for (i, &x) in self.rates_rad_s.iter().enumerate() {
            put_i16(&mut b, field::RATES + 2 * i, quantize_i16(x, RATE_LSB)?);
        }
        for (i, &x) in self.beta3.iter().enumerate() {
            put_i16(&mut b, field::BETA3 + 2 * i, quantize_i16(x, BETA_LSB)?);
        }
        for (i, &x) in self.pwm_duty.iter().enumerate() {
            put_u16(&mut b, field::PWM + 2 * i, quantize_unit(x, PWM_FULL_CODE)?);
        }
        b[field::STATE] = pack(self.arm, self.failsafe);
        let l = self.link;
        for (i, c) in [l.received, l.lost, l.crc_errors, l.resyncs]
            .into_iter()
            .enumerate()
        {
            put_u16(&mut b, field::LINK + 2 * i, c);
        }
        let (seq, age) = match self.echo {
            Some(e) => (e.seq, e.age_code.min(ECHO_AGE_MAX_CODE)),
            None => (0, ECHO_NONE),
        };
        b[field::ECHO_SEQ] = seq;
        put_u16(&mut b, field::ECHO_AGE, age);
        *out = b;
        Ok(())
    }

    /// Reads a payload; reserved codes, duty codes above 10000 and unknown state codes are `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let mut t = Telemetry::default();
        for i in 0..3 {
            t.attitude_rad[i] = dequantize_i16(get_i16(b, field::ATTITUDE + 2 * i), ATTITUDE_LSB)?;
            t.rates_rad_s[i] = dequantize_i16(get_i16(b, field::RATES + 2 * i), RATE_LSB)?;
        }
        for i in 0..2 {
            t.beta3[i] = dequantize_i16(get_i16(b, field::BETA3 + 2 * i), BETA_LSB)?;
        }
        for i in 0..4 {
            t.pwm_duty[i] = dequantize_unit(get_u16(b, field::PWM + 2 * i), PWM_FULL_CODE)?;
        }
        (t.arm, t.failsafe) = unpack(b[field::STATE])?;
        t.link = LinkCounters {
            received: get_u16(b, field::LINK),
            lost: get_u16(b, field::LINK + 2),
            crc_errors: get_u16(b, field::LINK + 4),
            resyncs: get_u16(b, field::LINK + 6),
        };
        let (seq, age) = (b[field::ECHO_SEQ], get_u16(b, field::ECHO_AGE));
        t.echo = match (seq, age) {
            (0, ECHO_NONE) => None,
            (_, ECHO_NONE) => return Err(DecodeError::Malformed),
            (seq, age_code) => Some(SetpointEcho { seq, age_code }),
        };
        Ok(t)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) const SAMPLE: Telemetry = Telemetry {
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
        echo: Some(SetpointEcho {
            seq: 0x0F,
            age_code: 123,
        }),
    };
    // 0.01·8192 = 81.92 → 82 = 0x0052; -0.02·8192 = -163.84 → -164 = 0xFF5C; 1.5·8192 = 12288 = 0x3000;
    // 0.25·1024 = 256 = 0x0100; -0.5·1024 = -512 = 0xFE00; 1.0·512 = 0x0200; -0.75·512 = -384 = 0xFE80;
    // duties 5000 = 0x1388, 5500 = 0x157C, 6000 = 0x1770, 4215 = 0x1077; state 0x01;
    // counters 1000 = 0x03E8, 3, 2, 1; echo seq 0x0F, age 12.3 ms = 123 = 0x007B.
    pub(crate) const SAMPLE_BYTES: [u8; 36] = [
        0x52, 0x00, 0x5C, 0xFF, 0x00, 0x30, // attitude
        0x00, 0x01, 0x00, 0xFE, 0x00, 0x00, // rates
        0x00, 0x02, 0x80, 0xFE, // beta3
        0x88, 0x13, 0x7C, 0x15, 0x70, 0x17, 0x77, 0x10, // pwm
        0x01, // state
        0xE8, 0x03, 0x03, 0x00, 0x02, 0x00, 0x01, 0x00, // link
        0x0F, 0x7B, 0x00, // echo
    ];

    #[test]
    fn known_good_bytes() {
        let mut out = [0u8; Telemetry::WIRE_LEN];
        SAMPLE.emit(&mut out).expect("finite");
        assert_eq!(out, SAMPLE_BYTES);
        let back = Telemetry::parse(&SAMPLE_BYTES).expect("valid");
        assert_eq!(back.link, SAMPLE.link);
        assert_eq!(back.echo, SAMPLE.echo);
        assert!((back.echo.expect("echo").age_s() - 0.0123).abs() < 1e-12);
        assert_eq!(back.arm, ArmState::Armed);
        for i in 0..4 {
            assert!((back.pwm_duty[i] - SAMPLE.pwm_duty[i]).abs() < 0.5e-4);
        }
        assert!((back.attitude_rad[2] - 1.5).abs() < 1e-6);
    }

    #[test]
    fn non_finite_refused_and_nothing_written() {
        let mut out = [0xAAu8; Telemetry::WIRE_LEN];
        let t = Telemetry {
            pwm_duty: [0.5, f32::NAN, 0.5, 0.5],
            ..SAMPLE
        };
        assert_eq!(t.emit(&mut out), Err(EncodeError::NonFinite));
        assert_eq!(out, [0xAA; Telemetry::WIRE_LEN]);
    }

    #[test]
    fn saturates_and_clips() {
        let t = Telemetry {
            attitude_rad: [5.0, -5.0, 0.0],
            pwm_duty: [1.3, -0.2, 0.0, 1.0],
            ..SAMPLE
        };
        let mut out = [0u8; Telemetry::WIRE_LEN];
        t.emit(&mut out).expect("finite");
        let back = Telemetry::parse(&out).expect("valid");
        assert_eq!(back.attitude_rad[0], 32767.0 * ATTITUDE_LSB);
        assert_eq!(back.attitude_rad[1], -32767.0 * ATTITUDE_LSB);
        assert_eq!(back.pwm_duty, [1.0, 0.0, 0.0, 1.0]);
    }

    #[test]
    fn decode_encode_is_identity_across_codes() {
        for code in -32767i16..=32767 {
            let mut b = SAMPLE_BYTES;
            for i in 0..8 {
                put_i16(&mut b, 2 * i, code);
            }
            let t = Telemetry::parse(&b).expect("valid");
            let mut out = [0u8; Telemetry::WIRE_LEN];
            t.emit(&mut out).expect("finite");
            assert_eq!(out, b, "code {code}");
        }
        for code in 0..=PWM_FULL_CODE {
            let mut b = SAMPLE_BYTES;
            for i in 0..4 {
                put_u16(&mut b, field::PWM + 2 * i, code);
            }
            let t = Telemetry::parse(&b).expect("valid");
            let mut out = [0u8; Telemetry::WIRE_LEN];
            t.emit(&mut out).expect("finite");
            assert_eq!(out, b, "duty code {code}");
        }
        let mut b = SAMPLE_BYTES;
        put_u16(&mut b, field::PWM, PWM_FULL_CODE + 1);
        assert_eq!(Telemetry::parse(&b), Err(DecodeError::Malformed));
        let mut b = SAMPLE_BYTES;
        put_i16(&mut b, field::BETA3, i16::MIN);
        assert_eq!(Telemetry::parse(&b), Err(DecodeError::Malformed));
    }

    #[test]
    fn the_echo_codes_round_trip_and_none_is_only_seq_0() {
        for (seq, age) in [(0u8, 0u16), (0, ECHO_AGE_MAX_CODE), (255, 1), (7, 30_000)] {
            let mut b = SAMPLE_BYTES;
            b[field::ECHO_SEQ] = seq;
            put_u16(&mut b, field::ECHO_AGE, age);
            let t = Telemetry::parse(&b).expect("valid");
            assert_eq!(t.echo, Some(SetpointEcho { seq, age_code: age }));
            let mut out = [0u8; Telemetry::WIRE_LEN];
            t.emit(&mut out).expect("finite");
            assert_eq!(out, b);
        }
        let mut b = SAMPLE_BYTES;
        b[field::ECHO_SEQ] = 0;
        put_u16(&mut b, field::ECHO_AGE, ECHO_NONE);
        assert_eq!(Telemetry::parse(&b).expect("valid").echo, None);
        b[field::ECHO_SEQ] = 3;
        assert_eq!(Telemetry::parse(&b), Err(DecodeError::Malformed));
        // Saturation and rounding of the age.
        assert_eq!(SetpointEcho::new(1, 100.0).age_code, ECHO_AGE_MAX_CODE);
        assert_eq!(SetpointEcho::new(1, -1.0).age_code, 0);
        assert_eq!(SetpointEcho::new(1, f64::NAN).age_code, 0);
        assert_eq!(SetpointEcho::new(1, 0.01234).age_code, 123);
    }
}
