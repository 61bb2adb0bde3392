//! One direction of the serial radio between the two daemons, as a sans-IO model shared by both
//! runners: chunks of bytes and `now` in, bytes out at the times a real 8N1 link with the configured
//! baud rate, latency, loss, bit errors and outages would deliver them.
//!
//! * The lockstep hands it each frame its node encoded (one chunk = one frame) and feeds what
//!   [`LinkModel::poll`] delivers into the other node's real decoder.
//! * The real-time link thread hands it what one `read()` of a pseudo-terminal master returned (the
//!   daemons write one frame per `write()`, so a chunk is in practice one frame) and writes what it
//!   delivers into the other master.
//!
//! Loss is decided per chunk with a Gilbert–Elliott chain (Bernoulli loss is the one-state special
//! case): a radio loses packets, not isolated bytes. Bits of delivered bytes flip independently at the
//! bit error rate, which the receiver's CRC must catch. Bytes leave the transmitter one after the other
//! (each takes ⌈10/baud⌉ s, start + 8 data + stop bits, rounded up to the nanosecond) and arrive
//! `latency` after their last bit. A byte whose transmission would start inside an outage is dropped;
//! outages are given in mission time and take effect once [`LinkModel::set_mission_start`] is known.
//!
//! Storage is fixed at construction (the radio's buffer, in bytes), so the model never allocates while
//! a flight runs; a byte that finds the buffer full is dropped and counted, like an XBee overflowing.

use core::time::Duration;

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::faults::{Direction, Outage};
use crate::profile::LinkProfile;
use crate::sensors::rng_for;

/// Bits on the wire per byte for 8N1 framing (start + 8 data + stop).
pub const BITS_PER_BYTE_8N1: u64 = 10;

/// Random stream of the uplink (ground → vehicle).
pub const UPLINK_STREAM: u64 = 3;
/// Random stream of the downlink (vehicle → ground).
pub const DOWNLINK_STREAM: u64 = 4;

/// What the model did, for the reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LinkModelStats {
    /// Bytes handed in [bytes].
    pub bytes_in: u64,
    /// Bytes delivered [bytes].
    pub bytes_out: u64,
    /// Chunks handed in (one frame each in practice) [chunks].
    pub chunks_in: u64,
    /// Chunks dropped by the loss model [chunks].
    pub chunks_lost: u64,
    /// Bytes dropped because an outage was in force when they would have been sent [bytes].
    pub bytes_outage: u64,
    /// Bytes dropped because the radio buffer was full [bytes].
    pub bytes_overflow: u64,
    /// Delivered bytes with at least one bit flipped [bytes].
    pub bytes_corrupted: u64,
    /// Bits flipped in all [bits].
    pub bits_flipped: u64,
}

/// One direction of the radio.
#[derive(Debug)]
pub struct LinkModel {
    profile: LinkProfile,
    latency: Duration,
    byte_time: Duration,
    rng: Pcg64Mcg,
    /// Ring of bytes in flight and the time each reaches the far end, in delivery order.
    bytes: Vec<u8>,
    due: Vec<Duration>,
    head: usize,
    len: usize,
    /// When the transmitter has finished the byte it is sending now.
    wire_free_at: Duration,
    bad: bool,
    /// This direction's outages in mission time, and the mission start once known.
    outages: Vec<Outage>,
    mission_start: Option<Duration>,
    stats: LinkModelStats,
}

impl LinkModel {
    /// One `direction` of the link `profile`, with the outages of `outages` that concern it; `seed`
    /// and the direction's stream ([`UPLINK_STREAM`], [`DOWNLINK_STREAM`]) make the random draws
    /// reproducible and independent per direction.
    pub fn new(profile: LinkProfile, direction: Direction, outages: &[Outage], seed: u64) -> Self {
        let stream = match direction {
            Direction::Uplink => UPLINK_STREAM,
            Direction::Downlink => DOWNLINK_STREAM,
            // A model is always one direction; "both" only appears in outage plans.
            Direction::Both => UPLINK_STREAM ^ DOWNLINK_STREAM,
        };
        let byte_time = match profile.baud {
            Some(baud) if baud > 0 => {
                Duration::from_nanos((BITS_PER_BYTE_8N1 * 1_000_000_000).div_ceil(u64::from(baud)))
            }
            _ => Duration::ZERO,
        };
        let capacity = profile.buffer_bytes.max(1);
        Self {
            profile,
            latency: Duration::from_secs_f64(profile.latency_s.max(0.0)),
            byte_time,
            rng: rng_for(seed, stream),
            bytes: vec![0; capacity],
            due: vec![Duration::ZERO; capacity],
            head: 0,
            len: 0,
            wire_free_at: Duration::ZERO,
            bad: false,
            outages: outages
                .iter()
                .filter(|o| o.direction.covers(direction))
                .copied()
                .collect(),
            mission_start: None,
            stats: LinkModelStats::default(),
        }
    }

