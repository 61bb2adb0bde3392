//! The serial radio between the two daemons, as a sans-IO model: bytes and `now` in, bytes out at the
//! times a real 8N1 link with the configured baud rate, latency, loss, bit errors and outages would deliver
//! them.
//!
//! One [`LinkEmulator`] models one direction. The real-time runner owns two (ground → vehicle and
//! vehicle → ground), feeds each with what it reads from one pseudo-terminal master and writes what
//! [`LinkEmulator::poll_deliver`] hands back into the other master.
//!
//! Loss is decided per *write chunk* (what one `read()` of the PTY master returned) with a Gilbert–Elliott
//! model, like the lockstep link channel decides it per frame: the daemons write one frame per `write()`,
//! so a chunk is in practice one frame, and dropping whole chunks models a radio that loses packets rather
//! than isolated bytes. Bit errors flip bits independently at the configured rate, which the protocol's
//! CRC must catch. An outage drops every byte whose transmission would start inside it.

use core::time::Duration;
use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::profile::LossProfile;

/// Bits on the wire per byte for 8N1 framing (start + 8 data + stop).
pub const BITS_PER_BYTE_8N1: u32 = 10;

/// What the emulated radio does to the bytes of one direction.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkConfig {
    /// Line rate [bit/s]; `0` disables pacing (bytes move as fast as they arrive).
    pub baud: u32,
    /// One-way latency added after a byte's last bit left the sender [s].
    pub latency: Duration,
    /// Chunk loss model (a chunk is one write, in practice one frame).
    pub loss: LossProfile,
    /// Probability that any one bit is flipped [0..1].
    pub bit_error_rate: f64,
    /// Bytes the radio can buffer before it drops new ones (an XBee holds about 200) [bytes].
    pub buffer_bytes: usize,
}

impl LinkConfig {
    /// A perfect wire: no pacing, no latency, no loss.
    pub fn ideal() -> Self {
        Self {
            baud: 0,
            latency: Duration::ZERO,
            loss: LossProfile::NONE,
            bit_error_rate: 0.0,
            buffer_bytes: usize::MAX,
        }
    }

    /// Wire time of one byte at this baud rate (zero when pacing is off).
    pub fn byte_time(&self) -> Duration {
        if self.baud == 0 {
            Duration::ZERO
        } else {
            Duration::from_nanos(
                (u64::from(BITS_PER_BYTE_8N1) * 1_000_000_000).div_ceil(u64::from(self.baud)),
            )
        }
    }
}

/// What the emulator did, for the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkEmulatorStats {
    /// Bytes handed to [`LinkEmulator::push`].
    pub bytes_in: u64,
    /// Bytes delivered by [`LinkEmulator::poll_deliver`].
    pub bytes_out: u64,
    /// Write chunks handed in.
    pub chunks_in: u64,
    /// Chunks dropped by the loss model.
    pub chunks_lost: u64,
    /// Bytes dropped because an outage was active when they would have been sent.
    pub bytes_outage: u64,
    /// Bytes dropped because the radio buffer was full.
    pub bytes_overflow: u64,
    /// Bytes that had a bit flipped.
    pub bytes_corrupted: u64,
    /// Bits flipped in all.
    pub bits_flipped: u64,
}

/// One direction of the emulated radio.
#[derive(Debug)]
pub struct LinkEmulator {
    cfg: LinkConfig,
    rng: Pcg64Mcg,
    /// Bytes in flight with the time they reach the far end, in delivery order.
    in_flight: VecDeque<(Duration, u8)>,
    /// When the transmitter finishes the byte it is sending now.
    wire_free_at: Duration,
    /// Outage windows `[start, end)`, kept sorted by start.
    outages: Vec<(Duration, Duration)>,
    bad: bool,
    stats: LinkEmulatorStats,
}

impl LinkEmulator {
    /// A direction with its own random stream (`seed` makes runs reproducible).
    pub fn new(cfg: LinkConfig, seed: u64) -> Self {
        Self {
            cfg,
            rng: Pcg64Mcg::seed_from_u64(seed),
            in_flight: VecDeque::new(),
            wire_free_at: Duration::ZERO,
            outages: Vec::new(),
            bad: false,
            stats: LinkEmulatorStats::default(),
        }
    }

    /// The configuration in force.
    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    /// Schedules an outage: nothing gets through during `[start, start + duration)`.
    pub fn add_outage(&mut self, start: Duration, duration: Duration) {
        self.outages.push((start, start + duration));
        self.outages.sort_by_key(|w| w.0);
    }

