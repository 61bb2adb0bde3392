//! One direction of the lockstep serial link: frames of bytes (already encoded by the sending
//! node's real `protocol` encoder) → a channel with loss, latency, wire time and bit errors →
//! bytes handed to the receiving node, whose real `protocol::Decoder` has to cope with them.
//!
//! Loss is decided per frame with a Gilbert–Elliott chain (Bernoulli loss is the special
//! case with one state). Delivered frames may have bits flipped, which the receiver's CRC
//! has to catch. Frames are serialised on one 8N1 line: a frame starts when the previous
//! one has left the transmitter, and arrives `latency` after its last byte. Everything
//! lives in fixed-size storage so the channel never allocates once built.

use std::collections::VecDeque;
use std::time::Duration;

use protocol::MAX_FRAME_LEN;
use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::metrics::LinkCounts;
use crate::profile::LinkProfile;
use crate::sensors::rng_for;

/// Frames that may be in flight at once before the oldest is dropped as overflow.
const IN_FLIGHT_CAPACITY: usize = 64;

/// Random stream of the uplink (ground → vehicle) channel.
pub const UPLINK_STREAM: u64 = 3;
/// Random stream of the downlink (vehicle → ground) channel.
pub const DOWNLINK_STREAM: u64 = 4;

#[derive(Debug, Clone, Copy)]
struct InFlight {
    deliver_at: Duration,
    len: usize,
    bytes: [u8; MAX_FRAME_LEN],
}

/// One direction of the link.
#[derive(Debug)]
pub struct LinkChannel {
    profile: LinkProfile,
    latency: Duration,
    queue: VecDeque<InFlight>,
    line_free_at: Duration,
    bad_state: bool,
    rng: Pcg64Mcg,
    frames_sent: u64,
    frames_dropped: u64,
    bits_flipped: u64,
}

impl LinkChannel {
    /// A channel with the given profile, seed and random stream ([`UPLINK_STREAM`],
    /// [`DOWNLINK_STREAM`]), so the two directions lose frames independently.
    pub fn new(profile: LinkProfile, seed: u64, stream: u64) -> Self {
        Self {
            profile,
            latency: Duration::from_secs_f64(profile.latency_s),
            queue: VecDeque::with_capacity(IN_FLIGHT_CAPACITY),
            line_free_at: Duration::ZERO,
            bad_state: false,
            rng: rng_for(seed, stream),
            frames_sent: 0,
            frames_dropped: 0,
            bits_flipped: 0,
        }
    }

    fn wire_time(&self, len: usize) -> Duration {
        match self.profile.baud {
            Some(baud) if baud > 0 => {
                Duration::from_nanos(len as u64 * 10 * 1_000_000_000 / u64::from(baud))
            }
            _ => Duration::ZERO,
        }
    }

    /// Transmits one encoded frame at `now`. A frame longer than [`MAX_FRAME_LEN`] cannot
    /// come from the encoder; it is counted as sent and dropped.
    pub fn send(&mut self, now: Duration, frame: &[u8]) {
        self.frames_sent += 1;
        let len = frame.len();
        if len > MAX_FRAME_LEN {
            self.frames_dropped += 1;
            return;
        }
        let mut bytes = [0u8; MAX_FRAME_LEN];
        bytes[..len].copy_from_slice(frame);

        let loss = &self.profile.loss;
        let switch = if self.bad_state {
            loss.p_bad_to_good
        } else {
            loss.p_good_to_bad
        };
        if switch > 0.0 && self.rng.random::<f64>() < switch {
            self.bad_state = !self.bad_state;
        }
        let p_loss = if self.bad_state {
            loss.loss_bad
        } else {
            loss.loss_good
        };
        // The frame occupies the line even if the radio loses it.
        let start = self.line_free_at.max(now);
        let end = start + self.wire_time(len);
        self.line_free_at = end;
        if p_loss > 0.0 && self.rng.random::<f64>() < p_loss {
            self.frames_dropped += 1;
            return;
        }
        if self.profile.bit_error_rate > 0.0 {
            for byte in &mut bytes[..len] {
                for bit in 0..8 {
                    if self.rng.random::<f64>() < self.profile.bit_error_rate {
                        *byte ^= 1 << bit;
                        self.bits_flipped += 1;
                    }
                }
            }
        }
        if self.queue.len() == IN_FLIGHT_CAPACITY {
            self.queue.pop_front();
            self.frames_dropped += 1;
        }
        self.queue.push_back(InFlight {
            deliver_at: end + self.latency,
            len,
            bytes,
        });
    }

    /// Hands the bytes of every frame due by `now` to `deliver`, oldest first.
    pub fn poll(&mut self, now: Duration, mut deliver: impl FnMut(&[u8])) {
        while self.queue.front().is_some_and(|f| f.deliver_at <= now) {
            let Some(f) = self.queue.pop_front() else {
                break;
            };
            deliver(&f.bytes[..f.len]);
        }
    }

