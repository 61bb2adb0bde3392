use super::*;
use crate::profile::{LossProfile, Profile};
use protocol::{Decoder, MAX_FRAME_LEN, Message, Sender, Setpoint};

fn ms(v: u64) -> Duration {
    Duration::from_millis(v)
}

/// A perfect wire: no pacing, no latency, no loss, room for anything.
fn ideal() -> LinkProfile {
    LinkProfile {
        buffer_bytes: 1 << 20,
        ..Profile::IDEAL.link
    }
}

fn up(profile: LinkProfile, seed: u64) -> LinkModel {
    LinkModel::new(profile, Direction::Uplink, &[], seed)
}

fn drain_all(e: &mut LinkModel) -> Vec<u8> {
    let mut out = Vec::new();
    e.poll(Duration::from_secs(1_000_000), |b| out.extend_from_slice(b));
    out
}

fn poll_vec(e: &mut LinkModel, now: Duration, out: &mut Vec<u8>) -> usize {
    e.poll(now, |b| out.extend_from_slice(b))
}

fn sp(v: f32) -> Setpoint {
    Setpoint {
        theta_d: v,
        phi_d: -v,
        theta_rate_d: 0.5,
        phi_rate_d: -0.5,
        u_tilde: 1.0,
        tau_psi_tilde: 0.25,
    }
}

#[test]
fn ideal_link_passes_bytes_unchanged_and_at_once() {
    let mut e = up(ideal(), 1);
    e.push(ms(5), b"hello");
    let mut out = Vec::new();
    assert_eq!(poll_vec(&mut e, ms(5), &mut out), 5);
    assert_eq!(out, b"hello");
    assert_eq!(e.stats().bytes_out, 5);
}

#[test]
fn baud_pacing_takes_ten_bits_per_byte_rounded_up_to_the_nanosecond() {
    // 9600 baud, 8N1: 1 041 667 ns per byte (rounded up), so 96 bytes take 100.000 032 ms.
    let mut e = up(
        LinkProfile {
            baud: Some(9600),
            ..ideal()
        },
        1,
    );
    assert_eq!(e.byte_time(), Duration::from_nanos(1_041_667));
    e.push(Duration::ZERO, &[0xAA; 96]);
    let mut out = Vec::new();
    poll_vec(&mut e, ms(50), &mut out);
    // The 48th byte ends at 50.000 016 ms.
    assert_eq!(out.len(), 47);
    poll_vec(&mut e, ms(100), &mut out);
    assert_eq!(out.len(), 95);
    poll_vec(&mut e, Duration::from_nanos(100_000_032), &mut out);
    assert_eq!(out.len(), 96);
}

#[test]
fn a_busy_transmitter_queues_the_next_chunk() {
    let mut e = up(
        LinkProfile {
            baud: Some(9600),
            ..ideal()
        },
        1,
    );
    e.push(Duration::ZERO, &[1; 10]);
    e.push(Duration::ZERO, &[2; 10]);
    let last = e.byte_time() * 20;
    let mut out = Vec::new();
    poll_vec(&mut e, last - Duration::from_nanos(1), &mut out);
    assert_eq!(out.len(), 19);
    poll_vec(&mut e, last, &mut out);
    assert_eq!(out.len(), 20);
    assert_eq!(&out[..10], &[1; 10]);
}

#[test]
fn latency_and_wire_time_delay_a_frame_through_the_real_codec() {
    // 16-byte setpoint frame at 9600 baud = 16.67 ms on the wire, + 5 ms latency.
    let mut e = up(
        LinkProfile {
            baud: Some(9600),
            latency_s: 0.005,
            ..ideal()
        },
        1,
    );
    let mut tx = Sender::new();
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = tx
        .encode_next(&Message::Setpoint(sp(0.1)), &mut buf)
        .expect("encodes");
    e.push(ms(0), &buf[..n]);
    let mut rx = Decoder::new();
    let mut feed = |e: &mut LinkModel, t| {
        let mut got = None;
        e.poll(t, |b| {
            rx.feed(b, |f| {
                if let Message::Setpoint(s) = f.message {
                    got = Some(s);
                }
            })
        });
        got
    };
    assert_eq!(feed(&mut e, ms(21)), None);
    assert_eq!(e.next_delivery(), Some(Duration::from_nanos(21_666_672)));
    let s = feed(&mut e, ms(22)).expect("delivered");
    assert!((s.theta_d - 0.1).abs() <= protocol::wire::setpoint::ANGLE_LSB);
}

#[test]
fn outages_apply_in_mission_time_once_the_mission_starts_and_per_direction() {
    let plan = [
        Outage::both(0.1, 3.0),
        Outage::both(5.0, 1.0).only(Direction::Downlink),
    ];
    let mut e = LinkModel::new(ideal(), Direction::Uplink, &plan, 1);
    // Before the mission start is known nothing is cut.
    e.push(ms(10), b"early");
    e.set_mission_start(ms(50));
    e.set_mission_start(ms(900)); // only the first call counts
    e.push(ms(149), b"before");
    e.push(ms(150), b"during");
    e.push(ms(3149), b"during");
    e.push(ms(3150), b"after");
    // The downlink-only outage does not touch the uplink.
    e.push(ms(5500), b"!");
    assert!(e.outage_active(ms(1000)) && !e.outage_active(ms(3150)));
    assert_eq!(drain_all(&mut e), b"earlybeforeafter!");
    assert_eq!(e.stats().bytes_outage, 12);
    let mut d = LinkModel::new(ideal(), Direction::Downlink, &plan, 1);
    d.set_mission_start(Duration::ZERO);
    d.push(ms(5500), b"cut");
    assert_eq!(drain_all(&mut d), b"");
}

