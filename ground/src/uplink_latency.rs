//! The uplink's delay, measured from the vehicle's setpoint echo (sans-IO, time passed in).
//!
//! Every telemetry frame echoes the newest setpoint the vehicle accepted and its age on the
//! vehicle's clock (docs/protocol.md §4.6). The ground keeps the send time of its recent setpoints
//! by sequence number, so one echo received at `now` gives
//!
//! ```text
//! round trip      r = now − sent(seq)
//! link delays     d = r − age                 (uplink + downlink: queues, air time, radio latency)
//! uplink          u = t_up + (d − t_up − t_down) / 2
//! ```
//!
//! where `t_up`, `t_down` are the air times of a setpoint and a telemetry frame at the line rate
//! (known from the baud rate and the frame lengths). The rest of `d` (radio latency, queues) cannot
//! be split between the directions without a shared clock; it is split evenly, which is exact for
//! a symmetric radio and what NTP assumes. A queue that grows in one direction shows as half its
//! growth in `u`, which is enough to see it.
//!
//! The estimate is the median of the last [`MEDIAN_OF`] samples (one lost or late telemetry frame
//! does not move it). **Queue growth**: the least-squares slope of the samples of the last
//! [`GROWTH_WINDOW`] above [`GROWTH_SLOPE`] with a rise of at least [`GROWTH_MIN_RISE_S`], or the
//! estimate beyond [`LATE_BOUND_S`]: reported once ([`DelayReport`]) until the samples have been
//! flat and within the bound again for a whole window.

use core::time::Duration;

use protocol::SetpointEcho;
use serde::Serialize;

/// Samples in the median [count]: half a second of 10 Hz telemetry.
pub const MEDIAN_OF: usize = 5;
/// Window of the growth test [s].
pub const GROWTH_WINDOW: Duration = Duration::from_secs(1);
/// Slope of the uplink delay above which its queue is growing [s/s]: 0.1 s/s is traffic 10 %
/// above the line rate (half of it in `u`, see the module doc); a healthy link's slope is 0 ± a
/// few ms/s of jitter.
pub const GROWTH_SLOPE: f64 = 0.1;
/// Least rise of the delay over the window for a growth report [s] (jitter is not growth).
pub const GROWTH_MIN_RISE_S: f64 = 0.02;
/// Least samples in the window for a slope [count].
pub const GROWTH_MIN_SAMPLES: usize = 4;
/// An uplink delay beyond this is reported whatever its trend [s]: beyond it the ground's
/// compensation is capped and the vehicle flies on old setpoints.
pub const LATE_BOUND_S: f64 = 0.25;
/// Echoes of a setpoint sent longer ago than this are ignored [s]: the 8-bit sequence number
/// wraps after 256 frames (about 5 s of 50 Hz setpoints and 2 Hz heartbeats).
pub const MAX_ROUND_TRIP: Duration = Duration::from_secs(3);

/// Capacity of the growth window's sample ring [count]: 1 s of 50 Hz telemetry.
const RING: usize = 64;

/// A queue growth (or a delay beyond the bound) found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DelayReport {
    /// The uplink delay estimate when found [s].
    pub uplink_s: f64,
    /// Its slope over the last window [s/s].
    pub slope: f64,
}

/// The WARN line of a report.
pub fn describe(r: &DelayReport) -> String {
    format!(
        "uplink delay {:.0} ms and rising {:.0} ms/s: the link's queue is growing (traffic above \
         the line rate?) or the delay is beyond {:.0} ms; compensation is capped",
        r.uplink_s * 1e3,
        r.slope * 1e3,
        LATE_BOUND_S * 1e3
    )
}

/// What the summary shows.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct UplinkLatencyStats {
    /// Echoes used [count].
    pub samples: u64,
    /// Echoes ignored (unknown sequence, older than 3 s, age beyond the round trip) [count].
    pub ignored: u64,
    /// The estimate at the end [ms] (null before the first echo).
    pub uplink_ms: Option<f64>,
    /// The largest estimate seen [ms].
    pub max_uplink_ms: Option<f64>,
    /// Queue-growth (or beyond-bound) reports [count].
    pub growth_reports: u64,
    /// When the first was made, on the ground's clock [s].
    pub first_growth_at_s: Option<f64>,
}

/// The estimator.
#[derive(Debug, Clone)]
pub struct UplinkLatency {
    sent: [Option<Duration>; 256],
    /// Air time of one setpoint frame [s].
    up_air: f64,
    /// Air time of one telemetry frame [s].
    down_air: f64,
    /// (received at, uplink delay [s]), oldest first.
    ring: [(Duration, f64); RING],
    len: usize,
    head: usize,
    estimate: Option<f64>,
    in_growth: bool,
    stats: UplinkLatencyStats,
}

