//! Authenticated frames (protocol version 2, `docs/protocol.md` §11).
//!
//! ```text
//! byte 0        : AUTH_MAGIC << 4 | type   (0xB0 .. 0xB8; the type codes and payloads of version 1)
//! bytes 1..5    : low 32 bits of the sender's 48-bit counter, little-endian
//! bytes 5..5+n  : payload (as version 1)
//! 8 bytes       : tag = HMAC-SHA256(key, dir || counter as u64 LE || bytes 0..5+n)[0..8]
//! 2 or 4 bytes  : CRC-16/M17 (big-endian) or CRC-32C (little-endian) over everything before it
//! ```
//!
//! The CRC is the fast reject (bit errors and garbage never reach the MAC); the tag is the
//! authentication. A receiver extends the 32-bit counter to the full value nearest to its highest
//! accepted counter, refuses counters at or below it (outside a 64-frame reorder window) as replays
//! before any cryptographic work, and only then checks the tag. Everything here is sans-IO: the
//! daemons persist the counters ([`AuthSender::next_counter`], [`AuthReceiver::highest`]).

use hmac::{Hmac, Mac};
use sha2::Sha256;

use crate::checksum::{crc16, crc32c};
use crate::decoder::Decoder;
use crate::frame::{Frame, MAGIC, MAX_CRC16_DATA_LEN, MAX_FRAME_LEN, Message, MessageType};
use crate::sender::Sender;
use crate::stats::LinkStats;
use crate::{DecodeError, EncodeError, decode_frame, encode};

type HmacSha256 = Hmac<Sha256>;

/// High nibble of every authenticated frame's first byte.
pub const AUTH_MAGIC: u8 = 0xB;
/// Counter bytes on the wire (the low 32 bits of the 48-bit counter).
pub const COUNTER_WIRE_LEN: usize = 4;
/// Header bytes before the payload of an authenticated frame (type byte, truncated counter).
pub const AUTH_HEADER_LEN: usize = 1 + COUNTER_WIRE_LEN;
/// Tag bytes (64 bits of HMAC-SHA256).
pub const TAG_LEN: usize = 8;
/// Counters are 48-bit: a sender refuses to encode at or above this value.
pub const COUNTER_LIMIT: u64 = 1 << 48;
/// Frames below the highest accepted counter that may still arrive late (once each).
pub const REORDER_WINDOW: u64 = 64;
/// Key length \[bytes\] (256 bits).
pub const KEY_LEN: usize = 32;

/// A 256-bit link key. `Debug` never shows it.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl Key {
    /// The key with these bytes.
    pub const fn from_bytes(bytes: [u8; KEY_LEN]) -> Self {
        Key(bytes)
    }

    /// The key's bytes (to write a key file; never log them).
    pub fn expose_bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    fn mac(&self) -> HmacSha256 {
        <HmacSha256 as Mac>::new_from_slice(&self.0).expect("HMAC takes keys of any length")
    }
}

impl core::fmt::Debug for Key {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("Key(<redacted>)")
    }
}

/// Which way a frame travels; part of the MAC input, so a frame cannot be reflected back to its
/// sender (both directions share one key).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Ground station → vehicle (code 0).
    GroundToVehicle,
    /// Vehicle → ground station (code 1).
    VehicleToGround,
}

impl Direction {
    /// The MAC input byte.
    pub fn code(self) -> u8 {
        match self {
            Direction::GroundToVehicle => 0,
            Direction::VehicleToGround => 1,
        }
    }
}

impl MessageType {
    /// Check-value length of the authenticated frame \[bytes\]: CRC-16 while header, counter,
    /// payload and tag fit in [`MAX_CRC16_DATA_LEN`] (Commands: always CRC-32C), else CRC-32C.
    #[inline]
    pub fn auth_fcs_len(self) -> usize {
        if self != MessageType::Command
            && AUTH_HEADER_LEN + self.payload_len() + TAG_LEN <= MAX_CRC16_DATA_LEN
        {
            2
        } else {
            4
        }
    }

