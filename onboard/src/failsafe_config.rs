//! Timeouts and limits of the arming/failsafe supervisor, with the defaults and why.
//! docs/failsafe.md is the user-facing version of this file.

use core::time::Duration;

use serde::{Deserialize, Serialize};

/// Default [`FailsafeConfig::stale_after_s`]: ten missed 50 Hz frames. Also the default
/// extrapolation horizon of the setpoint hold, which the node derives from `stale_after_s`.
pub const DEFAULT_STALE_AFTER: Duration = Duration::from_millis(200);

/// Default [`FailsafeConfig::setpoint_late_s`] \[s\] (the field says why).
pub const DEFAULT_SETPOINT_LATE_S: f64 = 0.3;

/// Upper bound of `stale_after_s` \[s\]. The node extrapolates the held setpoint for as long as
/// it counts as fresh (the hold's horizon is `stale_after_s`), and a held rate must not carry the
/// attitude setpoint for longer than Crazyflie waits before levelling (500 ms).
pub const MAX_STALE_AFTER_S: f64 = 0.5;

/// Supervisor settings. All fields have defaults, so a config file may set any subset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FailsafeConfig {
    /// Setpoints older than this are stale: Nominal → Hold \[s\]. Default 0.2 s = ten missed
    /// 50 Hz frames, so ordinary 1–10 % loss never leaves Nominal. It is also the setpoint
    /// hold's extrapolation horizon (one value, so the hold extrapolates exactly while the link
    /// is Nominal and the Hold stage holds the angles reached, rates zero). At most
    /// [`MAX_STALE_AFTER_S`].
    ///
    /// Why 0.2 s and not 0.1 s (issue 8, item 6): a loss burst on a tilted trajectory is ridden
    /// through on the extrapolated setpoint; at 0.1 s the Hold began to level the vehicle
    /// mid-burst while the trajectory still asked for its tilt, and the velocity error that
    /// built up (0.5–0.7 m/s at the return, measured on paper-15) is what the ground's bounded
    /// law then needs decimetres to take back. 0.3 s extrapolates the ground's transient rates
    /// too far (`harsh` paper-15 crashed 5/40). Figures: docs/simulator.md, "Loss bursts".
    pub stale_after_s: f64,
    /// Setpoints older than this: Hold → LevelDescend \[s\]. Default 0.5 s, Crazyflie's "level
    /// after 500 ms": long enough to ride out a radio glitch on the extrapolated setpoint,
    /// short enough that the held attitude cannot carry the vehicle far (PX4 gives up offboard
    /// control after 1 s).
    pub level_after_s: f64,
    /// Setpoints count as late, and so as not fresh, while the uplink's lateness is above this
    /// \[s\]: the ground heartbeat's delay above the freshest one seen (`uplink_lateness.rs`,
    /// docs/latency.md "The vehicle's view: late frames"). A late frame then refreshes neither the
    /// link monitor nor the hold, so the stages go as on a lost link (Hold after `stale_after_s`,
    /// LevelDescend after `level_after_s`); they count as fresh again once the lateness is below
    /// half of this. Default 0.3 s: just above what the ground's delay compensation aims through
    /// (its `latency_compensation_max`, 0.25 s); a whole paper-18 flight on `lab` at 9600 baud is at
    /// most 16.9 ms late, on `harsh` 60.7 ms (sim-link/tests/late_frames.rs).
    /// Range 0.05..=10 (a heartbeat waits behind up to a setpoint at slow line rates; 10 s is
    /// beyond what a 4 KB radio buffer queues at 4800 baud, i.e. off).
    pub setpoint_late_s: f64,
    /// A descent (LevelDescend or Landing) still going after this long is reported once
    /// (`DescentOverdue`) \[s\]. It does not cut the motors: cutting an airborne vehicle drops it
    /// (issue 10 measured a cut at ~3 m), so only a touchdown, Kill or a tilt beyond `cut_tilt`
    /// stop them. Default 20 s: at `descent_speed` 0.12 m/s that covers 2.4 m, above the lab's
    /// flight envelope.
    pub descent_timeout_s: f64,
    /// Target descent speed in LevelDescend and Landing [m/s]. Default 0.2 m/s: touches down
    /// well below 0.5 m/s even with the estimate's few cm/s of error, and halves the time
    /// (against 0.12 m/s) in which the unobservable drift of the onboard velocity estimates
    /// grows: on the paper-18 campaign drift 1.5 m worst against 3.3 m at 0.12 m/s.
    pub descent_speed: f64,
    /// Gain of the onboard vertical-speed loop ũ = ũ_trim + k·(v_d − v̂) [1/s]. Default 2 1/s:
    /// reaches the descent speed in ~0.5 s without reacting to accelerometer noise.
    pub descent_gain: f64,
    /// Integral gain of the vertical-speed loop, İ = k_i·(v_d − v̂) [1/s²]. Default 1 1/s²: an
    /// unknown vertical push of 0.5 m/s² is absorbed in ≈ 2 s instead of leaving a speed error
    /// of δ/k_p (a climb). Range 0..=10.
    pub descent_integral_gain: f64,
    /// Limit of |ũ − ũ_trim| and of the integral during the descent [m/s²]. Default 1.96 m/s²,
    /// the paper's vertical acceleration bound A21: the authority to descend against an upward
    /// push of up to that size.
    pub descent_accel_limit: f64,
    /// Touchdown: |v̂| below this [m/s] ... Default 0.1 m/s (half the descent speed: after a
    /// descent the speed estimate can be 0.05 m/s off and keep drifting by 0.01 m/s per second,
    /// while the floor has stopped the vehicle).
    pub touchdown_speed: f64,
    /// ... and |a_z| (low-passed, 50 ms) below this [m/s²] ... Default 0.5 m/s²: in mid-air the
    /// thrust drop below accelerates the vehicle down at 1.5 m/s² less any unknown push.
    pub touchdown_accel: f64,
    /// ... at a thrust at least this far below the trim, as a correction of ũ [m/s²] ...
    /// Default 1.5 m/s² (15 % of hover thrust): a vehicle hovering in mid-air with that much less
    /// thrust than hover would have to be held up by an unknown force that large (three times
    /// the updraft the tests fly), so a mid-air hover is never a touchdown. At most
    /// `descent_accel_limit`.
    pub touchdown_thrust_drop: f64,
    /// ... reached by ramping the thrust down at this rate while the vehicle is still [m/s³] ...
    /// Default 2 m/s³: on the floor the drop is reached ≈ 0.7 s after contact; in mid-air the
    /// ramp makes the vehicle move again within ≈ 0.2 s, which ends it.
    pub touchdown_ramp: f64,
    /// ... continuously for this long \[s\]. Default 0.5 s.
    pub touchdown_time_s: f64,
    /// Touchdown is not checked in the first part of a descent \[s\]: the speed estimate is still
    /// ramping from hover to the descent speed. Default 1 s.
    pub touchdown_arm_delay_s: f64,
    /// In Hold, the held θd, φd decay towards level with this time constant \[s\] (from the moment
    /// the hold stops extrapolating). Default 0.2 s: by LevelDescend (0.4 s later) 14 % is left, so
    /// the vehicle does not keep accelerating on the last frame's tilt; a 0.2 s glitch on
    /// paper-18 costs 40 mm of tracking (13 mm with the tilt held, 50 mm at 0.15 s). Range 0.01..=5.
    pub hold_decay_s: f64,
    /// Bound of the held θd, φd in Hold \[rad\]. Default 0.26 rad (15°): a frame sent at the
    /// ground law's π/3 limit is not flown blind. Range 0.02..=1.05.
    pub hold_max_tilt: f64,
    /// Horizontal damping in LevelDescend: the tilt asks for a = −k·v̂ [1/s] (v̂ the onboard
    /// horizontal velocity estimate). Default 2.5 1/s: 1.3 m/s (paper-18's fastest) is stopped in
    /// ≈ 1 s at the acceleration bound. 0 turns damping off (plain level). Range 0..=5.
    pub level_damping: f64,
    /// Integral gain of that damping [1/s²]: a = −k·v̂ − k_i·∫v̂, so a steady push (the
    /// perturbation, wind) is cancelled instead of leaving a drift speed of push/k. Default
    /// 1 1/s². Range 0..=5.
    pub level_damping_integral: f64,
    /// Bound of that horizontal acceleration [m/s²]. Default 2 m/s² (≈ 11.5° of tilt).
    /// Range 0.1..=5.
    pub level_max_accel: f64,
    /// Tilt beyond recovery: armed with max(|φ|, |θ|) above this \[rad\], the motors are cut
    /// (Crazyflie's tumble check). Default 1.3 rad (74°), above the ground law's π/3 limit.
    /// Range 1.1..=3.0.
    pub cut_tilt: f64,
    /// Arming is refused above this tilt max(|φ|, |θ|) \[rad\]. Default 0.35 rad (20°).
    pub arm_max_tilt: f64,
    /// IMU samples older than this are stale \[s\]: arming is refused. Default 0.05 s = 50 loop
    /// ticks. Range 0.002..=1. In flight a gap is coasted instead (`imu_lost_s`).
    pub imu_timeout_s: f64,
    /// In flight, no plausible IMU sample for this long \[s\] cuts the motors: until then the
    /// attitude is coasted on the gyro model (`supervisor/imu_guard.rs`). Default 0.6 s: a
    /// 100 ms gap or a 0.5 s freeze is flown through in the lockstep (sim-link/tests/failsafe.rs),
    /// while the open-loop attitude error grows with the gap's square, so a sensor gone for good
    /// is not flown blind for seconds. Range `imu_timeout_s`..=2.
    pub imu_lost_s: f64,
    /// In flight, more than this many consecutive bit-identical IMU samples are a frozen sensor
    /// (refused, coasted, logged) \[samples\]. Default 10 (10 ms at 1 kHz): a live sensor's noise
    /// makes even two in a row rare. 0 turns the test off, for a noise-free simulated sensor that
    /// is legitimately constant in a steady hover (sim-link's profiles without an IMU model).
    /// Range 0 or 2..=1000.
    pub imu_frozen_samples: u32,
    /// In flight, a gyro step larger than this from the last accepted sample is a spike
    /// [rad/s]. Default 5 rad/s: at 1 kHz that is 5000 rad/s², some fifty times what the
    /// paper's airframe can do (A21). Range 0.5..=35.
    pub imu_gyro_jump: f64,
    /// With a valid preview on board (an accepted upload and a fresh alignment,
    /// docs/failsafe.md "Preview"), a frame older than this is replaced by the preview of the
    /// uploaded reference \[s\]. Default 0.06 s (three missed 50 Hz frames): the experiment
    /// found 60 or 100 ms within 10 mm of each other; below 0.06 s ordinary single losses stay
    /// on the hold's extrapolation. Range 0.02..=0.5.
    pub preview_after_s: f64,
    /// With a valid preview on board: Nominal → Hold at this setpoint age \[s\] (in place of
    /// `stale_after_s`). Default 1.5 s, measured (docs/simulator.md, "Trajectory preview";
    /// `examples/preview_timing.rs`): bursts of 16 lost frames worst AME ξ 106 mm with 1.5 s
    /// (as with 2 s), 219 mm with 1 s, 948 mm and a crash with 0.7 s. The preview is
    /// feed-forward only, so its drift grows as ½·Δa·T²: this and `preview_level_after_s` bound
    /// it. Range 0.02..=5, at least `stale_after_s`.
    pub preview_stale_after_s: f64,
    /// With a valid preview on board: Hold → LevelDescend at this setpoint age \[s\] (in place of
    /// `level_after_s`); the hard limit of flying the preview. Default 2 s (3 s: the same
    /// figures but bursts of 32, where one seed of five crashed; a longer open loop drifts
    /// further while the ground is blind). Range 0.02..=5, at least `preview_stale_after_s` and `level_after_s`.
    pub preview_level_after_s: f64,
    /// The preview counts as valid only while the mission-time alignment (the ground's 1 Hz
    /// MissionClock) was learnt no longer than this before the last setpoint arrived \[s\].
    /// Default 3 s: three clocks lost in a row still fly the preview; the ground's mission clock
    /// stands still before lift-off, so an older offset may be wrong by that long.
    /// Range 1..=60.
    pub preview_align_max_age_s: f64,
    /// While the preview flies, the last frame's correction (what it commanded beyond the
    /// reference's acceleration) decays with this time constant towards its steady part (a
    /// 1 s low-pass over the frames: a disturbance, a thrust mismatch) \[s\]. A frame right
    /// after a gap carries the ground's answer to that gap's error; held whole for a second it
    /// threw the vehicle the other way (lab, bursts of 16, seed 1: 1.37 m, crashed). Default
    /// 0.1 s, measured (docs/simulator.md, "Trajectory preview"; `examples/preview_timing.rs`):
    /// bursts of 16 worst AME ξ 1231 mm (1/5 crashed) with 10 s, 482 with 1 s, 130 with 0.3 s,
    /// 106 with 0.1 s; `harsh` unchanged within 5 mm. Horizontal only: the vertical correction
    /// is held whole (`onboard::preview`). Range 0.05..=10.
    pub preview_correction_decay_s: f64,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        Self {
            stale_after_s: DEFAULT_STALE_AFTER.as_secs_f64(),
            level_after_s: 0.5,
            setpoint_late_s: DEFAULT_SETPOINT_LATE_S,
            descent_timeout_s: 20.0,
            descent_speed: 0.2,
            descent_gain: 2.0,
            descent_integral_gain: 1.0,
            descent_accel_limit: 1.96,
            touchdown_speed: 0.1,
            touchdown_accel: 0.5,
            touchdown_thrust_drop: 1.5,
            touchdown_ramp: 2.0,
            touchdown_time_s: 0.5,
            touchdown_arm_delay_s: 1.0,
            hold_decay_s: 0.2,
            hold_max_tilt: 0.26,
            level_damping: 2.5,
            level_damping_integral: 1.0,
            level_max_accel: 2.0,
            cut_tilt: 1.3,
            arm_max_tilt: 0.35,
            imu_timeout_s: 0.05,
            imu_lost_s: 0.6,
            imu_frozen_samples: 10,
            imu_gyro_jump: 5.0,
            preview_after_s: 0.06,
            preview_stale_after_s: 1.5,
            preview_level_after_s: 2.0,
            preview_align_max_age_s: 3.0,
            preview_correction_decay_s: 0.1,
        }
    }
}

