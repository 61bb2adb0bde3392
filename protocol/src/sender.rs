//! Transmit side convenience: owns the sequence counter.

use crate::EncodeError;
use crate::frame::{Message, encode};

/// Encodes messages with consecutive sequence numbers (one counter for all types, wrapping).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sender {
    next_seq: u8,
}

impl Sender {
    /// A sender whose first frame has sequence number 0.
    pub fn new() -> Self {
        Sender { next_seq: 0 }
    }

    /// Sequence number the next successful encode will use.
    pub fn next_seq(&self) -> u8 {
        self.next_seq
    }

    /// Encodes `message` with the next sequence number. The counter advances only on success, so a
    /// refused message (NaN, short buffer) does not show up as a loss at the receiver.
    pub fn encode_next(&mut self, message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
        let n = encode(message, self.next_seq, out)?;
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(n)
    }
}