    /// The link parameters in force.
    pub fn profile(&self) -> &LinkProfile {
        &self.profile
    }

    /// Wire time of one byte (zero when pacing is off).
    pub fn byte_time(&self) -> Duration {
        self.byte_time
    }

    /// Sets the runner-clock time at which the mission started, so outages (in mission time) apply.
    /// Only the first call counts.
    pub fn set_mission_start(&mut self, at: Duration) {
        self.mission_start.get_or_insert(at);
    }

    /// Whether an outage is in force at `now`.
    pub fn outage_active(&self, now: Duration) -> bool {
        if self.outages.is_empty() {
            return false;
        }
        let Some(start) = self.mission_start else {
            return false;
        };
        let Some(t) = now.checked_sub(start) else {
            return false;
        };
        let t = t.as_secs_f64();
        self.outages.iter().any(|o| o.contains(t))
    }

    /// Bytes in flight [bytes].
    pub fn queued(&self) -> usize {
        self.len
    }

    /// What the model did so far.
    pub fn stats(&self) -> LinkModelStats {
        self.stats
    }

    /// When the next byte becomes due, if any is in flight.
    pub fn next_delivery(&self) -> Option<Duration> {
        (self.len > 0).then(|| self.due[self.head])
    }

    /// Transmits one chunk (one `write()`, in practice one frame) at `now`.
    pub fn push(&mut self, now: Duration, chunk: &[u8]) {
        if chunk.is_empty() {
            return;
        }
        self.stats.chunks_in += 1;
        self.stats.bytes_in += chunk.len() as u64;
        let lost = self.chunk_is_lost();
        let mut start = self.wire_free_at.max(now);
        for &b in chunk {
            let done = start + self.byte_time;
            if self.outage_active(start) {
                self.stats.bytes_outage += 1;
                start = done;
                continue;
            }
            // A lost chunk still occupies the line: the radio sent it, the far end never heard it.
            if lost {
                start = done;
                continue;
            }
            if self.len == self.bytes.len() {
                self.stats.bytes_overflow += 1;
                continue;
            }
            let byte = self.flip_bits(b);
            let tail = self.wrap(self.head + self.len);
            self.bytes[tail] = byte;
            self.due[tail] = done + self.latency;
            self.len += 1;
            start = done;
        }
        if lost {
            self.stats.chunks_lost += 1;
        }
        self.wire_free_at = start;
    }

    /// Hands every byte due by `now` to `deliver`, oldest first, in at most two contiguous slices.
    /// Returns how many bytes were delivered.
    pub fn poll(&mut self, now: Duration, mut deliver: impl FnMut(&[u8])) -> usize {
        // Called every tick; most ticks nothing is due.
        if self.len == 0 || self.due[self.head] > now {
            return 0;
        }
        let cap = self.bytes.len();
        let mut n = 1;
        while n < self.len && self.due[self.wrap(self.head + n)] <= now {
            n += 1;
        }
        let first = n.min(cap - self.head);
        deliver(&self.bytes[self.head..self.head + first]);
        if first < n {
            deliver(&self.bytes[..n - first]);
        }
        self.head = self.wrap(self.head + n);
        self.len -= n;
        self.stats.bytes_out += n as u64;
        n
    }

    /// `i` (< 2 × capacity) as a ring index.
    fn wrap(&self, i: usize) -> usize {
        if i >= self.bytes.len() {
            i - self.bytes.len()
        } else {
            i
        }
    }

    fn chunk_is_lost(&mut self) -> bool {
        let m = self.profile.loss;
        let flip = if self.bad {
            m.p_bad_to_good
        } else {
            m.p_good_to_bad
        };
        if flip > 0.0 && self.rng.random::<f64>() < flip {
            self.bad = !self.bad;
        }
        let p = if self.bad { m.loss_bad } else { m.loss_good };
        p > 0.0 && self.rng.random::<f64>() < p
    }

    fn flip_bits(&mut self, b: u8) -> u8 {
        let ber = self.profile.bit_error_rate;
        if ber <= 0.0 {
            return b;
        }
        let mut byte = b;
        for bit in 0..8 {
            if self.rng.random::<f64>() < ber {
                byte ^= 1 << bit;
            }
        }
        if byte != b {
            self.stats.bytes_corrupted += 1;
            self.stats.bits_flipped += u64::from((byte ^ b).count_ones());
        }
        byte
    }
}

#[cfg(test)]
mod tests;
