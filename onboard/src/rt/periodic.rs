//! The fixed-rate loop: absolute deadlines `t0 + k·period`, lateness and compute time recorded
//! per tick, missed deadlines skipped (and counted) rather than run back to back.
//!
//! Why skip: after a stall of several periods, running the missed ticks in a burst would feed the
//! controller a string of `dt ≈ 0` steps with the same IMU sample; one tick at the next future
//! deadline with the true elapsed `dt` is what the control law expects.

use core::sync::atomic::{AtomicBool, Ordering};
use core::time::Duration;

use super::clock::{monotonic_now, sleep_until};
use super::histogram::Histogram;

/// Timing of a run of the loop. Lateness: 1 µs bins up to 20 ms; compute: 100 ns bins up to 5 ms.
#[derive(Debug, Clone)]
pub struct LoopStats {
    /// Wake-up time minus deadline.
    pub lateness: Histogram,
    /// Time spent in the loop body per tick.
    pub compute: Histogram,
    /// Ticks whose body ran.
    pub ticks: u64,
    /// Deadlines skipped because the loop was already past them.
    pub missed: u64,
    /// Stalls: gaps of [`STALL_PERIODS`] periods or more between two ticks run (the process was
    /// stopped, the VM paused, the thread starved).
    pub stalls: u64,
    /// Longest gap between two ticks run, from one's deadline to the next one's \[s\].
    pub longest_stall: Duration,
    /// The latest stall's gap (zero before any).
    pub last_stall: Duration,
}

/// Gap between two ticks run, in periods, from which a skip is a stall and not jitter: 10 ms at
/// 1 kHz, five times the worst wake-up lateness measured on a loaded machine.
pub const STALL_PERIODS: u64 = 10;

impl Default for LoopStats {
    fn default() -> Self {
        Self {
            lateness: Histogram::new(20_000),
            compute: Histogram::with_resolution(50_000, 100),
            ticks: 0,
            missed: 0,
            stalls: 0,
            longest_stall: Duration::ZERO,
            last_stall: Duration::ZERO,
        }
    }
}

impl LoopStats {
    /// Counts `skipped` deadlines between two ticks of a `period` loop, and a stall if the gap
    /// between them is [`STALL_PERIODS`] periods or more.
    pub fn record_skip(&mut self, skipped: u64, period: Duration) {
        self.missed += skipped;
        let gap = skipped.saturating_add(1);
        if gap >= STALL_PERIODS {
            let len = period.saturating_mul(u32::try_from(gap).unwrap_or(u32::MAX));
            self.stalls += 1;
            self.last_stall = len;
            self.longest_stall = self.longest_stall.max(len);
        }
    }
}

/// What the body of one tick is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Deadline index since the loop started (skipped deadlines are counted too, so
    /// `index % (rate / hz) == 0` stays aligned with wall time).
    pub index: u64,
    /// The deadline this tick was scheduled for.
    pub deadline: Duration,
    /// When the thread actually woke (≥ `deadline`).
    pub now: Duration,
}

/// Runs `body` every `period` until `stop` is set or `body` returns `false`; `body` also sees
/// the statistics so far (for periodic reports). Blocks the calling
/// thread (which should be the dedicated loop thread). Allocation-free after `stats` exists.
pub fn run_periodic(
    period: Duration,
    stop: &AtomicBool,
    stats: &mut LoopStats,
    body: impl FnMut(Tick, &LoopStats) -> bool,
) {
    run_periodic_spin(period, Duration::ZERO, stop, stats, body)
}