    /// Authenticated frame length on the wire \[bytes\].
    #[inline]
    pub fn auth_frame_len(self) -> usize {
        AUTH_HEADER_LEN + self.payload_len() + TAG_LEN + self.auth_fcs_len()
    }

    /// The type whose authenticated frames start with `byte`.
    #[inline]
    pub fn from_auth_header(byte: u8) -> Option<Self> {
        if byte >> 4 != AUTH_MAGIC {
            return None;
        }
        MessageType::ALL.get(usize::from(byte & 0x0F)).copied()
    }
}

/// Length of the frame (either version) that starts with `byte`, if it is a header byte.
#[inline]
pub fn any_frame_len(byte: u8) -> Option<usize> {
    if let Some(ty) = MessageType::from_header(byte) {
        Some(ty.frame_len())
    } else {
        MessageType::from_auth_header(byte).map(MessageType::auth_frame_len)
    }
}

/// The full MAC (32 bytes) over `dir || counter (u64 LE) || data`, with a keyed state.
fn mac_over(keyed: &HmacSha256, dir: Direction, counter: u64, data: &[u8]) -> HmacSha256 {
    let mut m = keyed.clone();
    m.update(&[dir.code()]);
    m.update(&counter.to_le_bytes());
    m.update(data);
    m
}

/// HMAC-SHA256 of the concatenation of `parts` under `key` (for the known-answer tests and for a
/// second implementation to compare against).
pub fn hmac_sha256(key: &[u8], parts: &[&[u8]]) -> [u8; 32] {
    let mut m = <HmacSha256 as Mac>::new_from_slice(key).expect("HMAC takes keys of any length");
    for p in parts {
        m.update(p);
    }
    m.finalize().into_bytes().into()
}

fn write_fcs(ty: MessageType, out: &mut [u8], body: usize) -> usize {
    if ty.auth_fcs_len() == 2 {
        let c = crc16(&out[..body]);
        out[body..body + 2].copy_from_slice(&c.to_be_bytes());
        body + 2
    } else {
        let c = crc32c(&out[..body]);
        out[body..body + 4].copy_from_slice(&c.to_le_bytes());
        body + 4
    }
}

fn fcs_ok(ty: MessageType, frame: &[u8]) -> bool {
    let body = frame.len() - ty.auth_fcs_len();
    if ty.auth_fcs_len() == 2 {
        crc16(&frame[..body]) == u16::from_be_bytes([frame[body], frame[body + 1]])
    } else {
        let c = &frame[body..];
        crc32c(&frame[..body]) == u32::from_le_bytes([c[0], c[1], c[2], c[3]])
    }
}

fn encode_with(
    keyed: &HmacSha256,
    dir: Direction,
    counter: u64,
    message: &Message,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    let ty = message.message_type();
    let len = ty.auth_frame_len();
    if counter >= COUNTER_LIMIT {
        return Err(EncodeError::CounterExhausted);
    }
    let out = out.get_mut(..len).ok_or(EncodeError::BufferTooSmall)?;
    // The version-1 encoder writes header, 1-byte seq and payload; shift the payload into place.
    let mut v1 = [0u8; MAX_FRAME_LEN];
    encode(message, 0, &mut v1)?;
    let n = ty.payload_len();
    out[0] = AUTH_MAGIC << 4 | ty.code();
    out[1..AUTH_HEADER_LEN].copy_from_slice(&(counter as u32).to_le_bytes());
    out[AUTH_HEADER_LEN..AUTH_HEADER_LEN + n].copy_from_slice(&v1[2..2 + n]);
    let signed = AUTH_HEADER_LEN + n;
    let tag = mac_over(keyed, dir, counter, &out[..signed])
        .finalize()
        .into_bytes();
    out[signed..signed + TAG_LEN].copy_from_slice(&tag[..TAG_LEN]);
    Ok(write_fcs(ty, out, signed + TAG_LEN))
}

