//! Setpoint freshness, with time passed in.

use core::time::Duration;

/// Tracks when the last valid setpoint arrived. `now` is any monotonic clock's reading
/// (a `Duration` since an arbitrary epoch); the monitor never reads a clock itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkMonitor {
    timeout: Duration,
    last: Option<Duration>,
}

impl LinkMonitor {
    /// A monitor that calls setpoints stale once `timeout` has passed without one.
    pub fn new(timeout: Duration) -> Self {
        LinkMonitor {
            timeout,
            last: None,
        }
    }

    /// The configured timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    /// Records a valid setpoint received at `now`. A `now` earlier than the last one is ignored,
    /// so a misbehaving clock can only make the link look staler, never fresher.
    pub fn on_setpoint(&mut self, now: Duration) {
        match self.last {
            Some(last) if now < last => {}
            _ => self.last = Some(now),
        }
    }

    /// Time since the last setpoint, `None` before the first. Zero if `now` is before it.
    pub fn age(&self, now: Duration) -> Option<Duration> {
        self.last.map(|last| now.saturating_sub(last))
    }

    /// True while a setpoint arrived less than `timeout` ago; false before the first setpoint.
    pub fn is_fresh(&self, now: Duration) -> bool {
        self.age(now).is_some_and(|age| age < self.timeout)
    }

    /// Forgets the last setpoint (e.g. after a disarm), so the link counts as never seen.
    pub fn reset(&mut self) {
        self.last = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: fn(u64) -> Duration = Duration::from_millis;

    #[test]
    fn stale_before_first_setpoint() {
        let m = LinkMonitor::new(MS(100));
        assert_eq!(m.age(MS(5)), None);
        assert!(!m.is_fresh(MS(0)));
        assert!(!m.is_fresh(MS(1_000_000)));
    }

    #[test]
    fn fresh_until_exactly_timeout() {
        let mut m = LinkMonitor::new(MS(100));
        m.on_setpoint(MS(1000));
        assert!(m.is_fresh(MS(1000)));
        assert!(m.is_fresh(MS(1099)));
        assert!(!m.is_fresh(MS(1100)));
        assert_eq!(m.age(MS(1100)), Some(MS(100)));
        m.on_setpoint(MS(1150));
        assert!(m.is_fresh(MS(1200)));
    }

    #[test]
    fn clock_going_backwards_never_refreshes() {
        let mut m = LinkMonitor::new(MS(100));
        m.on_setpoint(MS(1000));
        m.on_setpoint(MS(500));
        assert_eq!(m.age(MS(1050)), Some(MS(50)));
        assert_eq!(m.age(MS(900)), Some(Duration::ZERO));
        m.reset();
        assert!(!m.is_fresh(MS(1000)));
    }
}
