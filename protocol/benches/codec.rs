//! Encode and decode time per setpoint frame, side by side with rust-mavlink encoding and decoding a
//! MAVLink 2 `SET_ATTITUDE_TARGET` (the nearest standard message) in the same run.
//!
//! ```sh
//! cargo bench -p protocol --bench codec
//! ```
//! Also prints the bytes on the wire of each. Both decoders are persistent stream decoders fed a
//! byte stream of back-to-back frames, as a receiver would be.

use std::hint::black_box;
use std::io::Read;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use mavlink::dialects::common::{AttitudeTargetTypemask, MavMessage, SET_ATTITUDE_TARGET_DATA};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use protocol::auth::COUNTER_LIMIT;
use protocol::samples::AUTH_KEY;
use protocol::samples::SETPOINT;
use protocol::{
    AuthDecoder, AuthSender, Decoder, Direction, Key, MAX_FRAME_LEN, Message, decode_frame, encode,
};

fn mav_message() -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 123_456,
        q: [0.998, 0.05, -0.025, 0.01],
        body_roll_rate: -1.25,
        body_pitch_rate: 0.5,
        body_yaw_rate: 0.1,
        thrust: 0.62,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::empty(),
    })
}

const MAV_HEADER: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 7,
};

/// An endless byte stream repeating one frame (what a link carrying only that message looks like).
struct Repeat<'a> {
    frame: &'a [u8],
    pos: usize,
}

impl Read for Repeat<'_> {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        // Hand out the rest of the current copy of the frame (a bulk copy, so the source costs
        // mavlink next to nothing).
        let n = out.len().min(self.frame.len() - self.pos);
        out[..n].copy_from_slice(&self.frame[self.pos..self.pos + n]);
        self.pos = (self.pos + n) % self.frame.len();
        Ok(n)
    }
}

fn bench(c: &mut Criterion) {
    let sp = Message::Setpoint(SETPOINT);
    let mut ours = [0u8; MAX_FRAME_LEN];
    let ours_len = encode(&sp, 7, &mut ours).expect("encodable");
    let mut mav = [0u8; 300];
    let mav_len =
        mavlink::write_v2_msg(&mut &mut mav[..], MAV_HEADER, &mav_message()).expect("fits");
    println!(
        "bytes on the wire: protocol setpoint {ours_len}, MAVLink 2 SET_ATTITUDE_TARGET {mav_len} \
         (ratio {:.3})",
        ours_len as f64 / mav_len as f64
    );

    let mut g = c.benchmark_group("setpoint");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));

    g.bench_function("protocol_encode", |b| {
        let mut buf = [0u8; MAX_FRAME_LEN];
        b.iter(|| encode(black_box(&sp), black_box(7), &mut buf).expect("encodable"))
    });
    g.bench_function("mavlink_encode", |b| {
        let msg = mav_message();
        let mut buf = [0u8; 300];
        b.iter(|| {
            mavlink::write_v2_msg(&mut &mut buf[..], black_box(MAV_HEADER), black_box(&msg))
                .expect("fits")
        })
    });

    g.bench_function("protocol_decode_stream", |b| {
        let mut d = Decoder::new();
        let frame = &ours[..ours_len];
        b.iter(|| {
            let mut got = None;
            d.feed(black_box(frame), |f| got = Some(f));
            got.expect("one frame per iteration")
        })
    });
    g.bench_function("mavlink_decode_stream", |b| {
        let mut r = MavlinkReader::new(Repeat {
            frame: &mav[..mav_len],
            pos: 0,
        });
        b.iter(|| {
            r.read_message::<MavMessage>(MavlinkVersion::V2)
                .expect("valid frame")
        })
    });
    g.bench_function("protocol_decode_frame_oneshot", |b| {
        let frame = &ours[..ours_len];
        b.iter(|| decode_frame(black_box(frame)).expect("valid"))
    });
    g.finish();

    // Authenticated (version 2) setpoint frames: 27 bytes, HMAC-SHA256 tag. The vehicle's cost is
    // `auth_decode_stream`: CRC, counter, HMAC verify, payload parse, per frame. Every frame carries
    // a new counter (a repeated frame would be a replay): frames are encoded in chunks outside the
    // timed region.
    let key = Key::from_bytes(AUTH_KEY);
    let dir = Direction::GroundToVehicle;
    let mut g = c.benchmark_group("auth_setpoint");
    g.measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(500));
    g.bench_function("auth_encode", |b| {
        let mut tx = AuthSender::new(&key, dir, 0, COUNTER_LIMIT);
        let mut buf = [0u8; MAX_FRAME_LEN];
        b.iter(|| tx.encode_next(black_box(&sp), &mut buf).expect("encodable"))
    });
    g.bench_function("auth_decode_stream", |b| {
        b.iter_custom(|iters| {
            const CHUNK: u64 = 1 << 14;
            let mut tx = AuthSender::new(&key, dir, 0, COUNTER_LIMIT);
            let mut d = AuthDecoder::new(&key, dir, None);
            let len = protocol::MessageType::Setpoint.auth_frame_len();
            let mut frames = vec![0u8; CHUNK as usize * len];
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let n = left.min(CHUNK);
                for f in frames.chunks_mut(len).take(n as usize) {
                    tx.encode_next(&sp, f).expect("encodable");
                }
                let t = std::time::Instant::now();
                let mut got = 0u64;
                for f in frames.chunks(len).take(n as usize) {
                    d.feed(black_box(f), |f| {
                        black_box(f);
                        got += 1
                    });
                }
                total += t.elapsed();
                assert_eq!(got, n, "every frame accepted");
                left -= n;
            }
            total
        })
    });
    g.bench_function("auth_reject_replay_stream", |b| {
        let mut tx = AuthSender::new(&key, dir, 0, COUNTER_LIMIT);
        let mut frame = [0u8; MAX_FRAME_LEN];
        let len = tx.encode_next(&sp, &mut frame).expect("encodable");
        let mut d = AuthDecoder::new(&key, dir, None);
        d.feed(&frame[..len], |_| {});
        b.iter(|| {
            d.feed(black_box(&frame[..len]), |_| {
                panic!("a replay was accepted")
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