/// Encodes one authenticated frame with an explicit counter (tests, examples, second
/// implementations). Daemons use [`AuthSender`], which never reuses a counter.
pub fn encode_auth(
    key: &Key,
    dir: Direction,
    counter: u64,
    message: &Message,
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    encode_with(&key.mac(), dir, counter, message, out)
}

/// Transmit side of an authenticated link: the key and the next counter.
///
/// Counters must never repeat under one key. The daemon persists a high-water mark: it reserves a
/// block of counters on disk before using them ([`AuthSender::reserved_until`],
/// [`AuthSender::extend_reservation`]); after a restart it starts at the persisted mark, so a
/// crash costs at most one unused block, never a reuse.
#[derive(Clone)]
pub struct AuthSender {
    keyed: HmacSha256,
    dir: Direction,
    next: u64,
    limit: u64,
}

impl core::fmt::Debug for AuthSender {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("AuthSender")
            .field("dir", &self.dir)
            .field("next", &self.next)
            .field("limit", &self.limit)
            .finish_non_exhaustive()
    }
}

impl AuthSender {
    /// A sender whose first frame carries counter `start`, allowed up to (not including) `limit`
    /// (at most [`COUNTER_LIMIT`]).
    pub fn new(key: &Key, dir: Direction, start: u64, limit: u64) -> Self {
        AuthSender {
            keyed: key.mac(),
            dir,
            next: start,
            limit: limit.min(COUNTER_LIMIT),
        }
    }

    /// Counter of the next frame.
    pub fn next_counter(&self) -> u64 {
        self.next
    }

    /// Counters below this value may be used.
    pub fn reserved_until(&self) -> u64 {
        self.limit
    }

    /// Raises the reservation (after the daemon persisted the new mark).
    pub fn extend_reservation(&mut self, limit: u64) {
        self.limit = self.limit.max(limit.min(COUNTER_LIMIT));
    }

    /// Encodes `message` with the next counter; the counter advances only on success.
    /// `CounterExhausted` when the reservation is used up.
    pub fn encode_next(&mut self, message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
        if self.next >= self.limit {
            return Err(EncodeError::CounterExhausted);
        }
        let n = encode_with(&self.keyed, self.dir, self.next, message, out)?;
        self.next += 1;
        Ok(n)
    }
}

/// Why an authenticated frame (CRC already valid) was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AuthError {
    /// Counter at or below the highest accepted one (outside the window, or already seen).
    Replay,
    /// The tag does not match (forged, wrong key, wrong direction, or a counter extension that is
    /// not the sender's).
    BadMac,
    /// Tag valid but the payload holds a value no encoder emits.
    Malformed,
}

/// What an accepted authenticated frame was.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Accepted {
    /// The full counter.
    pub counter: u64,
    /// Frames skipped since the previous highest (0 in order; a reordered frame counts 0).
    pub skipped: u64,
    /// It arrived after a frame with a higher counter (inside the reorder window).
    pub reordered: bool,
}

/// Receive side of an authenticated link: key, highest accepted counter, reorder window.
#[derive(Clone)]
pub struct AuthReceiver {
    keyed: HmacSha256,
    dir: Direction,
    highest: Option<u64>,
    /// Bit i set: counter `highest - i` was accepted (bit 0 is `highest` itself).
    seen: u64,
}

impl core::fmt::Debug for AuthReceiver {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("AuthReceiver")
            .field("dir", &self.dir)
            .field("highest", &self.highest)
            .finish_non_exhaustive()
    }
}

impl AuthReceiver {
    /// A receiver of frames travelling `dir`. `highest`: the persisted highest accepted counter
    /// (None for a fresh key): every counter at or below it is refused as a replay.
    pub fn new(key: &Key, dir: Direction, highest: Option<u64>) -> Self {
        AuthReceiver {
            keyed: key.mac(),
            dir,
            highest,
            // After a restart nothing below the mark is acceptable: the window starts full.
            seen: if highest.is_some() { u64::MAX } else { 0 },
        }
    }