    /// Whether an outage is in force at `now`.
    pub fn outage_active(&self, now: Duration) -> bool {
        self.outages.iter().any(|&(s, e)| now >= s && now < e)
    }

    /// Counters so far.
    pub fn stats(&self) -> LinkEmulatorStats {
        self.stats
    }

    /// Bytes accepted but not yet delivered.
    pub fn queued(&self) -> usize {
        self.in_flight.len()
    }

    /// Hands the emulator one chunk the sender wrote at `now`.
    pub fn push(&mut self, chunk: &[u8], now: Duration) {
        if chunk.is_empty() {
            return;
        }
        self.stats.bytes_in += chunk.len() as u64;
        self.stats.chunks_in += 1;
        if self.chunk_is_lost() {
            self.stats.chunks_lost += 1;
            return;
        }
        let byte_time = self.cfg.byte_time();
        // An idle transmitter starts at `now`; a busy one queues behind what it is sending.
        let mut start = self.wire_free_at.max(now);
        for &b in chunk {
            if self.in_flight.len() >= self.cfg.buffer_bytes {
                self.stats.bytes_overflow += 1;
                continue;
            }
            if self.outage_active(start) {
                // Nothing leaves the antenna during an outage, but the sender's UART still clocks it out.
                self.stats.bytes_outage += 1;
                start += byte_time;
                continue;
            }
            let mut byte = b;
            if self.cfg.bit_error_rate > 0.0 {
                let ber = self.cfg.bit_error_rate.min(1.0);
                for bit in 0..8 {
                    if self.rng.random_bool(ber) {
                        byte ^= 1 << bit;
                    }
                }
                if byte != b {
                    self.stats.bytes_corrupted += 1;
                    self.stats.bits_flipped += u64::from((byte ^ b).count_ones());
                }
            }
            let done = start + byte_time;
            self.in_flight.push_back((done + self.cfg.latency, byte));
            start = done;
        }
        self.wire_free_at = start;
    }

    /// Appends to `out` every byte due by `now`; returns how many were appended.
    pub fn poll_deliver(&mut self, now: Duration, out: &mut Vec<u8>) -> usize {
        let mut n = 0;
        while let Some(&(at, b)) = self.in_flight.front() {
            if at > now {
                break;
            }
            self.in_flight.pop_front();
            out.push(b);
            n += 1;
        }
        self.stats.bytes_out += n as u64;
        n
    }

    /// When the next byte becomes due, if any is in flight.
    pub fn next_delivery(&self) -> Option<Duration> {
        self.in_flight.front().map(|&(at, _)| at)
    }

