//! Setpoint (ground → vehicle, 50 Hz): the paper's 12-byte payload.
//!
//! Six signed 16-bit little-endian fixed-point fields, `value = code × LSB`:
//!
//! | bytes | field | unit | LSB | range (±32767 LSB) | resolution |
//! | --- | --- | --- | --- | --- | --- |
//! | 0..2 | θd | rad | 2⁻¹⁴ | ±1.99994 (±114.6°) | 6.10e-5 rad |
//! | 2..4 | φd | rad | 2⁻¹⁴ | ±1.99994 | 6.10e-5 rad |
//! | 4..6 | θ̇d | rad/s | 2⁻¹¹ | ±15.9995 | 4.88e-4 rad/s |
//! | 6..8 | φ̇d | rad/s | 2⁻¹¹ | ±15.9995 | 4.88e-4 rad/s |
//! | 8..10 | ũ | m/s² | 2⁻¹⁰ | ±31.999 | 9.77e-4 m/s² |
//! | 10..12 | τ̃ψ | rad/s² | 2⁻¹⁰ | ±31.999 | 9.77e-4 rad/s² |
//!
//! Out-of-range values saturate to ±32767, which the receiver reads as "at or beyond the limit"
//! ([`Setpoint::saturated`]); -32768 is reserved and rejected.

use super::fixed::{get_i16, put_i16, quantize_i16, saturates_i16};
use crate::{DecodeError, EncodeError};

mod field {
    pub const THETA_D: usize = 0;
    pub const PHI_D: usize = 2;
    pub const THETA_RATE_D: usize = 4;
    pub const PHI_RATE_D: usize = 6;
    pub const U_TILDE: usize = 8;
    pub const TAU_PSI_TILDE: usize = 10;
    /// Offsets in wire order.
    pub const ALL: [usize; 6] = [
        THETA_D,
        PHI_D,
        THETA_RATE_D,
        PHI_RATE_D,
        U_TILDE,
        TAU_PSI_TILDE,
    ];
}

/// The largest |θd|, |φd| either side of the link flies with \[rad\] (π/3, the paper's section 2): the
/// ground law clips its output here or tighter (`ground`'s `gains.tilt_limit_rad` may not exceed it), the
/// vehicle clips extrapolated held angles here (`onboard::setpoint_hold::TILT_LIMIT_RAD`) and floors the
/// linearization's CθCφ at cos²(π/3) = 0.25 (`onboard::linearization::MIN_COS_PRODUCT`). One value, so
/// the two daemons cannot disagree about it; well inside the field's ±2 rad.
pub const TILT_LIMIT_RAD: f64 = core::f64::consts::FRAC_PI_3;

/// Resolution of θd and φd \[rad\].
pub const ANGLE_LSB: f32 = 1.0 / 16384.0;
/// Resolution of θ̇d and φ̇d [rad/s].
pub const RATE_LSB: f32 = 1.0 / 2048.0;
/// Resolution of ũ [m/s²].
pub const ACCEL_LSB: f32 = 1.0 / 1024.0;
/// Resolution of τ̃ψ [rad/s²].
pub const YAW_ACCEL_LSB: f32 = 1.0 / 1024.0;

/// LSB of each field in wire order (θd, φd, θ̇d, φ̇d, ũ, τ̃ψ) [rad, rad, rad/s, rad/s, m/s², rad/s²].
pub const FIELD_LSB: [f32; 6] = [
    ANGLE_LSB,
    ANGLE_LSB,
    RATE_LSB,
    RATE_LSB,
    ACCEL_LSB,
    YAW_ACCEL_LSB,
];
/// Largest magnitude each field carries; values at or beyond it are sent as saturated
/// [rad, rad, rad/s, rad/s, m/s², rad/s²].
pub const FIELD_LIMIT: [f32; 6] = [
    32767.0 * ANGLE_LSB,
    32767.0 * ANGLE_LSB,
    32767.0 * RATE_LSB,
    32767.0 * RATE_LSB,
    32767.0 * ACCEL_LSB,
    32767.0 * YAW_ACCEL_LSB,
];

/// The ground law's output for the air side (paper Fig. 17).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// Desired pitch θd \[rad\].
    pub theta_d: f32,
    /// Desired roll φd \[rad\].
    pub phi_d: f32,
    /// Desired pitch rate θ̇d [rad/s].
    pub theta_rate_d: f32,
    /// Desired roll rate φ̇d [rad/s].
    pub phi_rate_d: f32,
    /// Normalised thrust input ũ [m/s²].
    pub u_tilde: f32,
    /// Normalised yaw torque input τ̃ψ [rad/s²].
    pub tau_psi_tilde: f32,
}

impl Setpoint {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 12;

    /// Fields in wire order.
    pub fn to_array(&self) -> [f32; 6] {
        [
            self.theta_d,
            self.phi_d,
            self.theta_rate_d,
            self.phi_rate_d,
            self.u_tilde,
            self.tau_psi_tilde,
        ]
    }

    /// Inverse of [`Setpoint::to_array`].
    pub fn from_array(v: [f32; 6]) -> Self {
        Setpoint {
            theta_d: v[0],
            phi_d: v[1],
            theta_rate_d: v[2],
            phi_rate_d: v[3],
            u_tilde: v[4],
            tau_psi_tilde: v[5],
        }
    }

    /// Which fields are at or beyond their limit (wire order). On a decoded setpoint this is exactly the
    /// sender's saturation flag (code ±32767); before encoding it tells which fields will be clipped.
    pub fn saturated(&self) -> [bool; 6] {
        let v = self.to_array();
        core::array::from_fn(|i| saturates_i16(v[i], FIELD_LSB[i]))
    }

