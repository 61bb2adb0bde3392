//! The lockstep setpoint link: real `protocol::encode` → byte channel with loss,
//! latency, wire time and bit errors → real `protocol::Decoder`.
//!
//! Loss is decided per frame with a Gilbert–Elliott chain (Bernoulli loss is the special
//! case with one state). Delivered frames may have bits flipped, which the decoder's CRC
//! has to catch. Frames are serialised on one 8N1 line: a frame starts when the previous
//! one has left the transmitter, and arrives `latency` after its last byte. Everything
//! lives in fixed-size storage so the channel never allocates once built.

use std::collections::VecDeque;
use std::time::Duration;

use protocol::{Decoder, Frame, MAX_FRAME_LEN, Message, Sender, Setpoint};
use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::metrics::LinkCounts;
use crate::profile::LinkProfile;
use crate::sensors::rng_for;

/// Frames that may be in flight at once before the oldest is dropped as overflow.
const IN_FLIGHT_CAPACITY: usize = 64;

#[derive(Debug, Clone, Copy)]
struct InFlight {
    deliver_at: Duration,
    len: usize,
    bytes: [u8; MAX_FRAME_LEN],
}

/// One direction of the link, ground → vehicle.
#[derive(Debug)]
pub struct LinkChannel {
    profile: LinkProfile,
    latency: Duration,
    sender: Sender,
    decoder: Decoder,
    queue: VecDeque<InFlight>,
    line_free_at: Duration,
    bad_state: bool,
    rng: Pcg64Mcg,
    frames_sent: u64,
    frames_dropped: u64,
    bits_flipped: u64,
}

impl LinkChannel {
    /// A channel with the given profile and seed.
    pub fn new(profile: LinkProfile, seed: u64) -> Self {
        Self {
            profile,
            latency: Duration::from_secs_f64(profile.latency_s),
            sender: Sender::new(),
            decoder: Decoder::new(),
            queue: VecDeque::with_capacity(IN_FLIGHT_CAPACITY),
            line_free_at: Duration::ZERO,
            bad_state: false,
            rng: rng_for(seed, 3),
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

    /// Encodes and transmits one setpoint at `now`. A setpoint that cannot be encoded
    /// (non-finite field) is not sent, exactly as a real ground station must not send it;
    /// the error is returned so the caller can count it.
    pub fn send(
        &mut self,
        now: Duration,
        setpoint: &Setpoint,
    ) -> Result<(), protocol::EncodeError> {
        let mut bytes = [0u8; MAX_FRAME_LEN];
        let len = self
            .sender
            .encode_next(&Message::Setpoint(*setpoint), &mut bytes)?;
        self.frames_sent += 1;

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
            return Ok(());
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
        Ok(())
    }

    /// Delivers every frame due by `now` to the decoder and returns the newest setpoint
    /// that came out of it, if any.
    pub fn poll(&mut self, now: Duration) -> Option<Setpoint> {
        let mut latest = None;
        while let Some(front) = self.queue.front() {
            if front.deliver_at > now {
                break;
            }
            let Some(f) = self.queue.pop_front() else {
                break;
            };
            self.decoder.feed(&f.bytes[..f.len], |frame: Frame| {
                if let Message::Setpoint(sp) = frame.message {
                    latest = Some(sp);
                }
            });
        }
        latest
    }

    /// The decoder's own statistics.
    pub fn decoder_stats(&self) -> &protocol::LinkStats {
        self.decoder.stats()
    }

    /// Counts for the report.
    pub fn counts(&self) -> LinkCounts {
        let s = self.decoder.stats();
        LinkCounts {
            frames_sent: self.frames_sent,
            frames_unencodable: 0,
            frames_dropped: self.frames_dropped,
            frames_received: s.frames,
            frames_lost: self.frames_sent.saturating_sub(s.frames),
            crc_errors: s.crc_errors,
            bits_flipped: self.bits_flipped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::{LossProfile, Profile};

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

    #[test]
    fn ideal_link_delivers_every_frame_at_once_through_the_real_codec() {
        let mut ch = LinkChannel::new(Profile::IDEAL.link, 1);
        for k in 0..100u64 {
            let v = k as f32 * 1e-3;
            ch.send(ms(k * 20), &sp(v))
                .expect("finite setpoint encodes");
            let got = ch.poll(ms(k * 20)).expect("delivered immediately");
            assert!((got.theta_d - v).abs() <= protocol::wire::setpoint::ANGLE_LSB);
        }
        let c = ch.counts();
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
        let mut ch = LinkChannel::new(Profile::HARSH.link, 1);
        ch.profile.loss = LossProfile::NONE;
        ch.profile.bit_error_rate = 0.0;
        ch.send(ms(0), &sp(0.1)).expect("encodes");
        // 16-byte frame at 9600 baud 8N1 = 16.7 ms on the wire, + 5 ms latency.
        assert_eq!(ch.poll(ms(21)), None);
        assert!(ch.poll(ms(22)).is_some());
    }

    #[test]
    fn bursty_loss_rate_and_bit_errors_are_seen_by_the_decoder() {
        let mut ch = LinkChannel::new(Profile::HARSH.link, 42);
        let n = 20_000u64;
        for k in 0..n {
            ch.send(ms(k * 20), &sp(0.2)).expect("encodes");
            if let Some(got) = ch.poll(ms(k * 20 + 19)) {
                // Anything that got past the CRC is the value sent.
                assert!((got.theta_d - 0.2).abs() <= protocol::wire::setpoint::ANGLE_LSB);
            }
        }
        let c = ch.counts();
        let dropped = c.frames_dropped as f64 / n as f64;
        assert!((dropped - 0.10).abs() < 0.02, "dropped {dropped}");
        assert!(c.bits_flipped > 0 && c.crc_errors > 0, "{c:?}");
        assert_eq!(c.frames_lost, n - c.frames_received);
        // With bursts, losses cluster: P(lost | previous lost) far above the mean rate.
        let mut ge = LinkChannel::new(Profile::HARSH.link, 7);
        ge.profile.bit_error_rate = 0.0;
        let (mut prev_lost, mut both, mut lost) = (false, 0u32, 0u32);
        for k in 0..n {
            let before = ge.frames_dropped;
            ge.send(ms(k * 20), &sp(0.0)).expect("encodes");
            let l = ge.frames_dropped > before;
            if l && prev_lost {
                both += 1;
            }
            lost += u32::from(l);
            prev_lost = l;
        }
        assert!(f64::from(both) / f64::from(lost) > 0.5);
    }

    #[test]
    fn deterministic_per_seed() {
        let run = |seed| {
            let mut ch = LinkChannel::new(Profile::LAB.link, seed);
            (0..5000u64)
                .map(|k| {
                    ch.send(ms(k * 20), &sp(0.0)).expect("encodes");
                    ch.poll(ms(k * 20 + 19)).is_some()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn non_finite_setpoint_is_refused_not_sent() {
        let mut ch = LinkChannel::new(Profile::IDEAL.link, 1);
        assert!(ch.send(ms(0), &sp(f32::NAN)).is_err());
        assert_eq!(ch.poll(ms(1)), None);
        assert_eq!(ch.counts().frames_sent, 0);
    }
}
