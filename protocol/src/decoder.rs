//! Sans-IO stream decoder: bytes in, in any chunking; frames out.
//!
//! Model: rust-mavlink's `frame_decoder`. Bytes accumulate in a buffer of [`MAX_FRAME_LEN`]. A byte
//! that cannot start a frame is discarded. Once a candidate frame has its full length, it is checked;
//! on a CRC failure (or a malformed payload) only its first byte is discarded and the search resumes
//! at the next byte, so a valid frame hidden inside a corrupt one is still found.

use crate::DecodeError;
use crate::frame::{Frame, MAX_V1_FRAME_LEN as MAX_FRAME_LEN, decode_frame, frame_len};
use crate::stats::LinkStats;

/// Stream decoder with link statistics. No allocation, no I/O, no clock.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME_LEN],
    len: usize,
    /// False once a byte has been discarded, until the next valid frame.
    in_sync: bool,
    last_seq: Option<u8>,
    stats: LinkStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder with zeroed statistics.
    pub fn new() -> Self {
        Decoder {
            buf: [0; MAX_FRAME_LEN],
            len: 0,
            in_sync: true,
            last_seq: None,
            stats: LinkStats::default(),
        }
    }

    /// Statistics so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }

    /// Bytes held waiting for the rest of a candidate frame.
    pub fn buffered(&self) -> usize {
        self.len
    }

    /// Takes one byte; returns a frame if one completes.
    ///
    /// After a CRC failure the buffered bytes are rescanned, and rarely (a corrupt long frame that
    /// contains two complete short ones) two frames become ready at once: the second is returned by
    /// [`Decoder::poll`] or by the next `push`. [`Decoder::feed`] drains both.
    pub fn push(&mut self, byte: u8) -> Option<Frame> {
        if self.len == 0 {
            // Fast path for the byte that may start a frame: nothing buffered, nothing to rescan.
            if frame_len(byte).is_none() {
                self.note_discard();
                return None;
            }
        } else if self.len == MAX_FRAME_LEN {
            // Unreachable: scan() leaves fewer than MAX_FRAME_LEN bytes. Kept so that a logic error
            // costs one discarded byte instead of a panic.
            self.discard_one();
        }
        self.buf[self.len] = byte;
        self.len += 1;
        // Until the candidate is complete there is nothing to check (buf[0] is a header byte).
        if frame_len(self.buf[0]).is_some_and(|need| self.len < need) {
            return None;
        }
        self.scan()
    }

    /// Returns a frame already complete in the buffer, if any, without new input.
    pub fn poll(&mut self) -> Option<Frame> {
        self.scan()
    }

    /// Takes a chunk of bytes, calling `on_frame` for every frame completed. Same result as pushing
    /// the bytes one by one (and draining [`Decoder::poll`]), but frames that lie whole inside the
    /// chunk are decoded in place, without going through the buffer.
    pub fn feed(&mut self, mut bytes: &[u8], mut on_frame: impl FnMut(Frame)) {
        while let Some((&first, rest)) = bytes.split_first() {
            if self.len == 0 {
                match frame_len(first) {
                    None => {
                        self.note_discard();
                        bytes = rest;
                        continue;
                    }
                    Some(need) if bytes.len() >= need => {
                        match decode_frame(&bytes[..need]) {
                            Ok((frame, n)) => {
                                self.on_valid(frame.seq);
                                on_frame(frame);
                                bytes = &bytes[n..];
                            }
                            Err(e) => {
                                self.note_reject(e);
                                self.note_discard();
                                bytes = rest;
                            }
                        }
                        continue;
                    }
                    Some(_) => {}
                }
            }
            // A partial frame at the end of the chunk, or bytes already buffered: byte by byte.
            bytes = rest;
            let mut next = self.push(first);
            while let Some(f) = next {
                on_frame(f);
                next = self.poll();
            }
        }
    }

    /// Drops the first `n` buffered bytes.
    fn consume(&mut self, n: usize) {
        self.buf.copy_within(n..self.len, 0);
        self.len -= n;
    }

    #[inline]
    fn note_discard(&mut self) {
        self.stats.bytes_discarded += 1;
        self.in_sync = false;
    }

    #[inline]
    fn note_reject(&mut self, e: DecodeError) {
        if e == DecodeError::Malformed {
            self.stats.malformed += 1;
        } else {
            self.stats.crc_errors += 1;
        }
    }

    fn discard_one(&mut self) {
        self.consume(1);
        self.note_discard();
    }

    /// Establishes the invariant "buffer empty, or it starts with a header byte and holds less than
    /// that frame", returning the first valid frame found on the way.
    fn scan(&mut self) -> Option<Frame> {
        while self.len > 0 {
            let Some(need) = frame_len(self.buf[0]) else {
                self.discard_one();
                continue;
            };
            if self.len < need {
                return None;
            }
            match decode_frame(&self.buf[..need]) {
                Ok((frame, n)) => {
                    self.consume(n);
                    self.on_valid(frame.seq);
                    return Some(frame);
                }
                Err(e) => {
                    self.note_reject(e);
                    self.discard_one();
                }
            }
        }
        None
    }

    #[inline]
    fn on_valid(&mut self, seq: u8) {
        let s = &mut self.stats;
        s.frames += 1;
        if !self.in_sync {
            s.resyncs += 1;
            self.in_sync = true;
        }
        if let Some(last) = self.last_seq {
            let d = seq.wrapping_sub(last);
            if (1..=128).contains(&d) {
                s.lost += u64::from(d - 1);
            }
        }
        self.last_seq = Some(seq);
    }
}