impl UplinkLatency {
    /// An estimator for a line at `baud` (8N1; `None`: unpaced, no air time) carrying setpoint
    /// frames of `setpoint_bytes` up and telemetry frames of `telemetry_bytes` down.
    pub fn new(baud: Option<u32>, setpoint_bytes: usize, telemetry_bytes: usize) -> Self {
        let air = |n: usize| baud.map_or(0.0, |b| n as f64 * 10.0 / f64::from(b.max(1)));
        UplinkLatency {
            sent: [None; 256],
            up_air: air(setpoint_bytes),
            down_air: air(telemetry_bytes),
            ring: [(Duration::ZERO, 0.0); RING],
            len: 0,
            head: 0,
            estimate: None,
            in_growth: false,
            stats: UplinkLatencyStats::default(),
        }
    }

    /// A setpoint frame with sequence number `seq` left at `now`.
    pub fn on_setpoint_sent(&mut self, seq: u8, now: Duration) {
        self.sent[usize::from(seq)] = Some(now);
    }

    /// A telemetry frame with `echo` arrived at `now`; `Some` when this sample starts a queue
    /// growth (or a delay beyond [`LATE_BOUND_S`]).
    pub fn on_echo(&mut self, echo: SetpointEcho, now: Duration) -> Option<DelayReport> {
        let Some(sent) = self.sent[usize::from(echo.seq)] else {
            self.stats.ignored += 1;
            return None;
        };
        let rtt = now.saturating_sub(sent);
        let age = echo.age_s();
        if rtt > MAX_ROUND_TRIP || age > rtt.as_secs_f64() {
            self.stats.ignored += 1;
            return None;
        }
        let delays = rtt.as_secs_f64() - age;
        let up = self.up_air + (delays - self.up_air - self.down_air).max(0.0) / 2.0;
        self.push(now, up);
        self.stats.samples += 1;
        let est = self.median();
        self.estimate = Some(est);
        self.stats.uplink_ms = Some(est * 1e3);
        let max = self.stats.max_uplink_ms.get_or_insert(0.0);
        *max = max.max(est * 1e3);
        let (slope, rise) = self.trend(now);
        let growing = (slope > GROWTH_SLOPE && rise >= GROWTH_MIN_RISE_S) || est > LATE_BOUND_S;
        let calm = slope < GROWTH_SLOPE / 2.0 && est <= LATE_BOUND_S;
        if growing && !self.in_growth {
            self.in_growth = true;
            self.stats.growth_reports += 1;
            self.stats
                .first_growth_at_s
                .get_or_insert(now.as_secs_f64());
            return Some(DelayReport {
                uplink_s: est,
                slope,
            });
        }
        if calm && self.window_full(now) {
            self.in_growth = false;
        }
        None
    }

    /// The uplink delay estimate [s] (`None` before the first echo).
    pub fn estimate(&self) -> Option<f64> {
        self.estimate
    }

    /// Whether a queue growth is being reported.
    pub fn growing(&self) -> bool {
        self.in_growth
    }

    /// Counters for the summary.
    pub fn stats(&self) -> UplinkLatencyStats {
        self.stats
    }

    fn push(&mut self, at: Duration, v: f64) {
        let i = (self.head + self.len) % RING;
        self.ring[i] = (at, v);
        if self.len < RING {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % RING;
        }
    }

    /// The i-th newest sample (0 = newest).
    fn newest(&self, i: usize) -> (Duration, f64) {
        self.ring[(self.head + self.len - 1 - i) % RING]
    }

    fn median(&self) -> f64 {
        let n = self.len.min(MEDIAN_OF);
        let mut v = [0.0; MEDIAN_OF];
        for (i, x) in v.iter_mut().enumerate().take(n) {
            *x = self.newest(i).1;
        }
        let v = &mut v[..n];
        v.sort_by(f64::total_cmp);
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    }

    /// Whether the ring reaches back a whole window from `now`.
    fn window_full(&self, now: Duration) -> bool {
        self.len > 0 && now.saturating_sub(self.newest(self.len - 1).0) >= GROWTH_WINDOW
    }

