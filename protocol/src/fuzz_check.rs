//! The decoder's fuzzing oracle, shared by the cargo-fuzz target (`protocol/fuzz`) and the corpus
//! regression test, so a checked-in input is replayed against exactly the properties fuzzed.

use crate::Decoder;
use crate::frame::{Frame, MAX_FRAME_LEN, decode_frame, encode};

/// Runs `data` through the decoder and panics if any property fails:
/// 1. every frame yielded is a genuine frame of the input: its own encoding equals bytes of the input
///    that were read just before it came out (so garbage can yield a frame only by a CRC collision);
/// 2. feeding in chunks of any size (`data[0]` picks one) yields the same frames as byte by byte;
/// 3. every input byte is accounted for: discarded, part of a frame, or still buffered;
/// 4. the one-shot `decode_frame` agrees with re-encoding whenever it succeeds.
pub fn check_decoder(data: &[u8]) {
    let mut d = Decoder::new();
    let mut by_byte: std::vec::Vec<Frame> = std::vec::Vec::new();
    let mut frame_bytes = 0u64;
    for (i, &b) in data.iter().enumerate() {
        let mut next = d.push(b);
        while let Some(f) = next {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let len = encode(&f.message, f.seq, &mut buf).expect("a decoded frame re-encodes");
            // The decoder holds at most MAX_FRAME_LEN bytes, so the frame lies in the last
            // MAX_FRAME_LEN bytes read (it may end before this byte if poll() drained it).
            let lowest_end = (i + 1).saturating_sub(MAX_FRAME_LEN) + len;
            let found = (lowest_end..=i + 1).any(|end| data[end - len..end] == buf[..len]);
            assert!(found, "frame {f:?} yielded at byte {i} is not in the input");
            frame_bytes += len as u64;
            by_byte.push(f);
            next = d.poll();
        }
    }
    let s = *d.stats();
    assert_eq!(s.frames, by_byte.len() as u64);
    assert_eq!(
        s.bytes_discarded + frame_bytes + d.buffered() as u64,
        data.len() as u64
    );

    let chunk = 1 + usize::from(data.first().copied().unwrap_or(0)) % 64;
    let mut chunked = Decoder::new();
    let mut by_chunk = std::vec::Vec::new();
    for c in data.chunks(chunk) {
        chunked.feed(c, |f| by_chunk.push(f));
    }
    assert_eq!(by_chunk, by_byte, "chunk size {chunk} changes the frames");
    assert_eq!(chunked.stats(), d.stats());

    if let Ok((f, len)) = decode_frame(data) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(&f.message, f.seq, &mut buf).expect("a decoded frame re-encodes");
        assert_eq!((n, &buf[..n]), (len, &data[..len]));
    }
}

/// Runs `data` through a keyed [`crate::AuthDecoder`] (key [`crate::samples::AUTH_KEY`], ground →
/// vehicle, highest accepted counter `AUTH_COUNTER0 - 1`, so the sample frames are acceptable) and
/// panics if any property fails:
/// 1. every frame accepted is a genuine authenticated frame of the input: `encode_auth` at its
///    full counter reproduces bytes of the input read just before it came out;
/// 2. accepted counters strictly increase, except frames flagged as reordered, which are new
///    counters inside the window (never one accepted before);
/// 3. feeding in chunks of any size yields the same frames and statistics as byte by byte;
/// 4. every input byte is accounted for: discarded, part of an accepted frame, or still buffered;
/// 5. no version-1 frame is ever delivered (a valid one counts as a downgrade).
pub fn check_auth_decoder(data: &[u8]) {
    use crate::auth::{AuthDecoder, Direction, Key, encode_auth};
    use crate::samples::{AUTH_COUNTER0, AUTH_KEY};
    let key = Key::from_bytes(AUTH_KEY);
    let dir = Direction::GroundToVehicle;
    let mut d = AuthDecoder::new(&key, dir, Some(AUTH_COUNTER0 - 1));
    let mut by_byte: std::vec::Vec<Frame> = std::vec::Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    let mut frame_bytes = 0u64;
    let mut highest = AUTH_COUNTER0 - 1;
    for (i, &b) in data.iter().enumerate() {
        let mut next = d.push(b);
        while let Some(f) = next {
            let acc = d.last_accepted().expect("an accepted frame is recorded");
            let mut buf = [0u8; MAX_FRAME_LEN];
            let len = encode_auth(&key, dir, acc.counter, &f.message, &mut buf)
                .expect("an accepted frame re-encodes");
            let lowest_end = (i + 1).saturating_sub(MAX_FRAME_LEN) + len;
            let found = (lowest_end..=i + 1).any(|end| data[end - len..end] == buf[..len]);
            assert!(
                found,
                "frame {f:?} accepted at byte {i} is not in the input"
            );
            assert!(
                seen.insert(acc.counter),
                "counter {} accepted twice",
                acc.counter
            );
            if acc.reordered {
                assert!(acc.counter < highest);
            } else {
                assert!(acc.counter > highest);
                highest = acc.counter;
            }
            frame_bytes += len as u64;
            by_byte.push(f);
            next = d.poll();
        }
    }
    let s = *d.stats();
    assert_eq!(s.frames, by_byte.len() as u64);
    assert_eq!(
        s.bytes_discarded + frame_bytes + d.buffered() as u64,
        data.len() as u64
    );
    let chunk = 1 + usize::from(data.first().copied().unwrap_or(0)) % 64;
    let mut chunked = AuthDecoder::new(&key, dir, Some(AUTH_COUNTER0 - 1));
    let mut by_chunk = std::vec::Vec::new();
    for c in data.chunks(chunk) {
        chunked.feed(c, |f| by_chunk.push(f));
    }
    assert_eq!(by_chunk, by_byte, "chunk size {chunk} changes the frames");
    assert_eq!(chunked.stats(), d.stats());
}
