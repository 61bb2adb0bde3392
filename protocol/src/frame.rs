//! Whole frames: header, payload, CRC.
//!
//! ```text
//! byte 0      : MAGIC << 4 | type      (MAGIC = 0xA, type 0..=12)
//! byte 1      : sequence number        (one wrapping counter per sender, all types)
//! bytes 2..2+n: payload                (n fixed by the type)
//! last 2 bytes: CRC-16/M17 of bytes 0..2+n, most significant byte first
//!               (telemetry only: last 4 bytes, CRC-32C of bytes 0..2+n, least significant byte first)
//! ```
//!
//! Why sync + implied length rather than COBS: COBS costs a delimiter and at least one overhead byte,
//! which would push the setpoint frame to 17–18 bytes; with the length implied by the type, a setpoint
//! frame is 16 bytes (2 header + 12 payload + 2 CRC), 800 B/s at 50 Hz against 960 B/s for 9600-baud
//! 8N1. Resynchronisation does not need a delimiter: the decoder tries every byte offset and only a
//! CRC match (HD 5 over the setpoint frame) ends the search.

use crate::checksum::{crc16, crc32c};
use crate::wire::command::{Command, CommandAck};
use crate::wire::heartbeat::Heartbeat;
use crate::wire::link_status::LinkStatus;
use crate::wire::param::{ParamGet, ParamSet, ParamValue};
use crate::wire::preview::{MissionClock, PreviewAck, PreviewChunk};
use crate::wire::setpoint::Setpoint;
use crate::wire::telemetry::Telemetry;
use crate::wire::vehicle_health::VehicleHealth;
use crate::{DecodeError, EncodeError};

/// High nibble of every frame's first byte.
pub const MAGIC: u8 = 0xA;
/// Header bytes before the payload (type byte, sequence byte).
pub const HEADER_LEN: usize = 2;
/// Largest header + payload protected by the 16-bit CRC \[bytes\]: 30 bytes = 240 bits, within the
/// 241-bit reach of CRC-16/M17's Hamming distance 5. Longer frames carry CRC-32C.
pub const MAX_CRC16_DATA_LEN: usize = 30;
/// Largest version-1 frame on the wire (telemetry: 2 + 36 + 4) \[bytes\].
pub const MAX_V1_FRAME_LEN: usize = HEADER_LEN + Telemetry::WIRE_LEN + 4;
/// Largest frame of either version on the wire (authenticated telemetry: 1 + 4 + 36 + 8 + 4)
/// \[bytes\]; a buffer of this size holds any frame.
pub const MAX_FRAME_LEN: usize =
    crate::auth::AUTH_HEADER_LEN + Telemetry::WIRE_LEN + crate::auth::TAG_LEN + 4;

mod field {
    pub const TYPE: usize = 0;
    pub const SEQ: usize = 1;
    pub const PAYLOAD: usize = 2;
}

/// Message type, the low nibble of byte 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MessageType {
    /// 0: [`Setpoint`], 12-byte payload.
    Setpoint,
    /// 1: [`Heartbeat`], 6 bytes.
    Heartbeat,
    /// 2: [`Command`], 2 bytes (kind, !kind), always CRC-32C.
    Command,
    /// 3: [`CommandAck`], 2 bytes.
    CommandAck,
    /// 4: [`Telemetry`], 36 bytes.
    Telemetry,
    /// 5: [`ParamGet`], 2 bytes.
    ParamGet,
    /// 6: [`ParamSet`], 6 bytes.
    ParamSet,
    /// 7: [`ParamValue`], 7 bytes.
    ParamValue,
    /// 8: [`LinkStatus`], 32 bytes (vehicle → ground, 1 Hz).
    LinkStatus,
    /// 9: [`VehicleHealth`], 17 bytes (vehicle → ground, 1 Hz).
    VehicleHealth,
    /// 10: [`PreviewChunk`], 19 bytes (ground → vehicle, before arm).
    PreviewChunk,
    /// 11: [`PreviewAck`], 8 bytes (vehicle → ground, one per chunk).
    PreviewAck,
    /// 12: [`MissionClock`], 5 bytes (ground → vehicle, 1 Hz).
    MissionClock,
}

impl MessageType {
    /// Every type, in code order.
    pub const ALL: [MessageType; 13] = [
        MessageType::Setpoint,
        MessageType::Heartbeat,
        MessageType::Command,
        MessageType::CommandAck,
        MessageType::Telemetry,
        MessageType::ParamGet,
        MessageType::ParamSet,
        MessageType::ParamValue,
        MessageType::LinkStatus,
        MessageType::VehicleHealth,
        MessageType::PreviewChunk,
        MessageType::PreviewAck,
        MessageType::MissionClock,
    ];

