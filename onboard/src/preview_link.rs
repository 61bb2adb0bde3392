//! The vehicle's side of the preview's link messages (docs/protocol.md §4.11): assembling an
//! upload into a preallocated blob, and the mission-time alignment. Sans-IO, time passed in;
//! nothing allocates.

use core::time::Duration;

use common::preview_ref::{MAX_BLOB_LEN, PreviewReference};
use protocol::PreviewStatus;
use protocol::checksum::crc32c;
use protocol::wire::preview::{CHUNK_DATA_LEN, MAX_CHUNKS, MissionClock, PreviewAck, PreviewChunk};

/// A MissionClock naming a setpoint that arrived longer ago than this is not used \[s\]: its
/// sequence number (u8, shared by every frame the ground sends) may have wrapped since.
const MAX_CLOCK_LAG: Duration = Duration::from_secs(1);

/// The upload being assembled, or the one accepted.
#[derive(Debug, Clone)]
pub struct PreviewUpload {
    upload: Option<(u8, u8)>,
    blob: [u8; MAX_BLOB_LEN],
    received: u16,
    accepted: Option<(PreviewReference, u32)>,
    invalid: bool,
}

impl Default for PreviewUpload {
    fn default() -> Self {
        PreviewUpload {
            upload: None,
            blob: [0; MAX_BLOB_LEN],
            received: 0,
            accepted: None,
            invalid: false,
        }
    }
}

impl PreviewUpload {
    /// Takes a chunk; `flying` (armed or landing) refuses it and keeps what is held. Returns the
    /// ack to send.
    pub fn on_chunk(&mut self, c: &PreviewChunk, flying: bool) -> PreviewAck {
        let ack = |status, received, crc| PreviewAck {
            upload: c.upload,
            status,
            received,
            crc,
        };
        if flying {
            return ack(PreviewStatus::RefusedArmed, 0, 0);
        }
        if self.upload != Some((c.upload, c.count)) {
            *self = PreviewUpload {
                upload: Some((c.upload, c.count)),
                ..PreviewUpload::default()
            };
        }
        let i = usize::from(c.index);
        let at = i * CHUNK_DATA_LEN;
        // index < count ≤ MAX_CHUNKS (checked by the parser): within the blob.
        if let Some(dst) = self.blob.get_mut(at..at + CHUNK_DATA_LEN) {
            dst.copy_from_slice(&c.data);
            self.received |= 1 << i;
        }
        let all = if usize::from(c.count) >= MAX_CHUNKS {
            u16::MAX
        } else {
            (1u16 << c.count) - 1
        };
        if self.received == all && self.accepted.is_none() && !self.invalid {
            let blob = &self.blob[..usize::from(c.count) * CHUNK_DATA_LEN];
            match PreviewReference::parse(blob) {
                Ok(r) => self.accepted = Some((r, crc32c(blob))),
                Err(_) => self.invalid = true,
            }
        }
        match (self.accepted, self.invalid) {
            (Some((_, crc)), _) => ack(PreviewStatus::Accepted, self.received, crc),
            (None, true) => ack(PreviewStatus::Invalid, self.received, 0),
            (None, false) => ack(PreviewStatus::Receiving, self.received, 0),
        }
    }

    /// The accepted reference.
    pub fn reference(&self) -> Option<&PreviewReference> {
        self.accepted.as_ref().map(|(r, _)| r)
    }

    /// Forgets everything (after a flight: each flight uploads its own).
    pub fn clear(&mut self) {
        *self = PreviewUpload::default();
    }
}

/// Mission time at the vehicle's clock, from the ground's MissionClock frames.
#[derive(Debug, Clone)]
pub struct MissionAlignment {
    /// Arrival of each sequence number's latest setpoint.
    arrivals: [Option<Duration>; 256],
    /// `offset = arrival − t_mission` [µs, signed] and when it was learnt.
    offset: Option<(i64, Duration)>,
    /// The last clock accepted: its mission time, unwrapped, and its setpoint's arrival [µs].
    /// What the next clock's 32-bit time is unwrapped against; kept across a withheld mark and
    /// an aged alignment (the ground's clock runs on through them), dropped by [`Self::clear`].
    last: Option<(i64, i64)>,
}

impl Default for MissionAlignment {
    fn default() -> Self {
        MissionAlignment {
            arrivals: [None; 256],
            offset: None,
            last: None,
        }
    }
}

impl MissionAlignment {
    /// A setpoint with sequence number `seq` arrived at `now`.
    pub fn on_setpoint(&mut self, seq: u8, now: Duration) {
        self.arrivals[usize::from(seq)] = Some(now);
    }