#[test]
fn an_outage_cuts_bytes_whose_transmission_starts_inside_it() {
    let mut e = LinkModel::new(
        LinkProfile {
            baud: Some(9600),
            ..ideal()
        },
        Direction::Uplink,
        &[Outage::both(0.010, 1.0)],
        1,
    );
    e.set_mission_start(Duration::ZERO);
    // 16 bytes from t = 0: bytes 0..=9 start before 10 ms (byte 9 starts at 9.375 ms).
    e.push(Duration::ZERO, &[7; 16]);
    assert_eq!(drain_all(&mut e).len(), 10);
    assert_eq!(e.stats().bytes_outage, 6);
}

#[test]
fn loss_rate_matches_configuration() {
    let mut e = up(
        LinkProfile {
            loss: LossProfile::bernoulli(0.1),
            ..ideal()
        },
        7,
    );
    for i in 0..10_000u64 {
        e.push(ms(i), &[1, 2, 3]);
    }
    let lost = e.stats().chunks_lost;
    assert!((900..1100).contains(&lost), "lost {lost} of 10000");
    assert_eq!(drain_all(&mut e).len() as u64, (10_000 - lost) * 3);
}

#[test]
fn gilbert_elliott_loses_in_bursts_of_the_harsh_profiles_length() {
    let mut e = up(
        LinkProfile {
            loss: Profile::HARSH.link.loss,
            ..ideal()
        },
        3,
    );
    let (mut runs, mut run) = (Vec::new(), 0u32);
    for i in 0..20_000u32 {
        e.push(ms(u64::from(i)), &i.to_le_bytes());
        if e.poll(ms(u64::from(i)), |_| {}) == 0 {
            run += 1;
        } else if run > 0 {
            runs.push(run);
            run = 0;
        }
    }
    let lost = e.stats().chunks_lost as f64 / 20_000.0;
    assert!((0.09..0.11).contains(&lost), "mean loss {lost}");
    let mean_run = f64::from(runs.iter().sum::<u32>()) / runs.len() as f64;
    assert!((3.6..4.4).contains(&mean_run), "mean burst {mean_run}");
}

#[test]
fn bit_errors_follow_the_bit_error_rate() {
    let mut e = up(
        LinkProfile {
            bit_error_rate: 0.01,
            ..ideal()
        },
        5,
    );
    e.push(Duration::ZERO, &[0u8; 10_000]);
    let out = drain_all(&mut e);
    let flipped: u32 = out.iter().map(|b| b.count_ones()).sum();
    // 80 000 bits at 1 %: 800 expected, σ ≈ 28.
    assert!((720..880).contains(&flipped), "{flipped} bits flipped");
    let corrupted = out.iter().filter(|&&b| b != 0).count() as u64;
    assert_eq!(e.stats().bytes_corrupted, corrupted);
    assert_eq!(e.stats().bits_flipped, u64::from(flipped));
}

#[test]
fn a_full_radio_buffer_drops_new_bytes_and_the_ring_wraps() {
    let mut e = up(
        LinkProfile {
            baud: Some(9600),
            buffer_bytes: 8,
            ..ideal()
        },
        1,
    );
    e.push(Duration::ZERO, &[9; 20]);
    assert_eq!(e.queued(), 8);
    assert_eq!(e.stats().bytes_overflow, 12);
    // Drain five, push five more: the ring wraps and keeps the order.
    let mut out = Vec::new();
    let five = e.byte_time() * 5;
    poll_vec(&mut e, five, &mut out);
    assert_eq!(out.len(), 5);
    e.push(ms(10), &[1, 2, 3, 4, 5]);
    let mut parts = 0;
    let mut rest = Vec::new();
    e.poll(Duration::from_secs(1), |b| {
        parts += 1;
        rest.extend_from_slice(b);
    });
    assert_eq!(rest, [9, 9, 9, 1, 2, 3, 4, 5]);
    assert_eq!(parts, 2, "a wrapped ring delivers two slices");
}

#[test]
fn deterministic_per_seed_and_independent_per_direction() {
    let run = |seed, direction| {
        let mut ch = LinkModel::new(Profile::LAB.link, direction, &[], seed);
        (0..5000u64)
            .map(|k| {
                ch.push(ms(k * 20), &[0u8; 16]);
                ch.poll(ms(k * 20 + 19), |_| {}) > 0
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(run(5, Direction::Uplink), run(5, Direction::Uplink));
    assert_ne!(run(5, Direction::Uplink), run(6, Direction::Uplink));
    assert_ne!(run(5, Direction::Uplink), run(5, Direction::Downlink));
}