    /// Type code (0..=12).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The type whose frames start with `byte`, if `byte` is a valid header byte.
    #[inline]
    pub fn from_header(byte: u8) -> Option<Self> {
        if byte >> 4 != MAGIC {
            return None;
        }
        MessageType::ALL.get(usize::from(byte & 0x0F)).copied()
    }

    /// Payload length \[bytes\].
    #[inline]
    pub fn payload_len(self) -> usize {
        match self {
            MessageType::Setpoint => Setpoint::WIRE_LEN,
            MessageType::Heartbeat => Heartbeat::WIRE_LEN,
            MessageType::Command => Command::WIRE_LEN,
            MessageType::CommandAck => CommandAck::WIRE_LEN,
            MessageType::Telemetry => Telemetry::WIRE_LEN,
            MessageType::ParamGet => ParamGet::WIRE_LEN,
            MessageType::ParamSet => ParamSet::WIRE_LEN,
            MessageType::ParamValue => ParamValue::WIRE_LEN,
            MessageType::LinkStatus => LinkStatus::WIRE_LEN,
            MessageType::VehicleHealth => VehicleHealth::WIRE_LEN,
            MessageType::PreviewChunk => PreviewChunk::WIRE_LEN,
            MessageType::PreviewAck => PreviewAck::WIRE_LEN,
            MessageType::MissionClock => MissionClock::WIRE_LEN,
        }
    }

    /// Check-value length \[bytes\]: 2 (CRC-16/M17) while header + payload fit in
    /// [`MAX_CRC16_DATA_LEN`], else 4 (CRC-32C). Commands always carry CRC-32C, so that an arm or
    /// kill cannot be born from line noise (docs/protocol.md §4.4).
    #[inline]
    pub fn fcs_len(self) -> usize {
        if self != MessageType::Command && HEADER_LEN + self.payload_len() <= MAX_CRC16_DATA_LEN {
            2
        } else {
            4
        }
    }

    /// Frame length on the wire \[bytes\].
    #[inline]
    pub fn frame_len(self) -> usize {
        HEADER_LEN + self.payload_len() + self.fcs_len()
    }
}

/// Frame length implied by a header byte, or `None` if it is not a header byte.
#[inline]
pub fn frame_len(header: u8) -> Option<usize> {
    MessageType::from_header(header).map(MessageType::frame_len)
}

/// Any message of the protocol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Message {
    Setpoint(Setpoint),
    Heartbeat(Heartbeat),
    Command(Command),
    CommandAck(CommandAck),
    Telemetry(Telemetry),
    ParamGet(ParamGet),
    ParamSet(ParamSet),
    ParamValue(ParamValue),
    LinkStatus(LinkStatus),
    VehicleHealth(VehicleHealth),
    PreviewChunk(PreviewChunk),
    PreviewAck(PreviewAck),
    MissionClock(MissionClock),
}

impl Message {
    /// This message's type.
    pub fn message_type(&self) -> MessageType {
        match self {
            Message::Setpoint(_) => MessageType::Setpoint,
            Message::Heartbeat(_) => MessageType::Heartbeat,
            Message::Command(_) => MessageType::Command,
            Message::CommandAck(_) => MessageType::CommandAck,
            Message::Telemetry(_) => MessageType::Telemetry,
            Message::ParamGet(_) => MessageType::ParamGet,
            Message::ParamSet(_) => MessageType::ParamSet,
            Message::ParamValue(_) => MessageType::ParamValue,
            Message::LinkStatus(_) => MessageType::LinkStatus,
            Message::VehicleHealth(_) => MessageType::VehicleHealth,
            Message::PreviewChunk(_) => MessageType::PreviewChunk,
            Message::PreviewAck(_) => MessageType::PreviewAck,
            Message::MissionClock(_) => MessageType::MissionClock,
        }
    }
}

/// A decoded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Sender's sequence number.
    pub seq: u8,
    /// Content.
    pub message: Message,
}

/// Fixed-size sub-array of `buf` at `at..at + N`; callers have checked the length.
fn sub<const N: usize>(buf: &[u8], at: usize) -> &[u8; N] {
    buf[at..at + N]
        .try_into()
        .expect("length checked by caller")
}

fn sub_mut<const N: usize>(buf: &mut [u8], at: usize) -> &mut [u8; N] {
    (&mut buf[at..at + N])
        .try_into()
        .expect("length checked by caller")
}

