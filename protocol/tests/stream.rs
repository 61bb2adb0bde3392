//! Stream decoder behaviour: chunking, resynchronisation, truncation, garbage, statistics.

use protocol::samples::{MESSAGES, SAMPLE_FRAMES};
use protocol::{Decoder, Frame, MAX_FRAME_LEN, Message, Sender, Setpoint, decode_frame, encode};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// The known-good frame `i`, decoded (field values quantised as the receiver sees them).
fn sample(i: usize) -> Frame {
    decode_frame(SAMPLE_FRAMES[i]).expect("known-good").0
}

fn decode_all(bytes: &[u8], chunk: usize) -> (Vec<Frame>, Decoder) {
    let mut d = Decoder::new();
    let mut out = Vec::new();
    for c in bytes.chunks(chunk) {
        d.feed(c, |f| out.push(f));
    }
    (out, d)
}

/// A stream of `n` frames of every type from one sender, and the frames as the receiver should see them.
fn clean_stream(n: usize) -> (Vec<u8>, Vec<Frame>) {
    let mut s = Sender::new();
    let mut bytes = Vec::new();
    let mut frames = Vec::new();
    for i in 0..n {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let len = s
            .encode_next(&MESSAGES[i % MESSAGES.len()], &mut buf)
            .expect("encodable");
        bytes.extend_from_slice(&buf[..len]);
        frames.push(decode_frame(&buf[..len]).expect("valid").0);
    }
    (bytes, frames)
}

#[test]
fn every_chunk_size_gives_the_same_frames() {
    let (bytes, expected) = clean_stream(300);
    for chunk in 1..=bytes.len() {
        let (got, d) = decode_all(&bytes, chunk);
        assert_eq!(got, expected, "chunk size {chunk}");
        let s = d.stats();
        assert_eq!(
            (s.frames, s.lost, s.crc_errors, s.resyncs, s.bytes_discarded),
            (300, 0, 0, 0, 0)
        );
    }
}

#[test]
fn push_one_byte_at_a_time_yields_frame_on_its_last_byte() {
    let mut d = Decoder::new();
    for bytes in SAMPLE_FRAMES {
        for (i, &b) in bytes.iter().enumerate() {
            let got = d.push(b);
            assert_eq!(got.is_some(), i == bytes.len() - 1);
        }
        assert_eq!(d.buffered(), 0);
    }
}

#[test]
fn valid_frame_hidden_inside_a_corrupt_one() {
    // A telemetry header promises 42 bytes; inside them sit a setpoint and a heartbeat frame.
    let mut stream = vec![0xA4, 0x00, 0x13, 0x37];
    stream.extend_from_slice(SAMPLE_FRAMES[0]);
    stream.extend_from_slice(SAMPLE_FRAMES[1]);
    stream.extend_from_slice(SAMPLE_FRAMES[2]);
    stream.extend_from_slice(SAMPLE_FRAMES[7]);
    for chunk in 1..=stream.len() {
        let (got, d) = decode_all(&stream, chunk);
        let types: Vec<_> = got.iter().map(|f| f.message.message_type()).collect();
        let want: Vec<_> = [0, 1, 2, 7]
            .iter()
            .map(|&i| MESSAGES[i].message_type())
            .collect();
        assert_eq!(types, want, "chunk {chunk}");
        assert_eq!(d.stats().bytes_discarded, 4);
        assert_eq!(d.stats().crc_errors, 1);
        assert_eq!(d.stats().resyncs, 1);
    }
}

#[test]
fn corrupted_frame_then_good_frames() {
    let mut stream = SAMPLE_FRAMES[4].to_vec();
    stream[20] ^= 0x01;
    stream.extend_from_slice(SAMPLE_FRAMES[0]);
    let (got, d) = decode_all(&stream, 7);
    assert_eq!(got.len(), 1);
    assert_eq!(got[0], sample(0));
    assert_eq!(d.stats().bytes_discarded, SAMPLE_FRAMES[4].len() as u64);
}

#[test]
fn push_and_poll_drain_two_frames_freed_by_one_rescan() {
    // Two setpoint frames (32 bytes) fit inside the 42 bytes a stray telemetry header waits for.
    let mut stream = vec![0xA4];
    stream.extend_from_slice(SAMPLE_FRAMES[0]);
    stream.extend_from_slice(SAMPLE_FRAMES[0]);
    stream.extend_from_slice(&[0u8; 9]);
    let mut d = Decoder::new();
    let mut got = 0;
    for &b in &stream {
        if d.push(b).is_some() {
            got += 1;
            while d.poll().is_some() {
                got += 1;
            }
        }
    }
    assert_eq!(got, 2);
}

