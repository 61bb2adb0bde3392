//! Faults scheduled in mission time, the same for the lockstep and the real-time runner: link
//! outages (both directions or one), IMU outages (the sensor stops delivering), a frozen IMU (it
//! keeps delivering, on time, the last sample before the fault, bit for bit: a hung driver
//! re-reading a stale register), IMU spikes (a gyro glitch of [`IMU_SPIKE_RAD_S`] on every sample
//! of the window: a bus error, an ESD hit), a frozen mocap (the pose stream repeats the last pose
//! before the fault with fresh stamps: a hung tracker or a relay re-sending its last frame), and
//! an updraft (a vertical push on the airframe).
//!
//! Written on the command line as `START:DURATION` in seconds, with a direction suffix for the link
//! (`8:3` both ways, `8:3:up` ground → vehicle only, `8:3:down` vehicle → ground only) and the
//! acceleration for the updraft (`10:60:0.5`: 0.5 m/s² upwards from 10 s to 70 s).

use std::str::FromStr;
use std::time::Duration;

use serde::Serialize;

/// Which way a link outage cuts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Both directions.
    #[default]
    Both,
    /// Ground → vehicle only (setpoints, commands).
    Uplink,
    /// Vehicle → ground only (telemetry, acks).
    Downlink,
}

impl Direction {
    /// Whether an outage in `self` cuts the one-way model `model`.
    pub fn covers(self, model: Direction) -> bool {
        self == Direction::Both || self == model
    }
}

/// A window of mission time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Window {
    /// Start [s after the mission started].
    pub start_s: f64,
    /// Length [s].
    pub duration_s: f64,
}

impl Window {
    /// Whether mission time `t` [s] is inside `[start, start + duration)`. Compared in whole
    /// nanoseconds, so a window of 0.1 s starting at 0.05 s ends at exactly 0.15 s.
    pub fn contains(&self, t: f64) -> bool {
        let ns = |s: f64| Duration::try_from_secs_f64(s).unwrap_or(Duration::MAX);
        if t.is_nan() || t < 0.0 {
            return false;
        }
        let (t, start) = (ns(t), ns(self.start_s));
        t >= start && t < start.saturating_add(ns(self.duration_s))
    }
}

impl FromStr for Window {
    type Err = String;

    /// `START:DURATION` in seconds, like `8:3`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (a, b) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?} is not START:DURATION (seconds), e.g. 8:3"))?;
        let num = |v: &str, what: &str| {
            v.trim()
                .parse::<f64>()
                .map_err(|_| format!("{what} {v:?} in {s:?} is not a number of seconds"))
        };
        let (start_s, duration_s) = (num(a, "start")?, num(b, "duration")?);
        if !(start_s.is_finite() && duration_s.is_finite() && start_s >= 0.0 && duration_s > 0.0) {
            return Err(format!("{s:?}: start must be ≥ 0 and duration > 0"));
        }
        Ok(Self {
            start_s,
            duration_s,
        })
    }
}

/// A link outage: nothing gets through in `direction` during `window`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Outage {
    /// When, in mission time.
    #[serde(flatten)]
    pub window: Window,
    /// Which way.
    pub direction: Direction,
}

impl Outage {
    /// Both directions cut during `[start_s, start_s + duration_s)` of mission time.
    pub fn both(start_s: f64, duration_s: f64) -> Self {
        Self {
            window: Window {
                start_s,
                duration_s,
            },
            direction: Direction::Both,
        }
    }

    /// The same window, one way only.
    pub fn only(self, direction: Direction) -> Self {
        Self { direction, ..self }
    }

    /// Whether mission time `t` [s] is inside the outage.
    pub fn contains(&self, t: f64) -> bool {
        self.window.contains(t)
    }
}

impl FromStr for Outage {
    type Err = String;

    /// `START:DURATION[:up|down|both]`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (window, direction) = match s.rsplit_once(':') {
            Some((w, d)) if d.trim().chars().all(|c| c.is_ascii_alphabetic()) => {
                let direction = match d.trim() {
                    "up" | "uplink" => Direction::Uplink,
                    "down" | "downlink" => Direction::Downlink,
                    "both" => Direction::Both,
                    other => {
                        return Err(format!(
                            "outage {s:?}: direction {other:?} is not up, down or both"
                        ));
                    }
                };
                (w, direction)
            }
            _ => (s, Direction::Both),
        };
        Ok(Self {
            window: window.parse().map_err(|e| format!("outage {e}"))?,
            direction,
        })
    }
}

/// A vertical push on the airframe during `window`: `up_m_s2` [m/s²] upwards (negative: down),
/// added to the scenario's δz (model (4): a positive δz pushes up).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Updraft {
    /// When, in mission time.
    #[serde(flatten)]
    pub window: Window,
    /// Upward acceleration [m/s²].
    pub up_m_s2: f64,
}

impl FromStr for Updraft {
    type Err = String;

    /// `START:DURATION:ACCEL`, seconds and m/s² upwards.
    fn from_str(s: &str) -> Result<Self, String> {
        let (w, a) = s
            .rsplit_once(':')
            .filter(|(w, _)| w.contains(':'))
            .ok_or_else(|| format!("updraft {s:?} is not START:DURATION:ACCEL, e.g. 10:60:0.5"))?;
        let up_m_s2: f64 = a
            .trim()
            .parse()
            .map_err(|_| format!("updraft {s:?}: acceleration {a:?} is not a number (m/s²)"))?;
        // Beyond ±g the airframe is thrown around, not pushed: not a fault this models.
        if !(up_m_s2.is_finite() && up_m_s2.abs() <= 9.81) {
            return Err(format!(
                "updraft {s:?}: acceleration must be within ±9.81 m/s²"
            ));
        }
        Ok(Self {
            window: w.parse().map_err(|e| format!("updraft {e}"))?,
            up_m_s2,
        })
    }
}

