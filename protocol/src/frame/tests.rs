use super::*;
use crate::samples::{MESSAGES, SAMPLE_FRAMES, SAMPLE_SEQ0};
use crate::wire::setpoint::Setpoint;

#[test]
fn frame_lengths() {
    assert_eq!(MessageType::Setpoint.frame_len(), 16);
    assert_eq!(MAX_FRAME_LEN, 39);
    let longest = MessageType::ALL.iter().map(|t| t.frame_len()).max();
    assert_eq!(longest, Some(MAX_FRAME_LEN));
    for ty in MessageType::ALL {
        assert_eq!(
            ty.fcs_len() == 2,
            HEADER_LEN + ty.payload_len() <= MAX_CRC16_DATA_LEN
        );
        assert_eq!(MessageType::from_header(MAGIC << 4 | ty.code()), Some(ty));
    }
    for code in 8..16 {
        assert_eq!(MessageType::from_header(MAGIC << 4 | code), None);
    }
}

#[test]
fn known_good_frames_for_every_type() {
    for (i, (msg, bytes)) in MESSAGES.iter().zip(SAMPLE_FRAMES).enumerate() {
        let seq = SAMPLE_SEQ0 + i as u8;
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode(msg, seq, &mut out).expect("encodable");
        assert_eq!(&out[..n], bytes, "{:?}", msg.message_type());
        let (frame, len) = decode_frame(bytes).expect("valid");
        assert_eq!(len, bytes.len());
        assert_eq!(frame.seq, seq);
        assert_eq!(frame.message.message_type(), msg.message_type());
        // Decoding then re-encoding reproduces the bytes exactly.
        let n = encode(&frame.message, frame.seq, &mut out).expect("encodable");
        assert_eq!(&out[..n], bytes);
    }
}

#[test]
fn every_single_bit_flip_is_detected() {
    for bytes in SAMPLE_FRAMES {
        for bit in 0..bytes.len() * 8 {
            let mut b = bytes.to_vec();
            b[bit / 8] ^= 1 << (bit % 8);
            assert!(decode_frame(&b).is_err(), "bit {bit} of {bytes:02X?}");
        }
    }
}

#[test]
fn decode_errors() {
    let sp = SAMPLE_FRAMES[0];
    assert_eq!(decode_frame(&[]), Err(DecodeError::Truncated));
    assert_eq!(decode_frame(&sp[..15]), Err(DecodeError::Truncated));
    assert_eq!(decode_frame(&[0x50, 0, 0]), Err(DecodeError::BadMagic));
    assert_eq!(decode_frame(&[0xA8, 0, 0]), Err(DecodeError::UnknownType));
    let mut bad = sp.to_vec();
    bad[15] ^= 0xFF;
    assert_eq!(decode_frame(&bad), Err(DecodeError::BadCrc));
    // Trailing bytes are not part of the frame.
    let mut long = sp.to_vec();
    long.extend_from_slice(&[1, 2, 3]);
    assert_eq!(decode_frame(&long).map(|(_, n)| n), Ok(16));
    // A CRC-valid frame carrying the reserved code -32768 is malformed.
    let mut m = [0u8; 16];
    m[0] = 0xA0;
    m[2] = 0x00;
    m[3] = 0x80;
    let crc = crate::checksum::crc16(&m[..14]);
    m[14..].copy_from_slice(&crc.to_be_bytes());
    assert_eq!(decode_frame(&m), Err(DecodeError::Malformed));
}

#[test]
fn encode_errors() {
    let msg = MESSAGES[0];
    let mut out = [0u8; 15];
    assert_eq!(encode(&msg, 0, &mut out), Err(EncodeError::BufferTooSmall));
    let mut out = [0u8; 16];
    assert_eq!(encode(&msg, 0, &mut out), Ok(16));
    let nan = Message::Setpoint(Setpoint {
        u_tilde: f32::NAN,
        ..crate::samples::SETPOINT
    });
    let mut out = [0u8; MAX_FRAME_LEN];
    assert_eq!(encode(&nan, 0, &mut out), Err(EncodeError::NonFinite));
}
