//! Timeouts and limits of the arming/failsafe supervisor, with the defaults and why.
//! docs/failsafe.md is the user-facing version of this file.

use core::time::Duration;

use serde::{Deserialize, Serialize};

/// Default [`FailsafeConfig::stale_after_s`]: five missed 50 Hz frames. Also the default
/// extrapolation horizon of the setpoint hold, which the node derives from `stale_after_s`.
pub const DEFAULT_STALE_AFTER: Duration = Duration::from_millis(100);

/// Upper bound of `stale_after_s` \[s\]. The node extrapolates the held setpoint for as long as
/// it counts as fresh (the hold's horizon is `stale_after_s`), and a held rate must not carry the
/// attitude setpoint for longer than Crazyflie waits before levelling (500 ms).
pub const MAX_STALE_AFTER_S: f64 = 0.5;

/// Supervisor settings. All fields have defaults, so a config file may set any subset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FailsafeConfig {
    /// Setpoints older than this are stale: Nominal → Hold \[s\]. Default 0.1 s = five missed
    /// 50 Hz frames, so ordinary 1–10 % loss never leaves Nominal. It is also the setpoint
    /// hold's extrapolation horizon (one value, so the hold extrapolates exactly while the link
    /// is Nominal and the Hold stage holds the angles reached, rates zero). At most
    /// [`MAX_STALE_AFTER_S`].
    pub stale_after_s: f64,
    /// Setpoints older than this: Hold → LevelDescend \[s\]. Default 0.5 s, Crazyflie's "level
    /// after 500 ms": long enough to ride out a radio glitch on the extrapolated setpoint,
    /// short enough that the held attitude cannot carry the vehicle far (PX4 gives up offboard
    /// control after 1 s).
    pub level_after_s: f64,
    /// Longest descent (LevelDescend or Landing) before the motors are cut whatever the
    /// touchdown detector says \[s\]. Default 20 s: at `descent_speed` 0.12 m/s that covers 2.4 m,
    /// above the lab's flight envelope. Crazyflie cuts after 2 s, but it falls from its
    /// setpoint timeout on purpose; we descend instead, which takes longer.
    pub descent_timeout_s: f64,
    /// Target descent speed in LevelDescend and Landing [m/s]. Default 0.12 m/s: slow enough to
    /// touch down without bouncing, and over a 3 s outage (2.5 s of descent) the vehicle loses
    /// only ~0.25 m, so it can still recover from 0.5 m.
    pub descent_speed: f64,
    /// Gain of the onboard vertical-speed loop ũ = ũ_trim + k·(v_d − v̂) [1/s]. Default 2 1/s:
    /// reaches the descent speed in ~0.5 s without reacting to accelerometer noise.
    pub descent_gain: f64,
    /// Limit of |ũ − ũ_trim| during the descent [m/s²]. Default 1.96 m/s², the paper's vertical
    /// acceleration bound A21.
    pub descent_accel_limit: f64,
    /// Touchdown: |v̂| below this [m/s] ... Default 0.04 m/s (a third of the descent speed).
    pub touchdown_speed: f64,
    /// ... and |a_z| below this [m/s²] ... Default 1.5 m/s² (the impact itself is far above).
    pub touchdown_accel: f64,
    /// ... continuously for this long \[s\]. Default 0.5 s.
    pub touchdown_time_s: f64,
    /// Touchdown is not checked in the first part of a descent \[s\]: the speed estimate is still
    /// ramping from hover to the descent speed. Default 1 s.
    pub touchdown_arm_delay_s: f64,
    /// Arming is refused above this tilt max(|φ|, |θ|) \[rad\]. Default 0.35 rad (20°).
    pub arm_max_tilt: f64,
    /// IMU samples older than this are stale \[s\]: arming refused, and an armed vehicle cuts its
    /// motors (it cannot stabilise without attitude). Default 0.05 s = 50 loop ticks.
    pub imu_timeout_s: f64,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        Self {
            stale_after_s: DEFAULT_STALE_AFTER.as_secs_f64(),
            level_after_s: 0.5,
            descent_timeout_s: 20.0,
            descent_speed: 0.12,
            descent_gain: 2.0,
            descent_accel_limit: 1.96,
            touchdown_speed: 0.04,
            touchdown_accel: 1.5,
            touchdown_time_s: 0.5,
            touchdown_arm_delay_s: 1.0,
            arm_max_tilt: 0.35,
            imu_timeout_s: 0.05,
        }
    }
}