/// One key of `[failsafe]`: its name (as in the config file, without `failsafe.`), unit and
/// range, and how to read and write it as a number. [`FAILSAFE_KEYS`] is the one source of the
/// ranges: [`FailsafeConfig::validate`] (the config loader) checks it, and the parameter protocol
/// (`params.rs`) gives every key an id with this range.
#[derive(Debug, Clone, Copy)]
pub struct FailsafeKey {
    /// Field name.
    pub name: &'static str,
    /// Unit, for docs and messages.
    pub unit: &'static str,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Only whole numbers (a count).
    pub integer: bool,
    get: fn(&FailsafeConfig) -> f64,
    set: fn(&mut FailsafeConfig, f64),
}

impl FailsafeKey {
    /// The key's value in `c`.
    pub fn get(&self, c: &FailsafeConfig) -> f64 {
        (self.get)(c)
    }

    /// Writes `v` into `c` (unchecked: [`FailsafeKey::accepts`], then `validate` the whole).
    pub fn set(&self, c: &mut FailsafeConfig, v: f64) {
        (self.set)(c, v)
    }

    /// `v` is finite, in `min..=max`, and whole if the key is a count.
    pub fn accepts(&self, v: f64) -> bool {
        v.is_finite() && (self.min..=self.max).contains(&v) && (!self.integer || v.fract() == 0.0)
    }
}