    /// A MissionClock arrived at `now`: learns the offset if its setpoint arrived recently.
    /// Returns whether it did. The ground's "withheld" mark ([`MissionClock::is_withheld`]: it
    /// cannot see the vehicle) forgets the offset, so the preview is not flown until the next
    /// real MissionClock after the setpoints return.
    ///
    /// The clock's time is the mission time modulo 2³² µs (71.6 min, docs/protocol.md §4.11).
    /// It is unwrapped to the value nearest ([`protocol::wrap::extend_nearest`]) to the middle
    /// of what the last accepted clock allows: the ground's mission time never runs backwards
    /// nor faster than this clock, so it now lies between the last clock's time (the ground's
    /// clock stood still: the take-off waiting for lift-off) and that plus the time between
    /// the two setpoints' arrivals (it ran: a gap, a withheld stretch). Centred there, a gap or
    /// a stand-still of up to 71.6 min unwraps right; at 1 Hz the two bounds are 1 s apart.
    /// With no clock accepted yet this flight (the history is dropped with the reference at the
    /// disarm, [`Self::clear`]), the time is taken as below 71.6 min: the reference is uploaded
    /// before the arm (refused while flying) and the ground names its setpoints from the mission
    /// clock's start, so a flight's first clock comes seconds into the mission.
    pub fn on_clock(&mut self, m: &MissionClock, now: Duration) -> bool {
        if m.is_withheld() {
            self.offset = None;
            return false;
        }
        let Some(arrival) = self.arrivals[usize::from(m.seq)] else {
            return false;
        };
        if now.saturating_sub(arrival) > MAX_CLOCK_LAG || arrival > now {
            return false;
        }
        let arrival_us = i64::try_from(arrival.as_micros()).unwrap_or(i64::MAX);
        let t_us = match self.last {
            Some((last_t, last_arrival)) => {
                let elapsed = arrival_us.saturating_sub(last_arrival).max(0);
                protocol::wrap::extend_nearest(last_t.saturating_add(elapsed / 2), m.t_us)
            }
            None => i64::from(m.t_us),
        };
        self.last = Some((t_us, arrival_us));
        self.offset = Some((arrival_us.saturating_sub(t_us), now));
        true
    }

    /// Mission time \[s\] at vehicle time `at`, if an offset was learnt no more than `max_age`
    /// before `fresh_at` (the last setpoint's arrival: a gap does not age the alignment).
    pub fn mission_time(&self, at: Duration, fresh_at: Duration, max_age: Duration) -> Option<f64> {
        let (offset, learnt) = self.offset?;
        if fresh_at.saturating_sub(learnt) > max_age {
            return None;
        }
        let at_us = i64::try_from(at.as_micros()).unwrap_or(i64::MAX);
        Some((at_us - offset) as f64 / 1e6)
    }