/// [`run_periodic`] that sleeps only until `spin` before each deadline and busy-waits the rest.
/// On virtual machines and deep C-states the wake-up from a timer sleep costs tens of µs and
/// leaves caches cold; spinning the last few µs trades `spin / period` of a core for lower and
/// steadier lateness. `spin = 0` is pure `clock_nanosleep`.
pub fn run_periodic_spin(
    period: Duration,
    spin: Duration,
    stop: &AtomicBool,
    stats: &mut LoopStats,
    mut body: impl FnMut(Tick, &LoopStats) -> bool,
) {
    let period_ns = period.as_nanos().max(1);
    let start = monotonic_now() + period;
    let mut index: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let deadline = deadline_at(start, period, index);
        if spin.is_zero() {
            sleep_until(deadline);
        } else {
            sleep_until(deadline.saturating_sub(spin));
            while monotonic_now() < deadline {
                core::hint::spin_loop();
            }
        }
        let now = monotonic_now();
        let keep_going = body(
            Tick {
                index,
                deadline,
                now,
            },
            stats,
        );
        let done = monotonic_now();
        stats.compute.record(done.saturating_sub(now));
        // Recorded after the compute window so the histogram update is not counted as compute.
        stats.lateness.record(now.saturating_sub(deadline));
        stats.ticks += 1;
        if !keep_going {
            break;
        }
        // Next deadline strictly after `done`; everything in between is a miss.
        let behind = done.saturating_sub(start).as_nanos() / period_ns;
        let next = u64::try_from(behind)
            .unwrap_or(u64::MAX)
            .saturating_add(1)
            .max(index + 1);
        stats.record_skip(next - index - 1, period);
        index = next;
    }
}

/// `start + period·index`, exact for every `index` (saturating at `Duration::MAX`, some 10¹¹ years
/// away). Not `period * index as u32`: that wraps after 2³² ticks (49.7 days at 1 kHz), after which
/// every deadline is in the past and the loop runs flat out.
pub fn deadline_at(start: Duration, period: Duration, index: u64) -> Duration {
    const NS: u128 = 1_000_000_000;
    let ns = period.as_nanos().saturating_mul(u128::from(index));
    let secs = u64::try_from(ns / NS).unwrap_or(u64::MAX);
    // < 10⁹: always fits.
    let sub = (ns % NS) as u32;
    start.saturating_add(Duration::new(secs, sub))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_stay_exact_past_two_to_the_32_ticks() {
        let start = Duration::new(12_345, 678);
        let ms = Duration::from_millis(1);
        let i = (1u64 << 32) + 5;
        // 2³² + 5 ms after start: 49.7 days, not the 5 ms a u32 index wraps to.
        assert_eq!(
            deadline_at(start, ms, i),
            start + Duration::from_millis(4_294_967_301)
        );
        assert_eq!(
            deadline_at(start, ms, i + 1) - deadline_at(start, ms, i),
            ms
        );
        // A sub-millisecond period (1 kHz loops use 1 ms; 3 kHz gives 333 333 ns) at u64::MAX / 2.
        let p = Duration::from_nanos(333_333);
        let big = u64::MAX / 2;
        let want_ns = 333_333u128 * u128::from(big);
        let got = deadline_at(Duration::ZERO, p, big);
        assert_eq!(got.as_nanos(), want_ns);
        assert!(deadline_at(Duration::ZERO, p, big + 1) > got);
        // Beyond Duration::MAX it saturates instead of panicking.
        assert_eq!(
            deadline_at(start, Duration::from_secs(u64::MAX), u64::MAX),
            Duration::MAX
        );
        assert_eq!(deadline_at(start, ms, 0), start);
    }

    #[test]
    fn runs_at_rate_and_counts_skipped_deadlines() {
        let stop = AtomicBool::new(false);
        let mut stats = LoopStats::default();
        let mut indices = Vec::with_capacity(64);
        // The stall goes on the first tick at or after index 5, not on index 5 itself: on a loaded
        // machine the scheduler may skip deadline 5, and a stall that never happens would leave
        // 6, 7, 8 in place. Every bound below is one the scheduler can only help.
        let mut stalled_at = None;
        let t0 = monotonic_now();
        run_periodic(Duration::from_millis(1), &stop, &mut stats, |tick, _| {
            assert!(tick.now >= tick.deadline);
            indices.push(tick.index);
            if stalled_at.is_none() && tick.index >= 5 {
                // A stall of 3.5 periods: the next three deadlines are gone.
                stalled_at = Some(tick.index);
                std::thread::sleep(Duration::from_micros(3_500));
            }
            tick.index < 20
        });
        let elapsed = monotonic_now() - t0;
        let s = stalled_at.expect("stalled once");
        assert!(stats.missed >= 3, "missed {}", stats.missed);
        for gone in s + 1..=s + 3 {
            assert!(!indices.contains(&gone), "{gone} ran: {indices:?}");
        }
        assert!(*indices.last().expect("ran") >= 20);
        assert!(elapsed >= Duration::from_millis(20));
        assert_eq!(stats.ticks as usize, indices.len());
        assert_eq!(stats.lateness.count(), stats.ticks);
    }

    #[test]
    fn a_gap_of_ten_periods_or_more_is_a_stall() {
        let mut stats = LoopStats::default();
        let ms = Duration::from_millis(1);
        stats.record_skip(0, ms);
        stats.record_skip(8, ms); // a 9 ms gap: jitter
        assert_eq!((stats.missed, stats.stalls), (8, 0));
        stats.record_skip(199, ms); // SIGSTOP for 200 ms
        stats.record_skip(9, ms); // 10 ms
        assert_eq!((stats.missed, stats.stalls), (216, 2));
        assert_eq!(stats.longest_stall, Duration::from_millis(200));
        assert_eq!(stats.last_stall, Duration::from_millis(10));
        let s = stats.summary();
        assert_eq!((s.stalls, s.longest_stall), (2, Duration::from_millis(200)));
        assert!(s.to_string().contains("stalls 2 (longest 200 ms)"), "{s}");
    }

    #[test]
    fn stop_flag_ends_loop() {
        let stop = AtomicBool::new(true);
        let mut stats = LoopStats::default();
        run_periodic(Duration::from_millis(1), &stop, &mut stats, |_, _| true);
        assert_eq!(stats.ticks, 0);
    }
}