macro_rules! key {
    ($field:ident, $unit:literal, $min:expr, $max:expr) => {
        FailsafeKey {
            name: stringify!($field),
            unit: $unit,
            min: $min,
            max: $max,
            integer: false,
            get: |c| c.$field,
            set: |c, v| c.$field = v,
        }
    };
    ($field:ident, $unit:literal, $min:expr, $max:expr, count) => {
        FailsafeKey {
            name: stringify!($field),
            unit: $unit,
            min: $min,
            max: $max,
            integer: true,
            get: |c| f64::from(c.$field),
            // Only whole values in range reach this (`accepts`): the cast is exact.
            set: |c, v| c.$field = v as u32,
        }
    };
}

/// Every key of [`FailsafeConfig`], in field order, with the range the loader enforces (the
/// field docs say why). Ranges that depend on another key (`level_after_s ≥ stale_after_s`,
/// `preview_stale_after_s ≥ stale_after_s`, `preview_level_after_s ≥ preview_stale_after_s` and
/// `≥ level_after_s`,
/// `imu_lost_s ≥ imu_timeout_s`, `touchdown_thrust_drop ≤ descent_accel_limit`,
/// `imu_frozen_samples ≠ 1`) are checked by `validate` on top of these.
pub const FAILSAFE_KEYS: [FailsafeKey; 30] = [
    key!(stale_after_s, "s", 0.02, MAX_STALE_AFTER_S),
    key!(level_after_s, "s", 0.02, 10.0),
    key!(setpoint_late_s, "s", 0.05, 10.0),
    key!(descent_timeout_s, "s", 1.0, 300.0),
    key!(descent_speed, "m/s", 0.02, 1.0),
    key!(descent_gain, "1/s", 0.1, 20.0),
    key!(descent_integral_gain, "1/s²", 0.0, 10.0),
    key!(descent_accel_limit, "m/s²", 0.1, 5.0),
    key!(touchdown_speed, "m/s", 0.005, 0.5),
    key!(touchdown_accel, "m/s²", 0.1, 10.0),
    key!(touchdown_thrust_drop, "m/s²", 0.1, 5.0),
    key!(touchdown_ramp, "m/s³", 0.1, 20.0),
    key!(touchdown_time_s, "s", 0.05, 5.0),
    key!(touchdown_arm_delay_s, "s", 0.0, 10.0),
    key!(hold_decay_s, "s", 0.01, 5.0),
    key!(hold_max_tilt, "rad", 0.02, 1.05),
    key!(level_damping, "1/s", 0.0, 5.0),
    key!(level_damping_integral, "1/s²", 0.0, 5.0),
    key!(level_max_accel, "m/s²", 0.1, 5.0),
    key!(cut_tilt, "rad", 1.1, 3.0),
    key!(arm_max_tilt, "rad", 0.02, 1.0),
    key!(imu_timeout_s, "s", 0.002, 1.0),
    key!(imu_lost_s, "s", 0.002, 2.0),
    key!(imu_frozen_samples, "samples", 0.0, 1000.0, count),
    key!(imu_gyro_jump, "rad/s", 0.5, 35.0),
    key!(preview_after_s, "s", 0.02, 0.5),
    key!(preview_stale_after_s, "s", 0.02, 5.0),
    key!(preview_level_after_s, "s", 0.02, 5.0),
    key!(preview_align_max_age_s, "s", 1.0, 60.0),
    key!(preview_correction_decay_s, "s", 0.05, 10.0),
];

