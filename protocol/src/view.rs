//! A typed view over the bytes of one frame, in smoltcp's `Packet<T: AsRef<[u8]>>` style: field
//! accessors straight on the buffer, no copy, for tools that want to look at a frame's raw parts
//! (e.g. a link debugger showing the received check value next to the computed one).

use crate::DecodeError;
use crate::checksum::{crc16, crc32c};
use crate::frame::{HEADER_LEN, MAGIC, MessageType};

/// A buffer that starts with a complete frame of a known type (checked by [`FrameView::new_checked`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameView<T: AsRef<[u8]>> {
    buffer: T,
    ty: MessageType,
}

impl<T: AsRef<[u8]>> FrameView<T> {
    /// Wraps `buffer` after checking the header byte and that the whole frame is present. The CRC is
    /// not checked here (see [`FrameView::crc_ok`]), so corrupt frames can be inspected too.
    pub fn new_checked(buffer: T) -> Result<Self, DecodeError> {
        let b = buffer.as_ref();
        let &header = b.first().ok_or(DecodeError::Truncated)?;
        if header >> 4 != MAGIC {
            return Err(DecodeError::BadMagic);
        }
        let ty = MessageType::from_header(header).ok_or(DecodeError::UnknownType)?;
        if b.len() < ty.frame_len() {
            return Err(DecodeError::Truncated);
        }
        Ok(FrameView { buffer, ty })
    }

    /// Message type from the header byte.
    pub fn message_type(&self) -> MessageType {
        self.ty
    }

    /// Sequence number.
    pub fn seq(&self) -> u8 {
        self.buffer.as_ref()[1]
    }

    /// Payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.buffer.as_ref()[HEADER_LEN..HEADER_LEN + self.ty.payload_len()]
    }

    /// The whole frame (the buffer may be longer).
    pub fn frame(&self) -> &[u8] {
        &self.buffer.as_ref()[..self.ty.frame_len()]
    }

    /// Check value as received (CRC-16 widened, or CRC-32C).
    pub fn check_value(&self) -> u32 {
        let f = self.frame();
        let n = f.len();
        if self.ty.fcs_len() == 2 {
            u32::from(u16::from_be_bytes([f[n - 2], f[n - 1]]))
        } else {
            u32::from_le_bytes([f[n - 4], f[n - 3], f[n - 2], f[n - 1]])
        }
    }

    /// Check value computed over header and payload.
    pub fn computed_check_value(&self) -> u32 {
        let body = &self.frame()[..HEADER_LEN + self.ty.payload_len()];
        if self.ty.fcs_len() == 2 {
            u32::from(crc16(body))
        } else {
            crc32c(body)
        }
    }

    /// Whether the received check value matches.
    pub fn crc_ok(&self) -> bool {
        self.check_value() == self.computed_check_value()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::samples::SAMPLE_FRAMES;

    #[test]
    fn views_known_good_frames() {
        let v = FrameView::new_checked(SAMPLE_FRAMES[0]).expect("complete");
        assert_eq!(v.message_type(), MessageType::Setpoint);
        assert_eq!(v.seq(), 0x10);
        assert_eq!(v.payload()[..2], [0x66, 0x06]);
        assert_eq!(v.check_value(), 0x011B);
        assert!(v.crc_ok());
        let t = FrameView::new_checked(SAMPLE_FRAMES[4]).expect("complete");
        assert_eq!(t.check_value(), 0x158F_08DD);
        assert!(t.crc_ok());
    }

    #[test]
    fn rejects_incomplete_and_flags_bad_crc() {
        assert_eq!(
            FrameView::new_checked(&SAMPLE_FRAMES[0][..15]),
            Err(DecodeError::Truncated)
        );
        assert_eq!(
            FrameView::new_checked(&[0x10u8][..]),
            Err(DecodeError::BadMagic)
        );
        assert_eq!(
            FrameView::new_checked(&[0xAFu8][..]),
            Err(DecodeError::UnknownType)
        );
        let mut b = SAMPLE_FRAMES[2].to_vec();
        b[2] = 0x04;
        let v = FrameView::new_checked(&b[..]).expect("complete");
        assert!(!v.crc_ok());
    }
}
