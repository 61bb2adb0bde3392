use super::*;
use crate::samples::{AUTH_COUNTER0, AUTH_KEY, AUTH_SAMPLE_FRAMES, MESSAGES, SAMPLE_FRAMES};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::vec::Vec;

fn hex(s: &str) -> Vec<u8> {
    let s: std::string::String = s.chars().filter(|c| !c.is_whitespace()).collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).expect("hex"))
        .collect()
}

/// How many frames the forgery tests try: `AUTH_FORGERY_N` or the default.
fn forgery_n(default: usize) -> usize {
    std::env::var("AUTH_FORGERY_N")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

// RFC 4231, HMAC-SHA256 test cases 1, 2, 3, 4, 6 (full-length outputs) and 5 (truncated to 128 bits).
#[test]
fn hmac_sha256_rfc4231_test_vectors() {
    let cases: [(Vec<u8>, Vec<u8>, &str); 5] = [
        (
            vec![0x0b; 20],
            b"Hi There".to_vec(),
            "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7",
        ),
        (
            b"Jefe".to_vec(),
            b"what do ya want for nothing?".to_vec(),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843",
        ),
        (
            vec![0xaa; 20],
            vec![0xdd; 50],
            "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe",
        ),
        (
            (1..=25).collect(),
            vec![0xcd; 50],
            "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b",
        ),
        (
            vec![0xaa; 131],
            b"Test Using Larger Than Block-Size Key - Hash Key First".to_vec(),
            "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54",
        ),
    ];
    for (key, data, want) in cases {
        assert_eq!(hmac_sha256(&key, &[&data]).to_vec(), hex(want));
    }
    let t5 = hmac_sha256(&[0x0c; 20], &[b"Test With Truncation"]);
    assert_eq!(t5[..16].to_vec(), hex("a3b6167473100ee06e0c796c2955552b"));
}

#[test]
fn spec_examples_encode_and_verify() {
    let key = Key::from_bytes(AUTH_KEY);
    for (i, (msg, want)) in MESSAGES.iter().zip(AUTH_SAMPLE_FRAMES).enumerate() {
        let counter = AUTH_COUNTER0 + i as u64;
        let dir = direction_of(msg.message_type());
        let mut out = [0u8; MAX_FRAME_LEN];
        let n = encode_auth(&key, dir, counter, msg, &mut out).expect("encodes");
        assert_eq!(&out[..n], want, "{:?}", msg.message_type());
        assert_eq!(n, msg.message_type().auth_frame_len());
        // The tag is HMAC-SHA256 over dir || counter LE || bytes before the tag, truncated.
        let signed = n - TAG_LEN - msg.message_type().auth_fcs_len();
        let full = hmac_sha256(
            &AUTH_KEY,
            &[&[dir.code()], &counter.to_le_bytes(), &out[..signed]],
        );
        assert_eq!(&out[signed..signed + TAG_LEN], &full[..TAG_LEN]);
        // A receiver one below accepts it and decodes the same message.
        let mut rx = AuthReceiver::new(&key, dir, Some(counter - 1));
        let (f, acc) = rx.check(want).expect("accepted");
        assert_eq!(acc.counter, counter);
        let mut v1 = [0u8; MAX_FRAME_LEN];
        let m = crate::encode(&f.message, 0x10 + i as u8, &mut v1).expect("encodes");
        assert_eq!(&v1[..m], SAMPLE_FRAMES[i]);
    }
}

fn direction_of(ty: MessageType) -> Direction {
    match ty {
        MessageType::Telemetry
        | MessageType::CommandAck
        | MessageType::ParamValue
        | MessageType::LinkStatus
        | MessageType::VehicleHealth
        | MessageType::PreviewAck => Direction::VehicleToGround,
        MessageType::Heartbeat => Direction::VehicleToGround, // the sample heartbeat is the vehicle's
        _ => Direction::GroundToVehicle,
    }
}

#[test]
fn frame_sizes() {
    let sizes: Vec<usize> = MessageType::ALL
        .iter()
        .map(|t| t.auth_frame_len())
        .collect();
    assert_eq!(sizes, [27, 21, 19, 17, 53, 17, 21, 22, 49, 32, 36, 23, 20]);
    assert_eq!(MessageType::Setpoint.auth_fcs_len(), 2);
    assert_eq!(MessageType::Command.auth_fcs_len(), 4);
    assert_eq!(MessageType::Telemetry.auth_fcs_len(), 4);
}

#[test]
fn key_debug_is_redacted() {
    let key = Key::from_bytes([0x5a; 32]);
    let s = std::format!(
        "{key:?} {:?} {:?}",
        AuthSender::new(&key, Direction::GroundToVehicle, 0, 10),
        AuthReceiver::new(&key, Direction::GroundToVehicle, None)
    );
    assert!(!s.contains("5a") && !s.contains("90"), "{s}");
    assert!(s.contains("redacted"));
}

fn random_message(rng: &mut Pcg64) -> Message {
    let mut m = MESSAGES[rng.random_range(0..MESSAGES.len())];
    if let Message::Setpoint(sp) = &mut m {
        sp.theta_d = rng.random_range(-1.0..1.0);
        sp.u_tilde = rng.random_range(-5.0..5.0);
    }
    m
}

/// A recorded session: `n` frames ground → vehicle with counters from `start`.
fn session(key: &Key, start: u64, n: usize, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut tx = AuthSender::new(key, Direction::GroundToVehicle, start, COUNTER_LIMIT);
    (0..n)
        .map(|_| {
            let mut out = [0u8; MAX_FRAME_LEN];
            let k = tx
                .encode_next(&random_message(&mut rng), &mut out)
                .expect("encodes");
            out[..k].to_vec()
        })
        .collect()
}

fn feed_all(d: &mut AuthDecoder, frames: &[Vec<u8>]) -> usize {
    let mut got = 0;
    for f in frames {
        d.feed(f, |_| got += 1);
    }
    got
}

#[test]
fn in_order_session_is_accepted_with_no_loss() {
    let key = Key::from_bytes(AUTH_KEY);
    let frames = session(&key, 0, 2000, 1);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    assert_eq!(feed_all(&mut d, &frames), 2000);
    let s = d.stats();
    assert_eq!(
        (s.frames, s.lost, s.replays, s.mac_failures),
        (2000, 0, 0, 0)
    );
    assert_eq!((s.bytes_discarded, s.resyncs, s.crc_errors), (0, 0, 0));
    assert_eq!(d.receiver().highest(), Some(1999));
}

#[test]
fn replays_in_order_shuffled_and_after_restart_are_all_refused_and_counted() {
    let key = Key::from_bytes(AUTH_KEY);
    let frames = session(&key, 5, 3000, 2);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    assert_eq!(feed_all(&mut d, &frames), 3000);
    // In order.
    assert_eq!(feed_all(&mut d, &frames), 0);
    assert_eq!(d.stats().replays, 3000);
    // Shuffled.
    let mut shuffled = frames.clone();
    shuffled.shuffle(&mut Pcg64::seed_from_u64(3));
    assert_eq!(feed_all(&mut d, &shuffled), 0);
    assert_eq!(d.stats().replays, 6000);
    let s = d.stats();
    assert_eq!(
        (s.frames, s.lost, s.mac_failures, s.reorders),
        (3000, 0, 0, 0)
    );
    // Receiver restart with the persisted high-water mark: in order and shuffled.
    let mark = d.receiver().highest();
    let mut d2 = AuthDecoder::new(&key, Direction::GroundToVehicle, mark);
    assert_eq!(feed_all(&mut d2, &frames), 0);
    assert_eq!(feed_all(&mut d2, &shuffled), 0);
    let s = d2.stats();
    assert_eq!(
        (s.frames, s.replays, s.lost, s.mac_failures),
        (0, 6000, 0, 0)
    );
    // The sender's next frame (counter past the mark) is accepted by the restarted receiver.
    let mut tx = AuthSender::new(&key, Direction::GroundToVehicle, 3005, COUNTER_LIMIT);
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = tx.encode_next(&MESSAGES[0], &mut out).expect("encodes");
    let mut got = 0;
    d2.feed(&out[..n], |_| got += 1);
    assert_eq!(got, 1);
}

#[test]
fn reorder_window_accepts_late_frames_once_and_not_as_loss() {
    let key = Key::from_bytes(AUTH_KEY);
    let frames = session(&key, 0, 200, 4);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    // 0..100, then 110..200, then the late 100..110 (10 back at most 99 back: inside 64? no).
    assert_eq!(feed_all(&mut d, &frames[..100]), 100);
    assert_eq!(feed_all(&mut d, &frames[110..150]), 40);
    assert_eq!(d.stats().lost, 10);
    assert_eq!(feed_all(&mut d, &frames[100..110]), 10);
    let s = *d.stats();
    assert_eq!((s.lost, s.reorders, s.replays), (0, 10, 0));
    // Again: now replays.
    assert_eq!(feed_all(&mut d, &frames[100..110]), 0);
    assert_eq!(d.stats().replays, 10);
    // A frame REORDER_WINDOW or more behind the highest is a replay even if never seen.
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    assert_eq!(feed_all(&mut d, &frames[100..101]), 1);
    let w = REORDER_WINDOW as usize;
    assert_eq!(feed_all(&mut d, &frames[100 - w..101 - w]), 0);
    assert_eq!(feed_all(&mut d, &frames[101 - w..102 - w]), 1);
    assert_eq!((d.stats().replays, d.stats().reorders), (1, 1));
}

#[test]
fn counter_extension_crosses_the_32_bit_wrap_and_is_covered_by_the_mac() {
    let key = Key::from_bytes(AUTH_KEY);
    let start = (1u64 << 32) - 3;
    let frames = session(&key, start, 6, 5);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, Some(start - 1));
    assert_eq!(feed_all(&mut d, &frames), 6);
    assert_eq!(d.receiver().highest(), Some(start + 5));
    // The same low 32 bits, one epoch later, is a different counter: its tag does not verify.
    let mut forged = frames[0].clone();
    let mut rx = AuthReceiver::new(
        &key,
        Direction::GroundToVehicle,
        Some(start + (1 << 32) - 10),
    );
    assert_eq!(rx.check(&forged), Err(AuthError::BadMac));
    forged[1] ^= 1;
    assert!(rx.check(&forged).is_err());
    let rx = AuthReceiver::new(&key, Direction::GroundToVehicle, Some(10));
    assert_eq!(rx.extend(5), Some(5));
    assert_eq!(rx.extend(u32::MAX), None); // below 0
    let rx = AuthReceiver::new(&key, Direction::GroundToVehicle, Some((1 << 32) + 7));
    assert_eq!(rx.extend(u32::MAX), Some((1 << 32) - 1));
    assert_eq!(rx.extend(8), Some((1 << 32) + 8));
}

