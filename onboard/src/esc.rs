//! ESC output semantics: what pulse each motor channel gets when disarmed, armed at zero
//! throttle, and armed at a duty, PX4-style (`PWM_DISARMED`, `PWM_MIN`, `PWM_MAX`, with an armed
//! idle like PX4's `MOT_SPIN_MIN`/ArduPilot's `MOT_SPIN_ARM`).
//!
//! * **Disarmed**: no pulses at all by default (the outputs are disabled, so an ESC never sees a
//!   valid throttle signal and never arms itself while the vehicle says Disarmed). ESCs that need a
//!   signal to finish their start-up beeps get `disarmed_pulse_ns` instead (e.g. 1 000 000 = 1000 µs,
//!   at or below the channel's throttle-0 pulse, so it can never spin a motor).
//! * **Armed**: throttle `t = max(duty, idle)` becomes `min + t·(max − min)` per channel. The idle
//!   floor keeps every rotor turning while armed: a stopped rotor takes tens of ms to restart, too
//!   slow for the attitude loop, and a spinning rotor tells the pilot the vehicle is live.
//!   Above idle the duty is passed unchanged, so the thrust map of [`crate::pwm`] still holds.
//! * Pure integer arithmetic on the way out; no allocation (called from the 1 kHz loop).

use serde::{Deserialize, Serialize};

/// `[esc]` in the config file. Per-channel ranges default to `linux.pwm_pulse_min_ns` /
/// `linux.pwm_pulse_max_ns` for all four motors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EscConfig {
    /// Pulse while disarmed \[ns\]; 0 = no pulses (outputs disabled while disarmed).
    pub disarmed_pulse_ns: u64,
    /// Armed idle throttle [fraction of the min..max range], 0..=0.3: the least an armed motor gets.
    pub idle: f64,
    /// Throttle-0 pulse of motors 1..4 \[ns\] (after an ESC calibration, the low end it learnt).
    pub pulse_min_ns: Option<[u64; 4]>,
    /// Full-throttle pulse of motors 1..4 \[ns\].
    pub pulse_max_ns: Option<[u64; 4]>,
}

impl Default for EscConfig {
    fn default() -> Self {
        Self {
            disarmed_pulse_ns: 0,
            // 5 %: enough to keep a typical 5" rotor turning, far below hover (≈ 50 %).
            idle: 0.05,
            pulse_min_ns: None,
            pulse_max_ns: None,
        }
    }
}

/// Largest accepted armed idle [fraction]: above it "idle" is a take-off.
pub const MAX_IDLE: f64 = 0.3;

/// The resolved, validated pulse table of four ESC channels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EscOutputs {
    /// Pulse while disarmed \[ns\]; `None` = outputs disabled.
    pub disarmed_ns: Option<u64>,
    /// Armed idle throttle \[fraction\].
    pub idle: f64,
    /// Throttle-0 pulse per channel \[ns\].
    pub min_ns: [u64; 4],
    /// Full-throttle pulse per channel \[ns\].
    pub max_ns: [u64; 4],
}

impl EscOutputs {
    /// Builds the table from `[esc]` and the all-channel defaults, checked against the period
    /// (every pulse must fit in it, the PWM core refuses duty > period).
    pub fn resolve(
        cfg: &EscConfig,
        default_min_ns: u64,
        default_max_ns: u64,
        period_ns: u64,
    ) -> Result<Self, String> {
        let out = Self {
            disarmed_ns: (cfg.disarmed_pulse_ns > 0).then_some(cfg.disarmed_pulse_ns),
            idle: cfg.idle,
            min_ns: cfg.pulse_min_ns.unwrap_or([default_min_ns; 4]),
            max_ns: cfg.pulse_max_ns.unwrap_or([default_max_ns; 4]),
        };
        out.validate(period_ns)?;
        Ok(out)
    }

