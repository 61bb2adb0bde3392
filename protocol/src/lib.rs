//! Wire protocol between the ground station and the vehicle.
//!
//! The paper's 12-byte setpoint travels ground → vehicle at 50 Hz inside a 16-byte frame; heartbeats,
//! acknowledged commands, telemetry and parameter get/set share the same framing. `docs/protocol.md` is the
//! normative specification; this crate is its reference implementation.
//!
//! Layout, following smoltcp's wire style:
//! - [`wire`]: one file per message with its byte layout (`mod field`), `parse`/`emit`, known-good bytes.
//! - [`encode`] / [`decode_frame`]: whole frames (header, payload, CRC).
//! - [`Decoder`]: a sans-IO stream decoder, bytes in (any chunking), frames out, [`LinkStats`] kept.
//! - [`LinkMonitor`]: setpoint freshness with time passed in.
//! - [`Sender`]: owns the transmit sequence counter.
//! - [`FrameView`]: a typed view over one frame's bytes (smoltcp's `Packet<T>`).
//! - [`wrap`]: a value sent as its low 32 bits extended back to 64 (counters, mission time).
//! - [`auth`]: authenticated frames (version 2): [`AuthSender`], [`AuthReceiver`], [`AuthDecoder`],
//!   and [`LinkSender`] / [`LinkDecoder`] for a daemon that is keyed or explicitly insecure.
//!
//! # Panic contract
//! Functions of the public API ([`encode`], [`decode_frame`], [`Decoder`], [`LinkMonitor`], [`Sender`],
//! [`FrameView`])
//! never panic on any input: short buffers and bad bytes are reported as errors. The low-level
//! `parse`/`emit` functions of the [`wire`] modules take fixed-size arrays (`&[u8; WIRE_LEN]`), so the
//! length check is done by the type system; they do not panic either.
//!
//! The core is `no_std` and allocation-free; the `std` feature (default) adds `std::error::Error` impls
//! and the `linkdump` tool; the `serde` feature derives `Serialize` for [`LinkStats`], [`LinkCounters`],
//! [`ArmState`] and [`FailsafeState`] (no_std-compatible). `unsafe_code` is denied workspace-wide.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod auth;
#[cfg(feature = "std")]
pub mod ber;
pub mod budget;
pub mod checksum;
mod decoder;
mod error;
mod frame;
#[cfg(feature = "std")]
#[doc(hidden)]
pub mod fuzz_check;
mod monitor;
pub mod samples;
mod sender;
mod stats;
mod view;
pub mod wire;
pub mod wrap;

pub use auth::{
    AuthDecoder, AuthError, AuthReceiver, AuthSender, Direction, Key, LinkDecoder, LinkSender,
    encode_auth,
};
pub use decoder::Decoder;
pub use error::{DecodeError, EncodeError};
pub use frame::{
    Frame, HEADER_LEN, MAGIC, MAX_CRC16_DATA_LEN, MAX_FRAME_LEN, MAX_V1_FRAME_LEN, Message,
    MessageType, decode_frame, encode, frame_len,
};
pub use monitor::LinkMonitor;
pub use sender::Sender;
pub use stats::LinkStats;
pub use view::FrameView;
pub use wire::command::{
    AckStatus, Command, CommandAck, CommandKind, PreflightCheck, RefusalReason,
};
pub use wire::heartbeat::{Heartbeat, Role};
pub use wire::link_status::LinkStatus;
pub use wire::param::{ParamGet, ParamSet, ParamValue};
pub use wire::preview::{MissionClock, PreviewAck, PreviewChunk, PreviewStatus};
pub use wire::setpoint::{Setpoint, TILT_LIMIT_RAD};
pub use wire::state::{ArmState, FailsafeState};
pub use wire::telemetry::{LinkCounters, SetpointEcho, Telemetry};
pub use wire::vehicle_health::{SelfLandCause, VehicleHealth};
