//! Errors of the encoder and of one-shot frame decoding.

use core::fmt;

/// Why a message could not be encoded. Nothing is written that could be sent when this is returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EncodeError {
    /// A field is NaN or infinite; such values are refused, never sent.
    NonFinite,
    /// The output buffer is shorter than the frame ([`crate::MAX_FRAME_LEN`] always suffices).
    BufferTooSmall,
    /// An authenticated sender has used up its reserved counters (or the 48-bit range): sending
    /// would reuse a counter, so nothing is sent until the reservation is extended.
    CounterExhausted,
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EncodeError::NonFinite => {
                f.write_str("a field is NaN or infinite; refusing to encode it")
            }
            EncodeError::BufferTooSmall => f.write_str("output buffer too small for the frame"),
            EncodeError::CounterExhausted => f.write_str(
                "authenticated counter reservation used up; refusing to reuse a counter",
            ),
        }
    }
}

impl core::error::Error for EncodeError {}

/// Why a byte slice is not one valid frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DecodeError {
    /// Fewer bytes than the frame's type requires (or none at all).
    Truncated,
    /// The high nibble of byte 0 is not [`crate::MAGIC`].
    BadMagic,
    /// The type nibble names no message.
    UnknownType,
    /// The CRC does not match.
    BadCrc,
    /// The CRC matches but the payload holds a value no encoder emits (bad enum code, reserved value).
    Malformed,
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DecodeError::Truncated => "frame truncated",
            DecodeError::BadMagic => "bad magic nibble in header byte",
            DecodeError::UnknownType => "unknown message type",
            DecodeError::BadCrc => "CRC mismatch",
            DecodeError::Malformed => "CRC valid but payload holds a reserved or invalid value",
        })
    }
}

impl core::error::Error for DecodeError {}