/// The figures of a [`LoopStats`] (a `Copy` snapshot, cheap to send to a logging thread).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoopSummary {
    /// Ticks run.
    pub ticks: u64,
    /// Deadlines skipped.
    pub missed: u64,
    /// Stalls (gaps of [`STALL_PERIODS`] periods or more).
    pub stalls: u64,
    /// The longest gap between two ticks run.
    pub longest_stall: Duration,
    /// Lateness median, 99th percentile, max.
    pub lateness: [Duration; 3],
    /// Compute time median, 99th percentile, max.
    pub compute: [Duration; 3],
    /// Mean compute time.
    pub compute_mean: Duration,
}

impl LoopStats {
    /// Percentiles from the histograms (a scan of the bins: tens of µs, not for every tick).
    pub fn summary(&self) -> LoopSummary {
        let q = |h: &Histogram| [h.quantile(0.5), h.quantile(0.99), h.max()];
        LoopSummary {
            ticks: self.ticks,
            missed: self.missed,
            stalls: self.stalls,
            longest_stall: self.longest_stall,
            lateness: q(&self.lateness),
            compute: q(&self.compute),
            compute_mean: self.compute.mean(),
        }
    }
}

impl core::fmt::Display for LoopSummary {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let us = |d: Duration| d.as_secs_f64() * 1e6;
        write!(
            f,
            "ticks {} missed {} stalls {} (longest {:.0} ms) | lateness p50 {:.0} µs p99 {:.0} µs max {:.0} µs | compute p50 {:.1} µs p99 {:.1} µs max {:.1} µs mean {:.2} µs",
            self.ticks,
            self.missed,
            self.stalls,
            self.longest_stall.as_secs_f64() * 1e3,
            us(self.lateness[0]),
            us(self.lateness[1]),
            us(self.lateness[2]),
            us(self.compute[0]),
            us(self.compute[1]),
            us(self.compute[2]),
            us(self.compute_mean),
        )
    }
}