#[test]
fn wrong_direction_and_wrong_key_are_mac_failures() {
    let key = Key::from_bytes(AUTH_KEY);
    let mut out = [0u8; MAX_FRAME_LEN];
    let n = encode_auth(&key, Direction::VehicleToGround, 1, &MESSAGES[1], &mut out).unwrap();
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    assert_eq!(feed_all(&mut d, &[out[..n].to_vec()]), 0);
    let mut d2 = AuthDecoder::new(&Key::from_bytes([1; 32]), Direction::VehicleToGround, None);
    assert_eq!(feed_all(&mut d2, &[out[..n].to_vec()]), 0);
    assert_eq!((d.stats().mac_failures, d2.stats().mac_failures), (1, 1));
}

#[test]
fn every_unauthenticated_frame_is_a_downgrade_and_refused() {
    let key = Key::from_bytes(AUTH_KEY);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    let frames: Vec<Vec<u8>> = SAMPLE_FRAMES.iter().map(|f| f.to_vec()).collect();
    assert_eq!(feed_all(&mut d, &frames), 0);
    let s = d.stats();
    assert_eq!((s.downgrades, s.frames, s.crc_errors), (13, 0, 0));
}

#[test]
fn sender_reservation_refuses_and_does_not_advance() {
    let key = Key::from_bytes(AUTH_KEY);
    let mut tx = AuthSender::new(&key, Direction::GroundToVehicle, 10, 12);
    let mut out = [0u8; MAX_FRAME_LEN];
    assert!(tx.encode_next(&MESSAGES[0], &mut out).is_ok());
    assert!(tx.encode_next(&MESSAGES[0], &mut out).is_ok());
    assert_eq!(
        tx.encode_next(&MESSAGES[0], &mut out),
        Err(EncodeError::CounterExhausted)
    );
    assert_eq!(tx.next_counter(), 12);
    tx.extend_reservation(13);
    assert!(tx.encode_next(&MESSAGES[0], &mut out).is_ok());
    let mut tx = AuthSender::new(&key, Direction::GroundToVehicle, COUNTER_LIMIT, u64::MAX);
    assert_eq!(
        tx.encode_next(&MESSAGES[0], &mut out),
        Err(EncodeError::CounterExhausted)
    );
}

