//! Parameters: get and set a gain or limit by a 16-bit id (the id table belongs to the onboard crate).
//!
//! | message | bytes | layout |
//! | --- | --- | --- |
//! | ParamGet (ground → vehicle) | 2 | id u16 LE |
//! | ParamSet (ground → vehicle) | 6 | id u16 LE, value f32 LE (IEEE 754 binary32) |
//! | ParamValue (vehicle → ground) | 7 | id u16 LE, value f32 LE, ok u8 (0/1) |
//!
//! Values are sent as `f32` rather than fixed point: gains span many decades. NaN and infinities are
//! refused at encode time and rejected as malformed on decode. ParamValue answers both get and set:
//! `ok = 1` with the value now in force, `ok = 0` (unknown id, or set refused) with the current value
//! (0.0 for an unknown id).

use super::fixed::{get_finite_f32, get_u16, put_finite_f32, put_u16};
use crate::{DecodeError, EncodeError};

mod field {
    pub const ID: usize = 0;
    pub const VALUE: usize = 2;
    pub const OK: usize = 6;
}

/// Ask for a parameter's value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ParamGet {
    /// Parameter id.
    pub id: u16,
}

/// Set a parameter (in the parameter's own unit, see the onboard table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSet {
    /// Parameter id.
    pub id: u16,
    /// New value [unit of the parameter].
    pub value: f32,
}

/// Reply to both [`ParamGet`] and [`ParamSet`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamValue {
    /// Parameter id.
    pub id: u16,
    /// Value in force after the request [unit of the parameter].
    pub value: f32,
    /// Whether the id exists and (for a set) the value was accepted.
    pub ok: bool,
}

impl ParamGet {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 2;

    /// Writes the payload.
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) {
        put_u16(out, field::ID, self.id);
    }

    /// Reads a payload (every byte pattern is valid).
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        Ok(ParamGet {
            id: get_u16(b, field::ID),
        })
    }
}

impl ParamSet {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 6;

    /// Writes the payload; `NonFinite` for NaN/infinity (nothing written).
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) -> Result<(), EncodeError> {
        put_finite_f32(out, field::VALUE, self.value)?;
        put_u16(out, field::ID, self.id);
        Ok(())
    }

    /// Reads a payload; a non-finite value is `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        Ok(ParamSet {
            id: get_u16(b, field::ID),
            value: get_finite_f32(b, field::VALUE)?,
        })
    }
}

impl ParamValue {
    /// Payload length \[bytes\].
    pub const WIRE_LEN: usize = 7;

    /// Writes the payload; `NonFinite` for NaN/infinity (nothing written).
    pub fn emit(&self, out: &mut [u8; Self::WIRE_LEN]) -> Result<(), EncodeError> {
        put_finite_f32(out, field::VALUE, self.value)?;
        put_u16(out, field::ID, self.id);
        out[field::OK] = u8::from(self.ok);
        Ok(())
    }

    /// Reads a payload; a non-finite value or an `ok` byte other than 0/1 is `Malformed`.
    pub fn parse(b: &[u8; Self::WIRE_LEN]) -> Result<Self, DecodeError> {
        let ok = match b[field::OK] {
            0 => false,
            1 => true,
            _ => return Err(DecodeError::Malformed),
        };
        Ok(ParamValue {
            id: get_u16(b, field::ID),
            value: get_finite_f32(b, field::VALUE)?,
            ok,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_good_bytes() {
        let mut out = [0u8; 2];
        ParamGet { id: 0x0102 }.emit(&mut out);
        assert_eq!(out, [0x02, 0x01]);
        // 2.5f32 = 0x40200000.
        let mut out = [0u8; 6];
        ParamSet { id: 7, value: 2.5 }
            .emit(&mut out)
            .expect("finite");
        assert_eq!(out, [0x07, 0x00, 0x00, 0x00, 0x20, 0x40]);
        let bytes = [0x07, 0x00, 0x00, 0x00, 0x20, 0x40, 0x01];
        assert_eq!(
            ParamValue::parse(&bytes),
            Ok(ParamValue {
                id: 7,
                value: 2.5,
                ok: true
            })
        );
    }

    #[test]
    fn refuses_non_finite() {
        let mut out = [0u8; 6];
        assert_eq!(
            ParamSet {
                id: 1,
                value: f32::NAN
            }
            .emit(&mut out),
            Err(EncodeError::NonFinite)
        );
        let mut out = [0u8; 7];
        let pv = ParamValue {
            id: 1,
            value: f32::INFINITY,
            ok: true,
        };
        assert_eq!(pv.emit(&mut out), Err(EncodeError::NonFinite));
        // +inf on the wire.
        assert_eq!(
            ParamSet::parse(&[1, 0, 0x00, 0x00, 0x80, 0x7F]),
            Err(DecodeError::Malformed)
        );
        assert_eq!(
            ParamValue::parse(&[1, 0, 0, 0, 0, 0, 2]),
            Err(DecodeError::Malformed)
        );
    }

    #[test]
    fn round_trips_extremes() {
        for id in [0, 1, u16::MAX] {
            for value in [
                0.0,
                -0.0,
                f32::MIN,
                f32::MAX,
                f32::MIN_POSITIVE,
                1e-40,
                -3.25,
            ] {
                let mut out = [0u8; 6];
                ParamSet { id, value }.emit(&mut out).expect("finite");
                let back = ParamSet::parse(&out).expect("valid");
                assert_eq!((back.id, back.value.to_bits()), (id, value.to_bits()));
                for ok in [false, true] {
                    let mut out = [0u8; 7];
                    ParamValue { id, value, ok }.emit(&mut out).expect("finite");
                    let back = ParamValue::parse(&out).expect("valid");
                    assert_eq!(
                        (back.id, back.value.to_bits(), back.ok),
                        (id, value.to_bits(), ok)
                    );
                }
            }
        }
    }
}
