use super::*;
use crate::samples::{MESSAGES, SAMPLE_FRAMES, SAMPLE_SEQ0};
use crate::wire::setpoint::Setpoint;

#[test]
fn frame_lengths() {
    assert_eq!(MessageType::Setpoint.frame_len(), 16);
    assert_eq!(MAX_V1_FRAME_LEN, 42);
    assert_eq!(MAX_FRAME_LEN, 53);
    assert_eq!(MessageType::Command.frame_len(), 8);
    let longest = MessageType::ALL.iter().map(|t| t.frame_len()).max();
    assert_eq!(longest, Some(MAX_V1_FRAME_LEN));
    let longest = MessageType::ALL.iter().map(|t| t.auth_frame_len()).max();
    assert_eq!(longest, Some(MAX_FRAME_LEN));
    for ty in MessageType::ALL {
        assert_eq!(
            ty.fcs_len() == 2,
            ty != MessageType::Command && HEADER_LEN + ty.payload_len() <= MAX_CRC16_DATA_LEN
        );
        assert_eq!(MessageType::from_header(MAGIC << 4 | ty.code()), Some(ty));
    }
    for code in 13..16 {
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
    assert_eq!(decode_frame(&[0xAD, 0, 0]), Err(DecodeError::UnknownType));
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

/// A Command born from noise needs its header byte, a kind 1..=4 (4/256), the complement of the
/// kind (1/256) and a CRC-32C match (2^-32): 2^-46 per byte position of garbage that starts with
/// the header byte, 2^-54 per arbitrary position (docs/protocol.md §4.4). Neither random
/// candidates nor well-formed payloads with a random check decode.
#[test]
fn commands_are_not_born_from_noise() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xC0DE);
    let mut buf = [0u8; 8];
    let (mut random_ok, mut payload_ok) = (0, 0);
    for _ in 0..(1 << 20) {
        rng.fill(&mut buf[..]);
        buf[0] = 0xA2;
        random_ok += usize::from(decode_frame(&buf).is_ok());
        let kind = rng.random_range(1..=4u8);
        buf[2] = kind;
        buf[3] = !kind;
        payload_ok += usize::from(decode_frame(&buf).is_ok());
    }
    assert_eq!((random_ok, payload_ok), (0, 0));
    // Every single-bit error and every 2-bit error of the kind byte pair is caught.
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode(&MESSAGES[2], 0x12, &mut out).expect("encodes");
    for i in 0..n * 8 {
        for j in i..n * 8 {
            let mut f = out;
            f[i / 8] ^= 1 << (i % 8);
            if j != i {
                f[j / 8] ^= 1 << (j % 8);
            }
            assert!(decode_frame(&f[..n]).is_err(), "bits {i} {j}");
        }
    }
}