/// Random authenticated-looking frames (valid header byte and CRC, random counter, payload and
/// tag) checked by a receiver: none accepted.
fn random_forgeries(n: usize, seed: u64) -> u64 {
    let key = Key::from_bytes(AUTH_KEY);
    let mut rx = AuthReceiver::new(&key, Direction::GroundToVehicle, Some(1000));
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut accepted = 0;
    let mut buf = [0u8; MAX_FRAME_LEN];
    for _ in 0..n {
        let ty = MessageType::ALL[rng.random_range(0..MessageType::ALL.len())];
        let len = ty.auth_frame_len();
        rng.fill(&mut buf[..len]);
        buf[0] = AUTH_MAGIC << 4 | ty.code();
        // Counters near the receiver's, so the MAC (not the replay check) decides.
        let c = 1001 + rng.random_range(0..1000u32);
        buf[1..5].copy_from_slice(&c.to_le_bytes());
        write_fcs(ty, &mut buf, len - ty.auth_fcs_len());
        match rx.check(&buf[..len]) {
            Ok(_) => accepted += 1,
            Err(AuthError::BadMac) => {}
            Err(e) => panic!("a forgery near the counter must fail the MAC, not {e:?}"),
        }
    }
    accepted
}

/// Single-bit mutations of valid frames, CRC recomputed so each reaches the MAC: none accepted.
fn bit_mutations(n: usize, seed: u64) -> u64 {
    let key = Key::from_bytes(AUTH_KEY);
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut tx = AuthSender::new(&key, Direction::GroundToVehicle, 1, COUNTER_LIMIT);
    let mut rx = AuthReceiver::new(&key, Direction::GroundToVehicle, Some(0));
    let mut accepted = 0;
    let mut buf = [0u8; MAX_FRAME_LEN];
    for _ in 0..n {
        let m = random_message(&mut rng);
        let len = tx.encode_next(&m, &mut buf).expect("encodes");
        let ty = m.message_type();
        // Flip one bit of the header, counter, payload or tag (not the CRC, recomputed below).
        let bit = rng.random_range(0..(len - ty.auth_fcs_len()) * 8);
        buf[bit / 8] ^= 1 << (bit % 8);
        write_fcs(ty, &mut buf, len - ty.auth_fcs_len());
        if rx.check(&buf[..len]).is_ok() {
            accepted += 1;
        }
    }
    accepted
}