    fn chunk_is_lost(&mut self) -> bool {
        let m = self.cfg.loss;
        let flip = if self.bad {
            m.p_bad_to_good
        } else {
            m.p_good_to_bad
        };
        if flip > 0.0 && self.rng.random_bool(flip.clamp(0.0, 1.0)) {
            self.bad = !self.bad;
        }
        let p = if self.bad { m.loss_bad } else { m.loss_good };
        p > 0.0 && self.rng.random_bool(p.clamp(0.0, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn drain_all(e: &mut LinkEmulator) -> Vec<u8> {
        let mut out = Vec::new();
        e.poll_deliver(Duration::from_secs(1_000_000), &mut out);
        out
    }

    #[test]
    fn ideal_link_passes_bytes_unchanged_and_at_once() {
        let mut e = LinkEmulator::new(LinkConfig::ideal(), 1);
        e.push(b"hello", ms(5));
        let mut out = Vec::new();
        assert_eq!(e.poll_deliver(ms(5), &mut out), 5);
        assert_eq!(out, b"hello");
        assert_eq!(e.stats().bytes_out, 5);
    }

    #[test]
    fn baud_pacing_takes_ten_bits_per_byte() {
        // 9600 baud, 8N1: 960 bytes/s, so 96 bytes take 100 ms.
        let cfg = LinkConfig {
            baud: 9600,
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg, 1);
        e.push(&[0xAA; 96], Duration::ZERO);
        let mut out = Vec::new();
        e.poll_deliver(ms(50), &mut out);
        // 50 ms hold 48 whole bytes (1.0417 ms each); the 48th ends at 50.002 ms.
        assert_eq!(out.len(), 47);
        e.poll_deliver(ms(99), &mut out);
        assert_eq!(out.len(), 95);
        e.poll_deliver(ms(101), &mut out);
        assert_eq!(out.len(), 96);
    }

    #[test]
    fn a_busy_transmitter_queues_the_next_chunk() {
        let cfg = LinkConfig {
            baud: 9600,
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg.clone(), 1);
        e.push(&[1; 10], Duration::ZERO);
        e.push(&[2; 10], Duration::ZERO);
        // The second chunk's last byte ends after 20 byte times.
        let last = cfg.byte_time() * 20;
        let mut out = Vec::new();
        e.poll_deliver(last - Duration::from_nanos(1), &mut out);
        assert_eq!(out.len(), 19);
        e.poll_deliver(last, &mut out);
        assert_eq!(out.len(), 20);
    }

    #[test]
    fn latency_delays_delivery() {
        let cfg = LinkConfig {
            latency: ms(30),
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg, 1);
        e.push(b"ab", ms(10));
        let mut out = Vec::new();
        assert_eq!(e.poll_deliver(ms(39), &mut out), 0);
        assert_eq!(e.next_delivery(), Some(ms(40)));
        assert_eq!(e.poll_deliver(ms(40), &mut out), 2);
    }

    #[test]
    fn outage_drops_everything_inside_the_window_only() {
        let mut e = LinkEmulator::new(LinkConfig::ideal(), 1);
        e.add_outage(ms(100), ms(3000));
        e.push(b"before", ms(99));
        e.push(b"during", ms(100));
        e.push(b"during", ms(3099));
        e.push(b"after", ms(3100));
        assert!(e.outage_active(ms(1000)));
        assert!(!e.outage_active(ms(3100)));
        assert_eq!(drain_all(&mut e), b"beforeafter");
        assert_eq!(e.stats().bytes_outage, 12);
    }

    #[test]
    fn loss_rate_matches_configuration() {
        let cfg = LinkConfig {
            loss: LossProfile::bernoulli(0.1),
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg, 7);
        for i in 0..10_000u64 {
            e.push(&[1, 2, 3], ms(i));
        }
        let lost = e.stats().chunks_lost;
        assert!((800..1200).contains(&lost), "lost {lost} of 10000");
        assert_eq!(drain_all(&mut e).len() as u64, (10_000 - lost) * 3);
    }

    #[test]
    fn gilbert_elliott_loses_in_bursts() {
        // Loss only while bad, mean burst 1/0.25 = 4 chunks, 10 % mean loss (the harsh profile's model).
        let cfg = LinkConfig {
            loss: LossProfile {
                p_good_to_bad: 0.25 / 9.0,
                p_bad_to_good: 0.25,
                loss_good: 0.0,
                loss_bad: 1.0,
            },
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg, 3);
        let mut runs = Vec::new();
        let mut run = 0u32;
        for i in 0..20_000u32 {
            e.push(&i.to_le_bytes(), ms(u64::from(i)));
            let mut out = Vec::new();
            if e.poll_deliver(ms(u64::from(i)), &mut out) == 0 {
                run += 1;
            } else if run > 0 {
                runs.push(run);
                run = 0;
            }
        }
        let lost = e.stats().chunks_lost as f64 / 20_000.0;
        assert!((0.08..0.12).contains(&lost), "mean loss {lost}");
        let mean_run = runs.iter().sum::<u32>() as f64 / runs.len() as f64;
        assert!((3.3..4.7).contains(&mean_run), "mean burst {mean_run}");
    }

    #[test]
    fn bit_errors_follow_the_bit_error_rate() {
        let cfg = LinkConfig {
            bit_error_rate: 0.01,
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg, 5);
        e.push(&[0u8; 10_000], Duration::ZERO);
        let out = drain_all(&mut e);
        let flipped: u32 = out.iter().map(|b| b.count_ones()).sum();
        // 80 000 bits at 1 %: 800 expected.
        assert!((650..950).contains(&flipped), "{flipped} bits flipped");
        let corrupted = out.iter().filter(|&&b| b != 0).count() as u64;
        assert_eq!(e.stats().bytes_corrupted, corrupted);
        assert_eq!(e.stats().bits_flipped, u64::from(flipped));
    }

    #[test]
    fn a_full_radio_buffer_drops_new_bytes() {
        let cfg = LinkConfig {
            baud: 9600,
            buffer_bytes: 8,
            ..LinkConfig::ideal()
        };
        let mut e = LinkEmulator::new(cfg, 1);
        e.push(&[9; 20], Duration::ZERO);
        assert_eq!(e.queued(), 8);
        assert_eq!(e.stats().bytes_overflow, 12);
    }
}