/// The index of key `name` in [`FAILSAFE_KEYS`]; a name that is not there stops the build
/// (the parameter table looks its keys up with it).
pub const fn failsafe_key_index(name: &str) -> usize {
    let mut i = 0;
    while i < FAILSAFE_KEYS.len() {
        let (a, b) = (FAILSAFE_KEYS[i].name.as_bytes(), name.as_bytes());
        if a.len() == b.len() {
            let mut j = 0;
            while j < a.len() && a[j] == b[j] {
                j += 1;
            }
            if j == a.len() {
                return i;
            }
        }
        i += 1;
    }
    panic!("not a [failsafe] key")
}

impl FailsafeConfig {
    /// Checks ranges ([`FAILSAFE_KEYS`]) and ordering; the message names the offending key.
    pub fn validate(&self) -> Result<(), String> {
        // First, for its reason: the range check below would refuse it without one.
        if self.stale_after_s > MAX_STALE_AFTER_S {
            return Err(format!(
                "failsafe.stale_after_s = {} s: at most {MAX_STALE_AFTER_S} s (it is also how \
                 long the setpoint hold extrapolates a frame)",
                self.stale_after_s
            ));
        }
        for k in &FAILSAFE_KEYS {
            let v = k.get(self);
            if !k.accepts(v) {
                return Err(format!(
                    "failsafe.{} must be {} in {}..={} [{}], got {v}",
                    k.name,
                    if k.integer {
                        "a whole number"
                    } else {
                        "a number"
                    },
                    k.min,
                    k.max,
                    k.unit
                ));
            }
        }
        if self.imu_frozen_samples == 1 {
            return Err(
                "failsafe.imu_frozen_samples must be 0 (off) or in 2..=1000, got 1".to_string(),
            );
        }
        if self.touchdown_thrust_drop > self.descent_accel_limit {
            return Err(format!(
                "failsafe.touchdown_thrust_drop ({}) must be <= descent_accel_limit ({}): the \
                 descent could never reach it and would never touch down",
                self.touchdown_thrust_drop, self.descent_accel_limit
            ));
        }
        if self.level_after_s < self.stale_after_s {
            return Err(format!(
                "failsafe.level_after_s ({}) must be >= stale_after_s ({})",
                self.level_after_s, self.stale_after_s
            ));
        }
        if self.preview_stale_after_s < self.stale_after_s {
            return Err(format!(
                "failsafe.preview_stale_after_s ({}) must be >= stale_after_s ({}): with a \
                 preview the stages come later, never sooner",
                self.preview_stale_after_s, self.stale_after_s
            ));
        }
        if self.preview_level_after_s < self.preview_stale_after_s
            || self.preview_level_after_s < self.level_after_s
        {
            return Err(format!(
                "failsafe.preview_level_after_s ({}) must be >= preview_stale_after_s ({}) and \
                 >= level_after_s ({})",
                self.preview_level_after_s, self.preview_stale_after_s, self.level_after_s
            ));
        }
        if self.imu_lost_s < self.imu_timeout_s {
            return Err(format!(
                "failsafe.imu_lost_s ({}) must be >= imu_timeout_s ({})",
                self.imu_lost_s, self.imu_timeout_s
            ));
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
        // Issue 10's accepted-but-unsafe values are refused now.
        for bad in [
            FailsafeConfig {
                imu_timeout_s: 1000.0,
                ..Default::default()
            },
            FailsafeConfig {
                arm_max_tilt: 3.0,
                ..Default::default()
            },
            FailsafeConfig {
                touchdown_speed: 10.0,
                ..Default::default()
            },
            FailsafeConfig {
                touchdown_thrust_drop: 2.5,
                ..Default::default()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    /// Every key the config file can set is in [`FAILSAFE_KEYS`] (a new field without an entry
    /// fails here), and the loader enforces each entry's range at both ends.
    #[test]
    fn every_config_key_is_in_the_table_and_its_range_is_enforced() {
        let d = FailsafeConfig::default();
        let file: Vec<String> = match toml::Value::try_from(d).expect("serialises") {
            toml::Value::Table(t) => t.keys().cloned().collect(),
            other => panic!("{other:?}"),
        };
        let mut table: Vec<String> = FAILSAFE_KEYS.iter().map(|k| k.name.to_string()).collect();
        let mut sorted = file.clone();
        sorted.sort();
        table.sort();
        assert_eq!(
            sorted, table,
            "FAILSAFE_KEYS and FailsafeConfig's fields differ"
        );
        for k in &FAILSAFE_KEYS {
            assert_eq!(
                failsafe_key_index(k.name),
                FAILSAFE_KEYS
                    .iter()
                    .position(|x| x.name == k.name)
                    .expect("there")
            );
            // Each key's default is in range, and the config file reads back into the same field.
            assert!(k.accepts(k.get(&d)), "{} default", k.name);
            let text = format!(
                "{} = {}",
                k.name,
                if k.integer {
                    "7".into()
                } else {
                    format!("{:?}", (k.min + k.max) / 2.0)
                }
            );
            let c: FailsafeConfig = toml::from_str(&text).expect("parses");
            let want = if k.integer {
                7.0
            } else {
                (k.min + k.max) / 2.0
            };
            assert_eq!(k.get(&c), want, "{text}");
            // Just outside either end: refused, naming the key.
            let step = if k.integer { 1.0 } else { 1e-9 };
            for bad in [k.min - step, k.max + step, f64::NAN] {
                if k.integer && bad < 0.0 {
                    // A u32 cannot hold it: the TOML parse refuses it.
                    let t = format!("{} = -1", k.name);
                    assert!(toml::from_str::<FailsafeConfig>(&t).is_err(), "{t}");
                    continue;
                }
                if k.integer && bad.is_nan() {
                    continue;
                }
                let mut c = d;
                k.set(&mut c, bad);
                let e = c.validate().expect_err(k.name);
                assert!(e.contains(k.name), "{}: {e}", k.name);
            }
        }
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
        assert_eq!(c.stale_after_s, 0.2);
        assert!(toml::from_str::<FailsafeConfig>("levelafter = 1").is_err());
    }
}
