//! CLOCK_MONOTONIC as a `Duration` since boot, and sleeping until an absolute instant on it.
//!
//! `std::time::Instant` would do for reading, but `clock_nanosleep(TIMER_ABSTIME)` needs the raw
//! clock value, and sleeping to an absolute deadline (instead of "sleep 1 ms") is what keeps a
//! fixed-rate loop from accumulating drift: a late wake-up does not push later deadlines back.

use core::time::Duration;

use nix::sys::time::TimeSpec;
use nix::time::{ClockId, ClockNanosleepFlags, clock_gettime, clock_nanosleep};

/// Current CLOCK_MONOTONIC reading.
pub fn monotonic_now() -> Duration {
    // CLOCK_MONOTONIC always exists on Linux; failure would mean a broken libc, not bad input.
    let ts = clock_gettime(ClockId::CLOCK_MONOTONIC).expect("CLOCK_MONOTONIC is readable");
    Duration::new(ts.tv_sec() as u64, ts.tv_nsec() as u32)
}

/// Sleeps until CLOCK_MONOTONIC reaches `deadline`; returns at once if it already has.
/// Signals (EINTR) resume the same absolute sleep, so a signal never shortens a period.
pub fn sleep_until(deadline: Duration) {
    let request = TimeSpec::from_duration(deadline);
    loop {
        match clock_nanosleep(
            ClockId::CLOCK_MONOTONIC,
            ClockNanosleepFlags::TIMER_ABSTIME,
            &request,
        ) {
            Err(nix::errno::Errno::EINTR) => continue,
            // Only EINVAL/EFAULT remain, impossible for a valid TimeSpec: treat as "time reached".
            _ => return,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clock_is_monotonic_and_sleep_reaches_deadline() {
        let t0 = monotonic_now();
        let deadline = t0 + Duration::from_millis(2);
        sleep_until(deadline);
        let t1 = monotonic_now();
        assert!(
            t1 >= deadline,
            "woke at {t1:?} before deadline {deadline:?}"
        );
        // A deadline in the past returns immediately without sleeping forever.
        sleep_until(t0);
        assert!(monotonic_now() >= t1);
    }
}