    /// Counts for the report; `rx` is the receiving node's decoder statistics.
    pub fn counts(&self, rx: &protocol::LinkStats) -> LinkCounts {
        LinkCounts {
            frames_sent: self.frames_sent,
            frames_unencodable: 0,
            frames_dropped: self.frames_dropped,
            frames_received: rx.frames,
            frames_lost: self.frames_sent.saturating_sub(rx.frames),
            crc_errors: rx.crc_errors,
            bits_flipped: self.bits_flipped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::{LossProfile, Profile};
    use protocol::{Decoder, Message, Sender, Setpoint};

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

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    /// The two ends of one direction: the real encoder and the real decoder around a channel.
    struct Ends {
        ch: LinkChannel,
        tx: Sender,
        rx: Decoder,
    }

    impl Ends {
        fn new(profile: LinkProfile, seed: u64) -> Self {
            Self {
                ch: LinkChannel::new(profile, seed, UPLINK_STREAM),
                tx: Sender::new(),
                rx: Decoder::new(),
            }
        }

        fn send(&mut self, now: Duration, v: f32) {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let n = self
                .tx
                .encode_next(&Message::Setpoint(sp(v)), &mut buf)
                .expect("finite setpoint encodes");
            self.ch.send(now, &buf[..n]);
        }

        fn poll(&mut self, now: Duration) -> Option<Setpoint> {
            let mut latest = None;
            let rx = &mut self.rx;
            self.ch.poll(now, |bytes| {
                rx.feed(bytes, |f| {
                    if let Message::Setpoint(s) = f.message {
                        latest = Some(s);
                    }
                })
            });
            latest
        }

        fn counts(&self) -> LinkCounts {
            self.ch.counts(self.rx.stats())
        }
    }

    #[test]
    fn ideal_link_delivers_every_frame_at_once_through_the_real_codec() {
        let mut e = Ends::new(Profile::IDEAL.link, 1);
        for k in 0..100u64 {
            let v = k as f32 * 1e-3;
            e.send(ms(k * 20), v);
            let got = e.poll(ms(k * 20)).expect("delivered immediately");
            assert!((got.theta_d - v).abs() <= protocol::wire::setpoint::ANGLE_LSB);
        }
        let c = e.counts();
        assert_eq!(
            (
                c.frames_sent,
                c.frames_received,
                c.frames_lost,
                c.crc_errors
            ),
            (100, 100, 0, 0)
        );
    }

    #[test]
    fn latency_and_wire_time_delay_delivery() {
        let mut e = Ends::new(Profile::HARSH.link, 1);
        e.ch.profile.loss = LossProfile::NONE;
        e.ch.profile.bit_error_rate = 0.0;
        e.send(ms(0), 0.1);
        // 16-byte frame at 9600 baud 8N1 = 16.7 ms on the wire, + 5 ms latency.
        assert_eq!(e.poll(ms(21)), None);
        assert!(e.poll(ms(22)).is_some());
    }

    #[test]
    fn bursty_loss_rate_and_bit_errors_are_seen_by_the_decoder() {
        let mut e = Ends::new(Profile::HARSH.link, 42);
        let n = 20_000u64;
        for k in 0..n {
            e.send(ms(k * 20), 0.2);
            if let Some(got) = e.poll(ms(k * 20 + 19)) {
                // Anything that got past the CRC is the value sent.
                assert!((got.theta_d - 0.2).abs() <= protocol::wire::setpoint::ANGLE_LSB);
            }
        }
        let c = e.counts();
        let dropped = c.frames_dropped as f64 / n as f64;
        assert!((dropped - 0.10).abs() < 0.02, "dropped {dropped}");
        assert!(c.bits_flipped > 0 && c.crc_errors > 0, "{c:?}");
        assert_eq!(c.frames_lost, n - c.frames_received);
        // With bursts, losses cluster: P(lost | previous lost) far above the mean rate.
        let mut ge = Ends::new(Profile::HARSH.link, 7);
        ge.ch.profile.bit_error_rate = 0.0;
        let (mut prev_lost, mut both, mut lost) = (false, 0u32, 0u32);
        for k in 0..n {
            let before = ge.ch.frames_dropped;
            ge.send(ms(k * 20), 0.0);
            let l = ge.ch.frames_dropped > before;
            if l && prev_lost {
                both += 1;
            }
            lost += u32::from(l);
            prev_lost = l;
        }
        assert!(f64::from(both) / f64::from(lost) > 0.5);
    }

    #[test]
    fn deterministic_per_seed_and_independent_per_direction() {
        let run = |seed, stream| {
            let mut ch = LinkChannel::new(Profile::LAB.link, seed, stream);
            (0..5000u64)
                .map(|k| {
                    ch.send(ms(k * 20), &[0u8; 16]);
                    let mut got = false;
                    ch.poll(ms(k * 20 + 19), |_| got = true);
                    got
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5, UPLINK_STREAM), run(5, UPLINK_STREAM));
        assert_ne!(run(5, UPLINK_STREAM), run(6, UPLINK_STREAM));
        assert_ne!(run(5, UPLINK_STREAM), run(5, DOWNLINK_STREAM));
    }

    #[test]
    fn oversized_frame_is_dropped_not_delivered() {
        let mut ch = LinkChannel::new(Profile::IDEAL.link, 1, UPLINK_STREAM);
        ch.send(ms(0), &[0u8; MAX_FRAME_LEN + 1]);
        let mut got = false;
        ch.poll(ms(1), |_| got = true);
        assert!(!got);
        assert_eq!(ch.frames_dropped, 1);
    }
}