    /// Highest counter accepted so far (or restored), to persist.
    pub fn highest(&self) -> Option<u64> {
        self.highest
    }

    /// The full counter a frame carrying `low` (its low 32 bits) stands for: the value nearest to
    /// the highest accepted counter (0 before any), or `None` if that lies below 0 or at or above
    /// [`COUNTER_LIMIT`].
    pub fn extend(&self, low: u32) -> Option<u64> {
        u64::try_from(self.extend_signed(low))
            .ok()
            .filter(|&c| c < COUNTER_LIMIT)
    }

    fn extend_signed(&self, low: u32) -> i64 {
        // highest < 2^48, so neither the conversion nor the sum can overflow an i64.
        crate::wrap::extend_nearest(self.highest.unwrap_or(0) as i64, low)
    }

    /// The full counter of a complete authenticated frame if its tag is valid for it (extended from
    /// this receiver's highest), whatever the replay window says; changes nothing. For tools that
    /// tell a replay (genuine tag, old counter) from a forgery.
    pub fn verify(&self, frame: &[u8]) -> Option<u64> {
        let ty = MessageType::from_auth_header(*frame.first()?)?;
        if frame.len() != ty.auth_frame_len() {
            return None;
        }
        let counter = self.extend(u32::from_le_bytes([frame[1], frame[2], frame[3], frame[4]]))?;
        let signed = AUTH_HEADER_LEN + ty.payload_len();
        mac_over(&self.keyed, self.dir, counter, &frame[..signed])
            .verify_truncated_left(&frame[signed..signed + TAG_LEN])
            .ok()
            .map(|()| counter)
    }

    /// Checks one complete authenticated frame whose CRC has been verified: counter, then tag,
    /// then payload. Only an accepted frame changes the receiver's state.
    pub fn check(&mut self, frame: &[u8]) -> Result<(Frame, Accepted), AuthError> {
        let ty = frame
            .first()
            .and_then(|&b| MessageType::from_auth_header(b))
            .ok_or(AuthError::BadMac)?;
        if frame.len() != ty.auth_frame_len() {
            return Err(AuthError::BadMac);
        }
        let low = u32::from_le_bytes([frame[1], frame[2], frame[3], frame[4]]);
        // A counter below 0 is at or below any highest: a replay (or a forgery; no MAC spent).
        let counter = match self.extend_signed(low) {
            c if c < 0 => return Err(AuthError::Replay),
            c if c as u64 >= COUNTER_LIMIT => return Err(AuthError::BadMac),
            c => c as u64,
        };
        let (reordered, skipped) = match self.highest {
            Some(h) if counter <= h => {
                let back = h - counter;
                if back >= REORDER_WINDOW || self.seen >> back & 1 == 1 {
                    return Err(AuthError::Replay);
                }
                (true, 0)
            }
            Some(h) => (false, counter - h - 1),
            None => (false, 0),
        };
        let n = ty.payload_len();
        let signed = AUTH_HEADER_LEN + n;
        let m = mac_over(&self.keyed, self.dir, counter, &frame[..signed]);
        m.verify_truncated_left(&frame[signed..signed + TAG_LEN])
            .map_err(|_| AuthError::BadMac)?;
        let message = parse_auth_payload(ty, frame).map_err(|_| AuthError::Malformed)?;
        let f = Frame {
            seq: counter as u8,
            message,
        };
        match self.highest {
            Some(h) if counter <= h => self.seen |= 1 << (h - counter),
            Some(h) => {
                let shift = counter - h;
                self.seen = if shift >= 64 { 0 } else { self.seen << shift };
                self.seen |= 1;
                self.highest = Some(counter);
            }
            None => {
                self.seen = 1;
                self.highest = Some(counter);
            }
        }
        Ok((
            f,
            Accepted {
                counter,
                skipped,
                reordered,
            },
        ))
    }
}