#[test]
fn truncated_frames_are_dropped_and_the_next_frame_recovered() {
    for (t, bytes) in SAMPLE_FRAMES.iter().enumerate() {
        for cut in 1..bytes.len() {
            let mut stream = bytes[..cut].to_vec();
            stream.extend_from_slice(SAMPLE_FRAMES[0]);
            // Idle line (0x00 is never a header byte) flushes any candidate still waiting for bytes.
            stream.extend_from_slice(&[0u8; MAX_FRAME_LEN]);
            let (got, _) = decode_all(&stream, 1);
            assert_eq!(got.len(), 1, "type {t} cut at {cut}");
            assert_eq!(got[0], sample(0), "type {t} cut at {cut}");
        }
    }
}

#[test]
fn truncated_frame_at_end_of_stream_yields_nothing() {
    for bytes in SAMPLE_FRAMES {
        let (got, d) = decode_all(&bytes[..bytes.len() - 1], 3);
        assert!(got.is_empty());
        assert_eq!(d.buffered(), bytes.len() - 1);
    }
}

/// Random garbage never panics, and whatever it yields is a genuine CRC collision: the frame's own
/// encoding is exactly the bytes that preceded it. Expected rate: 8 of 256 byte values start a
/// frame, and a 16-bit CRC matches by chance once in 65536, so about 0.5 per megabyte.
#[test]
fn random_garbage_yields_only_crc_collisions() {
    let mut rng = Pcg64::seed_from_u64(7);
    let mut d = Decoder::new();
    let n = 4_000_000;
    let mut stream = vec![0u8; n];
    rng.fill(&mut stream[..]);
    let mut collisions = 0;
    let mut frame_bytes = 0u64;
    for (i, &b) in stream.iter().enumerate() {
        if let Some(f) = d.push(b) {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let len = encode(&f.message, f.seq, &mut buf).expect("decoded frames re-encode");
            assert_eq!(
                &buf[..len],
                &stream[i + 1 - len..=i],
                "frame at byte {i} is not in the input"
            );
            collisions += 1;
            frame_bytes += len as u64;
        }
        assert!(d.poll().is_none());
    }
    let s = *d.stats();
    assert!(
        collisions <= 12,
        "{collisions} collisions in {n} bytes (expected ~2)"
    );
    assert_eq!(s.frames, collisions);
    assert_eq!(
        s.bytes_discarded + frame_bytes + d.buffered() as u64,
        n as u64
    );
    assert!(s.crc_errors > 0);
}

/// Valid frames interleaved with random garbage are all recovered, in order.
#[test]
fn frames_between_garbage_are_all_recovered() {
    let mut rng = Pcg64::seed_from_u64(11);
    let (clean, expected) = clean_stream(2000);
    let mut stream = Vec::new();
    let mut at = 0;
    for f in &expected {
        let len = f.message.message_type().frame_len();
        for _ in 0..rng.random_range(0..40) {
            stream.push(rng.random::<u8>());
        }
        stream.extend_from_slice(&clean[at..at + len]);
        at += len;
    }
    stream.extend_from_slice(&[0u8; MAX_FRAME_LEN]);
    let (got, d) = decode_all(&stream, 5);
    // Any extra frame must be a CRC collision inside the garbage; check every expected one arrived
    // in order by matching subsequences.
    let mut it = got.iter();
    for e in &expected {
        assert!(it.any(|g| g == e), "frame seq {} missing", e.seq);
    }
    assert!(got.len() - expected.len() <= 3);
    assert!(d.stats().resyncs > 100);
    assert_eq!(d.stats().lost, 0);
}

#[test]
fn sequence_gaps_count_as_lost_with_wraparound() {
    let mut d = Decoder::new();
    let sp = Message::Setpoint(Setpoint::default());
    let mut buf = [0u8; MAX_FRAME_LEN];
    // 250..=255, then 0 (no gap across the wrap), skip 1..=3, then 4, then a repeat of 4, then 10.
    let seqs: Vec<u8> = (250..=255).chain([0, 4, 4, 10]).collect();
    for s in seqs {
        let n = encode(&sp, s, &mut buf).expect("encodable");
        d.feed(&buf[..n], |_| {});
    }
    assert_eq!(d.stats().frames, 10);
    assert_eq!(d.stats().lost, 3 + 5);
    // A backwards jump (sender restarted) counts nothing.
    let n = encode(&sp, 0, &mut buf).expect("encodable");
    d.feed(&buf[..n], |_| {});
    assert_eq!(d.stats().lost, 8);
    assert_eq!(d.stats().counters().received, 11);
}

#[test]
fn sender_advances_only_on_success() {
    let mut s = Sender::new();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let nan = Message::Setpoint(Setpoint {
        theta_d: f32::NAN,
        ..Setpoint::default()
    });
    assert!(s.encode_next(&nan, &mut buf).is_err());
    assert!(s.encode_next(&MESSAGES[0], &mut buf[..3]).is_err());
    assert_eq!(s.next_seq(), 0);
    for i in 0..300u32 {
        let n = s.encode_next(&MESSAGES[0], &mut buf).expect("encodable");
        assert_eq!(decode_frame(&buf[..n]).expect("valid").0.seq, i as u8);
    }
}
