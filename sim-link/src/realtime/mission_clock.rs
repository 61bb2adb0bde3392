//! The real-time plant's copy of the ground's mission clock, from its status datagrams.
//!
//! The ground's mission time starts at the arm's ack and stands still while its take-off waits
//! for lift-off (`ground::takeoff_gate`); it never runs faster than the wall clock. The plant
//! anchors its own clock at the first status with a mission time and keeps it: a status that is
//! merely late on the socket (the machine is loaded) must not move it, or the metrics would compare
//! the vehicle with a reference shifted by a scheduling hiccup. It follows a ground clock that stood
//! still: when every status of a window of [`WINDOW`] reports a mission time at least
//! [`MIN_LAG_S`] behind the plant's, the anchor moves forward by the smallest of those lags. A
//! plant that stalled reads a burst of queued statuses whose newest is current, so its window's
//! smallest lag is about zero and nothing moves.

use std::time::Duration;

use crate::sim_vehicle::mission_time;

/// Statuses in one window (the ground sends one per law step, 100 Hz: 30 ms). Short, because
/// the plant's clock runs ahead of a ground clock standing still by up to two windows, and the
/// reference climbs on over that (on paper-15 at the take-off wait's 4 cm, 60 ms ahead is 4.5 cm,
/// still under the 5 cm at which the metrics call it airborne). Long enough that a lag must hold:
/// only the ground's clock standing still delays every status of a window (a stalled plant reads
/// the queued statuses at once, the newest current; a stalled ground stamps each when it sends).
pub const WINDOW: u32 = 3;
/// The ground's clock must lag by at least this over a whole window to be followed [s]: a
/// wait for lift-off builds it in 20 ms, a late datagram does not hold it for a window.
pub const MIN_LAG_S: f64 = 0.02;

/// The mission start on the plant's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionClock {
    start: Option<Duration>,
    window_min_lag: f64,
    window_len: u32,
}

impl Default for MissionClock {
    fn default() -> Self {
        Self {
            start: None,
            window_min_lag: f64::INFINITY,
            window_len: 0,
        }
    }
}

impl MissionClock {
    /// A status reporting mission time `mission_t` [s] (NaN before take-off) arrived at `now`.
    pub fn on_status(&mut self, mission_t: f64, now: Duration) {
        if !mission_t.is_finite() {
            return;
        }
        let Some(start) = self.start else {
            let start = now.as_secs_f64() - mission_t;
            self.start = Some(Duration::from_secs_f64(start.max(0.0)));
            return;
        };
        let lag = mission_time(now, start) - mission_t;
        self.window_min_lag = self.window_min_lag.min(lag);
        self.window_len += 1;
        if self.window_len == WINDOW {
            if self.window_min_lag >= MIN_LAG_S {
                self.start = Some(start + Duration::from_secs_f64(self.window_min_lag));
            }
            self.window_min_lag = f64::INFINITY;
            self.window_len = 0;
        }
    }

    /// The mission start on the plant's clock, once the ground has reported one.
    pub fn start(&self) -> Option<Duration> {
        self.start
    }

    /// Mission time at `now` [s], once anchored.
    pub fn at(&self, now: Duration) -> Option<f64> {
        self.start.map(|s| mission_time(now, s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    #[test]
    fn anchors_at_the_first_mission_time_and_ignores_nan() {
        let mut c = MissionClock::default();
        c.on_status(f64::NAN, ms(500));
        assert_eq!(c.start(), None);
        c.on_status(0.25, ms(1000));
        assert_eq!(c.start(), Some(ms(750)));
        assert_eq!(c.at(ms(1750)), Some(1.0));
    }

    #[test]
    fn late_datagrams_do_not_move_it() {
        let mut c = MissionClock::default();
        c.on_status(0.0, ms(1000));
        // 100 Hz statuses, every other one 50 ms late on the socket, for 2 s.
        for k in 1..200u64 {
            let late = if k % 2 == 0 { 50 } else { 0 };
            c.on_status(k as f64 * 0.01, ms(1000 + 10 * k + late));
        }
        assert_eq!(c.start(), Some(ms(1000)));
    }

    #[test]
    fn a_ground_clock_that_stands_still_is_followed() {
        let mut c = MissionClock::default();
        c.on_status(0.0, ms(1000));
        // Runs 1 s, stands still 0.5 s (the take-off wait), runs again.
        let ground_t = |k: u64| {
            let t = k as f64 * 0.01;
            if t < 1.0 {
                t
            } else if t < 1.5 {
                1.0
            } else {
                t - 0.5
            }
        };
        let mut ahead: f64 = 0.0;
        for k in 1..300u64 {
            c.on_status(ground_t(k), ms(1000 + 10 * k));
            ahead = ahead.max(c.at(ms(1000 + 10 * k)).expect("anchored") - ground_t(k));
        }
        // While it stood still the plant ran ahead by at most two windows (measured 0.05 s: the
        // lag must reach 20 ms over a whole window before the anchor moves), and once it ran
        // again the anchor had moved by exactly the 0.5 s it stood still.
        assert!(ahead <= 0.06 + 1e-9, "ran {ahead} s ahead");
        let moved = c.start().expect("anchored").as_secs_f64() - 1.0;
        assert!((moved - 0.5).abs() < 1e-6, "moved {moved} s");
        let err = c.at(ms(3990)).expect("anchored") - ground_t(299);
        assert!(err.abs() < 1e-6, "off by {err} s");
    }
}