/// The message of an authenticated frame of type `ty` (length checked), through the version-1
/// parser: a version-1 frame is rebuilt around the payload.
fn parse_auth_payload(ty: MessageType, frame: &[u8]) -> Result<Message, DecodeError> {
    let n = ty.payload_len();
    let mut v1 = [0u8; MAX_FRAME_LEN];
    v1[0] = MAGIC << 4 | ty.code();
    v1[2..2 + n].copy_from_slice(&frame[AUTH_HEADER_LEN..AUTH_HEADER_LEN + n]);
    let body = 2 + n;
    if ty.fcs_len() == 2 {
        let c = crc16(&v1[..body]);
        v1[body..body + 2].copy_from_slice(&c.to_be_bytes());
    } else {
        let c = crc32c(&v1[..body]);
        v1[body..body + 4].copy_from_slice(&c.to_le_bytes());
    }
    decode_frame(&v1[..ty.frame_len()]).map(|(f, _)| f.message)
}

/// An authenticated frame whose CRC and payload were checked but whose tag was not (no key): what a
/// capture tool shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unverified {
    /// The message type.
    pub ty: MessageType,
    /// The low 32 bits of the sender's counter, as on the wire.
    pub counter_low: u32,
    /// The 64-bit tag, as on the wire.
    pub tag: [u8; TAG_LEN],
    /// The payload, parsed.
    pub message: Message,
}

/// Parses one authenticated frame starting at `bytes[0]` without a key: header, CRC, payload.
/// Returns it and its length; the tag is not verified (use [`AuthReceiver::verify`]).
pub fn inspect(bytes: &[u8]) -> Result<(Unverified, usize), DecodeError> {
    let &first = bytes.first().ok_or(DecodeError::Truncated)?;
    if first >> 4 != AUTH_MAGIC {
        return Err(DecodeError::BadMagic);
    }
    let ty = MessageType::from_auth_header(first).ok_or(DecodeError::UnknownType)?;
    let len = ty.auth_frame_len();
    let frame = bytes.get(..len).ok_or(DecodeError::Truncated)?;
    if !fcs_ok(ty, frame) {
        return Err(DecodeError::BadCrc);
    }
    let signed = AUTH_HEADER_LEN + ty.payload_len();
    let mut tag = [0u8; TAG_LEN];
    tag.copy_from_slice(&frame[signed..signed + TAG_LEN]);
    Ok((
        Unverified {
            ty,
            counter_low: u32::from_le_bytes([frame[1], frame[2], frame[3], frame[4]]),
            tag,
            message: parse_auth_payload(ty, frame)?,
        },
        len,
    ))
}

/// Stream decoder of a keyed link: frames of both versions are found (same resynchronisation as
/// [`Decoder`]), only authenticated ones that pass CRC, counter and tag are delivered. A
/// CRC-valid version-1 frame is refused and counted as a downgrade attempt, whatever its type.
#[derive(Debug, Clone)]
pub struct AuthDecoder {
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    in_sync: bool,
    rx: AuthReceiver,
    last: Option<Accepted>,
    stats: LinkStats,
}

impl AuthDecoder {
    /// A decoder accepting frames travelling `dir` under `key`, refusing counters at or below
    /// `highest` (the persisted mark, None for a fresh key).
    pub fn new(key: &Key, dir: Direction, highest: Option<u64>) -> Self {
        AuthDecoder {
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            in_sync: true,
            rx: AuthReceiver::new(key, dir, highest),
            last: None,
            stats: LinkStats::default(),
        }
    }

    /// Statistics so far (`frames` counts accepted frames only).
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// The receiver (its highest accepted counter is what to persist).
    pub fn receiver(&self) -> &AuthReceiver {
        &self.rx
    }

    /// The last frame accepted, with its full counter.
    pub fn last_accepted(&self) -> Option<Accepted> {
        self.last
    }

