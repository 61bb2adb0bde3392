//! Rotor thrust ↔ PWM duty map.
//!
//! A fixed-pitch propeller makes thrust proportional to the square of its speed, and an ESC under
//! PWM control sets the speed roughly proportional to the duty, so `f = f_max · d²` with duty
//! `d ∈ [0, 1]`. `f_max` is chosen so that the paper's vehicle hovers at 50 % duty, as in its
//! Fig. 7: four rotors carry `m g = 0.616 · 9.81 = 6.043 N`, i.e. 1.511 N each = `f_max · 0.5²`,
//! so `f_max = 6.043 N` per rotor.

use serde::Deserialize;

/// Paper vehicle: mass \[kg\] × gravity [m/s²] / 4 rotors / 0.5² (hover at 50 % duty) \[N\].
pub const PAPER_MAX_ROTOR_THRUST_N: f64 = 0.616 * 9.81 / 4.0 / 0.25;

/// Quadratic thrust map `f = max_thrust_n · duty²`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PwmMap {
    /// Thrust of one rotor at 100 % duty \[N\].
    pub max_thrust_n: f64,
}

impl Default for PwmMap {
    fn default() -> Self {
        Self::paper()
    }
}

impl PwmMap {
    /// Hover of the paper vehicle at 50 % duty (see module docs).
    pub fn paper() -> Self {
        PwmMap {
            max_thrust_n: PAPER_MAX_ROTOR_THRUST_N,
        }
    }

    /// Duty in [0, 1] that produces `thrust_n` \[N\], and whether it had to be clipped
    /// (negative, above `max_thrust_n`, or not a number → 0).
    pub fn thrust_to_duty(&self, thrust_n: f64) -> (f64, bool) {
        if !thrust_n.is_finite() {
            return (0.0, true);
        }
        if thrust_n < 0.0 {
            return (0.0, true);
        }
        if thrust_n > self.max_thrust_n {
            return (1.0, true);
        }
        ((thrust_n / self.max_thrust_n).sqrt(), false)
    }

    /// Thrust \[N\] produced by `duty` (clipped into [0, 1]).
    pub fn duty_to_thrust(&self, duty: f64) -> f64 {
        let d = if duty.is_finite() {
            duty.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.max_thrust_n * d * d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_vehicle_hovers_at_half_duty() {
        let m = PwmMap::paper();
        let (d, sat) = m.thrust_to_duty(0.616 * 9.81 / 4.0);
        assert!(!sat);
        assert!((d - 0.5).abs() < 1e-12);
    }

    #[test]
    fn round_trip_and_saturation() {
        let m = PwmMap { max_thrust_n: 8.0 };
        for &f in &[0.0, 0.1, 2.0, 7.9, 8.0] {
            let (d, sat) = m.thrust_to_duty(f);
            assert!(!sat);
            assert!((m.duty_to_thrust(d) - f).abs() < 1e-12);
        }
        assert_eq!(m.thrust_to_duty(-0.1), (0.0, true));
        assert_eq!(m.thrust_to_duty(8.1), (1.0, true));
        assert_eq!(m.thrust_to_duty(f64::NAN), (0.0, true));
        assert_eq!(m.duty_to_thrust(1.5), 8.0);
        assert_eq!(m.duty_to_thrust(f64::NAN), 0.0);
    }
}
