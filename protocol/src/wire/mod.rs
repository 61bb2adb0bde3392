//! Payload layouts, one file per message, in smoltcp's wire style: a private `mod field` of byte ranges,
//! `parse(&[u8; WIRE_LEN])` and `emit(&mut [u8; WIRE_LEN])`, and known-good bytes in each file's tests.
//!
//! Byte order is little-endian for every multi-byte payload field. Fixed-point fields are signed
//! 16-bit codes `value = code × LSB` with power-of-two LSBs, so every code converts to `f32` exactly
//! and back. The code -32768 is reserved (never emitted, rejected as malformed); ±32767 means "at or
//! beyond the limit" (saturated).
//!
//! Panic contract: nothing in these modules panics; lengths are fixed by the array types, and values
//! that no encoder emits are reported as [`crate::DecodeError::Malformed`].

pub mod command;
pub(crate) mod fixed;
pub mod heartbeat;
pub mod link_status;
pub mod param;
pub mod preview;
pub mod setpoint;
pub mod state;
pub mod telemetry;
pub mod vehicle_health;