    /// Wire codes (wire order), saturated; `NonFinite` if any field is NaN or infinite.
    pub fn to_codes(&self) -> Result<[i16; 6], EncodeError> {
        let v = self.to_array();
        let mut codes = [0i16; 6];
        for i in 0..6 {
            codes[i] = quantize_i16(v[i], FIELD_LSB[i])?;
        }
        Ok(codes)
    }

    /// Writes the payload. Nothing is written if a field is NaN or infinite.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) -> Result<(), EncodeError> {
        let codes = self.to_codes()?;
        let at = field::ALL;
        for (code, at) in codes.into_iter().zip(at) {
            put_i16(out, at, code);
        }
        Ok(())
    }

    /// Reads a payload; the reserved code -32768 in any field is `Malformed`.
    pub fn parse(bytes: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let codes: [i16; 6] = core::array::from_fn(|i| get_i16(bytes, field::ALL[i]));
        // One check for the reserved code, then branch-free scaling (every code is exact in f32).
        if codes.contains(&i16::MIN) {
            return Err(DecodeError::Malformed);
        }
        Ok(Setpoint::from_array(core::array::from_fn(|i| {
            f32::from(codes[i]) * FIELD_LSB[i]
        })))
    }
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_tilt_limit_is_carried_unsaturated() {
        assert!(TILT_LIMIT_RAD < f64::from(FIELD_LIMIT[0]));
        assert!(TILT_LIMIT_RAD < f64::from(FIELD_LIMIT[1]));
    }

    use super::*;

    /// θd = 0.1 rad, φd = -0.05 rad, θ̇d = 0.5 rad/s, φ̇d = -1.25 rad/s, ũ = 9.81 m/s², τ̃ψ = 0.
    const SAMPLE: Setpoint = Setpoint {
        theta_d: 0.1,
        phi_d: -0.05,
        theta_rate_d: 0.5,
        phi_rate_d: -1.25,
        u_tilde: 9.81,
        tau_psi_tilde: 0.0,
    };
    // 0.1·16384 = 1638.4 → 1638 = 0x0666; -0.05·16384 = -819.2 → -819 = 0xFCCD;
    // 0.5·2048 = 1024 = 0x0400; -1.25·2048 = -2560 = 0xF600; 9.81·1024 = 10045.4 → 10045 = 0x273D.
    const SAMPLE_BYTES: [u8; 12] = [
        0x66, 0x06, 0xCD, 0xFC, 0x00, 0x04, 0x00, 0xF6, 0x3D, 0x27, 0x00, 0x00,
    ];

    #[test]
    fn known_good_bytes() {
        let mut out = [0u8; 12];
        SAMPLE.emit(&mut out).expect("finite");
        assert_eq!(out, SAMPLE_BYTES);
        let back = Setpoint::parse(&SAMPLE_BYTES).expect("valid");
        assert_eq!(back.theta_rate_d, 0.5);
        assert_eq!(back.phi_rate_d, -1.25);
        assert!((back.theta_d - 0.1).abs() <= ANGLE_LSB / 2.0);
        assert!((back.u_tilde - 9.81).abs() <= ACCEL_LSB / 2.0);
        assert_eq!(back.saturated(), [false; 6]);
    }

    #[test]
    fn saturates_and_flags() {
        let sp = Setpoint {
            theta_d: 3.0,
            phi_d: -2.5,
            u_tilde: 100.0,
            ..SAMPLE
        };
        let mut out = [0u8; 12];
        sp.emit(&mut out).expect("finite");
        assert_eq!(&out[0..4], &[0xFF, 0x7F, 0x01, 0x80]);
        let back = Setpoint::parse(&out).expect("valid");
        assert_eq!(back.saturated(), [true, true, false, false, true, false]);
        assert_eq!(back.theta_d, FIELD_LIMIT[0]);
        assert_eq!(back.phi_d, -FIELD_LIMIT[1]);
    }

    #[test]
    fn refuses_non_finite_without_writing() {
        for i in 0..6 {
            for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
                let mut v = SAMPLE.to_array();
                v[i] = bad;
                let mut out = [0xAAu8; 12];
                assert_eq!(
                    Setpoint::from_array(v).emit(&mut out),
                    Err(EncodeError::NonFinite)
                );
                assert_eq!(out, [0xAA; 12]);
            }
        }
    }

    #[test]
    fn reserved_code_is_malformed() {
        for i in 0..6 {
            let mut b = SAMPLE_BYTES;
            b[2 * i] = 0x00;
            b[2 * i + 1] = 0x80;
            assert_eq!(Setpoint::parse(&b), Err(DecodeError::Malformed));
        }
    }

    /// Every code of every field survives decode → encode unchanged, and encode → decode of any value
    /// across the range lands within half an LSB.
    #[test]
    fn round_trip_whole_range() {
        for i in 0..6 {
            for code in -32767i16..=32767 {
                let mut b = [0u8; 12];
                put_i16(&mut b, 2 * i, code);
                let sp = Setpoint::parse(&b).expect("valid code");
                let mut out = [0u8; 12];
                sp.emit(&mut out).expect("finite");
                assert_eq!(out, b, "field {i} code {code}");
            }
            let lim = FIELD_LIMIT[i];
            let steps = 100_000;
            for k in 0..=steps {
                let x = -lim + 2.0 * lim * (k as f32 / steps as f32);
                let mut v = [0.0f32; 6];
                v[i] = x;
                let mut out = [0u8; 12];
                Setpoint::from_array(v).emit(&mut out).expect("finite");
                let back = Setpoint::parse(&out).expect("valid").to_array()[i];
                assert!(
                    (back - x).abs() <= FIELD_LSB[i] / 2.0 * 1.0001,
                    "field {i} x {x} back {back}"
                );
            }
        }
    }
}