    /// Forgets the offset and the clocks' history (after a flight: the next one's mission clock
    /// starts again).
    pub fn clear(&mut self) {
        self.offset = None;
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::preview_ref::{AxisTree, Node};

    fn blob() -> ([u8; MAX_BLOB_LEN], usize) {
        let z = AxisTree::new(&[
            Node::Product(2),
            Node::Const(-0.5),
            Node::Gate {
                t1: 5.0,
                t2: 95.0,
                p1: 0.95,
                p2: 0.95,
            },
        ])
        .expect("tree");
        let r = PreviewReference {
            axes: [AxisTree::default(), AxisTree::default(), z],
        };
        let mut b = [0u8; MAX_BLOB_LEN];
        let n = r.encode(CHUNK_DATA_LEN, &mut b).expect("fits");
        (b, n)
    }

    fn chunk(b: &[u8], upload: u8, index: u8, count: u8) -> PreviewChunk {
        let mut data = [0u8; CHUNK_DATA_LEN];
        let at = usize::from(index) * CHUNK_DATA_LEN;
        data.copy_from_slice(&b[at..at + CHUNK_DATA_LEN]);
        PreviewChunk {
            upload,
            index,
            count,
            data,
        }
    }

    #[test]
    fn chunks_in_any_order_assemble_and_the_ack_carries_the_blobs_crc() {
        let (b, n) = blob();
        let count = (n / CHUNK_DATA_LEN) as u8;
        assert_eq!(count, 4);
        let mut u = PreviewUpload::default();
        for (k, i) in [2u8, 0, 2, 3].into_iter().enumerate() {
            let a = u.on_chunk(&chunk(&b, 9, i, count), false);
            assert_eq!(a.status, PreviewStatus::Receiving, "after {k}");
        }
        assert_eq!(u.on_chunk(&chunk(&b, 9, 3, count), false).received, 0b1101);
        let a = u.on_chunk(&chunk(&b, 9, 1, count), false);
        assert_eq!(
            (a.status, a.received, a.crc),
            (PreviewStatus::Accepted, 0b1111, crc32c(&b[..n]))
        );
        assert_eq!(u.reference().expect("accepted").sample(50.0)[2][0], -0.5);
        // Armed: refused, the accepted reference is kept.
        let a = u.on_chunk(&chunk(&b, 10, 0, count), true);
        assert_eq!(a.status, PreviewStatus::RefusedArmed);
        assert!(u.reference().is_some());
        // A new upload id starts over.
        let a = u.on_chunk(&chunk(&b, 10, 0, count), false);
        assert_eq!((a.status, a.received), (PreviewStatus::Receiving, 1));
        assert!(u.reference().is_none());
    }

    #[test]
    fn a_damaged_description_is_invalid() {
        let (mut b, n) = blob();
        b[1] = 0x70;
        let mut u = PreviewUpload::default();
        let count = (n / CHUNK_DATA_LEN) as u8;
        let mut last = None;
        for i in 0..count {
            last = Some(u.on_chunk(&chunk(&b, 1, i, count), false));
        }
        assert_eq!(last.map(|a| a.status), Some(PreviewStatus::Invalid));
        assert!(u.reference().is_none());
    }

    #[test]
    fn the_offset_is_the_arrival_of_the_named_setpoint_less_its_mission_time() {
        let ms = Duration::from_millis;
        let mut a = MissionAlignment::default();
        a.on_setpoint(7, ms(10_000));
        // The ground says setpoint 7 was for mission time 4.25 s.
        assert!(a.on_clock(
            &MissionClock {
                seq: 7,
                t_us: 4_250_000
            },
            ms(10_030)
        ));
        let t = a.mission_time(ms(10_500), ms(10_500), ms(3000));
        assert_eq!(t, Some(4.75));
        // A gap after the last setpoint does not age it; an old alignment at the last one does.
        assert_eq!(a.mission_time(ms(12_000), ms(10_500), ms(3000)), Some(6.25));
        assert_eq!(a.mission_time(ms(14_000), ms(13_500), ms(3000)), None);
        // A clock naming a setpoint that arrived too long ago (the seq may have wrapped), or
        // one never seen, teaches nothing.
        assert!(!a.on_clock(&MissionClock { seq: 7, t_us: 0 }, ms(11_500)));
        assert!(!a.on_clock(&MissionClock { seq: 8, t_us: 0 }, ms(10_040)));
        assert_eq!(a.mission_time(ms(10_500), ms(10_500), ms(3000)), Some(4.75));
        // The newest is kept: the ground's clock stood still for 0.2 s meanwhile.
        a.on_setpoint(9, ms(10_600));
        assert!(a.on_clock(
            &MissionClock {
                seq: 9,
                t_us: 4_650_000
            },
            ms(10_610)
        ));
        assert_eq!(a.mission_time(ms(10_600), ms(10_600), ms(3000)), Some(4.65));
    }

    #[test]
    fn the_ground_s_withheld_mark_forgets_the_alignment_until_the_next_clock() {
        let ms = Duration::from_millis;
        let mut a = MissionAlignment::default();
        a.on_setpoint(7, ms(10_000));
        assert!(a.on_clock(
            &MissionClock {
                seq: 7,
                t_us: 1_000_000
            },
            ms(10_010)
        ));
        assert!(a.mission_time(ms(10_100), ms(10_000), ms(3000)).is_some());
        // Even one naming a setpoint it has seen: the mark's time is never a real one.
        a.on_setpoint(0, ms(10_020));
        assert!(!a.on_clock(&MissionClock::withheld(), ms(10_200)));
        assert_eq!(a.mission_time(ms(10_300), ms(10_020), ms(3000)), None);
        // The setpoints return and the ground names one: aligned again.
        a.on_setpoint(8, ms(11_000));
        assert!(a.on_clock(
            &MissionClock {
                seq: 8,
                t_us: 2_000_000
            },
            ms(11_005)
        ));
        assert_eq!(a.mission_time(ms(11_500), ms(11_000), ms(3000)), Some(2.5));
    }

    /// A ground flying a long mission, as the vehicle sees it: setpoint `seq` for mission time
    /// `t_us` arrives `DELAY_US` later on the vehicle's clock, and the MissionClock naming it
    /// 10 ms after that carries `t_us` modulo 2³² (docs/protocol.md §4.11).
    const DELAY_US: u64 = 5_000_037;
    fn feed(a: &mut MissionAlignment, seq: u8, t_us: u64) -> bool {
        let us = Duration::from_micros;
        a.on_setpoint(seq, us(t_us + DELAY_US));
        let wire = (t_us % (1 << 32)) as u32;
        assert_ne!(
            wire,
            MissionClock::WITHHELD_US,
            "the test's times avoid the mark"
        );
        a.on_clock(
            &MissionClock { seq, t_us: wire },
            us(t_us + DELAY_US + 10_000),
        )
    }

    /// The preview's mission time at the true mission time `t_us` [µs] (its setpoints arriving).
    fn error_us(a: &MissionAlignment, t_us: u64) -> f64 {
        let at = Duration::from_micros(t_us + DELAY_US);
        let t = a
            .mission_time(at, at, Duration::from_secs(3))
            .expect("aligned");
        (t * 1e6 - t_us as f64).abs()
    }

    const MIN_US: u64 = 60_000_000;
    /// Below any whole-µs error: what is left is the f64 seconds' rounding (≤ 10⁻⁶ µs measured).
    const TOL_US: f64 = 0.01;

    #[test]
    fn the_mission_time_stays_continuous_across_two_wraps_of_the_32_bit_clock() {
        let mut a = MissionAlignment::default();
        // Aligned first at 71 min (the first clock: taken as below 71.6 min), then a clock a
        // second, each 1 s + 3 µs on so that the times near each wrap vary, up to 150 min: the
        // wire's time wraps at 71.58 min and 143.17 min.
        let mut t_us = 71 * MIN_US;
        let mut seq = 0u8;
        let mut worst = 0.0f64;
        while t_us < 150 * MIN_US {
            assert!(feed(&mut a, seq, t_us), "clock at {t_us} µs refused");
            for k in 0..4 {
                // Between the clocks too, up to the next one.
                worst = worst.max(error_us(&a, t_us + k * 250_000));
            }
            seq = seq.wrapping_add(1);
            t_us += 1_000_003;
        }
        // Measured: 9.5·10⁻⁷ µs (the f64 seconds' rounding); a wrong unwrap is 71.6 min off.
        assert!(worst < TOL_US, "worst {worst} µs");
        // The next flight (cleared at the disarm) starts its mission clock at 0 again: with no
        // history its first clock is taken as below 71.6 min, not unwrapped near 150 min.
        a.clear();
        assert!(feed(&mut a, seq, 2_000_000));
        assert!(error_us(&a, 2_000_000) < TOL_US);
    }

    #[test]
    fn a_gap_or_a_standing_ground_clock_of_up_to_71_6_minutes_unwraps_to_the_right_time() {
        // The ground's mission time never runs backwards nor faster than the vehicle's clock,
        // so after a gap it lies between the last clock's time (it stood still) and that plus
        // the time elapsed (it ran): the unwrap is centred between the two.
        let mut ran = MissionAlignment::default();
        assert!(feed(&mut ran, 1, 60 * MIN_US));
        // 40 min without clocks, the ground's clock running: 100 min, not 100 − 71.6.
        assert!(feed(&mut ran, 2, 100 * MIN_US));
        assert!(error_us(&ran, 100 * MIN_US) < TOL_US);
        // The ground's clock stood still for 40 min (vehicle time ran on): 1.5 s, not 73.1 min.
        let mut stood = MissionAlignment::default();
        assert!(feed(&mut stood, 1, 1_000_000));
        let us = Duration::from_micros;
        let later = 40 * MIN_US;
        stood.on_setpoint(2, us(1_500_000 + DELAY_US + later));
        assert!(stood.on_clock(
            &MissionClock {
                seq: 2,
                t_us: 1_500_000
            },
            us(1_500_000 + DELAY_US + later + 10_000)
        ));
        let at = us(1_600_000 + DELAY_US + later);
        let t = stood.mission_time(at, at, Duration::from_secs(3));
        assert_eq!(t, Some(1.6));
    }

    #[test]
    fn the_withheld_mark_after_a_wrap_forgets_the_alignment_and_the_next_clock_unwraps_right() {
        let mut a = MissionAlignment::default();
        let mut seq = 0u8;
        for s in 71 * 60..72 * 60 {
            assert!(feed(&mut a, seq, s * 1_000_000));
            seq = seq.wrapping_add(1);
        }
        // Past the wrap (72 min): the ground goes blind and sends the mark.
        let us = Duration::from_micros;
        let blind = 72 * MIN_US + DELAY_US;
        assert!(!a.on_clock(&MissionClock::withheld(), us(blind)));
        assert_eq!(
            a.mission_time(us(blind), us(blind), Duration::from_secs(3)),
            None
        );
        // The pose returns 30 s later: the first setpoint back is named, and the alignment is
        // that of 72.5 min, not of 0.9 min.
        assert!(feed(&mut a, seq, 72 * MIN_US + 30_000_000));
        assert!(error_us(&a, 72 * MIN_US + 30_000_000) < TOL_US);
        assert!(error_us(&a, 72 * MIN_US + 31_000_000) < TOL_US);
    }
}
