//! Fixed-point conversions shared by the message layouts.

use crate::{DecodeError, EncodeError};

/// Largest code magnitude; a field whose code is ±`SAT_CODE` is at or beyond its limit.
pub(crate) const SAT_CODE: i16 = i16::MAX;

/// Rounds half away from zero without `libm` (`f64::round` is not in `core`). Casts saturate.
fn round_to_i64(v: f64) -> i64 {
    if v >= 0.0 {
        (v + 0.5) as i64
    } else {
        -((-v + 0.5) as i64)
    }
}

/// Code for `x` at resolution `lsb`, clipped to ±[`SAT_CODE`]. Refuses NaN and infinities.
pub(crate) fn quantize_i16(x: f32, lsb: f32) -> Result<i16, EncodeError> {
    if !x.is_finite() {
        return Err(EncodeError::NonFinite);
    }
    let q = round_to_i64(f64::from(x) / f64::from(lsb));
    let sat = i64::from(SAT_CODE);
    Ok(q.clamp(-sat, sat) as i16)
}

/// Value of `code`; the reserved code -32768 is malformed.
pub(crate) fn dequantize_i16(code: i16, lsb: f32) -> Result<f32, DecodeError> {
    if code == i16::MIN {
        return Err(DecodeError::Malformed);
    }
    Ok(f32::from(code) * lsb)
}

/// Whether `x` encodes to a saturated code (NaN counts as not saturated: it is refused instead).
pub(crate) fn saturates_i16(x: f32, lsb: f32) -> bool {
    matches!(quantize_i16(x, lsb), Ok(c) if c == SAT_CODE || c == -SAT_CODE)
}

/// Unsigned code for `x` in `0..=max_code` at resolution `1/max_code`, clipped into range.
pub(crate) fn quantize_unit(x: f32, max_code: u16) -> Result<u16, EncodeError> {
    if !x.is_finite() {
        return Err(EncodeError::NonFinite);
    }
    let q = round_to_i64(f64::from(x) * f64::from(max_code));
    Ok(q.clamp(0, i64::from(max_code)) as u16)
}

/// Value of an unsigned unit code; codes above `max_code` are malformed.
pub(crate) fn dequantize_unit(code: u16, max_code: u16) -> Result<f32, DecodeError> {
    if code > max_code {
        return Err(DecodeError::Malformed);
    }
    Ok((f64::from(code) / f64::from(max_code)) as f32)
}

pub(crate) fn get_i16(b: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([b[at], b[at + 1]])
}

pub(crate) fn get_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

pub(crate) fn put_i16(b: &mut [u8], at: usize, v: i16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

pub(crate) fn put_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

/// A finite `f32` from 4 little-endian bytes; NaN/infinity is malformed (no encoder emits it).
pub(crate) fn get_finite_f32(b: &[u8], at: usize) -> Result<f32, DecodeError> {
    let v = f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::Malformed)
    }
}

pub(crate) fn put_finite_f32(b: &mut [u8], at: usize, v: f32) -> Result<(), EncodeError> {
    if !v.is_finite() {
        return Err(EncodeError::NonFinite);
    }
    b[at..at + 4].copy_from_slice(&v.to_le_bytes());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_half_away_from_zero_and_saturates() {
        assert_eq!(quantize_i16(1.5, 1.0), Ok(2));
        assert_eq!(quantize_i16(-1.5, 1.0), Ok(-2));
        assert_eq!(quantize_i16(1.49, 1.0), Ok(1));
        assert_eq!(quantize_i16(1e30, 1.0), Ok(32767));
        assert_eq!(quantize_i16(-1e30, 1.0), Ok(-32767));
        assert_eq!(quantize_i16(f32::NAN, 1.0), Err(EncodeError::NonFinite));
        assert_eq!(
            quantize_i16(f32::NEG_INFINITY, 1.0),
            Err(EncodeError::NonFinite)
        );
        assert!(saturates_i16(32766.5, 1.0));
        assert!(!saturates_i16(32766.4, 1.0));
        assert_eq!(dequantize_i16(i16::MIN, 1.0), Err(DecodeError::Malformed));
    }

    #[test]
    fn unit_codes() {
        assert_eq!(quantize_unit(-0.1, 10000), Ok(0));
        assert_eq!(quantize_unit(1.7, 10000), Ok(10000));
        assert_eq!(quantize_unit(0.12346, 10000), Ok(1235));
        assert_eq!(dequantize_unit(10001, 10000), Err(DecodeError::Malformed));
        for code in 0..=10000u16 {
            let v = dequantize_unit(code, 10000).expect("in range");
            assert_eq!(quantize_unit(v, 10000), Ok(code));
        }
    }
}
