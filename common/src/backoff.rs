//! When to try reopening a lost serial port: exponential backoff, sans-IO (the caller passes `now`,
//! any monotonic time since an epoch of its choosing), so the policy is tested on virtual time.
//!
//! Both daemons use it the same way: [`Backoff::failed`] after a loss or a failed reopen (schedules the
//! next attempt `delay` later and doubles `delay` up to the cap), [`Backoff::due`] before trying, and
//! [`Backoff::succeeded`] after a reopen (back to the shortest delay).

use core::time::Duration;
use std::path::PathBuf;

/// Reopen delays: `min`, doubling, capped at `max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Backoff {
    min: Duration,
    max: Duration,
    next: Duration,
    retry_at: Duration,
}

impl Backoff {
    /// Starts at `min`, doubles up to `max` (`max` below `min` is raised to `min`). Due at once.
    pub fn new(min: Duration, max: Duration) -> Self {
        Self {
            min,
            max: max.max(min),
            next: min,
            retry_at: Duration::ZERO,
        }
    }

    /// An attempt failed (or the port was lost) at `now`: the next one is due after the current delay,
    /// which then doubles (up to the cap). Returns the delay scheduled.
    pub fn failed(&mut self, now: Duration) -> Duration {
        let d = self.next;
        self.retry_at = now.saturating_add(d);
        self.next = self.next.saturating_mul(2).min(self.max);
        d
    }

    /// Whether an attempt may be made at `now`.
    pub fn due(&self, now: Duration) -> bool {
        now >= self.retry_at
    }

    /// When the next attempt is due.
    pub fn retry_at(&self) -> Duration {
        self.retry_at
    }

    /// An attempt succeeded: the next failure waits the shortest delay again.
    pub fn succeeded(&mut self) {
        self.next = self.min;
    }
}

impl Default for Backoff {
    /// 100 ms, doubling, capped at 2 s.
    fn default() -> Self {
        Self::new(Duration::from_millis(100), Duration::from_secs(2))
    }
}

/// A serial device could not be opened, worded for the operator.
#[derive(Debug, thiserror::Error)]
#[error("cannot open {} at {baud} baud: {source}", path.display())]
pub struct OpenError {
    /// The device path.
    pub path: PathBuf,
    /// The requested baud rate [bit/s].
    pub baud: u32,
    /// What the OS said (a `serialport::Error` converts into this).
    #[source]
    pub source: std::io::Error,
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn delays_double_from_min_to_the_cap_and_reset_on_success() {
        let mut b = Backoff::default();
        let mut now = Duration::from_secs(10);
        let mut got = Vec::new();
        for _ in 0..8 {
            let d = b.failed(now);
            got.push(d.as_millis());
            now += d;
        }
        assert_eq!(got, [100, 200, 400, 800, 1600, 2000, 2000, 2000]);
        b.succeeded();
        assert_eq!(b.failed(now), 100 * MS);
    }

    #[test]
    fn an_attempt_is_due_exactly_at_the_scheduled_time() {
        let mut b = Backoff::new(100 * MS, 400 * MS);
        let t0 = Duration::from_secs(5);
        assert!(b.due(Duration::ZERO), "a fresh backoff is due at once");
        b.failed(t0);
        assert!(!b.due(t0));
        assert!(!b.due(t0 + 99 * MS));
        assert!(b.due(t0 + 100 * MS));
        assert_eq!(b.retry_at(), t0 + 100 * MS);
        // A failed retry at 100 ms waits 200 ms more.
        b.failed(t0 + 100 * MS);
        assert!(!b.due(t0 + 299 * MS));
        assert!(b.due(t0 + 300 * MS));
    }

    #[test]
    fn saturates_instead_of_overflowing() {
        let mut b = Backoff::new(Duration::MAX / 2, Duration::MAX);
        b.failed(Duration::MAX - MS);
        assert_eq!(b.retry_at(), Duration::MAX);
        assert_eq!(
            b.failed(Duration::ZERO),
            Duration::MAX - Duration::from_nanos(1)
        );
        assert!(!b.due(Duration::from_secs(1 << 40)));
    }

    #[test]
    fn open_error_names_the_device_and_baud() {
        let e = OpenError {
            path: "/dev/ttyNOPE".into(),
            baud: 57_600,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory"),
        };
        assert_eq!(
            e.to_string(),
            "cannot open /dev/ttyNOPE at 57600 baud: No such file or directory"
        );
    }
}