    /// Bytes held waiting for the rest of a candidate frame.
    pub fn buffered(&self) -> usize {
        self.len
    }

    /// Takes one byte; returns a frame if one completes and is accepted. As with
    /// [`Decoder::push`], a second ready frame comes out of [`AuthDecoder::poll`].
    pub fn push(&mut self, byte: u8) -> Option<Frame> {
        if self.len == 0 && any_frame_len(byte).is_none() {
            self.note_discard();
            return None;
        }
        if self.len == MAX_FRAME_LEN {
            self.discard(1);
        }
        self.buf[self.len] = byte;
        self.len += 1;
        if any_frame_len(self.buf[0]).is_some_and(|need| self.len < need) {
            return None;
        }
        self.scan()
    }

    /// Returns a frame already complete in the buffer, if any.
    pub fn poll(&mut self) -> Option<Frame> {
        self.scan()
    }

    /// Takes a chunk, calling `on_frame` for every accepted frame. Same result as pushing the bytes
    /// one by one, but frames that lie whole inside the chunk are checked in place.
    pub fn feed(&mut self, mut bytes: &[u8], mut on_frame: impl FnMut(Frame)) {
        while let Some((&first, rest)) = bytes.split_first() {
            if self.len == 0 {
                match any_frame_len(first) {
                    None => {
                        self.note_discard();
                        bytes = rest;
                        continue;
                    }
                    Some(need) if bytes.len() >= need => {
                        match self.judge(&bytes[..need]) {
                            Verdict::Accept(f) => {
                                on_frame(f);
                                bytes = &bytes[need..];
                            }
                            Verdict::ConsumeAll => {
                                self.stats.bytes_discarded += need as u64;
                                self.in_sync = false;
                                bytes = &bytes[need..];
                            }
                            Verdict::DropOne => {
                                self.note_discard();
                                bytes = rest;
                            }
                        }
                        continue;
                    }
                    Some(_) => {}
                }
            }
            bytes = rest;
            let mut next = self.push(first);
            while let Some(f) = next {
                on_frame(f);
                next = self.poll();
            }
        }
    }

    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    fn note_discard(&mut self) {
        self.stats.bytes_discarded += 1;
        self.in_sync = false;
    }

    fn discard(&mut self, n: usize) {
        self.consume(n);
        self.stats.bytes_discarded += n as u64;
        self.in_sync = false;
    }

    /// Checks one complete candidate (its first byte is a header byte of either version, its
    /// length that header's frame length), updating the statistics.
    #[inline]
    fn judge(&mut self, cand: &[u8]) -> Verdict {
        let Some(ty) = MessageType::from_auth_header(cand[0]) else {
            // Version 1: a valid one is a downgrade attempt, consumed whole; else noise.
            return match decode_frame(cand) {
                Ok(_) => {
                    self.stats.downgrades += 1;
                    Verdict::ConsumeAll
                }
                Err(DecodeError::Malformed) => {
                    self.stats.malformed += 1;
                    Verdict::DropOne
                }
                Err(_) => {
                    self.stats.crc_errors += 1;
                    Verdict::DropOne
                }
            };
        };
        if !fcs_ok(ty, cand) {
            self.stats.crc_errors += 1;
            return Verdict::DropOne;
        }
        match self.rx.check(cand) {
            Ok((frame, acc)) => {
                let s = &mut self.stats;
                s.frames += 1;
                s.lost += acc.skipped;
                if acc.reordered {
                    s.reorders += 1;
                    // It had been counted lost when the higher counter arrived.
                    s.lost = s.lost.saturating_sub(1);
                }
                if !self.in_sync {
                    s.resyncs += 1;
                    self.in_sync = true;
                }
                self.last = Some(acc);
                Verdict::Accept(frame)
            }
            Err(AuthError::Replay) => {
                self.stats.replays += 1;
                Verdict::ConsumeAll
            }
            Err(AuthError::BadMac) => {
                self.stats.mac_failures += 1;
                Verdict::DropOne
            }
            Err(AuthError::Malformed) => {
                self.stats.malformed += 1;
                Verdict::DropOne
            }
        }
    }