/// Encodes `message` with sequence number `seq` into `out`, returning the frame length.
///
/// `NonFinite` if a field is NaN or infinite, `BufferTooSmall` if `out` is shorter than the frame;
/// in both cases nothing meaningful has been written and nothing should be sent.
pub fn encode(message: &Message, seq: u8, out: &mut [u8]) -> Result<usize, EncodeError> {
    let ty = message.message_type();
    let n = ty.payload_len();
    let len = ty.frame_len();
    let out = out.get_mut(..len).ok_or(EncodeError::BufferTooSmall)?;
    let p = field::PAYLOAD;
    match message {
        Message::Setpoint(m) => m.emit(sub_mut(out, p))?,
        Message::Heartbeat(m) => m.emit(sub_mut(out, p)),
        Message::Command(m) => m.emit(sub_mut(out, p)),
        Message::CommandAck(m) => m.emit(sub_mut(out, p)),
        Message::Telemetry(m) => m.emit(sub_mut(out, p))?,
        Message::ParamGet(m) => m.emit(sub_mut(out, p)),
        Message::ParamSet(m) => m.emit(sub_mut(out, p))?,
        Message::ParamValue(m) => m.emit(sub_mut(out, p))?,
        Message::LinkStatus(m) => m.emit(sub_mut(out, p)),
        Message::VehicleHealth(m) => m.emit(sub_mut(out, p)),
        Message::PreviewChunk(m) => m.emit(sub_mut(out, p)),
        Message::PreviewAck(m) => m.emit(sub_mut(out, p)),
        Message::MissionClock(m) => m.emit(sub_mut(out, p)),
    }
    out[field::TYPE] = MAGIC << 4 | ty.code();
    out[field::SEQ] = seq;
    let body = HEADER_LEN + n;
    if ty.fcs_len() == 2 {
        let crc = crc16(&out[..body]);
        out[body..len].copy_from_slice(&crc.to_be_bytes());
    } else {
        let crc = crc32c(&out[..body]);
        out[body..len].copy_from_slice(&crc.to_le_bytes());
    }
    Ok(len)
}

/// Parses the payload of a frame of type `ty` (`payload.len() == ty.payload_len()`).
#[inline]
fn parse_payload(ty: MessageType, payload: &[u8]) -> Result<Message, DecodeError> {
    Ok(match ty {
        MessageType::Setpoint => Message::Setpoint(Setpoint::parse(sub(payload, 0))?),
        MessageType::Heartbeat => Message::Heartbeat(Heartbeat::parse(sub(payload, 0))?),
        MessageType::Command => Message::Command(Command::parse(sub(payload, 0))?),
        MessageType::CommandAck => Message::CommandAck(CommandAck::parse(sub(payload, 0))?),
        MessageType::Telemetry => Message::Telemetry(Telemetry::parse(sub(payload, 0))?),
        MessageType::ParamGet => Message::ParamGet(ParamGet::parse(sub(payload, 0))?),
        MessageType::ParamSet => Message::ParamSet(ParamSet::parse(sub(payload, 0))?),
        MessageType::ParamValue => Message::ParamValue(ParamValue::parse(sub(payload, 0))?),
        MessageType::LinkStatus => Message::LinkStatus(LinkStatus::parse(sub(payload, 0))),
        MessageType::VehicleHealth => {
            Message::VehicleHealth(VehicleHealth::parse(sub(payload, 0))?)
        }
        MessageType::PreviewChunk => Message::PreviewChunk(PreviewChunk::parse(sub(payload, 0))?),
        MessageType::PreviewAck => Message::PreviewAck(PreviewAck::parse(sub(payload, 0))?),
        MessageType::MissionClock => Message::MissionClock(MissionClock::parse(sub(payload, 0))),
    })
}

/// Decodes one frame starting at `bytes[0]`, returning it and its length on the wire. Bytes after
/// the frame are ignored. For a byte stream with garbage in it, use [`crate::Decoder`].
#[inline]
pub fn decode_frame(bytes: &[u8]) -> Result<(Frame, usize), DecodeError> {
    let &header = bytes.first().ok_or(DecodeError::Truncated)?;
    if header >> 4 != MAGIC {
        return Err(DecodeError::BadMagic);
    }
    let ty = MessageType::from_header(header).ok_or(DecodeError::UnknownType)?;
    let len = ty.frame_len();
    let frame = bytes.get(..len).ok_or(DecodeError::Truncated)?;
    let body = len - ty.fcs_len();
    let crc_ok = if ty.fcs_len() == 2 {
        u32::from(crc16(&frame[..body]))
            == u32::from(u16::from_be_bytes([frame[body], frame[body + 1]]))
    } else {
        let c = &frame[body..];
        crc32c(&frame[..body]) == u32::from_le_bytes([c[0], c[1], c[2], c[3]])
    };
    if !crc_ok {
        return Err(DecodeError::BadCrc);
    }
    let message = parse_payload(ty, &frame[field::PAYLOAD..body])?;
    Ok((
        Frame {
            seq: frame[field::SEQ],
            message,
        },
        len,
    ))
}

#[cfg(test)]
mod tests;