    /// Least-squares slope [s/s] and rise (newest − oldest) [s] of the samples of the last window.
    fn trend(&self, now: Duration) -> (f64, f64) {
        let n = (0..self.len)
            .take_while(|&i| now.saturating_sub(self.newest(i).0) <= GROWTH_WINDOW)
            .count();
        if n < GROWTH_MIN_SAMPLES {
            return (0.0, 0.0);
        }
        let t0 = self.newest(n - 1).0;
        let pts = (0..n).map(|i| {
            let (t, v) = self.newest(i);
            (t.saturating_sub(t0).as_secs_f64(), v)
        });
        let (mut st, mut sv, mut stt, mut stv) = (0.0, 0.0, 0.0, 0.0);
        for (t, v) in pts {
            st += t;
            sv += v;
            stt += t * t;
            stv += t * v;
        }
        let k = n as f64;
        let den = k * stt - st * st;
        let slope = if den > 1e-12 {
            (k * stv - st * sv) / den
        } else {
            0.0
        };
        (slope, self.newest(0).1 - self.newest(n - 1).1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// Setpoints every 20 ms from 0, telemetry every 100 ms echoing the newest setpoint that
    /// arrived `up(t)` after it left; the downlink takes `down`.
    fn fly(
        est: &mut UplinkLatency,
        until_ms: u64,
        up: impl Fn(u64) -> u64,
        down: u64,
    ) -> Vec<(u64, DelayReport)> {
        let mut reports = Vec::new();
        for t in (0..until_ms).step_by(20) {
            est.on_setpoint_sent((t / 20 % 256) as u8, ms(t));
        }
        for tx in (100..until_ms).step_by(100) {
            // The newest setpoint that had arrived at the vehicle by tx.
            let Some(sp) = (0..=tx / 20)
                .rev()
                .map(|k| k * 20)
                .find(|&s| s + up(s) <= tx)
            else {
                continue;
            };
            let echo = SetpointEcho::new((sp / 20 % 256) as u8, (tx - sp - up(sp)) as f64 * 1e-3);
            if let Some(r) = est.on_echo(echo, ms(tx + down)) {
                reports.push((tx + down, r));
            }
        }
        reports
    }

    #[test]
    fn a_steady_link_is_measured_to_its_uplink_delay_and_never_reported() {
        // 57 600 baud, 16 B setpoints (2.78 ms), 42 B telemetry (7.29 ms); 40 ms of radio latency
        // each way on top: the uplink takes 2.78 + 40 ms, the downlink 7.29 + 40 ms (rounded to
        // the millisecond grid of the test: 43 and 47 ms).
        let mut est = UplinkLatency::new(Some(57_600), 16, 42);
        let r = fly(&mut est, 5000, |_| 43, 47);
        assert!(r.is_empty(), "{r:?}");
        let u = est.estimate().expect("measured");
        // (43 + 47 − 2.78 − 7.29) / 2 + 2.78 = 42.75 ms.
        assert!((u - 0.04275).abs() < 2e-4, "{u}");
        assert_eq!(est.stats().samples, 49);
    }

    #[test]
    fn a_growing_queue_is_reported_within_a_second_with_its_figure() {
        // Unpaced, 5 ms each way; from 2 s the uplink queue grows by 0.7 s per s (4 800 baud
        // carrying 820 B/s).
        let mut est = UplinkLatency::new(None, 16, 42);
        let up = |t: u64| if t < 2000 { 5 } else { 5 + (t - 2000) * 7 / 10 };
        let r = fly(&mut est, 4000, up, 5);
        assert_eq!(r.len(), 1, "{r:?}");
        let (at, rep) = r[0];
        // Found at 2605 ms: 0.6 s after the onset, with an estimate of 82 ms (5 ms before it) and
        // a slope of 0.124 s/s over a window still half flat (the growth seen in `u` is half the
        // queue's 0.7 s/s).
        assert_eq!(at, 2605);
        assert!((rep.uplink_s - 0.082).abs() < 1e-9, "{rep:?}");
        assert!((0.12..0.13).contains(&rep.slope), "{rep:?}");
        assert!(est.growing());
        assert_eq!(est.stats().growth_reports, 1);
    }

    #[test]
    fn unknown_sequences_and_stale_echoes_are_ignored() {
        let mut est = UplinkLatency::new(None, 16, 42);
        assert_eq!(est.on_echo(SetpointEcho::new(9, 0.0), ms(100)), None);
        est.on_setpoint_sent(9, ms(100));
        // An age beyond the round trip, then an echo 4 s after the send (a wrapped sequence).
        assert_eq!(est.on_echo(SetpointEcho::new(9, 0.2), ms(150)), None);
        assert_eq!(est.on_echo(SetpointEcho::new(9, 0.0), ms(4100)), None);
        assert_eq!(est.stats().ignored, 3);
        assert_eq!(est.estimate(), None);
        assert_eq!(est.on_echo(SetpointEcho::new(9, 0.01), ms(150)), None);
        // (50 − 10) / 2 = 20 ms.
        assert!((est.estimate().expect("one") - 0.02).abs() < 1e-9);
    }
}