#[test]
fn forgeries_and_bit_mutations_are_never_accepted() {
    let n = forgery_n(100_000);
    assert_eq!(random_forgeries(n, 11), 0);
    assert_eq!(bit_mutations(n, 12), 0);
}

/// The full campaign (10⁶ each): `cargo test -p protocol --release -- --ignored million`.
#[test]
#[ignore]
fn million_forgeries_and_bit_mutations_are_never_accepted() {
    let n = forgery_n(1_000_000);
    assert_eq!(random_forgeries(n, 21), 0);
    assert_eq!(bit_mutations(n, 22), 0);
}

#[test]
fn random_garbage_stream_yields_nothing() {
    let key = Key::from_bytes(AUTH_KEY);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    let mut rng = Pcg64::seed_from_u64(7);
    let mut bytes = std::vec![0u8; 1 << 20];
    rng.fill(&mut bytes[..]);
    let mut got = 0;
    d.feed(&bytes, |_| got += 1);
    assert_eq!(got, 0);
    let s = d.stats();
    assert_eq!(s.frames, 0);
    assert_eq!(s.bytes_discarded + d.buffered() as u64, 1 << 20);
}

#[test]
fn frames_between_garbage_are_all_recovered() {
    let key = Key::from_bytes(AUTH_KEY);
    let frames = session(&key, 0, 500, 8);
    let mut rng = Pcg64::seed_from_u64(9);
    let mut stream = Vec::new();
    for f in &frames {
        let junk: Vec<u8> = (0..rng.random_range(0..20)).map(|_| rng.random()).collect();
        stream.extend_from_slice(&junk);
        stream.extend_from_slice(f);
    }
    stream.extend_from_slice(&[0u8; MAX_FRAME_LEN]);
    let mut d = AuthDecoder::new(&key, Direction::GroundToVehicle, None);
    let mut got = Vec::new();
    d.feed(&stream, |f| got.push(f.seq));
    assert_eq!(got.len(), 500);
    assert_eq!(d.stats().lost, 0);
}