impl FailsafeConfig {
    /// Checks ranges and ordering; the message names the offending key.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("stale_after_s", self.stale_after_s),
            ("level_after_s", self.level_after_s),
            ("descent_timeout_s", self.descent_timeout_s),
            ("descent_speed", self.descent_speed),
            ("descent_gain", self.descent_gain),
            ("descent_accel_limit", self.descent_accel_limit),
            ("touchdown_speed", self.touchdown_speed),
            ("touchdown_accel", self.touchdown_accel),
            ("touchdown_time_s", self.touchdown_time_s),
            ("arm_max_tilt", self.arm_max_tilt),
            ("imu_timeout_s", self.imu_timeout_s),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "failsafe.{name} must be a positive number, got {v}"
                ));
            }
        }
        if !(self.touchdown_arm_delay_s.is_finite() && self.touchdown_arm_delay_s >= 0.0) {
            return Err("failsafe.touchdown_arm_delay_s must be >= 0".into());
        }
        if self.stale_after_s > MAX_STALE_AFTER_S {
            return Err(format!(
                "failsafe.stale_after_s = {} s: at most {MAX_STALE_AFTER_S} s (it is also how \
                 long the setpoint hold extrapolates a frame)",
                self.stale_after_s
            ));
        }
        if self.level_after_s < self.stale_after_s {
            return Err(format!(
                "failsafe.level_after_s ({}) must be >= stale_after_s ({})",
                self.level_after_s, self.stale_after_s
            ));
        }
        if self.descent_speed > 1.0 {
            return Err(
                "failsafe.descent_speed above 1 m/s (the paper's A11 bound) is unsafe".into(),
            );
        }
        Ok(())
    }

    pub(crate) fn dur(s: f64) -> Duration {
        Duration::from_secs_f64(if s.is_finite() { s.max(0.0) } else { 0.0 })
    }

    /// How long the setpoint hold extrapolates a frame: `stale_after_s`, the one source of
    /// that number (see the field's doc).
    pub fn hold_horizon(&self) -> Duration {
        Self::dur(self.stale_after_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_named() {
        assert_eq!(FailsafeConfig::default().validate(), Ok(()));
        let bad = FailsafeConfig {
            level_after_s: 0.05,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("level_after_s"));
        let bad = FailsafeConfig {
            descent_speed: f64::NAN,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("descent_speed"));
    }

    #[test]
    fn hold_horizon_is_stale_after_and_bounded() {
        let d = FailsafeConfig::default();
        assert_eq!(d.hold_horizon(), DEFAULT_STALE_AFTER);
        assert_eq!(
            crate::setpoint_hold::DEFAULT_MAX_EXTRAPOLATION,
            d.hold_horizon()
        );
        let c = FailsafeConfig {
            stale_after_s: 0.25,
            ..d
        };
        assert_eq!(c.hold_horizon(), Duration::from_millis(250));
        assert_eq!(c.validate(), Ok(()));
        let too_long = FailsafeConfig {
            stale_after_s: 0.6,
            level_after_s: 1.0,
            ..d
        };
        let e = too_long.validate().unwrap_err();
        assert!(
            e.contains("stale_after_s") && e.contains("extrapolates"),
            "{e}"
        );
    }

    #[test]
    fn partial_toml_keeps_other_defaults() {
        let c: FailsafeConfig = toml::from_str("level_after_s = 0.8").expect("parses");
        assert_eq!(c.level_after_s, 0.8);
        assert_eq!(c.stale_after_s, 0.1);
        assert!(toml::from_str::<FailsafeConfig>("levelafter = 1").is_err());
    }
}