    /// Every range inside the period, min < max, idle within 0..=[`MAX_IDLE`], a disarmed pulse
    /// at or below every throttle-0 pulse (so it cannot spin a motor).
    pub fn validate(&self, period_ns: u64) -> Result<(), String> {
        if period_ns == 0 {
            return Err("pwm period_ns must be > 0".into());
        }
        for m in 0..4 {
            let (lo, hi) = (self.min_ns[m], self.max_ns[m]);
            if lo >= hi || hi > period_ns {
                return Err(format!(
                    "motor {}: need pulse_min_ns < pulse_max_ns <= pwm_period_ns, got {lo} / {hi} / {period_ns}",
                    m + 1
                ));
            }
            if let Some(d) = self.disarmed_ns
                && d > lo
            {
                return Err(format!(
                    "esc.disarmed_pulse_ns = {d} is above motor {}'s throttle-0 pulse {lo}: it could spin the motor while disarmed",
                    m + 1
                ));
            }
        }
        if !(0.0..=MAX_IDLE).contains(&self.idle) {
            return Err(format!(
                "esc.idle = {}: expected 0..={MAX_IDLE} (fraction of the throttle range)",
                self.idle
            ));
        }
        Ok(())
    }

    /// Pulse \[ns\] for motor `m` (0..4) armed at `duty` (NaN → 0, clamped to 0..=1, then the idle floor).
    pub fn armed_pulse(&self, m: usize, duty: f64) -> u64 {
        let d = if duty.is_finite() {
            duty.clamp(0.0, 1.0)
        } else {
            0.0
        };
        let t = d.max(self.idle);
        let (lo, hi) = (self.min_ns[m], self.max_ns[m]);
        lo + (t * (hi - lo) as f64).round() as u64
    }

    /// Pulse \[ns\] that stops motor `m`: the disarmed pulse if configured, else its throttle 0.
    pub fn stop_pulse(&self, m: usize) -> u64 {
        self.disarmed_ns.unwrap_or(self.min_ns[m])
    }

    /// Whether outputs carry pulses while disarmed.
    pub fn pulses_when_disarmed(&self) -> bool {
        self.disarmed_ns.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table() -> EscOutputs {
        EscOutputs::resolve(
            &EscConfig {
                pulse_min_ns: Some([1_000_000, 1_050_000, 1_000_000, 1_000_000]),
                ..EscConfig::default()
            },
            1_000_000,
            2_000_000,
            2_500_000,
        )
        .expect("valid")
    }

    #[test]
    fn armed_pulse_has_an_idle_floor_and_per_channel_ranges() {
        let t = table();
        // 5 % idle: duty 0 still spins (1050 µs), duty 0.5 is untouched (1500 µs).
        assert_eq!(t.armed_pulse(0, 0.0), 1_050_000);
        assert_eq!(t.armed_pulse(0, 0.5), 1_500_000);
        assert_eq!(t.armed_pulse(0, 1.7), 2_000_000);
        assert_eq!(t.armed_pulse(0, f64::NAN), 1_050_000);
        // Motor 2's range is 1050..2000 µs: half throttle 1525 µs.
        assert_eq!(t.armed_pulse(1, 0.5), 1_525_000);
        assert_eq!(t.stop_pulse(1), 1_050_000);
        assert!(!t.pulses_when_disarmed());
    }

    #[test]
    fn bad_tables_are_refused_with_the_motor_named() {
        let e = EscOutputs::resolve(&EscConfig::default(), 1_000_000, 2_600_000, 2_500_000)
            .expect_err("max above period");
        assert!(e.contains("motor 1"), "{e}");
        let cfg = EscConfig {
            disarmed_pulse_ns: 1_100_000,
            ..EscConfig::default()
        };
        let e = EscOutputs::resolve(&cfg, 1_000_000, 2_000_000, 2_500_000)
            .expect_err("disarmed above min");
        assert!(e.contains("disarmed_pulse_ns"), "{e}");
        let cfg = EscConfig {
            idle: 0.4,
            ..EscConfig::default()
        };
        let e = EscOutputs::resolve(&cfg, 1_000_000, 2_000_000, 2_500_000).expect_err("idle");
        assert!(e.contains("esc.idle"), "{e}");
        let cfg = EscConfig {
            disarmed_pulse_ns: 900_000,
            ..EscConfig::default()
        };
        let t = EscOutputs::resolve(&cfg, 1_000_000, 2_000_000, 2_500_000).expect("valid");
        assert_eq!(t.stop_pulse(3), 900_000);
        assert!(t.pulses_when_disarmed());
    }
}