    fn scan(&mut self) -> Option<Frame> {
        while self.len > 0 {
            let Some(need) = any_frame_len(self.buf[0]) else {
                self.discard(1);
                continue;
            };
            if self.len < need {
                return None;
            }
            let mut cand = [0u8; MAX_FRAME_LEN];
            cand[..need].copy_from_slice(&self.buf[..need]);
            match self.judge(&cand[..need]) {
                Verdict::Accept(f) => {
                    self.consume(need);
                    return Some(f);
                }
                Verdict::ConsumeAll => self.discard(need),
                Verdict::DropOne => self.discard(1),
            }
        }
        None
    }
}

enum Verdict {
    Accept(Frame),
    /// A genuine frame refused whole (replay, downgrade).
    ConsumeAll,
    /// Not a frame: drop its first byte and rescan.
    DropOne,
}

/// The receive side of a link, keyed or not (the daemons hold one of these).
// One per daemon, allocation-free (no_std, no Box): the size difference costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum LinkDecoder {
    /// Version-1 frames only (`--insecure`).
    Plain(Decoder),
    /// Authenticated frames only.
    Auth(AuthDecoder),
}

impl LinkDecoder {
    /// Takes one byte.
    #[inline]
    pub fn push(&mut self, byte: u8) -> Option<Frame> {
        match self {
            LinkDecoder::Plain(d) => d.push(byte),
            LinkDecoder::Auth(d) => d.push(byte),
        }
    }

    /// A second frame that completed with the last byte.
    #[inline]
    pub fn poll(&mut self) -> Option<Frame> {
        match self {
            LinkDecoder::Plain(d) => d.poll(),
            LinkDecoder::Auth(d) => d.poll(),
        }
    }

    /// Takes a chunk, calling `on_frame` for every frame accepted.
    pub fn feed(&mut self, bytes: &[u8], on_frame: impl FnMut(Frame)) {
        match self {
            LinkDecoder::Plain(d) => d.feed(bytes, on_frame),
            LinkDecoder::Auth(d) => d.feed(bytes, on_frame),
        }
    }

    /// Statistics.
    pub fn stats(&self) -> &LinkStats {
        match self {
            LinkDecoder::Plain(d) => d.stats(),
            LinkDecoder::Auth(d) => d.stats(),
        }
    }

    /// Highest accepted counter (keyed links only), to persist.
    pub fn highest_counter(&self) -> Option<u64> {
        match self {
            LinkDecoder::Plain(_) => None,
            LinkDecoder::Auth(d) => d.receiver().highest(),
        }
    }

    /// Whether the link is keyed.
    pub fn is_authenticated(&self) -> bool {
        matches!(self, LinkDecoder::Auth(_))
    }

    /// Bytes held waiting for the rest of a candidate frame (0: the stream is between frames).
    pub fn buffered(&self) -> usize {
        match self {
            LinkDecoder::Plain(d) => d.buffered(),
            LinkDecoder::Auth(d) => d.buffered(),
        }
    }
}

/// The transmit side of a link, keyed or not.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum LinkSender {
    /// Version-1 frames.
    Plain(Sender),
    /// Authenticated frames.
    Auth(AuthSender),
}

impl LinkSender {
    /// Encodes `message` as the next frame.
    #[inline]
    pub fn encode_next(&mut self, message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
        match self {
            LinkSender::Plain(s) => s.encode_next(message, out),
            LinkSender::Auth(s) => s.encode_next(message, out),
        }
    }

    /// The authenticated sender, if keyed (its counter and reservation are what to persist).
    pub fn auth_mut(&mut self) -> Option<&mut AuthSender> {
        match self {
            LinkSender::Plain(_) => None,
            LinkSender::Auth(s) => Some(s),
        }
    }
}

#[cfg(test)]
mod tests;
