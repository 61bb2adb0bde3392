//! Bit-error experiment: setpoint frames through a binary symmetric channel into a [`Decoder`].
//!
//! Shared by the `ber` example (the million-frame run in `docs/protocol.md`) and a smaller test.
//! Deterministic for a given seed; the generator is SplitMix64, written out so the library needs no
//! random-number dependency.

use crate::frame::{Frame, MAX_FRAME_LEN, Message, decode_frame};
use crate::sender::Sender;
use crate::wire::setpoint::{FIELD_LIMIT, Setpoint};
use crate::{Decoder, LinkStats};

/// SplitMix64 (Steele, Lea, Flood 2014): tiny, fast, good enough to draw error positions.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        SplitMix64(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// What came out of the channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BerReport {
    /// Setpoint frames sent.
    pub sent: u64,
    /// Frames with at least one flipped bit.
    pub corrupted_on_air: u64,
    /// Bits flipped in total.
    pub bits_flipped: u64,
    /// Sent frames decoded with exactly the content that was sent.
    pub arrived: u64,
    /// Sent frames that never came out of the decoder (rejected by CRC or lost in a resync).
    pub rejected: u64,
    /// Frames the decoder accepted whose content matches no frame that was sent (goal: zero).
    pub wrong_accepted: u64,
    /// The receiving decoder's statistics.
    pub stats: LinkStats,
}

/// Sends `frames` setpoint frames with random contents across every field's whole range through a
/// channel that flips each bit independently with probability `ber`, and checks what is decoded.
pub fn run(frames: u64, ber: f64, seed: u64) -> BerReport {
    let mut rng = SplitMix64::new(seed);
    let mut sender = Sender::new();
    let mut decoder = Decoder::new();
    let mut report = BerReport {
        sent: frames,
        ..BerReport::default()
    };
    // Distance to the next flipped bit, drawn geometrically so the cost is per error, not per bit.
    let log_keep = (1.0 - ber).ln();
    let draw_gap = |rng: &mut SplitMix64| -> u64 {
        if ber <= 0.0 {
            return u64::MAX;
        }
        let u = 1.0 - rng.next_f64(); // (0, 1]
        (u.ln() / log_keep) as u64
    };
    let mut gap = draw_gap(&mut rng);
    // The last few frames sent, by sequence number: a decoded frame may come out a little late
    // (after a resync), never more than MAX_FRAME_LEN bytes, i.e. a few frames.
    let mut recent: std::collections::VecDeque<Frame> = std::collections::VecDeque::new();
    let mut delivered = std::collections::VecDeque::<bool>::new();
    for _ in 0..frames {
        let v: [f32; 6] = core::array::from_fn(|i| {
            let lim = FIELD_LIMIT[i] as f64;
            ((rng.next_f64() * 2.0 - 1.0) * lim) as f32
        });
        let msg = Message::Setpoint(Setpoint::from_array(v));
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = sender
            .encode_next(&msg, &mut buf)
            .expect("finite setpoint fits");
        let (sent_frame, _) = decode_frame(&buf[..n]).expect("own frame decodes");
        recent.push_back(sent_frame);
        delivered.push_back(false);
        if recent.len() > 8 {
            recent.pop_front();
            delivered.pop_front();
        }
        let mut hit = false;
        for bit in 0..n * 8 {
            if gap == 0 {
                buf[bit / 8] ^= 1 << (bit % 8);
                report.bits_flipped += 1;
                hit = true;
                gap = draw_gap(&mut rng);
            } else {
                gap -= 1;
            }
        }
        report.corrupted_on_air += u64::from(hit);
        decoder.feed(&buf[..n], |f| {
            match recent.iter().rposition(|s| s.seq == f.seq) {
                Some(i) if recent[i] == f && !delivered[i] => {
                    delivered[i] = true;
                    report.arrived += 1;
                }
                _ => report.wrong_accepted += 1,
            }
        });
    }
    report.rejected = report.sent - report.arrived;
    report.stats = *decoder.stats();
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_free_channel_delivers_everything() {
        let r = run(2_000, 0.0, 1);
        assert_eq!(
            (r.arrived, r.rejected, r.wrong_accepted, r.corrupted_on_air),
            (2_000, 0, 0, 0)
        );
        assert_eq!(r.stats.bytes_discarded, 0);
    }

    /// 20k frames at BER 1e-3: about 12 % of frames are hit (1 - 0.999^128), none is accepted wrong.
    #[test]
    fn twenty_thousand_frames_at_ber_1e_3_no_wrong_accepts() {
        let r = run(20_000, 1e-3, 0x5EED);
        assert_eq!(r.wrong_accepted, 0, "{r:?}");
        let hit = r.corrupted_on_air as f64 / r.sent as f64;
        assert!((0.10..0.14).contains(&hit), "{r:?}");
        // Every frame that was not hit arrives; a hit frame is rejected unless the flips cancel.
        assert!(r.arrived >= r.sent - r.corrupted_on_air, "{r:?}");
        assert!(r.stats.crc_errors >= r.corrupted_on_air / 2, "{r:?}");
    }
}