/// The gyro x glitch of an IMU spike [rad/s]: 1150 °/s, inside a 2000 °/s full scale, so only
/// the guard's step test can tell it from a real rate.
pub const IMU_SPIKE_RAD_S: f64 = 20.0;

/// Every scheduled fault of one flight.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FaultPlan {
    /// Link outages.
    pub link_outages: Vec<Outage>,
    /// Windows in which the IMU delivers nothing.
    pub imu_outages: Vec<Window>,
    /// Windows in which the IMU repeats the last sample before the window, bit-identical.
    pub imu_frozen: Vec<Window>,
    /// Windows in which every IMU sample carries a gyro x glitch of [`IMU_SPIKE_RAD_S`].
    pub imu_spikes: Vec<Window>,
    /// Windows in which the mocap repeats the last pose before the window, with fresh stamps.
    pub mocap_frozen: Vec<Window>,
    /// Vertical pushes.
    pub updrafts: Vec<Updraft>,
}

impl FaultPlan {
    /// Whether the IMU is out at mission time `t` [s] (`None`: the mission has not started).
    pub fn imu_out(&self, t: Option<f64>) -> bool {
        t.is_some_and(|t| self.imu_outages.iter().any(|w| w.contains(t)))
    }

    /// Whether the IMU is frozen at mission time `t` [s].
    pub fn imu_frozen(&self, t: Option<f64>) -> bool {
        t.is_some_and(|t| self.imu_frozen.iter().any(|w| w.contains(t)))
    }

    /// Whether the IMU glitches at mission time `t` [s].
    pub fn imu_spike(&self, t: Option<f64>) -> bool {
        t.is_some_and(|t| self.imu_spikes.iter().any(|w| w.contains(t)))
    }

    /// Whether the mocap is frozen at mission time `t` [s].
    pub fn mocap_frozen(&self, t: Option<f64>) -> bool {
        t.is_some_and(|t| self.mocap_frozen.iter().any(|w| w.contains(t)))
    }

    /// Sum of the updrafts in force at mission time `t` [s], upwards [m/s²].
    pub fn updraft(&self, t: f64) -> f64 {
        self.updrafts
            .iter()
            .filter(|u| u.window.contains(t))
            .map(|u| u.up_m_s2)
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outages_parse_with_and_without_a_direction() {
        assert_eq!("8:3".parse::<Outage>(), Ok(Outage::both(8.0, 3.0)));
        assert_eq!(
            "8:3:up".parse::<Outage>(),
            Ok(Outage::both(8.0, 3.0).only(Direction::Uplink))
        );
        assert_eq!(
            "0.5:0.2:down".parse::<Outage>(),
            Ok(Outage::both(0.5, 0.2).only(Direction::Downlink))
        );
        for bad in ["8", "a:3", "3:0", "-1:2", "8:3:sideways", "8:inf", "1:2:3"] {
            let e = bad.parse::<Outage>();
            assert!(e.is_err(), "{bad:?} parsed as {e:?}");
        }
    }

    #[test]
    fn windows_are_half_open_and_directions_cover_themselves_and_both() {
        let o = Outage::both(1.0, 2.0);
        assert!(!o.contains(0.999) && o.contains(1.0) && o.contains(2.999) && !o.contains(3.0));
        assert!(Direction::Both.covers(Direction::Uplink));
        assert!(Direction::Uplink.covers(Direction::Uplink));
        assert!(!Direction::Uplink.covers(Direction::Downlink));
        let plan = FaultPlan {
            imu_outages: vec!["10:0.5".parse().expect("window")],
            ..FaultPlan::default()
        };
        assert!(plan.imu_out(Some(10.2)) && !plan.imu_out(Some(10.5)) && !plan.imu_out(None));
    }

    #[test]
    fn updrafts_parse_and_add_up_inside_their_windows() {
        let u: Updraft = "10:60:0.5".parse().expect("updraft");
        assert_eq!(
            (u.window.start_s, u.window.duration_s, u.up_m_s2),
            (10.0, 60.0, 0.5)
        );
        let d: Updraft = "1:2:-0.25".parse().expect("downdraft");
        assert_eq!(d.up_m_s2, -0.25);
        for bad in [
            "10:60",
            "10:60:x",
            "10:60:20",
            "10:60:nan",
            "a:1:0.5",
            "1:0:0.5",
        ] {
            assert!(bad.parse::<Updraft>().is_err(), "{bad:?} parsed");
        }
        let plan = FaultPlan {
            updrafts: vec![u, "20:5:0.25".parse().expect("updraft")],
            imu_frozen: vec!["3:0.5".parse().expect("window")],
            ..FaultPlan::default()
        };
        assert_eq!(plan.updraft(5.0), 0.0);
        assert_eq!(plan.updraft(12.0), 0.5);
        assert_eq!(plan.updraft(22.0), 0.75);
        assert!(plan.imu_frozen(Some(3.2)) && !plan.imu_frozen(Some(3.5)));
    }
}
